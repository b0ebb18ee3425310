"""Physics of the compiled controllers, checked against analytic answers (no second
implementation): the observer's first-order convergence with distinct k_f and k_t, the
allocation signs of eq. 3 / PX4 quad-x, the desaturating mixer's priorities on hand-computed
cases, the SMC's sliding variables and reaching laws on the double integrator, the PID's
integrator and derivative on hand-computed steps, bad rows, batch independence, determinism.
"""

from __future__ import annotations

import dataclasses
import hashlib
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from quadsmc_gym.contracts import Observation, Reference, State
from quadsmc_gym.control import PIDController, SMCController, SMCGains
from quadsmc_gym.control.filters import LowPass
from quadsmc_gym.control.mixer import Mixer, mix_improved, mix_simple
from quadsmc_gym.control.observer import DisturbanceObserver
from quadsmc_gym.control.pid import D_CUTOFF_HZ
from quadsmc_gym.vehicle import S500

H = S500.hover_throttle
DT = 1.0 / S500.control_hz
NO_DRAG = dataclasses.replace(S500, K1=0.0, K2=0.0)
K_F = np.array([2.0, 3.0, 4.0])    # distinct per axis and from K_T: a swap must show
K_T = np.array([9.0, 11.0, 13.0])

# PX4 quad-x (motor 1 front right, 2 rear left, 3 front left, 4 rear right; 1, 2 CCW) and eq. 3:
# roll ~ T2 + T3 - T1 - T4, pitch ~ T1 + T3 - T2 - T4, yaw ~ Q1 + Q2 - Q3 - Q4
PATTERN = {"thrust": np.array([1.0, 1.0, 1.0, 1.0]), "roll": np.array([-1.0, 1.0, 1.0, -1.0]),
           "pitch": np.array([1.0, -1.0, 1.0, -1.0]), "yaw": np.array([1.0, 1.0, -1.0, -1.0])}


def _obs(pos, vel, euler, rates, motors, ref_pos=None, t: float = 0.0, ref_yaw=None,
         ref_acc=None) -> Observation:
    pos = np.atleast_2d(np.asarray(pos, dtype=float))
    n = pos.shape[0]
    z3 = np.zeros((n, 3))
    st = State(t, pos, np.atleast_2d(np.asarray(vel, float)), np.atleast_2d(np.asarray(
        euler, float)), np.atleast_2d(np.asarray(rates, float)),
        np.atleast_2d(np.asarray(motors, float)))
    ref = Reference(t, z3 + (0.0 if ref_pos is None else np.asarray(ref_pos, float)), z3.copy(),
                    z3 + (0.0 if ref_acc is None else np.asarray(ref_acc, float)),
                    np.zeros(n) + (0.0 if ref_yaw is None else ref_yaw), np.zeros(n),
                    np.zeros(n))
    return Observation(st, ref)


