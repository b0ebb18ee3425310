"""The ``quadsmc`` command line.

``quadsmc --help`` lists the sub-commands; each has its own ``--help``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np

__all__ = ["main"]


def _cmd_info(args: argparse.Namespace) -> int:
    from quadsmc_gym.vehicle import S500, VehicleParams

    print(VehicleParams.describe())
    print(f"\nhover throttle m g / (4 Tmax) = {S500.hover_throttle:.4f}")
    return 0


def _cmd_hover(args: argparse.Namespace) -> int:
    """Open-loop hover at the hover throttle: the plant's equilibrium check."""
    from quadsmc_gym.vehicle import S500

    if args.seconds <= 0:
        raise SystemExit(f"--seconds must be > 0, got {args.seconds}")
    if args.backend == "mujoco":
        from quadsmc_gym.plant.mujoco_plant import MujocoPlant as PlantCls
    else:
        from quadsmc_gym.plant.analytic import AnalyticPlant as PlantCls
    plant = PlantCls(n=1)
    u = np.full((1, 4), S500.hover_throttle)
    start = np.array([[0.0, 0.0, -args.altitude]])
    state = plant.reset(seed=args.seed, pos=start, motors=u)
    ticks = round(args.seconds / plant.dt)
    for _ in range(ticks):
        state = plant.step(u)
    drift = state.pos[0] - start[0]
    result = {
        "backend": args.backend,
        "seconds": ticks * plant.dt,
        "throttle": S500.hover_throttle,
        "drift_m": drift.tolist(),
        "drift_norm_mm": float(np.linalg.norm(drift) * 1000.0),
        "final_euler_deg": np.degrees(state.euler[0]).tolist(),
    }
    print(f"{args.backend} hover at throttle {S500.hover_throttle:.4f} "
          f"for {result['seconds']:.1f} s:"
          f" drift {result['drift_norm_mm']:.3f} mm (NED dx, dy, dz = "
          + ", ".join(f"{1000 * d:+.3f}" for d in drift) + " mm)")
    if args.json:
        print(json.dumps(result))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="quadsmc",
        description="SMC + disturbance observer quadcopter (Jing et al., Drones 2023): "
                    "plants, controllers, experiments.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("info", help="print the S500 parameters (Table 1 and assumptions)")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("hover", help="open-loop hover at the hover throttle; prints the drift")
    p.add_argument("--backend", choices=("mujoco", "analytic"), default="mujoco")
    p.add_argument("--seconds", type=float, default=10.0, help="flight time, s (default 10)")
    p.add_argument("--altitude", type=float, default=1.0, help="start altitude, m (default 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="also print the result as JSON")
    p.set_defaults(func=_cmd_hover)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
