"""The freedom the task leaves: a secondary task in the null space of the image features (our addition).

The features s = [du, dv, z] fix three of the arm's six degrees of freedom. Their rates follow the
camera's full twist (v, w), in the camera frame, through the point-feature interaction matrix

    du' = -f/z v_x + du/z v_z + (du dv / f) w_x - (f + du^2 / f) w_y + dv w_z
    dv' = -f/z v_y + dv/z v_z + (f + dv^2 / f) w_x - (du dv / f) w_y - du w_z
    a'  =  v_z + (dv z / f) w_x - (du z / f) w_y            (the approach rate, -dz/dt)

and the twist follows the joints through the Jacobian, so A = L6 [R^T J_v; R^T J_w] maps joint
speeds to feature rates. Anything in the null space of A, P = I - A^+ A, leaves every feature rate
unchanged: it may rotate the camera about the line of sight or tilt it while it translates to keep
the fruit where it is. As in ViSP's secondary joint-limit-avoidance task
(``vpServo::secondaryTaskJointLimitAvoidance``), that freedom pushes the joints out of an
activation band next to their limits; a second term pulls the orientation back once it has drifted
further from the start than allowed.
"""

from __future__ import annotations

import math

import numpy as np

from fruitservo.geometry import Array

RANK_TOL = 1e-9  # singular values under this share of max(1, the largest) are rounding: a matrix's numerical rank
DRIFT_MARGIN_RAD = 0.01    # past the bound, turn back a little further than the bound itself
DRIFT_SOFT_BAND_RAD = 0.1  # the turning part of the secondary task fades out over this much before the bound


def feature_interaction(du_px: float, dv_px: float, z_m: float, f_px: float) -> Array:
    """3 x 6 interaction matrix of [du, dv, approach] for the camera twist [v; w] in the camera frame."""
    return np.array([
        [-f_px / z_m, 0.0, du_px / z_m, du_px * dv_px / f_px, -(f_px + du_px * du_px / f_px), dv_px],
        [0.0, -f_px / z_m, dv_px / z_m, f_px + dv_px * dv_px / f_px, -du_px * dv_px / f_px, -du_px],
        [0.0, 0.0, 1.0, dv_px * z_m / f_px, -du_px * z_m / f_px, 0.0],
    ])


def feature_jacobian(J_base: Array, R_base_cam: Array, du_px: float, dv_px: float, z_m: float, f_px: float) -> Array:
    """A = L6 T: joint speeds to feature rates (``J_base`` 6 x n at the camera point, linear rows first)."""
    twist = (R_base_cam.T @ J_base.reshape(2, 3, -1)).reshape(6, -1)  # linear and angular rows into the camera frame
    return feature_interaction(du_px, dv_px, z_m, f_px) @ twist


def null_space_projector(A: Array, rank_tol: float = RANK_TOL) -> Array:
    """P = I - A^+ A from the SVD (exact on the numerical null space, whatever damping the primary uses)."""
    _, s, Vt = np.linalg.svd(A)
    return _null_projector(Vt, _rank(s, rank_tol))


def _rank(s: Array, rank_tol: float = RANK_TOL) -> int:
    """How many of the singular values ``s`` (largest first) are more than rounding."""
    values = s.tolist()  # a handful of floats: plain arithmetic beats numpy's per-call overhead here
    if not values:
        return 0
    floor = rank_tol * max(1.0, values[0])
    return sum(1 for value in values if value > floor)


def _null_projector(Vt: Array, rank: int) -> Array:
    """I - V_r V_r^T, V_r the first ``rank`` right singular vectors (rows of ``Vt``): onto the null space."""
    V_range = Vt[:rank].T
    return np.eye(Vt.shape[1]) - V_range @ V_range.T


def joint_limit_gradient(q_rad: Array, q_min_rad: Array, q_max_rad: Array, band_rad: float) -> Array:
    """How far each joint has entered the band next to its limits, rad (negative below, positive above, else 0)."""
    entered = []
    for q, q_min, q_max in zip(q_rad.tolist(), q_min_rad.tolist(), q_max_rad.tolist()):  # six joints: plain floats
        low, high = q_min + band_rad, q_max - band_rad
        entered.append(q - low if q < low else q - high if q > high else 0.0)
    return np.array(entered)


def joints_to_lock(q_rad: Array, qd_rad_s: Array, q_min_rad: Array, q_max_rad: Array, accel_rad_s2: float,
                   zone_rad: float) -> Array:
    """Joints whose stop, braking from ``qd_rad_s`` now, would come within ``zone_rad`` of a limit they move towards."""
    locked = []
    for q, qd, q_min, q_max in zip(q_rad.tolist(), qd_rad_s.tolist(), q_min_rad.tolist(), q_max_rad.tolist()):
        stop_at = q + math.copysign(1.0, qd) * (qd * qd) / (2.0 * accel_rad_s2) if qd else q  # six joints: plain floats
        locked.append((qd < 0.0 and stop_at < q_min + zone_rad) or (qd > 0.0 and stop_at > q_max - zone_rad))
    return np.array(locked)


