"""The report's claims: each of the paper's section-3/4/5 claims with the paper's number, ours with
its 95 % interval, the crash counts and a verdict, and the one-paragraph answer the report opens
with.

The comparison unit is a *cell* (trajectory, scenario) of Tables 2-4: per seed the PID/SMC ratio
of a metric (PID over SMC: > 1 means the SMC tracks better; eq.-16 position unless stated),
paired by seed (both controllers met the same seed's noise and wind), summarised as the
geometric mean with the t-interval of the log ratios (:func:`quadsmc_gym.paper.stats.
ratio_interval`). **Crashes are counted, never dropped silently**: a seed where either
controller crashed is left out of the ratio, every ratio is printed with both controllers'
crash counts (:func:`quadsmc_gym.paper.stats.crash_text`), and where the two crashed in
different numbers of seeds the one that crashed less is ahead whatever the survivors' ratio
(:func:`quadsmc_gym.paper.stats.crash_side`). A cell's side of a threshold r0 is ``above``,
``below``, ``across`` (the interval contains r0) or ``open`` (fewer than two usable seeds); of a
band, ``inside``, ``outside``, ``across`` or ``open`` (:func:`quadsmc_gym.paper.stats.
band_side`).

How each qualitative sentence of the paper is made a number is written next to its claim
(the constants below and the claim functions' docstrings); the metrics are
:func:`quadsmc_gym.paper.tables.flight_metrics`', on the report's score basis.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from quadsmc_gym.paper.stats import (
    band_side,
    crash_side,
    crash_text,
    interval_side,
    interval_text,
    ratio_interval,
    t_interval,
)
from quadsmc_gym.paper.tables import SCENARIO_LABELS, TABLES, paper_totals

__all__ = ["RATIO_METRICS", "Claim", "answer_table", "cell_ratios", "cell_side", "cell_text",
           "claims", "claims_markdown", "finetune_claims", "paper_ratio", "story"]

DISTURBED = ("weight_cm", "weight_offset", "wind", "wind_weight")
"""The scenarios with a disturbance (payload or fan)."""
SEVERE = ("wind", "wind_weight")
"""The paper's "severe disturbances": the fan wind, with and without the payload."""
COMPARABLE = (0.5, 2.0)
"""PID/SMC roll-and-pitch ratios counted "comparable" (within 2x either way; the paper's own
roll-and-pitch ratios span 0.63-1.18x)."""
YAW_2X = 1.5
"""The paper's "2x better" yaw, read to its one significant figure: a PID/SMC yaw ratio whose
interval lies above 1.5 (the paper's own hover and rectangle yaw ratios are 2.05-3.25x)."""
FIG8_XY = (1.15, 1.55)
"""The figure eight's "around 1.2-1.5 times" (XY RMS, PID/SMC), read to its one decimal."""
PID_HOVER_Z = (-20.0, -10.0)
"""The PID's hover "steady-state error of 10-20 cm", cm of altitude, signed: below the setpoint
(section 4.3.2 calls it "the 10 cm undershoot seen in the hover")."""
NO_Z_OFFSET = (-5.0, 5.0)
"""A steady-state altitude offset "not present" (figure eight), cm: within half the smallest
offset the paper calls one (10 cm)."""
FINETUNE_Y = 1.5
"""Figure 9's "approximately a 2x reduction in position error in the Y axis", stage 1 / stage 2
Y RMS, read to one significant figure."""
CHATTER_BEFORE_PCT = 20.0
"""Before fine-tuning the PWM chatter had "a deviation of over 20% of the entire PWM range"."""
CHATTER_REDUCTION = 3.5
"""Fine-tuning reduced the chatter "by a factor of 4": stage 1 / stage 2 peak, read to one
significant figure."""

RATIO_METRICS = {"pos": "pos_total_cm", "att": "att_total_deg", "rp": "rp_total_deg",
                 "yaw": "rms_yaw_deg", "xy": "xy_total_cm", "pos_truth": "truth_pos_total_cm",
                 "pos_est": "est_pos_total_cm"}