# ----------------------------------------------------------------------------- observer
def _observer_run(step, ticks: int, vehicle=NO_DRAG):
    """Feed a vehicle whose true acceleration is the model's (hover motors, level) plus an
    injected constant d_f (world NED, m/s^2) and d_t (body FRD, rad/s^2) on one axis, as the
    exact discrete motion v_k = k dt (a_model + d). Returns the estimates after each tick."""
    a_model_z = vehicle.g - vehicle.channel_effectiveness[0] * H / vehicle.m
    d_f, d_t = step
    vel = np.zeros(3)
    rates = np.zeros(3)
    out = []
    for _ in range(ticks):
        out.append((vel.copy(), rates.copy()))
        vel = vel + DT * (np.array([0.0, 0.0, a_model_z]) + d_f)
        rates = rates + DT * d_t
    return out


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_observer_recovers_an_injected_force_and_torque_at_the_rates_k_f_and_k_t(
        axis: int) -> None:
    """A33/A36 with a constant disturbance: d_hat_n = d (1 - (1 - k dt)^(n - 1)) exactly (the
    first update starts at zero), k = k_f for the force, k_t for the torque (per axis)."""
    force = np.zeros(3)
    torque = np.zeros(3)
    force[axis] = [1.5, -2.0, 3.0][axis]                     # N, world NED
    torque[axis] = [0.05, -0.08, 0.02][axis]                 # N m, body FRD
    d_f = force / NO_DRAG.m
    d_t = torque / np.asarray(NO_DRAG.inertia)
    obs = DisturbanceObserver(K_F, K_T, DT, NO_DRAG)
    obs.reset(1)
    motors = np.full((1, 4), H)
    n_ticks = 400
    for vel, rates in _observer_run((d_f, d_t), n_ticks):
        obs.update(vel[None], np.zeros((1, 3)), rates[None], motors)
    lf = 1.0 - (1.0 - K_F * DT) ** (n_ticks - 1)
    lt = 1.0 - (1.0 - K_T * DT) ** (n_ticks - 1)
    np.testing.assert_allclose(obs.force[0], force * lf, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(obs.torque[0], torque * lt, rtol=1e-9, atol=1e-12)


def test_smc_observer_uses_k_f_for_force_and_k_t_for_torque() -> None:
    """The same through SMCController (its gains carry k_f, k_t): status force_est, torque_est
    (N, N m) follow the first-order rates of their own gains."""
    gains = SMCGains(vehicle=NO_DRAG, k_f=K_F, k_t=K_T)
    c = SMCController(gains, vehicle=NO_DRAG)
    c.reset(1)
    force = np.array([1.0, -1.5, 2.0])
    torque = np.array([0.0, -0.03, 0.0])   # one axis: no gyroscopic coupling (w x Jw = 0)
    d = (force / NO_DRAG.m, torque / np.asarray(NO_DRAG.inertia))
    n_ticks = 60
    for vel, rates in _observer_run(d, n_ticks):
        c.act(_obs([0.0, 0.0, -1.0], vel, np.zeros(3), rates, np.full(4, H),
                   ref_pos=[0.0, 0.0, -1.0]))
    st = c.status()
    lf = 1.0 - (1.0 - K_F * DT) ** (n_ticks - 1)
    lt = 1.0 - (1.0 - K_T * DT) ** (n_ticks - 1)
    np.testing.assert_allclose(st["force_est"][0], force * lf, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(st["torque_est"][0], torque * lt, rtol=1e-9, atol=1e-12)
    assert st["dob_gate"][0] == 1.0   # airborne at 1 m: full compensation


# ----------------------------------------------------------------------------- mixers
@pytest.mark.parametrize("kind", ["improved", "simple"])
@pytest.mark.parametrize("channel", ["thrust", "roll", "pitch", "yaw"])
def test_each_channel_gives_the_quad_x_motor_pattern(kind: str, channel: str) -> None:
    """+tau on one channel at hover raises the motors of its PX4 quad-x / eq. 3 pattern and
    lowers the others by the same amount; the produced signal is eq. 3 of those motors."""
    delta = 0.03
    tau = np.array([[H, 0.0, 0.0, 0.0]])
    j = ["thrust", "roll", "pitch", "yaw"].index(channel)
    tau[0, j] += delta
    r = Mixer(kind, S500)(tau)
    np.testing.assert_allclose(r.motors[0], H + delta * PATTERN[channel], atol=1e-15)
    m1, m2, m3, m4 = r.motors[0]
    produced = np.array([(m1 + m2 + m3 + m4) / 4, (m2 + m3 - m1 - m4) / 4,
                         (m1 + m3 - m2 - m4) / 4, (m1 + m2 - m3 - m4) / 4])
    np.testing.assert_allclose(r.tau[0], produced, atol=1e-15)
    np.testing.assert_allclose(r.tau[0], tau[0], atol=1e-15)
    assert not (r.sat_pos.any() or r.sat_neg.any() or r.rp_scaled[0] or r.yaw_reduced[0])


def test_the_observer_model_reads_eq_3_signs() -> None:
    """A30-A32 with the pattern of each channel: +roll -> +p_dot, +pitch -> +q_dot,
    +yaw -> +r_dot, +thrust -> upward (negative NED z) acceleration."""
    from quadsmc_gym.control.observer import model_accelerations

    gam = np.asarray(S500.channel_effectiveness)
    j = np.asarray(S500.inertia)
    z = np.zeros((1, 3))
    for k, ch in enumerate(["roll", "pitch", "yaw"]):
        mot = (H + 0.02 * PATTERN[ch])[None]
        _, al = model_accelerations(z, z, z, mot)
        want = np.zeros(3)
        want[k] = gam[1 + k] * 0.02 / j[k]
        np.testing.assert_allclose(al[0], want, rtol=1e-12, atol=1e-12)
    a_h, _ = model_accelerations(z, z, z, np.full((1, 4), H))
    a_up, _ = model_accelerations(z, z, z, np.full((1, 4), H + 0.02))
    assert a_up[0, 2] - a_h[0, 2] == pytest.approx(-gam[0] * 0.02 / S500.m, rel=1e-12)


def test_desaturating_mixer_priorities_on_hand_computed_cases() -> None:
    """Figure 6 (lower = 0), worked by hand from the module docstring's steps."""
    # 1. yaw at high thrust: roll kept, thrust kept at 0.9, yaw reduced from 0.3 to the 0.05
    #    headroom of motor 2 (0.9 + 0.05 + y <= 1)
    r = mix_improved(np.array([[0.9, 0.05, 0.0, 0.3]]), S500, 0.0)
    np.testing.assert_allclose(r.motors[0], [0.9, 1.0, 0.9, 0.8], atol=1e-12)
    np.testing.assert_allclose(r.tau[0], [0.9, 0.05, 0.0, 0.05], atol=1e-12)
    assert r.yaw_reduced[0] and not r.thrust_shifted[0] and not r.rp_scaled[0]
    assert r.sat_pos[0].tolist() == [False, False, False, True]
    # 2. roll at full thrust: thrust cut to 1 - 0.1, roll kept
    r = mix_improved(np.array([[0.98, 0.1, 0.0, 0.0]]), S500, 0.0)
    np.testing.assert_allclose(r.motors[0], [0.8, 1.0, 1.0, 0.8], atol=1e-12)
    np.testing.assert_allclose(r.tau[0], [0.9, 0.1, 0.0, 0.0], atol=1e-12)
    assert r.thrust_shifted[0] and not r.yaw_reduced[0] and r.sat_pos[0, 0]
    # 3. roll + pitch beyond the motor range: scaled together by 1 / 2.4 (spread 2.4), the yaw
    #    has no headroom left and is dropped; the thrust stays at the request
    r = mix_improved(np.array([[0.5, 0.6, 0.6, 0.5]]), S500, 0.0)
    np.testing.assert_allclose(r.motors[0], [0.5, 0.5, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(r.tau[0], [0.5, 0.25, 0.25, 0.0], atol=1e-12)
    assert r.rp_scaled[0] and r.yaw_reduced[0] and not r.thrust_shifted[0]
    # 4. simple mixer: the Figure 5 clamps, then unmix
    r = mix_simple(np.array([[0.5, 0.3, 0.0, -0.5]]), S500, 0.0)
    np.testing.assert_allclose(r.motors[0], 0.5 + 0.05 * PATTERN["roll"] - 0.2 * PATTERN["yaw"],
                               atol=1e-12)


# ----------------------------------------------------------------------------- SMC law
def test_sliding_variables_and_reaching_laws_on_the_double_integrator() -> None:
    """X and Z of Appendix A on the double integrator x_dd = -(4 Tmax tau_T / m) u1 - (K1/m)
    v|v| (and eq. 1's z): s = a e + e_dot, and the commanded acceleration makes
    s_dot = -k1' sat(s/eps) - c s (A5/A6) and s_z_dot = -(4 Tmax c phi c theta / m) k3' sat."""
    # reaching gains chosen so that the variable parts b|e| + b|e_dot| are the active ones
    g = SMCGains(k1=(0.05, 0.05), b1=2.0, b2=2.0, k3=0.01, b3=0.5, b4=0.5)
    c = SMCController(g, observer=False)
    c.reset(1)
    e = np.array([0.04, 0.0, -0.03])
    v = np.array([0.02, 0.0, 0.05])
    c.act(_obs(np.array([0.0, 0.0, -1.0]) + e, v, np.zeros(3), np.zeros(3), np.full(4, H),
               ref_pos=[0.0, 0.0, -1.0]))
    st = {k: a[0] for k, a in c.status().items()}
    a1, a2 = g.a1[0], g.a2
    np.testing.assert_allclose(st["e"][:3], e, atol=1e-15)
    np.testing.assert_allclose(st["s"][:3], [a1 * e[0] + v[0], 0.0, a2 * e[2] + v[2]],
                               rtol=1e-14)
    eps = np.asarray(g.eps)
    np.testing.assert_allclose(st["sat"][:3], np.clip(st["s"][:3] / eps[:3], -1, 1), rtol=1e-14)
    # A8 inverted at psi = 0: u1 = sin(theta_des) cos(phi_des)
    phi, theta = st["att_des_raw"]
    u1 = np.sin(theta) * np.cos(phi)
    gam0 = S500.channel_effectiveness[0]
    tau_t = st["tau_cmd"][0]
    x_dd = -(gam0 * tau_t / S500.m) * u1 - S500.K1 / S500.m * v[0] * abs(v[0])
    s_dot = a1 * v[0] + x_dd
    want = -(st["k1_eff"][0] * st["sat"][0] + g.c[0] * st["s"][0])
    assert s_dot == pytest.approx(want, rel=1e-9)
    assert want < 0 < st["s"][0]          # reaching: s and s_dot of opposite signs
    k1p = g.b1 * abs(e[0]) + g.b2 * abs(v[0])
    k3p = g.b3 * abs(e[2]) + g.b4 * abs(v[2])
    assert k1p > g.k1[0] and k3p > g.k3
    assert st["k1_eff"][0] == pytest.approx(k1p, rel=1e-14)
    assert st["k3_eff"] == pytest.approx(k3p, rel=1e-14)
    # Z, level (c phi c theta = 1): z_dd = g - (4 Tmax / m) tau_T - (K1 / m) v|v|
    z_dd = S500.g - gam0 * tau_t / S500.m - S500.K1 / S500.m * v[2] * abs(v[2])
    sz_dot = a2 * v[2] + z_dd
    want_z = -(gam0 / S500.m) * st["k3_eff"] * st["sat"][2]
    assert sz_dot == pytest.approx(want_z, rel=1e-9)
    assert want_z * st["s"][2] < 0


# ----------------------------------------------------------------------------- PID
def test_pid_velocity_integrator_and_derivative_on_hand_computed_steps() -> None:
    """At the position setpoint with a velocity error e_v, the integrator grows by
    K_i e_v dt per tick; a velocity step dv gives the derivative alpha dv / dt, then decays by
    (1 - alpha) per tick (30 Hz low-pass); acc_sp = K_p e_v + I - K_d D."""
    c = PIDController()
    c.reset(1)
    g = c.gains.broadcast(1)
    kp, ki, kd = g["xy_vel_p"][0], g["xy_vel_i"][0], g["xy_vel_d"][0]
    alpha = LowPass(D_CUTOFF_HZ, DT).alpha
    vels = [0.1, 0.1, 0.102, 0.102, 0.102]   # small: no tilt limit, no freeze
    integ, deriv = 0.0, 0.0
    prev = vels[0]
    for k, vx in enumerate(vels):
        c.act(_obs([0.0, 0.0, -1.0], [vx, 0.0, 0.0], np.zeros(3), np.zeros(3), np.full(4, H),
                   ref_pos=[0.0, 0.0, -1.0]))
        st = c.status()
        assert not st["tilt_limited"][0]
        du = (vx - prev) / DT
        deriv = du if k == 0 else deriv + alpha * (du - deriv)
        prev = vx
        ev = -vx
        assert st["acc_sp"][0, 0] == pytest.approx(kp * ev + integ - kd * deriv, rel=1e-12)
        integ += ki * ev * DT
        assert st["vel_int"][0, 0] == pytest.approx(integ, rel=1e-12)


def test_pid_rate_integrator_runs_in_the_air_and_is_held_on_the_ground() -> None:
    c = PIDController()
    g = c.gains.broadcast(1)
    ki = g["rate_i"][0]
    for height, grows in ((1.0, True), (S500.cm_height_landed, False)):
        c.reset(1)
        for k in range(3):
            c.act(_obs([0.0, 0.0, -height], np.zeros(3), np.zeros(3), [0.2, 0.0, 0.0],
                       np.full(4, H), ref_pos=[0.0, 0.0, -height]))
            ri = c.status()["rate_int"][0]
            e_w = c.status()["rate_sp"][0] - np.array([0.2, 0.0, 0.0])
            if grows:
                assert ri[0] == pytest.approx((k + 1) * ki[0] * e_w[0] * DT, rel=1e-9)
            else:
                np.testing.assert_array_equal(ri, 0.0)


# ----------------------------------------------------------------------------- protocol
def _random_obs(n: int, rng: np.random.Generator, t: float = 0.0) -> Observation:
    pos = np.array([0.0, 0.0, -1.0]) + 0.3 * rng.normal(size=(n, 3))
    return _obs(pos, 0.3 * rng.normal(size=(n, 3)), 0.2 * rng.normal(size=(n, 3)),
                0.3 * rng.normal(size=(n, 3)), rng.uniform(0.2, 0.8, (n, 4)),
                ref_pos=[0.0, 0.0, -1.0], t=t)


@pytest.mark.parametrize("cls", [SMCController, PIDController])
def test_a_bad_row_gets_idle_motors_and_its_state_is_held(cls: type) -> None:
    """A NaN tick of vehicle 0: idle motors, bad_obs, and afterwards it continues exactly as if
    the tick had not happened (observer, filter, integrators, derivatives held); vehicle 1 is
    untouched."""
    rng = np.random.default_rng(3)
    seq = [_random_obs(2, rng, 0.004 * k) for k in range(6)]
    bad = seq[3].state.pos.copy()
    bad[0, 1] = np.nan
    s = seq[3].state
    poisoned = Observation(State(s.t, bad, s.vel, s.euler, s.rates, s.motors), seq[3].ref)
    a, b = cls(), cls()
    a.reset(2)
    b.reset(2)
    out_a = [a.act(o) for o in seq[:3]]
    out_b = [b.act(o) for o in seq[:3]]
    m = a.act(poisoned)
    np.testing.assert_array_equal(m[0], S500.idle_factor)
    assert a.status()["bad_obs"].tolist() == [True, False]
    b.act(seq[3])
    # vehicle 0 of a skips tick 3; compare with c, which never saw it
    c = cls()
    c.reset(2)
    for o in seq[:3]:
        c.act(o)
    for o in seq[4:]:
        ma, mc, mb = a.act(o), c.act(o), b.act(o)
        np.testing.assert_array_equal(ma[0], mc[0])
        np.testing.assert_array_equal(ma[1], mb[1])
    assert len(out_a) == len(out_b)


@pytest.mark.parametrize("cls", [SMCController, PIDController])
def test_a_vehicle_does_not_depend_on_n_or_its_row(cls: type) -> None:
    rng = np.random.default_rng(11)
    n = 7
    seq = [_random_obs(n, rng, 0.004 * k) for k in range(5)]
    batch = cls()
    batch.reset(n)
    out = [(batch.act(o), batch.status()) for o in seq]
    for i in (0, 4, 6):
        alone = cls()
        alone.reset(1)
        for o, (m, st) in zip(seq, out, strict=True):
            s = o.state
            r = o.ref
            oi = Observation(s.select([i]), Reference(r.t, r.pos[i:i + 1], r.vel[i:i + 1],
                                                      r.acc[i:i + 1], r.yaw[i:i + 1],
                                                      r.yaw_rate[i:i + 1], r.yaw_acc[i:i + 1]))
            mi = alone.act(oi)
            assert mi.tobytes() == m[i:i + 1].tobytes()
            for k, v in alone.status().items():
                assert v.tobytes() == np.ascontiguousarray(st[k][i:i + 1]).tobytes(), k


@pytest.mark.parametrize("cls", [SMCController, PIDController])
def test_status_arrays_are_not_overwritten_by_later_ticks(cls: type) -> None:
    rng = np.random.default_rng(5)
    c = cls()
    c.reset(2)
    c.act(_random_obs(2, rng))
    first = c.status()
    kept = {k: v.copy() for k, v in first.items()}
    c.act(_random_obs(2, rng))
    for k, v in first.items():
        np.testing.assert_array_equal(v, kept[k])
        assert v.dtype == (bool if k in ("sat_pos", "sat_neg", "bad_obs", "rp_scaled",
                                         "thrust_shifted", "yaw_reduced", "motor_clipped",
                                         "tilt_limited") else np.float64), k


_DIGEST = textwrap.dedent("""
    import hashlib, numpy as np
    from quadsmc_gym.control import PIDController, SMCController
    from quadsmc_gym.contracts import Observation, Reference, State
    h = hashlib.sha256()
    for cls in (SMCController, PIDController):
        rng = np.random.default_rng(0)
        c = cls(); c.reset(3)
        for k in range(20):
            n = 3
            st = State(0.004 * k, np.array([0, 0, -1.0]) + 0.3 * rng.normal(size=(n, 3)),
                       0.3 * rng.normal(size=(n, 3)), 0.2 * rng.normal(size=(n, 3)),
                       0.3 * rng.normal(size=(n, 3)), rng.uniform(0.2, 0.8, (n, 4)))
            z = np.zeros((n, 3))
            ref = Reference(0.0, z + [0, 0, -1.0], z, z, np.zeros(n), np.zeros(n), np.zeros(n))
            h.update(c.act(Observation(st, ref)).tobytes())
            for v in c.status().values():
                h.update(np.ascontiguousarray(v).tobytes())
    print(h.hexdigest())
""")


def test_same_seed_same_numbers_in_a_fresh_process() -> None:
    ns: dict = {}
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(_DIGEST, ns)
    here = buf.getvalue().strip()
    there = subprocess.run([sys.executable, "-c", _DIGEST], capture_output=True, text=True,
                           check=True).stdout.strip()
    assert here == there and len(here) == len(hashlib.sha256().hexdigest())
