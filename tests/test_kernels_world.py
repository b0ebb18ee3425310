"""The compiled world kernels (quadsmc_gym.kernels.streams / .world) against the numpy reference.

Tolerance: none. The kernels do every float operation of the reference in the same order and
leave the transcendental functions (log, exp, tanh) to the same numpy ufuncs, so the random
streams, the sensor estimate, the fan jet and the turbulence must agree bit for bit, signs of
zeros included, per call and over long closed-loop-like sequences. A batch must equal each
vehicle alone bit for bit with the kernels on.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadsmc_gym.kernels import streams as kstreams
from quadsmc_gym.contracts import State
from quadsmc_gym.random_streams import _COS_TAB, _SIN_TAB, VehicleStreams
from quadsmc_gym.world.chamber import HOVER_POINT
from quadsmc_gym.world.fan import FanJet
from quadsmc_gym.world.sensors import IDEAL, VIO_IMU, SensorConfig, SensorModel, _new_state
from quadsmc_gym.world.turbulence import ChamberTurbulence, OrnsteinUhlenbeck
from quadsmc_gym.world.wind import check_pos


@pytest.fixture(autouse=True)
def _kernels_on(monkeypatch):
    monkeypatch.setenv("QUADSMC_KERNELS", "numba")


def _numpy_path(monkeypatch, make):
    """make() with the reference path selected."""
    monkeypatch.setenv("QUADSMC_KERNELS", "numpy")
    try:
        return make()
    finally:
        monkeypatch.setenv("QUADSMC_KERNELS", "numba")


def _same(a, b, what=""):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype, (what, a.shape, b.shape, a.dtype, b.dtype)
    np.testing.assert_array_equal(a, b, err_msg=what)
    if a.dtype.kind == "f":
        assert (np.signbit(a) == np.signbit(b)).all(), f"{what}: signs of zeros differ"


# ------------------------------------------------------------------ streams
def test_stream_tables_are_the_references():
    np.testing.assert_array_equal(kstreams.COS_TAB, _COS_TAB)
    np.testing.assert_array_equal(kstreams.SIN_TAB, _SIN_TAB)


@pytest.mark.parametrize("k", [0, 1, 2, 3, 9, 15, 16, 101])
def test_streams_words_uniforms_normals_are_bit_identical(monkeypatch, k):
    a = VehicleStreams.from_seed(5, 40)
    b = _numpy_path(monkeypatch, lambda: VehicleStreams.from_seed(5, 40))
    assert a._kern and not b._kern
    mask = np.arange(40) % 3 == 0
    for rows in (None, [3, 1, 1, -2, 39], mask, [], np.array([7])):
        for meth in ("normal", "uniform", "words"):
            _same(getattr(a, meth)(k, rows=rows), getattr(b, meth)(k, rows=rows), (meth, rows))
            _same(a.counters, b.counters, "counters")


def test_streams_many_normals_are_bit_identical(monkeypatch):
    # 4e5 normals: the log of about 1400 radius uniforms differs between libm and numpy's SVML
    # log; the kernels use numpy's, so no value may differ
    a = VehicleStreams.from_seed(11, 400)
    b = _numpy_path(monkeypatch, lambda: VehicleStreams.from_seed(11, 400))
    _same(a.normal(1000), b.normal(1000))


def test_ou_advance_is_bit_identical(monkeypatch):
    a = OrnsteinUhlenbeck(6, 3)
    b = _numpy_path(monkeypatch, lambda: OrnsteinUhlenbeck(6, 3))
    tau = np.linspace(0.1, 1.0, 6)
    for k in range(20):
        rows = None if k % 3 else np.arange(6) % 2 == 0
        _same(a.advance(0.004 * (k + 1), tau, rows), b.advance(0.004 * (k + 1), tau, rows))


# ------------------------------------------------------------------ sensors
SENSOR_CONFIGS = [VIO_IMU, IDEAL, SensorConfig(latency_ticks=3),
                  SensorConfig(pos_drift_std=0.0, latency_ticks=0), SensorConfig(cutoff_hz=None),
                  SensorConfig(filtered=("pos", "euler"), vel_std=0.0, rates_std=0.0)]


def _truth(rng, n, t, yaw=None):
    euler = rng.uniform(-3.3, 3.3, (n, 3)) if yaw is None else np.column_stack(
        [0.01 * rng.standard_normal((n, 2)), yaw])
    return State(t, rng.standard_normal((n, 3)), rng.standard_normal((n, 3)), euler,
                 rng.standard_normal((n, 3)), rng.uniform(0, 1, (n, 4)))


@pytest.mark.parametrize("cfg", SENSOR_CONFIGS, ids=range(len(SENSOR_CONFIGS)))
def test_sensor_measure_is_bit_identical_with_partial_resets_and_ids(monkeypatch, cfg):
    n = 7
    seeds = list(range(1, n + 1))
    scale = np.linspace(0.5, 2.0, n)

    def make():
        s = SensorModel(cfg)
        s.reset(n, seeds, noise_scale=scale)
        return s

    a, b = make(), _numpy_path(monkeypatch, make)
    assert a._kern and not b._kern
    rng = np.random.default_rng(0)
    for k in range(150):
        st = _truth(rng, n, k * 0.004, yaw=None if k % 3 else np.full(n, 3.14159))
        ids = [4, 1] if k % 7 == 3 else None
        if k % 13 == 6 and ids is not None:
            st = st.select([4, 1])  # the state holds just the measured rows
        if k % 11 == 5:
            for s in (a, b):
                s.reset(n, [9, 10], ids=[2, 5], noise_scale=[1.5, 0.3])
        ea, eb = a.measure(st, ids), b.measure(st, ids)
        for f in ("pos", "vel", "euler", "rates", "motors"):
            _same(getattr(ea, f), getattr(eb, f), (k, f))
        assert ea.t == eb.t and ea.payload_pos is None and ea.payload_vel is None
    _same(a._fs, b._fs)
    _same(a._ring, b._ring)


def test_sensor_closed_loop_like_sequence_and_alternating_paths(monkeypatch):
    # a smooth flight with the yaw winding through +-pi many times, 1000 ticks; a third model
    # switches between the two paths every tick (they share one state layout)
    n = 5

    def make():
        s = SensorModel(SensorConfig(latency_ticks=2))
        s.reset(n, 3)
        return s

    a, b, c = make(), _numpy_path(monkeypatch, make), make()
    t = np.arange(1000) * 0.004
    for k, tk in enumerate(t):
        ph = tk * np.arange(1, n + 1)
        pos = np.column_stack([np.sin(ph), np.cos(ph), -1.0 - 0.1 * np.sin(2 * ph)])
        yaw = (7.0 * ph + np.pi) % (2 * np.pi) - np.pi
        euler = np.column_stack([0.1 * np.sin(3 * ph), 0.1 * np.cos(3 * ph), yaw])
        st = State(tk, pos, np.gradient(pos, axis=0), euler, 0.3 * euler, np.full((n, 4), 0.33))
        c._kern = bool(k % 2)
        ea, eb, ec = a.measure(st), b.measure(st), c.measure(st)
        for f in ("pos", "vel", "euler", "rates"):
            _same(getattr(ea, f), getattr(eb, f), (k, f))
            _same(getattr(ec, f), getattr(eb, f), (k, f))


def test_sensor_batch_equals_each_vehicle_alone():
    n = 24
    rng = np.random.default_rng(1)
    batch = SensorModel()
    batch.reset(n, list(range(100, 100 + n)))
    alone = []
    for i in range(n):
        s = SensorModel()
        s.reset(1, 100 + i)
        alone.append(s)
    assert batch._kern and alone[0]._kern
    for k in range(40):
        st = _truth(rng, n, k * 0.004)
        est = batch.measure(st)
        for i in range(n):
            e = alone[i].measure(st.select([i]))
            for f in ("pos", "vel", "euler", "rates"):
                _same(getattr(est, f)[i], getattr(e, f)[0], (k, i, f))


def test_sensor_unusual_inputs_take_the_reference_path_and_raise_the_same_errors(monkeypatch):
    def make():
        s = SensorModel()
        s.reset(3, 4)
        return s

    a, b = make(), _numpy_path(monkeypatch, make)
    z32 = np.zeros((3, 3), dtype=np.float32)
    st = State(0.0, z32 + 0.5, z32, z32, z32, np.zeros((3, 4)))
    mixed = State(0.0, np.zeros((3, 3)), z32, np.zeros((3, 3)), np.zeros((3, 3), int),
                  np.zeros((3, 4)))
    f_order = np.asfortranarray(np.arange(9.0).reshape(3, 3))
    stf = State(0.0, f_order, f_order, f_order, f_order, np.zeros((3, 4)))
    for s in (st, mixed, stf):
        ea, eb = a.measure(s), b.measure(s)
        for f in ("pos", "vel", "euler", "rates"):
            _same(getattr(ea, f), getattr(eb, f), f)
    bad = State(0.0, np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)),
                np.zeros((2, 4)))
    msgs = []
    for s in (a, b):
        with pytest.raises(ValueError) as err:
            s.measure(bad)
        msgs.append(str(err.value))
        with pytest.raises(ValueError, match="repeat"):
            s.measure(bad, ids=[1, 1])
    assert msgs[0] == msgs[1]
    with pytest.raises(RuntimeError, match="before reset"):
        SensorModel().measure(bad)


def test_fast_state_constructor_builds_the_same_state():
    z = np.ones((2, 3))
    m = np.zeros((2, 4))
    a = _new_state(0.25, z, 2 * z, 3 * z, 4 * z, m)
    b = State(t=0.25, pos=z, vel=2 * z, euler=3 * z, rates=4 * z, motors=m)
    assert type(a) is State and set(vars(a)) == set(vars(b))
    for k, v in vars(b).items():
        if v is None or isinstance(v, float):
            assert getattr(a, k) == v
        else:
            np.testing.assert_array_equal(getattr(a, k), v)
    with pytest.raises(AttributeError):  # still frozen
        a.t = 1.0  # type: ignore[misc]


# ------------------------------------------------------------------ fan
FAN_KW = [{}, dict(chamber=None), dict(t_on=0.5, ramp_time=1.0, t_off=3.0),
          dict(t_on=1.0, t_off=2.0), dict(diameter=0.3, target=(0.0, 0.5, -0.5))]


@pytest.mark.parametrize("kw", FAN_KW, ids=range(len(FAN_KW)))
def test_fan_velocity_is_bit_identical(monkeypatch, kw):
    a = FanJet(**kw)
    b = _numpy_path(monkeypatch, lambda: FanJet(**kw))
    assert a._kern and not b._kern
    rng = np.random.default_rng(2)
    for k in range(60):
        n = (1, 7, 300)[k % 3]
        p = rng.uniform(-1.3, 1.3, (n, 3))
        p[:, 2] = rng.uniform(-2.5, 0.2, n)  # some outside the chamber
        if k % 5 == 0:
            p[0] = a.position  # at the nozzle
        if k % 5 == 1:
            p[:, 2] = 0.0  # on the floor: -z is -0.0
        if k % 4 == 0:
            p = np.asfortranarray(p)  # as the plants pass them
        t = rng.uniform(-1, 5) if k % 2 else rng.uniform(-1, 5, n)
        _same(a.velocity(t, p), b.velocity(t, p), (k, n))
    for t in (0.0, 1, np.float64(0.7)):
        _same(a.velocity(t, np.array([HOVER_POINT])), b.velocity(t, np.array([HOVER_POINT])))


def test_fan_errors_are_the_references():
    fan = FanJet()
    p = np.array([HOVER_POINT])
    for t, pos, match in ((0.0, np.array([[np.nan, 0, 0]]), "non-finite"),
                          (math.inf, p, "finite"), (np.zeros(2), p, "per-vehicle"),
                          (np.array([np.nan]), p, "non-finite"), (0.0, np.zeros((1, 2)), "shape"),
                          (math.nan, np.array([[np.nan, 0, 0]]), "positions")):
        with pytest.raises(ValueError, match=match):
            fan.velocity(t, pos)
    # lists and other dtypes take the numpy path
    np.testing.assert_array_equal(fan.velocity(0, [list(HOVER_POINT)]), fan.velocity(0.0, p))


# ------------------------------------------------------------------ turbulence
TURB_KW = [{}, dict(jet=FanJet()), dict(recirculation=False),
           dict(jet=FanJet(chamber=None, t_on=0.3, ramp_time=0.5), wall_gain=0.0)]


def _run_turbulence(a, b, n, rng, steps, switch=None):
    """Drive two fields through the same common / per-row / repeated / partial-reset times."""
    clock = np.zeros(n)
    for k in range(steps):
        p = rng.uniform(-1.3, 1.3, (n, 3))
        p[:, 2] = rng.uniform(-2.5, 0.2, n)
        if k % 4 == 0:
            p = np.asfortranarray(p)
        if k % 10 == 9:
            ids = [0] if n == 1 else [1, n - 1]
            for f in (a, b):
                f.reset(n, [100 + k] * len(ids), ids=ids)
            clock[ids] = 0.0
        mode = k % 6
        if mode in (0, 1, 2):
            clock += 0.004
            t = float(clock[0]) if (clock == clock[0]).all() and mode != 2 else clock.copy()
        elif mode == 3:
            t = clock.copy()  # the same time again: no draw
        else:
            clock += rng.uniform(0, 0.01, n) * (rng.uniform(0, 1, n) > 0.3)
            t = clock.copy()
        if switch is not None:
            switch._kern = bool(k % 2)
        _same(a.velocity(t, p), b.velocity(t, p), (k, mode))
        assert a._t_common == b._t_common or (math.isnan(a._t_common) and math.isnan(b._t_common))
        _same(a._t_last, b._t_last)
        _same(a._room.streams.counters, b._room.streams.counters)
        _same(a._jet.streams.counters, b._jet.streams.counters)


@pytest.mark.parametrize("kw", TURB_KW, ids=range(len(TURB_KW)))
@pytest.mark.parametrize("n", [1, 5, 40])
def test_turbulence_velocity_is_bit_identical(monkeypatch, kw, n):
    def make():
        f = ChamberTurbulence(**kw)
        f.reset(n, list(range(n)))
        return f

    a, b = make(), _numpy_path(monkeypatch, make)
    assert a._kern and not b._kern
    _run_turbulence(a, b, n, np.random.default_rng(n), 90)


def test_turbulence_alternating_paths_share_one_state(monkeypatch):
    def make():
        f = ChamberTurbulence(jet=FanJet())
        f.reset(6, 8)
        return f

    a, b = make(), _numpy_path(monkeypatch, make)
    _run_turbulence(a, b, 6, np.random.default_rng(4), 60, switch=a)


def test_turbulence_parameters_set_after_reset_are_used(monkeypatch):
    def make():
        f = ChamberTurbulence(jet=FanJet())
        f.reset(3, 1)
        return f

    a, b = make(), _numpy_path(monkeypatch, make)
    p = np.tile(HOVER_POINT, (3, 1))
    _same(a.velocity(0.0, p), b.velocity(0.0, p))
    for f in (a, b):
        f.sigma = 0.7
        f.jet = FanJet(speed_at_target=4.0)
        f.recirculation = False
    _same(a.velocity(0.004, p), b.velocity(0.004, p))
    for f in (a, b):
        f.jet = None
    _same(a.velocity(0.008, p), b.velocity(0.008, p))


def test_wind_scenario_sum_over_a_long_hover_is_bit_identical(monkeypatch):
    # the wind scenario's field, 8 vehicles hovering near the hover point for 2000 ticks
    def make():
        fan = FanJet()
        f = fan + ChamberTurbulence(jet=fan)
        f.reset(8, 21)
        return f

    a, b = make(), _numpy_path(monkeypatch, make)
    rng = np.random.default_rng(5)
    p = np.tile(HOVER_POINT, (8, 1))
    for k in range(2000):
        p = p + 0.002 * rng.standard_normal((8, 3))
        _same(a.velocity(k * 0.004, p), b.velocity(k * 0.004, p), k)


def test_turbulence_batch_equals_each_vehicle_alone():
    n = 16
    fan = FanJet()
    batch = ChamberTurbulence(jet=fan)
    batch.reset(n, list(range(50, 50 + n)))
    alone = [ChamberTurbulence(jet=fan) for _ in range(n)]
    for i, f in enumerate(alone):
        f.reset(1, 50 + i)
    assert batch._kern and alone[0]._kern
    rng = np.random.default_rng(6)
    p = np.tile(HOVER_POINT, (n, 1))
    for k in range(100):
        p = p + 0.01 * rng.standard_normal((n, 3))
        v = batch.velocity(k * 0.004, p)
        for i in range(n):
            _same(v[i], alone[i].velocity(k * 0.004, p[i:i + 1])[0], (k, i))


def test_turbulence_errors_are_the_references():
    f = ChamberTurbulence()
    with pytest.raises(RuntimeError, match="before reset"):
        f.velocity(0.0, np.zeros((1, 3)))
    f.reset(3, 1)
    p = np.tile(HOVER_POINT, (3, 1))
    f.velocity(0.1, p)
    counters = f._room.streams.counters.copy()
    nan_pos = p.copy()
    nan_pos[1, 2] = np.nan
    for t, pos, exc, match in ((0.05, p, ValueError, "backwards"),
                               (np.array([0.2, 0.0, 0.2]), p, ValueError, "row 1"),
                               (0.2, p[:2], ValueError, "rows"),
                               (0.2, nan_pos, ValueError, "non-finite"),
                               (np.array([0.2, np.inf, 0.2]), p, ValueError, "non-finite"),
                               (math.nan, p, ValueError, "finite")):
        with pytest.raises(exc, match=match):
            f.velocity(t, pos)
    np.testing.assert_array_equal(f._room.streams.counters, counters)  # nothing moved
    assert f._t_common == 0.1


def test_check_pos_fast_path_matches_numpy():
    base = np.random.default_rng(7).standard_normal((5, 3))
    for a in (base, np.asfortranarray(base), np.repeat(base, 2, axis=1)[:, ::2],
              base.astype(np.float32)):
        np.testing.assert_array_equal(check_pos(a), np.asarray(a, dtype=float))
    for layout in (np.ascontiguousarray, np.asfortranarray):
        for bad in (np.nan, np.inf, -np.inf):
            b = base.copy()
            b[3, 1] = bad
            with pytest.raises(ValueError, match="non-finite"):
                check_pos(layout(b))


def test_copies_keep_working_on_both_paths(monkeypatch):
    # the sensor's state attributes are views of one block and the turbulence caches views of
    # its work block: a deepcopy or a pickle round trip must continue exactly like the original
    import copy
    import pickle

    rng = np.random.default_rng(8)
    for numpy_path in (False, True):
        def make_s():
            s = SensorModel()
            s.reset(4, 2)
            return s

        def make_t():
            f = ChamberTurbulence(jet=FanJet())
            f.reset(4, 2)
            return f

        s = _numpy_path(monkeypatch, make_s) if numpy_path else make_s()
        f = _numpy_path(monkeypatch, make_t) if numpy_path else make_t()
        p = np.tile(HOVER_POINT, (4, 1))
        st = _truth(rng, 4, 0.0)
        s.measure(st)
        f.velocity(0.0, p)
        tick = 0
        for dup in (copy.deepcopy, lambda o: pickle.loads(pickle.dumps(o))):
            s2, f2 = dup(s), dup(f)
            for k in range(5):
                tick += 1
                if k == 2:
                    s.reset(4, [7], ids=[1], noise_scale=[2.0])
                    s2.reset(4, [7], ids=[1], noise_scale=[2.0])
                st = _truth(rng, 4, tick * 0.004)
                _same(s.measure(st).pos, s2.measure(st).pos, (numpy_path, k))
                _same(f.velocity(tick * 0.004, p), f2.velocity(tick * 0.004, p), (numpy_path, k))
            s, f = s2, f2


def test_non_finite_truth_propagates_as_in_the_reference(monkeypatch):
    # a diverged vehicle (NaN / inf truth) must not upset the others and must read the same
    # non-finite estimate on both paths (the controllers flag it as bad_obs)
    def make():
        s = SensorModel(SensorConfig(latency_ticks=2))
        s.reset(3, 5)
        return s

    a, b = make(), _numpy_path(monkeypatch, make)
    rng = np.random.default_rng(9)
    for k in range(20):
        st = _truth(rng, 3, k * 0.004)
        if k >= 5:
            st.pos[1, 0] = np.nan
            st.euler[1, 2] = np.inf
        ea = a.measure(st)
        with np.errstate(invalid="ignore"):  # numpy warns about inf - inf; the kernel does not
            eb = b.measure(st)
        for f in ("pos", "vel", "euler", "rates"):
            np.testing.assert_array_equal(getattr(ea, f), getattr(eb, f), err_msg=f)
        assert np.isfinite(ea.pos[[0, 2]]).all()
