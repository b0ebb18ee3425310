"""The controllers' compiled ticks (quadsmc_gym/kernels/control.py) against the numpy reference.

Every check runs the same inputs through a controller built with ``QUADSMC_KERNELS=numpy`` (the
vectorised reference) and one built with the kernels on (the default).

Tolerances. Both paths evaluate the same equations in the same order; they differ only by
rounding: libm's sin/cos/tan/asin against numpy's own (each within an ulp or two), and the
order of the 3- and 4-term sums inside numpy's matmul/einsum. A tick's quantities are O(1) in
SI units (m, m/s, rad, rad/s, normalised signals) except the setpoint accelerations (wn^2 = 632
times a setpoint difference), so one tick is compared as |a - b| <= 1e-12 (1 + |a|): about 5000
ulps of an O(1) number, room for the amplification of a few ulps through the sliding-mode sums
and the filter's wn^2 (measured: below 4e-14). Boolean flags must be identical (random inputs
almost surely do not land within rounding of a threshold). A 2 s closed loop lets the
differences feed back through the plant for 500 ticks; it is compared at 1e-9 m / 1e-9 rad
(measured: at most 2e-16).

With the kernels on, a batch equals each vehicle flown alone bit for bit (every vehicle's
arithmetic is independent of N and of its row).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from quadsmc_gym.control import PIDController, PIDGains, SMCController, SMCGains

from quadsmc_gym.contracts import Observation
from quadsmc_gym.control.mixer import Mixer
from quadsmc_gym.control.observer import DisturbanceObserver
from quadsmc_gym.kernels import KERNELS_ENV
from quadsmc_gym.plant.analytic import AnalyticPlant
from quadsmc_gym.contracts import State
from quadsmc_gym.trajectories import make_trajectory
from quadsmc_gym.contracts import Reference
from quadsmc_gym.vehicle import S500

RTOL = 1e-12


@contextlib.contextmanager
def _path(value: str) -> Iterator[None]:
    old = os.environ.get(KERNELS_ENV)
    os.environ[KERNELS_ENV] = value
    try:
        yield
    finally:
        if old is None:
            del os.environ[KERNELS_ENV]
        else:
            os.environ[KERNELS_ENV] = old


def _pair(make: Callable[[], object]) -> tuple[object, object]:
    """(reference, compiled) instances of the same controller."""
    with _path("numpy"):
        ref = make()
    with _path("numba"):
        ker = make()
    assert not ref._kernel and ker._kernel
    return ref, ker


def _random_obs(n: int, rng: np.random.Generator, k: int) -> Observation:
    """A batch that visits every branch: small and large errors (tilt limit, TAU_T floor and
    ceiling, mixer scaling / thrust shift / yaw reduction, simple-mixer clamps), tilts beyond
    60 deg (cos floor), pitch near +-90 deg, yaw errors across +-pi (wrap), landed vehicles (the
    observer gate and the PID's land detector), reference rows broadcast, non-finite rows."""
    scale = rng.choice([0.01, 0.1, 1.0, 3.0], size=(n, 1))
    pos = np.tile([0.0, 0.0, -1.0], (n, 1)) + scale * rng.normal(size=(n, 3))
    vel = scale * rng.normal(size=(n, 3))
    eul = np.column_stack([0.4 * scale[:, 0] * rng.normal(size=n),
                           0.4 * scale[:, 0] * rng.normal(size=n),
                           rng.uniform(-np.pi, np.pi, n)])
    rates = scale * rng.normal(size=(n, 3))
    motors = rng.uniform(-0.1, 1.1, size=(n, 4))       # clipped to [0, 1] by the controllers
    r_pos = np.tile([0.0, 0.0, -1.0], (n, 1)) + 0.2 * rng.normal(size=(n, 3))
    r_vel = 0.3 * rng.normal(size=(n, 3))
    r_acc = 2.0 * rng.normal(size=(n, 3))
    r_yaw = rng.uniform(-np.pi, np.pi, n)
    # edge rows
    eul[0, :2] = [1.2, 0.9]                 # cos(phi) cos(theta) < COS_FLOOR
    # 0.6 deg from gimbal lock: W's 1/cos(pitch) terms amplify rounding as 1/cos^2 (1e4 here;
    # at 0.006 deg it is 1e8 and the paths differ by 1e-12 relative, as any two would)
    eul[1, 1] = np.pi / 2 - 1e-2
    eul[2, 2], r_yaw[2] = 3.1, -3.1         # yaw error across +-pi
    eul[3, 2], r_yaw[3] = -3.1, 3.1
    r_acc[4, 2] = 30.0                      # TAU_T below its floor (a dive is asked for)
    r_acc[5, 2] = -40.0                     # tau_T above 1
    pos[6] = [3.0, -2.0, -1.0]              # tilt limit
    pos[7] = [0.0, 0.0, -S500.cm_height_landed]   # on the floor
    vel[7] = 0.0
    rates[8] = [6.0, -5.0, 4.0]             # saturating torques
    pos[9, 0] = np.nan if k % 3 == 0 else 0.1       # bad observations
    motors[10, 2] = np.inf if k % 2 == 0 else 0.3
    r_vel[11, 1] = np.nan if k % 4 == 1 else 0.0
    st = State(0.01 * k, pos, vel, eul, rates, motors)
    yaw_rate = rng.normal(size=n)
    yaw_acc = rng.normal(size=n)
    if k % 5 == 4:   # a single reference row, broadcast to every vehicle
        ref = Reference(0.0, r_pos[:1], r_vel[:1], r_acc[:1], r_yaw[:1], yaw_rate[:1],
                        yaw_acc[:1])
    else:
        ref = Reference(0.0, r_pos, r_vel, r_acc, r_yaw, yaw_rate, yaw_acc)
    return Observation(st, ref)


def _sub(o: Observation, idx: np.ndarray) -> Observation:
    """The observation of some vehicles (a broadcast reference stays one row)."""
    r = o.ref
    pick = (lambda a: np.asarray(a)[idx]) if r.pos.shape[0] == o.n else (lambda a: a)
    return Observation(o.state.select(idx), Reference(r.t, *(pick(getattr(r, f)) for f in (
        "pos", "vel", "acc", "yaw", "yaw_rate", "yaw_acc"))))


def _compare_status(a: dict, b: dict, rtol: float = RTOL) -> float:
    """Same keys in the same order, same shapes and dtypes, floats within rtol (1 + |a|),
    flags equal. Returns the worst |a - b| / (1 + |a|)."""
    assert list(a) == list(b)
    worst = 0.0
    for key in a:
        x, y = a[key], b[key]
        assert x.shape == y.shape and x.dtype == y.dtype, key
        if x.dtype == bool:
            np.testing.assert_array_equal(x, y, err_msg=key)
        else:
            err = float(np.max(np.abs(x - y) / (1.0 + np.abs(x)), initial=0.0))
            assert err <= rtol, (key, err)
            worst = max(worst, err)
    return worst


def _random_smc_gains(n: int, seed: int) -> SMCGains:
    lo, hi = SMCGains.free_bounds()
    return SMCGains.from_free(np.random.default_rng(seed).uniform(lo, hi, size=(n, lo.size)))


def _random_pid_gains(n: int, seed: int) -> PIDGains:
    lo, hi = PIDGains.free_bounds()
    return PIDGains.from_free(np.random.default_rng(seed).uniform(lo, hi, size=(n, lo.size)))


SMC_CASES = [dict(mixer=m, switching=s, observer=o)
             for m in ("improved", "simple") for s in ("sat", "sgn") for o in (True, False)]


@pytest.mark.parametrize("kw", SMC_CASES, ids=lambda kw: "-".join(map(str, kw.values())))
def test_smc_tick_matches_reference_on_random_batches(kw: dict) -> None:
    n = 64
    ref, ker = _pair(lambda: SMCController(**kw))
    ref.reset(n)
    ker.reset(n)
    rng = np.random.default_rng(1)
    seen = np.zeros(6, dtype=bool)
    for k in range(12):
        o = _random_obs(n, rng, k)
        np.testing.assert_allclose(ker.act(o), ref.act(o), rtol=0, atol=RTOL)
        sa, sb = ref.status(), ker.status()
        _compare_status(sa, sb)
        seen |= [sa["tilt_limited"].any(), sa["rp_scaled"].any(), sa["thrust_shifted"].any(),
                 sa["yaw_reduced"].any(), sa["bad_obs"].any(),
                 sa["motor_clipped"].any() or kw["mixer"] == "improved"]
        np.testing.assert_allclose(sb["motors"][sb["bad_obs"]], S500.idle_factor)
    assert seen.all(), seen   # every branch was exercised


@pytest.mark.parametrize("mixer", ["improved", "simple"])
def test_pid_tick_matches_reference_on_random_batches(mixer: str) -> None:
    n = 64
    ref, ker = _pair(lambda: PIDController(mixer=mixer))
    ref.reset(n)
    ker.reset(n)
    rng = np.random.default_rng(2)
    seen = np.zeros(3, dtype=bool)
    for k in range(12):
        o = _random_obs(n, rng, k)
        np.testing.assert_allclose(ker.act(o), ref.act(o), rtol=0, atol=RTOL)
        sa, sb = ref.status(), ker.status()
        _compare_status(sa, sb)
        seen |= [sa["tilt_limited"].any(), sa["bad_obs"].any(), sa["sat_pos"].any()]
    assert seen.all(), seen


def test_per_vehicle_gains_match_reference() -> None:
    n = 32
    gs, gp = _random_smc_gains(n, 3), _random_pid_gains(n, 4)
    rng = np.random.default_rng(5)
    for make in (lambda: SMCController(gains=gs), lambda: PIDController(gains=gp)):
        ref, ker = _pair(make)
        for k in range(8):
            o = _random_obs(n, rng, k)
            np.testing.assert_allclose(ker.act(o), ref.act(o), rtol=0, atol=RTOL)
            _compare_status(ref.status(), ker.status())


def test_overflowing_inputs_behave_like_the_reference() -> None:
    """A finite but absurd observation (1e200 m/s: the SMC's drag term overflows) makes the
    SMC's mixer request non-finite: both paths refuse it with the mixer's error. The PID
    saturates instead: both paths give the same motors."""
    o = _sub(_random_obs(12, np.random.default_rng(0), 1), np.arange(2))
    st = o.state
    vel = np.zeros((2, 3))
    vel[1] = 1e200
    bad = Observation(State(0.0, st.pos, vel, 0 * st.euler, st.rates, st.motors), o.ref)
    with np.errstate(all="ignore"):
        for c in _pair(SMCController):
            c.reset(2)
            with pytest.raises(ValueError, match="non-finite"):
                c.act(bad)
        ref, ker = _pair(PIDController)
        ref.reset(2)
        ker.reset(2)
        np.testing.assert_allclose(ker.act(bad), ref.act(bad), rtol=0, atol=RTOL)
        _compare_status(ref.status(), ker.status())


@pytest.mark.parametrize("name", ["smc_dob", "smc_simple_sgn", "pid"])
def test_closed_loop_2s_matches_reference(name: str) -> None:
    """Take-off, a lateral move and a yaw turn on the analytic plant, four vehicles with
    different offsets: the two paths fly the same trajectory."""
    make = {"smc_dob": lambda: SMCController(),
            "smc_simple_sgn": lambda: SMCController(mixer="simple", switching="sgn"),
            "pid": lambda: PIDController()}[name]
    n = 4
    runs = []
    traj = make_trajectory("figure8")
    offs = np.array([[0.0, 0.0, 0.0], [0.2, -0.1, 0.0], [-0.3, 0.2, -0.1], [0.1, 0.3, -0.05]])
    for ctrl in _pair(make):
        plant = AnalyticPlant(n)
        st = plant.reset(pos=offs + np.array([0.0, 0.0, -S500.cm_height_landed]))
        ctrl.reset(n)
        log = []
        for _ in range(500):
            r = traj(st.t, n)
            r = Reference(r.t, r.pos + offs, r.vel, r.acc, r.yaw + 0.5, r.yaw_rate, r.yaw_acc)
            st = plant.step(ctrl.act(Observation(st, r)))
            log.append(np.concatenate([st.pos, st.euler, st.motors], axis=1))
        runs.append(np.array(log))
    a, b = runs
    assert np.isfinite(a).all()
    assert np.ptp(a[:, :, 2]) > 0.2     # it did take off
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-9)