"""Ratio key of a cell -> the metric it divides (PID over SMC)."""
RATIO_LABELS = {"pos": "eq.-16 position", "att": "eq.-16 attitude",
                "rp": "roll-and-pitch (eq. 16 without yaw)", "yaw": "yaw RMS",
                "xy": "XY (eq. 16 of X and Y)", "pos_truth": "eq.-16 position on the truth",
                "pos_est": "eq.-16 position on the estimate"}


def _usable(x: Any) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def cell_ratios(rows: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str], dict[str, Any]]:
    """(trajectory, scenario) -> ``{"seeds": n, "crashed": k, "crashed_pid": k1,
    "crashed_smc": k2, <key>: interval, ...}`` for every key of :data:`RATIO_METRICS` the rows
    carry: the paired PID/SMC ratios over the seeds flown by both controllers (improved mixer
    only), a seed where either crashed left out (counted in ``crashed``)."""
    by: dict[tuple[str, str], dict[int, dict[str, Mapping[str, Any]]]] = {}
    for r in rows:
        if r.get("mixer", "improved") != "improved":
            continue
        by.setdefault((r["trajectory"], r["scenario"]), {}).setdefault(
            int(r["seed"]), {})[r["controller"]] = r
    out: dict[tuple[str, str], dict[str, Any]] = {}
    nan = {"geomean": math.nan, "ci_low": math.nan, "ci_high": math.nan, "n": 0}
    for cell, seeds in by.items():
        pairs = [(s["pid"], s["smc"]) for s in seeds.values() if "pid" in s and "smc" in s]
        flown = [(p, s) for p, s in pairs if not (p["crashed"] or s["crashed"])]
        rec: dict[str, Any] = {"seeds": len(pairs), "crashed": len(pairs) - len(flown),
                               "crashed_pid": sum(bool(p["crashed"]) for p, _ in pairs),
                               "crashed_smc": sum(bool(s["crashed"]) for _, s in pairs)}
        for key, m in RATIO_METRICS.items():
            if not any(m in p for p, _ in pairs):
                continue
            v = [p[m] / s[m] for p, s in flown if _usable(p.get(m)) and _usable(s.get(m))]
            rec[key] = ratio_interval(v) if v else dict(nan)
        out[cell] = rec
    return out


def cell_side(cell: Mapping[str, Any], key: str = "pos", threshold: float = 1.0) -> str:
    """The cell's side of ``threshold`` with its crashes counted (:func:`~quadsmc_gym.paper.
    stats.crash_side`)."""
    return crash_side(cell.get(key), cell.get("crashed_pid", 0), cell.get("crashed_smc", 0),
                      threshold)


def cell_text(cell: Mapping[str, Any], key: str = "pos") -> str:
    """A cell's ratio with its interval and always both controllers' crash counts (``1.20x
    [1.10, 1.31] (crashed PID 0, SMC 3 of 10; ratio over the 7 seeds both flew)``): a crash is
    a result, not a missing number."""
    iv = cell.get(key)
    crashes = crash_text(cell.get("crashed_pid", 0), cell.get("crashed_smc", 0), cell["seeds"],
                         (iv or {}).get("n", 0))
    return f"{interval_text(iv)} ({crashes})"


