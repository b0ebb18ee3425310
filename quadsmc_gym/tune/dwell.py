r"""A sufficient dwell time for switching among stabilising SMC gain sets (local, per axis).

The gain schedule of :mod:`quadsmc_gym.tune.schedule` flies, between two decisions, one gain set
that meets every Lyapunov condition of Appendix A. That is a frozen-time guarantee; switching
among stable systems can still destabilise. This module gives the standard sufficient condition
(Hespanha and Morse, "Stability of switched systems with average dwell-time", CDC 1999) for the
*linearised, decoupled* error dynamics of each axis inside the boundary layer, which is where a
flying vehicle spends its time:

With the model terms and the observer cancelling the plant's (the design assumption of each
law), the sliding variable s = a e + e_dot of an axis obeys s_dot = -kappa s for |s| < eps,
hence the error e obeys

    e_dd = -(a + kappa) e_dot - a kappa e,      x = (e, e_dot),  x_dot = A(a, kappa) x,

with eigenvalues -a and -kappa, and per axis (the S500 model of the gains' vehicle)

* X, Y (A6): kappa = k1 / eps + c (k1' = k1 near zero error);
* Z (A13, level attitude): kappa = 4 Tmax k3 / (m eps);
* roll, pitch (A17, A20): kappa = k5 (2 sqrt2 l Tmax) / (J eps);
* yaw (A23): kappa = k7 (4 Qmax) / (Jz eps).

A switch changes (a, kappa) but not the physical state x (s jumps, e and e_dot do not). In the
scaled coordinates z = (w e, e_dot) (w in 1/s, one per axis) each mode i gets
V_i = z' P_i z with (A_i + l_i I)' P_i + P_i (A_i + l_i I) = -I, l_i = theta min(a_i, kappa_i),
0 < theta < 1, so that V_i_dot <= -2 l_i V_i; and V_j <= mu_ij V_i with mu_ij the largest
generalised eigenvalue of (P_j, P_i). Every switching signal whose switches are at least

    tau_d > ln(mu) / lambda_0,   mu = max_ij mu_ij,  lambda_0 = min_i 2 l_i

apart keeps the switched system exponentially stable. theta and w only choose the Lyapunov
functions; the smallest bound over a small grid of them is reported (each is valid on its own).
The modes are a log-spaced grid over the rectangle of (a, kappa) values the schedule can reach
(each gain's free coordinate within ``scale`` x its box range of the base set, clipped to the
box), since a and kappa depend on disjoint gains and kappa is monotone in each of its gains.
The bound is conservative (sufficient, not necessary) and local (boundary
layer, small angles, exact cancellation); it says nothing about the saturated reaching phase.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadsmc_gym.control.gains import SMCGains

__all__ = ["AXES", "THETAS", "W_FACTORS", "AxisDwell", "certified_scale", "dwell_time_bound",
           "lyapunov_matrices", "mode_matrix", "pair_bound"]

AXES = ("x", "y", "z", "roll", "pitch", "yaw")


def mode_matrix(a: float, kappa: float) -> np.ndarray:
    """A(a, kappa) of x = (e, e_dot) in the boundary layer (module docstring), (2, 2)."""
    return np.array([[0.0, 1.0], [-a * kappa, -(a + kappa)]])


THETAS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
"""Decay fractions tried for the Lyapunov functions (module docstring)."""
W_FACTORS = (0.1, 0.3, 1.0, 3.0, 10.0)
"""Coordinate scales tried, times sqrt(a kappa) of the centre of the (a, kappa) rectangle."""


def _lyap(a_mats: np.ndarray) -> np.ndarray:
    """P with A' P + P A = -I for Hurwitz (M, 2, 2) A: (M, 2, 2), a 3 x 3 linear system each
    in (p11, p12, p22)."""
    a11, a12, a21, a22 = a_mats[:, 0, 0], a_mats[:, 0, 1], a_mats[:, 1, 0], a_mats[:, 1, 1]
    z = np.zeros_like(a11)
    m = np.stack([np.stack([2 * a11, 2 * a21, z], axis=-1),
                  np.stack([a12, a11 + a22, a21], axis=-1),
                  np.stack([z, 2 * a12, 2 * a22], axis=-1)], axis=1)
    rhs = np.broadcast_to(np.array([-1.0, 0.0, -1.0]), (a11.shape[0], 3))[..., None]
    p11, p12, p22 = np.linalg.solve(m, rhs)[..., 0].T
    return np.stack([np.stack([p11, p12], axis=-1), np.stack([p12, p22], axis=-1)], axis=1)


def lyapunov_matrices(modes: np.ndarray, theta: float, w: float) -> np.ndarray:
    """P_i (M, 2, 2) of the modes (M, 2) = rows (a, kappa), in the scaled coordinates
    z = (w e, e_dot): (A_i + l_i I)' P_i + P_i (A_i + l_i I) = -I, l_i = theta min(a_i, kappa_i)
    (module docstring), so V_i = z' P_i z decays at least at 2 l_i."""
    modes = np.asarray(modes, dtype=float)
    a, k = modes[:, 0], modes[:, 1]
    lam = theta * modes.min(axis=1)
    # D A D^-1 + l I with D = diag(w, 1), A = mode_matrix(a, k)
    mats = np.zeros((modes.shape[0], 2, 2))
    mats[:, 0, 0] = lam
    mats[:, 0, 1] = w
    mats[:, 1, 0] = -a * k / w
    mats[:, 1, 1] = -(a + k) + lam
    ps = _lyap(mats)
    return ps


