"""The compiled per-tick path of the MuJoCo plant (quadsmc_gym/kernels/mujoco.py) against its numpy
reference (QUADSMC_KERNELS=numpy), and batch independence with the kernels on.

Tolerances: the kernels repeat the reference's IEEE operations in its order, and the motor lag
factor is numpy's own number, so loads, motor factors, positions, velocities, rates and the
payload agree bit for bit in practice; only the Euler angles come from libm's atan2/asin instead
of numpy's SIMD versions (and the ground-effect factor's cos), a last-bit difference. One call
from the same state is therefore held to 1e-12 (a few hundred ulps of O(1) numbers); a 1 s
closed-loop flight, where a last-bit difference in the ground-effect factor could feed back
through the contacts and the string, to 1e-9 m / rad.
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from quadsmc_gym.kernels import KERNELS_ENV
from quadsmc_gym.kernels import mujoco as km
from quadsmc_gym.plant import motors as motors_module
from quadsmc_gym.plant.base import (
    State,
    check_reset_arrays,
    state_from_arrays,
)
from quadsmc_gym.plant.mujoco_plant import MujocoPlant
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world import aero
from quadsmc_gym.world.scenarios import fan_wind
from quadsmc_gym.world.wind import Constant

H = S500.hover_throttle
FIELDS = ("pos", "vel", "euler", "rates", "motors", "payload_pos", "payload_vel")
CASES = [(None, "tendon"), ("cm", "tendon"), ("offset", "rod")]


def _plant(monkeypatch, path: str, n: int, payload, string, ge=True, wind=True) -> MujocoPlant:
    monkeypatch.setenv(KERNELS_ENV, path)
    p = MujocoPlant(n=n, payload=payload, string=string, ground_effect=ge,
                    wind=fan_wind() if wind else None)
    assert p._kernels == (path == "numba")
    return p


def _start(p: MujocoPlant, n: int) -> State:
    rng = np.random.default_rng(n)
    s = p.reset(seed=list(range(n)), pos=np.column_stack([rng.uniform(-0.2, 0.2, (n, 2)),
                                                           rng.uniform(-1.2, -0.4, n)]),
                euler=rng.uniform(-0.2, 0.2, (n, 3)), motors=np.full((n, 4), H),
                vel=rng.uniform(-0.3, 0.3, (n, 3)), rates=rng.uniform(-1.0, 1.0, (n, 3)))
    p.set_external_wrench(rng.uniform(-0.2, 0.2, (n, 3)), rng.uniform(-0.01, 0.01, (n, 3)))
    return s


def _assert_close(a: State, b: State, atol: float) -> None:
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        if x is None:
            assert y is None, f
            continue
        assert x.shape == y.shape and x.dtype == y.dtype == np.float64, f
        np.testing.assert_allclose(x, y, rtol=0, atol=atol, err_msg=f)
    assert a.t == b.t


def _pd(s: State) -> np.ndarray:
    """A crude hover controller (the closed-loop-like command sequence)."""
    e, w = s.euler, s.rates
    tau = np.empty((s.n, 4))
    tau[:, 0] = H + 0.1 * (s.pos[:, 2] + 0.8) + 0.05 * s.vel[:, 2]
    tau[:, 1] = -0.08 * e[:, 0] - 0.012 * w[:, 0]
    tau[:, 2] = -0.08 * e[:, 1] - 0.012 * w[:, 1]
    tau[:, 3] = -0.05 * e[:, 2] - 0.01 * w[:, 2]
    return np.clip(tau @ S500.unmix_matrix.T, 0.0, 1.0)


def test_constants_match_the_reference(monkeypatch):
    monkeypatch.setenv(KERNELS_ENV, "numba")
    assert motors_module._EDGE_EPS == 1e-9  # cfg[C_EDGE_EPS] of the plant
    sig = inspect.signature(aero.ground_effect_factor).parameters
    p = MujocoPlant()
    assert p._cfg[km.C_GE_RADIUS] == sig["rotor_radius"].default
    assert p._cfg[km.C_GE_INV_MAX] == 1.0 / sig["max_factor"].default
    assert p._cfg[km.C_DRAG_COEF] == -0.5 * aero.AIR_DENSITY


@pytest.mark.parametrize(("payload", "string"), CASES)
def test_one_tick_from_random_states_matches_numpy(monkeypatch, payload, string):
    n = 5
    ref, fast = (_plant(monkeypatch, k, n, payload, string) for k in ("numpy", "numba"))
    s0r, s0f = _start(ref, n), _start(fast, n)
    _assert_close(s0r, s0f, 1e-12)
    rng = np.random.default_rng(3)
    for _ in range(3):  # three calls: the PWM latch switches inside a tick at some of them
        cmd = rng.uniform(0.0, 1.0, (n, 4))
        _assert_close(ref.step(cmd), fast.step(cmd), 1e-12)
        np.testing.assert_array_equal(ref.motors.u, fast.motors.u)  # the motor model: exact
        np.testing.assert_array_equal(ref.last_wind, fast.last_wind)
        for name in ("_qfrc", "_xfrc", "_ctrl"):  # the loads of the last substep
            np.testing.assert_allclose(getattr(ref, name), getattr(fast, name), rtol=1e-12,
                                       atol=1e-15, err_msg=name)


@pytest.mark.parametrize(("payload", "string"), CASES)
@pytest.mark.parametrize("ge", [False, True])
def test_closed_loop_flight_matches_numpy(monkeypatch, payload, string, ge):
    n = 2
    ref, fast = (_plant(monkeypatch, k, n, payload, string, ge=ge) for k in ("numpy", "numba"))
    sr, sf = _start(ref, n), _start(fast, n)
    for k in range(250):
        sr, sf = ref.step(_pd(sr)), fast.step(_pd(sr))  # same command: isolates the plant
        if k == 120:  # a partial reset mid-flight
            for p in (ref, fast):
                p.reset(seed=[7], pos=[0.0, 0.1, -0.9], motors=np.full(4, H), ids=[1])
            sr, sf = ref.state, fast.state
    _assert_close(sr, sf, 1e-9)
    np.testing.assert_array_equal(ref.motors.u, fast.motors.u)
    assert np.isfinite(sf.pos).all() and (sf.pos[:, 2] < -0.2).all()  # still flying


@pytest.mark.parametrize(("payload", "string"), CASES)
def test_batch_equals_each_vehicle_alone_bit_for_bit(monkeypatch, payload, string):
    monkeypatch.setenv(KERNELS_ENV, "numba")
    n = 3
    kw = dict(payload=payload, string=string, ground_effect=True)
    batch = MujocoPlant(n=n, wind=fan_wind(), **kw)
    solo = [MujocoPlant(n=1, wind=fan_wind(), **kw) for _ in range(n)]
    pos = np.array([[0.0, 0.0, -1.0], [0.2, -0.1, -0.8], [-0.1, 0.2, -0.3]])
    sb = batch.reset(seed=[1, 2, 3], pos=pos, motors=np.full((n, 4), H))
    ss = [p.reset(seed=i + 1, pos=pos[i], motors=np.full(4, H)) for i, p in enumerate(solo)]
    rng = np.random.default_rng(5)
    for _ in range(60):
        cmd = np.clip(_pd(sb) + 0.02 * rng.standard_normal((n, 4)), 0.0, 1.0)
        sb = batch.step(cmd)
        ss = [p.step(cmd[i:i + 1]) for i, p in enumerate(solo)]
        for i in range(n):
            for f in FIELDS:
                a = getattr(sb, f)
                if a is not None:
                    np.testing.assert_array_equal(a[i], getattr(ss[i], f)[0], err_msg=f)


def test_states_are_fresh_arrays_every_tick():
    p = MujocoPlant(payload="cm")
    s0 = p.reset(pos=[0.0, 0.0, -1.0], motors=np.full(4, H))
    keep = {f: getattr(s0, f).copy() for f in FIELDS}
    s1 = p.step(np.full((1, 4), 0.6))
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(s0, f), keep[f])  # the old State is untouched
        assert not np.shares_memory(getattr(s0, f), getattr(s1, f))
    for f in ("pos", "vel", "euler", "rates", "motors"):
        assert getattr(s1, f).flags.c_contiguous
    assert s1 == State(**{k: getattr(s1, k) for k in ("t", *FIELDS)})


@pytest.mark.parametrize("path", ["numpy", "numba"])
def test_errors_are_the_references(monkeypatch, path):
    monkeypatch.setenv(KERNELS_ENV, path)
    p = MujocoPlant(n=2, wind=Constant((1.0, 0.0, 0.0)))
    p.reset(pos=np.tile([0.0, 0.0, -1.0], (2, 1)))
    with pytest.raises(ValueError, match=r"motor command \[1, 2\] = .*nan.* is not finite"):
        p.step(np.array([[0.5] * 4, [0.5, 0.5, np.nan, 0.5]]))
    with pytest.raises(ValueError, match=r"outside \[0, 1\]"):
        p.step(np.full((2, 4), 1.2))
    with pytest.raises(ValueError, match=r"shape \(2, 4\)"):
        p.step(np.full(4, 0.5))
    s = p.step([[1.04] * 4, [-0.01] * 4])  # clipped, a list is fine
    np.testing.assert_array_equal(p.motors._prev_cmd, [[1.0] * 4, [0.0] * 4])
    assert s.t == p.dt

    class Bad(Constant):
        def velocity(self, t, pos):
            v = super().velocity(t, pos)
            v[1, 2] = np.inf
            return v

    q = MujocoPlant(n=2, wind=Constant((1.0, 0.0, 0.0)))
    q.reset(pos=np.tile([0.0, 0.0, -1.0], (2, 1)))
    q.wind = Bad((1.0, 0.0, 0.0))  # a field that breaks after the reset
    before = q.state
    with pytest.raises(ValueError, match=r"non-finite values; need finite \(2, 3\)"):
        q.step(np.full((2, 4), H))
    assert q.state is before and q.t == 0.0


def test_state_from_arrays_is_a_state():
    a = [np.full((2, 3), float(k)) for k in range(4)]
    m = np.zeros((2, 4))
    s = state_from_arrays(0.5, *a, m)
    assert s == State(0.5, *a, m) and s.payload_pos is None and s.n == 2
    with pytest.raises(AttributeError):
        s.t = 1.0  # still frozen


def test_check_reset_arrays_defaults_and_errors():
    h = np.array([0.12, 0.12])
    p, e, v, w, u = check_reset_arrays(h, None, None, None, None, None)
    np.testing.assert_array_equal(p, [[0, 0, -0.12]] * 2)
    assert e.shape == v.shape == w.shape == (2, 3) and u.shape == (2, 4) and not u.any()
    with pytest.raises(ValueError, match="below the landed height"):
        check_reset_arrays(h, [0.0, 0.0, -0.05], None, None, None, None)
    with pytest.raises(ValueError, match="below the floor height"):
        check_reset_arrays(h, [0.0, 0.0, -0.05], None, None, None, None,
                           floor_name="floor height")
    check_reset_arrays(h, [0.0, 0.0, -0.05], None, None, None, None, floor=False)
    seen = []
    check_reset_arrays(h, [0.0, 0.0, -1.0], None, None, None, None, check_pos=seen.append)
    assert seen[0].shape == (2, 3)
    with pytest.raises(ValueError, match="euler"):
        check_reset_arrays(h, None, [np.nan, 0.0, 0.0], None, None, None)
    with pytest.raises(ValueError, match="outside the chamber"):
        MujocoPlant().reset(pos=[5.0, 0.0, -1.0], euler=[np.nan] * 3)  # position first


# ====================================================================== env bookkeeping
from quadsmc_gym.envs.flight import (  # noqa: E402
    REASONS,
    FlightBook,
    ReferenceTable,
    crash_reasons,
    flight_setup,
    reward_terms,
)
from quadsmc_gym.trajectories import TRAJECTORY_NAMES, make_trajectory  # noqa: E402


def _random_truth(rng: np.random.Generator, n: int) -> State:
    """Truth states spread over every termination case: inside, near walls / ceiling / floor,
    tilted, non-finite rows."""
    pos = np.column_stack([rng.uniform(-1.2, 1.2, n), rng.uniform(-1.2, 1.2, n),
                           rng.uniform(-2.4, 0.0, n)])
    euler = rng.uniform(-1.5, 1.5, (n, 3)) * rng.integers(0, 2, (n, 1))
    vel, rates = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    motors = rng.uniform(0.0, 1.0, (n, 4))
    for arr, bad in ((pos, np.nan), (vel, np.inf), (euler, -np.inf), (motors, np.nan)):
        arr[rng.integers(0, n, 3), rng.integers(0, arr.shape[1], 3)] = bad
    return State(0.0, pos, vel, euler, rates, motors)


def _book(monkeypatch, path: str) -> FlightBook:
    monkeypatch.setenv(KERNELS_ENV, path)
    book = FlightBook(flight_setup(task="figure8", tilt_limit_deg=50.0))
    assert book.kernels == (path == "numba")
    return book


def test_flight_outcome_and_observation_match_numpy(monkeypatch):
    ref_book, fast = _book(monkeypatch, "numpy"), _book(monkeypatch, "numba")
    rng = np.random.default_rng(11)
    table = ReferenceTable(ref_book.setup.trajectory, 250.0, ref_book.setup.max_steps)
    n = 400
    truth = _random_truth(rng, n)
    rows = table.rows(rng.integers(0, ref_book.setup.max_steps, n))
    cmd = rng.uniform(-0.1, 1.1, (n, 4))
    cmd[5] = np.nan
    cmd[6, 1] = np.inf
    with np.errstate(over="ignore"):  # the inf command's effort
        a = ref_book.outcome(truth, rows, cmd)
    b = fast.outcome(truth, rows, cmd)
    # codes, position, effort and crash terms: the same IEEE operations (exact); attitude has
    # a wrapped angle: also exact (Python-style float modulo on both sides)
    np.testing.assert_array_equal(a, b)
    assert {REASONS[int(c)] for c in b[0]} == {"", "floor", "wall", "tilt", "nan"}
    est = _random_truth(rng, n)
    est.pos[0] = [9.0, -9.0, np.inf]
    for x, y in zip(ref_book.observation(est.pos, est.vel, est.euler, est.rates, est.motors,
                                         rows),
                    fast.observation(est.pos, est.vel, est.euler, est.rates, est.motors, rows),
                    strict=True):
        np.testing.assert_array_equal(x, y)
        assert y.flags.c_contiguous and np.isfinite(y).all()


def test_outcome_is_crash_reasons_and_reward_terms():
    """The codes and terms are the documented functions' (numpy path, by construction)."""
    book = FlightBook(flight_setup(task="hover"))
    rng = np.random.default_rng(2)
    truth = _random_truth(rng, 50)
    table = ReferenceTable(book.setup.trajectory, 250.0, book.setup.max_steps)
    rows = table.rows(np.full(50, 3000))
    from quadsmc_gym.envs.flight import reference_from_rows

    ref = reference_from_rows(12.0, rows)
    cmd = rng.uniform(0.0, 1.0, (50, 4))
    out = book.outcome(truth, rows, cmd)
    s = book.setup
    reasons = crash_reasons(truth, ref, s.vehicle, s.tilt_limit, s.wall_margin)
    assert [REASONS[int(c)] for c in out[0]] == reasons.tolist()
    terms = reward_terms(truth, ref, cmd, reasons != "", s.reward_weights, s.vehicle)
    for j, k in enumerate(("position", "attitude", "effort", "crash")):
        np.testing.assert_array_equal(out[1 + j], terms[k])


