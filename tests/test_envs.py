"""Gymnasium environments: the API contract, spaces, rewards, termination, pickling, rendering."""

from __future__ import annotations

import copy
import hashlib
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import quadsmc_gym
from quadsmc_gym.contracts import Observation, Reference, State
from quadsmc_gym.control import PIDController, SMCController
from quadsmc_gym.envs.wrappers import FlatObservation, SymmetricAction
from quadsmc_gym.flightlog import FlightLog

TASK_IDS = [i for i in quadsmc_gym.ENV_IDS if "GainTuning" not in i]
BACKENDS = ["analytic", "mujoco"]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("env_id", TASK_IDS)
def test_check_env_passes_without_warnings(env_id, backend):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(env_id, backend=backend, scenario="wind_weight")
        check_env(env.unwrapped, skip_render_check=True)
        env.close()
    assert [str(w.message) for w in caught] == []


def test_check_env_gain_tuning_without_warnings():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make("quadsmc_gym/S500GainTuning-v0", hold_s=1.0, tests=("x", "z"))
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def test_every_id_spells_the_plant_backend_and_refuses_the_rest():
    """One spelling across the ids (issue 16): ``backend`` picks the plant of the flight envs
    and of the gain-tuning env; ``plant`` and unknown names are refused with the allowed list."""
    tune = gym.make("quadsmc_gym/S500GainTuning-v0", backend="mujoco", hold_s=1.0,
                    tests=("x",))
    assert tune.unwrapped.objective.plant == "mujoco"
    for env_id in ("quadsmc_gym/S500GainTuning-v0", "quadsmc_gym/S500Hover-v1"):
        with pytest.raises(ValueError, match=r"unknown argument.*'plant'.*allowed: .*backend"):
            gym.make(env_id, plant="mujoco")
        with pytest.raises(ValueError, match=r"unknown argument.*'bogus'"):
            gym.make(env_id, bogus=1)


def test_sb3_check_env_on_flat_wrapper():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = SymmetricAction(FlatObservation(gym.make("quadsmc_gym/S500Hover-v1",
                                                   backend="analytic")))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_checker.check_env(env, warn=True)
    assert [str(w.message) for w in caught if "stable_baselines3" in str(w.filename)] == []


def test_make_from_a_fresh_process():
    code = ("import quadsmc_gym, gymnasium as gym; "
            "e = gym.make('quadsmc_gym/S500Hover-v1', scenario='wind'); o, _ = e.reset(seed=0); "
            "print(sorted(o))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert "['motors', 'reference', 'state']" in out


def test_unknown_scenario_and_kwarg_list_the_valid_ones():
    with pytest.raises(ValueError, match="known: nominal, weight_cm, weight_offset, wind"):
        gym.make("quadsmc_gym/S500Hover-v1", scenario="storm")
    with pytest.raises(ValueError, match="allowed: task, scenario, backend"):
        gym.make("quadsmc_gym/S500Hover-v1", windy=True)
    with pytest.raises(ValueError, match="allowed: mujoco, analytic"):
        gym.make("quadsmc_gym/S500Hover-v1", backend="bullet")
    with pytest.raises(ValueError, match="only for task='step'"):
        gym.make("quadsmc_gym/S500Hover-v1", axis="x")


def test_reward_terms_sum_to_reward_and_info_carries_truth():
    env = gym.make("quadsmc_gym/S500Step-v1", axis="yaw", backend="analytic",
                   scenario="wind_weight")
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    ctrl = SMCController()
    ctrl.reset(1)
    for _ in range(300):
        action = ctrl.act(env.unwrapped.controller_observation)[0]
        obs, reward, _term, _trunc, info = env.step(action)
        assert env.observation_space.contains(obs)
        assert reward == pytest.approx(sum(info["reward_terms"].values()), abs=1e-12)
        assert set(info["reward_terms"]) == {"position", "attitude", "effort", "crash"}
    for key in ("truth", "reference", "wind", "payload_pos", "payload_vel", "motors_applied"):
        assert info[key] is not None, key
    # the wind at the vehicle is the scenario's (room turbulence + fan): not zero
    assert np.linalg.norm(info["wind"]) > 0.1


def test_invalid_actions_terminate_with_a_reason_and_slight_ones_are_clipped():
    env = gym.make("quadsmc_gym/S500Hover-v1", backend="analytic")
    env.reset(seed=0)
    _, r, term, trunc, info = env.step(np.array([0.3, np.nan, 0.3, 0.3]))
    assert term and not trunc and info["termination"] == "invalid_action"
    assert "non-finite" in info["invalid_action"] and r < 0
    env.reset(seed=0)
    _, _, term, _, info = env.step(np.array([0.3, 7.0, 0.3, 0.3]))
    assert term and "outside the action space" in info["invalid_action"]
    env.reset(seed=0)
    _, _, term, _, info = env.step(np.array([1.02, -0.02, 0.3, 0.3]))
    assert not term
    np.testing.assert_array_equal(info["motors_commanded"], [1.0, 0.0, 0.3, 0.3])
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))


