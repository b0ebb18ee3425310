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
         crashed: bool = False, z: float = 1.0) -> dict:
    return {"trajectory": traj, "scenario": scen, "controller": ctrl, "mixer": "improved",
            "seed": seed, "pos_total_cm": pos, "att_total_deg": att, "crashed": crashed,
            "rms_x_cm": pos / 2, "rms_y_cm": pos / 2, "rms_z_cm": z}


def _rows(ratio: dict[tuple[str, str], float], seeds: int = 6) -> list[dict]:
    """Rows whose per-seed PID/SMC position ratios scatter by +-10 % around ``ratio``."""
    rng = np.random.default_rng(0)
    out = []
    for (traj, scen), r in ratio.items():
        for s in range(seeds):
            smc = 2.0
            out.append(_row(traj, scen, "smc", s, smc))
            out.append(_row(traj, scen, "pid", s, smc * r * (1 + 0.1 * rng.uniform(-1, 1)),
                            z=12.0))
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
    assert found["pid_z_offset"].verdict == "reproduced"  # the PID rows fly 12 cm in Z
    assert "8.1x" in found["nominal_2x"].paper  # hover, Table 2: 8.11x
    md = claims_markdown(list(found.values()), 6)
    assert len(md) == 2 + len(found) and "over 6 seeds" in md[0]


def test_story_counts_every_cell_once_on_its_side_of_one() -> None:
    ratios = {c: (3.0 if c[1] in ("wind", "wind_weight") else 1.0 if c[1] == "nominal"
                  else 0.3) for c in ALL_CELLS}
    cells = cell_ratios(_rows(ratios, seeds=8))
    sides = [interval_side(cells[c]["pos"]) for c in ALL_CELLS]
    text = story(cells, PAPER, "lab", "pso_hybrid", 8)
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
