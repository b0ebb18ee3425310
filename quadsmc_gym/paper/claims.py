"""The report's claims: each of the paper's section-4/5 claims with the paper's number, ours with
its 95 % interval and a verdict, and the one-paragraph answer the report opens with.

The comparison unit is a *cell* (trajectory, scenario) of Tables 2-4: per seed the PID/SMC ratio
of an eq.-16 total (PID over SMC: > 1 means the SMC tracks better), paired by seed (both
controllers met the same seed's noise and wind), summarised as the geometric mean with the
t-interval of the log ratios (:func:`quadsmc_gym.paper.stats.ratio_interval`). A seed where
either controller crashed is left out of the ratio and counted. A cell's side of a
threshold r0 (a tie is r0 = 1) is :func:`quadsmc_gym.paper.stats.interval_side`'s: ``above``,
``below``, ``across`` (the interval contains r0) or ``open`` (fewer than two usable seeds).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from quadsmc_gym.paper.stats import interval_side, interval_text, ratio_interval, t_interval
from quadsmc_gym.paper.tables import SCENARIO_LABELS, TABLES, paper_totals

__all__ = ["Claim", "cell_ratios", "cell_text", "claims", "claims_markdown", "paper_ratio",
           "story"]

DISTURBED = ("weight_cm", "weight_offset", "wind", "wind_weight")
"""The scenarios with a disturbance (payload or fan)."""
SEVERE = ("wind", "wind_weight")
"""The paper's "severe disturbances": the fan wind, with and without the payload."""
COMPARABLE = (0.5, 2.0)
"""PID/SMC attitude ratios counted "comparable" (within 2x either way; the paper's own eq.-16
attitude ratios span 0.93-2.17x)."""


def cell_ratios(rows: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str], dict[str, Any]]:
    """(trajectory, scenario) -> ``{"pos": interval, "att": interval, "seeds": n, "crashed":
    k, "crashed_pid": k1, "crashed_smc": k2}``: the paired PID/SMC ratios of ``pos_total_cm``
    and ``att_total_deg`` over the seeds flown by both controllers (improved mixer only), a
    seed where either crashed left out and counted (k), and each controller's crashes."""
    by: dict[tuple[str, str], dict[int, dict[str, Mapping[str, Any]]]] = {}
    for r in rows:
        if r.get("mixer", "improved") != "improved":
            continue
        by.setdefault((r["trajectory"], r["scenario"]), {}).setdefault(
            int(r["seed"]), {})[r["controller"]] = r
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for cell, seeds in by.items():
        pairs = [(s["pid"], s["smc"]) for s in seeds.values() if "pid" in s and "smc" in s]
        ok = [(p, s) for p, s in pairs if not (p["crashed"] or s["crashed"])
              and all(math.isfinite(x[m]) and x[m] > 0 for x in (p, s)
                      for m in ("pos_total_cm", "att_total_deg"))]
        rec: dict[str, Any] = {"seeds": len(pairs), "crashed": len(pairs) - len(ok),
                               "crashed_pid": sum(bool(p["crashed"]) for p, _ in pairs),
                               "crashed_smc": sum(bool(s["crashed"]) for _, s in pairs)}
        for key, m in (("pos", "pos_total_cm"), ("att", "att_total_deg")):
            rec[key] = (ratio_interval([p[m] / s[m] for p, s in ok]) if ok else
                        {"geomean": math.nan, "ci_low": math.nan, "ci_high": math.nan, "n": 0})
        out[cell] = rec
    return out


def cell_text(cell: Mapping[str, Any], key: str = "pos") -> str:
    """A cell's ratio with its interval and, if any, each controller's crashes (``PID crashed
    10 of 10``): a crash is a result, not a missing number."""
    text = interval_text(cell[key])
    crashes = [f"{c.upper()} crashed {cell[f'crashed_{c}']} of {cell['seeds']}"
               for c in ("pid", "smc") if cell.get(f"crashed_{c}")]
    return text + (f" ({', '.join(crashes)})" if crashes else "")


def paper_ratio(paper: Mapping[str, Any], traj: str, scen: str, which: str = "pos") -> float:
    """The paper's PID/SMC ratio of an eq.-16 total (``pos`` or ``att``) in one cell."""
    tid = next(t for t, (tr, _) in TABLES.items() if tr == traj)
    cell = paper["tables"][tid]["values"][scen]
    i = 0 if which == "pos" else 1
    return paper_totals(cell, "pid")[i] / paper_totals(cell, "smc")[i]


@dataclass(frozen=True)
class Claim:
    """One claim: the paper's words and section, its number, ours, and the verdict."""

    id: str
    text: str
    section: str
    paper: str
    here: str
    verdict: str


