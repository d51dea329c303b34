"""sim_tasks.geometry: known values and round trips of every rotation, quaternion, heading, wrap and tilt."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim_tasks.geometry import (
    mat_to_quat,
    mean_angle,
    orthonormal,
    quat_to_mat,
    rot_x,
    rot_y,
    rot_z,
    slerp,
    tilt_of,
    to_heading,
    wrap_angle,
    yaw_of,
    yaw_quat,
)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return quat_to_mat(q / np.linalg.norm(q))


def test_elementary_rotations_turn_axes_the_right_way():
    a = np.pi / 2
    np.testing.assert_allclose(rot_x(a) @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(rot_y(a) @ [0, 0, 1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rot_z(a) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    for rot in (rot_x(0.3), rot_y(-1.1), rot_z(2.5)):
        np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(rot) == pytest.approx(1.0)


def test_yaw_of_reads_the_heading_of_rotations_about_z_and_ignores_pitch_and_roll():
    for angle in (-3.0, -0.5, 0.0, 1.2, 3.1):
        assert yaw_of(rot_z(angle)) == pytest.approx(angle)
        # a tilt about the body's own x axis leaves the x axis (the heading) where it is
        assert yaw_of(rot_z(angle) @ rot_x(0.4)) == pytest.approx(angle)
    assert yaw_of(rot_z(np.pi / 2) @ rot_y(0.3)) == pytest.approx(np.pi / 2)


def test_yaw_quat_matches_mujoco_and_rot_z():
    for angle in (-2.0, 0.0, 0.7, np.pi):
        q = yaw_quat(angle)
        assert np.linalg.norm(q) == pytest.approx(1.0)
        np.testing.assert_allclose(quat_to_mat(q), rot_z(angle), atol=1e-12)
        expected = np.empty(4)
        mujoco.mju_axisAngle2Quat(expected, np.array([0.0, 0.0, 1.0]), angle)
        np.testing.assert_allclose(q, expected, atol=1e-12)


def test_wrap_angle_and_mean_angle():
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)
    assert wrap_angle(-3 * np.pi / 2) == pytest.approx(np.pi / 2)
    assert wrap_angle(2 * np.pi + 0.25) == pytest.approx(0.25)
    for a in np.linspace(-10, 10, 41):
        w = wrap_angle(a)
        assert -np.pi < w <= np.pi and np.isclose(np.cos(w), np.cos(a)) and np.isclose(np.sin(w), np.sin(a))
    # the circular mean across the +-pi seam is pi, not 0
    assert abs(mean_angle(np.pi - 0.1, -np.pi + 0.1)) == pytest.approx(np.pi)
    assert mean_angle(0.2, 0.6) == pytest.approx(0.4)
    assert mean_angle(1.0) == pytest.approx(1.0)


def test_tilt_of_matrix_and_axis():
    assert tilt_of(np.eye(3)) == 0.0
    assert tilt_of(rot_x(0.3)) == pytest.approx(0.3)
    assert tilt_of(rot_z(1.0) @ rot_y(-0.8)) == pytest.approx(0.8)  # heading does not tilt
    assert tilt_of(rot_x(np.pi)) == pytest.approx(np.pi)
    assert tilt_of(np.array([0.0, 0.0, 1.0])) == 0.0
    assert tilt_of(np.array([1.0, 0.0, 0.0])) == pytest.approx(np.pi / 2)
    # a slightly denormalized axis must not make arccos return NaN
    assert tilt_of(np.array([0.0, 0.0, 1.0 + 1e-12])) == 0.0


def test_to_heading_is_the_inverse_heading_rotation():
    v = np.array([1.0, 2.0])
    for yaw in (-1.0, 0.0, 0.5, 2.8):
        np.testing.assert_allclose(to_heading(v, yaw), rot_z(-yaw)[:2, :2] @ v, atol=1e-12)
    np.testing.assert_allclose(to_heading(np.array([0.0, 1.0]), np.pi / 2), [1.0, 0.0], atol=1e-12)


def test_quaternion_matrix_round_trips():
    rng = np.random.default_rng(0)
    for _ in range(20):
        rot = _random_rotation(rng)
        q = mat_to_quat(rot)
        assert np.linalg.norm(q) == pytest.approx(1.0)
        np.testing.assert_allclose(quat_to_mat(q), rot, atol=1e-12)
    np.testing.assert_allclose(mat_to_quat(np.eye(3)), [1, 0, 0, 0], atol=1e-12)
    # wxyz: a half turn about z is (0, 0, 0, +-1)
    np.testing.assert_allclose(np.abs(mat_to_quat(rot_z(np.pi))), [0, 0, 0, 1], atol=1e-12)


def test_slerp_end_points_midpoint_and_short_way():
    q0, q1 = yaw_quat(0.0), yaw_quat(1.0)
    np.testing.assert_allclose(slerp(q0, q1, 0.0), q0, atol=1e-12)
    np.testing.assert_allclose(slerp(q0, q1, 1.0), q1, atol=1e-12)
    np.testing.assert_allclose(slerp(q0, q1, 0.25), yaw_quat(0.25), atol=1e-12)
    # -q1 is the same rotation: slerp takes the short way and lands on the same rotations
    np.testing.assert_allclose(quat_to_mat(slerp(q0, -q1, 0.5)), rot_z(0.5), atol=1e-12)
    # nearly equal quaternions take the normalized-lerp branch and stay unit
    q = slerp(q0, yaw_quat(1e-4), 0.5)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    np.testing.assert_allclose(quat_to_mat(q), rot_z(5e-5), atol=1e-9)


def test_orthonormal_projects_onto_rotations():
    rng = np.random.default_rng(1)
    rot = _random_rotation(rng)
    np.testing.assert_allclose(orthonormal(rot), rot, atol=1e-12)
    noisy = orthonormal(rot + 0.05 * rng.normal(size=(3, 3)))
    np.testing.assert_allclose(noisy @ noisy.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(noisy) == pytest.approx(1.0)
    assert np.linalg.norm(noisy - rot) < 0.2
    # a reflection comes back as a proper rotation
    assert np.linalg.det(orthonormal(np.diag([1.0, 1.0, -1.0]))) == pytest.approx(1.0)