def paper_ratio(paper: Mapping[str, Any], traj: str, scen: str, which: str = "pos") -> float:
    """The paper's PID/SMC ratio in one cell: ``pos`` / ``att`` (eq.-16 totals), ``rp`` (roll
    and pitch), ``xy`` (X and Y), ``yaw``."""
    tid = next(t for t, (tr, _) in TABLES.items() if tr == traj)
    cell = paper["tables"][tid]["values"][scen]
    if which in ("pos", "pos_truth", "pos_est", "att"):
        i = 1 if which == "att" else 0
        return paper_totals(cell, "pid")[i] / paper_totals(cell, "smc")[i]
    keys = {"rp": ("roll_deg", "pitch_deg"), "xy": ("x_cm", "y_cm"), "yaw": ("yaw_deg",)}
    if which not in keys:
        raise ValueError(f"which = {which!r}; allowed: pos, att, rp, xy, yaw")

    def norm(ctrl: str) -> float:
        return math.sqrt(sum(cell[ctrl][k] ** 2 for k in keys[which]))

    return norm("pid") / norm("smc")


@dataclass(frozen=True)
class Claim:
    """One claim: the paper's words and section, its number, ours, and the verdict."""

    id: str
    text: str
    section: str
    paper: str
    here: str
    verdict: str


def _label(traj: str, scen: str) -> str:
    return f"{traj} {SCENARIO_LABELS[scen].lower()}"


def _overall(verdicts: Sequence[str], yes: str = "above") -> str:
    """reproduced (every cell's interval on the claimed side), not reproduced (every cell's on
    the other side), else partly, with the counts."""
    open_ = ("across", "open")
    if verdicts and all(v == yes for v in verdicts):
        return "reproduced"
    if verdicts and all(v not in (yes, *open_) for v in verdicts):
        return "not reproduced"
    n_yes = sum(v == yes for v in verdicts)
    n_no = sum(v not in (yes, *open_) for v in verdicts)
    return (f"partly: reproduced in {n_yes} of {len(verdicts)} cells, contradicted in {n_no}, "
            f"undecided in {len(verdicts) - n_yes - n_no}")


def _ratio_cells(cid: str, text: tuple[str, str], cells: Sequence[tuple[str, str]],
                 ratios: Mapping, paper: Mapping, key: str,
                 side: Callable[[Mapping[str, Any]], str], yes: str, how: str) -> Claim:
    """A claim on the PID/SMC ``key`` ratio over ``cells``: each cell's ``side`` (crashes
    counted) against ``yes``."""
    ours, theirs, verdicts = [], [], []
    for traj, scen in cells:
        r = ratios.get((traj, scen))
        if r is None or key not in r:
            continue
        theirs.append(f"{_label(traj, scen)} {paper_ratio(paper, traj, scen, key):.1f}x")
        ours.append(f"{_label(traj, scen)} {cell_text(r, key)}")
        verdicts.append(side(r))
    here = f"PID/SMC {RATIO_LABELS[key]} ({how}): " + "; ".join(ours) if ours else "n/a"
    return Claim(cid, *text, f"PID/SMC {RATIO_LABELS[key]}: " + "; ".join(theirs), here,
                 _overall(verdicts, yes) if verdicts else "n/a")


def _threshold_claim(cid: str, text: tuple[str, str], cells: Sequence[tuple[str, str]],
                     threshold: float, ratios: Mapping, paper: Mapping,
                     key: str = "pos") -> Claim:
    """A "the SMC is more than ``threshold`` x better" claim on ``key`` over ``cells``."""
    return _ratio_cells(cid, text, cells, ratios, paper, key,
                        lambda r: cell_side(r, key, threshold), "above",
                        f"reproduced where the interval lies above {threshold:g}x")


def _band_claim(cid: str, text: tuple[str, str], cells: Sequence[tuple[str, str]],
                band: tuple[float, float], ratios: Mapping, paper: Mapping,
                key: str) -> Claim:
    """A "the ratio is about [lo, hi]" claim on ``key`` over ``cells``; a cell where the two
    crashed in different numbers is outside (one of them failed)."""
    lo, hi = band

    def side(r: Mapping[str, Any]) -> str:
        if r.get("crashed_pid", 0) != r.get("crashed_smc", 0):
            return "outside"
        return band_side(r.get(key), lo, hi)

    return _ratio_cells(cid, text, cells, ratios, paper, key, side, "inside",
                        f"reproduced where the interval lies inside [{lo:g}, {hi:g}]")


