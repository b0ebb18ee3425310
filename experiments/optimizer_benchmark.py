"""Optimiser benchmark: PSO vs CMA-ES vs DE vs random search vs PPO vs SAC at an equal budget.

Every optimiser searches the same stability-constrained free box on the same step-test objective
(analytic plant, nominal scenario, noise seed 0) for exactly ``--budget`` evaluations, through the
same counting wrapper (:mod:`quadsmc_gym.tune.evaluation`), once per seed; each best gain set is
then validated on the paper's figure eight (flown airborne, no take-off/landing, same scenario).
The jobs run as a resumable sweep (:mod:`quadsmc_gym.jobs.sweep`: one JSON per job, re-running
skips finished jobs), so an interrupted benchmark continues where it stopped.

    # the full benchmark: 6 optimisers x 5 seeds x 5000 evaluations = 150 000 step-test
    # evaluations. The reduced run below did 18 000 in 2144 s with --jobs 2 on this 2-core
    # machine while other work shared it (8.4 evaluations/s overall): ~5 h at that rate, about
    # 1 h on an idle machine (~20 evaluations/s per process in batches of 50)
    python experiments/optimizer_benchmark.py --jobs 2

    # the reduced run reported in the issue note: budget 1000, 3 seeds
    python experiments/optimizer_benchmark.py --budget 1000 --seeds 3 --jobs 2 \\
        --out runs/optimizer_benchmark_1000

    # smoke test (CI): tiny budget, short tests, no validation flight
    python experiments/optimizer_benchmark.py --quick --out runs/optimizer_benchmark_quick

Outputs under ``--out``: ``jobs/*.json`` and ``results.csv`` (the sweep store),
``benchmark.json`` and ``benchmark.md`` (table: median, min, max best cost over the seeds; the
figure-eight validation; evaluations; wall time) and ``convergence.png`` (best cost vs
evaluations: median over seeds, min-max band).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from quadsmc_gym.tune.optimizers import OPTIMIZERS


def _load_records(out: Path, ids: list[str]) -> list[dict[str, Any]]:
    from quadsmc_gym.jobs.sweep import read_job

    recs = []
    for j in ids:
        p = out / "jobs" / f"{j}.json"
        if p.exists():
            try:
                recs.append(read_job(p, j))
            except ValueError:
                pass
    return recs


def _curve(rec: dict[str, Any], grid: np.ndarray) -> np.ndarray:
    """Best cost so far at each evaluation count of ``grid`` (step function)."""
    ev = np.asarray(rec["iter_evaluations"], dtype=float)
    best = np.asarray(rec["iter_best_cost"], dtype=float)
    idx = np.searchsorted(ev, grid, side="right") - 1
    return np.where(idx >= 0, best[np.maximum(idx, 0)], np.nan)


def report(out: Path, ids: list[str], budget: int, optimizers: list[str]) -> dict[str, Any]:
    """Write benchmark.json / .md / convergence.png from the finished jobs; return the table."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from quadsmc_gym.tune.result import atomic_write

    recs = _load_records(out, ids)
    table: dict[str, Any] = {}
    grid = np.unique(np.linspace(1, budget, 200).astype(int))
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for name in optimizers:
        rs = [r for r in recs if r["spec"]["optimizer"] == name]
        if not rs:
            continue
        best = np.array([r["best_cost"] for r in rs])
        val = np.array([r["validation"].get("pos_total_cm", math.nan) for r in rs])
        crashed = sum(bool(r["validation"].get("crashed", False)) for r in rs)
        table[name] = {
            "seeds": sorted(r["spec"]["seed"] for r in rs),
            "best_cost_median": float(np.median(best)), "best_cost_min": float(best.min()),
            "best_cost_max": float(best.max()),
            "figure8_pos_total_cm_median": float(np.nanmedian(val)) if np.isfinite(val).any()
            else None,
            "figure8_pos_total_cm_min": float(np.nanmin(val)) if np.isfinite(val).any()
            else None,
            "figure8_pos_total_cm_max": float(np.nanmax(val)) if np.isfinite(val).any()
            else None,
            "figure8_crashed": crashed,
            "evaluations": sorted({int(r["evaluations"]) for r in rs}),
            "wall_time_s_median": float(np.median([r["search_wall_time_s"] for r in rs])),
            "evaluations_to_within_5pct_median": float(np.median([
                _first_within(r, 0.05) for r in rs])),
        }
        curves = np.stack([_curve(r, grid) for r in rs])
        with warnings.catch_warnings():  # before a run's first batch its curve is NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(curves, axis=0)
            lo_c, hi_c = np.nanmin(curves, axis=0), np.nanmax(curves, axis=0)
        (line,) = ax.plot(grid, med, lw=1.8, label=f"{name} (median of {len(rs)})")
        ax.fill_between(grid, lo_c, hi_c, color=line.get_color(), alpha=0.15)
    ax.set_xlabel("evaluations")
    ax.set_ylabel("best cost so far")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"optimiser benchmark, budget {budget}")
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    with atomic_write(out / "convergence.png", "wb") as fh:
        fh.write(buf.getvalue())
    with atomic_write(out / "benchmark.json") as fh:
        json.dump({"budget": budget, "table": table, "jobs": len(recs)}, fh, indent=2)
    lines = [f"# Optimiser benchmark (budget {budget} evaluations per run)", "",
             "| optimiser | seeds | best cost median | min | max | figure-8 pos RMS cm median "
             "[min, max] | fig-8 crashes | evals to within 5 % (median) | search wall s |",
             "|---|---|---|---|---|---|---|---|---|"]
    order = sorted(table, key=lambda k: table[k]["best_cost_median"])
    for k in order:
        t = table[k]
        f8 = ("n/a" if t["figure8_pos_total_cm_median"] is None else
              f"{t['figure8_pos_total_cm_median']:.2f} [{t['figure8_pos_total_cm_min']:.2f}, "
              f"{t['figure8_pos_total_cm_max']:.2f}]")
        lines.append(f"| {k} | {len(t['seeds'])} | {t['best_cost_median']:.4f} | "
                     f"{t['best_cost_min']:.4f} | {t['best_cost_max']:.4f} | {f8} | "
                     f"{t['figure8_crashed']} | {t['evaluations_to_within_5pct_median']:.0f} | "
                     f"{t['wall_time_s_median']:.0f} |")
    with atomic_write(out / "benchmark.md") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return table