def test_pwm_action_type_maps_microseconds():
    env = gym.make("quadsmc_gym/S500Hover-v1", backend="analytic", action_type="pwm")
    assert env.action_space.low[0] == 1000 and env.action_space.high[0] == 2000
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.full(4, 1500.0))
    np.testing.assert_allclose(info["motors_commanded"], 0.5)


def test_random_and_hostile_actions_never_crash_the_process():
    # 10^5 ticks of random, NaN and out-of-range actions with autoreset on termination.
    env = gym.make("quadsmc_gym/S500Hover-v1", backend="mujoco", sensor="ideal")
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    reasons = set()
    for i in range(100_000):
        kind = i % 1000
        if kind == 500:
            a = np.array([np.nan, 0.2, 0.2, 0.2])
        elif kind == 900:
            a = np.array([-3.0, 2.0, 0.2, 0.2])
        else:
            a = rng.uniform(0.0, 1.0, 4)
        _obs, r, term, trunc, info = env.step(a)
        assert np.isfinite(r)
        if term or trunc:
            reasons.add(info["termination"])
            env.reset()
    assert "invalid_action" in reasons


def _flight_digest(seed: int, backend: str) -> str:
    code = (
        "import hashlib, numpy as np, gymnasium as gym, quadsmc_gym;"
        "from quadsmc_gym.control import SMCController;"
        f"e = gym.make('quadsmc_gym/S500Hover-v1', backend='{backend}', scenario='wind');"
        f"log = quadsmc_gym.rollout(e, SMCController(), seed={seed}, max_steps=500);"
        "print(hashlib.sha256(np.ascontiguousarray(np.hstack([log.pos, log.est_pos, log.wind]))"
        ".tobytes()).hexdigest())"
    )
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True).stdout.strip()


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_seeded_determinism_across_processes(backend):
    a, b, c = _flight_digest(7, backend), _flight_digest(7, backend), _flight_digest(8, backend)
    assert a == b
    assert a != c


def test_deepcopy_and_pickle_keep_every_kwarg():
    env = gym.make("quadsmc_gym/S500Step-v1", axis="z", scenario="weight_cm", backend="analytic",
                   control_hz=125.0, tilt_limit_deg=45.0, sensor={"latency_ticks": 2})
    base = env.unwrapped
    for clone in (copy.deepcopy(base), pickle.loads(pickle.dumps(base))):
        assert clone._init_kwargs == base._init_kwargs
        assert clone.axis == "z" and clone.control_hz == 125.0
        assert clone.sensor_config.latency_ticks == 2
        o1, _ = clone.reset(seed=5)
        o2, _ = base.reset(seed=5)
        np.testing.assert_array_equal(o1["state"], o2["state"])


@pytest.mark.parametrize("controller", [SMCController, PIDController])
def test_rollout_figure8_offset_weight_mujoco(controller, tmp_path):
    # the ideal world (the controllers' model): the RMS bounds are that plant's
    env = gym.make("quadsmc_gym/S500Figure8-v1", scenario="weight_offset", world="ideal")
    log = quadsmc_gym.rollout(env, controller(), seed=0)
    m = log.metrics()
    assert m["crashed"] is False and log.meta["truncated"]
    # The paper's SMC keeps every position RMS below 10 cm (its PID too on the figure eight).
    for axis in ("rms_x_cm", "rms_y_cm", "rms_z_cm"):
        assert m[axis] < 10.0, (axis, m)
    # the payload swung: the ball moved relative to the vehicle
    rel = log.payload_pos - log.pos
    assert np.nanstd(rel[:, 0]) > 0.005
    # FlightLog round trip
    path = log.save(tmp_path / "fig8.npz")
    back = FlightLog.load(path)
    np.testing.assert_array_equal(back.pos, log.pos)
    assert back.meta["controller"] == controller.__name__
    assert back.metrics() == m
    csv = log.to_csv(tmp_path / "fig8.csv")
    header = csv.read_text().split("\n", 1)[0].split(",")
    assert header[:4] == ["t", "pos_x", "pos_y", "pos_z"]


