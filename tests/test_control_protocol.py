"""The controller protocol: shapes, bad input, determinism, the policy wrapper, the math helpers."""

from __future__ import annotations

import numpy as np
import pytest

from quadsmc_gym.contracts import Reference, State
from quadsmc_gym.control import (
    Controller,
    Observation,
    PIDController,
    PolicyController,
    SMCController,
    SMCGains,
)
from quadsmc_gym.control.smc import _euler_rate_matrix_dot, inverse_euler_rate_matrix, saturation
from quadsmc_gym.frames import euler_rate_matrix
from quadsmc_gym.vehicle import S500

CONTROLLERS = [SMCController, PIDController]


def _obs(n: int, rng: np.random.Generator | None = None, scale: float = 0.0) -> Observation:
    """Hover at 1 m (plus random perturbations of the given scale)."""
    rng = rng or np.random.default_rng(0)
    pos = np.tile([0.0, 0.0, -1.0], (n, 1)) + scale * rng.normal(size=(n, 3))
    st = State(0.0, pos, scale * rng.normal(size=(n, 3)), 0.3 * scale * rng.normal(size=(n, 3)),
               scale * rng.normal(size=(n, 3)), np.full((n, 4), S500.hover_throttle))
    ref = Reference(0.0, np.tile([0.0, 0.0, -1.0], (n, 1)), np.zeros((n, 3)), np.zeros((n, 3)),
                    np.zeros(n), np.zeros(n), np.zeros(n))
    return Observation(st, ref)


def _replace_state(o: Observation, **kw: np.ndarray) -> Observation:
    s = o.state
    fields = dict(t=s.t, pos=s.pos, vel=s.vel, euler=s.euler, rates=s.rates, motors=s.motors)
    fields.update(kw)
    return Observation(State(**fields), o.ref, o.motors)


@pytest.mark.parametrize("cls", CONTROLLERS)
def test_protocol_and_hover_output(cls: type) -> None:
    c = cls()
    assert isinstance(c, Controller)
    c.reset(3)
    m = c.act(_obs(3))
    assert m.shape == (3, 4)
    # at rest on the setpoint every controller commands the hover throttle on every motor
    np.testing.assert_allclose(m, S500.hover_throttle, atol=1e-9)
    st = c.status()
    for key in ("motors", "pwm", "tau", "tau_cmd", "bad_obs", "rp_scaled", "yaw_reduced",
                "thrust_shifted", "sat_pos", "sat_neg"):
        assert st[key].shape[0] == 3, key
    np.testing.assert_allclose(st["pwm"], 1000.0 + 1000.0 * m)


def test_smc_status_keys_and_units() -> None:
    c = SMCController()
    c.reset(2)
    c.act(_obs(2))
    st = c.status()
    assert st["s"].shape == st["e"].shape == st["e_dot"].shape == (2, 6)
    assert st["force_est"].shape == st["torque_est"].shape == (2, 3)
    assert st["att_des"].shape == (2, 3) and st["dob_gate"].shape == (2,)
    # the first tick starts the observer at zero
    np.testing.assert_allclose(st["force_est"], 0.0)


@pytest.mark.parametrize("cls", CONTROLLERS)
def test_random_extreme_states_give_finite_commands_in_range(cls: type) -> None:
    rng = np.random.default_rng(5)
    n = 500
    c = cls()
    c.reset(n)
    for k in range(5):
        o = _obs(n, rng, scale=3.0)   # errors of metres, attitudes up to about +-180 deg
        e = o.state.euler.copy()
        e[:50, 1] = np.pi / 2 - 1e-9 * k  # gimbal lock, exactly
        o = _replace_state(o, euler=e)
        m = c.act(o)
        assert np.isfinite(m).all()
        assert (m >= 0).all() and (m <= 1).all()


