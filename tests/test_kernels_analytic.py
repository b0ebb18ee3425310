"""The compiled AnalyticPlant tick (quadsmc_gym/kernels/analytic.py) against the numpy reference.

Both paths run on the same inputs: random motor commands (some slightly outside [0, 1], so
clipped), every drag and payload model, ground effect, floor on and off, PWM latch on and off,
wind that depends on time, position and a seeded random stream, per-vehicle parameters, external
wrenches and partial resets (ids) in the middle of the run. The kernel does each vehicle's
arithmetic with the same IEEE operations in the same order as the numpy code (no fused
multiply-add, fastmath off, parameter-only factors such as -expm1(-dt/tau) computed by numpy), so
the integrated state is expected to agree bit for bit; the tolerances below still only ask for
agreement to rounding, grown over the run (see each test). The State's Euler angles come from
libm's atan2/asin in the kernel and numpy's in the reference: a few ulp.
"""

from __future__ import annotations

import numpy as np
import pytest

from quadsmc_gym.kernels import KERNELS_ENV
from quadsmc_gym.plant.analytic import AnalyticPlant
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.wind import Constant, WindField

H = S500.hover_throttle
FIELDS = ("pos", "vel", "euler", "rates", "motors", "payload_pos", "payload_vel")

# Agreement of two trajectories over a few hundred ticks. One rounding (1e-16 relative) per
# operation, a few hundred operations per tick and 300 ticks of tumbling flight (error growth
# e^(lambda t) with lambda of a few 1/s over 1.2 s: x 1e2) stay below 1e-10 on states of order 1-10
# (m, m/s, rad, rad/s); 1e-9 absolute leaves a margin while catching any wrong term (those give
# > 1e-6 within a few ticks).
TRAJ_ATOL = 1e-9
# Euler angles of the same rotation matrix: atan2 / asin implementations differ by a few ulp.
EULER_ATOL = 1e-12


class _TestWind(WindField):
    """Wind that depends on time, position and one seeded random stream per vehicle (a test
    helper; supports partial resets). Each velocity call draws once per vehicle."""

    def reset(self, n: int, seed: object = None, ids: np.ndarray | None = None) -> None:
        if ids is None:
            ss = np.random.SeedSequence(seed if isinstance(seed, int) else 0)
            self.rngs = [np.random.default_rng(s) for s in ss.spawn(n)]
        else:
            rows = np.asarray(ids).tolist()
            seeds = list(seed) if isinstance(seed, (list, tuple)) else [seed or 0] * len(rows)
            for i, sd in zip(rows, seeds, strict=True):
                self.rngs[i] = np.random.default_rng([int(sd), i])

    def velocity(self, t: float | np.ndarray, pos: np.ndarray) -> np.ndarray:
        tt = np.broadcast_to(np.asarray(t, dtype=float), (pos.shape[0],))[:, None]
        noise = np.stack([r.normal(0.0, 0.4, 3) for r in self.rngs])
        return np.array([1.5, -0.7, 0.2]) + 0.8 * np.sin(3.0 * tt + 2.0 * pos) + noise


def _make(path: str, monkeypatch: pytest.MonkeyPatch, **kw: object) -> AnalyticPlant:
    """A plant on the kernel path (``"numba"``) or the numpy reference (``"numpy"``)."""
    monkeypatch.setenv(KERNELS_ENV, path)
    plant = AnalyticPlant(**kw)
    monkeypatch.delenv(KERNELS_ENV)
    assert plant._use_kernels == (path == "numba")
    return plant


def _vehicles(n: int) -> list:
    return [S500.replace(m=S500.m * (1 + 0.08 * i), Jx=S500.Jx * (1 + 0.03 * i),
                         Jz=S500.Jz * (1 - 0.04 * i), motor_tau=0.02 + 0.004 * i,
                         drag_area=S500.drag_area * (1 + 0.1 * i), K2=S500.K2 * (1 + 0.2 * i))
            for i in range(n)]