@pytest.mark.parametrize("task", TRAJECTORY_NAMES)
def test_reference_table_is_the_trajectory_bit_for_bit(task):
    kw = {"axis": "yaw"} if task == "step" else {}
    traj = make_trajectory(task, **kw)
    hz = 250.0
    max_steps = int(np.ceil(traj.duration * hz - 1e-9))
    full = ReferenceTable(traj, hz, max_steps)
    blocked = ReferenceTable(traj, hz, max_steps, block=256)
    ticks = np.r_[np.arange(0, max_steps + 40, 7), 255, 256, 257, max_steps, max_steps + 1,
                  max_steps + 2, 3 * max_steps]
    got = full.rows(ticks)
    for j, k in enumerate(ticks.tolist()):
        r = traj(k / hz)
        want = np.concatenate([r.pos[0], r.vel[0], r.acc[0], r.yaw, r.yaw_rate, r.yaw_acc])
        np.testing.assert_array_equal(got[j], want, err_msg=f"tick {k}")
        np.testing.assert_array_equal(blocked.row(k)[0], want, err_msg=f"tick {k} (blocked)")
    np.testing.assert_array_equal(blocked.rows(ticks), got)
    long = ReferenceTable(traj, hz, ReferenceTable.FULL_MAX_TICKS)  # too long: evaluated
    np.testing.assert_array_equal(long.rows(ticks), got)
    assert long._rows.shape[0] < ReferenceTable.FULL_MAX_TICKS