@pytest.mark.parametrize("cls", CONTROLLERS)
def test_nan_or_inf_gives_idle_and_a_flag_and_leaves_others_alone(cls: type) -> None:
    n = 4
    o = _obs(n, np.random.default_rng(2), scale=0.1)
    ref = cls()
    ref.reset(n)
    good = ref.act(o)
    c = cls()
    c.reset(n)
    pos = o.state.pos.copy()
    pos[1, 0] = np.nan
    rates = o.state.rates.copy()
    rates[2, 2] = np.inf
    mot = o.state.motors.copy()
    mot[3, 0] = -np.inf
    bad = _replace_state(o, pos=pos, rates=rates, motors=mot)
    m = c.act(bad)
    idle = S500.idle_factor
    np.testing.assert_allclose(m[1:], idle)
    np.testing.assert_allclose(m[0], good[0])       # the healthy vehicle is unaffected
    np.testing.assert_array_equal(c.status()["bad_obs"], [False, True, True, True])
    # the reference can be bad too
    r = o.ref
    yaw = r.yaw.copy()
    yaw[0] = np.nan
    m = c.act(Observation(o.state, Reference(r.t, r.pos, r.vel, r.acc, yaw, r.yaw_rate,
                                             r.yaw_acc)))
    np.testing.assert_allclose(m[0], idle)
    assert c.status()["bad_obs"][0]
    # a non-finite time poisons every vehicle (all idle, all flagged), no exception
    m = c.act(Observation(State(np.nan, *(getattr(o.state, k) for k in
                                          ("pos", "vel", "euler", "rates", "motors"))), o.ref))
    np.testing.assert_allclose(m, idle)
    assert c.status()["bad_obs"].all()


def test_bad_rows_do_not_corrupt_internal_state() -> None:
    """A vehicle with a NaN tick continues afterwards exactly as if the tick had not happened
    for its filters and observer (they hold)."""
    n = 2
    o = _obs(n, np.random.default_rng(9), scale=0.05)
    pos = o.state.pos.copy()
    pos[0, 2] = np.nan
    a, b, c = SMCController(), SMCController(), SMCController()
    for ctrl in (a, b, c):
        ctrl.reset(n)
    ma = [a.act(o), a.act(_replace_state(o, pos=pos)), a.act(o)][-1]  # vehicle 0 bad once
    mb = [b.act(o), b.act(o)][-1]                                    # two good ticks
    mc = [c.act(o), c.act(o), c.act(o)][-1]                          # three good ticks
    np.testing.assert_allclose(ma[0], mb[0], atol=1e-12)   # the bad tick held vehicle 0
    np.testing.assert_allclose(ma[1], mc[1], atol=1e-12)   # vehicle 1 ticked on


@pytest.mark.parametrize("cls", CONTROLLERS)
def test_wrong_shapes_raise(cls: type) -> None:
    c = cls()
    c.reset(2)
    o = _obs(2)
    with pytest.raises(ValueError, match="vel"):
        c.act(_replace_state(o, vel=np.zeros((2, 2))))
    with pytest.raises(ValueError, match="motors"):
        c.act(_replace_state(o, motors=np.zeros((2, 3))))
    with pytest.raises(ValueError, match="reset for 2"):
        c.act(_obs(3))
    r = o.ref
    with pytest.raises(ValueError, match=r"ref\.yaw"):
        c.act(Observation(o.state, Reference(r.t, r.pos, r.vel, r.acc, np.zeros(3), r.yaw_rate,
                                             r.yaw_acc)))
    with pytest.raises(ValueError, match="Observation"):
        c.act(o.state)  # type: ignore[arg-type]
    # a single reference (n = 1) is broadcast to every vehicle
    r1 = _obs(1).ref
    m = c.act(Observation(o.state, r1))
    assert m.shape == (2, 4)


def test_constructor_arguments_are_checked() -> None:
    with pytest.raises(ValueError, match="switching"):
        SMCController(switching="tanh")
    with pytest.raises(ValueError, match="mixer"):
        SMCController(mixer="x")
    with pytest.raises(ValueError, match="mixer"):
        PIDController(mixer="x")
    with pytest.raises(ValueError, match="tilt"):
        SMCController(tilt_max_deg=90)
    with pytest.raises(ValueError, match="gains"):
        SMCController(gains=[1, 2])
    with pytest.raises(ValueError, match="cannot drive"):
        SMCController(gains=[SMCGains(), SMCGains()]).reset(3)


@pytest.mark.parametrize("cls", CONTROLLERS)
def test_reset_makes_runs_repeatable(cls: type) -> None:
    rng = np.random.default_rng(4)
    obs = [_obs(3, rng, scale=0.2) for _ in range(20)]
    c = cls()
    c.reset(3)
    first = [c.act(o) for o in obs]
    c.reset(3)
    second = [c.act(o) for o in obs]
    np.testing.assert_array_equal(np.array(first), np.array(second))


