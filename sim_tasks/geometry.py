"""Rotations, quaternions, headings, angle wraps and tilts: the one copy tasks, experts and embodiments use.

Conventions: rotation matrices are (3, 3) arrays whose columns are the body's axes in the world frame (as
MuJoCo's ``xmat`` reshaped); quaternions are wxyz (MuJoCo order); angles are radians; "heading" or "yaw"
is the direction of a body's x axis in the world xy plane, counterclockwise from world +x seen from above.
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = [
    "mat_to_quat",
    "mean_angle",
    "orthonormal",
    "quat_to_mat",
    "rot_x",
    "rot_y",
    "rot_z",
    "slerp",
    "tilt_of",
    "to_heading",
    "wrap_angle",
    "yaw_of",
    "yaw_quat",
]


def rot_x(angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the x axis."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the y axis."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the z axis (a change of heading)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of(mat: np.ndarray) -> float:
    """Heading of a rotation matrix: the angle of its x axis projected on the world xy plane."""
    return float(np.arctan2(mat[1, 0], mat[0, 0]))


def yaw_quat(angle: float) -> np.ndarray:
    """The quaternion (wxyz) of a rotation by ``angle`` about world z."""
    return np.array([np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)])


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped to (-pi, pi]."""
    return float(np.angle(np.exp(1j * angle)))


def mean_angle(*angles: float) -> float:
    """Circular mean of headings (the direction of the sum of their unit vectors), in (-pi, pi]."""
    return float(np.angle(sum(np.exp(1j * a) for a in angles)))


def tilt_of(rot: np.ndarray) -> float:
    """Angle between a body's z axis and world up (rad), from its rotation matrix or its z axis (3,)."""
    rot = np.asarray(rot)
    z = rot[2, 2] if rot.ndim == 2 else rot[2]
    return float(np.arccos(np.clip(z, -1.0, 1.0)))


def to_heading(vec: np.ndarray, yaw: float) -> np.ndarray:
    """A world xy (or xyz) vector expressed in the heading frame of ``yaw`` (x forward, y to the left; a z
    value, if given, is unchanged: the heading frame only turns about the vertical)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([c * vec[0] + s * vec[1], -s * vec[0] + c * vec[1], *vec[2:]])


def mat_to_quat(mat: np.ndarray) -> np.ndarray:
    """Unit quaternion (wxyz) of a rotation matrix."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.asarray(mat, dtype=np.float64).reshape(9))
    return quat


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion (wxyz)."""
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=np.float64))
    return mat.reshape(3, 3)


def slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (wxyz) at ``s`` in [0, 1], the short way round."""
    dot = float(np.dot(q0, q1))
    if dot < 0.0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        # nearly parallel: the sine ratio is ill-conditioned; a normalized lerp is exact to ~1e-7
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = np.arccos(dot)
    return (np.sin((1 - s) * theta) * q0 + np.sin(s * theta) * q1) / np.sin(theta)


def orthonormal(mat: np.ndarray) -> np.ndarray:
    """The rotation matrix nearest to ``mat`` (Frobenius norm; a reflection is turned into a rotation)."""
    u, _, vt = np.linalg.svd(mat)
    r = u @ vt
    return r if np.linalg.det(r) > 0 else u @ np.diag([1.0, 1.0, -1.0]) @ vt
