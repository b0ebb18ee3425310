"""Bad input (issue 17): every case refused with a clear error naming the value and what is
allowed, or handled as documented; never a silent acceptance.

Cases: the validation module itself; F6 (an unstable simulation), F7 (an id fixes its task),
F8 (reset options), F9 (PID and SMC gain fields), F10 (optimiser options), F11 (tune --out
checked before the search), F12 (CLI usage errors: one ``error:`` line, exit 2), and the smaller
ones (ground_effect="no", reset(1.5) on a controller, a start outside the chamber, initial gains
outside the search box).
"""

from __future__ import annotations

import argparse
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import quadsmc_gym
from quadsmc_gym.cli import main as quadsmc
from quadsmc_gym.control import PIDGains, SMCGains
from quadsmc_gym.control.base import PolicyController
from quadsmc_gym.control.pid import PIDController
from quadsmc_gym.control.smc import SMCController
from quadsmc_gym.envs import S500FlightEnv
from quadsmc_gym.plant.analytic import AnalyticPlant
from quadsmc_gym.task import REASONS
from quadsmc_gym.tune.optimizers import check_optimizer_options, run_optimizer
from quadsmc_gym.tune.pso import clip_start, run_pso
from quadsmc_gym.validation import (
    ArgumentTypeError,
    arg_type,
    bool_flag,
    check_options,
    choice,
    finite_float,
    finite_vector,
    positive_int,
)
from quadsmc_gym.vehicle import S500

NAN, INF = math.nan, math.inf
HOVER = "quadsmc_gym/S500Hover-v1"


# ---------------------------------------------------------------------- the module
def test_finite_float_refuses_nan_inf_bounds_and_wrong_types():
    assert finite_float("x", 2) == 2.0 and isinstance(finite_float("x", 2), float)
    assert finite_float("x", 0.0, 0.0) == 0.0
    for bad in (NAN, INF, -INF):
        with pytest.raises(ValueError, match=r"x = .*allowed: a finite number"):
            finite_float("x", bad)
    with pytest.raises(ValueError, match="allowed: a finite number > 0"):
        finite_float("x", 0.0, 0.0, low_open=True)
    with pytest.raises(ValueError, match="<= 1"):
        finite_float("x", 1.5, high=1.0)
    for bad in ("1.0", None, True, np.bool_(False), [1.0]):
        with pytest.raises(TypeError, match="is not a number"):
            finite_float("x", bad)


def test_wrong_type_errors_are_both_type_and_value_errors():
    with pytest.raises(ArgumentTypeError) as info:
        finite_float("x", "fast")
    assert isinstance(info.value, TypeError) and isinstance(info.value, ValueError)


def test_positive_int_refuses_floats_bools_and_small_values():
    assert positive_int("n", np.int64(3)) == 3
    assert positive_int("seed", 0, minimum=0) == 0
    for bad in (1.5, 1.0, True, "2", None):
        with pytest.raises(TypeError, match=r"n = .* is not an integer; allowed: an integer >="):
            positive_int("n", bad)
    with pytest.raises(ValueError, match="n = 0; allowed: an integer >= 1"):
        positive_int("n", 0)


def test_choice_bool_flag_and_options():
    assert choice("mode", "a", ("a", "b")) == "a"
    with pytest.raises(ValueError, match="mode = 'c'; allowed: a, b"):
        choice("mode", "c", ("a", "b"))
    with pytest.raises(ValueError, match="allowed"):
        choice("mode", ["unhashable"], ("a",))
    assert bool_flag("flag", np.bool_(True)) is True
    for bad in ("no", "False", 0, 1, None):
        with pytest.raises(TypeError, match=r"flag = .* is not a bool; allowed: True, False"):
            bool_flag("flag", bad)
    assert check_options("opt", None, ("a",)) == {}
    with pytest.raises(ValueError, match=r"unknown opt \['z'\]; allowed: a, b"):
        check_options("opt", {"a": 1, "z": 2}, ("a", "b"))
    with pytest.raises(TypeError, match="is not a dict"):
        check_options("opt", [("a", 1)], ("a",))


