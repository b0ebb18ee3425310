"""Tables 2-4 of the paper, regenerated from flight logs and set beside the paper's numbers.

The paper's own values live in one data file, ``quadsmc_gym/data/paper_results.json`` (table,
section); nothing else here is typed by hand. RMS errors are taken over the manoeuvre phase of
each flight (after take-off and settling, before landing; ``FlightLog.meta["window"]``).

**Score basis.** A table can be scored on the vehicle's own estimate (``"estimate"``: the state
the controller saw, as the paper's tables come from its "onboard flight logs", section 4.3) or
on the simulation's truth (``"truth"``). :func:`flight_metrics` gives both: the main keys
(``rms_*``, ``pos_total_cm``, ...) on the chosen basis, ``est_*`` / ``truth_*`` totals on each,
and ``floor_pos_cm`` / ``floor_att_deg``, eq. 16 of the estimate against the truth (the sensor's
floor: a controller that tracked its estimate perfectly would score exactly this on the truth).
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
from quadsmc_gym.frames import wrap_angle
from quadsmc_gym.metrics import (
    PWM_RANGE_US,
    altitude_offset_cm,
    edge_offset_cm,
    first_command_mask,
    pwm_chatter,
    pwm_chatter_peak,
    settled_mask,
    time_mask,
    total_error,
    tracking_rms,
)
from quadsmc_gym.paper.stats import interval_text
from quadsmc_gym.trajectories import PAPER_TABLES

__all__ = ["AXES", "SCORE_BASES", "SUMMARY_METRICS", "TABLES", "flight_metrics",
           "load_paper_results", "metric_rows", "summarize", "table_markdown",
           "write_rows_csv"]

TABLES = PAPER_TABLES
"""Table id -> (trajectory, scenarios in the paper's column order)
(:data:`quadsmc_gym.trajectories.PAPER_TABLES`)."""

AXES = (("x_cm", "X (cm)"), ("y_cm", "Y (cm)"), ("z_cm", "Z (cm)"),
        ("roll_deg", "Roll (deg)"), ("pitch_deg", "Pitch (deg)"), ("yaw_deg", "Yaw (deg)"))
"""Axis keys of the paper data file and the table row labels."""

SCORE_BASES = {"estimate": "the onboard estimate (as the paper's flight logs)",
               "truth": "the simulation's true state"}
"""The bases a table can be scored on (:func:`flight_metrics`)."""

SUMMARY_METRICS = (*(f"rms_{a}" for a, _ in AXES), "pos_total_cm", "att_total_deg",
                   "rp_total_deg", "xy_total_cm", "max_yaw_err_deg", "truth_pos_total_cm",
                   "est_pos_total_cm", "floor_pos_cm", "floor_att_deg", "alt_offset_cm",
                   "x_edge_cm", "pwm_chatter_us", "pwm_peak_us", "pwm_peak_pct")
"""The per-flight metrics :func:`summarize` averages over seeds."""

SCENARIO_LABELS = {"nominal": "Nominal", "weight_cm": "Weight CM",
                   "weight_offset": "Weight Offset", "wind": "Wind",
                   "wind_weight": "Wind and Weight"}


def load_paper_results() -> dict[str, Any]:
    """The paper's numbers (Tables 2-4, observer readings, claims)."""
    text = (resources.files("quadsmc_gym") / "data" / "paper_results.json").read_text()
    return json.loads(text)


def _series(log: FlightLog, basis: str) -> tuple[np.ndarray, np.ndarray]:
    """Position (T, 3) and Euler angles (T, 3) of ``log`` on ``basis``."""
    if basis == "truth":
        return log.pos, log.euler
    if basis == "estimate":
        return log.est_pos, log.est_euler
    raise ValueError(f"basis = {basis!r}; allowed: {', '.join(SCORE_BASES)}")


def flight_metrics(log: FlightLog, window: tuple[float, float] | None = None,
                   basis: str = "truth") -> dict[str, Any]:
    """One flight's table metrics over ``window`` (s; default the whole flight) on ``basis``
    (:data:`SCORE_BASES`; module docstring).

    Keys (cm, deg, us): ``rms_x_cm`` ... ``rms_yaw_deg`` (roll and pitch against level),
    ``pos_total_cm`` / ``att_total_deg`` (eq. 16), ``rp_total_deg`` (eq. 16 of roll and pitch
    only: the paper's "pitch and roll errors"), ``xy_total_cm`` (eq. 16 of X and Y: its "XY
    position tracking"), ``max_yaw_err_deg`` (the largest yaw error: Figure 9's "the maximum
    error in yaw"), all on ``basis``; ``truth_pos_total_cm``, ``truth_att_total_deg``,
    ``est_pos_total_cm``, ``est_att_total_deg`` (eq. 16 on each basis); ``floor_pos_cm``,
    ``floor_att_deg`` (eq. 16 of the estimate against the truth); ``alt_offset_cm`` (the signed
    mean altitude error over the second half of the window, + above the reference:
    :func:`~quadsmc_gym.metrics.altitude_offset_cm`), ``x_edge_cm`` (the signed mean X error
    where the reference is on its +X edge: :func:`~quadsmc_gym.metrics.edge_offset_cm`; NaN
    without one), both on ``basis``; ``pwm_chatter_us`` (RMS), ``pwm_peak_us`` and
    ``pwm_peak_pct`` (peak, us and % of the 1000 us range) of the commanded PWM from its first
    command; ``score_basis``; ``crashed``."""
    pos, eul = _series(log, basis)
    mask = None if window is None else time_mask(log.t, *window)
    ref_att = np.zeros_like(log.euler)
    ref_att[:, 2] = log.ref_yaw
    out: dict[str, Any] = {}
    totals = {}
    for name, (p, e) in (("truth", (log.pos, log.euler)),
                         ("est", (log.est_pos, log.est_euler))):
        r = tracking_rms(p, log.ref_pos, e, ref_att, mask=mask)
        totals[name] = r
    main = totals["truth" if basis == "truth" else "est"]
    for k, v in main.as_dict().items():
        out[k if k.endswith(("total_cm", "total_deg")) else "rms_" + k] = float(v)
    out["rp_total_deg"] = float(total_error(main.roll_deg, main.pitch_deg))
    yaw_err = np.degrees(wrap_angle(eul[:, 2] - log.ref_yaw))
    out["max_yaw_err_deg"] = float(np.max(np.abs(yaw_err if mask is None else yaw_err[mask])))
    out["xy_total_cm"] = float(total_error(main.x_cm, main.y_cm))
    for name, r in totals.items():
        out[f"{name}_pos_total_cm"] = float(r.pos_total_cm)
        out[f"{name}_att_total_deg"] = float(r.att_total_deg)
    floor = tracking_rms(log.est_pos, log.pos, log.est_euler, log.euler, mask=mask)
    out["floor_pos_cm"] = float(floor.pos_total_cm)
    out["floor_att_deg"] = float(floor.att_total_deg)
    lo, hi = window if window is not None else (float(log.t[0]), float(log.t[-1]))
    steady = settled_mask(log.t, lo, hi)
    out["alt_offset_cm"] = float(altitude_offset_cm(pos[:, 2], log.ref_pos[:, 2], steady))
    out["x_edge_cm"] = float(edge_offset_cm(pos[:, 0], log.ref_pos[:, 0], mask))
    out.update(_pwm_metrics(log, mask))
    out["score_basis"] = basis
    out["crashed"] = log.crashed
    return out


def _pwm_metrics(log: FlightLog, mask: np.ndarray | None) -> dict[str, float]:
    """RMS and peak PWM chatter (:func:`~quadsmc_gym.metrics.pwm_chatter`,
    :func:`~quadsmc_gym.metrics.pwm_chatter_peak`) of the commanded PWM over ``mask``, from
    its first command; NaN where there is none or too few samples."""
    keep = first_command_mask(log.pwm)
    if mask is not None:
        keep &= mask
    pwm = log.pwm[keep]
    nan = {"pwm_chatter_us": math.nan, "pwm_peak_us": math.nan, "pwm_peak_pct": math.nan}
    if log.t.size < 2 or not pwm.size or not np.isfinite(pwm).all():
        return nan
    dt = float(log.t[1] - log.t[0])
    try:
        peak = float(pwm_chatter_peak(pwm, dt))
        return {"pwm_chatter_us": float(pwm_chatter(pwm, dt)), "pwm_peak_us": peak,
                "pwm_peak_pct": 100.0 * peak / PWM_RANGE_US}
    except ValueError:  # fewer samples than one chatter window
        return nan


def metric_rows(logs: Iterable[FlightLog], basis: str = "truth") -> list[dict[str, Any]]:
    """One tidy row per flight: trajectory, scenario, controller, mixer, world (its name; None
    for a log that did not record it), seed and :func:`flight_metrics` on ``basis`` over the
    flight's manoeuvre window."""
    rows = []
    for log in logs:
        m = log.meta
        window = tuple(m["window"]) if m.get("window") else None
        met = flight_metrics(log, window, basis)
        rows.append({"flight": m.get("flight"), "trajectory": m["task"],
                     "scenario": m["scenario"], "controller": m["controller_name"],
                     "mixer": m.get("mixer", "improved"),
                     "world": (log.world or {}).get("name"), "seed": m["seed"],
                     "gains": m.get("gain_source"), **met})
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
        for metric in SUMMARY_METRICS:
            v = np.array([r.get(metric, math.nan) for r in rs], dtype=float)
            d[metric] = (float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0, v.size)
        d["crashes"] = int(sum(r["crashed"] for r in rs))
        out[key] = d
    return out


def _fmt(x: float, nd: int = 2) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


def _mean_text(d: Mapping[str, Any] | None, metric: str, nd: int = 2) -> str:
    """``mean ± std`` of a summary entry (the mean alone for one seed; n/a without it)."""
    if d is None or metric not in d:
        return "n/a"
    m, sd, n = d[metric]
    return f"{_fmt(m, nd)} ± {_fmt(sd, nd)}" if n > 1 else _fmt(m, nd)


def table_markdown(table_id: str, summary: Mapping[tuple[str, str, str], Mapping[str, Any]],
                   paper: Mapping[str, Any],
                   ratios: Mapping[tuple[str, str], Mapping[str, Any]] | None = None,
                   basis: str = "truth") -> str:
    """A table in the paper's layout: rows axis x {PID, SMC}, columns scenarios; each cell
    ``ours (paper)`` with ours the mean over seeds (± std) on ``basis`` (the line above the
    table says which); then, ours only: eq. 16 on this basis and on the other, the estimate's
    own eq.-16 error against the truth (the sensor's floor under the tracking error), the
    steady-state altitude offset (+ above the reference), the +X-edge offset (rectangle), the
    PWM chatter as an RMS and as the paper's peak (us and % of the 1000 us range) and each
    controller's crashes; then the PID/SMC ratio rows: the crash counts, per axis the ratio of
    the means, for the eq.-16 totals and the roll-and-pitch total, given ``ratios``
    (:func:`quadsmc_gym.paper.claims.cell_ratios`), the geometric mean of the per-seed paired
    ratios with its 95 % interval and the seeds it is over."""
    from quadsmc_gym.paper.stats import crash_text

    traj, scenarios = TABLES[table_id]
    values = paper["tables"][table_id]["values"]
    present = [s for s in scenarios if (traj, s, "smc") in summary or (traj, s, "pid") in summary]
    other = "truth" if basis == "estimate" else "estimate"
    lines = [f"Scored on {SCORE_BASES[basis]}; the {other} basis and the estimate's own error "
             "beside.", ""]
    head = "| axis | ctrl | " + " | ".join(SCENARIO_LABELS[s] for s in present) + " |"
    lines += [head, "|" + "---|" * (len(present) + 2)]

    def row(label: str, metric: str, nd: int = 2, paper_key: str | None = None) -> None:
        for ctrl in ("pid", "smc"):
            cells = []
            for s in present:
                ours = _mean_text(summary.get((traj, s, ctrl)), metric, nd)
                if paper_key == "pos_total":
                    ours += f" ({_fmt(paper_totals(values[s], ctrl)[0])})"
                elif paper_key:
                    ours += f" ({_fmt(values[s][ctrl][paper_key])})"
                cells.append(ours)
            lines.append(f"| {label if ctrl == 'pid' else ''} | {ctrl.upper()} | "
                         + " | ".join(cells) + " |")

    for key, label in AXES:
        row(label, "rms_" + key, paper_key=key)
    basis_key = {"truth": "truth_pos_total_cm", "estimate": "est_pos_total_cm"}
    row(f"pos eq.16 (cm), {basis}", "pos_total_cm", paper_key="pos_total")
    row(f"pos eq.16 (cm), {other}", basis_key[other])
    row("estimate vs truth, eq.16 (cm)", "floor_pos_cm")
    row("estimate vs truth, eq.16 (deg)", "floor_att_deg")
    row("altitude offset (cm, + above)", "alt_offset_cm")
    if traj == "rectangle":
        row("+X edge offset (cm, + beyond)", "x_edge_cm")
    row("PWM chatter RMS (us)", "pwm_chatter_us", 1)
    row("PWM chatter peak (us)", "pwm_peak_us", 0)
    row("PWM chatter peak (% of range)", "pwm_peak_pct", 1)
    for ctrl in ("pid", "smc"):
        cells = [f"{summary[(traj, s, ctrl)]['crashes']} of "
                 f"{summary[(traj, s, ctrl)]['pos_total_cm'][2]}"
                 if (traj, s, ctrl) in summary else "n/a" for s in present]
        lines.append(f"| {'crashed' if ctrl == 'pid' else ''} | {ctrl.upper()} | "
                     + " | ".join(cells) + " |")
    lines.append("| **PID/SMC** | | " + " | ".join("" for _ in present) + " |")
    cells = []
    for s in present:
        cell = (ratios or {}).get((traj, s))
        cells.append("n/a" if cell is None else crash_text(cell["crashed_pid"],
                                                           cell["crashed_smc"], cell["seeds"],
                                                           cell.get("pos", {}).get("n", 0)))
    lines.append("| crashes | ratio | " + " | ".join(cells) + " |")
    paired = {"pos_total_cm": "pos", "att_total_deg": "att", "rp_total_deg": "rp",
              basis_key[other]: "pos_truth" if other == "truth" else "pos_est"}
    for key, label in (*AXES, ("pos_total_cm", f"pos total eq.16 (cm), {basis}"),
                       ("att_total_deg", f"att total eq.16 (deg), {basis}"),
                       ("rp_total_deg", "roll and pitch, eq.16 (deg)"),
                       (basis_key[other], f"pos total eq.16 (cm), {other}")):
        cells = []
        for s in present:
            d_p, d_s = summary.get((traj, s, "pid")), summary.get((traj, s, "smc"))
            m = _metric(key)
            ours = (d_p[m][0] / d_s[m][0]) if d_p and d_s and m in d_p else float("nan")
            theirs = _paper_value(values[s], key)
            iv = (ratios or {}).get((traj, s), {}).get(paired.get(key, ""))
            text = (interval_text(iv) if iv and math.isfinite(iv["geomean"]) else
                    f"{_fmt(ours, 1)}x")
            cells.append(f"{text} ({_fmt(theirs, 1)}x)" if math.isfinite(theirs) else text)
        lines.append(f"| {label} | ratio | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _metric(key: str) -> str:
    return key if key.endswith(("total_cm", "total_deg")) else "rms_" + key


def paper_totals(cell: Mapping[str, Mapping[str, float]], ctrl: str) -> tuple[float, float]:
    """Eq. 16 totals of one paper cell: (position cm, attitude deg)."""
    v = cell[ctrl]
    pos = math.sqrt(sum(v[k] ** 2 for k in ("x_cm", "y_cm", "z_cm")))
    att = math.sqrt(sum(v[k] ** 2 for k in ("roll_deg", "pitch_deg", "yaw_deg")))
    return pos, att


def _paper_value(cell: Mapping[str, Mapping[str, float]], key: str) -> float:
    """The paper's PID/SMC ratio of ``key`` in one cell (NaN where it has none: the other
    basis)."""
    if key == "pos_total_cm":
        return paper_totals(cell, "pid")[0] / paper_totals(cell, "smc")[0]
    if key == "att_total_deg":
        return paper_totals(cell, "pid")[1] / paper_totals(cell, "smc")[1]
    if key == "rp_total_deg":
        def rp(c: str) -> float:
            return math.hypot(cell[c]["roll_deg"], cell[c]["pitch_deg"])
        return rp("pid") / rp("smc")
    if key in cell["pid"]:
        return cell["pid"][key] / cell["smc"][key]
    return math.nan
