"""Faults, round two (issue 27), the input classes: a diverging simulation is "unstable" in
every driver (3), impossible inputs refused (3), actions and arguments no longer accepted
silently (9), errors that name the argument (10), and float32 action spaces (Gymnasium's
conventions). One test per class; each fails on the code before the fix."""

from __future__ import annotations

import copy
import os
import subprocess
import sys
import textwrap
import warnings

import gymnasium as gym
import numpy as np
import pytest

import quadsmc_gym
from quadsmc_gym.control import PIDController, SMCController
from quadsmc_gym.control.gains import SMCGains
from quadsmc_gym.envs.flight import S500FlightEnv
from quadsmc_gym.task import REASONS, FlightTask, RewardWeights
from quadsmc_gym.trajectories import make_trajectory
from quadsmc_gym.tune.batchflight import fly_batch
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.chamber import CHAMBER
from quadsmc_gym.world.fan import FanJet
from quadsmc_gym.world.payload import Payload, payload_from_name
from quadsmc_gym.world.scenarios import Scenario, custom_scenario
from quadsmc_gym.world.wind import WindField

ID = "quadsmc_gym/S500Hover-v1"
AIRBORNE = {"trajectory_kwargs": {"takeoff": False}}
PUSH_N = 1e7
"""A push no vehicle survives: 1e7 N on 1.3 kg moves the CM about 60 m in one 4 ms tick (finite
numbers, far outside the chamber): the integration of an impossible force, not a flight."""
CRASH = RewardWeights().crash


class _Blast(WindField):
    """A user's wind field without a kernel: 1e5 m/s along +x from t = 0.1 s (its drag, about
    7e7 N, throws the vehicle out of the room within a tick)."""

    def velocity(self, t, pos):  # type: ignore[no-untyped-def]
        p = np.asarray(pos, dtype=float)
        out = np.zeros_like(p)
        out[:, 0] = np.where(np.broadcast_to(np.asarray(t, dtype=float), (p.shape[0],)) >= 0.1,
                             1e5, 0.0)
        return out


def _state(pos):  # type: ignore[no-untyped-def]
    from quadsmc_gym.contracts import state_from_arrays

    p = np.atleast_2d(np.asarray(pos, dtype=float))
    z = np.zeros_like(p)
    return state_from_arrays(0.0, p, z, z, z, np.full((p.shape[0], 4), 0.3))


# ---------------------------------------------------------------------- class 3 (a): refused
def test_physically_impossible_payloads_and_fans_are_refused():
    # the reproducers
    with pytest.raises(ValueError, match=r"Payload.attach_frd = \[5.0, 5.0, 5.0\] m is not on "
                                         r"the airframe; allowed: .*within 0.25 m"):
        custom_scenario("nominal", payload=Payload(attach_frd=(5, 5, 5)))
    with pytest.raises(ValueError, match=r"fan_speed \(m/s\) = 1000000.0; allowed: .* <= 40"):
        custom_scenario("nominal", fan_speed=1e6)
    from quadsmc_gym.world.fan import MAX_FAN_SPEED_MPS
    from quadsmc_gym.world.payload import max_payload_mass

    # the frame's bound is the vehicle's geometry (vehicle.py): the paper's payloads hang from
    # its edge (the offset one from the leg under motor 4, at the arm's radius), a point 1 cm
    # beyond the arm or below the feet does not
    r, top, bottom = S500.frame_extent
    assert (r, top, bottom) == (S500.l, S500.rotor_z, S500.cm_height_landed)
    for name in ("cm", "offset"):
        assert S500.frame_contains(payload_from_name(name).attach)
    for bad in ((r + 0.01, 0.0, 0.0), (0.0, 0.0, bottom + 0.01), (0.0, 0.0, top - 0.01)):
        with pytest.raises(ValueError, match="not on the airframe"):
            Payload(attach_frd=bad)
    # a bigger vehicle's frame admits its own offset payload (the bound follows the vehicle)
    big = S500.replace(l=0.3, cm_height_landed=0.15)
    assert payload_from_name("offset", big).attach_frd[1] == pytest.approx(0.3 / np.sqrt(2))
    # mass: at most what the S500 holds up at full thrust; string: longer than the ball's
    # radius, no longer than the room is high; drag: Cd <= 2 over the ball's cross-section
    assert max_payload_mass() == pytest.approx(4 * S500.Tmax / S500.g - S500.m)
    for kw, field in (({"mass": 2.7}, "mass"), ({"mass": 0.0}, "mass"),
                      ({"length": CHAMBER.height + 0.1}, "length"), ({"length": 0.01}, "length"),
                      ({"drag_area": 0.01}, "drag_area"), ({"radius": -1.0}, "radius")):
        with pytest.raises(ValueError, match=rf"Payload.{field} .*; allowed"):
            Payload(**kw)
    Payload(mass=2.6, length=2.3)  # heavy and long, but possible
    # fans: 40 m/s at the aim point and at the nozzle (a far target needs a faster nozzle)
    FanJet(speed_at_target=MAX_FAN_SPEED_MPS)
    with pytest.raises(ValueError, match=r"FanJet.speed_at_target .* <= 40"):
        FanJet(speed_at_target=41.0)
    with pytest.raises(ValueError, match=r"exit speed of .* at most MAX_FAN_SPEED_MPS"):
        FanJet(target=(-1.0, -0.345, -1.0), speed_at_target=39.0)
    with pytest.raises(ValueError, match=r"FanJet.diameter"):
        FanJet(diameter=3.0)  # wider than the room


