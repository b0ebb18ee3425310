"""The world switch above the plant (quadsmc_gym/world/lab.py): every env id, the vector env,
rollout and its log, the paper runner's cache, the report and the tuning path take ``world``,
with one default each (``DEFAULT_WORLD``, ``"lab"``, for envs and the paper; ``TUNING_WORLD``,
``"ideal"``, for tuning).

The lab world's estimate errors reach the env's sensors through
:func:`~quadsmc_gym.world.lab.estimate_config` (an attitude bias and 8 ticks of VIO latency).
"""

from __future__ import annotations

import dataclasses
import json

import gymnasium as gym
import pytest

import quadsmc_gym
from quadsmc_gym.cli import build_parser
from quadsmc_gym.control import PIDController
from quadsmc_gym.envs.flight import S500FlightEnv, flight_setup
from quadsmc_gym.flightlog import FlightLog, world_record
from quadsmc_gym.paper.runner import Flight, PaperSettings, _cached, _digest, cache_key
from quadsmc_gym.tune.batchflight import TUNING_WORLD
from quadsmc_gym.world.lab import (
    DEFAULT_WORLD,
    IDEAL,
    LAB,
    WORLD_NAMES,
    LabAir,
    estimate_config,
    world_attitude_bias,
)
from quadsmc_gym.world.scenarios import get_scenario

TASK_IDS = [i for i in quadsmc_gym.ENV_IDS if "GainTuning" not in i]
HOVER = "quadsmc_gym/S500Hover-v1"
AIR = {"takeoff": False, "landing": False, "hold_s": 0.2, "settle_s": 0.0}


def test_the_defaults_are_stated_once():
    assert DEFAULT_WORLD == "lab" and TUNING_WORLD == "ideal"
    assert set(WORLD_NAMES) == {"lab", "ideal"}


@pytest.mark.parametrize("env_id", TASK_IDS)
def test_gym_make_world_ideal_reaches_the_plant_and_the_estimate(env_id):
    env = gym.make(env_id, backend="analytic", world="ideal")
    base = env.unwrapped
    assert base.world is IDEAL and base.setup.world is IDEAL
    assert base.plant.world.name == "ideal"
    assert base.sensor_config == get_scenario("nominal").sensors  # ideal: the scenario's own
    assert base._init_kwargs["world"] == "ideal"


@pytest.mark.parametrize("backend", ["analytic", "mujoco"])
def test_the_default_env_world_is_lab_and_its_estimate_is_the_worlds(backend):
    env = gym.make(HOVER, backend=backend, scenario="weight_cm")
    base = env.unwrapped
    assert base.world is LAB and base.plant.world.name == DEFAULT_WORLD == "lab"
    lab = estimate_config(LAB, get_scenario("weight_cm").sensors, base.vehicle)
    assert base.sensor_config == lab
    assert lab.vio_latency_ticks == 8 and lab.euler_bias == world_attitude_bias(LAB, base.vehicle)
    assert abs(lab.euler_bias[1]) > 0.05  # the 4.4 deg pitch bias, not zero
    # the sensor argument overrides the world's estimate: a dict field by field, a config whole
    over = S500FlightEnv(backend=backend, sensor={"pos_std": 0.0})
    assert over.sensor_config == dataclasses.replace(
        estimate_config(LAB, get_scenario("nominal").sensors, base.vehicle), pos_std=0.0)
    truth = S500FlightEnv(backend=backend, sensor="ideal").sensor_config
    assert truth.vio_latency_ticks == 0 and truth.euler_bias == (0.0, 0.0, 0.0)


def test_a_world_object_is_taken_as_given():
    calm = LAB.replace(air=LabAir(jet_miss=0.0))
    env = S500FlightEnv(backend="analytic", world=calm)
    assert env.world is calm and env.plant.world is calm
    assert flight_setup(world=calm).world is calm


@pytest.mark.parametrize("make", [
    lambda w: gym.make(HOVER, backend="analytic", world=w),
    lambda w: gym.make_vec(HOVER, num_envs=2, backend="analytic",
                           vectorization_mode="vector_entry_point", world=w),
    lambda w: gym.make("quadsmc_gym/S500GainTuning-v0", hold_s=0.5, tests=("z",), world=w),
    lambda w: PaperSettings(world=w),
])
def test_a_bad_world_is_a_value_error_naming_it_and_the_allowed_ones(make):
    with pytest.raises(ValueError, match=r"world = 'moon'; allowed: lab, ideal"):
        make("moon")