def test_sat_and_sgn_switching() -> None:
    x = np.array([-3.0, -0.5, 0.0, 0.25, 2.0])
    np.testing.assert_array_equal(saturation(x, "sat"), [-1, -0.5, 0, 0.25, 1])
    np.testing.assert_array_equal(saturation(x, "sgn"), [-1, -1, 0, 1, 1])
    c = SMCController(switching="sgn")
    c.reset(1)
    m = c.act(_obs(1, np.random.default_rng(1), scale=0.1))
    assert np.isfinite(m).all()


def test_euler_rate_matrix_helpers() -> None:
    rng = np.random.default_rng(0)
    e = rng.uniform([-1, -1.2, -3], [1, 1.2, 3], size=(50, 3))
    w = euler_rate_matrix(e)
    np.testing.assert_allclose(np.einsum("nij,njk->nik", w, inverse_euler_rate_matrix(e)),
                               np.broadcast_to(np.eye(3), (50, 3, 3)), atol=1e-12)
    # d/dt W along eta(t) = e + t eta_dot, central difference (error O(h^2) ~ 1e-10)
    ed = rng.normal(size=(50, 3))
    h = 1e-5
    fd = (euler_rate_matrix(e + h * ed) - euler_rate_matrix(e - h * ed)) / (2 * h)
    np.testing.assert_allclose(_euler_rate_matrix_dot(e, ed), fd, atol=1e-6)


def test_policy_controller_wraps_callables_and_sb3_models() -> None:
    n = 3
    o = _obs(n)
    pc = PolicyController(lambda x: np.full((x.shape[0], 4), 0.4))
    assert isinstance(pc, Controller)
    pc.reset(n)
    np.testing.assert_allclose(pc.act(o), 0.4)

    class FakeSB3:
        def predict(self, x: np.ndarray, deterministic: bool = True):
            assert x.shape == (n, 16)
            return np.zeros((x.shape[0], 4)), None

    ps = PolicyController(FakeSB3(), action_scale="symmetric")
    ps.reset(n)
    np.testing.assert_allclose(ps.act(o), 0.5)     # [-1, 1] -> [0, 1]
    bad = PolicyController(lambda x: np.full((x.shape[0], 4), np.nan))
    bad.reset(n)
    np.testing.assert_allclose(bad.act(o), S500.idle_factor)
    assert bad.status()["bad_action"].all()
    wrong = PolicyController(lambda x: np.zeros((x.shape[0], 3)))
    wrong.reset(n)
    with pytest.raises(ValueError, match="shape"):
        wrong.act(o)
    with pytest.raises(ValueError, match="callable"):
        PolicyController(42)


def test_pid_quaternion_helpers() -> None:
    """The PID's compiled quaternion helpers: Euler -> quaternion equals rotmat -> quaternion of
    the same rotation; bodyz -> attitude gives an orthonormal right-handed frame with that z
    axis and, when level, the requested heading."""
    from quadsmc_gym.control.pid import attitude_from_bodyz, quat_from_euler, quat_from_rotmat
    from quadsmc_gym.frames import rotmat_from_euler

    rng = np.random.default_rng(8)
    e = rng.uniform([-3, -1.5, -3], [3, 1.5, 3], size=(200, 3))
    r = rotmat_from_euler(e)
    for i in range(200):
        q1 = np.array(quat_from_euler(*e[i]))
        q1 = -q1 if q1[0] < 0 else q1
        q2 = np.array(quat_from_rotmat(*r[i, :, 0], *r[i, :, 1], *r[i, :, 2]))
        np.testing.assert_allclose(q1, q2, atol=1e-9)
    z = rng.normal(size=(200, 3))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    yaw = rng.uniform(-3, 3, 200)
    for i in range(200):
        xb_yb = np.array(attitude_from_bodyz(*z[i], yaw[i]))
        m = np.column_stack([xb_yb[:3], xb_yb[3:], z[i]])
        np.testing.assert_allclose(m.T @ m, np.eye(3), atol=1e-9)
        assert np.linalg.det(m) == pytest.approx(1.0, abs=1e-9)
        lv = np.array(attitude_from_bodyz(0.0, 0.0, 1.0, yaw[i]))
        assert np.arctan2(lv[1], lv[0]) == pytest.approx(yaw[i], abs=1e-12)