def _cells(traj_scen: Sequence[tuple[str, str]], ratios: Mapping, paper: Mapping,
           threshold: float) -> tuple[str, str, list[str]]:
    ours, theirs, verdicts = [], [], []
    for traj, scen in traj_scen:
        r = ratios.get((traj, scen))
        if r is None:
            continue
        label = f"{traj} {SCENARIO_LABELS[scen].lower()}"
        theirs.append(f"{label} {paper_ratio(paper, traj, scen):.1f}x")
        ours.append(f"{label} {cell_text(r)}")
        verdicts.append(interval_side(r["pos"], threshold))
    return "; ".join(theirs), "; ".join(ours), verdicts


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


def _ratio_claim(cid: str, text: tuple[str, str], cells: Sequence[tuple[str, str]],
                 threshold: float, ratios: Mapping, paper: Mapping) -> Claim:
    """A "the SMC is more than ``threshold`` x better" claim over ``cells``."""
    p, h, v = _cells(cells, ratios, paper, threshold)
    return Claim(cid, *text, p, h, _overall(v))


def _position_claim(text: tuple[str, str], rows: Sequence[Mapping[str, Any]],
                    paper: Mapping) -> Claim:
    """The SMC's position RMS below 10 cm on every axis of every flight."""
    smc = [r for r in rows if r["controller"] == "smc" and r.get("mixer", "improved") ==
           "improved"]
    axes = [(r.get(f"rms_{a}_cm", math.nan), a, r) for r in smc for a in "xyz"]
    axes = [x for x in axes if math.isfinite(x[0])]
    tables = paper["tables"]
    paper_worst = max(tables[t]["values"][s]["smc"][k] for t in tables
                      for s in tables[t]["values"] for k in ("x_cm", "y_cm", "z_cm"))
    if not axes:
        return Claim("pos_rms_below_10cm", *text, f"worst SMC axis RMS {paper_worst:.2f} cm",
                     "n/a", "n/a")
    v, a, r = max(axes, key=lambda x: x[0])
    return Claim("pos_rms_below_10cm", *text, f"worst SMC axis RMS {paper_worst:.2f} cm",
                 f"worst SMC axis RMS of any flight {v:.2f} cm ({a.upper()}, {r['trajectory']} "
                 f"{SCENARIO_LABELS[r['scenario']].lower()}, seed {r['seed']})",
                 "reproduced" if v < 10 else "not reproduced")


def _attitude_claim(text: tuple[str, str], ratios: Mapping, paper: Mapping) -> Claim:
    """Roll/pitch "comparable": the eq.-16 attitude ratio's interval inside
    :data:`COMPARABLE` in every cell."""
    lo, hi = COMPARABLE
    att = [r["att"] for r in ratios.values()]
    span = [iv["geomean"] for iv in att if math.isfinite(iv["geomean"])]
    inside = [iv for iv in att if math.isfinite(iv["geomean"])
              and lo <= iv["ci_low"] and iv["ci_high"] <= hi]
    paper_att = [paper_ratio(paper, tr, s, "att") for tr, scens in TABLES.values()
                 for s in scens]
    return Claim(
        "attitude_comparable", *text,
        f"PID/SMC eq.-16 attitude {min(paper_att):.2f}-{max(paper_att):.2f}x",
        f"PID/SMC eq.-16 attitude {min(span):.2f}-{max(span):.2f}x; the 95 % interval inside "
        f"[{lo:g}, {hi:g}] in {len(inside)} of {len(att)} cells" if span else "n/a",
        "reproduced" if span and len(inside) == len(att) else
        "partly" if inside else "not reproduced")


def _pid_z_claim(text: tuple[str, str], rows: Sequence[Mapping[str, Any]],
                 paper: Mapping) -> Claim:
    """The PID's 10-20 cm hover Z error (Table 2)."""
    scens = TABLES["table2"][1]
    zs = {s: t_interval([r["rms_z_cm"] for r in rows if r["controller"] == "pid"
                         and r["trajectory"] == "hover" and r["scenario"] == s
                         and r.get("mixer", "improved") == "improved"]) for s in scens}
    zs = {s: iv for s, iv in zs.items() if iv["n"]}
    pz = [paper["tables"]["table2"]["values"][s]["pid"]["z_cm"] for s in scens]
    highs = [iv["ci_high"] for iv in zs.values() if math.isfinite(iv["ci_high"])]
    return Claim(
        "pid_z_offset", *text, f"PID hover Z RMS {min(pz):.1f}-{max(pz):.1f} cm",
        "PID hover Z RMS " + "; ".join(f"{SCENARIO_LABELS[s].lower()} "
                                       f"{interval_text(iv, ' cm')}" for s, iv in zs.items()),
        "reproduced" if zs and all(iv["ci_low"] >= 10 for iv in zs.values()) else
        "not reproduced: the PX4-style PID's velocity integrator removes a constant Z offset in "
        "simulation" if highs and max(highs) < 10 else "undecided")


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
                 "simple mixer crashed halfway (centred payload); improved finished",
                 "; ".join(parts), verdict)