def _scenario(plant: AnalyticPlant, ticks: int, seed: int) -> list:
    """A run mixing free flight, landing, take-off, resets and wrenches; returns the States
    (the reset ones included) and the landed flags after each tick."""
    n = plant.n
    rng = np.random.default_rng(seed)
    plant.set_vehicles(_vehicles(n))
    pos = np.column_stack([rng.uniform(-1, 1, (n, 2)), rng.uniform(-1.6, -0.4, n)])
    pos[0, 2] = -S500.cm_height_landed  # one vehicle starts landed
    eul = rng.uniform(-0.4, 0.4, (n, 3))
    vel = rng.uniform(-1.0, 1.0, (n, 3))
    rates = rng.uniform(-2.0, 2.0, (n, 3))
    log = [plant.reset(seed=3, pos=pos, euler=eul, vel=vel, rates=rates,
                       motors=np.full((n, 4), H))]
    for k in range(ticks):
        # hover plus noise; a few entries up to 0.03 outside [0, 1] are clipped by the plant
        cmd = H + rng.normal(0.0, 0.06, (n, 4)) + 0.1 * np.sin(0.05 * k)
        cmd[rng.random((n, 4)) < 0.02] = 1.03
        cmd[rng.random((n, 4)) < 0.02] = -0.02
        if k == 60:
            plant.set_external_wrench(force_ned=rng.normal(0, 1.0, (n, 3)),
                                      torque_frd=rng.normal(0, 0.02, (n, 3)))
        if k == 90:  # partial reset of two rows (their clocks, latch phase and wind restart)
            log.append(plant.reset(seed=[5, 6], ids=[1, n - 1],
                                   pos=[[0.3, -0.2, -1.1], [0.0, 0.0, -S500.cm_height_landed]],
                                   euler=[[0.1, -0.2, 0.5], [0.0, 0.0, 1.0]],
                                   motors=[[H] * 4, [1.1 * H] * 4]))
        if k == 140:  # new parameters for every row, in force for the reset rows only
            plant.set_vehicles(_vehicles(n)[::-1])
            log.append(plant.reset(ids=[0], pos=[0.0, 0.5, -0.9], motors=[H] * 4))
        if k == 200:
            plant.set_external_wrench()
        s = plant.step(np.clip(cmd, -0.03, 1.03))
        log.append(s)
        log.append(plant.landed)
    return log


def _compare(a: list, b: list, atol: float = TRAJ_ATOL) -> None:
    assert len(a) == len(b)
    for k, (sa, sb) in enumerate(zip(a, b, strict=True)):
        if isinstance(sa, np.ndarray):  # landed flags: contact decisions must be identical
            np.testing.assert_array_equal(sa, sb, err_msg=f"landed, entry {k}")
            continue
        assert sa.t == sb.t
        for name in FIELDS:
            va, vb = getattr(sa, name), getattr(sb, name)
            if va is None:
                assert vb is None
                continue
            tol = EULER_ATOL if name == "euler" else atol
            np.testing.assert_allclose(vb, va, rtol=0, atol=tol, err_msg=f"{name}, entry {k}")


CONFIGS = [
    dict(),
    dict(drag="paper"),
    dict(payload="offset"),
    dict(payload="cm", ground_effect=True),
    dict(payload="offset", payload_model="pendulum"),
    dict(payload="offset", payload_model="pendulum", drag="paper", ground_effect=True),
    dict(payload="offset", ground_effect=True, physics_dt=0.004),
    dict(payload="offset", payload_model="pendulum", physics_dt=0.001),
    dict(pwm_rate_hz=0, ground_effect=True),
    dict(floor=False, payload="offset", payload_model="pendulum"),
    dict(floor=False, payload="offset", drag="paper"),
]


@pytest.mark.parametrize("kw", CONFIGS, ids=[",".join(f"{k}={v}" for k, v in c.items()) or
                                              "default" for c in CONFIGS])
