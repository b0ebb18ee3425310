"""Frames and attitude: the only module that converts between NED/FRD and MuJoCo's z-up frames.

* World **NED**: x north, y east, z down; origin at the centre of the chamber floor.
* Body **FRD**: x forward, y right, z down.
* **ZYX Euler** angles (roll phi, pitch theta, yaw psi): ``R = Rz(psi) Ry(theta) Rx(phi)`` maps
  body FRD vectors to world NED.
* **MuJoCo** world is z-up with x north, y west, z up; MuJoCo bodies use FLU (x forward, y left,
  z up). Both are NED/FRD turned by 180 deg about x: ``F = diag(1, -1, -1)``, so a vector converts
  by flipping its y and z components and a rotation converts as ``R_mj = F R F``. A MuJoCo free
  joint's ``qvel[3:6]`` is the angular velocity in the body's own FLU frame.

Every function is batched: arrays carry a leading vehicle axis N (a single vector (3,) is accepted
and returns (3,)).
"""

from __future__ import annotations

import math

import numpy as np

from quadsmc_gym.jit import inline

__all__ = [
    "FLIP",
    "euler_from_mj_quat",
    "euler_from_rotmat",
    "euler_rate_matrix",
    "mj_quat_from_euler",
    "mj_to_ned",
    "ned_to_mj",
    "rotmat_from_euler",
    "rotmat_from_euler_into",
    "rotmat_from_mj_quat",
    "wrap_angle",
]

FLIP = np.array([1.0, -1.0, -1.0])
"""Component signs that take a vector between NED/FRD and MuJoCo's z-up frames (both ways)."""


def ned_to_mj(v: np.ndarray) -> np.ndarray:
    """World NED (or body FRD) vector(s) (..., 3) -> MuJoCo world (or body FLU) vector(s)."""
    return np.asarray(v, dtype=float) * FLIP


def mj_to_ned(v: np.ndarray) -> np.ndarray:
    """MuJoCo world (or body FLU) vector(s) (..., 3) -> world NED (or body FRD) vector(s)."""
    return np.asarray(v, dtype=float) * FLIP


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi), rad."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def rotmat_from_euler(euler: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (..., 3) [rad] -> rotation matrices (..., 3, 3), body FRD -> world NED."""
    e = np.asarray(euler, dtype=float)
    cr, sr = np.cos(e[..., 0]), np.sin(e[..., 0])
    cp, sp = np.cos(e[..., 1]), np.sin(e[..., 1])
    cy, sy = np.cos(e[..., 2]), np.sin(e[..., 2])
    r = np.empty((*e.shape[:-1], 3, 3))
    r[..., 0, 0] = cp * cy
    r[..., 0, 1] = sr * sp * cy - cr * sy
    r[..., 0, 2] = cr * sp * cy + sr * sy
    r[..., 1, 0] = cp * sy
    r[..., 1, 1] = sr * sp * sy + cr * cy
    r[..., 1, 2] = cr * sp * sy - sr * cy
    r[..., 2, 0] = -sp
    r[..., 2, 1] = sr * cp
    r[..., 2, 2] = cr * cp
    return r