def pair_bound(modes: np.ndarray, theta: float = 0.5, w: float = 1.0) -> tuple[float, float]:
    """(lambda_0 in 1/s, mu) of the modes (M, 2) = rows (a, kappa) > 0 for one choice of the
    Lyapunov functions (decay fraction ``theta`` in (0, 1), coordinate scale ``w`` > 0)."""
    modes = np.asarray(modes, dtype=float)
    if modes.ndim != 2 or modes.shape[1] != 2 or not (modes > 0).all():
        raise ValueError(f"modes must be (M, 2) rows (a, kappa) > 0, got {modes!r}")
    if not 0.0 < theta < 1.0 or not w > 0.0:
        raise ValueError(f"theta = {theta!r} must be in (0, 1) and w = {w!r} > 0")
    ps = lyapunov_matrices(modes, theta, w)
    lam = theta * modes.min(axis=1)
    # mu_ij = max generalised eigenvalue of (P_j, P_i) = lambda_max(L_i^-1 P_j L_i^-T)
    li_inv = np.linalg.inv(np.linalg.cholesky(ps))               # (M, 2, 2)
    mats = np.einsum("iab,jbc,idc->ijad", li_inv, ps, li_inv)    # (M, M, 2, 2)
    mu = float(np.linalg.eigvalsh(mats)[..., 1].max())
    return float(2.0 * lam.min()), mu


@dataclass(frozen=True)
class AxisDwell:
    """The bound for one axis: the reachable (a, kappa) ranges (1/s), lambda_0 (1/s), mu, the
    sufficient dwell time ``tau_d_s`` (s; 0 when the axis is not switched), and the Lyapunov
    functions that gave it (``theta``, ``w`` of :func:`lyapunov_matrices`; NaN when unswitched)."""

    axis: str
    a_range: tuple[float, float]
    kappa_range: tuple[float, float]
    lambda0: float
    mu: float
    tau_d_s: float
    theta: float = math.nan
    w: float = math.nan


