"""`quadsmc paper --quick` end to end (one seed, quick flights), and `quadsmc compare`.

The report's run flies the ``"ideal"`` world (the controllers' model): its observer check is
that plant's number; the lab world's are in quadsmc_gym/world/lab.py."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from quadsmc_gym.cli import main
from quadsmc_gym.control import DEFAULT_GAIN_SET
from quadsmc_gym.paper.run import run_paper
from quadsmc_gym.paper.runner import PaperSettings
from quadsmc_gym.paper.tables import TABLES, load_paper_results

pytestmark = pytest.mark.slow  # `quadsmc paper --quick` and `quadsmc compare` end to end


@pytest.fixture(scope="module")
def paper_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    run_paper(out, PaperSettings(quick=True, seeds=1, world="ideal"), command="pytest quick")
    return out


def test_every_figure_is_written_and_non_empty(paper_dir):
    report = (paper_dir / "REPORT.md").read_text()
    figs = re.findall(r"!\[[^]]*\]\(([^)]+)\)", report)
    expected = {"fig12-17_phase.png", "fig22_wind_polar.png", "fig7_mixer.png",
                "fig7b_mixer_offset.png",
                "fig21_observer_hover.png", "fig23_errors_hover.png", "fig28_figure8_nominal.png"}
    names = {p.split("/")[-1] for p in figs}
    assert expected <= names
    for p in figs:
        f = paper_dir / p
        assert f.stat().st_size > 10_000, p  # a drawn PNG, not an empty canvas


PROTOCOLS = [name for name, _, _ in PaperSettings().protocols]


def test_every_table_cell_is_finite_and_paper_values_are_beside_ours(paper_dir):
    summary = json.loads((paper_dir / "tables" / "summary.json").read_text())
    for name in PROTOCOLS:
        for tid, (traj, scenarios) in TABLES.items():
            for scen in scenarios:
                for ctrl in ("smc", "pid"):
                    cell = summary[f"{name}|{traj}|{scen}|{ctrl}"]
                    for metric, value in cell.items():
                        if metric == "crashes" or (metric == "x_edge_cm"
                                                   and traj != "rectangle"):
                            continue  # (the +X edge is the rectangle's only)
                        assert all(math.isfinite(x) for x in value), (tid, scen, ctrl, metric)
            md = (paper_dir / "tables" / f"{name}_{tid}.md").read_text()
            # the paper's own X value of the nominal SMC cell appears in parentheses
            paper = load_paper_results()["tables"][tid]["values"]["nominal"]["smc"]["x_cm"]
            assert f"({paper:.2f})" in md


def test_report_states_every_claim_with_a_verdict(paper_dir):
    report = (paper_dir / "REPORT.md").read_text()
    claims = report.split("## Claims", 1)[1].split("## Tables", 1)[0]
    for key in ("2x better", "5x", "below 10 cm", "pitch and roll", "yaw error was 2x",
                "2 to 1", "10-20 cm", "undershoot in the altitude", "figure-eight trajectory",
                "1.2-1.5", "overshoot in +X", "hanging weight", "fine-tuning", "20% of the",
                "payload weight", "offset torques", "wind"):
        assert key in claims, key
    sections = claims.split("\n### ")[1:]
    assert [sec.split("\n", 1)[0] for sec in sections] == [
        "Reproduction: the paper's protocol",
        "Extension: both controllers tuned the same way (the package's own)",
        f"Fine-tuning (Figure 9): SMC `pso_paper` -> `{PaperSettings().main_sets['smc']}`"]
    for sec, n in zip(sections, (12, 11, 2), strict=True):  # the mixer claim: main only
        sec = sec.split("\n## ", 1)[0]  # (the observer readings follow the last)
        table = [ln for ln in sec.splitlines() if ln.startswith("| ") and "---" not in ln]
        verdicts = [ln.rstrip(" |").rsplit("|", 1)[1].strip() for ln in table[1:]]
        assert len(verdicts) == n and all(verdicts), verdicts  # one verdict per claim
    assert "git revision" in report and "seeds [0]" in report
    head = report.split("## Claims", 1)[0]
    assert "world `ideal`" in head  # the header names the world
    # the opening answers the question with the same numbers as the claims table
    assert "Does SMC + DOB beat a PID under disturbances" in head
    found = json.loads((paper_dir / "tables" / "claims.json").read_text())
    assert found["score_basis"] == "estimate"
    assert [len(p["cells"]) for p in found["protocols"].values()] == [11, 11]
    obs = json.loads((paper_dir / "tables" / "observer.json").read_text())
    # the observer reads the ball's weight (1.292 N) within 10 % on the hover
    assert obs["payload_weight"]["observer_N"] == pytest.approx(1.292, rel=0.10)


def test_rerun_reuses_the_logs_and_redoes_a_partial_one(paper_dir):
    logs = sorted((paper_dir / "logs").glob("*.npz"))
    before = {p.name: p.stat().st_mtime_ns for p in logs}
    tables = {n: (paper_dir / "tables" / n).read_bytes()
              for n in ("summary.json", "claims.json", "flights.csv", "sensitivity.json")}
    victim = logs[0]
    victim.write_bytes(victim.read_bytes()[:100])  # a partial file must not be trusted
    run_paper(paper_dir, PaperSettings(quick=True, seeds=1, world="ideal"))
    after = {p.name: p.stat().st_mtime_ns for p in sorted((paper_dir / "logs").glob("*.npz"))}
    changed = [n for n in before if after[n] != before[n]]
    assert changed == [victim.name]
    # determinism: the re-flown flight gives the same numbers, so every table is the same
    for n, data in tables.items():
        assert (paper_dir / "tables" / n).read_bytes() == data, n


def test_compare_cli_prints_the_table(tmp_path, capsys):
    assert main(["compare", "--trajectory", "hover", "--scenario", "nominal,wind", "--quick",
                 "--backend", "analytic", "--out", str(tmp_path), "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "X (cm)" in out and "SMC" in out and "PID" in out
    assert "world lab" in out.splitlines()[0]  # the default world, named in the header
    assert (tmp_path / "hover.csv").exists()
    assert main(["compare", "--scenario", "storm", "--out", str(tmp_path)]) == 2
    assert "unknown 'storm'; allowed:" in capsys.readouterr().err


def test_the_gain_set_is_flown_recorded_and_part_of_the_cache_key(tmp_path):
    from quadsmc_gym.paper.runner import Flight, fly_all

    f = Flight("hover", "nominal", "pid", 0)
    paper = PaperSettings(quick=True, seeds=1, backend="analytic", workers=1)
    base = PaperSettings(quick=True, seeds=1, backend="analytic", workers=1, gains="baseline")
    a = fly_all([f], paper, tmp_path)[f.name]
    assert a.meta["gain_source"] == f"set:{DEFAULT_GAIN_SET}"
    again = fly_all([f], paper, tmp_path)[f.name]     # same gains: loaded, not flown
    np.testing.assert_array_equal(again.pos, a.pos)
    b = fly_all([f], base, tmp_path)[f.name]           # other gains: flown again
    assert b.meta["gain_source"] == "set:baseline"
    assert not np.array_equal(b.pos, a.pos)
    with pytest.raises(ValueError, match="allowed: paper, pso_hybrid, pso_paper, pso, baseline"):
        PaperSettings(gains="tuned")


def test_compare_table_is_aligned_and_shows_one_seed_without_a_spread():
    from quadsmc_gym.paper.compare import format_table

    metrics = ("rms_x_cm", "rms_y_cm", "rms_z_cm", "rms_roll_deg", "rms_pitch_deg",
               "rms_yaw_deg", "pos_total_cm", "att_total_deg", "pwm_chatter_us")
    one = {m: (1.234, 0.0, 1) for m in metrics}
    three = {m: (10.5, 2.25, 3) for m in metrics}
    summary = {("hover", "nominal", "smc"): one, ("hover", "nominal", "pid"): one,
               ("hover", "wind+payload-cm-300g-35cm+fan12", "smc"): three,
               ("hover", "wind+payload-cm-300g-35cm+fan12", "pid"): three}
    text = format_table(summary, "hover", ["nominal", "wind+payload-cm-300g-35cm+fan12"],
                        ["smc", "pid"])
    lines = text.splitlines()
    assert len({len(line) for line in lines}) == 1  # every row as wide as the header
    assert "1.23 " in lines[1] and "1.23 ±" not in text and "10.50 ± 2.25" in lines[1]
    assert lines[-1].startswith("                  ") and "PWM chatter (us)" in lines[-2]
    assert "att total (deg)" in lines[-4]


def test_report_reads_the_observer_with_the_papers_gains(paper_dir):
    """The observer readings of section 4.3 come from SMC flights with k_f = k_t = 5 /s (after
    A35 and A38), beside the paper's; in the ideal world the payload reads its true weight."""
    import json

    from quadsmc_gym.control import SMCGains

    gains = sorted((paper_dir / "gains").glob("smc_*_observer_k5.json"))
    assert len(gains) == 1
    g = SMCGains.load(gains[0])
    assert (g.k_f == 5.0).all() and (g.k_t == 5.0).all()
    report = (paper_dir / "REPORT.md").read_text()
    assert "## Observer readings with the paper's observer gains" in report
    obs = json.loads((paper_dir / "tables" / "observer.json").read_text())["paper_observer_gains"]
    w = obs["payload_weight"]
    assert w["observer_N"] == pytest.approx(w["truth_N"], rel=0.05)  # ideal world: no mismatch


