"""The ``quadsmc`` command line.

``quadsmc --help`` lists the sub-commands; each has its own ``--help``.

Exit status: 0 done; 2 bad input (a usage error, an option beyond its bound, an empty list, an
``--out`` that cannot take results or that another run holds), printed as one ``error:`` line
before any work; 1 an OSError while writing (a full disk: one line naming the path and the
reason); 130 interrupted (Ctrl-C; a second Ctrl-C stops the worker processes at once).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from quadsmc_gym.jobs.cli import MAX_WORKERS, HelpFormatter, add_world_option, claim_out, count
from quadsmc_gym.jobs.cli import error as _error
from quadsmc_gym.validation import arg_type, comma_list, finite_float, positive_int
from quadsmc_gym.world.lab import DEFAULT_WORLD

__all__ = ["LIMITS", "main"]

MAX_SEEDS = 100
"""Most seeds per cell of ``compare`` and ``paper`` (``--seeds``, ``--sensitivity-seeds``): the
paper flies 10; every log of a run is held in memory (a few MB each)."""
MAX_FLIGHT_S = 3600.0
"""Longest flight of ``hover`` and ``render`` (``--seconds``, ``--png-time``), s."""
MAX_FPS = 240.0
"""Highest video frame rate of ``render``, frames/s (the control rate, 250 Hz, caps it anyway)."""
MAX_WIDTH, MAX_HEIGHT = 3840, 2160
"""Largest ``render`` frame, pixels (4K UHD)."""
LIMITS: dict[str, int | float] = {"seeds": MAX_SEEDS, "workers": MAX_WORKERS,
                                  "flight_s": MAX_FLIGHT_S, "fps": MAX_FPS,
                                  "width": MAX_WIDTH, "height": MAX_HEIGHT}
"""The upper bound of every count, length and duration option of ``hover``, ``render``,
``compare`` and ``paper`` (``tune`` and ``sweep``: :data:`quadsmc_gym.jobs.cli.LIMITS`)."""

_POSITIVE = arg_type(float, finite_float, low=0.0, low_open=True)  # a finite number > 0
_NONNEG = arg_type(float, finite_float, low=0.0)                   # a finite number >= 0
_FLIGHT_S = arg_type(float, finite_float, low=0.0, low_open=True, high=MAX_FLIGHT_S)
_COUNT = count(MAX_WORKERS)                                        # worker processes
_SEEDS = count(MAX_SEEDS)                                          # seeds per cell
_SEED = arg_type(int, positive_int, minimum=0)                     # an integer >= 0
_QUICK_RENDER_S = 10.0  # render --quick: flight time, s
_TRAJECTORIES = ("hover", "rectangle", "figure8")  # compare --trajectory


def _cmd_info(args: argparse.Namespace) -> int:
    from quadsmc_gym.vehicle import S500, VehicleParams

    print(VehicleParams.describe())
    print(f"\nhover throttle m g / (4 Tmax) = {S500.hover_throttle:.4f}")
    return 0


def _cmd_hover(args: argparse.Namespace) -> int:
    """Open-loop hover at the hover throttle: the plant's equilibrium check."""
    from quadsmc_gym.vehicle import S500

    if args.backend == "mujoco":
        from quadsmc_gym.plant.mujoco_plant import MujocoPlant as PlantCls
    else:
        from quadsmc_gym.plant.analytic import AnalyticPlant as PlantCls
    plant = PlantCls(n=1)
    u = np.full((1, 4), S500.hover_throttle)
    start = np.array([[0.0, 0.0, -args.altitude]])
    try:
        state = plant.reset(seed=args.seed, pos=start, motors=u)
    except ValueError as exc:
        return _error(f"--altitude {args.altitude}: {exc}")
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


def _cmd_warmup(args: argparse.Namespace) -> int:
    """Compile (or load) every flight kernel now, with a progress bar."""
    from quadsmc_gym.warmup import warmup

    secs = warmup(progress=not args.quiet)
    print(f"flight kernels compiled or loaded from numba's cache in {secs:.1f} s")
    return 0


