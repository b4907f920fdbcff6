"""SE(3) and SO(3) helpers in the monogram convention (``T_a_b``: frame b expressed in frame a)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[Any]  # a numpy array (float64 unless a name says otherwise: masks, images)


def rot_x(angle_rad: float) -> Array:
    """Rotation about x by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> Array:
    """Rotation about y by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> Array:
    """Rotation about z by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_matrix(rpy_rad: ArrayLike) -> Array:
    """URDF roll-pitch-yaw (fixed axes x, y, z) to a rotation matrix: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(a) for a in np.asarray(rpy_rad, dtype=float))
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def matrix_to_rpy(R: Array) -> Array:
    """Inverse of ``rpy_to_matrix``, (roll, pitch, yaw) in rad; pitch in [-pi/2, pi/2]."""
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    roll = np.arctan2(R[2, 1], R[2, 2])
    yaw = np.arctan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def make_T(R: Array, p_m: ArrayLike) -> Array:
    """Homogeneous 4 x 4 transform from a rotation and a translation (m)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(p_m, dtype=float)
    return T


def T_from_xyz_rpy(xyz_m: ArrayLike, rpy_rad: ArrayLike) -> Array:
    """Transform from URDF-style xyz (m) and rpy (rad)."""
    return make_T(rpy_to_matrix(rpy_rad), xyz_m)


def invert_T(T: Array) -> Array:
    """Inverse of a rigid transform: ``invert_T(T_a_b) = T_b_a``."""
    R, p = T[:3, :3], T[:3, 3]
    return make_T(R.T, -R.T @ p)


def transform_point(T_a_b: Array, p_b: ArrayLike) -> Array:
    """A point given in frame b, expressed in frame a (m)."""
    return T_a_b[:3, :3] @ np.asarray(p_b, dtype=float) + T_a_b[:3, 3]


def skew(w: ArrayLike) -> Array:
    """Cross-product matrix: ``skew(w) @ x == cross(w, x)``."""
    x, y, z = np.asarray(w, dtype=float).tolist()
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def distance_to_path(p: ArrayLike, path: ArrayLike) -> float:
    """Distance from the point ``p`` to the polyline through the rows of ``path`` (N x d, N >= 1, any dimension d; the
    points' unit): to a segment ``a``-``b``, ``distance_to_path(p, [a, b])``."""
    p, path = np.asarray(p, dtype=float), np.atleast_2d(np.asarray(path, dtype=float))
    if len(path) == 1:
        return float(np.linalg.norm(p - path[0]))
    a, ab = path[:-1], np.diff(path, axis=0)
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0.0, 1.0)
    return float(np.min(np.linalg.norm(p - (a + t[:, None] * ab), axis=1)))


def rot_about(axis: ArrayLike, angle_rad: float) -> Array:
    """Rotation by ``angle_rad`` about the unit vector ``axis`` (SO(3) exponential, Pinocchio's exp3)."""
    import pinocchio as pin

    return np.asarray(pin.exp3(np.asarray(axis, dtype=float) * angle_rad))


def tilted_about(axis: ArrayLike, tilt_rad: float, azimuths: int) -> list[Array]:
    """Rotations that tilt the unit vector ``axis`` by ``tilt_rad`` towards each of ``azimuths`` directions spread
    evenly around it (each about an axis at right angles to it)."""
    a = np.asarray(axis, dtype=float)
    u = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    return [rot_about(math.cos(phi) * u + math.sin(phi) * v, tilt_rad)
            for phi in np.linspace(0.0, 2.0 * math.pi, azimuths, endpoint=False)]
