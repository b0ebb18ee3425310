"""The lab world against the paper's observer (section 4.3) and across the fan jet.

Flies the observer flights of ``quadsmc paper`` (the SMC's shipped ``pso`` set with the paper's
observer gains, k_f = k_t = 5 /s after A35 and A38; hover in the nominal, centred-payload,
offset-payload and wind scenarios) in the lab and in the ideal world (MuJoCo, ``--seeds``
seeds, through the paper runner: cached under ``--logs``, in parallel) and reads the observer as
:func:`quadsmc_gym.paper.run.observer_readings` does: the mean over the hover phase, and the
difference to the nominal flight. Writes under ``--out``:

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

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from quadsmc_gym.flightlog import FlightLog
from quadsmc_gym.paper.run import OBSERVER_SCENARIOS, observer_readings
from quadsmc_gym.paper.runner import (
    OBSERVER_LABEL,
    Flight,
    FlightLogs,
    PaperSettings,
    fly_all,
    observer_gains_file,
)
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.lab import LAB, world_air
from quadsmc_gym.world.rotors import loads_at
from quadsmc_gym.world.scenarios import fan_wind

WORLDS = ("lab", "ideal")

# (label, the paper's value, the reading in observer_readings' output, what it fixes)
READINGS = [
    ("nominal hover, X force (N)", 0.75, lambda o: o["nominal_force_N"][0],
     "EstimateErrors.hover_offset_xy (attitude bias)"),
    ("nominal hover, Y force (N)", -0.2, lambda o: o["nominal_force_N"][1],
     "EstimateErrors.hover_offset_xy (attitude bias)"),
    ("nominal hover, Z force (N)", -3.0, lambda o: o["nominal_force_N"][2],
     "RealVehicle.hover_offset_z (real full thrust)"),
    ("centred payload, Z force - nominal (N; true 1.29)", 1.0,
     lambda o: o["payload_weight"]["observer_N"],
     "RealVehicle.curvature, dead_band (the real slope)"),
    ("offset payload, roll torque - nominal (N m; true 0.228)", 0.2,
     lambda o: o["offset_torque"]["observer_roll_Nm"], "prediction"),
    ("offset payload, pitch torque - nominal (N m; true 0.228)", 0.2,
     lambda o: o["offset_torque"]["observer_pitch_Nm"], "prediction"),
    ("wind, X force - nominal (N)", -0.5, lambda o: o["wind_force"]["observer_N"][0],
     "LabAir.jet_miss (with the jet's 21 deg axis)"),
    ("wind, Y force - nominal (N)", -0.2, lambda o: o["wind_force"]["observer_N"][1],
     "LabAir.jet_miss"),
    ("wind, yaw torque - nominal (N m; paper: a clear positive increase)", float("nan"),
     lambda o: o["yaw_torque_Nm"], "prediction (sign)"),
]


def fly(world: str, seeds: int, quick: bool, logs: Path) -> tuple[PaperSettings, FlightLogs]:
    """The observer flights of ``quadsmc paper`` (its SMC gains with k_f = k_t = 5 /s, hover,
    the four scenarios) for ``seeds`` seeds in ``world``, through its cached, parallel runner
    (logs under ``logs/<world>``: a rerun loads them)."""
    settings = PaperSettings(quick=quick, seeds=seeds, gains="pso", world=world)
    gains = observer_gains_file(settings, logs / world)
    flights = [Flight("hover", scn, "smc", seed, gains_file=str(gains), label=OBSERVER_LABEL)
               for seed in settings.seed_list() for scn in OBSERVER_SCENARIOS]
    return settings, fly_all(flights, settings, logs / world / "logs")


def readings(per_world: dict[str, list[dict[str, Any]]], seeds: int) -> list[dict[str, Any]]:
    """The table rows: each reading's paper value, lab and ideal mean and std over the seeds
    (``per_world[world]``: :func:`~quadsmc_gym.paper.run.observer_readings` per seed)."""
    rows = []
    for name, paper, get, fixes in READINGS:
        row: dict[str, Any] = {"reading": name, "paper": paper, "fixes": fixes, "seeds": seeds}
        for world in WORLDS:
            v = np.array([get(o) for o in per_world[world]], dtype=float)
            row[world], row[f"{world}_std"] = float(v.mean()), float(v.std())
        rows.append(row)
    return rows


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
    ap.add_argument("--logs", type=Path, default=Path("runs/lab_world"),
                    help="flight logs (a rerun loads them)")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    per_world: dict[str, list[dict[str, Any]]] = {}
    traces: dict[str, FlightLog] = {}
    for world in WORLDS:
        settings, logs = fly(world, a.seeds, a.quick, a.logs)
        print(logs.summary())
        per_world[world] = [observer_readings(logs, seed, OBSERVER_LABEL, world)
                            for seed in settings.seed_list()]
        if world == "lab":
            s0 = settings.seed_list()[0]
            traces = {scn: logs[f"hover_{scn}_smc_{OBSERVER_LABEL}_s{s0}"]
                      for scn in OBSERVER_SCENARIOS}
    table = readings(per_world, a.seeds)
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
