"""The paper's two-stage (hybrid) tuning for both controllers, its transfer table and shipping.

Stage 1 is the PSO on the analytic model in the nominal step tests (the paper's "purely
mathematical model"; for the SMC the observer gains held at the paper's k_f = k_t = 5 /s); stage
2 fine-tunes axis by axis in the lab world's MuJoCo scene over the five scenarios
(:mod:`quadsmc_gym.tune.finetune`). Both stages price PWM chatter above 60 us. ::

    # 1. both stages, per controller (about 5 + 5 min each on this 2-core VM)
    quadsmc tune --controller smc --fix k_f=5 --fix k_t=5 --stage2 --out runs/hybrid/smc
    quadsmc tune --controller pid --init-gains baseline --stage2 --out runs/hybrid/pid

    # 2. the transfer table: baseline, stage 1, stage 2 on the step tests, analytic -> MuJoCo
    #    ideal -> MuJoCo lab, with the chatter and a held-out noise seed
    python experiments/hybrid_tuning.py transfer --runs runs/hybrid

    # 3. ship stage 1 as <controller>_pso_paper and stage 2 as <controller>_pso_hybrid
    #    (quadsmc_gym/data/gains/, each with .provenance.json and .md)
    python experiments/hybrid_tuning.py ship --runs runs/hybrid
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from quadsmc_gym.tune.finetune import FINETUNE_SCENARIOS
from quadsmc_gym.tune.objective import CONTROLLERS

REPO = Path(__file__).resolve().parents[1]
GAINS_DIR = REPO / "quadsmc_gym" / "data" / "gains"

CASES = ([("analytic", "ideal", "nominal", 0)]
         + [("mujoco", "ideal", s, 0) for s in FINETUNE_SCENARIOS]
         + [("mujoco", "lab", s, 0) for s in FINETUNE_SCENARIOS]
         + [("mujoco", "lab", s, 1) for s in FINETUNE_SCENARIOS])
"""(plant, world, scenario, noise seed): stage 1's objective, the same tests in MuJoCo in the
ideal world, stage 2's objective (the lab world, seed 0) and its held-out noise seed 1."""


def _sets(runs: Path, controller: str) -> dict[str, Any]:
    from quadsmc_gym.control import load_gains
    from quadsmc_gym.tune.result import TuneResult

    run = runs / controller
    stage1 = TuneResult.load(run).best_gains
    cls = type(stage1)
    return {"baseline": load_gains(controller, "baseline"), "stage 1": stage1,
            "stage 2": cls.load(run / "stage2" / "best_gains.json")}


def transfer_table(controller: str, sets: dict[str, Any]) -> dict[str, Any]:
    """Cost and chatter (us, mean over the four tests) of each set in each of :data:`CASES`."""
    from quadsmc_gym.tune.objective import StepObjective

    names = list(sets)
    batch = type(sets[names[0]]).stack([sets[n] for n in names])
    rows: dict[str, Any] = {}
    for plant, world, scenario, seed in CASES:
        obj = StepObjective(controller=controller, plant=plant, world=world, scenario=scenario,
                            seed=seed, drag="paper" if plant == "analytic" else "airspeed")
        sc = obj.evaluate_gains(batch)
        key = f"{plant}/{world}/{scenario}/seed{seed}"
        rows[key] = {n: {"cost": float(sc["cost"][i]),
                         "chatter_us": float(np.mean(sc["chatter_us"][i])),
                         "crashed": int(np.sum(sc["crashed"][i]))}
                     for i, n in enumerate(names)}
        print(f"  {controller} {key:36s} " + "  ".join(
            f"{n}={rows[key][n]['cost']:.3f}/{rows[key][n]['chatter_us']:.0f}us" for n in names),
            flush=True)
    return rows


