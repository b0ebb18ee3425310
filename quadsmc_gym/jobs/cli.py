"""The ``quadsmc tune`` and ``quadsmc sweep`` sub-commands.

The main parser (:mod:`quadsmc_gym.cli`) registers them with::

    from quadsmc_gym.jobs.cli import add_sweep_parser, add_tune_parser
    add_tune_parser(sub)
    add_sweep_parser(sub)

Each sets ``func`` (returning the exit status: 0 success, 1 a sweep job failed, 2 bad input)
so that ``args.func(args)`` runs it. Standalone: ``python -m quadsmc_gym.jobs.cli tune ...``.

Bad input -- an unknown optimiser, a zero budget, a gain file that violates a stability
condition, an unreadable sweep file, an unreachable Dask scheduler, a count beyond its bound
(:data:`LIMITS`), an empty list, an ``--out`` that cannot take results or that another run is
writing into -- prints ``error: ...`` on stderr and returns 2 before anything is written. An
OSError while writing (a full disk) is one ``error:`` line naming the path and the reason, exit
status 1; Ctrl-C stops the workers and returns 130 (:func:`run_command`).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from quadsmc_gym._io import check_writable_dir, locked_dir, os_error_text
from quadsmc_gym.jobs.sweep import MAX_BATCH, MAX_BUDGET, MAX_HOLD_S, MAX_N_NOISE, MAX_TIMEOUT_S
from quadsmc_gym.validation import arg_type, comma_list, finite_float, positive_int
from quadsmc_gym.world.lab import WORLD_NAMES

__all__ = ["LIMITS", "MAX_WORKERS", "add_sweep_parser", "add_tune_parser", "add_world_option",
           "claim_out", "cmd_sweep", "cmd_tune", "count", "error", "main", "run_command"]

_OPTIMIZERS = ("pso", "cmaes", "de", "random", "ppo", "sac")
_SEED = arg_type(int, positive_int, minimum=0)                     # an integer >= 0

MAX_WORKERS = max(8, 2 * (os.cpu_count() or 1))
"""Most worker processes of any command (``--workers``, ``--jobs``, ``--dask-local``): two per
CPU, at least 8 (each worker holds its own MuJoCo model and numba code, a few hundred MB)."""
MAX_PARTICLES = 1000
MAX_ITERS = 10_000
MAX_STAGE2_ROUNDS = 100
LIMITS: dict[str, int | float] = {
    "workers": MAX_WORKERS, "particles": MAX_PARTICLES, "iters": MAX_ITERS,
    "budget": MAX_BUDGET, "batch": MAX_BATCH, "n_noise": MAX_N_NOISE, "hold_s": MAX_HOLD_S,
    "stage2_rounds": MAX_STAGE2_ROUNDS, "scheduler_timeout_s": MAX_TIMEOUT_S,
}
"""The upper bound of every count and duration option of ``tune`` and ``sweep`` (the ones of
``compare``, ``paper``, ``render`` and ``hover``: :mod:`quadsmc_gym.cli`). Chosen far above
what the paper needs (5000 evaluations per search) and below what would fill a machine's
memory or run for weeks; each is stated in the option's ``--help``."""


def count(maximum: int, minimum: int = 1) -> Any:
    """An ``argparse`` type: an integer in [minimum, maximum] (:func:`~quadsmc_gym.validation.
    positive_int`), refused with the bound named before anything is allocated."""
    return arg_type(int, positive_int, minimum=minimum, maximum=maximum)


_COUNT = count(MAX_WORKERS)  # worker processes
_HOLD = arg_type(float, finite_float, low=0.0, low_open=True, high=MAX_HOLD_S)


def _parse_options(items: Sequence[str] | None) -> dict[str, Any]:
    """``["c1=1.5", "strategy=best1bin"]`` -> dict (values parsed as JSON when possible)."""
    out: dict[str, Any] = {}
    for it in items or ():
        if "=" not in it:
            raise ValueError(f"--option {it!r} must look like key=value")
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = json.loads(v)
        except json.JSONDecodeError:
            out[k.strip()] = v
    return out


