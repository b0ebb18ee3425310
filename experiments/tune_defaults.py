"""Make the shipped single-stage ``pso`` gains and measure how they transfer (issue 6).

The paper's two-stage sets (``pso_paper``, ``pso_hybrid``) are made by ``quadsmc tune
--stage2`` and shipped by ``experiments/hybrid_tuning.py``. Three steps, each its own command
(the run takes minutes; run it in the background)::

    # 1. the paper-sized PSO (50 particles x 100 iterations) on the analytic plant, drag on
    #    airspeed (as MuJoCo), mean cost over nominal and wind_weight -> <controller>_pso
    python experiments/tune_defaults.py run --controller smc --seed 0 \
        --scenario nominal,wind_weight --drag airspeed --out runs/ship_robust
    python experiments/tune_defaults.py run --controller pid --seed 0 --init baseline \
        --scenario nominal,wind_weight --drag airspeed --out runs/ship_robust

    # 2. transfer: baseline vs tuned gains on the objective (analytic, held-out noise seeds,
    #    MuJoCo nominal / wind / payload) and on figure-eight rollouts (MuJoCo, S500FlightEnv)
    python experiments/tune_defaults.py transfer --controller smc --out runs/ship_robust

    # 3. copy the best gains into quadsmc_gym/data/gains/<name>.json with their provenance
    #    (<name>.provenance.json and .md: command, seed, git revision, the cost re-evaluated
    #    with the code checked out now, transfer numbers)
    python experiments/tune_defaults.py ship --controller smc --out runs/ship_robust

The shipped ``pso`` files were made before the objective priced PWM chatter (issue 15); a run
now includes the chatter term (0 below 60 us), so it may end elsewhere. The PID needs ``--init
baseline`` (particle 0 at the PX4 defaults): from a uniform start, seed 0 found nothing better
than 0.83 in 100 iterations (most random PID gain sets crash), against 0.36 for the PX4
defaults. Everything is written under ``--out`` except the shipped files.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
GAINS_DIR = REPO / "quadsmc_gym" / "data" / "gains"


def _run_dir(out: Path, controller: str, seed: int) -> Path:
    return out / f"{controller}_seed{seed}"


def cmd_run(args: argparse.Namespace) -> None:
    from quadsmc_gym.tune.pso import run_pso

    command = "python " + " ".join(shlex.quote(a) for a in
                                   [str(Path(sys.argv[0]).as_posix()), *sys.argv[1:]])
    out = _run_dir(Path(args.out), args.controller, args.seed)
    scen = [s for s in args.scenario.split(",") if s]
    res = run_pso(args.controller, n_particles=args.particles, iters=args.iters,
                  plant=args.plant, scenario=scen if len(scen) > 1 else scen[0], seed=args.seed,
                  objective_kwargs={"drag": args.drag},
                  workers=args.workers, init=args.init, progress=not args.no_progress,
                  out_dir=out, command=command)
    s = res.summary()
    print(json.dumps(s, indent=2))
    print(f"wrote {out}")


# ---------------------------------------------------------------------- transfer
def _objective_table(controller: str, gains: dict[str, Any], quick: bool) -> dict[str, Any]:
    from quadsmc_gym.tune.objective import StepObjective

    rows: dict[str, Any] = {}
    cls = type(next(iter(gains.values())))
    batch = cls.stack(list(gains.values()))
    cases = [("analytic", "nominal", 0)]
    cases += [("analytic", "nominal", s) for s in (1, 2, 3, 4, 5)]
    cases += [("analytic", "wind_weight", 0)]
    cases += [("mujoco", "nominal", 0), ("mujoco", "wind", 0), ("mujoco", "weight_cm", 0),
              ("mujoco", "wind_weight", 0)]
    if quick:
        cases = cases[:1] + cases[-1:]
    for plant, scenario, seed in cases:
        t0 = time.perf_counter()
        obj = StepObjective(controller=controller, plant=plant, scenario=scenario, seed=seed)
        sc = obj.evaluate_gains(batch)
        key = f"{plant}/{scenario}/seed{seed}"
        rows[key] = {nm: {"cost": float(sc["cost"][i]),
                          "test_cost": sc["test_cost"][i].tolist(),
                          "crashed": sc["crashed"][i].tolist()}
                     for i, nm in enumerate(gains)}
        print(f"  objective {key:32s} " + "  ".join(
            f"{nm}={rows[key][nm]['cost']:.4f}" for nm in gains)
            + f"   ({time.perf_counter() - t0:.0f} s)", flush=True)
    return rows


def _figure8_table(controller: str, gains: dict[str, Any], quick: bool) -> dict[str, Any]:
    import gymnasium as gym

    import quadsmc_gym  # noqa: F401  (registers the env ids)
    from quadsmc_gym.control import PIDController, SMCController
    from quadsmc_gym.flightlog import rollout

    rows: dict[str, Any] = {}
    cases = [("mujoco", "nominal"), ("mujoco", "wind"), ("mujoco", "weight_cm"),
             ("mujoco", "wind_weight"), ("analytic", "nominal")]
    if quick:
        cases = cases[3:4]
    for backend, scenario in cases:
        key = f"{backend}/{scenario}"
        rows[key] = {}
        for nm, g in gains.items():
            t0 = time.perf_counter()
            env = gym.make("quadsmc_gym/S500Figure8-v0", backend=backend, scenario=scenario)
            ctrl = SMCController(gains=g) if controller == "smc" else PIDController(gains=g)
            log = rollout(env, ctrl, seed=0)
            ph = env.unwrapped.trajectory.phase("figure8")
            env.close()
            m_all = log.metrics()
            m = log.metrics(window=(ph.t_start, ph.t_end))
            rows[key][nm] = {"figure8_phase": m, "whole_flight": m_all}
            print(f"  figure8 {key:24s} {nm:10s} pos_total {m['pos_total_cm']:.2f} cm  "
                  f"att_total {m['att_total_deg']:.2f} deg  crashed {m['crashed']:.0f}  "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
    return rows


def _load_pair(args: argparse.Namespace) -> dict[str, Any]:
    from quadsmc_gym.control import load_gains
    from quadsmc_gym.tune.result import TuneResult

    res = TuneResult.load(_run_dir(Path(args.out), args.controller, args.seed))
    # "default" in this script's tables is the untuned baseline the PSO started from
    default = load_gains(args.controller, "baseline")
    return {"default": default, "pso": res.best_gains}


def cmd_transfer(args: argparse.Namespace) -> None:
    gains = _load_pair(args)
    print(f"transfer of {args.controller} gains (default vs PSO seed {args.seed})", flush=True)
    doc = {"controller": args.controller, "seed": args.seed,
           "objective": _objective_table(args.controller, gains, args.quick),
           "figure8": {} if args.no_figure8 else _figure8_table(args.controller, gains,
                                                                  args.quick)}
    from quadsmc_gym.tune.result import atomic_write, provenance

    doc["provenance"] = provenance()
    path = _run_dir(Path(args.out), args.controller, args.seed) / "transfer.json"
    with atomic_write(path) as fh:
        json.dump(doc, fh, indent=2, default=float)
    print(f"wrote {path}")


# ---------------------------------------------------------------------- ship
def cmd_ship(args: argparse.Namespace) -> None:
    from quadsmc_gym.tune.result import TuneResult, atomic_write, sha256_file

    run = _run_dir(Path(args.out), args.controller, args.seed)
    res = TuneResult.load(run)
    dest = GAINS_DIR / f"{args.name or args.controller + '_pso'}.json"
    res.best_gains.save(dest, include_vehicle=False)
    cls = type(res.best_gains)
    back = cls.load(dest)  # round trip: every condition re-checked
    assert np.allclose(back.to_free(), res.best_gains.to_free())
    # re-evaluate the shipped set on the recorded objective with the code checked out now
    from quadsmc_gym.tune.objective import StepObjective
    from quadsmc_gym.tune.result import git_revision

    spec = dict(res.settings["objective"])
    if spec.get("kind") == "mixed":
        from quadsmc_gym.tune.objective import MixedObjective

        def build(c: dict) -> StepObjective:
            c = {k: v for k, v in c.items() if k != "kind"}
            c["tests"] = tuple(c["tests"])
            return StepObjective(**c)

        obj: Any = MixedObjective([build(c) for c in spec["components"]], spec["weights"])
    else:
        spec.pop("kind", None)
        spec["tests"] = tuple(spec["tests"])
        obj = StepObjective(**spec)
    again = float(obj.evaluate_gains(back)["cost"][0])
    reproduced = {"git_revision": git_revision(), "cost": again,
                  "identical": again == res.best_cost,
                  "abs_difference": abs(again - res.best_cost)}
    print(f"re-evaluated at {reproduced['git_revision']}: {again!r} vs {res.best_cost!r} "
          f"(difference {reproduced['abs_difference']:.3g})")
    transfer_path = run / "transfer.json"
    transfer = json.loads(transfer_path.read_text()) if transfer_path.exists() else None
    prov = {"file": dest.name, "sha256": sha256_file(dest), "controller": args.controller,
            "made_by": res.provenance.get("command"),
            "git_revision": res.provenance.get("git_revision"),
            "git_modified": res.provenance.get("git_modified"),
            "seed": res.settings.get("seed"), "settings": res.settings,
            "best_cost": res.best_cost, "evaluations": res.evaluations,
            "wall_time_s": res.wall_time_s,
            "level_out_iteration_1pct": res.level_out_iteration(0.01),
            "level_out_iteration_5pct": res.level_out_iteration(0.05),
            "best_cost_at_iteration_20": float(res.history["iter_best_cost"][
                min(19, res.iterations - 1)]),
            "reproduced": reproduced, "transfer": transfer, "versions": res.provenance}
    with atomic_write(dest.with_suffix(".provenance.json")) as fh:
        json.dump(prov, fh, indent=2, default=float)
    md = [f"# {dest.name}", "",
          f"PSO-tuned {args.controller.upper()} gains (stability conditions hold by "
          "construction; `SMCGains.load` / `PIDGains.load` re-check them).", "",
          f"* made by: `{prov['made_by']}`",
          f"* git revision: `{prov['git_revision']}` (modified files that ran, by git blob: "
          f"`{json.dumps(prov['git_modified'])}`)",
          f"* re-evaluated on the same objective at `{reproduced['git_revision']}`: cost "
          f"{reproduced['cost']!r} ("
          + ("bit-identical" if reproduced["identical"] else
             f"differs by {reproduced['abs_difference']:.2g}") + ")",
          f"* seed: {prov['seed']}; {res.settings.get('n_particles')} particles x "
          f"{res.settings.get('iters')} iterations = {res.evaluations} evaluations; "
          f"wall time {res.wall_time_s:.0f} s",
          f"* objective: `{json.dumps(res.settings.get('objective'))}`",
          f"* best cost {res.best_cost:.4f}; best at iteration 20: "
          f"{prov['best_cost_at_iteration_20']:.4f}; within 1 % of the final best from "
          f"iteration {prov['level_out_iteration_1pct']}, within 5 % from "
          f"{prov['level_out_iteration_5pct']}",
          f"* sha256: `{prov['sha256']}`", ""]
    if transfer:
        md += ["## Transfer (baseline -> PSO)", "", "| case | baseline | PSO |", "|---|---|---|"]
        for k, v in transfer["objective"].items():
            md.append(f"| objective {k} | {v['default']['cost']:.4f} | {v['pso']['cost']:.4f} |")
        for k, v in transfer.get("figure8", {}).items():
            d, p = v["default"]["figure8_phase"], v["pso"]["figure8_phase"]
            md.append(f"| figure eight {k}: pos RMS cm / att RMS deg / crashed | "
                      f"{d['pos_total_cm']:.2f} / {d['att_total_deg']:.2f} / {d['crashed']:.0f} "
                      f"| {p['pos_total_cm']:.2f} / {p['att_total_deg']:.2f} / "
                      f"{p['crashed']:.0f} |")
        md.append("")
    with atomic_write(dest.with_suffix(".md")) as fh:
        fh.write("\n".join(md))
    print(f"wrote {dest} (+ .provenance.json, .md)")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="step", required=True)
    for name in ("run", "transfer", "ship"):
        p = sub.add_parser(name)
        p.add_argument("--controller", choices=("smc", "pid"), required=True)
        p.add_argument("--seed", type=int, default=0, help="PSO seed (default 0)")
        p.add_argument("--out", default="runs/tune_defaults", help="output root")
        if name == "run":
            p.add_argument("--particles", type=int, default=50)
            p.add_argument("--iters", type=int, default=100)
            p.add_argument("--plant", default="analytic", choices=("analytic", "mujoco"))
            p.add_argument("--scenario", default="nominal",
                           help="comma-separated: mean cost over the scenarios")
            p.add_argument("--drag", default="paper", choices=("paper", "airspeed"))
            p.add_argument("--workers", type=int, default=1)
            p.add_argument("--init", choices=("random", "default", "baseline"), default="random",
                           help="default / baseline: particle 0 at the package's default "
                                "(DEFAULT_GAIN_SET) / the untuned baseline gains")
            p.add_argument("--no-progress", action="store_true")
        if name == "ship":
            p.add_argument("--name", default=None,
                           help="gain file stem (default <controller>_pso)")
        if name == "transfer":
            p.add_argument("--quick", action="store_true", help="two objective cases, one "
                           "figure eight")
            p.add_argument("--no-figure8", action="store_true")
    args = ap.parse_args(argv)
    {"run": cmd_run, "transfer": cmd_transfer, "ship": cmd_ship}[args.step](args)


if __name__ == "__main__":
    main()