# ---------------------------------------------------------------------- class 3 (b): unstable
def test_a_diverging_simulation_is_unstable_on_both_plants_in_every_driver():
    push = np.array([[PUSH_N, 0.0, 0.0]])
    for backend in ("analytic", "mujoco"):
        # the single env: terminated "unstable" (not "tilt" / "wall") with the warning
        env = gym.make(ID, backend=backend, **AIRBORNE)
        env.reset(seed=0)
        env.unwrapped.plant.set_external_wrench(force_ned=push)
        _, r, term, _, info = env.step(np.full(4, 0.3))
        assert abs(info["truth"]["pos"][0]) > 10.0 or not np.isfinite(info["truth"]["pos"]).all()
        assert term and info["termination"] == "unstable", backend
        assert "diverged" in info["warning"]
        assert np.isfinite(r) and -CRASH - 1.0 < r <= -CRASH
        # the vector env: only the pushed sub-env, then its autoreset is finite
        ve = gym.make_vec(ID, num_envs=2, backend=backend,
                          vectorization_mode="vector_entry_point", **AIRBORNE)
        ve.reset(seed=0)
        ve.unwrapped.plants[0].set_external_wrench(force_ned=np.vstack([np.zeros(3), push]))
        _, r, term, _, info = ve.step(np.full((2, 4), 0.3))
        assert info["termination"].tolist() == ["", "unstable"], backend
        assert info["_warning"].tolist() == [False, True] and np.isfinite(r).all()
        ve.unwrapped.plants[0].set_external_wrench(force_ned=np.zeros((2, 3)))
        obs, _, term, _, _ = ve.step(np.full((2, 4), 0.3))
        assert not term.any() and np.isfinite(obs["state"]).all()
        assert np.abs(obs["state"][:, 0:3] - [0.0, 0.0, -1.0]).max() < 0.1  # back at the start
        # rollout (the closed-loop driver)
        env.reset(seed=0)
        env.unwrapped.plant.set_external_wrench(force_ned=push)
        log = quadsmc_gym.rollout(env, SMCController(), seed=0, max_steps=20)
        assert log.meta["termination"] == "unstable" and np.isfinite(log.reward).all()
        # the tuning flights (a user's wind field of 1e5 m/s from 0.1 s on)
        bf = fly_batch(SMCGains(), [make_trajectory("hover", takeoff=False, hold_s=1.0)],
                       plant=backend, scenario=Scenario("blast", wind=_Blast),
                       drag="airspeed", duration=0.3)
        assert bf.crash_reasons.tolist() == [["unstable"]], backend
        assert bf.crash_time[0, 0] == pytest.approx(0.104, abs=0.0041)

    from quadsmc_gym.task import ESCAPE_SPEED_MPS

    # the crash rule: a CM outside the chamber by more than one tick's motion is lost, with the
    # reward terms of a lost vehicle (on the reference, level): finite, the size of a crash
    task = FlightTask(S500)
    tick_motion = ESCAPE_SPEED_MPS / S500.control_hz
    rows = np.zeros((3, 12))
    rows[:, 2] = -1.0
    hx = CHAMBER.half_extents[0]
    st = _state([[hx + 0.5 * tick_motion, 0, -1], [hx + 2 * tick_motion, 0, -1], [0, 0, 5.0]])
    code, terms = task.outcome(st, rows, np.full((3, 4), 0.3))
    assert [REASONS[c] for c in code] == ["wall", "unstable", "unstable"]
    assert terms[1:, 0].tolist() == [0.0, 0.0] and terms[1:, 1].tolist() == [0.0, 0.0]