@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_single_env_closed_loop_matches_numpy(monkeypatch, controller):
    """The whole env (plant, sensors, controller, bookkeeping) on both paths: the rewards,
    observations and infos of a 2 s wind_weight flight agree (1e-9: the Euler angles' last
    bit, fed through the sensors and the controller)."""
    import gymnasium as gym

    import quadsmc_gym  # noqa: F401
    from quadsmc_gym.control import PIDController, SMCController

    logs = []
    for path in ("numpy", "numba"):
        monkeypatch.setenv(KERNELS_ENV, path)
        env = gym.make("quadsmc_gym/S500Hover-v0", scenario="wind_weight", backend="mujoco")
        ctrl = SMCController() if controller == "smc" else PIDController()
        obs, info = env.reset(seed=3)
        ctrl.reset(1)
        log = [(obs, 0.0, info)]
        for _ in range(500):
            a = ctrl.act(env.unwrapped.controller_observation)
            obs, r, te, tr, info = env.step(a.reshape(4))
            log.append((obs, r, info))
            assert not (te or tr)
        logs.append(log)
    for (o1, r1, i1), (o2, r2, i2) in zip(*logs, strict=True):
        assert r1 == pytest.approx(r2, abs=1e-9)
        for k in o1:
            np.testing.assert_allclose(o1[k], o2[k], rtol=0, atol=1e-9)
        for k in ("truth", "reference"):
            for q in i1[k]:
                np.testing.assert_allclose(i1[k][q], i2[k][q], rtol=0, atol=1e-9)
        for k in ("motors_commanded", "motors_applied", "wind", "payload_pos", "payload_vel"):
            np.testing.assert_allclose(i1[k], i2[k], rtol=0, atol=1e-9)
        assert i1["termination"] == i2["termination"] and i1["t"] == i2["t"]
        assert set(i1["reward_terms"]) == set(i2["reward_terms"])
    # it took off (reference altitude 0.27 m at 2 s; landed CM at 0.12 m)
    assert logs[1][-1][2]["truth"]["pos"][2] < -0.25