def prioritized_joint_velocity(A: Array, J_w: Array, feature_rate: Array, free: Array, damping: float) -> Array:
    """Joint speeds of the ``free`` joints (the others still) that give ``feature_rate``, and in what that
    leaves free turn the camera as little as possible, rad/s.

    Task priority (Siciliano and Slotine): first the features, A_f qd_f = s', damped by ``damping``
    (feature-rate units) where A_f loses rank; then, in A_f's null space P, J_w qd -> 0. Where the
    arm's Jacobian is full rank and every joint free, this is the joint speed of the twist
    (v, w = 0) that gives s'; near a wrist singularity, or with joints held, the orientation the
    paper holds fixed gives way before the features do.
    """
    out = np.zeros(A.shape[1])
    if np.count_nonzero(free) < A.shape[0]:
        return out
    rows = np.linalg.norm(A, axis=1)  # pixel and depth rows in different units: equilibrate them first
    rows[rows == 0.0] = 1.0
    A_f, J_f = A[:, free] / rows[:, None], J_w[:, free]
    U, s, Vt = np.linalg.svd(A_f, full_matrices=False)
    rank = _rank(s)
    qd_f = _damped_solve(U, s, Vt, rank, damping, feature_rate / rows)
    P = _null_projector(Vt, rank)
    U, s, Vt = np.linalg.svd(J_f @ P, full_matrices=False)
    qd_f = qd_f + P @ _damped_solve(U, s, Vt, _rank(s), damping, -(J_f @ qd_f))
    out[free] = qd_f
    return out


def _damped_solve(U: Array, s: Array, Vt: Array, rank: int, damping: float, b: Array) -> Array:
    """M^T (M M^T + (d s_max)^2 I)^-1 b for M = U diag(s) Vt, as V diag(s / (s^2 + (d s_max)^2)) U^T b over M's
    ``rank`` directions (the others are rounding: a matrix that is numerically zero, as J_f P where three free
    joints leave A_f no null space, gives nothing, not rounding blown up). ``d``: a share of M's largest singular
    value."""
    kept = s[:rank]
    lam2 = (damping * float(s[0])) ** 2 if rank else 0.0
    return Vt[:rank].T @ (kept / (kept * kept + lam2) * (U[:, :rank].T @ b))


def orientation_drift(R_start: Array, R_now: Array) -> Array:
    """Rotation from the start orientation to the current one as an axis-angle vector in the base frame, rad."""
    R = (R_now @ R_start.T).tolist()  # nine floats: plain arithmetic beats numpy's per-call overhead here
    angle = math.acos(min(1.0, max(-1.0, (R[0][0] + R[1][1] + R[2][2] - 1.0) / 2.0)))
    if angle < 1e-9:
        return np.zeros(3)
    scale = angle / (2.0 * math.sin(angle))
    return np.array([R[2][1] - R[1][2], R[0][2] - R[2][0], R[1][0] - R[0][1]]) * scale


def secondary_joint_velocity(
    A: Array, J_base: Array, q_rad: Array, q_min_rad: Array, q_max_rad: Array, drift_rad: Array,
    band_rad: float, gain_s: float, max_drift_rad: float, max_speed_rad_s: float,
    q_goal_rad: Array | None = None, goal_gain_s: float = 0.0,
) -> Array:
    """P z_limits, and at the drift bound P z_back instead, rad/s.

    z_limits = -gain (limit gradient) - goal_gain (q - q_goal) pushes the joints out of their bands
    and draws the redundancy towards a goal pose known to lie inside the limits (the one the
    reachability check found), so the arm does not take a branch that runs into a limit on the
    way. Once the orientation has
    drifted ``max_drift_rad`` from the start, a push that would turn the camera further is dropped
    and z_back = -gain J_w^T (drift beyond the bound) turns it back: the bound holds. Both act
    only inside the features' null space.
    """
    P = null_space_projector(A)
    z = -gain_s * joint_limit_gradient(q_rad, q_min_rad, q_max_rad, band_rad)
    if q_goal_rad is not None:
        z = z - goal_gain_s * (q_rad - q_goal_rad)
    qd = P @ z
    largest = float(np.abs(qd).max())
    if largest > max_speed_rad_s:
        qd *= max_speed_rad_s / largest
    angle = float(np.linalg.norm(drift_rad))
    room = max_drift_rad - angle
    if room < DRIFT_SOFT_BAND_RAD and angle > 0.0 and float((J_base[3:] @ qd) @ drift_rad) > 0.0:
        qd *= max(0.0, room) / DRIFT_SOFT_BAND_RAD  # slower and slower towards the bound, none past it
    if room < 0.0:
        qd = qd - gain_s * (P @ (J_base[3:].T @ (drift_rad * (DRIFT_MARGIN_RAD - room) / angle)))
    return qd