def test_finite_vector_checks_shape_finiteness_bounds_and_type():
    np.testing.assert_array_equal(finite_vector("v", [1, 2, 3], (3,)), [1.0, 2.0, 3.0])
    assert finite_vector("v", np.zeros((5, 3)), (-1, 3)).shape == (5, 3)
    with pytest.raises(ValueError, match=r"v has shape \(2,\); allowed: .*shape \(3,\)"):
        finite_vector("v", [1, 2], (3,))
    with pytest.raises(ValueError, match=r"v = \[1.0, nan, 3.0\]"):
        finite_vector("v", [1, NAN, 3], (3,))
    with pytest.raises(ValueError, match="> 0"):
        finite_vector("v", [1, 0, 3], (3,), 0.0, low_open=True)
    for bad in ("abc", ["1", "2", "3"], [True, False, True], None, [object()] * 3):
        with pytest.raises(TypeError, match="is not numeric"):
            finite_vector("v", bad, (3,))


def test_arg_type_turns_refusals_into_argparse_errors():
    parse = arg_type(float, finite_float, low=0.0, low_open=True)
    assert parse("2.5") == 2.5
    for bad in ("nan", "0", "-1", "x"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse(bad)
    with pytest.raises(argparse.ArgumentTypeError, match="not an integer"):
        arg_type(int, positive_int)("1.5")


# ---------------------------------------------------------------------- F9: gains
@pytest.mark.parametrize("kw, msg", [
    ({"yaw_weight": -5}, r"yaw_weight = -5; allowed: a finite number > 0 and <= 1"),
    ({"yaw_weight": NAN}, "yaw_weight = nan"),
    ({"yaw_weight": 0.0}, "yaw_weight"),
    ({"rate_int_lim": (NAN, 0.1, 0.1)}, r"rate_int_lim = \[nan, 0.1, 0.1\]"),
    ({"rate_int_lim": (-0.1, 0.1, 0.1)}, "rate_int_lim .*>= 0"),
    ({"vel_int_lim": (INF, 1.0, 1.0)}, "vel_int_lim"),
    ({"vel_max": (-1.0, 12.0, 3.0)}, r"vel_max = \[-1.0, 12.0, 3.0\]; allowed: .* > 0"),
    ({"vel_max": (0.0, 12.0, 3.0)}, "vel_max"),
    ({"rate_max": "fast"}, "rate_max = 'fast' is not numeric"),
    ({"rate_max": (1.0, 2.0)}, r"rate_max has shape \(2,\)"),
    ({"xy_p": NAN}, "xy_p must be finite"),
    ({"xy_p": "1.0"}, "xy_p = '1.0' is not numeric"),
    ({"xy_vel_i": -0.1}, "xy_vel_i = .* violates"),
    ({"vehicle": "S500"}, "vehicle must be a VehicleParams"),
])
def test_pid_gains_refuse_every_bad_field(kw, msg):
    with pytest.raises(ValueError, match=msg):
        PIDGains(**kw)


def test_pid_gains_keep_valid_settings_as_float_tuples():
    g = PIDGains(vel_max=[1, 2, 3], yaw_weight=1)
    assert g.vel_max == (1.0, 2.0, 3.0) and g.yaw_weight == 1.0
    assert PIDGains().rate_int_lim == PIDGains().rate_int_lim  # defaults pass


@pytest.mark.parametrize("kw, msg", [
    ({"a1": (NAN, 1.0)}, "a1 must be finite"),
    ({"k1": (-1.0, 1.0)}, "violates condition A5"),
    ({"eps": "wide"}, "eps = 'wide' is not numeric"),
    ({"c": (True, True)}, "is not numeric"),
    ({"a2": INF}, "a2 must be finite"),
    ({"vehicle": None}, "vehicle must be a VehicleParams"),
])
def test_smc_gains_refuse_bad_fields(kw, msg):
    with pytest.raises(ValueError, match=msg):
        SMCGains(**kw)


def test_gain_file_with_a_bad_vehicle_block_is_a_value_error():
    d = SMCGains().to_dict()
    d["vehicle"]["mass"] = 1.0
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['mass'\]; allowed: m, g"):
        SMCGains.from_dict(d)
    d = SMCGains().to_dict()
    d["vehicle"]["m"] = "heavy"
    with pytest.raises(ValueError, match=r"VehicleParams.m = 'heavy' is not a number"):
        SMCGains.from_dict(d)
    d["vehicle"] = [1, 2]
    with pytest.raises(ValueError, match="not an object"):
        SMCGains.from_dict(d)


# ---------------------------------------------------------------------- F7: registered ids
def test_a_registered_id_refuses_a_contradicting_task():
    with pytest.raises(ValueError, match=r"S500Hover-v1 flies task 'hover'; task = 'figure8' "
                                         r"contradicts it .*S500Figure8-v1"):
        gym.make(HOVER, task="figure8", backend="analytic")
    with pytest.raises(ValueError, match="contradicts"):
        gym.make_vec("quadsmc_gym/S500Figure8-v1", num_envs=2, backend="analytic",
                     vectorization_mode="vector_entry_point", task="hover")
    env = gym.make(HOVER, task="hover", backend="analytic")  # the id's own task is fine
    assert env.unwrapped.task == "hover" and env.spec.kwargs["task"] == "hover"


def test_each_id_time_limit_covers_its_flight():
    for env_id in ("quadsmc_gym/S500Hover-v1", "quadsmc_gym/S500Figure8-v1"):
        env = gym.make(env_id, backend="analytic")
        assert env.spec.max_episode_steps == env.unwrapped.max_steps
    for axis in ("x", "y", "z", "yaw"):  # the z step is the longest (36.6 s)
        env = gym.make("quadsmc_gym/S500Step-v1", axis=axis, backend="analytic")
        assert env.spec.max_episode_steps >= env.unwrapped.max_steps


def test_a_flight_longer_than_the_id_limit_warns():
    with pytest.warns(UserWarning, match="longer than the id's time limit"):
        gym.make(HOVER, backend="analytic", trajectory_kwargs={"hold_s": 60.0})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym.make(HOVER, backend="analytic")


# ---------------------------------------------------------------------- F8: reset options
@pytest.mark.parametrize("options, err, msg", [
    ({"pos": [NAN] * 3}, ValueError, r"options\['pos'\] = \[nan, nan, nan\]; allowed: finite"),
    ({"pos": [0.0, 0.0]}, ValueError, r"has shape \(2,\)"),
    ({"pos": "centre"}, TypeError, "is not numeric"),
    ({"pos": [5.0, 0.0, -1.0]}, ValueError, r"outside the chamber; allowed: \|x\| < 1.075"),
    ({"pos": [0.0, 0.0, -3.0]}, ValueError, "outside the chamber"),
    ({"pos": [0.0, 0.0, 0.5]}, ValueError, "below the landed height"),
    ({"speed": 1.0}, ValueError, r"unknown reset option\(s\) \['speed'\]; allowed: pos"),
    ({"reset_mask": np.array([True])}, ValueError, "unknown reset option"),
])
def test_single_env_reset_refuses_bad_options(options, err, msg):
    env = gym.make(HOVER, backend="analytic")
    with pytest.raises(err, match=msg):
        env.reset(seed=0, options=options)


def test_single_env_reset_pos_starts_there_and_a_refusal_changes_nothing():
    env = S500FlightEnv(backend="analytic", sensor="ideal")
    obs0, _ = env.reset(seed=3)
    with pytest.raises(ValueError):
        env.reset(seed=4, options={"pos": [NAN] * 3})
    np.testing.assert_array_equal(env.truth.pos[0], [0.0, 0.0, -S500.cm_height_landed])
    obs, info = env.reset(seed=3, options={"pos": [0.2, -0.1, -1.0]})
    np.testing.assert_allclose(info["truth"]["pos"], [0.2, -0.1, -1.0])
    np.testing.assert_allclose(env.plant.motors.u[0], S500.hover_throttle)  # airborne start
    np.testing.assert_array_equal(obs["reference"], obs0["reference"])
    _, _, term, _, _ = env.step(np.full(4, S500.hover_throttle))
    assert not term
    env.reset(seed=3, options={})  # empty options are the default start
    np.testing.assert_array_equal(env.truth.pos[0], [0.0, 0.0, -S500.cm_height_landed])


def test_vector_env_reset_validates_and_applies_options():
    v = gym.make_vec(HOVER, num_envs=3, backend="analytic",
                     vectorization_mode="vector_entry_point", sensor="ideal")
    for bad, msg in (({"pos": [INF, 0.0, -1.0]}, "finite"), ({"spin": 1}, "allowed: pos, "
                                                                         "reset_mask"),
                     ({"pos": np.zeros((2, 3))}, r"shape \(2, 3\)")):
        with pytest.raises(ValueError, match=msg):
            v.reset(seed=0, options=bad)
    start = np.array([[0.1, 0.0, -1.0], [0.0, 0.2, -0.5], [0.0, 0.0, -S500.cm_height_landed]])
    _, info = v.reset(seed=0, options={"pos": start})
    np.testing.assert_allclose(info["truth"]["pos"], start)
    _, info = v.reset(options={"pos": [0.3, 0.0, -1.0],
                               "reset_mask": np.array([False, True, False])})
    np.testing.assert_allclose(info["truth"]["pos"][1], [0.3, 0.0, -1.0])


# ---------------------------------------------------------------------- F10: optimiser options
@pytest.mark.parametrize("optimizer, options, msg", [
    ("random", {"popsize": 4}, r"unknown random option\(s\) \['popsize'\]; allowed: none"),
    ("de", {"c1": 1.0}, r"unknown de option\(s\) \['c1'\]; allowed: popsize, mutation"),
    ("pso", {"sigma0": 0.2}, r"unknown pso option\(s\) \['sigma0'\]; allowed: c1, c2, w"),
    ("pso", {"c1": NAN}, "pso option c1 = nan; allowed: a finite number >= 0"),
    ("pso", {"w": "big"}, "pso option w = 'big' is not a number"),
    ("pso", {"velocity_clamp": 0.0}, "velocity_clamp"),
    ("pso", {"bh_strategy": "periodic"}, "bh_strategy = 'periodic'; allowed: reflective"),
    ("de", {"mutation": (1.5, 0.5)}, "lo <= hi"),
    ("de", {"mutation": 2.5}, "< 2"),
    ("de", {"recombination": INF}, "recombination"),
    ("de", {"popsize": 2.5}, "not an integer"),
    ("cmaes", {"sigma0": 0.0}, "sigma0"),
])
def test_optimiser_options_are_checked_by_name_and_value(optimizer, options, msg):
    with pytest.raises(ValueError, match=msg):
        check_optimizer_options(optimizer, options)
    with pytest.raises(ValueError, match=msg):  # before any objective is built or flown
        run_optimizer(optimizer, "pid", budget=1, options=options, plant="no-such-plant")


def test_valid_optimiser_options_pass_through():
    assert check_optimizer_options("de", {"mutation": [0.4, 0.9], "strategy": "rand1bin"}) == \
        {"mutation": (0.4, 0.9), "strategy": "rand1bin"}
    assert check_optimizer_options("pso", {"c1": 2}) == {"c1": 2.0}


def test_run_pso_refuses_bad_options_before_flying():
    with pytest.raises(ValueError, match="pso option c2 = inf"):
        run_pso("pid", n_particles=2, iters=1, options={"c2": INF}, plant="no-such-plant")
    with pytest.raises(ValueError, match=r"unknown pso option\(s\) \['c3'\]"):
        run_pso("pid", n_particles=2, iters=1, options={"c3": 1.0}, plant="no-such-plant")


class _Bowl:
    """A cheap objective over the PID box (a quadratic bowl), for the start-point warning."""

    controller = "pid"
    gains_cls = PIDGains
    space = PIDGains.space()

    def bounds(self):
        return PIDGains.free_bounds()

    def __call__(self, x):
        return np.sum(np.asarray(x) ** 2, axis=-1)


def test_initial_gains_outside_the_box_warn_naming_the_coordinates():
    lo, hi = PIDGains.free_bounds()
    names = PIDGains.free_names()
    x = (lo + hi) / 2
    x[0] = hi[0] + 1.0
    with pytest.warns(UserWarning, match=r"xy_p = .* not in \[.*\]; the search starts from them "
                                         "clipped"):
        out = clip_start(x, lo, hi, names, "the initial gains")
    assert out[0] == hi[0]
    outside = PIDGains(xy_p=10.0 ** (hi[0] + 1.0))
    with pytest.warns(UserWarning, match="initial gains lie outside the search box"):
        run_optimizer("random", budget=2, batch=2, objective=_Bowl(), initial_gains=outside)
    with pytest.warns(UserWarning, match="initial gains lie outside the search box"):
        run_pso(n_particles=2, iters=1, objective=_Bowl(), init=outside)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        run_optimizer("random", budget=2, batch=2, objective=_Bowl(), initial_gains=PIDGains())


# ---------------------------------------------------------------------- F11, F12: the CLI
def _usage_error(argv, capsys) -> str:
    """Run ``quadsmc argv``; assert exit status 2 and one ``error:`` line, no traceback."""
    try:
        rc = quadsmc(argv)
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("argv, msg", [
    (["hover", "--seconds", "nan"], "argument --seconds: value = nan; allowed: a finite number"),
    (["hover", "--seconds", "-1"], "--seconds"),
    (["hover", "--backend", "analytic", "--altitude", "5"], "outside the chamber"),
    (["paper", "--workers", "-1"], "argument --workers: value = -1; allowed: an integer >= 1"),
    (["paper", "--workers", "0"], "argument --workers: value = 0"),
    (["compare", "--seeds", "0"], "argument --seeds"),
    (["render", "--fps", "0"], "argument --fps: value = 0.0; allowed: a finite number > 0"),
    (["render", "--width", "1.5"], "argument --width: '1.5' is not an integer"),
    (["render", "--task", "loop"], "argument --task"),
    (["tune", "--option", "c1=nan"], "pso option c1 = 'nan' is not a number"),
    (["tune", "--option", "c1=NaN"], "pso option c1 = nan; allowed"),
    (["tune", "--optimizer", "random", "--option", "foo=1"],
     r"unknown random option\(s\) \['foo'\]"),
    (["tune", "--optimizer", "de", "--option", "c1=1.5"], r"unknown de option\(s\) \['c1'\]"),
    (["tune", "--particles", "0"], "argument --particles"),
    (["tune", "--hold-s", "inf"], "argument --hold-s"),
    (["sweep", "--optimizer", "random", "--option", "c1=1", "--dry-run"],
     r"unknown random option\(s\) \['c1'\]"),
    (["sweep", "--jobs", "0", "--dry-run"], "argument --jobs"),
    *[([cmd, "--world", "moon"], r"argument --world: invalid choice: 'moon' \(choose from "
                                 r"'?lab'?, '?ideal'?\)")
      for cmd in ("paper", "compare", "render", "tune")],
    (["sweep", "--world", "ideal", "moon", "--dry-run"], "argument --world: invalid choice"),
])
def test_cli_usage_errors_exit_2_with_one_error_line(argv, msg, capsys):
    import re

    line = _usage_error(argv, capsys)
    assert re.search(msg, line), line


def test_tune_init_gains_with_a_bad_vehicle_block_is_a_usage_error(tmp_path, capsys):
    d = SMCGains().to_dict()
    d["vehicle"]["mass"] = 1.0
    f = tmp_path / "g.json"
    import json

    f.write_text(json.dumps(d))
    line = _usage_error(["tune", "--quick", "--init-gains", str(f), "--out",
                         str(tmp_path / "o")], capsys)
    assert "refused" in line and "mass" in line
    line = _usage_error(["tune", "--quick", "--init-gains", str(tmp_path)], capsys)
    assert "refused" in line  # a directory, not a file


def test_tune_out_unwritable_is_refused_before_the_search(tmp_path, capsys, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    flown = []
    import quadsmc_gym.tune.pso as pso

    monkeypatch.setattr(pso, "run_pso", lambda *a, **k: flown.append(1))
    line = _usage_error(["tune", "--quick", "--no-progress", "--out", str(blocker / "sub")],
                        capsys)
    assert "--out: cannot write into" in line and not flown
    assert not any(p.name.startswith(".write-test") for p in tmp_path.rglob("*"))


def test_check_writable_dir_creates_the_folder_and_leaves_nothing(tmp_path):
    from quadsmc_gym._io import check_writable_dir

    out = check_writable_dir(tmp_path / "a" / "b")
    assert out.is_dir() and list(out.iterdir()) == []


# ---------------------------------------------------------------------- the smaller ones
def test_ground_effect_must_be_a_bool():
    for bad in ("no", 0, None):
        with pytest.raises(TypeError, match=r"ground_effect = .* is not a bool"):
            S500FlightEnv(backend="analytic", ground_effect=bad)
        with pytest.raises(TypeError, match="ground_effect"):
            AnalyticPlant(ground_effect=bad)
    assert S500FlightEnv(backend="analytic", ground_effect=False).plant.ground_effect is False


def test_flight_env_numeric_arguments():
    for kw, msg in (({"control_hz": NAN}, "control_hz = nan"),
                    ({"tilt_limit_deg": 90}, "tilt_limit_deg = 90"),
                    ({"render_size": (480, 0)}, r"render_size\[1\]"),
                    ({"render_size": (480.5, 640)}, "not an integer"),
                    ({"task": "loop"}, "task = 'loop'; allowed: hover"),
                    ({"backend": "bullet"}, "allowed: mujoco, analytic")):
        with pytest.raises(ValueError, match=msg):
            S500FlightEnv(**{"backend": "analytic", **kw})


@pytest.mark.parametrize("make", [lambda: SMCController(), lambda: PIDController(),
                                  lambda: PolicyController(lambda x: x[:, :4])])
def test_controller_reset_refuses_a_non_integer_n(make):
    ctrl = make()
    for bad in (1.5, True, "2", 0):
        with pytest.raises(ValueError, match="n = "):
            ctrl.reset(bad)
    ctrl.reset(np.int64(2))
    assert ctrl.n == 2


def test_analytic_plant_refuses_a_start_outside_the_chamber():
    p = AnalyticPlant(n=2)
    with pytest.raises(ValueError, match=r"pos\[1\] = \[1.5, 0.0, -1.0\] m is outside the "
                                         r"chamber; allowed: \|x\| < 1.075, \|y\| < 1.1, "
                                         r"-2.3 < z"):
        p.reset(pos=[[0.0, 0.0, -1.0], [1.5, 0.0, -1.0]])
    AnalyticPlant(floor=False).reset(pos=[5.0, 0.0, 3.0])  # free flight: anywhere


def test_reward_weights_refuse_bools_and_nan():
    from quadsmc_gym.task import RewardWeights

    for bad in (NAN, -1.0, True, "1"):
        with pytest.raises(ValueError, match=r"RewardWeights.crash"):
            RewardWeights(crash=bad)


# ---------------------------------------------------------------------- F6: unstable simulation
def test_a_lost_simulation_is_a_nan_state_and_the_task_calls_it_unstable():
    """Both plants report a simulation they lost (MuJoCo's automatic reset, a diverged
    integration) as a NaN State for that vehicle only, until its reset; the crash rule's reason
    for a non-finite state is ``"unstable"``."""
    from quadsmc_gym.plant.mujoco_plant import MujocoPlant
    from quadsmc_gym.task import FlightTask

    h = S500.hover_throttle
    p = MujocoPlant(n=2)
    p.reset(pos=[[0.0, 0.0, -1.0]] * 2, motors=np.full((2, 4), h),
            vel=[[0.0, 0.0, 0.0], [0.0, 0.0, 1e300]])
    st = p.step(np.full((2, 4), h))
    assert st.is_finite().tolist() == [True, False]
    rows = np.zeros((2, 12))
    rows[:, 2] = -1.0  # the reference at the start point, 1 m up
    code, _ = FlightTask(S500).outcome(st, rows, np.full((2, 4), h))
    assert [REASONS[c] for c in code] == ["", "unstable"]
    assert p.reset(pos=[[0.0, 0.0, -1.0]] * 2, motors=np.full((2, 4), h)).is_finite().all()
    a = AnalyticPlant(n=1)
    a.reset(pos=[0.0, 0.0, -1.0], vel=[0.0, 0.0, 1e300], motors=[h] * 4)
    assert not a.step(np.full((1, 4), h)).is_finite().any()


def test_env_terminates_an_unstable_mujoco_simulation_with_its_own_reason():
    env = S500FlightEnv(backend="mujoco", trajectory_kwargs={"takeoff": False})
    env.reset(seed=0)
    env.plant.reset(pos=[0.0, 0.0, -1.0], vel=[0.0, 0.0, 1e300],
                    motors=[S500.hover_throttle] * 4)
    _, _, term, _, info = env.step(np.full(4, S500.hover_throttle))
    assert term and info["termination"] == "unstable" and "unstable" in info["warning"]
    assert np.isfinite(env.step(np.full(4, 0.5))[0]["state"]).all()


def test_vector_env_and_rollout_report_an_unstable_simulation_and_recover():
    """F6 on the other drivers: a sub-env whose MuJoCo simulation blows up (a 1e200 N push)
    ends with "unstable" and a warning, the others fly on, and the next step autoresets it to
    a finite observation; rollout records the same reason."""
    ve = gym.make_vec("quadsmc_gym/S500Hover-v1", num_envs=3, backend="mujoco",
                      vectorization_mode="vector_entry_point")
    ve.reset(seed=0)
    push = np.zeros((3, 3))
    push[1, 2] = -1e200
    ve.unwrapped.plants[0].set_external_wrench(force_ned=push)
    _, _, term, _, info = ve.step(np.full((3, 4), 0.4))
    assert term.tolist() == [False, True, False]
    assert info["termination"].tolist() == ["", "unstable", ""]
    assert info["_warning"].tolist() == [False, True, False] and "unstable" in info["warning"][1]
    obs, _, term, _, _ = ve.step(np.full((3, 4), 0.4))  # the autoreset step
    assert np.isfinite(obs["state"]).all() and not term.any()

    env = gym.make("quadsmc_gym/S500Hover-v1", backend="mujoco")
    env.reset(seed=0)
    env.unwrapped.plant.set_external_wrench(force_ned=np.array([[0.0, 0.0, -1e200]]))
    log = quadsmc_gym.rollout(env, SMCController(), seed=0, max_steps=50)
    assert log.meta["termination"] == "unstable" and log.crashed