def _position_claim(text: tuple[str, str], rows: Sequence[Mapping[str, Any]],
                    paper: Mapping) -> Claim:
    """The SMC's position RMS below 10 cm on every axis of every flight ("always maintained":
    a crashed SMC flight contradicts it)."""
    smc = [r for r in rows if r["controller"] == "smc" and r.get("mixer", "improved") ==
           "improved"]
    crashed = sum(bool(r["crashed"]) for r in smc)
    axes = [(r.get(f"rms_{a}_cm", math.nan), a, r) for r in smc for a in "xyz"]
    axes = [x for x in axes if math.isfinite(x[0])]
    tables = paper["tables"]
    paper_worst = max(tables[t]["values"][s]["smc"][k] for t in tables
                      for s in tables[t]["values"] for k in ("x_cm", "y_cm", "z_cm"))
    theirs = f"worst SMC axis RMS {paper_worst:.2f} cm; no crash"
    if not axes:
        return Claim("pos_rms_below_10cm", *text, theirs, "n/a", "n/a")
    v, a, r = max(axes, key=lambda x: x[0])
    return Claim("pos_rms_below_10cm", *text, theirs,
                 f"worst SMC axis RMS of any flight {v:.2f} cm ({a.upper()}, {r['trajectory']} "
                 f"{SCENARIO_LABELS[r['scenario']].lower()}, seed {r['seed']}); SMC crashed "
                 f"{crashed} of {len(smc)} flights",
                 "reproduced" if v < 10 and not crashed else "not reproduced")


def _offset_cells(rows: Sequence[Mapping[str, Any]], traj: str, ctrl: str, metric: str
                  ) -> dict[str, tuple[dict[str, Any], int, int]]:
    """scenario -> (t-interval of ``metric`` over ``ctrl``'s flights that did not crash,
    crashed, flights) on ``traj`` (improved mixer)."""
    out = {}
    for scen in TABLES[next(t for t, (tr, _) in TABLES.items() if tr == traj)][1]:
        rs = [r for r in rows if r["controller"] == ctrl and r["trajectory"] == traj
              and r["scenario"] == scen and r.get("mixer", "improved") == "improved"]
        if not rs:
            continue
        vals = [r.get(metric, math.nan) for r in rs if not r["crashed"]]
        out[scen] = (t_interval([v for v in vals if math.isfinite(v)]),
                     sum(bool(r["crashed"]) for r in rs), len(rs))
    return out


def _offset_claim(cid: str, text: tuple[str, str], rows: Sequence[Mapping[str, Any]],
                  traj: str, metric: str, what: str, paper_text: str,
                  side: Callable[[Mapping[str, Any]], str], yes: str, how: str) -> Claim:
    """A claim on the PID's mean ``metric`` (cm, signed) per cell of ``traj``: each cell's
    t-interval over the PID's flights that did not crash, its ``side`` against ``yes``; a cell
    where the PID crashed in any seed is undecided for that seed's missing number and says so.
    The SMC's values stand beside for contrast."""
    pid = _offset_cells(rows, traj, "pid", metric)
    smc = _offset_cells(rows, traj, "smc", metric)
    ours, verdicts = [], []
    for scen, (iv, crashed, n) in pid.items():
        ours.append(f"{SCENARIO_LABELS[scen].lower()} {interval_text(iv, ' cm')} "
                    f"(PID crashed {crashed} of {n})")
        verdicts.append(side(iv) if iv["n"] else "open")
    smc_means = [iv["mean"] for iv, _, _ in smc.values() if iv["n"]]
    tail = (f"; SMC {min(smc_means):+.2f} to {max(smc_means):+.2f} cm" if smc_means else "")
    here = (f"PID {what}, mean [95 % interval] over its seeds ({how}): " + "; ".join(ours)
            + tail) if ours else "n/a"
    return Claim(cid, *text, paper_text, here, _overall(verdicts, yes) if verdicts else "n/a")