def _add_scenario_options(p: argparse.ArgumentParser) -> None:
    """The options that vary a named scenario (world.scenarios.custom_scenario)."""
    g = p.add_argument_group("scenario changes (applied to each --scenario)")
    g.add_argument("--payload", choices=("none", "cm", "offset"), default=None,
                   help="replace the scenario's payload: none, cm (under the CM) or offset "
                        "(under the right-rear leg)")
    g.add_argument("--payload-mass", type=_POSITIVE, default=None, metavar="KG",
                   help="ball mass, kg (paper: 0.1317; adds the centred ball if none)")
    g.add_argument("--payload-length", type=_POSITIVE, default=None, metavar="M",
                   help="string length, m (paper: 0.35)")
    g.add_argument("--fan-speed", type=_NONNEG, default=None, metavar="M/S",
                   help="fan jet speed at the hover point, m/s (paper: 9; 0: no fan; adds the "
                        "paper's fan if the scenario has none)")
    g.add_argument("--fan-position", default=None, metavar="X,Y,Z",
                   help="fan nozzle centre, world NED, m (paper: 0.9,0.345,-1.0)")


def _scenario(name: str, args: argparse.Namespace) -> object:
    """``name`` as given, or changed by the scenario options (ValueError on a bad one)."""
    keys = ("payload", "payload_mass", "payload_length", "fan_speed", "fan_position")
    if all(getattr(args, k, None) is None for k in keys):
        return name
    from quadsmc_gym.world.scenarios import custom_scenario

    pos = None
    if args.fan_position is not None:
        try:  # custom_scenario checks the numbers
            pos = [float(v) for v in args.fan_position.split(",")]
        except ValueError:
            raise ValueError(f"--fan-position {args.fan_position!r}; allowed: three numbers "
                             "X,Y,Z (m, world NED)") from None
    payload = True if args.payload is None else (None if args.payload == "none" else args.payload)
    return custom_scenario(name, payload=payload, payload_mass=args.payload_mass,
                           payload_length=args.payload_length, fan_speed=args.fan_speed,
                           fan_position=pos)


def _cmd_render(args: argparse.Namespace) -> int:
    """Fly a trajectory with a controller and write a PNG frame and an mp4 of the flight."""
    from pathlib import Path

    import gymnasium as gym

    from quadsmc_gym.envs.render import write_video
    from quadsmc_gym.trajectories import TRAJECTORY_NAMES

    if args.task not in TRAJECTORY_NAMES:
        return _error(f"--task {args.task!r}; allowed: {', '.join(TRAJECTORY_NAMES)}")
    env_id = {"hover": "S500Hover-v1", "rectangle": "S500Rectangle-v1",
              "figure8": "S500Figure8-v1", "step": "S500Step-v1"}[args.task]
    from quadsmc_gym.control.factory import make_controller

    try:
        scenario = _scenario(args.scenario, args)
    except ValueError as exc:
        return _error(str(exc))
    from quadsmc_gym._io import check_writable_dir, os_error_text

    out = Path(args.out)
    try:  # before the flight, not after it
        check_writable_dir(out)
    except OSError as exc:
        return _error(f"--out: {os_error_text(exc)}")
    try:
        env = gym.make(f"quadsmc_gym/{env_id}", scenario=scenario, backend=args.backend,
                       render_mode="rgb_array", render_size=(args.height, args.width),
                       world=args.world)
        ctrl = make_controller(args.controller)
    except ValueError as exc:
        return _error(str(exc))
    from quadsmc_gym.warmup import ensure_warm

    ensure_warm()
    from tqdm import tqdm

    from quadsmc_gym._io import atomic_write

    base = env.unwrapped
    env.reset(seed=args.seed)
    ctrl.reset(1)
    every = max(1, round(base.control_hz / args.fps))
    t_png = args.png_time
    t_end = (base.trajectory.duration if args.seconds is None else args.seconds)
    if args.quick:
        t_end = min(t_end, _QUICK_RENDER_S)
    flown = {"step": 0, "frames": 0, "png": None, "term": False, "info": {}}

    def fly() -> Any:
        """Fly, yielding the video's frames one by one (the writer streams them to ffmpeg,
        so memory does not grow with the flight)."""
        bar = tqdm(total=round(t_end, 2), desc="render", unit="s flown",
                   bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s flown "
                              "[{elapsed}<{remaining}]")
        done, step = False, 0
        while not done and step * base.dt_control < t_end:
            _, _, term, trunc, flown["info"] = env.step(ctrl.act(base.controller_observation)[0])
            step += 1
            flown["step"], flown["term"] = step, term
            done = term or trunc
            if step % every == 0:
                flown["frames"] += 1
                yield env.render()
                bar.n = min(round(step * base.dt_control, 2), bar.total)
                bar.refresh()
            if flown["png"] is None and step * base.dt_control >= t_png:
                flown["png"] = env.render()
        bar.close()
        if flown["png"] is None:
            flown["png"] = env.render()

    label = scenario if isinstance(scenario, str) else scenario.name  # type: ignore[attr-defined]
    stem = f"{args.task}_{label}_{args.controller}_{args.backend}".replace(",", "_")
    import imageio.v2 as imageio

    try:
        video = write_video(fly(), out / f"{stem}.mp4", fps=base.control_hz / every)
    except ValueError as exc:  # no frame: a flight shorter than one frame period
        return _error(f"{exc} (--fps {args.fps:g} over {t_end:g} s)")
    with atomic_write(out / f"{stem}.png", "wb") as fh:
        imageio.imwrite(fh, flown["png"], format="png")
    step, term, info = flown["step"], flown["term"], flown["info"]
    print(f"wrote {out / (stem + '.png')} and {video} ({flown['frames']} frames, "
          f"{step * base.dt_control:.1f} s flown{', ' + info['termination'] if term else ''})")
    return 0


