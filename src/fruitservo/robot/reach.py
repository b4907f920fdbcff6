"""Can the arm reach the goal at all? Decided from the arm model before the pick moves.

The goal is the camera with the fruit's centre on its optical axis at z* in front of it: three
equations, p_cam(q) = (0, 0, z*) for the fruit's place in the camera frame, in six joints. A
damped Gauss-Newton search solves them inside the joint limits (less a margin), using the
equations' null space to stay as close to the start orientation as it can, from the start pose and
a few seeded perturbations of it (the configuration the servo moves in). A solution counts when the
orientation drift stays within the servo's bound and the arm is not stretched into its workspace
boundary (smallest singular value). When none is found near the start, seeded starts over the whole
joint range tell apart a goal out of reach from one the arm reaches only in another configuration
(another inverse-kinematics branch: elbow or wrist the other way), which a continuous servo
cannot switch to without passing a singular pose. A fruit farther from the arm's first joint than the chain's
offsets add up to (``Arm.reach_m``), plus z*, is refused before any search: no joint angles can place it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from fruitservo.control.dls import camera_sigma_min
from fruitservo.control.nullspace import null_space_projector, orientation_drift
from fruitservo.geometry import Array, skew
from fruitservo.robot.arm import Arm

IK_ITERATIONS = 300
IK_RESTARTS = 8            # seeded perturbations of the start pose tried after the start pose itself
IK_RESTART_SPREAD_RAD = 0.6
IK_GLOBAL_STARTS = 40      # seeded starts over the whole joint range, when none near the start succeeds
IK_TOLERANCE_M = 0.0005    # the fruit within this of its place in the camera frame
IK_STEP_RAD = 0.3          # largest joint step of one iteration
IK_ORIENTATION_GAIN = 0.2  # share of the drift the null-space step undoes per iteration
IK_STALL_ITERATIONS = 100  # a search whose residual has not fallen below IK_STALL_SHARE of its best in this many
IK_STALL_SHARE = 0.99      # iterations, and that holds no solution, gives up as one that ran out of iterations does
IK_DAMPING_M2 = 1e-6       # damping of the least-squares step (m^2): bounded near singular poses


@dataclass(frozen=True, slots=True)
class Reach:
    """The answer: reachable or not, why not, and the goal pose found (joint angles, rad)."""

    reachable: bool
    reason: str
    q_goal_rad: Array | None = None
    drift_rad: float = float("nan")
    elsewhere: bool = False  # not reachable from the start's configuration, but in another one


def goal_pose(
    arm: Arm, T_ee_cam: Array, q_start_rad: Array, fruit_base_m: Array, z_star_m: float, margin_rad: float,
    max_drift_rad: float, min_sigma: float, length_scale: float, restarts: bool = True,
) -> Reach:
    """Joint angles that put ``fruit_base_m`` at (0, 0, z*) in the camera frame, or why none does. Without
    ``restarts`` only the search from the start pose runs (one search of at most IK_ITERATIONS steps: what a servo can
    afford in a cycle while the arm moves); a goal it does not find may still be found from the other starts."""
    lim = arm.limits
    lo, hi = lim.q_min_rad + margin_rad, lim.q_max_rad - margin_rad
    q0 = np.asarray(q_start_rad, dtype=float)
    T0 = arm.T_base_ee(q0) @ T_ee_cam
    if not np.all(np.isfinite(fruit_base_m)):
        return Reach(False, f"the fruit's place {np.asarray(fruit_base_m).tolist()} is not finite: no arm reaches it")
    shoulder_m, reach_m = arm.reach_m(T_ee_cam[:3, 3])
    beyond = float(np.linalg.norm(fruit_base_m - shoulder_m)) - z_star_m
    if beyond > reach_m:  # no search can succeed (most of a campaign's searching went into fruit this far off)
        return Reach(False, f"the camera would be {beyond:.3f} m from the arm's first joint, which it never comes "
                            f"farther from than {reach_m:.3f} m: no joint angles put the fruit on the optical axis at z*")
    R_start = T0[:3, :3]
    rng = np.random.default_rng(0)  # the same seeds for every call: the decision is repeatable
    near = [q0] + [np.clip(q0 + rng.uniform(-1, 1, q0.size) * IK_RESTART_SPREAD_RAD, lo, hi)
                   for _ in range(IK_RESTARTS if restarts else 0)]
    found = _first_goal(arm, T_ee_cam, near, fruit_base_m, z_star_m, lo, hi, R_start, max_drift_rad, min_sigma, length_scale)
    if found.reachable or not restarts:
        return found
    anywhere = [rng.uniform(lo, hi) for _ in range(IK_GLOBAL_STARTS)]
    other = _first_goal(arm, T_ee_cam, anywhere, fruit_base_m, z_star_m, lo, hi, R_start, max_drift_rad, min_sigma,
                        length_scale)
    if other.reachable:
        return Reach(False, "the goal is reached only in another arm configuration (another inverse-kinematics "
                            "branch), which the servo cannot switch to on its way", other.q_goal_rad, other.drift_rad,
                     elsewhere=True)
    return found


def _first_goal(arm: Arm, T_ee_cam: Array, starts: list[Array], fruit_base_m: Array, z_star_m: float, lo: Array,
                hi: Array, R_start: Array, max_drift_rad: float, min_sigma: float, length_scale: float) -> Reach:
    """The first allowed goal pose found from ``starts``, else the reason the last solution failed."""
    best = Reach(False, "no joint angles inside the limits put the fruit on the optical axis at z*")
    for start in starts:
        q = _solve(arm, T_ee_cam, np.clip(start, lo, hi), fruit_base_m, np.array([0.0, 0.0, z_star_m]), lo, hi, R_start,
                   max_drift_rad)
        if q is None:
            continue
        T = arm.T_base_ee(q) @ T_ee_cam
        drift = float(np.linalg.norm(orientation_drift(R_start, T[:3, :3])))
        sigma = camera_sigma_min(arm, T_ee_cam[:3, 3], q, length_scale)
        if drift > max_drift_rad:
            best = Reach(False, f"the goal needs the camera turned {np.degrees(drift):.0f} deg from its start "
                                f"(allowed {np.degrees(max_drift_rad):.0f})", q, drift)
        elif sigma < min_sigma:
            best = Reach(False, f"the goal is at the edge of the arm's reach (smallest singular value {sigma:.3f})", q, drift)
        else:
            return Reach(True, "", q, drift)
    return best


def view_pose(arm: Arm, T_ee_cam: Array, q_starts: list[Array], near_m: Array, far_m: Array, standoff_m: float,
              R_ref: Array, margin_rad: float, min_sigma: float, length_scale: float) -> Reach:
    """Joint angles that put the camera on the line from ``far_m`` through ``near_m`` (base frame, m), looking
    along it, ``standoff_m`` short of ``near_m``: whatever its depth on that line of sight, the fruit is then
    straight ahead. The roll about the line is left to the null space, which draws it towards ``R_ref``.
    The search starts from each of ``q_starts`` in turn."""
    lim = arm.limits
    lo, hi = lim.q_min_rad + margin_rad, lim.q_max_rad - margin_rad
    points = np.array([near_m, far_m], dtype=float)
    if not np.all(np.isfinite(points)):
        return Reach(False, "the line of sight is not finite")
    targets = np.array([[0.0, 0.0, standoff_m], [0.0, 0.0, 0.0]])
    best = Reach(False, "no joint angles inside the limits look along the line of sight at the standoff")
    for start in q_starts:
        # five equations: the near point at (0, 0, standoff), the far one anywhere on the optical axis
        q = _solve(arm, T_ee_cam, np.clip(start, lo, hi), points, targets, lo, hi, R_ref, 0.0, rows=np.arange(5))
        if q is None or _seen_from(arm, T_ee_cam, q, far_m)[2] <= standoff_m:
            continue
        sigma = camera_sigma_min(arm, T_ee_cam[:3, 3], q, length_scale)
        if sigma >= min_sigma:
            return Reach(True, "", q)
        best = Reach(False, f"the viewing pose is at the edge of the arm's reach (smallest singular value {sigma:.3f})", q)
    return best


def _seen_from(arm: Arm, T_ee_cam: Array, q: Array, point_base_m: Array) -> Array:
    """A point of the base frame in the camera frame at joint angles ``q``, m."""
    T = arm.T_base_ee(q) @ T_ee_cam
    return T[:3, :3].T @ (point_base_m - T[:3, 3])


def _solve(arm: Arm, T_ee_cam: Array, q: Array, points_base_m: Array, targets_cam_m: Array, lo: Array, hi: Array,
           R_start: Array, max_drift_rad: float, rows: Array | None = None) -> Array | None:
    """Damped Gauss-Newton on the feature equations (each point of ``points_base_m``, k x 3 or 3, at its
    place in ``targets_cam_m`` in the camera frame; only the coordinates ``rows`` of the stacked k x 3
    when given) while the null space turns the camera back towards ``R_start``: the first solution
    within ``max_drift_rad``, else the least-turned one found. A search that has found none and whose
    residual stopped falling (IK_STALL_ITERATIONS) ends there with None, as it would at IK_ITERATIONS:
    most searches from starts that cannot reach the goal run into a joint limit and stay there."""
    points, targets = np.atleast_2d(points_base_m), np.atleast_2d(targets_cam_m)
    rows = np.arange(points.size) if rows is None else rows
    best, best_drift = None, np.inf
    damping = IK_DAMPING_M2 * np.eye(rows.size)
    stall = _StallWatch(IK_STALL_ITERATIONS)
    for _ in range(IK_ITERATIONS):
        T_ee, J = arm.kinematics(q, T_ee_cam[:3, 3])
        T = T_ee @ T_ee_cam
        R, p = T[:3, :3], T[:3, 3]
        seen = (points - p) @ R  # each point in the camera frame (rows R^T (x - p))
        residual = (seen - targets).ravel()[rows]
        drift = orientation_drift(R_start, R)
        error = float(np.abs(residual).max())
        if stall.stalled(error, IK_STALL_SHARE) and best is None:
            return None  # no nearer in the last IK_STALL_ITERATIONS: held at a limit or out of reach from here
        if error < IK_TOLERANCE_M:
            angle = float(np.linalg.norm(drift))
            if angle <= max_drift_rad:
                return q
            if angle < best_drift - 1e-4:
                best, best_drift = q, angle
            elif best is not None:
                return best  # converged and turning back no further
        Rt, J_w = R.T, J[3:]
        Rt_J_v = Rt @ J[:3]
        # d(points in the camera frame)/dq, one block of rows per point
        A = (skew(seen[0]) @ Rt @ J_w - Rt_J_v if len(seen) == 1
             else np.vstack([skew(x) @ Rt @ J_w - Rt_J_v for x in seen]))[rows]
        step = A.T @ np.linalg.solve(A @ A.T + damping, -residual)
        step = step - IK_ORIENTATION_GAIN * (null_space_projector(A) @ (J_w.T @ drift))
        largest = float(np.abs(step).max())
        if largest > IK_STEP_RAD:
            step *= IK_STEP_RAD / largest
        q = np.minimum(np.maximum(q + step, lo), hi)
    return best


class _StallWatch:
    """Whether a search's residual has stopped falling: the smallest of the last ``window`` residuals is more than
    ``share`` of the smallest before them (kept as running minima: a search runs hundreds of iterations)."""

    def __init__(self, window: int) -> None:
        self._window: deque[tuple[int, float]] = deque()  # (iteration, residual), residuals rising from the left
        self._recent: deque[float] = deque()  # the last ``window`` residuals, in order
        self._size, self._before, self._count = window, math.inf, 0

    def stalled(self, error: float, share: float) -> bool:
        """Take this iteration's residual; whether the search has stalled (never within its first ``window``)."""
        self._recent.append(error)
        if len(self._recent) > self._size:
            self._before = min(self._before, self._recent.popleft())
        while self._window and self._window[-1][1] >= error:
            self._window.pop()
        self._window.append((self._count, error))
        if self._window[0][0] <= self._count - self._size:
            self._window.popleft()
        self._count += 1
        return self._count > self._size and self._window[0][1] > share * self._before


