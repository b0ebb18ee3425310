"""Validation of the lab world on the paper's Tables 2-4, beside the ideal world.

Reads the ``tables/flights.csv`` of ``quadsmc paper`` runs (one per world and gain set) and
writes, under ``--out``:

* ``ratios.md`` / ``ratios.json``: simulated / real RMS error per cell of Tables 2-4 (the three
  position axes, cm, of every scenario; mean over the seeds), for the SMC and the PID, and the
  geometric mean per table and controller, lab against ideal;
* ``paper_sets.md``: simulated / real eq.-16 position per table of the shipped ``paper`` sets
  (the lab ``pso_paper`` run's reproduction protocol), on the estimate and on the truth;
* ``spread.md``: per scenario, the pos_total (eq. 16, cm) of the four controllers (PX4-default
  PID and baseline SMC from the ``baseline`` runs, PSO PID and PSO SMC from ``pso_paper``),
  and the spread (largest / smallest), lab against ideal.

    quadsmc paper --gains pso_paper --world lab   --out runs/lab_pso_paper
    quadsmc paper --gains pso_paper --world ideal --out runs/ideal_pso_paper
    quadsmc paper --gains baseline  --world lab   --out runs/lab_baseline
    quadsmc paper --gains baseline  --world ideal --out runs/ideal_baseline
    python experiments/validate_lab.py --runs runs --out docs/lab
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

from quadsmc_gym.paper.tables import load_paper_results

AXES = ("x", "y", "z")
TABLES = {"table2": "hover", "table3": "rectangle", "table4": "figure8"}
WORLDS = ("lab", "ideal")


def _flights(path: Path) -> dict[tuple[str, str, str], dict[str, float]]:
    """(trajectory, scenario, controller) -> mean over seeds of the improved-mixer flights of
    the run's ``--gains`` set (its ``extension`` protocol: both controllers fly that set)."""
    acc: dict[tuple[str, str, str], list[dict[str, str]]] = defaultdict(list)
    with open(path / "tables" / "flights.csv", newline="") as f:
        for row in csv.DictReader(f):
            if row["mixer"] == "improved" and row.get("protocol", "extension") == "extension":
                acc[(row["trajectory"], row["scenario"], row["controller"])].append(row)
    out = {}
    for key, rows in acc.items():
        out[key] = {k: sum(float(r[k]) for r in rows) / len(rows)
                    for k in ("rms_x_cm", "rms_y_cm", "rms_z_cm", "pos_total_cm")}
        out[key]["crashed"] = sum(r["crashed"] == "True" for r in rows)
    return out


def ratios(runs: Path) -> dict[str, Any]:
    paper = load_paper_results()["tables"]
    out: dict[str, Any] = {}
    for world in WORLDS:
        sim = _flights(runs / f"{world}_pso_paper")
        for table, traj in TABLES.items():
            for ctrl in ("smc", "pid"):
                cells = []
                for scn, vals in paper[table]["values"].items():
                    s = sim.get((traj, scn, ctrl))
                    if s is None or ctrl not in vals:
                        continue
                    for ax in AXES:
                        real = vals[ctrl][f"{ax}_cm"]
                        cells.append({"scenario": scn, "axis": ax, "real_cm": real,
                                      "sim_cm": s[f"rms_{ax}_cm"],
                                      "ratio": s[f"rms_{ax}_cm"] / real})
                gm = math.exp(sum(math.log(c["ratio"]) for c in cells) / len(cells))
                out.setdefault(world, {}).setdefault(table, {})[ctrl] = {
                    "cells": cells, "geometric_mean": gm}
    return out


def paper_sets(runs: Path) -> dict[str, Any]:
    """Simulated / real eq.-16 position per table for the shipped ``paper`` sets (the
    ``reproduction`` protocol of the lab ``pso_paper`` run): the geometric mean over the
    table's cells of the seeds' mean, on the onboard estimate and on the truth."""
    paper = load_paper_results()["tables"]
    acc: dict[tuple[str, str, str], list[tuple[float, float]]] = defaultdict(list)
    crashed: dict[tuple[str, str, str], int] = defaultdict(int)
    with open(runs / "lab_pso_paper" / "tables" / "flights.csv", newline="") as f:
        for row in csv.DictReader(f):
            if row["mixer"] != "improved" or row.get("protocol") != "reproduction":
                continue
            key = (row["trajectory"], row["scenario"], row["controller"])
            if row["crashed"] == "True":
                crashed[key] += 1
                continue
            acc[key].append((float(row["est_pos_total_cm"]), float(row["truth_pos_total_cm"])))
    out: dict[str, Any] = {}
    for table, traj in TABLES.items():
        for ctrl in ("smc", "pid"):
            logs: dict[str, list[float]] = {"estimate": [], "truth": []}
            for scn, vals in paper[table]["values"].items():
                flown = acc.get((traj, scn, ctrl))
                if not flown:
                    continue
                real = math.sqrt(sum(vals[ctrl][f"{ax}_cm"] ** 2 for ax in AXES))
                for i, basis in enumerate(("estimate", "truth")):
                    sim = sum(v[i] for v in flown) / len(flown)
                    logs[basis].append(math.log(sim / real))
            out.setdefault(table, {})[ctrl] = {
                **{b: math.exp(sum(v) / len(v)) for b, v in logs.items()},
                "cells": len(logs["truth"]),
                "crashed": sum(crashed[(traj, scn, ctrl)] for scn in paper[table]["values"])}
    return out