def _progress_bar(desc: str):
    from tqdm import tqdm

    bar = None

    def update(done: int, total: int, name: str) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=desc, unit="flight")
        bar.n = done
        bar.set_postfix_str(name[-40:])
        bar.refresh()
        if done >= total:
            bar.close()
            bar = None  # a later fly_all (the sensitivity studies) opens its own bar

    return update


def _settings(args: argparse.Namespace) -> Any:
    from quadsmc_gym.paper.runner import PaperSettings

    seeds = args.seeds if args.seeds is not None else (2 if args.quick else args.full_seeds)
    return PaperSettings(quick=args.quick, backend=args.backend, seeds=seeds,
                         base_seed=args.seed, workers=args.workers,
                         gains=getattr(args, "gains", None) or PaperSettings().gains,
                         world=args.world,
                         sensitivity=not getattr(args, "no_sensitivity", False),
                         sensitivity_seeds=getattr(args, "sensitivity_seeds", 10))


def _cmd_compare(args: argparse.Namespace) -> int:
    from quadsmc_gym.paper.compare import compare
    from quadsmc_gym.paper.runner import CONTROLLER_NAMES, POLICY
    from quadsmc_gym.world.scenarios import list_scenarios

    try:
        if args.trajectory not in _TRAJECTORIES:
            raise ValueError(f"--trajectory {args.trajectory!r}; allowed: "
                             f"{', '.join(_TRAJECTORIES)}")
        controllers = comma_list("--controllers", args.controllers, (*CONTROLLER_NAMES, POLICY))
        if args.policy is not None and POLICY not in controllers:
            controllers.append(POLICY)
        scenarios = [_scenario(s, args)
                     for s in comma_list("--scenario", args.scenario, list_scenarios())]
        settings = _settings(args)
    except ValueError as exc:
        return _error(str(exc))
    res = _held(args.out, lambda: compare(args.trajectory, scenarios, controllers, settings,
                                          args.out, progress=_progress_bar("compare"),
                                          policy=args.policy))
    if isinstance(res, int):
        return res
    print(f"RMS error, {args.trajectory} ({args.backend}, world {res['world']}, "
          f"{len(settings.seed_list())} seed(s), mean ± std):")
    print(res["table"])
    print(res["flights"])
    print(f"wrote {args.out}/{args.trajectory}.csv, {args.trajectory}_summary.json and logs/")
    return 0


