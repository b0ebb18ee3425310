"""The sensitivity studies (quadsmc_gym/paper/sensitivity.py): the intervals on known numbers,
the grids' flights (names, scenarios, gain files, hover lengths) without flying them, bad
inputs, and a quick run end to end on the analytic backend (a few seconds)."""

from __future__ import annotations

import csv
import json
import math
import re
import warnings

import numpy as np
import pytest

from quadsmc_gym.cli import _settings, build_parser, main
from quadsmc_gym.control.factory import CONTROLLER_NAMES
from quadsmc_gym.paper import sensitivity as sens
from quadsmc_gym.paper import stats as pstats
from quadsmc_gym.paper.runner import Flight, PaperSettings, cache_key, flight_trajectory_kwargs
from quadsmc_gym.trajectories import make_trajectory
from quadsmc_gym.world.lab import world_air
from quadsmc_gym.world.scenarios import SCENARIO_NAMES, FanWind

T_975 = {2: 0.95 / math.sqrt(2 * 0.975 * 0.025), 4: 2.776445105197793, 9: 2.262157162798205}
"""Student-t 97.5 % quantiles by degrees of freedom (df 2 in closed form; 4.303, 2.776 and
2.262 in printed tables)."""


# ---------------------------------------------------------------------- statistics
def test_t_interval_on_known_numbers():
    t = pstats.t_interval([1.0, 2.0, 3.0, 4.0, 5.0])
    half = T_975[4] * math.sqrt(2.5) / math.sqrt(5)
    assert t["n"] == 5 and t["mean"] == pytest.approx(3.0)
    assert t["std"] == pytest.approx(math.sqrt(2.5))
    assert (t["ci_low"], t["ci_high"]) == pytest.approx((3.0 - half, 3.0 + half), rel=1e-9)
    one, none = pstats.t_interval([7.0]), pstats.t_interval([])
    assert one["mean"] == 7.0 and math.isnan(one["ci_low"]) and math.isnan(one["ci_high"])
    assert none["n"] == 0 and math.isnan(none["mean"])


def test_ratio_interval_is_the_t_interval_of_the_log_ratios_taken_back():
    logs = np.array([0.1, 0.3, 0.5])  # mean 0.3, sample std 0.2, n = 3
    r = pstats.ratio_interval(np.exp(logs))
    half = T_975[2] * 0.2 / math.sqrt(3)
    assert r["n"] == 3 and r["log_sd"] == pytest.approx(0.2)
    assert r["geomean"] == pytest.approx(math.exp(0.3))
    assert r["ci_low"] == pytest.approx(math.exp(0.3 - half), rel=1e-9)
    assert r["ci_high"] == pytest.approx(math.exp(0.3 + half), rel=1e-9)
    # symmetric in log: PID/SMC and SMC/PID give reciprocal numbers
    inv = pstats.ratio_interval(np.exp(-logs))
    assert inv["geomean"] * r["geomean"] == pytest.approx(1.0)
    assert inv["ci_low"] * r["ci_high"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="finite and > 0"):
        pstats.ratio_interval([1.0, 0.0])


def test_t_quantile_is_the_printed_tables_and_refuses_bad_arguments():
    for df, t in T_975.items():
        assert pstats.t_quantile(0.975, df) == pytest.approx(t, rel=1e-9), df
    with pytest.raises(ValueError, match="df = 0"):
        pstats.t_quantile(0.975, 0)
    with pytest.raises(ValueError, match="p = 1"):
        pstats.t_quantile(1.0, 3)