def error(msg: str) -> int:
    """Print ``error: msg`` on stderr (one line); return 2, the exit status of bad input."""
    print(f"error: {msg}", file=sys.stderr)
    return 2


def claim_out(out: str | os.PathLike, stack: contextlib.ExitStack,
              create: bool = True) -> int | None:
    """Before any work: check that ``--out`` can take results (:func:`~quadsmc_gym._io.
    check_writable_dir`) and hold its lock for the rest of ``stack`` (:func:`~quadsmc_gym._io.
    locked_dir`: a second run on the same ``--out`` is refused, naming the first one's process
    id). None if both hold, else the exit status of the ``error:`` line printed (2).
    ``create=False``: a missing ``--out`` is checked without making it, and not locked (the
    command locks it when it first writes)."""
    try:
        check_writable_dir(out, create=create or Path(out).exists())
        if create or Path(out).exists():
            stack.enter_context(locked_dir(out))
    except OSError as exc:
        return error(f"--out: {os_error_text(exc)}")
    return None


def run_command(args: argparse.Namespace, program: bool = False) -> int:
    """Run the parsed sub-command ``args.func(args)``; returns its exit status.

    An OSError that escapes it (a full disk, a file size limit, a folder removed under it)
    becomes one ``error:`` line naming the path and the reason, exit status 1. Ctrl-C kills
    every worker process at once (:func:`quadsmc_gym._pool.kill_all`) and returns 130.
    ``program``: the process is the ``quadsmc`` command itself; a further Ctrl-C while it
    stops then ends it with no clean-up.
    """
    if hasattr(signal, "SIGXFSZ"):  # past `ulimit -f` a write fails (EFBIG), not the process
        with contextlib.suppress(ValueError):  # not the main thread
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        if program:
            with contextlib.suppress(ValueError):
                signal.signal(signal.SIGINT, signal.SIG_DFL)
        from quadsmc_gym._pool import kill_all

        kill_all()
        print("interrupted", file=sys.stderr, flush=True)
        return 130
    except OSError as exc:
        print(f"error: {os_error_text(exc)}", file=sys.stderr)
        return 1


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Appends ``(default: X)`` to an option's help once: not where the help already says its
    default, and not for options without a value to show (None, False, help suppressed)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if ("default" in text or action.default in (None, False)
                or action.default is argparse.SUPPRESS):
            return text
        return super()._get_help_string(action) or text


def add_world_option(p: argparse.ArgumentParser | argparse._ArgumentGroup, default: str,
                     what: str, axis: bool = False) -> None:
    """``--world {lab,ideal}``: the world ``what`` flies in (``quadsmc_gym/world/lab.py``),
    ``default`` stated in the help. ``axis``: a sweep's grid axis (several values; unset, the
    sweep file's axis or the job default ``default`` holds)."""
    p.add_argument("--world", choices=WORLD_NAMES, default=None if axis else default,
                   nargs="+" if axis else None,
                   help=f"the world {what} in (default {default}): lab (the paper's chamber and "
                        "real vehicle) or ideal (the controllers' own model); see "
                        "quadsmc_gym/world/lab.py")


# ---------------------------------------------------------------------- tune
def _chatter_limit(text: str) -> float | None:
    """``--chatter-limit-us``: a number > 0 (us) or ``none``."""
    if text.strip().lower() == "none":
        return None
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number or 'none'") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be finite and > 0 (us), or 'none'")
    return v


def _parse_fixed(items: Sequence[str] | None) -> dict[str, Any]:
    """``["k_f=5", "k_t=[5,5,4]"]`` -> ``{"k_f": 5.0, "k_t": [5, 5, 4]}`` (``--fix``)."""
    out: dict[str, Any] = {}
    for it in items or ():
        name, eq, value = it.partition("=")
        if not eq or not name.strip():
            raise ValueError(f"--fix {it!r} must look like NAME=VALUE, e.g. k_f=5")
        try:
            out[name.strip()] = json.loads(value)
        except json.JSONDecodeError:
            raise ValueError(f"--fix {it!r}: {value!r} is not a number or a JSON list") from None
    return out