def test_batch_equals_each_vehicle_alone_bit_for_bit() -> None:
    n = 12
    gs, gp = _random_smc_gains(n, 6), _random_pid_gains(n, 7)
    for cls, gains, kw in ((SMCController, gs, {}), (SMCController, gs, {"mixer": "simple"}),
                           (PIDController, gp, {})):
        batch = cls(gains=gains, **kw)
        alone = [cls(gains=gains.take([i]), **kw) for i in range(n)]
        rng = np.random.default_rng(8)
        for k in range(10):
            o = _random_obs(n, rng, k)
            m = batch.act(o)
            sb = batch.status()
            for i, c in enumerate(alone):
                mi = c.act(_sub(o, np.array([i])))
                np.testing.assert_array_equal(mi[0], m[i])
                si = c.status()
                for key in sb:
                    np.testing.assert_array_equal(si[key][0], sb[key][i], err_msg=key)


@pytest.mark.parametrize("cls", [SMCController, PIDController])
def test_status_arrays_are_not_overwritten_by_later_ticks(cls: type) -> None:
    c = cls()
    assert c._kernel
    c.reset(3)
    rng = np.random.default_rng(9)
    assert c.status() == {}
    c.act(_sub(_random_obs(12, rng, 1), np.arange(3)))
    s1 = c.status()
    copy = {k: v.copy() for k, v in s1.items()}
    m2 = c.act(_sub(_random_obs(12, rng, 4), np.arange(3)))
    for k, v in s1.items():
        np.testing.assert_array_equal(v, copy[k], err_msg=k)
    assert c.status()["motors"] is not s1["motors"]
    np.testing.assert_array_equal(c.status()["motors"], m2)