def test_the_vector_env_flies_one_world_in_every_group():
    v = gym.make_vec(HOVER, num_envs=3, backend="analytic", scenario=["nominal", "wind",
                                                                       "nominal"],
                     vectorization_mode="vector_entry_point", world="ideal")
    u = v.unwrapped
    assert u.world is IDEAL and "world='ideal'" in repr(u)
    assert [g.plant.world.name for g in u._groups] == ["ideal", "ideal"]
    assert all(g.setup.world is IDEAL for g in u._groups)
    lab = gym.make_vec(HOVER, num_envs=2, backend="analytic",
                       vectorization_mode="vector_entry_point").unwrapped
    assert lab.world is LAB and lab._groups[0].plant.world is LAB
    assert lab._groups[0].setup.sensor_config.vio_latency_ticks == 8


def test_pickling_keeps_the_world():
    import pickle

    env = S500FlightEnv(backend="analytic", world="ideal")
    assert pickle.loads(pickle.dumps(env)).world is IDEAL
    calm = LAB.replace(air=LabAir(jet_miss=0.0))
    assert pickle.loads(pickle.dumps(S500FlightEnv(backend="analytic", world=calm))).world \
        == calm


# ---------------------------------------------------------------------- the log
@pytest.mark.parametrize("world", ["ideal", "lab"])
def test_the_log_records_the_world_and_keeps_it_through_save_and_load(world, tmp_path):
    env = gym.make(HOVER, backend="analytic", trajectory_kwargs=AIR, world=world)
    log = quadsmc_gym.rollout(env, PIDController(), seed=0, max_steps=5)
    w = log.meta["world"]
    assert log.world == w and w["name"] == world
    assert w == json.loads(json.dumps(env.unwrapped.world.describe()))
    assert (w["rotors"] is None) == (world == "ideal")
    assert log.meta["env_kwargs"]["world"] == world
    back = FlightLog.load(log.save(tmp_path / "h.npz"))
    assert back.world == w == world_record(world)


def test_a_log_without_the_world_is_unknown_and_flown_again(tmp_path):
    """A log from before the world was recorded is not labelled ``"ideal"``: its ``world`` is
    None, and the paper cache re-flies it (its key has no world)."""
    settings = PaperSettings(quick=True, seeds=1, backend="analytic", workers=1, world="ideal")
    f = Flight("hover", "nominal", "pid", 0)
    env = gym.make(HOVER, backend="analytic", trajectory_kwargs=AIR, world="ideal")
    log = quadsmc_gym.rollout(env, PIDController(), seed=0, max_steps=5)
    key = cache_key(f, settings)
    old_key = {**key, "world": None}  # the placeholder of the versions before the switch
    log.meta.pop("world")
    log.meta.update(cache_key=_digest(old_key), cache_params=old_key)
    path = log.save(tmp_path / f"{f.name}.npz")
    old = FlightLog.load(path)
    assert old.world is None
    assert _cached(path, key) == (None, "flown with another world")
    log.meta.update(world=world_record("ideal"), cache_key=_digest(key), cache_params=key)
    log.save(path)
    assert _cached(path, key)[1] == "same key"


# ---------------------------------------------------------------------- the paper runner
def test_the_cache_key_holds_the_worlds_full_description():
    f = Flight("hover", "nominal", "smc", 0)
    lab = cache_key(f, PaperSettings(quick=True))
    ideal = cache_key(f, PaperSettings(quick=True, world="ideal"))
    assert lab["world"] == world_record(LAB) and ideal["world"] == world_record(IDEAL)
    assert lab != ideal
    moved = LAB.replace(air=LabAir(jet_miss=0.1))  # one lab parameter changed: flown again
    assert cache_key(f, PaperSettings(quick=True, world=moved))["world"] != lab["world"]
    # a flight's own env_kwargs["world"] is the world it flies, and so the key's
    own = Flight("hover", "nominal", "smc", 0, env_kwargs={"world": "ideal"})
    assert cache_key(own, PaperSettings(quick=True))["world"] == ideal["world"]


def test_fly_all_flies_the_settings_world_and_refies_for_another(tmp_path):
    from quadsmc_gym.paper.runner import fly_all

    f = Flight("hover", "nominal", "pid", 0, env_kwargs={"trajectory_kwargs": AIR})
    ideal = PaperSettings(quick=True, seeds=1, backend="analytic", workers=1, world="ideal")
    logs = fly_all([f], ideal, tmp_path)
    assert logs[f.name].world["name"] == "ideal"
    again = fly_all([f], ideal, tmp_path)
    assert again.loaded == [f.name]
    calm = dataclasses.replace(IDEAL, name="ideal-copy")
    other = fly_all([f], dataclasses.replace(ideal, world=calm), tmp_path)
    assert other.reflown == {f.name: "flown with another world"}
    assert other[f.name].world["name"] == "ideal-copy"


def test_the_report_header_names_the_world():
    from quadsmc_gym.paper.run import _world_remark

    assert "World `ideal`" in _world_remark("ideal")
    assert "quadsmc_gym/world/lab.py" in _world_remark("lab")
    assert PaperSettings().world_name == "lab"
    assert PaperSettings(world="ideal").world_name == "ideal"