def test_every_table_reports_the_pwm_chatter(paper_dir):
    """Beside the RMS rows: each flight's PWM chatter (metrics.pwm_chatter of its commanded PWM
    from the first command on) in flights.csv, and a chatter row per controller in the tables."""
    import csv

    from quadsmc_gym.flightlog import FlightLog
    from quadsmc_gym.metrics import pwm_chatter

    with open(paper_dir / "tables" / "flights.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert all(float(r["pwm_chatter_us"]) > 0 for r in rows)
    log = FlightLog.load(paper_dir / "logs" / f"{rows[0]['flight']}.npz")
    whole = pwm_chatter(log.pwm[1:], float(log.t[1] - log.t[0]))
    assert log.metrics()["pwm_chatter_us"] == pytest.approx(float(whole), rel=1e-12)
    for tid in ("table2", "table3", "table4"):
        md = (paper_dir / "tables" / f"reproduction_{tid}.md").read_text()
        assert md.count("| PWM chatter RMS (us) | PID |") == 1 and "|  | SMC |" in md
        assert md.count("| PWM chatter peak (us) | PID |") == 1  # the paper's peak measure


def test_report_ends_with_the_sensitivity_section_flown_from_its_own_flights(paper_dir):
    """Quick settings: one point per sensitivity study, the report's own, so its flights are
    the report's (loaded, none flown); the four outputs are written."""
    report = (paper_dir / "REPORT.md").read_text()
    section = report.split("## Sensitivity", 1)[1]
    assert "![sensitivity](figures/sensitivity.png)" in section
    assert "7 flights: 7 loaded" in section and ", 0 flown" in section
    for name in ("tables/sensitivity.json", "tables/sensitivity.csv", "tables/sensitivity.md",
                 "figures/sensitivity.png"):
        assert (paper_dir / name).stat().st_size > 1000, name
    data = json.loads((paper_dir / "tables" / "sensitivity.json").read_text())
    assert data["about"]["quick"] and all(p["report_point"] for p in data["points"])


def test_report_flies_both_protocols_each_with_its_own_gain_sets(paper_dir):
    """The reproduction (the paper's protocol) and the extension (both fine-tuned) are two
    sets of flights, tables and claims; a controller given the same set by both shares its
    flights (flown once)."""
    import csv

    from quadsmc_gym.paper.runner import Flight

    settings = PaperSettings(quick=True, seeds=1, world="ideal")
    found = json.loads((paper_dir / "tables" / "claims.json").read_text())["protocols"]
    assert [(n, p["smc"], p["pid"]) for n, p in found.items()] == list(settings.protocols)
    with open(paper_dir / "tables" / "flights.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    for name, smc, pid in settings.protocols:
        mine = [r for r in rows if r["protocol"] == name]
        assert len(mine) == 22  # 11 cells x 2 controllers x 1 seed
        assert {r["gains"] for r in mine if r["controller"] == "pid"} == {f"set:{pid}"}
        assert {r["gains"] for r in mine if r["controller"] == "smc"} == {f"set:{smc}"}
        f = Flight("hover", "wind", "pid", 0, gain_set=pid)
        assert (paper_dir / "logs" / f"{f.name}.npz").exists() and f.name.startswith(
            "hover_wind_pid-")
    names = {p.stem for p in (paper_dir / "logs").glob("*.npz")}
    assert len({r["flight"] for r in rows}) == len({r["flight"] for r in rows} & names)


def test_tables_are_scored_on_the_estimate_with_the_truth_and_the_floor_beside(paper_dir):
    """Item 4 of issue 25: per cell, eq. 16 on the onboard estimate (the paper's flight logs),
    on the truth, and the estimate's own error against the truth; the report names the basis
    and quotes why."""
    summary = json.loads((paper_dir / "tables" / "summary.json").read_text())
    cell = summary["reproduction|hover|nominal|smc"]
    assert cell["pos_total_cm"] == cell["est_pos_total_cm"]  # the main score: the estimate
    assert cell["floor_pos_cm"][0] > 0.1  # the VIO's error is there
    assert cell["truth_pos_total_cm"][0] != cell["est_pos_total_cm"][0]
    md = (paper_dir / "tables" / "reproduction_table2.md").read_text()
    assert md.startswith("Scored on the onboard estimate")
    for label in ("pos eq.16 (cm), estimate", "pos eq.16 (cm), truth",
                  "estimate vs truth, eq.16 (cm)", "altitude offset (cm, + above)",
                  "| crashes | ratio | crashed PID 0, SMC 0 of 1 |"):
        assert label in md, label
    assert "+X edge offset" in (paper_dir / "tables" / "reproduction_table3.md").read_text()
    report = (paper_dir / "REPORT.md").read_text()
    assert "based on the flight logs" in report and "scored on the estimate" in report


def test_figure_9_flies_the_stage_1_and_the_fine_tuned_smc_on_the_same_hover(paper_dir):
    from quadsmc_gym.paper.runner import Flight

    settings = PaperSettings(quick=True, seeds=1, world="ideal")
    before, after = settings.finetune
    assert before == "pso_paper" and after == settings.main_sets["smc"]
    assert (paper_dir / "figures" / "fig9_finetune.png").stat().st_size > 20_000
    for g in (before, after):
        assert (paper_dir / "logs" / f"{Flight('hover', 'nominal', 'smc', 0, gain_set=g).name}"
                ".npz").exists()
    ft = json.loads((paper_dir / "tables" / "claims.json").read_text())["finetune"]
    assert ft["sets"] == [before, after]
    assert [c["id"] for c in ft["claims"]] == ["finetune", "chatter_peak"]
    assert "peak deviation before" in ft["claims"][1]["here"]


def test_paper_settings_check_the_protocols_the_basis_and_figure_9():
    s = PaperSettings(protocols={"only": ("pso_paper", "baseline")}, score_basis="truth")
    assert s.protocols == (("only", "pso_paper", "baseline"),)
    assert s.main_sets == {"smc": "pso_paper", "pid": "baseline"}
    assert s.finetune == ("pso_paper", "pso_paper")
    assert PaperSettings(gains="baseline").protocols[1] == ("extension", "baseline", "baseline")
    with pytest.raises(ValueError, match="score_basis = 'camera'"):
        PaperSettings(score_basis="camera")
    with pytest.raises(ValueError, match=r"protocols\['x'\] = \('pso', 'tuned'\)"):
        PaperSettings(protocols={"x": ("pso", "tuned")})
    with pytest.raises(ValueError, match="name 'a b'"):
        PaperSettings(protocols={"a b": ("pso", "pso")})
    with pytest.raises(ValueError, match="finetune = "):
        PaperSettings(finetune=("pso", "nope"))