def _held(out: Any, work: Callable[[], Any]) -> Any:
    """``work()`` with ``out`` claimed for this run (one run per ``--out``; before the warm-up
    and any flight) and the kernels warm: its result, or the exit status of a refused claim or
    of the ValueError it raised (one ``error:`` line)."""
    with contextlib.ExitStack() as stack:
        refused = claim_out(out, stack)
        if refused is not None:
            return refused
        from quadsmc_gym.warmup import ensure_warm

        ensure_warm()
        try:
            return work()
        except ValueError as exc:
            return _error(str(exc))


def _cmd_paper(args: argparse.Namespace) -> int:
    from quadsmc_gym.paper.run import run_paper

    cmd = "quadsmc " + " ".join(sys.argv[1:]) if sys.argv[0].endswith("quadsmc") else None
    try:
        settings = _settings(args)
    except ValueError as exc:
        return _error(str(exc))
    path = _held(args.out, lambda: run_paper(
        args.out, settings, progress=_progress_bar("paper"),
        command=cmd or f"quadsmc paper{' --quick' if args.quick else ''}"))
    if isinstance(path, int):
        return path
    print(f"wrote {path}")
    text = path.read_text()
    claims = text.split("## Claims", 1)[1].split("## Tables", 1)[0].strip()
    print(claims)
    return 0


def _add_run_options(p: argparse.ArgumentParser, seeds: int, quick_help: str) -> None:
    p.add_argument("--quick", action="store_true", help=quick_help)
    p.add_argument("--seeds", type=_SEEDS, default=None,
                   help=f"seeds per cell, 1 to {MAX_SEEDS} (default {seeds}; 2 with --quick)")
    p.set_defaults(full_seeds=seeds)
    p.add_argument("--seed", type=_SEED, default=0, help="first seed (default 0)")
    p.add_argument("--backend", choices=("mujoco", "analytic"), default="mujoco")
    p.add_argument("--workers", type=_COUNT, default=None,
                   help=f"processes, 1 to {MAX_WORKERS} (default: omit it for all CPUs)")
    from quadsmc_gym.control import DEFAULT_GAIN_SET, GAIN_SETS

    p.add_argument("--gains", choices=tuple(GAIN_SETS), default=DEFAULT_GAIN_SET,
                   help="shipped gain set both controllers fly (compare; in paper, the "
                        "extension protocol beside the paper's own): paper (the two-stage SMC "
                        "against PX4's default PID), pso_hybrid (both stages for both), "
                        "pso_paper (stage 1 alone), pso (single-stage, tuned with wind and "
                        "payload), baseline (untuned)")
    add_world_option(p, DEFAULT_WORLD, "every flight flies")