def test_flightlog_detects_a_truncated_file(tmp_path):
    env = gym.make("quadsmc_gym/S500Hover-v1", backend="analytic")
    log = quadsmc_gym.rollout(env, SMCController(), seed=0, max_steps=50)
    path = log.save(tmp_path / "h.npz")
    data = path.read_bytes()
    broken = tmp_path / "broken.npz"
    broken.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="not a readable FlightLog"):
        FlightLog.load(broken)
    with pytest.raises(ValueError, match=r"\.npz"):
        log.save(tmp_path / "h.parquet")


@pytest.mark.parametrize("backend", BACKENDS)
def test_rgb_array_frames(backend, tmp_path):
    env = gym.make("quadsmc_gym/S500Hover-v1", backend=backend, scenario="weight_offset",
                   render_mode="rgb_array", render_size=(96, 128))
    env.reset(seed=0)
    frames = []
    for _ in range(20):
        env.step(np.full(4, 0.2))
        frames.append(env.render())
    f = frames[-1]
    assert f.shape == (96, 128, 3) and f.dtype == np.uint8
    assert f.std() > 5.0  # a real picture, not a blank buffer
    from quadsmc_gym.envs.render import write_video

    video = write_video(frames, tmp_path / "clip.mp4", fps=25)
    assert video.stat().st_size > 1000
    env.close()


def test_render_without_mode_warns_and_returns_none():
    env = gym.make("quadsmc_gym/S500Hover-v1", backend="analytic")
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.unwrapped.render() is None


def test_same_seed_same_observations_in_process():
    env = gym.make("quadsmc_gym/S500Hover-v1", backend="analytic", scenario="wind")
    digests = []
    for _ in range(2):
        obs, _ = env.reset(seed=11)
        h = hashlib.sha256()
        for _ in range(100):
            obs, *_ = env.step(np.full(4, 0.4))
            h.update(obs["state"].tobytes())
        digests.append(h.hexdigest())
    assert digests[0] == digests[1]