def transfer_markdown(controller: str, rows: dict[str, Any]) -> list[str]:
    """The transfer table as markdown: cost (chatter us) per set and case, with group means."""
    names = list(next(iter(rows.values())))
    out = [f"| {controller.upper()}: case (plant / world / scenario / noise seed) | "
           + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    groups: dict[str, list[str]] = {}
    for key in rows:
        plant, world, _, seed = key.split("/")
        groups.setdefault(f"{plant} / {world} / {seed}", []).append(key)
    for key, v in rows.items():
        out.append(f"| {key} | " + " | ".join(
            f"{v[n]['cost']:.3f} ({v[n]['chatter_us']:.0f} us"
            + (f", {v[n]['crashed']} crashed" if v[n]["crashed"] else "") + ")"
            for n in names) + " |")
    for g, keys in groups.items():
        if len(keys) > 1:
            out.append(f"| **mean, {g}** | " + " | ".join(
                f"**{np.mean([rows[k][n]['cost'] for k in keys]):.3f}** "
                f"({np.mean([rows[k][n]['chatter_us'] for k in keys]):.0f} us)"
                for n in names) + " |")
    return out


def cmd_transfer(args: argparse.Namespace) -> None:
    from quadsmc_gym._io import atomic_write
    from quadsmc_gym.tune.result import provenance

    runs = Path(args.runs)
    for c in args.controller:
        rows = transfer_table(c, _sets(runs, c))
        doc = {"controller": c, "cases": rows, "provenance": provenance()}
        with atomic_write(runs / c / "transfer.json") as fh:
            json.dump(doc, fh, indent=2)
        with atomic_write(runs / c / "transfer.md") as fh:
            fh.write("\n".join(transfer_markdown(c, rows)) + "\n")
        print(f"wrote {runs / c / 'transfer.json'} and .md")


def _ship_one(dest: Path, gains: Any, title: str, facts: list[str], prov: dict[str, Any],
              table: list[str]) -> None:
    from quadsmc_gym.tune.result import atomic_write, sha256_file

    gains.save(dest, include_vehicle=False)
    back = type(gains).load(dest)  # round trip: every condition re-checked
    assert np.allclose(back.to_free(), gains.to_free())
    prov = {"file": dest.name, "sha256": sha256_file(dest), **prov}
    with atomic_write(dest.with_suffix(".provenance.json")) as fh:
        json.dump(prov, fh, indent=2, default=float)
    md = [f"# {dest.name}", "", title, "", *(f"* {f}" for f in facts),
          f"* sha256: `{prov['sha256']}`", ""]
    if table:
        md += ["## Transfer: step-test cost (chatter) of baseline, stage 1 and stage 2", "",
               "Cost: the step objective (`quadsmc_gym/tune/objective.py`, 1 = just "
               "acceptable, with the chatter term above 60 us); chatter: PWM chatter, us, mean "
               "over the four tests.", "", *table, ""]
    with atomic_write(dest.with_suffix(".md")) as fh:
        fh.write("\n".join(md))
    print(f"wrote {dest} (+ .provenance.json, .md)")


def cmd_ship(args: argparse.Namespace) -> None:
    from quadsmc_gym.tune.result import TuneResult

    runs = Path(args.runs)
    for c in args.controller:
        run = runs / c
        res = TuneResult.load(run)
        ft = json.loads((run / "stage2" / "finetune.json").read_text())
        tr_path = run / "transfer.json"
        transfer = json.loads(tr_path.read_text()) if tr_path.exists() else None
        table = transfer_markdown(c, transfer["cases"]) if transfer else []
        made_by = res.provenance.get("command")
        common = {"controller": c, "made_by": made_by,
                  "git_revision": res.provenance.get("git_revision"),
                  "git_modified": res.provenance.get("git_modified"),
                  "transfer": transfer, "versions": res.provenance}
        s = res.settings
        _ship_one(GAINS_DIR / f"{c}_pso_paper.json", res.best_gains,
                  f"Stage 1 of the hybrid tuning: {c.upper()} gains by PSO on the analytic "
                  "model, nominal step tests, the paper's K1 drag: the paper's stage 1 with one "
                  "addition, PWM chatter above 60 us priced (the paper's score is ITAE, "
                  "overshoot, undershoot and settling time only).",
                  [f"made by: `{made_by}` (stage 1 of it)",
                   f"git revision: `{common['git_revision']}`",
                   f"{s['n_particles']} particles x {s['iters']} iterations, seed {s['seed']}; "
                   f"best cost {res.best_cost:.4f}; wall time {res.wall_time_s:.0f} s",
                   f"held fixed: `{json.dumps(s['space']['fixed'])}`; chatter limit "
                   f"{s['objective'].get('chatter_limit_us')} us"],
                  {**common, "stage": 1, "settings": s, "best_cost": res.best_cost,
                   "evaluations": res.evaluations, "wall_time_s": res.wall_time_s}, table)
        cls = type(res.best_gains)
        blocks = "; ".join(f"{b['axis']} {b['cost_before']:.3f} -> {b['cost_after']:.3f}"
                           + ("" if b.get("kept", True) else f" (kept out: {b['why']})")
                           for b in ft["blocks"])
        st = ft["settings"]
        _ship_one(GAINS_DIR / f"{c}_pso_hybrid.json", cls.load(run / "stage2" / "best_gains.json"),
                  f"Stage 2 of the hybrid tuning: the stage-1 {c.upper()} gains fine-tuned axis "
                  "by axis in the lab world's MuJoCo scene over the five scenarios, each axis's "
                  "change kept only where the paper's trajectories on two noise seeds do not get "
                  "worse (`quadsmc_gym/tune/finetune.py`, TrajectoryGate). The package default.",
                  [f"made by: `{made_by}`", f"git revision: `{common['git_revision']}`",
                   f"stage-2 cost {ft['start_cost']:.4f} -> {ft['best_cost']:.4f}: {blocks}"
                   + ("; the gate kept no change, so this set is stage 1's (pso_paper) value "
                      "for value" if not any(b.get("kept", True) and b["cost_after"]
                                             < b["cost_before"] for b in ft["blocks"]) else ""),
                   f"each axis {st['particles']} particles x {st['iters']} iterations "
                   f"(particle 0: the current set), {st['rounds']} rounds, PSO seed "
                   f"{st['seed']} + block index"],
                  {**common, "stage": 2, "finetune": ft}, table)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="step", required=True)
    for name in ("transfer", "ship"):
        p = sub.add_parser(name)
        p.add_argument("--runs", default="runs/hybrid",
                       help="the directory holding <controller>/ from `quadsmc tune --stage2`")
        p.add_argument("--controller", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    args = ap.parse_args(argv)
    {"transfer": cmd_transfer, "ship": cmd_ship}[args.step](args)


if __name__ == "__main__":
    main()
