"""The dwell-time bound of the gain schedule (quadsmc_gym.tune.dwell)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadsmc_gym.control import SMCGains, default_smc_gains
from quadsmc_gym.tune.dwell import (
    AXES,
    _lyap,
    certified_scale,
    dwell_time_bound,
    lyapunov_matrices,
    mode_matrix,
    pair_bound,
)
from quadsmc_gym.tune.schedule import scheduled_mask


def test_mode_matrix_has_the_poles_of_the_sliding_law() -> None:
    # e_dd = -(a + kappa) e_dot - a kappa e: poles -a (the surface) and -kappa (the reaching law)
    ev = np.sort(np.linalg.eigvals(mode_matrix(2.0, 7.0)).real)
    np.testing.assert_allclose(ev, [-7.0, -2.0], rtol=1e-12)


def test_lyapunov_solution_solves_the_equation() -> None:
    rng = np.random.default_rng(0)
    modes = rng.uniform(0.5, 50.0, size=(20, 2))
    a = np.stack([mode_matrix(*m) for m in modes])
    p = _lyap(a)
    res = np.einsum("mji,mjk->mik", a, p) + np.einsum("mij,mjk->mik", p, a)
    np.testing.assert_allclose(res, np.broadcast_to(-np.eye(2), res.shape), atol=1e-9)
    assert (np.linalg.eigvalsh(p) > 0).all()


def test_pair_bound_certificates_hold_on_random_states() -> None:
    """V_i_dot <= -lambda_0 V_i and V_j <= mu V_i: the two facts the dwell-time theorem uses."""
    modes = np.array([[1.0, 3.0], [2.0, 0.7], [4.0, 9.0]])
    th, w = 0.5, 1.7
    lam0, mu = pair_bound(modes, th, w)
    assert lam0 == pytest.approx(2 * th * 0.7)
    d = np.diag([w, 1.0])
    dinv = np.linalg.inv(d)
    lam = th * modes.min(axis=1)
    ps = [_lyap((d @ mode_matrix(*m) @ dinv + li * np.eye(2))[None])[0]
          for m, li in zip(modes, lam, strict=True)]
    rng = np.random.default_rng(1)
    for _ in range(200):
        z = rng.normal(size=2)
        for i, m in enumerate(modes):
            ai = d @ mode_matrix(*m) @ dinv
            vdot = z @ (ai.T @ ps[i] + ps[i] @ ai) @ z
            assert vdot <= -lam0 * (z @ ps[i] @ z) + 1e-12
            for j in range(len(modes)):
                assert z @ ps[j] @ z <= mu * (z @ ps[i] @ z) * (1 + 1e-12)


def test_one_mode_needs_no_dwell_and_identical_modes_give_mu_one() -> None:
    lam0, mu = pair_bound(np.array([[2.0, 5.0], [2.0, 5.0]]))
    assert lam0 == pytest.approx(2 * 0.5 * 2.0)
    assert mu == pytest.approx(1.0, abs=1e-12)
    b = dwell_time_bound(default_smc_gains(), 0.0)
    assert set(b) == set(AXES)
    assert all(v.tau_d_s == 0.0 and v.mu == 1.0 for v in b.values())


@pytest.mark.slow
def test_lyapunov_function_drops_across_every_dwell_interval() -> None:
    """The theorem's step, checked on trajectories: with switches tau_d apart, the active
    mode's V at each switch is below its value at the previous one (V_j(x+) <= mu e^(-lambda_0
    tau_d) V_i(x-) < V_i). A wrong mu or lambda_0 (or P) breaks this for some sequence."""
    from scipy.linalg import expm

    g = default_smc_gains()
    for axis in ("x", "z", "pitch"):
        ax = dwell_time_bound(g, 0.05, scheduled_mask())[axis]
        aa = np.geomspace(*ax.a_range, 3)
        kk = np.geomspace(*ax.kappa_range, 3)
        modes = np.array([(a, k) for a in aa for k in kk])
        ps = lyapunov_matrices(modes, ax.theta, ax.w)
        d = np.diag([ax.w, 1.0])
        tau = ax.tau_d_s
        phis = [d @ expm(mode_matrix(*m) * tau) @ np.linalg.inv(d) for m in modes]
        rng = np.random.default_rng(3)
        for _ in range(50):
            z = rng.normal(size=2)
            i = int(rng.integers(len(modes)))
            for _k in range(10):
                z_next = phis[i] @ z
                j = int(rng.integers(len(modes)))
                assert z_next @ ps[j] @ z_next < z @ ps[i] @ z
                z, i = z_next, j


def test_bound_grows_with_the_schedules_reach() -> None:
    g = default_smc_gains()
    m = scheduled_mask()
    small = dwell_time_bound(g, 0.01, m)
    large = dwell_time_bound(g, 0.1, m)
    slope = {"x": g.a1[0], "y": g.a1[1], "z": g.a2, "roll": g.a3[0], "pitch": g.a3[1],
             "yaw": g.a4}
    for axis in AXES:
        assert 0.0 < small[axis].tau_d_s < large[axis].tau_d_s
        # the reachable slopes bracket the base set's, wider for the larger reach
        lo, hi = large[axis].a_range
        assert lo < float(slope[axis]) < hi
        assert lo < small[axis].a_range[0] and small[axis].a_range[1] < hi


@pytest.mark.slow
def test_certified_scale_meets_its_dwell() -> None:
    g = default_smc_gains()
    m = scheduled_mask()
    sc = certified_scale(g, 0.5, m, tol=5e-3)
    assert 0.0 < sc < 0.1
    assert max(v.tau_d_s for v in dwell_time_bound(g, sc, m).values()) <= 0.5
    assert max(v.tau_d_s for v in dwell_time_bound(g, sc + 5e-3, m).values()) > 0.5


def test_bad_input_is_named() -> None:
    g = default_smc_gains()
    with pytest.raises(ValueError, match="scale"):
        dwell_time_bound(g, -0.1)
    with pytest.raises(ValueError, match="scale"):
        dwell_time_bound(g, math.nan)
    with pytest.raises(ValueError, match="one SMCGains"):
        dwell_time_bound(SMCGains.stack([g, g]), 0.1)
    with pytest.raises(ValueError, match="mask"):
        dwell_time_bound(g, 0.1, np.ones(3, dtype=bool))
    with pytest.raises(ValueError, match="modes"):
        pair_bound(np.array([[1.0, -1.0]]))
    with pytest.raises(ValueError, match="dwell_s"):
        certified_scale(g, 0.0)