def test_evaluate_point_pairs_by_seed_and_leaves_crashed_seeds_out(monkeypatch):
    """Seed 1's PID crashed and seed 2's SMC has no finite total: both seeds are counted and
    left out of the ratios; the controllers' stats use their usable flights only."""
    seeds = (0, 1, 2, 3)
    flights = {c: tuple(Flight("hover", "wind", c, s) for s in seeds) for c in CONTROLLER_NAMES}
    point = sens.Point("fan_speed", 9.0, seeds, flights, own=True)
    pos = {"pid": [4.0, 9.0, 6.0, 8.0], "smc": [2.0, 3.0, math.nan, 2.0]}
    records = {}
    for c in CONTROLLER_NAMES:
        for i, f in enumerate(flights[c]):
            records[f.name] = {"flight": f.name, "crashed": c == "pid" and i == 1,
                               "pos_total_cm": pos[c][i], "att_total_deg": 1.0 + i,
                               "pwm_chatter_us": 30.0, "pwm_peak_us": 120.0,
                               "failed": c == "smc" and i == 2}
    monkeypatch.setattr(sens, "_flight_record", lambda log, basis="truth": records[log.name])

    class FakeLog:  # what evaluate_point reads of a log besides its metrics
        def __init__(self, name: str) -> None:
            self.name, self.meta = name, {"gain_source": "set:pso_paper"}

    logs = {name: FakeLog(name) for name in records}
    p = sens.evaluate_point(point, logs, ".")
    assert p["excluded_seeds"] == [1, 2]
    assert p["crashed"] == {"pid": 1, "smc": 0} and p["failed"] == {"pid": 0, "smc": 1}
    assert [s["ratio_pos"] for s in p["per_seed"]] == [2.0, None, None, 4.0]
    assert p["ratio"]["pos"]["geomean"] == pytest.approx(math.sqrt(8.0))
    assert p["ratio"]["pos"]["n"] == 2
    assert p["controllers"]["pid"]["pos_total_cm"]["n"] == 3  # the crashed one left out
    smc = p["controllers"]["smc"]["pos_total_cm"]  # seeds 0, 1, 3: seed 1's SMC flew well
    assert smc["n"] == 3 and smc["mean"] == pytest.approx(7.0 / 3.0)
    assert p["smc_gains"] == "set:pso_paper"


# ---------------------------------------------------------------------- the grids' flights
@pytest.fixture(scope="module")
def full_points(tmp_path_factory):
    out = tmp_path_factory.mktemp("sens-grid")
    settings = PaperSettings(world="lab")
    return settings, out, sens.sweep_points(settings, out)


def _point(points, sweep, value):
    return next(p for p in points if p.sweep == sweep and p.value == value)


def test_full_grid_flights_are_paired_named_apart_and_reuse_only_identical_report_flights(
        full_points):
    from quadsmc_gym.paper.run import paper_flights
    from quadsmc_gym.paper.runner import observer_gains_file

    settings, out, points = full_points
    assert len(points) == sum(len(sw.values) for sw in sens.SWEEPS)
    seeds = list(range(settings.sensitivity_seeds))
    for p in points:
        for c in CONTROLLER_NAMES:
            assert [f.seed for f in p.flights[c]] == seeds
    flights = sens.unique_flights(points)  # raises if two different flights share a name
    assert len({f.name for f in flights}) == len(flights)
    for f in flights:  # a flight without a "sens-" label is one of the report's kind
        if not f.label.startswith("sens-"):
            assert f.scenario in SCENARIO_NAMES and not f.trajectory_kwargs
            assert (f.label, f.gains_file is None) in (("", True), ("obs5", False))
    report = {f.name: f for g in paper_flights(settings, observer_gains_file(settings, out))
              .values() for f in g}
    shared = [f for f in flights if f.name in report]
    assert len(shared) >= 10
    for f in shared:
        assert cache_key(f, settings) == cache_key(report[f.name], settings), f.name


def test_observer_sweep_flies_gain_files_with_kf_equal_kt_and_one_pid(full_points):
    from quadsmc_gym.control import SMCGains, load_gains

    settings, _, points = full_points
    ref = load_gains("smc", settings.gains)
    pids = set()
    for g in sens.get_sweep("observer_gain").values:
        p = _point(points, "observer_gain", g)
        if g == 0.0:  # the SMC without its observer: its set's gains (test below)
            continue
        gains = SMCGains.load(p.flights["smc"][0].gains_file)
        assert (gains.k_f == g).all() and (gains.k_t == g).all()
        np.testing.assert_array_equal(gains.a1, ref.a1)  # the other gains are the set's
        pids.update(f.name for f in p.flights["pid"])
        assert all(f.gains_file is None for f in p.flights["pid"])
    assert len(pids) == settings.sensitivity_seeds  # the PID once per seed


