"""Frames: NED/FRD <-> MuJoCo z-up, ZYX Euler conversions, the Euler-rate matrix."""

import numpy as np
import pytest

from quadsmc_gym import frames

RNG = np.random.default_rng(7)
EULER = RNG.uniform(-1, 1, (500, 3)) * np.array([np.pi * 0.95, np.pi / 2 * 0.95, np.pi * 0.95])


def test_vector_flip_is_an_involution_and_proper_rotation():
    v = RNG.normal(size=(10, 3))
    np.testing.assert_array_equal(frames.mj_to_ned(frames.ned_to_mj(v)), v)
    assert np.prod(frames.FLIP) == 1.0  # det = +1: a rotation, not a reflection
    # NED "down" is MuJoCo "-z"; NED north is MuJoCo +x; NED east is MuJoCo -y (y is west)
    np.testing.assert_array_equal(frames.ned_to_mj([0, 0, 1]), [0, 0, -1])
    np.testing.assert_array_equal(frames.ned_to_mj([0, 1, 0]), [0, -1, 0])


def test_euler_rotmat_round_trip():
    np.testing.assert_allclose(frames.euler_from_rotmat(frames.rotmat_from_euler(EULER)), EULER,
                               atol=1e-12)


def test_rotmat_is_zyx():
    e = np.array([0.3, -0.2, 1.1])

    def rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    np.testing.assert_allclose(frames.rotmat_from_euler(e), rz(e[2]) @ ry(e[1]) @ rx(e[0]),
                               atol=1e-15)


def test_mj_quat_round_trip():
    q = frames.mj_quat_from_euler(EULER)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(frames.euler_from_mj_quat(q), EULER, atol=1e-10)


def test_mj_quat_against_mujoco():
    mujoco = pytest.importorskip("mujoco")
    # A NED yaw of +90 deg (nose east) is a MuJoCo rotation of -90 deg about z (y is west).
    q = frames.mj_quat_from_euler(np.array([0.0, 0.0, np.pi / 2]))
    expected = np.zeros(4)
    mujoco.mju_axisAngle2Quat(expected, np.array([0.0, 0.0, 1.0]), -np.pi / 2)
    np.testing.assert_allclose(q, expected, atol=1e-12)
    # MuJoCo's own rotation of a body vector must equal ours after the frame flip.
    for e in EULER[:20]:
        qm = frames.mj_quat_from_euler(e)
        body_flu = np.array([0.3, -0.5, 0.8])
        world_mj = np.zeros(3)
        mujoco.mju_rotVecQuat(world_mj, body_flu, qm)
        world_ned = frames.rotmat_from_euler(e) @ frames.mj_to_ned(body_flu)
        np.testing.assert_allclose(frames.mj_to_ned(world_mj), world_ned, atol=1e-12)


def test_euler_rate_matrix_against_finite_differences():
    # Integrate body rates for a small dt with the exact rotation and compare d(euler)/dt.
    e = np.array([0.2, -0.3, 0.5])
    w = np.array([0.4, -0.7, 0.9])
    dt = 1e-6
    r = frames.rotmat_from_euler(e)
    theta = np.linalg.norm(w) * dt
    k = w / np.linalg.norm(w)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    r_next = r @ (np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx)
    e_dot_fd = (frames.euler_from_rotmat(r_next) - e) / dt
    np.testing.assert_allclose(frames.euler_rate_matrix(e) @ w, e_dot_fd, rtol=1e-4, atol=1e-5)


def test_wrap_angle():
    np.testing.assert_allclose(frames.wrap_angle([np.pi, -np.pi, 3 * np.pi / 2, 0.1]),
                               [-np.pi, -np.pi, -np.pi / 2, 0.1])
