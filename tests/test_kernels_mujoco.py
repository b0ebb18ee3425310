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
    MOTOR_CLIP_TOLERANCE,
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


def test_constants_match_the_reference():
    assert km.MOTOR_TOL == MOTOR_CLIP_TOLERANCE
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