# ---------------------------------------------------------------------- tuning
def test_the_tuning_path_defaults_to_ideal_and_takes_lab():
    from quadsmc_gym.tune.batchflight import make_tuning_plant, make_tuning_sensors
    from quadsmc_gym.tune.objective import StepObjective
    from quadsmc_gym.tune.validation import TrackingValidation
    from quadsmc_gym.vehicle import S500

    obj = StepObjective(hold_s=0.5, tests=("z",))
    assert obj.world_obj is IDEAL and obj.spec()["world"] == world_record(IDEAL)
    assert StepObjective(hold_s=0.5, tests=("z",), world="lab").world_obj is LAB
    assert TrackingValidation().world_obj is IDEAL
    assert TrackingValidation(world="lab").world_obj is LAB
    sc = get_scenario("nominal")
    assert make_tuning_plant("analytic", 2, sc, S500).world is IDEAL
    assert make_tuning_plant("analytic", 2, sc, S500, world="lab").world is LAB
    assert make_tuning_sensors(sc, S500).config == sc.sensors
    env = gym.make("quadsmc_gym/S500GainTuning-v0", hold_s=0.5, tests=("z",))
    assert env.unwrapped.objective.world_obj is IDEAL
    env = gym.make("quadsmc_gym/S500GainTuning-v0", hold_s=0.5, tests=("z",), world="lab")
    assert env.unwrapped.objective.world_obj is LAB


def test_fly_batch_hands_the_world_to_plant_and_sensors(monkeypatch):
    import quadsmc_gym.tune.batchflight as bf
    from quadsmc_gym.control import PIDGains
    from quadsmc_gym.trajectories import step_test

    seen = []
    real = bf.make_plant

    def spy(*a, **k):
        seen.append(("plant", k["world"]))
        return real(*a, **k)

    monkeypatch.setattr(bf, "make_plant", spy)
    monkeypatch.setattr(bf, "estimate_config", lambda w, base, v: seen.append(("est", w))
                        or base)
    bf.fly_batch(PIDGains(), [step_test("z", hold_s=0.02)], controller="pid", duration=0.02,
                 world="lab")
    assert seen == [("plant", LAB), ("est", LAB)]


def test_the_sweep_grid_has_a_world_axis():
    from quadsmc_gym.jobs.sweep import JOB_DEFAULTS, expand_grid

    assert JOB_DEFAULTS["world"] == TUNING_WORLD
    specs = expand_grid({"world": ["ideal", "lab"], "budget": 4})
    assert [s["world"] for s in specs] == ["ideal", "lab"]
    with pytest.raises(ValueError, match="world 'moon'; allowed: lab, ideal"):
        expand_grid({"world": "moon"})


# ---------------------------------------------------------------------- the CLI
@pytest.mark.parametrize("argv, default", [
    (["paper"], DEFAULT_WORLD), (["compare"], DEFAULT_WORLD), (["render"], DEFAULT_WORLD),
    (["tune"], TUNING_WORLD),
])
def test_cli_world_option_parses_with_its_default(argv, default):
    parser = build_parser()
    assert parser.parse_args(argv).world == default
    for w in WORLD_NAMES:
        assert parser.parse_args([*argv, "--world", w]).world == w


def test_cli_help_states_the_world_defaults(capsys):
    parser = build_parser()
    for cmd, default in (("paper", "lab"), ("compare", "lab"), ("tune", "ideal"),
                         ("sweep", "ideal")):
        with pytest.raises(SystemExit):
            parser.parse_args([cmd, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "--world {lab,ideal}" in text and f"(default {default})" in text, cmd


def test_sweep_cli_world_is_a_grid_axis(capsys):
    from quadsmc_gym.cli import main

    assert main(["sweep", "--world", "ideal", "lab", "--dry-run"]) == 0
    out = capsys.readouterr().out
    lines = [ln for ln in out.splitlines() if "{" in ln]
    assert [json.loads(ln.split(" ", 1)[1])["world"] for ln in lines] == ["ideal", "lab"]
    args = build_parser().parse_args(["sweep"])
    assert args.world is None  # unset: the file's axis or JOB_DEFAULTS
    assert build_parser().parse_args(["sweep", "--world", "lab"]).world == ["lab"]


def test_the_v1_ids_fly_the_lab_world_and_the_kept_v0_ids_the_ideal_one():
    from quadsmc_gym.envs.registration import ENV_IDS, IDEAL_ENV_IDS

    for new, old in zip(ENV_IDS[:4], IDEAL_ENV_IDS, strict=True):
        assert new.endswith("-v1") and old == new.replace("-v1", "-v0")
        env_new, env_old = gym.make(new, backend="analytic"), gym.make(old, backend="analytic")
        assert env_new.unwrapped.world.name == "lab"
        assert env_old.unwrapped.world.name == "ideal"
        assert env_new.unwrapped.task == env_old.unwrapped.task
        env_new.close()
        env_old.close()