def _axis_params(g: dict[str, np.ndarray], veh: Any) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per axis (a, kappa) arrays over the rows of a broadcast gain dict."""
    gam = np.asarray(veh.channel_effectiveness)
    j = np.asarray(veh.inertia)
    eps = g["eps"]
    out = {}
    for i, ax in enumerate(("x", "y")):
        out[ax] = (g["a1"][:, i], g["k1"][:, i] / eps[:, i] + g["c"][:, i])
    out["z"] = (g["a2"], gam[0] * g["k3"] / (veh.m * eps[:, 2]))
    for i, ax in enumerate(("roll", "pitch")):
        out[ax] = (g["a3"][:, i], g["k5"][:, i] * gam[1 + i] / (j[i] * eps[:, 3 + i]))
    out["yaw"] = (g["a4"], g["k7"] * gam[3] / (j[2] * eps[:, 5]))
    return out


def dwell_time_bound(base: SMCGains, scale: float, mask: np.ndarray | None = None,
                     grid: int = 9) -> dict[str, AxisDwell]:
    """The sufficient dwell time per axis for schedules within ``scale`` of ``base``.

    Args:
        base: one SMC gain set (the schedule's centre).
        scale: the schedule's reach per free coordinate, a fraction of its box range (as
            :class:`~quadsmc_gym.tune.schedule.GainSchedulingEnv`'s ``scale``), >= 0.
        mask: (D,) bool, the free coordinates that are scheduled (default all).
        grid: points per side of the (a, kappa) rectangle (log-spaced), >= 2.

    Returns:
        ``{axis: AxisDwell}`` for the six axes of :data:`AXES`.
    """
    if not isinstance(base, SMCGains) or base.batch_size is not None:
        raise ValueError("base must be one SMCGains set")
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale >= 0):
        raise ValueError(f"scale = {scale!r} must be a finite number >= 0")
    if not isinstance(grid, int) or grid < 2:
        raise ValueError(f"grid = {grid!r} must be an integer >= 2")
    lo, hi = SMCGains.free_bounds()
    x0 = base.to_free()
    m = np.ones_like(x0, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if m.shape != x0.shape:
        raise ValueError(f"mask has shape {m.shape}; expected {x0.shape}")
    reach = np.where(m, scale * (hi - lo), 0.0)
    # the two extreme sets per free coordinate (every kappa is monotone in each of its gains)
    down = SMCGains.from_free(np.clip(x0 - reach, lo, hi), vehicle=base.vehicle)
    up = SMCGains.from_free(np.clip(x0 + reach, lo, hi), vehicle=base.vehicle)
    both = SMCGains.stack([down, up]).broadcast(2)
    params = _axis_params(both, base.vehicle)
    out = {}
    for ax in AXES:
        a_vals = params[ax][0]
        a_lo, a_hi = float(np.min(a_vals)), float(np.max(a_vals))
        # kappa grows with k and c and falls with eps: its extremes mix the two sets
        k_lo, k_hi = _kappa_extremes(ax, down, up)
        if a_lo == a_hi and k_lo == k_hi:  # not switched: no dwell needed
            out[ax] = AxisDwell(ax, (a_lo, a_hi), (k_lo, k_hi), 2 * 0.9 * min(a_lo, k_lo),
                                1.0, 0.0)
            continue
        aa = np.geomspace(a_lo, a_hi, grid)
        kk = np.geomspace(k_lo, k_hi, grid)
        modes = np.array([(a, k) for a in aa for k in kk])
        w0 = math.sqrt(math.sqrt(a_lo * a_hi * k_lo * k_hi))
        best = (math.inf, math.nan, math.nan, math.nan, math.nan)
        for th in THETAS:
            for f in W_FACTORS:
                lam0, mu = pair_bound(modes, th, f * w0)
                tau = max(math.log(mu), 0.0) / lam0
                if tau < best[0]:
                    best = (tau, lam0, mu, th, f * w0)
        out[ax] = AxisDwell(ax, (a_lo, a_hi), (k_lo, k_hi), best[1], best[2], best[0],
                            best[3], best[4])
    return out


def _kappa_extremes(axis: str, down: SMCGains, up: SMCGains) -> tuple[float, float]:
    """(min, max) kappa of an axis over the box spanned by the two extreme sets."""
    lo_set = _mix(down, up, increase=False)
    hi_set = _mix(down, up, increase=True)
    k_lo = float(_axis_params(lo_set.broadcast(1), down.vehicle)[axis][1][0])
    k_hi = float(_axis_params(hi_set.broadcast(1), down.vehicle)[axis][1][0])
    return min(k_lo, k_hi), max(k_lo, k_hi)


def _mix(down: SMCGains, up: SMCGains, increase: bool) -> SMCGains:
    """The set with every reaching gain (k1, c, k3, k5, k7) at its low (high) end and eps at its
    high (low) end: kappa's minimum (maximum) over the box."""
    small, large = (down, up) if increase else (up, down)
    fields = {f: getattr(large, f) for f in ("k1", "c", "k3", "k5", "k7")}
    fields["eps"] = small.eps
    return down.replace(**fields)


def certified_scale(base: SMCGains, dwell_s: float, mask: np.ndarray | None = None,
                    hi: float = 0.5, tol: float = 1e-3) -> float:
    """The largest schedule ``scale`` (to ``tol``) whose bound on every axis is <= ``dwell_s``
    seconds (the time between two decisions), by bisection on [0, hi]."""
    if not (isinstance(dwell_s, (int, float)) and dwell_s > 0):
        raise ValueError(f"dwell_s = {dwell_s!r} must be > 0")

    def ok(sc: float) -> bool:
        return max(v.tau_d_s for v in dwell_time_bound(base, sc, mask).values()) <= dwell_s

    lo_s, hi_s = 0.0, float(hi)
    if ok(hi_s):
        return hi_s
    while hi_s - lo_s > tol:
        mid = 0.5 * (lo_s + hi_s)
        lo_s, hi_s = (mid, hi_s) if ok(mid) else (lo_s, mid)
    return lo_s
