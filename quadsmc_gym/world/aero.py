"""Aerodynamic loads the plants apply: drag on airspeed and rotational drag.

The plants' translational drag acts on the *airspeed* ``v_air = v - wind``:
``F = -1/2 rho CdA |v_air| v_air`` (world NED, N), with the drag area ``CdA =
VehicleParams.drag_area`` (calibration documented there). The controller's K1 term of eq. 1 is a
model term on ground velocity and is not used here (paper-notes.md). Rotational drag is the
paper's ``-K2 w|w|`` per body axis (N m, FRD).
"""

from __future__ import annotations

import numpy as np

__all__ = ["AIR_DENSITY", "drag_force", "ground_effect_factor", "rotational_drag"]

AIR_DENSITY = 1.204
"""Air density at 20 degC, sea level, kg/m^3."""


def drag_force(vel_air: np.ndarray, drag_area: float | np.ndarray,
               rho: float = AIR_DENSITY) -> np.ndarray:
    """Quadratic drag (N, 3) [N, world NED] on airspeed ``vel_air`` (N, 3) [m/s].

    ``drag_area`` is Cd*A [m^2], scalar or per vehicle (N,), finite and >= 0 (else ValueError).
    The force points along the wind relative to the vehicle, ``-v_air`` (a still vehicle in a
    wind ``w`` feels ``+1/2 rho CdA |w| w``: downwind).
    """
    v = np.asarray(vel_air, dtype=float)
    cda = np.asarray(drag_area, dtype=float)
    if not (np.isfinite(cda).all() and (cda >= 0).all()):
        bad = cda[~(np.isfinite(cda) & (cda >= 0))].ravel()[0]
        raise ValueError(f"drag_area = {bad!r} m^2 must be finite and >= 0")
    if v.shape[-1:] != (3,):
        raise ValueError(f"vel_air must have shape (N, 3), got {v.shape}")
    if cda.ndim == 1:
        cda = cda[:, None]
    return -0.5 * rho * cda * np.linalg.norm(v, axis=-1, keepdims=True) * v


def rotational_drag(rates: np.ndarray, k2: float | np.ndarray) -> np.ndarray:
    """Rotational drag torque (N, 3) [N m, body FRD] on body rates (N, 3) [rad/s]: -K2 w|w|."""
    w = np.asarray(rates, dtype=float)
    k = np.asarray(k2, dtype=float)
    if k.ndim == 1:
        k = k[:, None]
    return -k * w * np.abs(w)


def ground_effect_factor(rotor_height: np.ndarray, rotor_radius: float = 0.127,
                         max_factor: float = 1.5) -> np.ndarray:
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
    if rotor_radius <= 0 or max_factor < 1:
        raise ValueError(
            f"need rotor_radius > 0 and max_factor >= 1, got {rotor_radius}, {max_factor}")
    ratio_sq = (rotor_radius / (4.0 * np.maximum(h, 1e-6))) ** 2
    inv_max = 1.0 / max_factor
    return 1.0 / np.maximum(1.0 - ratio_sq, inv_max)
