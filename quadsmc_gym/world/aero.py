"""Aerodynamic loads the plants apply: drag on airspeed, rotational drag, ground effect.

The plants' translational drag acts on the *airspeed* ``v_air = v - wind``:
``F = -1/2 rho CdA |v_air| v_air`` (world NED, N), with the drag area ``CdA =
VehicleParams.drag_area`` (calibration documented there). The controller's K1 term of eq. 1 is a
model term on ground velocity and is not used here (paper-notes.md). Rotational drag is the
paper's ``-K2 w|w|`` per body axis (N m, FRD).

Each law is written once, as a compiled scalar function the plants' ticks call
(:func:`drag_scale`, :func:`ground_effect_gain`); the array functions below apply the same
functions to (N, ...) arrays for tests, plots and reports.
"""

from __future__ import annotations

import math

import numpy as np

from quadsmc_gym.jit import inline, njit

__all__ = ["AIR_DENSITY", "GROUND_EFFECT_MAX", "ROTOR_RADIUS", "drag_force", "drag_scale",
           "ground_effect_factor", "ground_effect_gain", "rotational_drag"]

AIR_DENSITY = 1.204
"""Air density at 20 degC, sea level, kg/m^3."""
ROTOR_RADIUS = 0.127
"""Rotor radius of the ground-effect law, m (a 10-inch S500 propeller)."""
GROUND_EFFECT_MAX = 1.5
"""Cap of the ground-effect thrust multiplier (the law diverges near the floor)."""


@inline
def drag_scale(a0: float, a1: float, a2: float, half_rho_cda: float) -> float:
    """The factor k of quadratic drag ``F = k v_air`` on the airspeed ``(a0, a1, a2)`` (m/s):
    ``k = -1/2 rho CdA |v_air|``, with ``half_rho_cda`` = 1/2 rho CdA (kg/m; divide by a mass
    for an acceleration). The force opposes the airspeed: a still vehicle in a wind ``w`` feels
    ``+1/2 rho CdA |w| w``, downwind."""
    return -half_rho_cda * math.sqrt((a0 * a0 + a1 * a1) + a2 * a2)


@inline
def ground_effect_gain(h: float, rotor_radius: float, inv_max: float) -> float:
    """Thrust multiplier in ground effect of a rotor hub at height ``h`` m above the floor
    (finite; :func:`ground_effect_factor` documents the law), for a rotor of ``rotor_radius`` m,
    capped at ``1 / inv_max``."""
    ratio = rotor_radius / (4.0 * (h if h >= 1e-6 else 1e-6))
    d = 1.0 - ratio * ratio
    return 1.0 / (d if d >= inv_max else inv_max)


@njit
def _drag_rows(v: np.ndarray, half_rho_cda: np.ndarray, out: np.ndarray) -> None:
    for i in range(v.shape[0]):
        k = drag_scale(v[i, 0], v[i, 1], v[i, 2], half_rho_cda[i])
        for j in range(3):
            out[i, j] = k * v[i, j]


@njit
def _ground_effect_flat(h: np.ndarray, rotor_radius: float, inv_max: float,
                        out: np.ndarray) -> None:
    for i in range(h.shape[0]):
        out[i] = ground_effect_gain(h[i], rotor_radius, inv_max)


def drag_force(vel_air: np.ndarray, drag_area: float | np.ndarray,
               rho: float = AIR_DENSITY) -> np.ndarray:
    """Quadratic drag (N, 3) [N, world NED] on airspeed ``vel_air`` (N, 3) [m/s]
    (:func:`drag_scale`).

    ``drag_area`` is Cd*A [m^2], scalar or per vehicle (N,), finite and >= 0 (else ValueError).
    """
    v = np.ascontiguousarray(vel_air, dtype=float)
    cda = np.asarray(drag_area, dtype=float)
    if not (np.isfinite(cda).all() and (cda >= 0).all()):
        bad = cda[~(np.isfinite(cda) & (cda >= 0))].ravel()[0]
        raise ValueError(f"drag_area = {bad!r} m^2; allowed: finite and >= 0")
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vel_air must have shape (N, 3), got {v.shape}")
    coef = np.ascontiguousarray(np.broadcast_to(0.5 * rho * cda, (v.shape[0],)))
    out = np.empty_like(v)
    _drag_rows(v, coef, out)
    return out


def rotational_drag(rates: np.ndarray, k2: float | np.ndarray) -> np.ndarray:
    """Rotational drag torque (N, 3) [N m, body FRD] on body rates (N, 3) [rad/s]: -K2 w|w|."""
    w = np.asarray(rates, dtype=float)
    k = np.asarray(k2, dtype=float)
    if k.ndim == 1:
        k = k[:, None]
    return -k * w * np.abs(w)


def ground_effect_factor(rotor_height: np.ndarray, rotor_radius: float = ROTOR_RADIUS,
                         max_factor: float = GROUND_EFFECT_MAX) -> np.ndarray:
    """Thrust multiplier in ground effect (Cheeseman & Bennett 1955), same shape as the input.

    ``T_IGE / T_OGE = 1 / (1 - (R / (4 h))^2)`` for a rotor of radius ``R`` [m] at height ``h`` [m]
    above the floor, at constant power (the image-source model of the rotor wake, Cheeseman &
    Bennett, ARC R&M 3021, 1955; Leishman, *Principles of Helicopter Aerodynamics*, 2006,
    sec. 5.5). ``rotor_height`` may be per vehicle (N,) or per rotor (N, 4): pass the rotor-hub
    heights (altitude of the CM minus ``rotor_z``, about 0.16 m for the S500 standing on its
    gear, +4 %). The formula is fitted for h / R >= 0.5; nearer the floor it diverges and is
    capped at ``max_factor`` (reached at h = R / (4 sqrt(1 - 1/max)), 5.5 cm for the defaults).
    A 10-inch S500 propeller has R = 0.127 m: +0.1 % at 1 m, +1.6 % at 0.25 m, +11 % at 0.1 m.
    Measurements on quadrotors (Sanchez-Cuevas, Heredia & Ollero 2017, Int. J. Aerosp. Eng.,
    doi:10.1155/2017/1823056) show a somewhat larger increase than this single-rotor law because
    neighbouring wakes interact; the single-rotor law is kept as the documented baseline.
    Non-finite heights raise ValueError; heights at or below the floor give ``max_factor``.
    """
    h = np.asarray(rotor_height, dtype=float)
    if not np.isfinite(h).all():
        raise ValueError(f"rotor height contains a non-finite value: {h[~np.isfinite(h)][0]!r}")
    if not (rotor_radius > 0 and max_factor >= 1):
        raise ValueError(f"rotor_radius = {rotor_radius!r}, max_factor = {max_factor!r}; "
                         "allowed: rotor_radius > 0 and max_factor >= 1")
    flat = np.ascontiguousarray(h.ravel())
    out = np.empty_like(flat)
    _ground_effect_flat(flat, float(rotor_radius), 1.0 / float(max_factor), out)
    return out.reshape(h.shape)