def _paper_z(paper: Mapping[str, Any], tid: str) -> str:
    """The range of the paper's PID Z RMS over a table's cells."""
    z = [paper["tables"][tid]["values"][s]["pid"]["z_cm"] for s in TABLES[tid][1]]
    return f"PID Z RMS {min(z):.1f}-{max(z):.1f} cm"


def _mixer_claim(text: tuple[str, str], mix_ends: Mapping[tuple[str, str], tuple[str, float]]
                 ) -> Claim:
    """The simple mixer crashes the weighted figure eight, the improved one finishes it."""
    scens = sorted({k[0] for k in mix_ends})
    parts, reproduced = [], []
    for scen in scens:
        (s_end, s_t), (i_end, _) = mix_ends[scen, "simple"], mix_ends[scen, "improved"]
        parts.append(f"{SCENARIO_LABELS[scen].lower()}: simple {s_end} ({s_t:.1f} s flown), "
                     f"improved {i_end}")
        if s_end != "completed" and i_end == "completed":
            reproduced.append(scen)
    verdict = ("reproduced with both payloads" if len(reproduced) == len(scens) else
               "not reproduced with either payload" if not reproduced else
               f"reproduced with the {' and '.join(reproduced)} payload only")
    return Claim("simple_mixer_crash", *text,
                 "with a hanging weight the simple mixer crashed halfway through the figure "
                 "eight; the improved mixer finished it", "; ".join(parts), verdict)


def claims(rows: Sequence[Mapping[str, Any]], ratios: Mapping, mix_ends: Mapping[
        tuple[str, str], tuple[str, float]] | None, paper: Mapping[str, Any]) -> list[Claim]:
    """The paper's claims on Tables 2-4 and the mixer (``paper["claims"]`` but the PSO one,
    which ``docs/tuning`` measures, and the fine-tuning ones, :func:`finetune_claims`) with
    ours. ``rows``: :func:`~quadsmc_gym.paper.tables.metric_rows`; ``ratios``:
    :func:`cell_ratios`; ``mix_ends``: (scenario, mixer) -> (termination, seconds flown) of the
    mixer flights (None: no mixer claim, its flights fly another protocol's SMC)."""
    text = {c["id"]: (c["text"], c["section"]) for c in paper["claims"]}
    every = [(tr, s) for tr, scens in TABLES.values() for s in scens]
    hover, rect, fig8 = ([(TABLES[t][0], s) for s in TABLES[t][1]]
                         for t in ("table2", "table3", "table4"))
    lo, hi = PID_HOVER_Z
    return [
        _threshold_claim("nominal_2x", text["nominal_2x"],
                         [(t, "nominal") for t, _ in TABLES.values()], 2.0, ratios, paper),
        _threshold_claim("disturbed_5x", text["disturbed_5x"], [("hover", s) for s in SEVERE],
                         5.0, ratios, paper),
        _position_claim(text["pos_rms_below_10cm"], rows, paper),
        _band_claim("attitude_comparable", text["attitude_comparable"], every, COMPARABLE,
                    ratios, paper, "rp"),
        _threshold_claim("yaw_2x", text["yaw_2x"], hover, YAW_2X, ratios, paper, "yaw"),
        _threshold_claim("yaw_2to1", text["yaw_2to1"], rect, YAW_2X, ratios, paper, "yaw"),
        _band_claim("fig8_xy", text["fig8_xy"], fig8, FIG8_XY, ratios, paper, "xy"),
        _offset_claim("pid_z_offset", text["pid_z_offset"], rows, "hover", "alt_offset_cm",
                      "altitude offset (+ above; second half of the hover)",
                      f"{_paper_z(paper, 'table2')}, a 10-20 cm steady-state error below the "
                      "setpoint",
                      lambda iv: band_side(iv, lo, hi), "inside",
                      f"reproduced where the interval lies inside [{lo:g}, {hi:g}] cm"),
        _offset_claim("rect_z_undershoot", text["rect_z_undershoot"], rows, "rectangle",
                      "alt_offset_cm", "altitude offset (+ above; second half of the rectangle)",
                      f"{_paper_z(paper, 'table3')}, below the reference in every case",
                      lambda iv: interval_side(iv, 0.0), "below",
                      "reproduced where the interval lies below 0"),
        _offset_claim("fig8_no_z_offset", text["fig8_no_z_offset"], rows, "figure8",
                      "alt_offset_cm", "altitude offset (+ above; second half of the figure eight)",
                      "no steady-state altitude offset (after an initial error reduced within "
                      "10 s)", lambda iv: band_side(iv, *NO_Z_OFFSET), "inside",
                      f"reproduced where the interval lies inside [{NO_Z_OFFSET[0]:g}, "
                      f"{NO_Z_OFFSET[1]:g}] cm"),
        _offset_claim("rect_x_overshoot", text["rect_x_overshoot"], rows, "rectangle",
                      "x_edge_cm", "mean X error on the rectangle's +X edge (+: beyond it)",
                      "a consistent +X overshoot, with and without disturbances",
                      lambda iv: interval_side(iv, 0.0), "above",
                      "reproduced where the interval lies above 0"),
    ] + ([_mixer_claim(text["simple_mixer_crash"], mix_ends)] if mix_ends is not None else [])