def spread(runs: Path) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for world in WORLDS:
        base = _flights(runs / f"{world}_baseline")
        tuned = _flights(runs / f"{world}_pso_paper")
        for key in sorted(tuned):
            traj, scn, ctrl = key
            if ctrl != "smc" or (traj, scn, "pid") not in tuned:
                continue
            vals = {"PX4-default PID": base.get((traj, scn, "pid"), {}).get("pos_total_cm"),
                    "PSO PID": tuned[(traj, scn, "pid")]["pos_total_cm"],
                    "baseline SMC": base.get((traj, scn, "smc"), {}).get("pos_total_cm"),
                    "PSO SMC": tuned[key]["pos_total_cm"]}
            got = [v for v in vals.values() if v is not None]
            out.setdefault(world, {})[f"{traj}/{scn}"] = {**vals,
                                                          "spread": max(got) / min(got)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, required=True, help="folder of the four paper runs")
    ap.add_argument("--out", type=Path, default=Path("docs/lab"))
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    r = ratios(a.runs)
    s = spread(a.runs)
    ps = paper_sets(a.runs)
    (a.out / "ratios.json").write_text(json.dumps({"ratios": r, "spread": s, "paper_sets": ps},
                                                  indent=2) + "\n")
    pl = ["Simulated / real eq.-16 position (cm) of the shipped `paper` sets (the two-stage SMC "
          "against PX4's default PID), lab world, geometric mean over each table's cells of the "
          "seeds' mean, on the onboard estimate (the report's basis) and on the truth.", "",
          "| table | controller | cells | crashed flights | estimate | truth |",
          "|---|---|---|---|---|---|"]
    for table in TABLES:
        for ctrl in ("smc", "pid"):
            v = ps[table][ctrl]
            pl.append(f"| {table} ({TABLES[table]}) | {ctrl.upper()} | {v['cells']} | "
                      f"{v['crashed']} | {v['estimate']:.2f} | {v['truth']:.2f} |")
    (a.out / "paper_sets.md").write_text("\n".join(pl) + "\n")
    lines = ["Simulated / real RMS position error (cm), geometric mean over each table's "
             "position cells (pso_paper gains, improved mixer).", "",
             "| table | controller | cells | lab | ideal |", "|---|---|---|---|---|"]
    for table in TABLES:
        for ctrl in ("smc", "pid"):
            lab, ideal = r["lab"][table][ctrl], r["ideal"][table][ctrl]
            lines.append(f"| {table} ({TABLES[table]}) | {ctrl.upper()} | {len(lab['cells'])} "
                         f"| {lab['geometric_mean']:.2f} | {ideal['geometric_mean']:.2f} |")
    lines += ["", "Per cell (lab / ideal ratio of sim to real):", "",
              "| table | controller | scenario | axis | real (cm) | lab (cm) | ideal (cm) |",
              "|---|---|---|---|---|---|---|"]
    for table in TABLES:
        for ctrl in ("smc", "pid"):
            for cl, ci in zip(r["lab"][table][ctrl]["cells"], r["ideal"][table][ctrl]["cells"],
                              strict=True):
                lines.append(f"| {table} | {ctrl.upper()} | {cl['scenario']} | {cl['axis']} | "
                             f"{cl['real_cm']:.2f} | {cl['sim_cm']:.2f} | {ci['sim_cm']:.2f} |")
    (a.out / "ratios.md").write_text("\n".join(lines) + "\n")
    names = ("PX4-default PID", "PSO PID", "baseline SMC", "PSO SMC")
    sl = ["pos_total (eq. 16, cm, mean over seeds) of the four controllers; spread = largest / "
          "smallest.", "", "| flight | world | " + " | ".join(names) + " | spread |",
          "|---|---|" + "---|" * (len(names) + 1)]
    for flight in s["lab"]:
        for world in WORLDS:
            v = s[world].get(flight)
            if v is None:
                continue
            cells = " | ".join("" if v[k] is None else f"{v[k]:.2f}" for k in names)
            sl.append(f"| {flight} | {world} | {cells} | {v['spread']:.1f} |")
    (a.out / "spread.md").write_text("\n".join(sl) + "\n")
    print("\n".join(lines[:10]))
    print("\n".join(sl))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