@pytest.mark.parametrize("kind", ["improved", "simple"])
def test_mixer_object_matches_the_mixer_functions(kind: str) -> None:
    rng = np.random.default_rng(10)
    tau = rng.uniform([-0.3, -1.5, -1.5, -1.5], [1.3, 1.5, 1.5, 1.5], size=(400, 4))
    tau[::7, 1:3] *= 0.02   # feasible requests, reproduced exactly
    for idle in (True, False):
        ref, ker = (Mixer(kind, idle=idle) for _ in range(2))
        ref._c = None                          # the reference functions
        assert ker._c is not None
        ra, rb = ref(tau), ker(tau)
        for f in ("motors", "tau"):
            np.testing.assert_allclose(getattr(rb, f), getattr(ra, f), rtol=0, atol=1e-15)
        for f in ("sat_pos", "sat_neg", "rp_scaled", "thrust_shifted", "yaw_reduced",
                  "motor_clipped"):
            np.testing.assert_array_equal(getattr(rb, f), getattr(ra, f), err_msg=f)
            assert getattr(rb, f).dtype == bool
        if kind == "improved":
            assert ra.rp_scaled.any() and ra.thrust_shifted.any() and ra.yaw_reduced.any()
        else:
            assert ra.motor_clipped.any()


def test_observer_kernel_matches_reference() -> None:
    n = 20
    rng = np.random.default_rng(11)
    kf = rng.uniform(1.0, 20.0, size=(n, 3))
    kt = rng.uniform(1.0, 20.0, size=(n, 3))
    with _path("numpy"):
        ref = DisturbanceObserver(kf, kt, 0.004)
    ker = DisturbanceObserver(kf, kt, 0.004)
    assert not ref._kernel and ker._kernel
    for k in range(30):
        args = (rng.normal(size=(n, 3)), 0.5 * rng.normal(size=(n, 3)), rng.normal(size=(n, 3)),
                rng.uniform(0, 1, size=(n, 4)))
        act = rng.uniform(size=n) > 0.2
        if k == 15:
            ref.reset_rows(act)
            ker.reset_rows(act)
        da, ta = ref.update(*args, active=act)
        db, tb = ker.update(*args, active=act)
        np.testing.assert_allclose(db, da, rtol=RTOL, atol=RTOL)
        np.testing.assert_allclose(tb, ta, rtol=RTOL, atol=RTOL)
        np.testing.assert_allclose(ker.force, ref.force, rtol=RTOL, atol=RTOL)