def finetune_claims(before: Sequence[Mapping[str, Any]], after: Sequence[Mapping[str, Any]],
                    paper: Mapping[str, Any], sets: tuple[str, str]) -> list[Claim]:
    """Figure 9's before/after fine-tuning: the same flights (hover, nominal, by seed) with the
    SMC's stage-1 set (``before``) and its fine-tuned set (``after``; rows of
    :func:`~quadsmc_gym.paper.tables.metric_rows`); ``sets`` names the two. Paired by seed,
    seeds where either crashed left out and counted."""
    text = {c["id"]: (c["text"], c["section"]) for c in paper["claims"]}
    b = {int(r["seed"]): r for r in before}
    a = {int(r["seed"]): r for r in after}
    seeds = sorted(set(b) & set(a))
    cb, ca = sum(bool(b[s]["crashed"]) for s in seeds), sum(bool(a[s]["crashed"]) for s in seeds)
    ok = [s for s in seeds if not (b[s]["crashed"] or a[s]["crashed"])]
    crashes = (f"stage 1 (`{sets[0]}`) crashed {cb}, fine-tuned (`{sets[1]}`) {ca} of "
               f"{len(seeds)}")

    def ratio(metric: str) -> dict[str, Any]:
        v = [b[s][metric] / a[s][metric] for s in ok
             if _usable(b[s].get(metric)) and _usable(a[s].get(metric))]
        return ratio_interval(v) if v else {"geomean": math.nan, "ci_low": math.nan,
                                            "ci_high": math.nan, "n": 0}

    def mean(rs: Mapping[int, Mapping[str, Any]], metric: str) -> dict[str, Any]:
        return t_interval([rs[s][metric] for s in ok if math.isfinite(rs[s][metric])])

    def side(iv: Mapping[str, Any], threshold: float) -> str:
        return crash_side(iv, cb, ca, threshold)  # the set that crashed less is ahead

    y = ratio("rms_y_cm")
    yaw_b, yaw_a = mean(b, "max_yaw_err_deg"), mean(a, "max_yaw_err_deg")
    yaw_drop = t_interval([b[s]["max_yaw_err_deg"] - a[s]["max_yaw_err_deg"] for s in ok])
    parts = [side(y, FINETUNE_Y), side(yaw_drop, 0.0)]
    ft = Claim("finetune", *text["finetune"],
               "Y position error about 2x smaller; max yaw error +-5 deg -> +-2 deg",
               f"stage 1 / fine-tuned Y RMS {interval_text(y)} (reproduced where the "
               f"interval lies above {FINETUNE_Y:g}x); max yaw error "
               f"{interval_text(yaw_b, ' deg', 1)} -> "
               f"{interval_text(yaw_a, ' deg', 1)} ({crashes})",
               _overall(parts, "above").replace("cells", "parts"))
    pk_b, pk_a = mean(b, "pwm_peak_pct"), mean(a, "pwm_peak_us")
    red = ratio("pwm_peak_us")
    rms_b, rms_a = mean(b, "pwm_chatter_us"), mean(a, "pwm_chatter_us")
    parts = [interval_side(pk_b, CHATTER_BEFORE_PCT) if cb == 0 else "below",
             side(red, CHATTER_REDUCTION)]
    ch = Claim("chatter_peak", *text["chatter_peak"],
               "peak deviation > 20 % of the 1000 us range before; 50 us after (4x less)",
               f"peak deviation before {interval_text(pk_b, ' %', 1)} of the range (reproduced "
               f"where it lies above {CHATTER_BEFORE_PCT:g} %), after "
               f"{interval_text(pk_a, ' us', 0)}; "
               f"stage 1 / fine-tuned peak {interval_text(red)} (reproduced where "
               f"it lies above {CHATTER_REDUCTION:g}x); RMS "
               f"{interval_text(rms_b, ' us', 1)} -> "
               f"{interval_text(rms_a, ' us', 1)} ({crashes})",
               _overall(parts, "above").replace("cells", "parts"))
    return [ft, ch]


