"""Joint velocities from a base-frame twist: dynamic damped least squares and joint limits.

Paper eq. 15-16. The Jacobian's length unit is explicit: its linear rows and
the twist's linear part are scaled by ``length_scale`` (1000 for mm) before the singular values
are compared with w0, because the paper's thresholds fit a Jacobian in mm per rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fruitservo.geometry import Array


def damping(sigma_min: float, lambda0: float, w0: float) -> float:
    """Dynamic damping lambda = lambda0 (1 - s_n / w0) inside the singular region, else 0 (eq. 16)."""
    if sigma_min >= w0:
        return 0.0
    return lambda0 * (1.0 - max(sigma_min, 0.0) / w0)


@dataclass(frozen=True, slots=True)
class DlsSolution:
    """Joint velocities (rad/s) with the smallest singular value and the damping used."""

    qd_rad_s: Array
    sigma_min: float
    lam: float


def dls_joint_velocity(J_base: Array, twist_base: Array, lambda0: float, w0: float, length_scale: float) -> DlsSolution:
    """qdot = (J^T J + lambda^2 I)^-1 J^T [v_B; w_B] with lambda from eq. 16 (paper eq. 15).

    ``J_base`` is 6 x n with linear rows first in m/rad; ``twist_base`` is [v (m/s), w (rad/s)].
    Computed through the SVD, qdot = V diag(s / (s^2 + lambda^2)) U^T x, which is the plain
    inverse (eq. 6) when lambda = 0 and stays bounded at an exact singularity.
    """
    return DampedJacobian(J_base, lambda0, w0, length_scale).solve(twist_base)


class DampedJacobian:
    """The SVD of one Jacobian and its eq. 16 damping, for solving eq. 15 for several twists at one cost."""

    __slots__ = ("_U", "_Vt", "_gains", "_length_scale", "sigma_min", "lam")

    def __init__(self, J_base: Array, lambda0: float, w0: float, length_scale: float) -> None:
        J = np.array(J_base, dtype=float)
        J[:3] *= length_scale
        self._U, s, self._Vt = np.linalg.svd(J, full_matrices=False)
        self._length_scale = length_scale
        values = s.tolist()  # six floats: plain arithmetic beats numpy's per-call overhead here
        self.sigma_min = values[-1]
        self.lam = lam = damping(self.sigma_min, lambda0, w0)
        gains = []
        for value in values:
            denominator = value * value + lam * lam
            gains.append(value / denominator if denominator > 0.0 else 0.0)  # a zero singular value gets gain 0
        self._gains = np.array(gains)

    def solve(self, twist_base: Array) -> DlsSolution:
        """Eq. 15's joint velocities for the twist [v (m/s), w (rad/s)] in the base frame."""
        x = np.array(twist_base, dtype=float)
        x[:3] *= self._length_scale
        qd = self._Vt.T @ (self._gains * (self._U.T @ x))
        return DlsSolution(qd, self.sigma_min, self.lam)


def camera_sigma_min(arm, p_ee_cam_m: Array, q_rad: Array, length_scale: float) -> float:
    """Smallest singular value of the arm's Jacobian at the camera point (flange frame), its linear rows
    in the Jacobian's length unit (eq. 16's s_n)."""
    J = np.array(arm.jacobian_base(q_rad, np.asarray(p_ee_cam_m, dtype=float)), dtype=float)
    J[:3] *= length_scale
    return float(np.linalg.svd(J, compute_uv=False)[-1])


def limit_joint_velocity(qd_wanted: Array, qd_previous: Array, qd_max: Array, accel_max: float, dt_s: float) -> Array:
    """Hold a joint-velocity command inside speed and acceleration limits (rad/s).

    First the whole vector is scaled to the speed limits (direction kept). Then the largest scale
    ``k`` in [0, 1] with ``|k qd - qd_previous| <= accel_max dt`` for every joint is used, which
    keeps the direction of motion. When no such ``k`` exists (reversing, or braking harder than
    allowed) the command moves from ``qd_previous`` towards the wanted one by the largest fraction
    of the change that the acceleration limit allows (the direction of the change is kept).
    """
    qd = [float(v) for v in qd_wanted]  # six joints: plain floats beat numpy's per-call overhead here
    prev = [float(v) for v in qd_previous]
    speed_ratio = max(abs(v) / m for v, m in zip(qd, qd_max))
    if speed_ratio > 1.0:
        qd = [v / speed_ratio for v in qd]
    step = accel_max * dt_s
    lo, hi = 0.0, 1.0
    for v, p in zip(qd, prev):
        if abs(v) <= 1e-12:  # a joint that barely moves only needs to be slow already
            if abs(p) > step:
                lo, hi = 1.0, 0.0
            continue
        # k v stays within step of p for k between these two bounds
        a, b = (p - step) / v, (p + step) / v
        lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
    if lo <= hi:
        return np.array(qd) * hi
    change = [v - p for v, p in zip(qd, prev)]
    largest = max(abs(c) for c in change)
    if largest <= step * (1.0 + 1e-9):  # within rounding of the limit: arrive exactly
        return np.array(qd)
    return np.array(prev) + (step / largest) * np.array(change)


def decelerate(qd_previous: Array, accel_max: float, dt_s: float) -> Array:
    """One step of braking towards rest inside the acceleration limit, along the current direction."""
    return limit_joint_velocity(np.zeros_like(qd_previous), qd_previous, np.full_like(qd_previous, np.inf), accel_max, dt_s)
