"""``quadsmc compare``: fly controllers on one trajectory and scenarios, print the paper's table."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from quadsmc_gym._io import atomic_write, check_writable_dir, locked_dir
from quadsmc_gym.paper.runner import (
    CONTROLLER_NAMES,
    POLICY,
    TASK_IDS,
    Flight,
    PaperSettings,
    fly_all,
    load_policy,
)
from quadsmc_gym.paper.tables import AXES, metric_rows, summarize, write_rows_csv
from quadsmc_gym.world.scenarios import Scenario

__all__ = ["compare", "format_table"]


def format_table(summary: dict, trajectory: str, scenarios: Sequence[str],
                 controllers: Sequence[str]) -> str:
    """Plain-text table in the paper's layout: rows axis x controller, columns scenarios,
    cells ``mean ± std`` over seeds (cm, deg, us; the mean alone for one seed), every column
    aligned to its widest entry; the last rows are the PWM chatter (:func:`quadsmc_gym.metrics.
    pwm_chatter`)."""
    labels = [*AXES, ("pos_total", "pos total (cm)"), ("att_total", "att total (deg)"),
              ("pwm_chatter", "PWM chatter (us)")]
    body: list[tuple[str, str, list[str]]] = []
    for key, label in labels:
        metric = {"pos_total": "pos_total_cm", "att_total": "att_total_deg",
                  "pwm_chatter": "pwm_chatter_us"}.get(key, f"rms_{key}")
        for i, c in enumerate(controllers):
            cells = []
            for s in scenarios:
                d = summary.get((trajectory, s, c))
                if not d:
                    cells.append("n/a")
                else:
                    mean, std, n = d[metric]
                    cells.append(f"{mean:.2f}" if n < 2 else f"{mean:.2f} ± {std:.2f}")
            body.append((label if i == 0 else "", c.upper(), cells))
    w_label = max(len(lab) for _, lab in labels) + 2
    w_ctrl = max(len(c) for c in controllers) + 2
    widths = [max(len(s), *(len(row[2][j]) for row in body)) + 2
              for j, s in enumerate(scenarios)]
    lines = [" " * (w_label + w_ctrl) + "".join(f"{s:>{w}}"
                                                for s, w in zip(scenarios, widths, strict=True))]
    lines += [f"{lab:<{w_label}}{c:<{w_ctrl}}" + "".join(
        f"{x:>{w}}" for x, w in zip(cells, widths, strict=True)) for lab, c, cells in body]
    return "\n".join(lines)


def compare(trajectory: str, scenarios: Sequence[str | Scenario], controllers: Sequence[str],
            settings: PaperSettings, out: str | Path,
            progress: Callable[[int, int, str], None] | None = None,
            policy: str | Path | None = None) -> dict[str, Any]:
    """Fly every (scenario, controller, seed); write logs, CSV and JSON under ``out``.
    ``scenarios``: registered names or Scenario objects (e.g. from ``custom_scenario``);
    ``controllers``: ``smc``, ``pid`` and ``policy`` (the stable-baselines3 model file
    ``policy``, flown through the package's agent wrappers: :data:`~quadsmc_gym.paper.runner.
    POLICY`).

    Every flight flies in ``settings.world`` (:mod:`quadsmc_gym.world.lab`). ``out`` is
    checked before the first flight (:func:`~quadsmc_gym._io.check_writable_dir`: an OSError
    naming it) and held for the run (:func:`~quadsmc_gym._io.locked_dir`: a second run on it
    is refused with :class:`~quadsmc_gym._io.DirectoryBusyError`); every file is written
    atomically. Empty ``scenarios`` or ``controllers`` are a ValueError (they would overwrite
    an earlier run's table with an empty one).

    Returns ``rows``, ``summary``, ``table`` (text), ``flights`` (one sentence: how many were
    loaded from earlier logs, flown and re-flown, :meth:`~quadsmc_gym.paper.runner.FlightLogs.
    summary`) and ``world`` (the world's name).
    """
    if trajectory not in TASK_IDS or trajectory == "step":
        raise ValueError(f"unknown trajectory {trajectory!r}; allowed: hover, rectangle, figure8")
    from quadsmc_gym.world.scenarios import get_scenario

    if not scenarios or not controllers:
        raise ValueError(f"scenarios = {list(scenarios)!r}, controllers = {list(controllers)!r}"
                         "; allowed: at least one of each")
    for s in scenarios:
        get_scenario(s)  # clear error listing the known names
    for c in controllers:
        if c not in (*CONTROLLER_NAMES, POLICY):
            raise ValueError(f"unknown controller {c!r}; allowed: "
                             f"{', '.join((*CONTROLLER_NAMES, POLICY))}")
    if (POLICY in controllers) != (policy is not None):
        raise ValueError(f"the controller {POLICY!r} needs a policy file, and a policy file "
                         f"needs {POLICY!r} among the controllers")
    if policy is not None:
        load_policy(policy)  # a clear error now, not in every worker
    out = check_writable_dir(out)
    flights = [Flight(trajectory, s, c, seed, policy=str(policy) if c == POLICY else None)
               for s in scenarios for c in controllers for seed in settings.seed_list()]
    with locked_dir(out):
        logs = fly_all(flights, settings, out / "logs", progress=progress)
        rows = metric_rows(logs[f.name] for f in flights)
        write_rows_csv(rows, out / f"{trajectory}.csv")
        summary = summarize(rows)
        with atomic_write(out / f"{trajectory}_summary.json") as fh:
            json.dump({"|".join(k): v for k, v in summary.items()}, fh, indent=1)
    names = [s if isinstance(s, str) else s.name for s in scenarios]
    return {"rows": rows, "summary": summary,
            "table": format_table(summary, trajectory, names, controllers),
            "flights": logs.summary(), "world": settings.world_name}