def test_fan_and_payload_points_carry_the_asked_values(full_points):
    _, _, points = full_points
    assert _point(points, "fan_speed", 0.0).flights["smc"][0].scenario == "nominal"
    assert _point(points, "fan_speed", 9.0).flights["smc"][0].scenario == "wind"
    for v in (3.0, 6.0, 13.0):
        scen = _point(points, "fan_speed", v).flights["pid"][0].scenario
        assert isinstance(scen.wind, FanWind) and scen.wind.fan.speed_at_target == v
    for sweep, kind in (("payload_cm", "cm"), ("payload_offset", "offset")):
        assert _point(points, sweep, 0.0).flights["pid"][0].scenario == "nominal"
        for v in (100.0, 200.0, 300.0, 400.0):
            pl = _point(points, sweep, v).flights["smc"][0].scenario.make_payload()
            assert pl.name == kind and pl.mass == pytest.approx(v / 1000.0)


@pytest.mark.parametrize("world", ["lab", "ideal"])
@pytest.mark.parametrize("offset_cm", [-20.0, 10.0])
def test_jet_offset_moves_the_nozzle_sideways_by_the_asked_distance(world, offset_cm):
    placed = sens.world_fan(world)
    moved = sens.jet_offset_scenario(offset_cm / 100.0, world).wind.fan
    shift = np.subtract(moved.position, placed.position)
    np.testing.assert_allclose(np.subtract(moved.target, placed.target), shift, atol=1e-12)
    np.testing.assert_allclose(moved.axis, placed.axis, atol=1e-12)  # the aim is kept
    assert np.linalg.norm(shift) == pytest.approx(abs(offset_cm) / 100.0)
    assert shift @ placed.axis == pytest.approx(0.0, abs=1e-12)  # perpendicular to the jet
    assert shift[2] == 0.0  # horizontal
    left = np.cross(placed.axis, (0.0, 0.0, 1.0))
    assert np.sign(shift @ left) == np.sign(offset_cm)  # +: the jet's left
    assert world_air(world, moved).position == moved.position  # the world leaves it there


def test_hover_length_points_fly_their_hold_and_the_cache_key_sees_it(full_points):
    settings, _, points = full_points
    assert _point(points, "hover_length", 30.0).own
    f = _point(points, "hover_length", 80.0).flights["smc"][0]
    kw = flight_trajectory_kwargs(f, settings)
    assert kw == {"hold_s": 80.0} and cache_key(f, settings)["trajectory_kwargs"] == kw
    phase = make_trajectory("hover", **kw).phase("hover")
    assert phase.t_end - phase.t_start == pytest.approx(80.0)
    quick = PaperSettings(quick=True)
    fq = Flight("hover", "wind", "pid", 0, label="x", trajectory_kwargs={"hold_s": 3.0})
    assert flight_trajectory_kwargs(fq, quick) == {**quick.trajectory_kwargs("hover"),
                                                  "hold_s": 3.0}


@pytest.mark.slow  # a 60 s hover flown whole
def test_a_flight_longer_than_the_ids_limit_flies_whole_without_a_warning():
    from quadsmc_gym.paper.runner import fly_one

    s = PaperSettings(quick=True, backend="analytic")
    f = Flight("hover", "nominal", "pid", 0, label="long", trajectory_kwargs={"hold_s": 60.0})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = fly_one(f, s)
    w = log.meta["window"]
    assert w[1] - w[0] == pytest.approx(60.0) and log.t[-1] >= w[1]


def test_quick_grid_is_one_report_point_per_sweep(tmp_path):
    s = PaperSettings(quick=True, seeds=2)
    points = sens.sweep_points(s, tmp_path)
    assert [p.sweep for p in points] == [sw.name for sw in sens.SWEEPS]
    assert all(p.own and p.seeds == (0, 1) for p in points)
    assert _point(points, "hover_length", 8.0).flights["pid"][0].trajectory_kwargs == {}