def test_kernel_matches_numpy_reference_over_a_run(kw: dict,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    n = 5
    runs = []
    for path in ("numpy", "numba"):
        plant = _make(path, monkeypatch, n=n, wind=_TestWind(), **kw)
        runs.append((_scenario(plant, 260, seed=11), plant))
    (la, pa), (lb, pb) = runs
    _compare(la, lb)
    np.testing.assert_allclose(pb._X, pa._X, rtol=0, atol=TRAJ_ATOL)
    np.testing.assert_array_equal(pb.episode_t, pa.episode_t)
    np.testing.assert_allclose(pb.last_wind, pa.last_wind, rtol=0, atol=TRAJ_ATOL)
    # the run is not vacuous: vehicles flew (moved metres or fell), landed and took off
    moved = np.linalg.norm(la[-2].pos - la[0].pos, axis=1)
    assert moved.max() > 0.3


def test_kernel_matches_numpy_on_random_states_one_tick(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # One tick from random states (attitudes up to +-pi, fast rates, fast airspeed): per call
    # the two paths must agree to 1e-12 relative (a few roundings of states of order 1-10).
    rng = np.random.default_rng(2)
    n = 64
    for kw in CONFIGS[:6]:
        pos = np.column_stack([rng.uniform(-2, 2, (n, 2)), rng.uniform(-3, -0.3, n)])
        eul = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-1.5, 1.5, n),
                               rng.uniform(-3, 3, n)])
        args = dict(pos=pos, euler=eul, vel=rng.uniform(-5, 5, (n, 3)),
                    rates=rng.uniform(-8, 8, (n, 3)), motors=rng.uniform(0, 1, (n, 4)))
        cmd = rng.uniform(0, 1, (n, 4))
        out = []
        for path in ("numpy", "numba"):
            plant = _make(path, monkeypatch, n=n, wind=Constant((2.0, -1.0, 0.5)), **kw)
            plant.reset(**args)
            out.append(plant.step(cmd))
        for name in FIELDS:
            va, vb = getattr(out[0], name), getattr(out[1], name)
            if va is not None:
                np.testing.assert_allclose(vb, va, rtol=1e-12, atol=1e-14, err_msg=name)


@pytest.mark.parametrize("kw", [dict(payload="offset"),
                                dict(payload="offset", payload_model="pendulum",
                                     ground_effect=True),
                                dict(drag="paper", payload="cm")])