def claims_markdown(items: Sequence[Claim], n_seeds: int) -> list[str]:
    """The claims as one table: claim (section), paper, here (95 % intervals), verdict."""
    lines = [f"| claim (section) | paper | here (geometric mean or mean [95 % interval] over "
             f"{n_seeds} seeds, with crash counts) | verdict |",
             "|---|---|---|---|"]
    for c in items:
        lines.append(f"| {c.text} ({c.section}) | {c.paper} | {c.here} | {c.verdict} |")
    return lines


def story(ratios: Mapping[tuple[str, str], Mapping[str, Any]], paper: Mapping[str, Any],
          world: str, gains: str, n_seeds: int, extra: Sequence[str] = (),
          basis: str = "the onboard estimate") -> str:
    """The report's opening paragraph for one protocol: does SMC + DOB beat the PID under
    disturbances, and when? Every number comes from ``ratios`` (:func:`cell_ratios`); ``gains``
    says what the controllers fly; ``extra``: more sentences (the sensitivity studies' leads).
    A cell's side counts its crashes (:func:`cell_side`)."""
    groups: dict[str, list[str]] = {"above": [], "across": [], "below": [], "open": []}
    for (traj, scen), r in ratios.items():
        groups[cell_side(r)].append(f"{_label(traj, scen)} {cell_text(r)}")

    def dist(names: Sequence[str]) -> list[float]:
        return [ratios[c]["pos"]["geomean"] for c in ratios if c[1] in names
                and math.isfinite(ratios[c]["pos"]["geomean"])]

    def gm(v: Sequence[float]) -> float:
        return ratio_interval(v)["geomean"] if v else math.nan

    nominal, disturbed = gm(dist(("nominal",))), gm(dist(DISTURBED))
    p_nom = gm([paper_ratio(paper, t, sc) for t, sc in ratios if sc == "nominal"])
    p_dis = gm([paper_ratio(paper, t, sc) for t, sc in ratios if sc in DISTURBED])
    crashed = {c: sum(r.get(f"crashed_{c}", 0) for r in ratios.values()) for c in ("pid", "smc")}
    flown = sum(r["seeds"] for r in ratios.values())
    s = [f"In the `{world}` world, with {gains}, over {n_seeds} seeds, PID/SMC eq.-16 "
         f"position ratios scored on {basis} (> 1: the SMC tracks better; 95 % intervals; "
         "a controller that crashed in more seeds of a cell is behind in it):"]
    s.append(f"the SMC is better in {len(groups['above'])} of {len(ratios)} cells"
             + (f" ({'; '.join(groups['above'])})" if groups["above"] else "")
             + f", no difference is shown in {len(groups['across'])}"
             + (f" ({'; '.join(groups['across'])})" if groups["across"] else "")
             + f", the PID is better in {len(groups['below'])}"
             + (f" ({'; '.join(groups['below'])})" if groups["below"] else "")
             + (f", and crashes leave no interval in {len(groups['open'])}"
                f" ({'; '.join(groups['open'])})" if groups["open"] else "") + ".")
    s.append(f"Crashes over the {flown} paired seeds of the tables: PID {crashed['pid']}, "
             f"SMC {crashed['smc']}.")
    if math.isfinite(nominal) and math.isfinite(disturbed):
        s.append(f"Averaged geometrically over the seeds both flew, the ratio is {nominal:.2f}x "
                 f"without a disturbance and {disturbed:.2f}x with a payload or the fan (paper, "
                 f"the same cells: {p_nom:.2f}x and {p_dis:.2f}x); "
                 + ("the SMC's advantage grows under disturbances."
                    if disturbed > 1.1 * nominal else
                    "it shrinks under disturbances." if disturbed < nominal / 1.1 else
                    "a disturbance changes it little."))
    s.extend(extra)
    return " ".join(s)


