"""Simple wind fields and their sums: Constant, Gust, Sinusoid, SumField."""

import math

import numpy as np
import pytest

from quadsmc_gym.world.fan import FanJet
from quadsmc_gym.world.turbulence import ChamberTurbulence
from quadsmc_gym.world.wind import Constant, Gust, NoWind, Sinusoid, SumField, WindField

P = np.array([[0.0, 0.0, -1.0], [0.5, -0.3, -0.4]])


def test_constant_and_nowind():
    np.testing.assert_array_equal(Constant((1.0, -2.0, 0.5)).velocity(0.0, P),
                                  [[1.0, -2.0, 0.5]] * 2)
    np.testing.assert_array_equal(NoWind().velocity(3.0, P), 0.0)


@pytest.mark.parametrize("shape", ["1-cos", "ramp"])
def test_gust_rise_hold_fall(shape):
    g = Gust(amplitude=(-4.0, 2.0, 0.0), t_start=1.0, rise_time=0.5, hold_time=1.0, shape=shape)
    t = np.array([0.0, 1.0, 1.25, 1.5, 2.0, 2.5, 2.75, 3.0, 9.0])
    prof = np.array([g.profile(tt) for tt in t])
    # mid-edge is half the amplitude for both shapes (1-cos and linear are symmetric)
    np.testing.assert_allclose(prof, [0, 0, 0.5, 1, 1, 1, 0.5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(g.velocity(1.25, P), [[-2.0, 1.0, 0.0]] * 2)
    # the 1-cos edge starts with zero slope, the ramp with slope 1 / rise_time
    slope = (g.profile(1.0 + 1e-4) - g.profile(1.0)) / 1e-4
    assert slope == pytest.approx(0.0 if shape == "1-cos" else 2.0, abs=1e-2)


def test_gust_that_stays_and_step():
    g = Gust(amplitude=(1, 0, 0), t_start=0.0, rise_time=0.0, hold_time=math.inf)
    assert g.profile(-1e-9) == 0.0 and g.profile(0.0) == 1.0 and g.profile(1e6) == 1.0


def test_sinusoid():
    s = Sinusoid(amplitude=(1.0, 0.0, -2.0), frequency_hz=2.0, phase=0.3, mean=(0.5, 0, 0))
    t = 0.1
    expected = np.array([0.5, 0, 0]) + math.sin(2 * math.pi * 2.0 * t + 0.3) * np.array([1, 0, -2])
    np.testing.assert_allclose(s.velocity(t, P), [expected] * 2)


@pytest.mark.parametrize("bad", [
    lambda: Gust(rise_time=-1.0), lambda: Gust(shape="square"), lambda: Gust(amplitude=(1, 2)),
    lambda: Gust(hold_time=float("nan")), lambda: Sinusoid(frequency_hz=0.0),
    lambda: Constant((np.nan, 0, 0)), lambda: SumField((Constant(), "wind")),
])
def test_bad_parameters_raise(bad):
    with pytest.raises(ValueError):
        bad()


def test_field_of_a_sum_is_the_sum_of_the_fields():
    fan = FanJet()
    parts = [fan, ChamberTurbulence(jet=fan), Gust(t_start=0.0), Sinusoid()]
    total = parts[0] + parts[1] + parts[2] + parts[3]
    assert isinstance(total, SumField) and len(total.fields) == 4  # flattened
    rng = np.random.default_rng(5)
    pos = rng.uniform([-1, -1, -2], [1, 1, -0.2], (6, 3))
    total.reset(6, 42)
    got = [total.velocity(t, pos) for t in (0.0, 0.1, 0.35)]
    # the same children seeds the sum hands out (one spawned per-vehicle stream per field, in
    # order; SumField.child_seeds is what reset uses)
    children = total.child_seeds(6, 42)
    for f, c in zip(parts, children, strict=True):
        f.reset(6, c)
    for k, t in enumerate((0.0, 0.1, 0.35)):
        expected = sum(f.velocity(t, pos) for f in parts)
        np.testing.assert_allclose(got[k], expected, rtol=0, atol=1e-12)


def test_adding_a_field_leaves_the_others_draws_alone():
    a, b = ChamberTurbulence(), ChamberTurbulence()
    s1 = SumField((a,))
    s1.reset(2, 9)
    v1 = s1.velocity(0.0, P)
    s2 = a + NoWind()
    s2.reset(2, 9)
    np.testing.assert_array_equal(v1, s2.velocity(0.0, P))
    assert b is not a


def test_base_class_and_bad_positions():
    with pytest.raises(NotImplementedError):
        WindField().velocity(0.0, P)
    for f in (Constant(), Gust(), Sinusoid(), NoWind()):
        with pytest.raises(ValueError):
            f.velocity(0.0, np.array([[np.nan, 0, 0]]))
        with pytest.raises(ValueError):
            f.velocity(math.inf, P)