def test_bad_inputs_raise_naming_the_value(tmp_path):
    s = PaperSettings(quick=True)
    for sweep, value in (("fan_speed", -3.0), ("observer_gain", -1.0), ("hover_length", math.nan),
                         ("payload_cm", -100.0)):
        unit = sens.get_sweep(sweep).unit
        with pytest.raises(ValueError, match=re.escape(f"{sweep} ({unit}) = {value!r}")):
            sens.make_point(sweep, value, s, tmp_path, [0])
    with pytest.raises(ValueError, match="200 cm"):
        sens.make_point("jet_offset", 200.0, s, tmp_path, [0])  # outside the chamber
    with pytest.raises(ValueError, match="unknown sweep 'storm'"):
        sens.sweep_points(s, tmp_path, sweeps=["storm"])
    with pytest.raises(ValueError, match="sensitivity_seeds = 0"):
        PaperSettings(sensitivity_seeds=0)
    with pytest.raises(ValueError, match=r"sensitivity_seeds = 5: .* at least 10"):
        PaperSettings(sensitivity_seeds=5)
    assert PaperSettings(quick=True, sensitivity_seeds=5).sensitivity_seeds == 5
    assert PaperSettings(sensitivity=False, sensitivity_seeds=5).sensitivity_seeds == 5


def test_cli_options_reach_the_settings_and_are_checked(tmp_path, capsys):
    args = build_parser().parse_args(["paper", "--sensitivity-seeds", "12"])
    s = _settings(args)
    assert s.sensitivity and s.sensitivity_seeds == 12
    assert not _settings(build_parser().parse_args(["paper", "--no-sensitivity"])).sensitivity
    assert main(["paper", "--sensitivity-seeds", "4", "--out", str(tmp_path)]) == 2
    assert "sensitivity_seeds = 4" in capsys.readouterr().err
    assert main(["paper", "--sensitivity-seeds", "0"]) == 2  # argparse: not a count
    assert not (tmp_path / "logs").exists()  # refused before flying


def test_observer_sweep_flies_an_smc_without_observer_at_zero(full_points, tmp_path):
    """k = 0 is the SMC without its disturbance observer: its set's gains (no gain file; A35
    forbids k_f = 0 in a gain set), observer=False in its name and cache key, and the flown
    controller reads no disturbance (the observer's estimate stays zero)."""
    from quadsmc_gym.paper.runner import fly_one

    settings, _, points = full_points
    p = _point(points, "observer_gain", 0.0)
    smc = p.flights["smc"][0]
    assert not smc.observer and smc.gains_file is None
    assert smc.gain_set == settings.main_sets["smc"] and "smc-" in smc.name and "noobs" in \
        smc.name
    assert cache_key(smc, settings)["observer"] is False
    assert "observer" not in cache_key(p.flights["pid"][0], settings)  # others keep their key
    assert all(f.observer for f in p.flights["pid"])
    quick = PaperSettings(quick=True, backend="analytic", workers=1)
    kw = dict(gain_set=settings.main_sets["smc"], trajectory_kwargs={"hold_s": 2.0},
              label="t")
    off = fly_one(Flight("hover", "weight_cm", "smc", 0, observer=False, **kw), quick)
    on = fly_one(Flight("hover", "weight_cm", "smc", 0, **kw), quick)
    assert np.nanmax(np.abs(on.dob_force[:, 2])) > 0.5  # the ball's weight, read
    assert not np.nanmax(np.abs(np.nan_to_num(off.dob_force))) > 1e-9
    with pytest.raises(ValueError, match="only the SMC has a disturbance observer"):
        Flight("hover", "wind", "pid", 0, observer=False)


def _fake_point(sweep: str, value: float, seeds: int, pos, crashed=(0, 0), own=False):
    iv = None if pos is None else {"geomean": pos, "ci_low": pos * 0.9, "ci_high": pos * 1.1,
                                   "n": seeds - max(crashed)}
    return {"sweep": sweep, "value": value, "report_point": own, "seeds": list(range(seeds)),
            "ratio": {"pos": iv, "att": iv}, "crashed": {"pid": crashed[0], "smc": crashed[1]},
            "failed": {"pid": 0, "smc": 0}}