def claims(rows: Sequence[Mapping[str, Any]], ratios: Mapping, mix_ends: Mapping[
        tuple[str, str], tuple[str, float]], paper: Mapping[str, Any]) -> list[Claim]:
    """The paper's claims (``paper["claims"]`` but the PSO one, which ``docs/tuning`` measures)
    with ours. ``rows``: :func:`~quadsmc_gym.paper.tables.metric_rows`; ``ratios``:
    :func:`cell_ratios`; ``mix_ends``: (scenario, mixer) -> (termination, seconds flown) of the
    mixer flights."""
    text = {c["id"]: (c["text"], c["section"]) for c in paper["claims"]}
    return [
        _ratio_claim("nominal_2x", text["nominal_2x"],
                     [(t, "nominal") for t, _ in TABLES.values()], 2.0, ratios, paper),
        _ratio_claim("disturbed_5x", text["disturbed_5x"], [("hover", s) for s in SEVERE], 5.0,
                     ratios, paper),
        _position_claim(text["pos_rms_below_10cm"], rows, paper),
        _attitude_claim(text["attitude_comparable"], ratios, paper),
        _pid_z_claim(text["pid_z_offset"], rows, paper),
        _mixer_claim(text["simple_mixer_crash"], mix_ends),
    ]


def claims_markdown(items: Sequence[Claim], n_seeds: int) -> list[str]:
    """The claims as one table: claim (section), paper, here (95 % intervals), verdict."""
    lines = [f"| claim (section) | paper | here (PID/SMC eq.-16 position unless stated; "
             f"geometric mean [95 % interval] over {n_seeds} seeds) | verdict |",
             "|---|---|---|---|"]
    for c in items:
        lines.append(f"| {c.text} ({c.section}) | {c.paper} | {c.here} | {c.verdict} |")
    return lines


def story(ratios: Mapping[tuple[str, str], Mapping[str, Any]], paper: Mapping[str, Any],
          world: str, gains: str, n_seeds: int, extra: Sequence[str] = ()) -> str:
    """The report's opening paragraph: does SMC + DOB beat the PID under disturbances, and when?
    Every number comes from ``ratios`` (:func:`cell_ratios`); ``extra``: more sentences (the
    sensitivity studies' leads)."""
    groups: dict[str, list[str]] = {"above": [], "across": [], "below": [], "open": []}
    for (traj, scen), r in ratios.items():
        groups[interval_side(r["pos"])].append(
            f"{traj} {SCENARIO_LABELS[scen].lower()} {cell_text(r)}")

    def dist(names: Sequence[str]) -> list[float]:
        return [ratios[c]["pos"]["geomean"] for c in ratios if c[1] in names
                and math.isfinite(ratios[c]["pos"]["geomean"])]

    def gm(v: Sequence[float]) -> float:
        return ratio_interval(v)["geomean"] if v else math.nan

    nominal, disturbed = gm(dist(("nominal",))), gm(dist(DISTURBED))
    p_nom = gm([paper_ratio(paper, t, sc) for t, sc in ratios if sc == "nominal"])
    p_dis = gm([paper_ratio(paper, t, sc) for t, sc in ratios if sc in DISTURBED])
    s = [f"**Does SMC + DOB beat a PID under disturbances, and when?** In the `{world}` world, "
         f"with both controllers flying the `{gains}` gains, over {n_seeds} seeds, PID/SMC "
         "eq.-16 position ratios (> 1: the SMC tracks better; 95 % intervals):"]
    s.append(f"the SMC is better in {len(groups['above'])} of {len(ratios)} cells"
             + (f" ({'; '.join(groups['above'])})" if groups["above"] else "")
             + f", no difference is shown in {len(groups['across'])}"
             + (f" ({'; '.join(groups['across'])})" if groups["across"] else "")
             + f", the PID is better in {len(groups['below'])}"
             + (f" ({'; '.join(groups['below'])})" if groups["below"] else "")
             + (f", and crashes leave no interval in {len(groups['open'])}"
                f" ({'; '.join(groups['open'])})" if groups["open"] else "") + ".")
    if math.isfinite(nominal) and math.isfinite(disturbed):
        s.append(f"Averaged geometrically, the ratio is {nominal:.2f}x without a disturbance and "
                 f"{disturbed:.2f}x with a payload or the fan (paper, the same cells: "
                 f"{p_nom:.2f}x and {p_dis:.2f}x); "
                 + ("the SMC's advantage grows under disturbances."
                    if disturbed > 1.1 * nominal else
                    "it shrinks under disturbances." if disturbed < nominal / 1.1 else
                    "a disturbance changes it little."))
    s.extend(extra)
    return " ".join(s)