def pose_ik(arm: Arm, T_ee_cam: Array, T_base_cam: Array, starts: list[Array], margin_rad: float,
            min_sigma: float, length_scale: float) -> Array | None:
    """Joint angles that put the camera at the pose ``T_base_cam`` (position and orientation), each joint
    ``margin_rad`` inside its limits and off singular poses, searched from each of ``starts``; None if none."""
    import pinocchio as pin

    lim = arm.limits
    lo, hi = lim.q_min_rad + margin_rad, lim.q_max_rad - margin_rad
    for start in starts:
        q = np.clip(np.asarray(start, dtype=float), lo, hi)
        for _ in range(IK_ITERATIONS):
            T_ee, J = arm.kinematics(q, T_ee_cam[:3, 3])
            T = T_ee @ T_ee_cam
            error = np.concatenate([T_base_cam[:3, 3] - T[:3, 3], pin.log3(T_base_cam[:3, :3] @ T[:3, :3].T)])
            if np.linalg.norm(error[:3]) < IK_TOLERANCE_M and np.linalg.norm(error[3:]) < 1e-3:
                if camera_sigma_min(arm, T_ee_cam[:3, 3], q, length_scale) >= min_sigma:
                    return q
                break
            step = J.T @ np.linalg.solve(J @ J.T + IK_DAMPING_M2 * np.eye(6), error)
            largest = float(np.max(np.abs(step)))
            if largest > IK_STEP_RAD:
                step *= IK_STEP_RAD / largest
            q = np.clip(q + step, lo, hi)
    return None
