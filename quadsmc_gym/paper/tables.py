"""Tables 2-4 of the paper, regenerated from flight logs and set beside the paper's numbers.

The paper's own values live in one data file, ``quadsmc_gym/data/paper_results.json`` (table,
section); nothing else here is typed by hand. RMS errors are taken over the manoeuvre phase of
each flight (after take-off and settling, before landing; ``FlightLog.meta["window"]``).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from quadsmc_gym._io import atomic_write
from quadsmc_gym.flightlog import FlightLog
from quadsmc_gym.paper.stats import interval_text

__all__ = ["AXES", "TABLES", "load_paper_results", "metric_rows", "summarize",
           "table_markdown", "write_rows_csv"]

TABLES = {
    "table2": ("hover", ("nominal", "weight_cm", "weight_offset", "wind", "wind_weight")),
    "table3": ("rectangle", ("nominal", "weight_cm", "weight_offset")),
    "table4": ("figure8", ("nominal", "weight_cm", "weight_offset")),
}
"""Table id -> (trajectory, scenarios in the paper's column order)."""

AXES = (("x_cm", "X (cm)"), ("y_cm", "Y (cm)"), ("z_cm", "Z (cm)"),
        ("roll_deg", "Roll (deg)"), ("pitch_deg", "Pitch (deg)"), ("yaw_deg", "Yaw (deg)"))
"""Axis keys of the paper data file and the table row labels."""

SCENARIO_LABELS = {"nominal": "Nominal", "weight_cm": "Weight CM",
                   "weight_offset": "Weight Offset", "wind": "Wind",
                   "wind_weight": "Wind and Weight"}


def load_paper_results() -> dict[str, Any]:
    """The paper's numbers (Tables 2-4, observer readings, claims)."""
    text = (resources.files("quadsmc_gym") / "data" / "paper_results.json").read_text()
    return json.loads(text)


def metric_rows(logs: Iterable[FlightLog]) -> list[dict[str, Any]]:
    """One tidy row per flight: trajectory, scenario, controller, mixer, world (its name; None
    for a log that did not record it), seed and the table metrics."""
    rows = []
    for log in logs:
        m = log.meta
        window = tuple(m["window"]) if m.get("window") else None
        met = log.metrics(window=window)
        rows.append({"flight": m.get("flight"), "trajectory": m["task"],
                     "scenario": m["scenario"], "controller": m["controller_name"],
                     "mixer": m.get("mixer", "improved"),
                     "world": (log.world or {}).get("name"), "seed": m["seed"], **met})
    return rows


def write_rows_csv(rows: list[dict[str, Any]], path: str | Path) -> Path:
    """Write tidy rows to CSV (atomically)."""
    path = Path(path)
    keys = list(rows[0]) if rows else []
    with atomic_write(path) as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    return path


def summarize(rows: Iterable[Mapping[str, Any]]) -> dict[tuple[str, str, str], dict[str, Any]]:
    """(trajectory, scenario, controller) -> {metric: (mean, std, n)} over seeds, plus the
    crash count. Crashed flights stay in (their RMS over what was flown) and are counted."""
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        if r.get("mixer", "improved") != "improved":
            continue
        groups.setdefault((r["trajectory"], r["scenario"], r["controller"]), []).append(r)
    out = {}
    for key, rs in groups.items():
        d: dict[str, Any] = {}
        for metric in ([f"rms_{a}" for a, _ in AXES]
                       + ["pos_total_cm", "att_total_deg", "pwm_chatter_us"]):
            v = np.array([r.get(metric, math.nan) for r in rs], dtype=float)
            d[metric] = (float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0, v.size)
        d["crashes"] = int(sum(r["crashed"] for r in rs))
        out[key] = d
    return out


def _fmt(x: float, nd: int = 2) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


def table_markdown(table_id: str, summary: Mapping[tuple[str, str, str], Mapping[str, Any]],
                   paper: Mapping[str, Any],
                   ratios: Mapping[tuple[str, str], Mapping[str, Any]] | None = None) -> str:
    """A table in the paper's layout: rows axis x {PID, SMC}, columns scenarios; each cell
    ``ours (paper)`` with ours the mean over seeds (± std); the PWM chatter rows (ours only:
    the paper's tables do not give it); then the PID/SMC ratio rows: per axis the ratio of the
    means, for the eq.-16 totals, given ``ratios`` (:func:`quadsmc_gym.paper.claims.
    cell_ratios`), the geometric mean of the per-seed paired ratios with its 95 % interval."""
    traj, scenarios = TABLES[table_id]
    values = paper["tables"][table_id]["values"]
    present = [s for s in scenarios if (traj, s, "smc") in summary or (traj, s, "pid") in summary]
    head = "| axis | ctrl | " + " | ".join(SCENARIO_LABELS[s] for s in present) + " |"
    lines = [head, "|" + "---|" * (len(present) + 2)]
    for key, label in AXES:
        for ctrl in ("pid", "smc"):
            cells = []
            for s in present:
                d = summary.get((traj, s, ctrl))
                if d is None:
                    ours = "n/a"
                elif d["rms_" + key][2] > 1:
                    ours = f"{_fmt(d['rms_' + key][0])} ± {_fmt(d['rms_' + key][1])}"
                else:
                    ours = _fmt(d["rms_" + key][0])
                cells.append(f"{ours} ({_fmt(values[s][ctrl][key])})")
            lines.append(f"| {label if ctrl == 'pid' else ''} | {ctrl.upper()} | "
                         + " | ".join(cells) + " |")
    for ctrl in ("pid", "smc"):  # the paper reports chatter only in section 3.4 (~50 us)
        cells = []
        for s in present:
            d = summary.get((traj, s, ctrl))
            c = d.get("pwm_chatter_us") if d else None
            cells.append("n/a" if c is None else
                         f"{_fmt(c[0], 1)} ± {_fmt(c[1], 1)}" if c[2] > 1 else _fmt(c[0], 1))
        lines.append(f"| {'PWM chatter (us)' if ctrl == 'pid' else ''} | {ctrl.upper()} | "
                     + " | ".join(cells) + " |")
    lines.append("| **PID/SMC** | | " + " | ".join("" for _ in present) + " |")
    for key, label in (*AXES, ("pos_total_cm", "pos total eq.16 (cm)"),
                       ("att_total_deg", "att total eq.16 (deg)")):
        cells = []
        for s in present:
            d_p, d_s = summary.get((traj, s, "pid")), summary.get((traj, s, "smc"))
            ours = (d_p[_metric(key)][0] / d_s[_metric(key)][0]) if d_p and d_s else float("nan")
            theirs = _paper_value(values[s], key)
            paired = (ratios or {}).get((traj, s), {}).get(
                {"pos_total_cm": "pos", "att_total_deg": "att"}.get(key, ""))
            text = (interval_text(paired) if paired and math.isfinite(paired["geomean"]) else
                    f"{_fmt(ours, 1)}x")
            cells.append(f"{text} ({_fmt(theirs, 1)}x)")
        lines.append(f"| {label} | ratio | " + " | ".join(cells) + " |")
    crashes = [f"{SCENARIO_LABELS[s]} {c.upper()}: {summary[(traj, s, c)]['crashes']}"
               for s in present for c in ("pid", "smc")
               if (traj, s, c) in summary and summary[(traj, s, c)]["crashes"]]
    if crashes:
        lines.append("")
        lines.append("Crashed flights: " + ", ".join(crashes))
    return "\n".join(lines)


def _metric(key: str) -> str:
    return key if key.endswith("total_cm") or key.endswith("total_deg") else "rms_" + key


def paper_totals(cell: Mapping[str, Mapping[str, float]], ctrl: str) -> tuple[float, float]:
    """Eq. 16 totals of one paper cell: (position cm, attitude deg)."""
    v = cell[ctrl]
    pos = math.sqrt(sum(v[k] ** 2 for k in ("x_cm", "y_cm", "z_cm")))
    att = math.sqrt(sum(v[k] ** 2 for k in ("roll_deg", "pitch_deg", "yaw_deg")))
    return pos, att


def _paper_value(cell: Mapping[str, Mapping[str, float]], key: str) -> float:
    if key == "pos_total_cm":
        return paper_totals(cell, "pid")[0] / paper_totals(cell, "smc")[0]
    if key == "att_total_deg":
        return paper_totals(cell, "pid")[1] / paper_totals(cell, "smc")[1]
    return cell["pid"][key] / cell["smc"][key]
