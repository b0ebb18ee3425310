"""Why the lab world's wind reading misses the paper's: a sweep of the jet and the rotor drag.

The paper's observer read the fan as -0.5 N X, -0.2 N Y (0.54 N from about 21 deg, section
4.3.1, Figure 22) while the SMC held its heading. This flies the SMC (``pso_paper``, observer
gains k_f = k_t = 5 /s as the paper's) in hover, in the lab world's MuJoCo scene, with the
wind scenario and the nominal one, and reads the observer as ``quadsmc paper`` does (mean
force in the wind minus the nominal mean, over the hover after its first 5 s), across:

* ``LabAir.jet_miss``: how far the jet's axis passes beside the hover point (m);
* ``RotorAero.rotor_drag``: the rotor drag (H-force) coefficient over its documented range;
* the fan's jet speed at its aim point (m/s);
* the jet's width: the nozzle diameter (m) and the spread rate (the jet's Gaussian width over
  the distance), at the same speed at the aim point.

Each row also says whether the heading held (yaw RMS and the largest yaw error). Writes
``OUT/wind_sweep.json`` and ``OUT/wind_sweep.md``::

    python experiments/wind_sweep.py --out docs/lab
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import quadsmc_gym
from quadsmc_gym._io import atomic_write
from quadsmc_gym.control import SMCController, load_gains
from quadsmc_gym.world.fan import SPREAD_RATE, FanJet
from quadsmc_gym.world.lab import LAB, World
from quadsmc_gym.world.scenarios import FanWind, custom_scenario, get_scenario

PAPER_N = (-0.5, -0.2)
"""The paper's wind reading, X and Y, N (section 4.3.1)."""
JET_MISS_M = (0.20, 0.25, 0.30, 0.33, 0.40, 0.50)
ROTOR_DRAG = (0.1, 0.2, 0.4, 0.6)
FAN_SPEED_MPS = (6.0, 9.0, 11.0, 13.0)
JET_DIAMETER_M = (0.15, 0.20, 0.30)
SPREAD_FACTOR = (0.7, 1.0, 1.4)
SETTLE_S = 5.0


def _window(log: Any) -> np.ndarray:
    """The hover hold after its first SETTLE_S s (the reference at rest at its 1 m point)."""
    still = (np.abs(log.ref_pos[:, 2] + 1.0) < 1e-9) & (np.linalg.norm(log.ref_vel, axis=1) == 0)
    t0 = log.t[still][0] + SETTLE_S
    return still & (log.t >= t0)


def fly(world: World, scenario: Any, seed: int) -> dict[str, Any]:
    """One hover: the observer's mean force (N, NED) and the heading figures."""
    env = gym.make("quadsmc_gym/S500Hover-v1", scenario=scenario, world=world)
    log = quadsmc_gym.rollout(env, SMCController(gains=load_gains("smc", "pso_paper")), seed=seed)
    if log.crashed:
        return {"crashed": True}
    sel = _window(log)
    yaw_err = (log.euler[sel, 2] - log.ref_yaw[sel] + math.pi) % (2 * math.pi) - math.pi
    return {"crashed": False, "force": np.nanmean(log.dob_force[sel], axis=0).tolist(),
            "yaw_rms_deg": float(np.degrees(np.sqrt(np.mean(yaw_err ** 2)))),
            "yaw_max_deg": float(np.degrees(np.max(np.abs(yaw_err))))}


def reading(world: World, fan: dict[str, float] | None, seed: int) -> dict[str, Any]:
    """The wind reading in ``world`` with the fan's ``fan`` changes (``speed``, or FanJet
    fields): wind minus nominal, its size and where it comes from."""
    if fan is None:
        scen: Any = "wind"
    elif "speed" in fan:
        scen = custom_scenario("wind", fan_speed=fan["speed"])
    else:  # the default place, so that the lab world moves it by its jet_miss as always
        scen = dataclasses.replace(get_scenario("wind"), wind=FanWind(FanJet(**fan)))
    nom, wind = fly(world, "nominal", seed), fly(world, scen, seed)
    if nom["crashed"] or wind["crashed"]:
        return {"crashed": True}
    d = np.subtract(wind["force"], nom["force"])[:2]
    return {"crashed": False, "reading_N": d.tolist(), "magnitude_N": float(np.hypot(*d)),
            "from_deg": float(np.degrees(np.arctan2(-d[1], -d[0]))),
            "yaw_rms_deg": wind["yaw_rms_deg"], "yaw_max_deg": wind["yaw_max_deg"]}


def grid() -> list[dict[str, Any]]:
    """The points flown: each parameter swept with the others at the lab world's values."""
    air, rot = LAB.air, LAB.rotors
    assert air is not None and rot is not None
    pts = [{"sweep": "jet_miss_m", "value": v,
            "world": LAB.replace(air=dataclasses.replace(air, jet_miss=v))} for v in JET_MISS_M]
    pts += [{"sweep": "rotor_drag", "value": v,
             "world": LAB.replace(rotors=dataclasses.replace(rot, rotor_drag=v))}
            for v in ROTOR_DRAG]
    pts += [{"sweep": "fan_speed_mps", "value": v, "world": LAB, "fan": {"speed": v}}
            for v in FAN_SPEED_MPS]
    pts += [{"sweep": "jet_diameter_m", "value": v, "world": LAB, "fan": {"diameter": v}}
            for v in JET_DIAMETER_M]
    pts += [{"sweep": "jet_spread_rate", "value": f * SPREAD_RATE, "world": LAB,
             "fan": {"spread_rate": f * SPREAD_RATE}} for f in SPREAD_FACTOR]
    return pts


def markdown(rows: list[dict[str, Any]]) -> str:
    """The table of the sweep, with the paper's reading and the 30 % / 5 deg bands."""
    paper_mag = math.hypot(*PAPER_N)
    paper_deg = math.degrees(math.atan2(-PAPER_N[1], -PAPER_N[0]))
    out = [f"Paper: {paper_mag:.2f} N from {paper_deg:.0f} deg (X {PAPER_N[0]}, Y {PAPER_N[1]} "
           "N); a match is within 30 % and 5 deg with the heading held (yaw RMS < 5 deg).", "",
           "| sweep | value | X (N) | Y (N) | magnitude (N) | from (deg) | yaw RMS (deg) | "
           "largest yaw error (deg) | match |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["crashed"]:
            out.append(f"| {r['sweep']} | {r['value']:.3g} | crashed | | | | | | no |")
            continue
        ok = (abs(r["magnitude_N"] / paper_mag - 1) <= 0.3
              and abs(r["from_deg"] - paper_deg) <= 5 and r["yaw_rms_deg"] < 5)
        out.append(f"| {r['sweep']} | {r['value']:.3g} | {r['reading_N'][0]:+.2f} | "
                   f"{r['reading_N'][1]:+.2f} | {r['magnitude_N']:.2f} | {r['from_deg']:.1f} | "
                   f"{r['yaw_rms_deg']:.1f} | {r['yaw_max_deg']:.1f} | {'yes' if ok else 'no'} |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="runs/wind_sweep")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    rows = []
    for pt in tqdm(grid(), desc="wind sweep"):
        r = reading(pt["world"], pt.get("fan"), args.seed)
        rows.append({"sweep": pt["sweep"], "value": pt["value"], **r})
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_write(out / "wind_sweep.json") as fh:
        json.dump({"seed": args.seed, "paper_N": PAPER_N, "rows": rows}, fh, indent=2)
    with atomic_write(out / "wind_sweep.md") as fh:
        fh.write(markdown(rows))
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
