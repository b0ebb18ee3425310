"""Vehicle parameters: Table 1 values, derived quantities and the allocation matrix of eq. 3."""

import dataclasses
import math

import numpy as np
import pytest

from quadsmc_gym.vehicle import S500, VehicleParams


def test_table1_values():
    # The paper's Table 1, typed here once as the test's independent reading of the paper.
    table1 = dict(m=1.300, g=9.810, l=0.250, Jx=0.015, Jy=0.016, Jz=0.029, K1=1.00, K2=0.025,
                  Tmax=9.600, Qmax=0.150)
    for name, value in table1.items():
        assert getattr(S500, name) == value, name


def test_every_field_documents_unit_and_source():
    for f in dataclasses.fields(VehicleParams):
        assert f.metadata.get("unit") and f.metadata.get("source") and f.metadata.get("doc"), f.name


def test_hover_throttle():
    # paper-notes.md: m g / (4 Tmax) = 0.332
    assert S500.hover_throttle == pytest.approx(0.332, abs=5e-4)


def test_mix_matrix_is_eq3():
    # Eq. 3 with PX4 quad-x order: tau_R ~ T2+T3-T1-T4, tau_P ~ T1+T3-T2-T4, tau_Y ~ Q1+Q2-Q3-Q4.
    expected = 0.25 * np.array([[1, 1, 1, 1], [-1, 1, 1, -1], [1, -1, 1, -1], [1, 1, -1, -1]])
    np.testing.assert_allclose(S500.mix_matrix, expected, atol=1e-15)
    np.testing.assert_allclose(S500.unmix_matrix @ S500.mix_matrix, np.eye(4), atol=1e-14)


def test_wrench_matrix_matches_eq1_moments():
    # Eq. 1: Jx p_dot = (sqrt2/2) l (T2+T3-T1-T4), Jy q_dot = (sqrt2/2) l (T1+T3-T2-T4),
    # Jz r_dot = Q1+Q2-Q3-Q4, for thrusts T_i = Tmax v_i.
    rng = np.random.default_rng(1)
    v = rng.uniform(0, 1, 4)
    t = S500.Tmax * v
    q = S500.Qmax * v
    w = S500.wrench_matrix @ v
    h = math.sqrt(2) / 2 * S500.l
    assert w[0] == pytest.approx(t.sum())
    assert w[1] == pytest.approx(h * (t[1] + t[2] - t[0] - t[3]))
    assert w[2] == pytest.approx(h * (t[0] + t[2] - t[1] - t[3]))
    assert w[3] == pytest.approx(q[0] + q[1] - q[2] - q[3])


def test_channel_effectiveness():
    eff = S500.channel_effectiveness
    assert eff[0] == pytest.approx(4 * 9.6)
    assert eff[1] == pytest.approx(2 * math.sqrt(2) * 0.25 * 9.6)
    assert eff[3] == pytest.approx(4 * 0.15)


def test_derived_arrays_are_read_only():
    with pytest.raises(ValueError):
        S500.wrench_matrix[0, 0] = 0.0


@pytest.mark.parametrize("field,value", [("m", 0.0), ("Jx", -1.0), ("Tmax", float("nan")),
                                         ("drag_area", -0.1), ("pwm_idle_us", 900.0)])
def test_bad_parameters_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        S500.replace(**{field: value})