def add_tune_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``tune`` on an ``argparse`` sub-parsers object; returns its parser."""
    p = subparsers.add_parser(
        "tune", help="tune SMC/PID gains (PSO, CMA-ES, DE, random search, PPO, SAC) on the "
                     "step tests",
        description="Search the stability-constrained gains of the SMC or the PID on the "
                    "paper's step tests (X 0.5 m, Y 0.5 m, Z 0.3 m, yaw 90 deg) and write the "
                    "result (best_gains.json, history, convergence and step-response plots).",
        formatter_class=HelpFormatter)
    p.add_argument("--controller", choices=("smc", "pid"), default="smc")
    p.add_argument("--optimizer", default="pso",
                   help=f"one of {', '.join(_OPTIMIZERS)}")
    p.add_argument("--backend", "--plant", dest="plant", choices=("analytic", "mujoco"),
                   default="analytic",
                   help="analytic: the paper's mathematical model; mujoco: payload physics "
                        "(--plant: the former spelling)")
    p.add_argument("--scenario", default="nominal",
                   help="nominal, weight_cm, weight_offset, wind, wind_weight; comma-separated, "
                        "each once: the mean cost over them (robust tuning)")
    p.add_argument("--drag", choices=("paper", "airspeed"), default="paper",
                   help="analytic plant drag: paper (K1 on ground speed, wind has no effect) or "
                        "airspeed (as MuJoCo: the wind pushes)")
    p.add_argument("--seed", type=_SEED, default=0, help="optimiser seed")
    p.add_argument("--particles", type=count(MAX_PARTICLES), default=50,
                   help=f"PSO swarm size = batch of the other optimisers, 1 to {MAX_PARTICLES}")
    p.add_argument("--iters", type=count(MAX_ITERS), default=100,
                   help=f"PSO iterations, 1 to {MAX_ITERS} (particles x iters at most "
                        f"{MAX_BUDGET})")
    p.add_argument("--budget", type=count(MAX_BUDGET), default=None,
                   help=f"evaluations, 1 to {MAX_BUDGET} (default particles x iters = 5000)")
    p.add_argument("--workers", type=_COUNT, default=1,
                   help=f"evaluation processes, 1 to {MAX_WORKERS}")
    p.add_argument("--hold-s", type=_HOLD, default=5.0,
                   help=f"step-test hold, s (> 0, at most {MAX_HOLD_S:g})")
    from quadsmc_gym.tune.objective import TEST_AXES

    p.add_argument("--tests", nargs="+", default=list(TEST_AXES),
                   help=f"step axes of the objective, each once: {', '.join(TEST_AXES)}")
    p.add_argument("--n-noise", type=count(MAX_N_NOISE), default=1,
                   help=f"noise realisations per test, 1 to {MAX_N_NOISE}")
    p.add_argument("--objective-seed", type=_SEED, default=0,
                   help="noise seed of the objective")
    from quadsmc_gym.tune.batchflight import TUNING_WORLD
    from quadsmc_gym.tune.objective import CHATTER_LIMIT_US

    add_world_option(p, TUNING_WORLD, "the step tests and --validate fly")
    p.add_argument("--fix", action="append", metavar="NAME=VALUE",
                   help="hold a gain field fixed (repeatable), e.g. --fix k_f=5 --fix k_t=5: "
                        "the paper's observer gains (after A35, A38)")
    p.add_argument("--limits", default=None, metavar="NAME",
                   help="a narrower search box: 'px4' (pid only) searches the position, "
                        "velocity and attitude gains inside the ranges PX4 accepts "
                        "(quadsmc_gym.control.gains.PX4_PARAM_RANGES)")
    p.add_argument("--chatter-limit-us", type=_chatter_limit, default=CHATTER_LIMIT_US,
                   metavar="US",
                   help="PWM chatter limit of the objective, us ('none': no chatter term)")
    p.add_argument("--stage2", action="store_true",
                   help="the paper's second stage after the search: fine-tune axis by axis "
                        "(attitude, yaw, altitude, horizontal) in MuJoCo over the five "
                        "scenarios (quadsmc_gym/tune/finetune.py); written under OUT/stage2")
    p.add_argument("--stage2-world", choices=WORLD_NAMES, default="lab",
                   help="the world the fine-tuning flies in")
    p.add_argument("--stage2-particles", type=count(MAX_PARTICLES), default=12,
                   help=f"each axis's PSO swarm (particle 0: the current gains), 1 to "
                        f"{MAX_PARTICLES}")
    p.add_argument("--stage2-iters", type=count(MAX_ITERS), default=10,
                   help=f"each axis's PSO iterations, 1 to {MAX_ITERS}")
    p.add_argument("--stage2-rounds", type=count(MAX_STAGE2_ROUNDS), default=2,
                   help=f"how many times the fine-tuning walks the four axes, 1 to "
                        f"{MAX_STAGE2_ROUNDS}")
    p.add_argument("--gate-seeds", type=_SEED, nargs="+", default=[0, 1], metavar="SEED",
                   help="stage 2 keeps an axis's new gains only if they fly the paper's "
                        "trajectories on these noise seeds (at least two) no worse "
                        "(tune.finetune.TrajectoryGate); default 0 1")
    p.add_argument("--no-gate", action="store_true",
                   help="stage 2 without the trajectory gate (the step tests alone decide)")
    p.add_argument("--init-gains", default=None, metavar="FILE",
                   help="start from this gain file or shipped set (baseline, pso_paper, ...): "
                        "PSO particle 0, CMA-ES mean, ...")
    p.add_argument("--option", action="append", metavar="KEY=VALUE",
                   help="optimiser option (repeatable), e.g. c1=1.5, sigma0=0.2; the allowed "
                        "names per optimiser: tune.optimizers.OPTIMIZER_OPTIONS")
    p.add_argument("--validate", action="store_true",
                   help="fly the figure eight with the best gains and record the RMS errors")
    p.add_argument("--out", default=None,
                   help="output directory (default runs/tune/<controller>_<optimizer>_seed<seed>;"
                        " checked writable before the search)"),
    p.add_argument("--quick", action="store_true",
                   help="smoke run: 10 particles x 5 iterations, 2 s hold")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_tune)
    return p


def cmd_tune(args: argparse.Namespace) -> int:
    """Run ``quadsmc tune``; returns the exit status."""
    from quadsmc_gym.control import GAIN_SETS, PIDGains, SMCGains, load_gains

    try:
        if args.optimizer not in _OPTIMIZERS:
            raise ValueError(f"unknown optimizer {args.optimizer!r}; allowed: "
                             f"{', '.join(_OPTIMIZERS)}")
        particles, iters, hold = args.particles, args.iters, args.hold_s
        if args.quick:
            particles, iters, hold = 10, 5, 2.0
        if args.budget is None and particles * iters > MAX_BUDGET:
            raise ValueError(f"--particles {particles} x --iters {iters} = {particles * iters}"
                             f" evaluations; allowed: at most {MAX_BUDGET}")
        budget = args.budget if args.budget is not None else particles * iters
        from quadsmc_gym.tune.objective import TEST_AXES

        tests = comma_list("--tests", ",".join(args.tests), TEST_AXES)
        from quadsmc_gym.tune.optimizers import check_optimizer_options

        options = check_optimizer_options(args.optimizer, _parse_options(args.option))
        init = None
        if args.init_gains in GAIN_SETS:
            init = load_gains(args.controller, args.init_gains)
        elif args.init_gains is not None:
            cls = SMCGains if args.controller == "smc" else PIDGains
            try:
                init = cls.load(args.init_gains)
            except FileNotFoundError as exc:
                raise ValueError(f"gain file {args.init_gains} not found") from exc
            except (ValueError, OSError) as exc:  # OSError: a directory, no permission
                raise ValueError(f"gain file {args.init_gains} refused: {exc}") from exc
        from quadsmc_gym.tune.pso import make_objective
        from quadsmc_gym.world.scenarios import list_scenarios

        scen = comma_list("--scenario", args.scenario, list_scenarios())
        fixed = _parse_fixed(args.fix)
        obj = make_objective(args.controller, args.plant, scen if len(scen) > 1 else scen[0],
                             tests=tuple(tests), hold_s=hold, n_noise=args.n_noise,
                             seed=args.objective_seed, drag=args.drag, world=args.world,
                             fixed_gains=fixed, chatter_limit_us=args.chatter_limit_us,
                             gain_limits=args.limits)
        out = Path(args.out) if args.out else Path("runs/tune") / (
            f"{args.controller}_{args.optimizer}_seed{args.seed}")
    except ValueError as exc:
        return error(str(exc))
    with contextlib.ExitStack() as stack:
        # before the search, not after it (the result would be lost); one run per --out
        refused = claim_out(out, stack)
        if refused is not None:
            return refused
        return _tune(args, obj, out, particles, iters, budget, options, init, scen, fixed)


def _tune(args: argparse.Namespace, obj: Any, out: Path, particles: int, iters: int,
          budget: int, options: dict[str, Any], init: Any, scen: list[str],
          fixed: dict[str, Any]) -> int:
    """``quadsmc tune`` once its input is checked and ``out`` is held: search, save, report."""
    command = "quadsmc " + " ".join(sys.argv[1:]) if sys.argv else "quadsmc tune"
    from quadsmc_gym.warmup import ensure_warm

    ensure_warm()
    try:
        if args.optimizer == "pso" and args.budget is None:
            from quadsmc_gym.tune.pso import run_pso

            pso_kw = {k: options.pop(k) for k in ("bh_strategy", "velocity_clamp")
                      if k in options}
            res = run_pso(args.controller, n_particles=particles, iters=iters, seed=args.seed,
                          objective=obj, workers=args.workers, options=options or None,
                          init=init if init is not None else "random",
                          progress=not args.no_progress, command=command, **pso_kw)
        else:
            from quadsmc_gym.tune.optimizers import run_optimizer

            res = run_optimizer(args.optimizer, args.controller, budget=budget, seed=args.seed,
                                batch=particles, objective=obj, workers=args.workers,
                                options=options, initial_gains=init,
                                progress=not args.no_progress, command=command)
    except (ValueError, ImportError) as exc:
        return error(str(exc))
    if args.validate:
        from quadsmc_gym.tune.validation import TrackingValidation

        val = TrackingValidation(args.controller, plant=args.plant, scenario=scen[-1],
                                 seed=args.objective_seed, world=args.world)
        m = val.evaluate_gains(res.best_gains)
        res.extra["validation_figure8"] = {k: float(v[0]) for k, v in m.items()}
    from quadsmc_gym.tune.pso import _plot_objective

    res.save(out, plots=not args.no_plots, objective=_plot_objective(obj))
    summary = res.summary()
    if "validation_figure8" in res.extra:
        summary["validation_figure8"] = res.extra["validation_figure8"]
    if args.stage2:
        summary["stage2"] = _stage2(args, res.best_gains, fixed, out)
    print(json.dumps(summary, indent=2))
    print(f"wrote {out}")
    return 0


def _stage2(args: argparse.Namespace, start: Any, fixed: dict[str, Any], out: Path) -> dict:
    """``quadsmc tune --stage2``: fine-tune the search's best gains (tune.finetune)."""
    from quadsmc_gym.tune.finetune import (
        FINETUNE_SCENARIOS,
        TrajectoryGate,
        fine_tune,
        finetune_objective,
    )

    quick = args.quick
    obj = finetune_objective(args.controller, world=args.stage2_world,
                             scenarios=("nominal", "wind_weight") if quick else
                             FINETUNE_SCENARIOS,
                             hold_s=2.0 if quick else args.hold_s, seed=args.objective_seed,
                             chatter_limit_us=args.chatter_limit_us, fixed_gains=fixed,
                             gain_limits=args.limits)
    gate = None if args.no_gate else TrajectoryGate(args.controller, seeds=tuple(args.gate_seeds),
                                                    world=args.stage2_world)
    res = fine_tune(start, objective=obj, particles=4 if quick else args.stage2_particles,
                    iters=2 if quick else args.stage2_iters,
                    rounds=1 if quick else args.stage2_rounds, seed=args.seed,
                    workers=args.workers, out_dir=out / "stage2",
                    progress=not args.no_progress, gate=gate)
    return {"start_cost": res.start_cost, "best_cost": res.best_cost,
            "blocks": [{k: b[k] for k in ("round", "axis", "cost_before", "cost_after", "kept",
                                          "why")}
                       for b in res.blocks], "best_gains": str(out / "stage2" / "best_gains.json")}