def _subcommand(sub: Any, name: str, **kwargs: Any) -> argparse.ArgumentParser:
    """A sub-command's parser, its help listing each default once (:class:`HelpFormatter`)."""
    return sub.add_parser(name, formatter_class=HelpFormatter, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="quadsmc",
        description="SMC + disturbance observer quadcopter (Jing et al., Drones 2023): "
                    "plants, controllers, experiments.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = _subcommand(sub, "info", help="print the S500 parameters (Table 1 and assumptions)")
    p.set_defaults(func=_cmd_info)

    p = _subcommand(sub, "warmup", help="compile the flight kernels once after an install "
                                      "(the other commands do it on their first run)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_warmup)

    p = _subcommand(sub, "hover", help="open-loop hover at the hover throttle; prints the drift")
    p.add_argument("--backend", choices=("mujoco", "analytic"), default="mujoco")
    p.add_argument("--seconds", type=_FLIGHT_S, default=10.0,
                   help=f"flight time, s (> 0, at most {MAX_FLIGHT_S:g}; default 10)")
    p.add_argument("--altitude", type=_POSITIVE, default=1.0,
                   help="start altitude, m (default 1; inside the chamber)")
    p.add_argument("--seed", type=_SEED, default=0)
    p.add_argument("--json", action="store_true", help="also print the result as JSON")
    p.set_defaults(func=_cmd_hover)

    p = _subcommand(sub, "render", help="fly a trajectory and write a PNG frame and an mp4")
    p.add_argument("--task", default="figure8", choices=("hover", "rectangle", "figure8", "step"))
    p.add_argument("--scenario", default="weight_offset")
    p.add_argument("--controller", default="smc", choices=("smc", "pid"))
    p.add_argument("--backend", default="mujoco", choices=("mujoco", "analytic"))
    p.add_argument("--seconds", type=_FLIGHT_S, default=None,
                   help=f"flight time, s (> 0, at most {MAX_FLIGHT_S:g}; default: all)")
    p.add_argument("--fps", type=arg_type(float, finite_float, low=0.0, low_open=True,
                                          high=MAX_FPS), default=25.0,
                   help=f"video frames per second (> 0, at most {MAX_FPS:g})")
    p.add_argument("--png-time", type=arg_type(float, finite_float, low=0.0, high=MAX_FLIGHT_S),
                   default=20.0, help=f"time of the PNG frame, s (0 to {MAX_FLIGHT_S:g})")
    p.add_argument("--width", type=count(MAX_WIDTH, 16), default=640,
                   help=f"pixels, 16 to {MAX_WIDTH}")
    p.add_argument("--height", type=count(MAX_HEIGHT, 16), default=480,
                   help=f"pixels, 16 to {MAX_HEIGHT}")
    p.add_argument("--seed", type=_SEED, default=0)
    p.add_argument("--out", default="runs/render")
    p.add_argument("--quick", action="store_true",
                   help=f"the first {_QUICK_RENDER_S:g} s of the flight only")
    add_world_option(p, DEFAULT_WORLD, "the flight flies")
    _add_scenario_options(p)
    p.set_defaults(func=_cmd_render)

    p = _subcommand(sub, "compare", help="fly SMC and PID on a trajectory; print the paper's table")
    p.add_argument("--trajectory", default="hover", help=", ".join(_TRAJECTORIES))
    p.add_argument("--scenario", default="nominal",
                   help="comma-separated scenarios, each once (nominal, weight_cm, "
                        "weight_offset, wind, wind_weight)")
    p.add_argument("--controllers", default="smc,pid",
                   help="comma-separated, each once: smc, pid, policy (with --policy)")
    p.add_argument("--policy", default=None, metavar="MODEL.zip",
                   help="also fly this stable-baselines3 model (trained on FlatObservation + "
                        "SymmetricAction, e.g. by experiments/train_ppo_hover.py)")
    p.add_argument("--out", default="runs/compare")
    _add_run_options(p, 1, "shorter flights without take-off/landing")
    _add_scenario_options(p)
    p.set_defaults(full_seeds=1)
    p.set_defaults(func=_cmd_compare)

    from quadsmc_gym.jobs.cli import add_sweep_parser, add_tune_parser

    add_tune_parser(sub)
    add_sweep_parser(sub)

    p = _subcommand(sub, "paper", help="regenerate section 4: Tables 2-4, figures, REPORT.md")
    p.add_argument("--out", default="runs/paper")
    _add_run_options(p, 10, "2 seeds, shorter flights, one point per sensitivity study "
                            "(about 25 s on 2 cores)")
    p.add_argument("--sensitivity-seeds", type=_SEEDS, default=10, metavar="N",
                   help="seeds per point of the sensitivity studies (observer gain, fan "
                        f"speed, payload mass, jet offset, hover length), 10 to {MAX_SEEDS} "
                        "(default 10); --quick flies one point per study with --seeds seeds "
                        "instead")
    p.add_argument("--no-sensitivity", action="store_true",
                   help="skip the sensitivity studies (tables/sensitivity.*, "
                        "figures/sensitivity.png)")
    p.set_defaults(func=_cmd_paper)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``quadsmc ...``: parse ``argv`` (None: the command line) and run the sub-command;
    returns the exit status (module docstring)."""
    from quadsmc_gym.jobs.cli import run_command

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error (status 2, its message printed) or --help (0)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    return run_command(args, program=argv is None)


if __name__ == "__main__":
    sys.exit(main())