def test_batch_equals_each_vehicle_alone_bit_for_bit(kw: dict,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    # The kernel processes one vehicle at a time through its whole tick: vehicle i of a batch
    # (per-vehicle parameters, wind, a partial reset in the middle) is bit-identical to the same
    # vehicle alone, whatever N and its place in the batch.
    n = 6
    rng = np.random.default_rng(8)
    vehicles = _vehicles(n)
    pos = np.column_stack([rng.uniform(-1, 1, (n, 2)), rng.uniform(-1.5, -0.5, n)])
    eul = rng.uniform(-0.3, 0.3, (n, 3))
    cmds = np.clip(0.4 + rng.normal(0, 0.05, (120, n, 4)), 0, 1)
    wind = Constant((1.0, -0.5, 0.2))

    def fly(plant: AnalyticPlant, rows: slice, reset_row: int | None) -> list:
        plant.set_vehicles(vehicles[rows])
        plant.reset(pos=pos[rows], euler=eul[rows], motors=cmds[0, rows])
        log = []
        for k, c in enumerate(cmds):
            if k == 50 and reset_row is not None:  # partial reset (the batch's row 3)
                plant.reset(ids=[reset_row], pos=[0.2, 0.2, -1.0], motors=[0.45] * 4)
            log.append(plant.step(c[rows]))
        return log

    batch = fly(_make("numba", monkeypatch, n=n, wind=wind, **kw), slice(0, n), 3)
    for i in range(n):
        solo = _make("numba", monkeypatch, n=1, wind=wind, vehicle=vehicles[i], **kw)
        alone = fly(solo, slice(i, i + 1), 0 if i == 3 else None)
        for k, (sb, ss) in enumerate(zip(batch, alone, strict=True)):
            for name in FIELDS:
                vb, vs = getattr(sb, name), getattr(ss, name)
                if vb is not None:
                    np.testing.assert_array_equal(vs[0], vb[i], err_msg=f"{name} {i} tick {k}")


def test_motor_command_forms_and_errors_match(monkeypatch: pytest.MonkeyPatch) -> None:
    # The kernel path takes a valid C-contiguous float64 (N, 4) array as it is and hands every
    # other form to check_motor_command: lists, (4,) for N = 1, float32, strided views and
    # entries within the clip tolerance give the reference's result; bad ones its error.
    forms = [[0.4, 0.5, 0.45, 0.41], np.array([0.4, 0.5, 0.45, 0.41], dtype=np.float32),
             np.array([[0.4, 0.5, 0.45, 0.41]]), np.array([[1.04, -0.04, 0.5, 1.0]]),
             np.tile([0.4, 0.5, 0.45, 0.41], 2)[None, ::2], np.array([[0.0, -0.0, 1.0, 0.7]])]
    plants = [_make(p, monkeypatch, n=1) for p in ("numpy", "numba")]
    for p in plants:
        p.reset(pos=[0, 0, -1.0], motors=[H] * 4)
    for f in forms:
        sa, sb = (p.step(f) for p in plants)
        np.testing.assert_array_equal(sb.motors, sa.motors)
        np.testing.assert_array_equal(sb.pos, sa.pos)
    for bad, msg in ((np.array([[0.3, np.nan, 0.3, 0.3]]), "not finite"),
                     (np.array([[0.3, 1.2, 0.3, 0.3]]), "outside"),
                     (np.zeros((2, 4)), r"shape \(1, 4\)")):
        for p in plants:
            with pytest.raises(ValueError, match=msg):
                p.step(bad)


def test_non_finite_rotor_height_raises_on_both_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    # ground effect needs a finite rotor-hub height; the kernel reports it with the reference's
    # message (that of world.aero.ground_effect_factor)
    for path in ("numpy", "numba"):
        plant = _make(path, monkeypatch, n=2, ground_effect=True)
        plant.reset(pos=[0, 0, -1.0], motors=np.full((2, 4), H))
        plant._X[2, 1] = np.nan
        with pytest.raises(ValueError, match="rotor height contains a non-finite value"):
            plant.step(np.full((2, 4), H))


def test_state_arrays_are_fresh_contiguous_float64(monkeypatch: pytest.MonkeyPatch) -> None:
    # The kernel writes each tick's State into newly allocated arrays: a State kept from an
    # earlier tick never changes, and its arrays have the reference's shapes and dtype.
    for kw in (dict(), dict(payload="offset"), dict(payload="cm", payload_model="pendulum")):
        plant = _make("numba", monkeypatch, n=3, **kw)
        s0 = plant.reset(pos=[0, 0, -1.0], motors=np.full((3, 4), H))
        s1 = plant.step(np.full((3, 4), 0.8))
        keep = {f: getattr(s1, f).copy() for f in FIELDS if getattr(s1, f) is not None}
        s2 = plant.step(np.full((3, 4), 0.8))
        for f, v in keep.items():
            np.testing.assert_array_equal(getattr(s1, f), v)
        assert not np.array_equal(s2.vel, s1.vel)  # and the plant did move on
        for s in (s0, s1, s2):
            for f in FIELDS:
                a = getattr(s, f)
                if a is None:
                    assert f.startswith("payload") and "payload" not in kw
                    continue
                assert a.dtype == np.float64 and a.flags.c_contiguous, f
                assert a.shape == ((3, 4) if f == "motors" else (3, 3)), f
        s2.pos[0, 0] = 99.0  # editing a State must not move the plant
        assert plant.step(np.full((3, 4), 0.8)).pos[0, 0] != 99.0