def test_summary_and_lead_count_crashes_and_keep_every_point(tmp_path):
    """The opening's sentence and a sweep's lead name the crashes beside every ratio and keep
    the points where a controller crashed (the old summary gave "0-200 g" and dropped 300 and
    400 g where the SMC crashed 10 of 10, and a range over survivors alone): a point where the
    SMC crashed more is the PID's."""
    pts = [_fake_point("payload_offset", 0.0, 10, 1.2), _fake_point("payload_offset", 100.0,
                                                                     10, 1.5, own=True),
           _fake_point("payload_offset", 200.0, 10, 2.5, crashed=(0, 4)),
           _fake_point("payload_offset", 300.0, 10, None, crashed=(0, 10)),
           _fake_point("payload_offset", 400.0, 10, None, crashed=(0, 10))]
    res = sens.SensitivityResult(PaperSettings(), tmp_path, False, list(range(10)), pts)
    text = sens.sensitivity_summary(res)
    assert "1.20-1.50x over 0 and 100 g (no crash)" in text
    assert "200 g 2.50x [2.25, 2.75] (crashed PID 0, SMC 4 of 10; ratio over the 6 seeds " \
           "both flew)" in text
    assert "300 g no ratio (crashed PID 0, SMC 10 of 10)" in text
    assert "400 g no ratio (crashed PID 0, SMC 10 of 10)" in text
    assert "PID ahead at 200, 300 and 400 g" in text  # the SMC crashed more there
    lead = sens.sweep_lead(res, "payload_offset")
    assert "highest, 2.50x [2.25, 2.75] (crashed PID 0, SMC 4 of 10" in lead
    assert "no ratio at 300 g (crashed PID 0, SMC 10 of 10)" in lead
    assert "SMC at 300 g: 10 of 10 crashed" in lead
    clean = sens.SensitivityResult(PaperSettings(), tmp_path, False, list(range(10)), pts[:2])
    assert "no crash" in sens.sensitivity_summary(clean)
    assert "No flight crashed or failed (40 flights)." in sens.sweep_lead(clean,
                                                                          "payload_offset")


# ---------------------------------------------------------------------- end to end
QUICK = dict(quick=True, seeds=2, backend="analytic", world="ideal", workers=1)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sens-quick")
    return sens.run_sensitivity(PaperSettings(**QUICK), out), out


@pytest.mark.slow  # quadsmc sensitivity --quick end to end (its module fixture)
def test_quick_run_writes_the_four_outputs(quick_run):
    res, out = quick_run
    data = json.loads((out / "tables" / "sensitivity.json").read_text())
    assert [p["sweep"] for p in data["points"]] == [sw.name for sw in sens.SWEEPS]
    for p in data["points"]:
        assert p["report_point"] and p["seeds"] == [0, 1] and p["excluded_seeds"] == []
        r = p["ratio"]["pos"]
        assert 0 < r["ci_low"] < r["geomean"] < r["ci_high"]
        ratios = [s["pid"]["pos_total_cm"] / s["smc"]["pos_total_cm"] for s in p["per_seed"]]
        assert [s["ratio_pos"] for s in p["per_seed"]] == pytest.approx(ratios)
        assert r["geomean"] == pytest.approx(math.exp(np.mean(np.log(ratios))))
    obs = data["points"][0]
    main = PaperSettings(**QUICK).main_sets["smc"]  # the report's main protocol's SMC
    assert obs["smc_gains"] == f"gains/smc_{main}_observer_k5.json"
    assert obs["flights"]["smc"] == ["hover_wind_smc_obs5_s0", "hover_wind_smc_obs5_s1"]
    with open(out / "tables" / "sensitivity.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(sens.SWEEPS) * (2 + 2 * len(sens.METRICS))
    md = (out / "tables" / "sensitivity.md").read_text()
    assert md.count("| PID/SMC position |") == len(sens.SWEEPS)
    assert md.count("| chatter peak SMC (us) |") == len(sens.SWEEPS)  # the paper's measure
    assert f"{obs['ratio']['pos']['geomean']:.2f}x" in md  # the lead quotes the numbers
    assert (out / "figures" / "sensitivity.png").stat().st_size > 20_000
    section = "\n".join(sens.sensitivity_markdown(res))
    assert section.startswith("## Sensitivity") and "![sensitivity](figures/sensitivity.png)" \
        in section


@pytest.mark.slow  # the quick run again
def test_same_inputs_give_the_same_json(quick_run, tmp_path):
    _, out = quick_run
    first = (out / "tables" / "sensitivity.json").read_bytes()
    again = sens.run_sensitivity(PaperSettings(**QUICK), out)  # loads every flight
    assert again.flights.startswith("14 flights: 14 loaded")
    assert (out / "tables" / "sensitivity.json").read_bytes() == first
    sens.run_sensitivity(PaperSettings(**QUICK), tmp_path)  # flies them all again
    assert (tmp_path / "tables" / "sensitivity.json").read_bytes() == first
