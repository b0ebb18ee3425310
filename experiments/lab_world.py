"""The lab world against the paper's observer (section 4.3) and across the fan jet.

Flies the SMC with the paper's observer gains (k_f = k_t = 5 /s, after A35 and A38) in hover in
the nominal, centred-payload, offset-payload and wind scenarios, in the lab and in the ideal
world (MuJoCo, ``--seeds`` seeds), and reads its disturbance observer as the paper did: the mean
over the hover phase, and the difference to the nominal flight. Writes under ``--out``:

* ``readings.json`` / ``readings.md``: every reading of section 4.3 beside the simulated ones
  (lab and ideal, mean +- std over the seeds) and the parameter of world/lab.py it fixed;
* ``observer_traces.png``: the simulated Fig. 21 (observer forces and torques against time, one
  line per scenario, lab world, seed 0);
* ``jet_crossing.png``: each rotor's in-plane airspeed and thrust ratio and the vehicle's force
  and torques as it is moved sideways through the jet at the hover altitude (static, the lab
  vehicle's hover command; :func:`quadsmc_gym.world.rotors.loads_at`).

    python experiments/lab_world.py                      # 3 seeds, about 2 min
    python experiments/lab_world.py --seeds 1 --quick    # one seed, shorter flights
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

import quadsmc_gym  # noqa: F401  (registers the ids)
from quadsmc_gym.control.smc import SMCController
from quadsmc_gym.flightlog import FlightLog, rollout
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.lab import LAB, world_air
from quadsmc_gym.world.rotors import loads_at
from quadsmc_gym.world.scenarios import fan_wind

SCENARIOS = ("nominal", "weight_cm", "weight_offset", "wind")
WORLDS = ("lab", "ideal")
PAYLOAD_WEIGHT = 0.1317 * 9.81  # N, the package's payload (paper: 131.5 g, 1.29 N)


def _smc() -> SMCController:
    g = SMCController().gains.replace(k_f=np.full(3, 5.0), k_t=np.full(3, 5.0))
    return SMCController(gains=g)


def fly(scenario: str, world: str, seed: int, max_steps: int | None) -> FlightLog:
    env = gym.make("quadsmc_gym/S500Hover-v1", scenario=scenario, world=world)
    return rollout(env, _smc(), seed=seed, max_steps=max_steps)


def hover_means(log: FlightLog, settle_s: float = 4.0) -> dict[str, np.ndarray]:
    """Observer force (N, NED) and torque (N m, FRD) means over the hover phase: the ticks
    whose reference altitude is the hover altitude, from ``settle_s`` after it is reached."""
    z = log.ref_pos[:, 2]
    at = np.abs(z - z.min()) < 1e-9
    start = log.t[np.argmax(at)] + settle_s
    m = at & (log.t >= start)
    return {"force": log.dob_force[m].mean(0), "torque": log.dob_torque[m].mean(0),
            "torque_std": log.dob_torque[m].std(0)}


def readings(means: dict[str, dict[str, dict[str, np.ndarray]]]) -> list[dict[str, Any]]:
    """The section-4.3 readings from per-scenario means (``means[scenario][world]``)."""
    def rd(world: str, fn: Any) -> float:
        return float(fn(means, world))

    def nom(key: str, i: int):
        return lambda m, w: m["nominal"][w][key][i]

    def diff(scn: str, key: str, i: int):
        return lambda m, w: m[scn][w][key][i] - m["nominal"][w][key][i]

    rows = [
        ("nominal hover, X force (N)", 0.75, nom("force", 0),
         "EstimateErrors.hover_offset_xy (attitude bias)"),
        ("nominal hover, Y force (N)", -0.2, nom("force", 1),
         "EstimateErrors.hover_offset_xy (attitude bias)"),
        ("nominal hover, Z force (N)", -3.0, nom("force", 2),
         "RealVehicle.hover_offset_z (real full thrust)"),
        ("centred payload, Z force - nominal (N; true 1.29)", 1.0, diff("weight_cm", "force", 2),
         "RealVehicle.curvature, dead_band (the real slope)"),
        ("offset payload, roll torque - nominal (N m; true 0.228)", 0.2,
         diff("weight_offset", "torque", 0), "prediction"),
        ("offset payload, pitch torque - nominal (N m; true 0.228)", 0.2,
         diff("weight_offset", "torque", 1), "prediction"),
        ("wind, X force - nominal (N)", -0.5, diff("wind", "force", 0),
         "LabAir.jet_miss (with the jet's 21 deg axis)"),
        ("wind, Y force - nominal (N)", -0.2, diff("wind", "force", 1), "LabAir.jet_miss"),
        ("wind, yaw torque - nominal (N m; paper: a clear positive increase)", float("nan"),
         diff("wind", "torque", 2), "prediction (sign)"),
    ]
    return [{"reading": name, "paper": paper, "lab": rd("lab", fn), "ideal": rd("ideal", fn),
             "fixes": fixes} for name, paper, fn, fixes in rows]


def jet_crossing(out: Path) -> None:
    """Figure: the lab vehicle moved sideways through the jet (static loads)."""
    air = world_air(LAB, fan_wind(), S500)
    fan = air.fields[0]
    left = np.cross(fan.axis, (0.0, 0.0, 1.0))
    left /= np.linalg.norm(left)
    offsets = np.linspace(-0.3, 0.7, 201)  # m along the jet's left, from the hover point
    u = np.full(4, LAB.vehicle.hover_command())
    res = [loads_at(LAB, S500, air, np.array([0.0, 0.0, -1.0]) + d * left, u) for d in offsets]
    ratio = np.array([r["thrust"] for r in res]) / (S500.weight / 4)
    speed = np.array([np.linalg.norm(r["hub_wind"][:, :2], axis=1) for r in res])
    force = np.array([r["force"] for r in res])
    torque = np.array([r["torque"] for r in res])
    fig, ax = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    for j in range(4):
        ax[0].plot(offsets, speed[:, j], label=f"rotor {j + 1}")
        ax[1].plot(offsets, ratio[:, j], label=f"rotor {j + 1}")
    ax[0].set_ylabel("in-plane air speed at hub (m/s)")
    ax[1].set_ylabel("thrust / (m g / 4)")
    for i, name in enumerate(("roll", "pitch", "yaw")):
        ax[2].plot(offsets, torque[:, i], label=f"{name} torque (N m)")
    ax[2].plot(offsets, np.hypot(force[:, 0], force[:, 1]) / 10, "k--",
               label="horizontal force / 10 (N)")
    miss = LAB.air.jet_miss
    for a in ax:
        a.axvline(miss, color="grey", lw=0.8)
        a.legend(fontsize=8, loc="upper left")
        a.grid(alpha=0.3)
    ax[0].set_title("Lab world: the S500 moved sideways through the fan jet (static, hover "
                    "command)\ngrey line: the jet axis; 0: the hover point")
    ax[2].set_xlabel("offset along the jet's left from the hover point (m)")
    fig.tight_layout()
    fig.savefig(out / "jet_crossing.png", dpi=110)
    plt.close(fig)


def observer_traces(logs: dict[str, FlightLog], out: Path) -> None:
    """Figure: the simulated Fig. 21 (lab world, seed 0)."""
    fig, ax = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
    for scn, log in logs.items():
        for i in range(3):
            ax[0, i].plot(log.t, log.dob_force[:, i], lw=0.8, label=scn)
            ax[1, i].plot(log.t, log.dob_torque[:, i], lw=0.8, label=scn)
    for i, name in enumerate("XYZ"):
        ax[0, i].set_title(f"observer force {name} (N)")
        ax[1, i].set_title(f"observer torque {('roll', 'pitch', 'yaw')[i]} (N m)")
        ax[1, i].set_xlabel("t (s)")
    ax[0, 2].set_ylim(-15, 5)
    for a in ax.ravel():
        a.grid(alpha=0.3)
    ax[0, 0].legend(fontsize=8)
    fig.suptitle("Simulated Fig. 21: SMC (k_f = k_t = 5 /s) hover in the lab world, MuJoCo, "
                 "seed 0")
    fig.tight_layout()
    fig.savefig(out / "observer_traces.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="seeds per scenario and world")
    ap.add_argument("--quick", action="store_true", help="shorter flights (smoke run)")
    ap.add_argument("--out", type=Path, default=Path("docs/lab"))
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    steps = 6000 if a.quick else None
    per_seed: list[dict[str, dict[str, dict[str, np.ndarray]]]] = []
    traces: dict[str, FlightLog] = {}
    jobs = [(s, scn, w) for s in range(a.seeds) for scn in SCENARIOS for w in WORLDS]
    for seed, scn, world in tqdm(jobs, desc="flights"):
        log = fly(scn, world, seed, steps)
        if seed == 0 and world == "lab":
            traces[scn] = log
        while len(per_seed) <= seed:
            per_seed.append({s: {} for s in SCENARIOS})
        per_seed[seed][scn][world] = hover_means(log)
    rows = [readings(m) for m in per_seed]
    table = []
    for k, row in enumerate(rows[0]):
        lab = np.array([r[k]["lab"] for r in rows])
        ideal = np.array([r[k]["ideal"] for r in rows])
        table.append({**row, "lab": float(lab.mean()), "lab_std": float(lab.std()),
                      "ideal": float(ideal.mean()), "ideal_std": float(ideal.std()),
                      "seeds": a.seeds})
    (a.out / "readings.json").write_text(json.dumps(table, indent=2) + "\n")
    lines = ["| reading (section 4.3) | paper | lab | ideal | fixes |", "|---|---|---|---|---|"]
    for r in table:
        paper = "" if np.isnan(r["paper"]) else f"{r['paper']:+.2f}"
        lines.append(f"| {r['reading']} | {paper} | {r['lab']:+.3f} +- {r['lab_std']:.3f} | "
                     f"{r['ideal']:+.3f} +- {r['ideal_std']:.3f} | {r['fixes']} |")
    (a.out / "readings.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    observer_traces(traces, a.out)
    jet_crossing(a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