@inline
def rotmat_from_euler_into(roll: float, pitch: float, yaw: float, r: np.ndarray) -> None:
    """Compiled :func:`rotmat_from_euler` of one attitude (rad) into ``r`` (3, 3)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    r[0, 0] = cp * cy
    r[0, 1] = sr * sp * cy - cr * sy
    r[0, 2] = cr * sp * cy + sr * sy
    r[1, 0] = cp * sy
    r[1, 1] = sr * sp * sy + cr * cy
    r[1, 2] = cr * sp * sy - sr * cy
    r[2, 0] = -sp
    r[2, 1] = sr * cp
    r[2, 2] = cr * cp


def euler_from_rotmat(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3), body FRD -> world NED, to ZYX Euler angles (..., 3) [rad].

    Pitch is clipped to [-pi/2, pi/2]; roll and yaw are in (-pi, pi].
    """
    r = np.asarray(r, dtype=float)
    roll = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    pitch = np.arcsin(np.clip(-r[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def _quat_from_rotmat(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4), (w, x, y, z), w >= 0."""
    r = np.asarray(r, dtype=float)
    tr = r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2]
    # Shepperd's method, vectorised: pick the largest of the four candidates per element.
    cand = np.stack([tr, r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]], axis=-1)
    k = np.argmax(cand, axis=-1)
    q = np.empty((*r.shape[:-2], 4))
    w = np.sqrt(np.maximum(1.0 + tr, 0.0)) / 2.0
    x = np.sqrt(np.maximum(1.0 + r[..., 0, 0] - r[..., 1, 1] - r[..., 2, 2], 0.0)) / 2.0
    y = np.sqrt(np.maximum(1.0 - r[..., 0, 0] + r[..., 1, 1] - r[..., 2, 2], 0.0)) / 2.0
    z = np.sqrt(np.maximum(1.0 - r[..., 0, 0] - r[..., 1, 1] + r[..., 2, 2], 0.0)) / 2.0
    d21 = r[..., 2, 1] - r[..., 1, 2]
    d02 = r[..., 0, 2] - r[..., 2, 0]
    d10 = r[..., 1, 0] - r[..., 0, 1]
    s01 = r[..., 0, 1] + r[..., 1, 0]
    s02 = r[..., 0, 2] + r[..., 2, 0]
    s12 = r[..., 1, 2] + r[..., 2, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        q0 = np.stack([w, d21 / (4 * w), d02 / (4 * w), d10 / (4 * w)], axis=-1)
        q1 = np.stack([d21 / (4 * x), x, s01 / (4 * x), s02 / (4 * x)], axis=-1)
        q2 = np.stack([d02 / (4 * y), s01 / (4 * y), y, s12 / (4 * y)], axis=-1)
        q3 = np.stack([d10 / (4 * z), s02 / (4 * z), s12 / (4 * z), z], axis=-1)
    q = np.select([k[..., None] == i for i in range(4)], [q0, q1, q2, q3])
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def _rotmat_from_quat(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4), (w, x, y, z) -> rotation matrices (..., 3, 3)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty((*q.shape[:-1], 3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def mj_quat_from_euler(euler: np.ndarray) -> np.ndarray:
    """ZYX Euler angles in NED/FRD (..., 3) [rad] -> MuJoCo body quaternion (..., 4), (w,x,y,z),
    the rotation body FLU -> MuJoCo world."""
    r = rotmat_from_euler(euler)
    return _quat_from_rotmat(r * FLIP[:, None] * FLIP[None, :])


def euler_from_mj_quat(quat: np.ndarray) -> np.ndarray:
    """MuJoCo body quaternion (..., 4), (w,x,y,z) -> ZYX Euler angles in NED/FRD (..., 3) [rad]."""
    r = _rotmat_from_quat(quat)
    return euler_from_rotmat(r * FLIP[:, None] * FLIP[None, :])


def rotmat_from_mj_quat(quat: np.ndarray) -> np.ndarray:
    """MuJoCo body quaternion (..., 4) -> rotation matrices body FRD -> world NED (..., 3, 3)."""
    return _rotmat_from_quat(quat) * FLIP[:, None] * FLIP[None, :]


def euler_rate_matrix(euler: np.ndarray) -> np.ndarray:
    """W(euler) with d(euler)/dt = W @ (p, q, r), shape (..., 3, 3) (eq. 1, last three rows).

    Singular at pitch = +-90 deg; callers keep |pitch| well below that (tilt limits).
    """
    e = np.asarray(euler, dtype=float)
    sr, cr = np.sin(e[..., 0]), np.cos(e[..., 0])
    tp, cp = np.tan(e[..., 1]), np.cos(e[..., 1])
    w = np.zeros((*e.shape[:-1], 3, 3))
    w[..., 0, 0] = 1.0
    w[..., 0, 1] = sr * tp
    w[..., 0, 2] = cr * tp
    w[..., 1, 1] = cr
    w[..., 1, 2] = -sr
    w[..., 2, 1] = sr / cp
    w[..., 2, 2] = cr / cp
    return w