def test_two_threads_stepping_one_env_get_a_clear_error_not_a_crash():
    """A second thread entering step() while the first is inside raises RuntimeError (run in a
    subprocess: a crash there, rc 139, would fail the test instead of the suite)."""
    import subprocess
    import sys

    code = """
import threading, numpy as np, gymnasium as gym, quadsmc_gym
env = gym.make("quadsmc_gym/S500Hover-v1", scenario="wind_weight")
env.reset(seed=0)
errors, start = [], threading.Barrier(2)
def run():
    start.wait()
    try:
        for _ in range(3000):
            env.unwrapped.step(np.full(4, 0.33))
    except RuntimeError as exc:
        errors.append(str(exc))
threads = [threading.Thread(target=run) for _ in range(2)]
[t.start() for t in threads]
[t.join() for t in threads]
print(len(errors), errors[0] if errors else "")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    count, _, message = out.stdout.strip().partition(" ")
    assert int(count) >= 1, out.stdout
    assert "another thread" in message


def test_policy_controller_flies_a_policy_on_what_its_wrapped_env_showed_it():
    """A policy trained on FlatObservation + SymmetricAction, flown by rollout through
    policy_controller, sees the wrapped env's observations and gives the same flight as stepping
    the wrapped env with it (bit for bit, analytic backend, 60 ticks)."""
    from quadsmc_gym.envs import FlatObservation, SymmetricAction, policy_controller

    w = np.linspace(-0.02, 0.02, 28 * 4).reshape(28, 4)

    def policy(x):  # a fixed linear policy around the hover throttle, in [-1, 1]
        return np.clip(np.asarray(x, dtype=float) @ w - 0.336, -1.0, 1.0)

    def wrapped():
        return SymmetricAction(FlatObservation(gym.make("quadsmc_gym/S500Hover-v1",
                                                        backend="analytic")))

    env = wrapped()
    obs, _ = env.reset(seed=4)
    seen, applied = [], []
    for _ in range(60):
        seen.append(obs)
        obs, _, term, trunc, info = env.step(policy(obs[None])[0])
        applied.append(info["motors_commanded"])
        assert not (term or trunc)
    shown = []
    log = quadsmc_gym.rollout(wrapped(), policy_controller(
        lambda x: (shown.append(x.copy()), policy(x))[1], wrapped()), seed=4, max_steps=60)
    np.testing.assert_array_equal(np.concatenate(shown), np.asarray(seen, dtype=float))
    np.testing.assert_array_equal(log.motors[1:], np.asarray(applied))  # commanded, per tick
    with pytest.raises(ValueError, match="action_type='motors'"):
        policy_controller(policy, gym.make("quadsmc_gym/S500Hover-v1", backend="analytic",
                                           action_type="pwm"))


def _plain_copy(obs: Observation) -> Observation:
    """``obs`` rebuilt as a plain Observation of copies of its arrays (the generic act path)."""
    st, ref = obs.state, obs.ref
    return Observation(state=State(st.t, st.pos.copy(), st.vel.copy(), st.euler.copy(),
                                   st.rates.copy(), st.motors.copy()),
                       ref=Reference(ref.t, ref.pos.copy(), ref.vel.copy(), ref.acc.copy(),
                                     ref.yaw.copy(), ref.yaw_rate.copy(), ref.yaw_acc.copy()),
                       motors=None if obs.motors is None else obs.motors.copy())


@pytest.mark.parametrize("make", [SMCController, PIDController])
def test_the_env_observation_acts_as_its_own_tick_even_after_later_steps(make) -> None:
    """A compiled act reads an env observation's inputs in place while they are that tick's
    (control.base.live_inputs); the same controller history on a plain copy gives the same
    motors bit for bit, at the tick and for an observation kept across two later steps."""
    env = gym.make("quadsmc_gym/S500Hover-v1", scenario="wind_weight", backend="mujoco")
    base = env.unwrapped
    env.reset(seed=3)
    fast, plain = make(), make()
    fast.reset(1)
    plain.reset(1)
    kept = None
    for k in range(60):
        obs = base.controller_observation
        if k == 40:
            kept = obs
        a = fast.act(obs)
        np.testing.assert_array_equal(a, plain.act(_plain_copy(obs)))
        env.step(a)
    late, late_plain = make(), make()
    late.reset(1)
    late_plain.reset(1)
    a_kept = late.act(kept)  # its tick's inputs were overwritten 20 steps ago
    np.testing.assert_array_equal(a_kept, late_plain.act(_plain_copy(kept)))
    fresh = make()
    fresh.reset(1)
    assert not np.array_equal(a_kept, fresh.act(base.controller_observation))


@pytest.mark.parametrize("make", [SMCController, PIDController])
def test_a_controller_that_has_acted_pickles_and_copies_with_its_state(make) -> None:
    """A controller whose compiled act holds bundles (numba objects that do not pickle) still
    pickles and deep-copies after acting on env observations; the copy continues from the same
    filter, observer and integrator state (its next motors equal the original's, bit for bit),
    on arrays of its own."""
    import copy
    import pickle

    env = gym.make("quadsmc_gym/S500Hover-v1", scenario="wind_weight", backend="mujoco")
    base = env.unwrapped
    env.reset(seed=2)
    ctrl = make()
    ctrl.reset(1)
    for _ in range(30):
        env.step(ctrl.act(base.controller_observation))
    copies = [pickle.loads(pickle.dumps(ctrl)), copy.deepcopy(ctrl)]
    for _ in range(5):
        obs = base.controller_observation
        a = ctrl.act(obs)
        for c in copies:
            np.testing.assert_array_equal(c.act(obs), a)
        env.step(a)
    for c in copies:
        assert not any(np.shares_memory(x, y) for x, y in zip(c._act._own, ctrl._act._own,
                                                               strict=True))


def test_an_env_observation_builds_its_state_once_and_pickles_as_a_plain_one() -> None:
    """contracts.deferred_observation: ``state`` and ``ref`` are built on first read, once, from
    the step's own record (a later step does not change them); copy, pickle and
    dataclasses.replace see the three fields."""
    import dataclasses

    env = gym.make("quadsmc_gym/S500Hover-v1", backend="mujoco")
    base = env.unwrapped
    env.reset(seed=0)
    env.step(np.full(4, 0.3))
    obs = base.controller_observation
    truth_est = base.estimate
    env.step(np.full(4, 0.6))
    st = obs.state
    assert st is obs.state and obs.ref is obs.ref
    np.testing.assert_array_equal(st.pos, truth_est.pos)
    np.testing.assert_array_equal(st.motors, truth_est.motors)
    assert not np.array_equal(base.estimate.motors, st.motors)  # the env moved on
    for other in (pickle.loads(pickle.dumps(obs)), copy.deepcopy(obs),
                  dataclasses.replace(obs, motors=st.motors)):
        assert set(vars(other)) == {"state", "ref", "motors"}
        np.testing.assert_array_equal(other.state.vel, st.vel)
        np.testing.assert_array_equal(other.ref.pos, obs.ref.pos)
