"""The report's claims and opening paragraph (paper.claims): paired ratios, verdicts, one story."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadsmc_gym.paper.claims import cell_ratios, claims, claims_markdown, paper_ratio, story
from quadsmc_gym.paper.stats import interval_side, interval_text, ratio_interval
from quadsmc_gym.paper.tables import TABLES, load_paper_results

PAPER = load_paper_results()


def _row(traj: str, scen: str, ctrl: str, seed: int, pos: float, att: float = 2.0,
         crashed: bool = False, z: float = 1.0, alt: float = 0.0, yaw: float = 1.0,
         rp: float | None = None, x_edge: float = 0.0) -> dict:
    return {"trajectory": traj, "scenario": scen, "controller": ctrl, "mixer": "improved",
            "seed": seed, "pos_total_cm": pos, "att_total_deg": att, "crashed": crashed,
            "rms_x_cm": pos / 2, "rms_y_cm": pos / 2, "rms_z_cm": z, "alt_offset_cm": alt,
            "rms_yaw_deg": yaw, "rp_total_deg": att if rp is None else rp,
            "xy_total_cm": pos / math.sqrt(2), "x_edge_cm": x_edge}


def _rows(ratio: dict[tuple[str, str], float], seeds: int = 6) -> list[dict]:
    """Rows whose per-seed PID/SMC position ratios scatter by +-10 % around ``ratio``."""
    rng = np.random.default_rng(0)
    out = []
    for (traj, scen), r in ratio.items():
        for s in range(seeds):
            smc = 2.0
            out.append(_row(traj, scen, "smc", s, smc))
            out.append(_row(traj, scen, "pid", s, smc * r * (1 + 0.1 * rng.uniform(-1, 1)),
                            z=12.0, alt=-12.0 + 0.5 * rng.uniform(-1, 1)))
    return out


ALL_CELLS = [(tr, s) for tr, scens in TABLES.values() for s in scens]


def test_cell_ratios_pair_by_seed_and_leave_crashed_seeds_out() -> None:
    rows = [_row("hover", "wind", "smc", 0, 2.0), _row("hover", "wind", "pid", 0, 4.0),
            _row("hover", "wind", "smc", 1, 1.0), _row("hover", "wind", "pid", 1, 4.0),
            _row("hover", "wind", "smc", 2, 1.0, crashed=True),
            _row("hover", "wind", "pid", 2, 9.0)]
    r = cell_ratios(rows)[("hover", "wind")]
    assert r["seeds"] == 3 and r["crashed"] == 1 and r["pos"]["n"] == 2
    assert r["pos"]["geomean"] == pytest.approx(math.sqrt(2.0 * 4.0))  # seeds 0 and 1 only
    assert r["pos"] == ratio_interval([2.0, 4.0])


def test_verdicts_follow_the_intervals_against_the_paper_thresholds() -> None:
    ratios = {c: 3.0 for c in ALL_CELLS}  # above 2 everywhere, below 5 everywhere
    rows = _rows(ratios)
    cells = cell_ratios(rows)
    ends = {(s, m): ("completed", 40.0) for s in ("weight_cm", "weight_offset")
            for m in ("simple", "improved")}
    found = {c.id: c for c in claims(rows, cells, ends, PAPER)}
    assert found["nominal_2x"].verdict == "reproduced"
    assert found["disturbed_5x"].verdict == "not reproduced"
    assert found["pos_rms_below_10cm"].verdict == "reproduced"
    assert found["simple_mixer_crash"].verdict == "not reproduced with either payload"
    assert found["pid_z_offset"].verdict == "reproduced"  # the PID rows fly 12 cm below
    assert "8.1x" in found["nominal_2x"].paper  # hover, Table 2: 8.11x
    md = claims_markdown(list(found.values()), 6)
    assert len(md) == 2 + len(found) and "over 6 seeds" in md[0]


def test_story_counts_every_cell_once_on_its_side_of_one() -> None:
    ratios = {c: (3.0 if c[1] in ("wind", "wind_weight") else 1.0 if c[1] == "nominal"
                  else 0.3) for c in ALL_CELLS}
    cells = cell_ratios(_rows(ratios, seeds=8))
    sides = [interval_side(cells[c]["pos"]) for c in ALL_CELLS]
    text = story(cells, PAPER, "lab", "both flying `pso_hybrid`", 8)
    assert f"better in {sides.count('above')} of 11 cells" in text
    assert f"the PID is better in {sides.count('below')}" in text
    assert sides.count("above") == 2 and sides.count("below") == 6
    assert "the `lab` world" in text and "`pso_hybrid`" in text
    nominal_paper = math.exp(np.mean([math.log(paper_ratio(PAPER, t, "nominal"))
                                      for t in ("hover", "rectangle", "figure8")]))
    assert f"{nominal_paper:.2f}x" in text


def test_interval_helpers() -> None:
    iv = ratio_interval([1.5, 2.0, 2.5])
    assert interval_side(iv) == "above" and interval_side(iv, 5.0) == "below"
    assert interval_side(iv, 2.0) == "across" and interval_side(ratio_interval([2.0])) == "open"
    assert interval_text(iv).startswith(f"{iv['geomean']:.2f}x [")
    assert interval_text(ratio_interval([2.0])) == "2.00x (1 seed)"
    assert interval_text(None) == "n/a"


ENDS = {(s, m): ("completed", 40.0) for s in ("weight_cm", "weight_offset")
        for m in ("simple", "improved")}


def _claims(rows: list[dict]) -> dict:
    return {c.id: c for c in claims(rows, cell_ratios(rows), ENDS, PAPER)}


def test_every_ratio_carries_both_crash_counts_and_crashes_decide_a_cell() -> None:
    """A crash is a result: every ratio text names both controllers' crashes (also when there
    are none), and a cell where the SMC crashed in more seeds is not an SMC win, however well
    its survivors flew (the old code printed survivors' ratios alone and sided by them)."""
    from quadsmc_gym.paper.claims import cell_side, cell_text

    rows = _rows({c: 3.0 for c in ALL_CELLS})
    cells = cell_ratios(rows)
    assert cell_text(cells[("hover", "nominal")]).endswith("(crashed PID 0, SMC 0 of 6)")
    for s in (3, 4, 5):  # the SMC crashes 3 of 6 hover-wind seeds; the rest fly 3x better
        next(r for r in rows if r["scenario"] == "wind" and r["trajectory"] == "hover"
             and r["controller"] == "smc" and r["seed"] == s)["crashed"] = True
    cells = cell_ratios(rows)
    wind = cells[("hover", "wind")]
    assert interval_side(wind["pos"]) == "above"  # the survivors alone would say SMC
    assert cell_side(wind) == "below"  # ... but the SMC crashed more: the PID is ahead
    assert "crashed PID 0, SMC 3 of 6; ratio over the 3 seeds both flew" in cell_text(wind)
    text = story(cells, PAPER, "lab", "x", 6)
    assert "the PID is better in 1 (hover wind" in text and "SMC 3." in text
    found = _claims(rows)
    assert "SMC 3 of 6" in found["disturbed_5x"].here
    assert found["pos_rms_below_10cm"].verdict == "not reproduced"  # "always maintained"
    assert "SMC crashed 3 of" in found["pos_rms_below_10cm"].here
    for c in found.values():  # every claim on ratios names the crashes
        if "PID/SMC" in c.here:
            assert "crashed PID" in c.here, c.id


def test_yaw_claims_are_present_and_scored_on_the_yaw_ratio() -> None:
    rows = _rows({c: 1.0 for c in ALL_CELLS})
    for r in rows:  # the PID's yaw error 2.5x the SMC's, every other error equal
        r["rms_yaw_deg"] = 2.5 * (1 + 0.02 * r["seed"]) if r["controller"] == "pid" else 1.0
    found = _claims(rows)
    assert found["yaw_2x"].verdict == "reproduced" and "2.3x" in found["yaw_2x"].paper
    assert found["yaw_2to1"].verdict == "reproduced"
    assert found["yaw_2x"].section == "4.3.1" and found["yaw_2to1"].section == "4.3.2"
    g = math.exp(np.mean([math.log(2.5 * (1 + 0.02 * k)) for k in range(6)]))
    assert f"hover nominal {g:.2f}x [" in found["yaw_2x"].here
    for r in rows:
        if r["controller"] == "pid":
            r["rms_yaw_deg"] = 1.1 * (1 + 0.02 * r["seed"])
    assert _claims(rows)["yaw_2x"].verdict == "not reproduced"


def test_roll_and_pitch_claim_leaves_yaw_out() -> None:
    """Equal roll and pitch, the PID's eq.-16 attitude 5x the SMC's through yaw alone: the
    paper's "pitch and roll errors were comparable" holds (the old claim, on the attitude total
    with yaw, said it did not)."""
    rows = _rows({c: 1.0 for c in ALL_CELLS})
    for r in rows:
        r["rp_total_deg"] = 1.5 * (1 + 0.01 * r["seed"])
        r["att_total_deg"] = (5.0 if r["controller"] == "pid" else 1.0) * r["rp_total_deg"]
    c = _claims(rows)["attitude_comparable"]
    assert c.verdict == "reproduced" and "roll-and-pitch" in c.here
    assert "PID/SMC roll-and-pitch" in c.paper and "rectangle nominal 0.6x" in c.paper


def test_z_claims_are_signed_offsets_after_settling() -> None:
    """The PID 12 cm BELOW the setpoint reproduces the hover's 10-20 cm steady-state error and
    the rectangle's undershoot; 12 cm above reproduces neither (a sign matters, an RMS has
    none); the figure eight's "not present" holds for an offset within 5 cm only."""
    rows = _rows({c: 1.0 for c in ALL_CELLS})
    found = _claims(rows)  # _rows: the PID sits 12 cm below everywhere
    assert found["pid_z_offset"].verdict == "reproduced"
    assert found["rect_z_undershoot"].verdict == "reproduced"
    assert found["fig8_no_z_offset"].verdict == "not reproduced"
    for r in rows:
        r["alt_offset_cm"] = -r["alt_offset_cm"] if r["controller"] == "pid" else 0.0
    found = _claims(rows)
    assert found["pid_z_offset"].verdict == "not reproduced"
    assert found["rect_z_undershoot"].verdict == "not reproduced"
    for r in rows:
        r["alt_offset_cm"] = 0.3 * (r["seed"] - 2.5)
    assert _claims(rows)["fig8_no_z_offset"].verdict == "reproduced"


def test_figure_eight_xy_band_and_rectangle_x_overshoot() -> None:
    rows = _rows({c: (1.3 if c[0] == "figure8" else 1.0) for c in ALL_CELLS})
    for r in rows:
        if r["trajectory"] == "rectangle" and r["controller"] == "pid":
            r["x_edge_cm"] = 4.0 + 0.2 * r["seed"]  # beyond the +X edge
    found = _claims(rows)
    assert found["fig8_xy"].verdict == "reproduced" and "1.5x" in found["fig8_xy"].paper
    assert found["rect_x_overshoot"].verdict == "reproduced"
    rows = _rows({c: (2.5 if c[0] == "figure8" else 1.0) for c in ALL_CELLS})
    found = _claims(rows)
    assert found["fig8_xy"].verdict == "not reproduced"  # 2.5x is outside "1.2-1.5"
    assert found["rect_x_overshoot"].verdict.startswith("partly")  # 0 cm: undecided


def test_mixer_claim_says_a_hanging_weight() -> None:
    c = _claims(_rows({c: 1.0 for c in ALL_CELLS}))["simple_mixer_crash"]
    assert "a hanging weight" in c.paper and "centred" not in c.paper


def test_finetune_claims_pair_the_two_sets_by_seed() -> None:
    from quadsmc_gym.paper.claims import finetune_claims

    def fr(seed: int, y: float, yaw: float, peak_us: float, crashed: bool = False) -> dict:
        return {"seed": seed, "rms_y_cm": y, "max_yaw_err_deg": yaw, "pwm_peak_us": peak_us,
                "pwm_peak_pct": peak_us / 10.0, "pwm_chatter_us": peak_us / 3,
                "crashed": crashed}

    before = [fr(s, 2.0 + 0.05 * s, 5.0, 220.0 + s) for s in range(5)]
    after = [fr(s, 1.0, 2.0 + 0.1 * s, 50.0) for s in range(5)]
    ft, ch = finetune_claims(before, after, PAPER, ("pso_paper", "paper"))
    assert ft.verdict == "reproduced" and ch.verdict == "reproduced"
    assert "`pso_paper`" in ft.here and "crashed 0" in ft.here
    after = [fr(s, 1.0, 2.0, 200.0) for s in range(5)]  # no chatter reduction
    _, ch = finetune_claims(before, after, PAPER, ("pso_paper", "paper"))
    assert ch.verdict.startswith("partly")
    after[0]["crashed"] = True  # the fine-tuned set crashed once: it is behind
    ft, _ = finetune_claims(before, after, PAPER, ("pso_paper", "paper"))
    assert ft.verdict == "not reproduced" and "(`paper`) 1 of 5" in ft.here


def test_the_answer_table_counts_each_protocols_cells_and_sets_the_paper_beside() -> None:
    from quadsmc_gym.paper.claims import answer_table

    ratios = {c: (3.0 if c[1] in ("wind", "wind_weight") else 1.0 if c[1] == "nominal"
                  else 0.3) for c in ALL_CELLS}
    rows = _rows(ratios, seeds=8)
    # one crash of the SMC in a PID-better cell: still the PID's, and counted in the table
    for r in rows:
        if (r["trajectory"], r["scenario"], r["controller"], r["seed"]) == \
                ("hover", "weight_cm", "smc", 0):
            r["crashed"] = True
    cells = cell_ratios(rows)
    table = answer_table([("Reproduction", "paper", "paper", cells)], PAPER)
    assert table[0].startswith("| protocol |") and len(table) == 4
    ours, real = table[2], table[3]
    assert "| 2 of 11 | 3 | 6 |" in ours            # 2 fan cells, 3 nominal ties, 6 payloads
    assert "| 0 / 1 of 88 |" in ours                 # 11 cells x 8 seeds, the one SMC crash
    assert real.startswith("| the paper (real flights) | - | 11 of 11 |")
    nominal_paper = math.exp(np.mean([math.log(paper_ratio(PAPER, t, "nominal"))
                                      for t in ("hover", "rectangle", "figure8")]))
    assert f"| {nominal_paper:.2f}x |" in real