# ---------------------------------------------------------------------- sweep
_QUICK = {"budget": 50, "batch": 10, "hold_s": 2.0}
"""``sweep --quick``: each job 50 evaluations in batches of 10 on 2 s step holds, no validation."""

_GRID_FLAGS = {  # flag dest -> (grid key, type)
    "controller": ("controller", str), "scenario": ("scenario", str),
    "trajectory": ("trajectory", str), "seed": ("seed", int), "optimizer": ("optimizer", str),
    "budget": ("budget", int), "batch": ("batch", int), "plant": ("plant", str),
    "hold_s": ("hold_s", float), "objective_seed": ("objective_seed", int),
    "n_noise": ("n_noise", int), "world": ("world", str),
}


def add_sweep_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``sweep`` on an ``argparse`` sub-parsers object; returns its parser."""
    p = subparsers.add_parser(
        "sweep", help="run a grid of tuning jobs (resumable; local processes or Dask)",
        description="Run the cartesian product of controllers x scenarios x validation "
                    "trajectories x seeds x optimiser settings, from a TOML/JSON sweep file "
                    "and/or flags (flags replace the file's axis). One JSON file per finished "
                    "job (named by the hash of its spec) plus results.csv; re-running skips "
                    "finished jobs and redoes corrupted ones.",
        formatter_class=HelpFormatter)
    p.add_argument("--config", default=None, metavar="FILE",
                   help="sweep file (.toml or .json) with a [grid] and an [options] table")
    p.add_argument("--out", default="runs/sweep", help="results store")
    g = p.add_argument_group("grid axes (each takes several values)")
    g.add_argument("--controller", nargs="+", help="smc, pid")
    g.add_argument("--scenario", nargs="+", help="scenario names")
    g.add_argument("--trajectory", nargs="+",
                   help="validation flight: figure8, rectangle, hover, none")
    g.add_argument("--seed", nargs="+", type=_SEED, help="optimiser seeds")
    g.add_argument("--optimizer", nargs="+", help=", ".join(_OPTIMIZERS))
    g.add_argument("--budget", nargs="+", type=count(MAX_BUDGET),
                   help=f"evaluations per job, 1 to {MAX_BUDGET}")
    g.add_argument("--batch", nargs="+", type=count(MAX_BATCH),
                   help=f"batch / swarm size, 1 to {MAX_BATCH}")
    g.add_argument("--backend", "--plant", dest="plant", nargs="+",
                   help="analytic, mujoco (--plant: the former spelling)")
    g.add_argument("--hold-s", nargs="+", type=_HOLD,
                   help=f"step-test hold, s (> 0, at most {MAX_HOLD_S:g})")
    g.add_argument("--objective-seed", nargs="+", type=_SEED, help="objective noise seeds")
    g.add_argument("--n-noise", nargs="+", type=count(MAX_N_NOISE),
                   help=f"noise realisations per test, 1 to {MAX_N_NOISE}")
    g.add_argument("--tests", nargs="+", help="step axes (one value: the list of axes)")
    from quadsmc_gym.jobs.sweep import JOB_DEFAULTS

    add_world_option(g, JOB_DEFAULTS["world"], "each job's search and validation fly", axis=True)
    g.add_argument("--option", action="append", metavar="KEY=VALUE",
                   help="optimiser option for every job (repeatable)")
    e = p.add_argument_group("execution")
    e.add_argument("--jobs", type=_COUNT, default=None,
                   help=f"local worker processes, 1 to {MAX_WORKERS} (default: one per CPU; "
                        "1: no pool)")
    e.add_argument("--dask-local", type=_COUNT, default=None, metavar="N",
                   help=f"run on a Dask LocalCluster of N worker processes, 1 to {MAX_WORKERS}")
    e.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on an existing Dask cluster")
    e.add_argument("--scheduler-timeout", type=float, default=10.0,
                   help=f"seconds to wait for the Dask scheduler (> 0, at most "
                        f"{MAX_TIMEOUT_S:g})")
    e.add_argument("--dry-run", action="store_true", help="list the jobs and exit")
    e.add_argument("--quick", action="store_true",
                   help="smoke run: each job 50 evaluations (batches of 10), 2 s step holds, "
                        "no validation flight")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    e.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=cmd_sweep)
    return p


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run ``quadsmc sweep``; returns the exit status."""
    from quadsmc_gym._io import DirectoryBusyError
    from quadsmc_gym.jobs.sweep import (
        check_timeout,
        expand_grid,
        job_id,
        load_sweep_file,
        run_sweep,
    )

    try:
        check_timeout(args.scheduler_timeout)
        doc = load_sweep_file(args.config) if args.config else {"grid": {}, "options": {}}
        grid = dict(doc["grid"])
        for dest, (key, _typ) in _GRID_FLAGS.items():
            v = getattr(args, dest, None)
            if v is not None:
                grid[key] = list(v)
        if args.tests is not None:
            grid["tests"] = list(args.tests)
        if args.quick:  # every job at smoke size, the rest of the grid as given
            grid.update(budget=[_QUICK["budget"]], batch=[_QUICK["batch"]],
                        hold_s=[_QUICK["hold_s"]], trajectory=["none"])
        options = dict(doc["options"])
        options.update(_parse_options(args.option))
        specs = expand_grid(grid, options)
        from quadsmc_gym.tune.optimizers import check_optimizer_options

        for spec in specs:  # each job's options against its optimiser, before any job runs
            check_optimizer_options(spec["optimizer"], spec.get("options"))
        if args.dask_local is not None and args.scheduler is not None:
            raise ValueError("give either --dask-local or --scheduler, not both")
    except ValueError as exc:
        return error(str(exc))
    if args.dry_run:
        for s in specs:
            print(job_id(s), json.dumps(s, sort_keys=True))
        print(f"{len(specs)} job(s)")
        return 0
    with contextlib.ExitStack() as stack:
        # before the warm-up and any job; one sweep per store. A new store is made (and
        # locked) by run_sweep only once the Dask scheduler, if any, answered
        refused = claim_out(args.out, stack, create=False)
        if refused is not None:
            return refused
        from quadsmc_gym.warmup import ensure_warm

        ensure_warm()
        try:
            rep = run_sweep(specs, args.out, jobs=args.jobs, dask_local=args.dask_local,
                            scheduler=args.scheduler, scheduler_timeout=args.scheduler_timeout,
                            progress=not args.no_progress, grid=grid)
        except (ValueError, ConnectionError, ImportError) as exc:
            return error(str(exc))
        except DirectoryBusyError as exc:  # a sweep that started meanwhile on a new store
            return error(f"--out: {exc}")
    d = rep.as_dict()
    if args.json:
        print(json.dumps(d, indent=2))
    else:
        print(f"sweep: {d['total']} jobs, {len(d['computed'])} computed, "
              f"{len(d['skipped'])} already done, {len(d['redone'])} redone (untrusted file), "
              f"{len(d['failed'])} failed; {d['wall_time_s']:.1f} s; results in {args.out}")
        for j, err in d["failed"].items():
            print(f"  failed {j}: {err.strip().splitlines()[-1] if err.strip() else ''}")
    return 1 if rep.failed else 0


def main(argv: Sequence[str] | None = None) -> int:
    """Standalone entry point: ``python -m quadsmc_gym.jobs.cli {tune,sweep} ...``."""
    ap = argparse.ArgumentParser(prog="quadsmc", description="quadsmc_gym tuning commands")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_tune_parser(sub)
    add_sweep_parser(sub)
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:  # a usage error (status 2, its message printed) or --help (0)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    return run_command(args, program=argv is None)


if __name__ == "__main__":
    sys.exit(main())