# ---------------------------------------------------------------------- class 9: silent inputs
def test_actions_and_arguments_are_no_longer_accepted_silently(monkeypatch):
    env = S500FlightEnv(backend="analytic", **AIRBORNE)
    ve = gym.make_vec(ID, num_envs=2, backend="analytic",
                      vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    ve.reset(seed=0)
    good = np.full(4, 0.3)
    # one check for both envs: a wrong shape is a ValueError, non-real numbers a TypeError
    for bad in (np.full((2, 2), 0.3), np.full((4, 1), 0.3), [[0.3, 0.3], [0.3, 0.3]],
                np.full(8, 0.3)):
        with pytest.raises(ValueError, match=r"action has shape .*; allowed: \(4,\) or \(1, 4\)"):
            env.step(bad)
    for bad in (good + 0j, ["0.3"] * 4, np.ones(4, dtype=bool), [0.3, [0.3], 0.3, 0.3],
                np.array([0.3] * 4, dtype=object)):
        with pytest.raises(TypeError, match=r"(?s)action = .* is not"):
            env.step(bad)
        with pytest.raises(TypeError, match=r"(?s)actions = .* is not"):
            ve.step(np.array([bad, bad], dtype=object) if isinstance(bad, list)
                    else np.stack([np.asarray(bad)] * 2))
    with pytest.raises(ValueError, match=r"actions has shape \(4,\); allowed: \(2, 4\)"):
        ve.step(good)
    assert not env.step(good)[2] and env.step(good[None, :])[4]["termination"] == ""
    # rollout: max_steps and seed are integers
    for bad in (1.7, "5", True):
        with pytest.raises(TypeError, match=r"max_steps = .* is not an integer"):
            quadsmc_gym.rollout(env, SMCController(), max_steps=bad)
    with pytest.raises(TypeError, match="seed"):
        quadsmc_gym.rollout(env, SMCController(), seed="0", max_steps=1)
    # copy.copy would share the simulation: refused, pointing to deepcopy (which is a fresh,
    # independent env with the same arguments)
    for e in (env, ve.unwrapped):
        with pytest.raises(TypeError, match=r"copy.copy.*refused.*copy.deepcopy"):
            copy.copy(e)
    twin = copy.deepcopy(env)
    twin.reset(seed=0)
    assert twin.plant is not env.plant and twin._init_kwargs == env._init_kwargs
    # render_mode="human" without a display says so (it would show nothing)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    with pytest.warns(RuntimeWarning, match="render_mode = 'human'.*no display.*rgb_array"):
        S500FlightEnv(backend="analytic", render_mode="human")


# ---------------------------------------------------------------------- class 10: named errors
def test_errors_name_the_argument_and_what_is_allowed():
    with pytest.raises(TypeError, match=r"Payload.mass \(kg\) = 'abc' is not a number"):
        Payload(mass="abc")
    with pytest.raises(TypeError, match=r"payload_mass \(kg\) = 'x' is not a number"):
        custom_scenario("wind", payload_mass="x")
    for ctrl in (PIDController, SMCController):
        with pytest.raises(TypeError, match=r"gains = 3 is not an? (PID|SMC)Gains; allowed"):
            ctrl(gains=3)
        with pytest.raises(TypeError, match=r"gains = \[\]: empty"):
            ctrl(gains=[])
        with pytest.raises(ValueError, match="tilt_max_deg"):
            ctrl(tilt_max_deg="35")
    # reward weights: a dict of RewardWeights' fields is accepted (both envs), anything else
    # names the argument and the fields
    env = S500FlightEnv(backend="analytic", reward_weights={"crash": 7.0})
    assert env.reward_weights == RewardWeights(crash=7.0)
    ve = gym.make_vec(ID, num_envs=1, backend="analytic", vectorization_mode="vector_entry_point",
                      reward_weights={"crash": 7.0})
    assert ve.unwrapped.reward_weights.crash == 7.0
    with pytest.raises(ValueError, match=r"unknown reward_weights \['bogus'\]; allowed: .*crash"):
        S500FlightEnv(backend="analytic", reward_weights={"bogus": 1.0})
    with pytest.raises(TypeError, match="reward_weights = 3 is not a RewardWeights"):
        S500FlightEnv(backend="analytic", reward_weights=3)
    with pytest.raises(ValueError, match=r"unknown trajectory_kwargs \['bogus'\]; allowed: .*"
                                         r"hold_s.*takeoff"):
        S500FlightEnv(backend="analytic", trajectory_kwargs={"bogus": 1})
    # control_hz = 1000 flies with the default physics step (the tick), and a physics_dt the
    # user did pass is named with the tick it must divide
    fast = S500FlightEnv(backend="analytic", control_hz=1000)
    assert fast.plant.physics_dt == pytest.approx(1e-3)
    assert S500FlightEnv(backend="analytic").plant.physics_dt == 0.002  # the default as before
    with pytest.raises(ValueError, match=r"physics_dt = 0.003 s must divide the control tick "
                                         r"1 / control_hz = 0.004 s"):
        S500FlightEnv(backend="analytic", physics_dt=0.003)
    with pytest.raises(ValueError, match=r"control_hz = 1000000.0; allowed: .*<= 8000"):
        S500FlightEnv(backend="analytic", control_hz=1e6)
    with pytest.raises(ValueError, match=r"physics_dt = 1e-09; allowed: .*>= 1e-05"):
        S500FlightEnv(backend="analytic", physics_dt=1e-9)  # 4e6 substeps a tick
    with pytest.raises(ValueError, match=r"render_size\[0\] \(height\) = 100000; allowed"):
        S500FlightEnv(backend="analytic", render_size=(100000, 640))
    with pytest.raises(ValueError, match=r"num_envs = 0; allowed: an integer .*1048576"):
        gym.make_vec(ID, num_envs=0, backend="analytic", vectorization_mode="vector_entry_point")
    # a controller returning (4,) to rollout: named at the Python boundary, not a numba error

    class FlatController:
        def reset(self, n: int) -> None:
            pass

        def act(self, obs):  # type: ignore[no-untyped-def]
            return np.full(4, 0.3)

        def status(self) -> dict:
            return {}

    with pytest.raises(ValueError, match=r"FlatController.act at tick 0 returned motor commands "
                                         r"of shape \(4,\); allowed: \(1, 4\)"):
        quadsmc_gym.rollout(S500FlightEnv(backend="analytic"), FlatController(), max_steps=5)
    # mujoco imported before quadsmc_gym without a display: the render path says what to do
    code = textwrap.dedent("""
        import mujoco, gymnasium as gym, quadsmc_gym
        env = gym.make('quadsmc_gym/S500Hover-v1', backend='analytic', render_mode='rgb_array')
        env.reset(seed=0)
        try:
            env.render()
        except RuntimeError as exc:
            print('REFUSED', exc)
    """)
    clean = {k: v for k, v in os.environ.items()
             if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL", "PYOPENGL_PLATFORM")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=clean, timeout=120)
    assert "REFUSED" in out.stdout and "set MUJOCO_GL=egl" in out.stdout, out.stdout + out.stderr


# ---------------------------------------------------------------------- Gymnasium's conventions
def test_flight_action_spaces_are_float32_and_actions_fly_bit_identically():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common import env_checker as sb3_checker

    for action_type in ("motors", "pwm"):
        env = gym.make(ID, backend="analytic", action_type=action_type)
        ve = gym.make_vec(ID, num_envs=2, backend="analytic", action_type=action_type,
                          vectorization_mode="vector_entry_point")
        assert env.action_space.dtype == np.float32
        assert ve.single_action_space.dtype == np.float32
        assert ve.action_space.dtype == np.float32 and ve.action_space.shape == (2, 4)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped, skip_render_check=True)
            sb3_checker.check_env(env.unwrapped, warn=True)
        texts = [str(w.message) for w in caught]
        assert not [t for t in texts if "float32" in t or "float64" in t], texts
        # a float32 action flies as its exact float64 widening, in both envs alike
        a32 = env.action_space.sample()
        a64 = a32.astype(np.float64)
        outs = []
        for a in (a32, a64):
            env.reset(seed=3)
            outs.append(env.step(a))
        assert np.array_equal(outs[0][0]["state"], outs[1][0]["state"])
        assert outs[0][1] == outs[1][1]
        ve.reset(seed=3)
        vobs = ve.step(np.stack([a32, a32]))[0]
        assert np.array_equal(vobs["state"][0], outs[0][0]["state"])