def _first_within(rec: dict[str, Any], tol: float) -> float:
    best = np.asarray(rec["iter_best_cost"], dtype=float)
    ev = np.asarray(rec["iter_evaluations"], dtype=float)
    k = int(np.argmax(best <= best[-1] * (1.0 + tol) + 1e-15))
    return float(ev[k])


def main(argv: list[str] | None = None) -> int:
    from quadsmc_gym.jobs.sweep import expand_grid, job_id, run_sweep

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--optimizers", nargs="+", default=list(OPTIMIZERS), choices=OPTIMIZERS)
    ap.add_argument("--controller", default="smc", choices=("smc", "pid"))
    ap.add_argument("--budget", type=int, default=5000, help="evaluations per run")
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0 .. n-1 per optimiser")
    ap.add_argument("--batch", type=int, default=50, help="PSO swarm / batch size")
    ap.add_argument("--hold-s", type=float, default=5.0)
    ap.add_argument("--plant", default="analytic", choices=("analytic", "mujoco"))
    ap.add_argument("--scenario", default="nominal")
    ap.add_argument("--trajectory", default="figure8", help="validation flight (or none)")
    ap.add_argument("--jobs", type=int, default=1, help="parallel runs (processes)")
    ap.add_argument("--out", default="runs/optimizer_benchmark")
    ap.add_argument("--quick", action="store_true",
                    help="smoke run: budget 40, 2 seeds, batch 10, 1 s hold, no validation")
    ap.add_argument("--report-only", action="store_true", help="only rebuild the table/plot")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.quick:
        args.budget, args.seeds, args.batch, args.hold_s, args.trajectory = 40, 2, 10, 1.0, "none"
    if args.budget < 1 or args.seeds < 1:
        print("error: --budget and --seeds must be >= 1", file=sys.stderr)
        return 2
    grid = {"optimizer": args.optimizers, "seed": list(range(args.seeds)),
            "controller": args.controller, "budget": args.budget, "batch": args.batch,
            "hold_s": args.hold_s, "plant": args.plant, "scenario": args.scenario,
            "trajectory": args.trajectory}
    specs = expand_grid(grid)
    ids = [job_id(s) for s in specs]
    out = Path(args.out)
    if not args.report_only:
        rep = run_sweep(specs, out, jobs=args.jobs, progress=not args.no_progress, grid=grid)
        print(f"{len(rep.computed)} computed, {len(rep.skipped)} already done, "
              f"{len(rep.failed)} failed, {rep.wall_time_s:.0f} s")
        for j, e in rep.failed.items():
            print(f"failed {j}: {e.strip().splitlines()[-1]}", file=sys.stderr)
    report(out, ids, args.budget, args.optimizers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