def answer_table(protocols: Sequence[tuple[str, str, str, Mapping[tuple[str, str], Any]]],
                 paper: Mapping[str, Any]) -> list[str]:
    """The report's answer at a glance, as markdown lines: per protocol ``(title, SMC set, PID
    set, cell ratios)`` (:func:`cell_ratios`) how many of the table cells each controller wins
    (a cell's side counts its crashes, :func:`cell_side`), the crashes, and the geometric-mean
    PID/SMC eq.-16 position ratio without and with a disturbance; the paper's real flights in
    the last row."""
    def gm(v: Sequence[float]) -> str:
        v = [x for x in v if math.isfinite(x)]
        return f"{ratio_interval(v)['geomean']:.2f}x" if v else "-"

    head = ["| protocol | SMC / PID gains | SMC better | no difference shown | PID better | "
            "crashes, PID / SMC | PID/SMC without a disturbance | with a payload or the fan |",
            "|---|---|---|---|---|---|---|---|"]
    rows = []
    cells: Sequence[tuple[str, str]] = ()
    for title, smc, pid, ratios in protocols:
        sides = [cell_side(r) for r in ratios.values()]
        cells = list(ratios)
        crashed = [sum(r.get(f"crashed_{c}", 0) for r in ratios.values()) for c in ("pid", "smc")]
        flown = sum(r["seeds"] for r in ratios.values())
        nominal = gm([r["pos"]["geomean"] for c, r in ratios.items() if c[1] == "nominal"])
        disturbed = gm([r["pos"]["geomean"] for c, r in ratios.items() if c[1] in DISTURBED])
        rows.append(f"| {title} | `{smc}` / `{pid}` | {sides.count('above')} of {len(sides)} | "
                    f"{sides.count('across') + sides.count('open')} | {sides.count('below')} | "
                    f"{crashed[0]} / {crashed[1]} of {flown} | {nominal} | {disturbed} |")
    real = {c: paper_ratio(paper, *c) for c in cells}
    rows.append(f"| the paper (real flights) | - | {sum(v > 1 for v in real.values())} of "
                f"{len(real)} | - | {sum(v < 1 for v in real.values())} | - | "
                f"{gm([v for c, v in real.items() if c[1] == 'nominal'])} | "
                f"{gm([v for c, v in real.items() if c[1] in DISTURBED])} |")
    return head + rows
