"""A jerk-limited joint move to a better viewing pose, for a pick the servo's own path cannot make (our addition).

Image-based servoing moves the camera along a nearly straight path from wherever it starts; from
some starts that path runs a wrist joint into its limit, or the goal exists only in another
inverse-kinematics branch that a continuous servo cannot switch to. A harvester then does what a
person would: it first moves the arm, in joint space, to a viewing pose from which the fruit is
straight ahead at a standoff, in the branch where the goal lies, and servoes from there.

The viewing pose is the goal pose found by the reachability check, backed off along its line of
sight: the camera sees the fruit (where its first sighting put it) on its optical axis at the
standoff, with the goal's orientation. The move is a time-optimal trajectory under the joints'
speed, acceleration and jerk limits, from the arm's current speed to rest (Ruckig); its speeds are
sent as they are (no position feedback, which would add jerk): where it ends a little off, the
servo that takes over from there does not mind.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, RuckigError, Synchronization, Trajectory

from fruitservo.geometry import Array

PACING_TRIES = 4  # a move is slowed at most this many times to bring the camera's speed inside its limit
PACING_MARGIN = 0.98  # each slowing aims this far under the limit (the peak between samples)


@dataclass(slots=True)
class JointMove:
    """A planned joint trajectory and how far along it the commands have got (s)."""

    trajectory: Trajectory
    elapsed_s: float = 0.0

    @property
    def duration_s(self) -> float:
        return float(self.trajectory.duration)

    def samples(self, step_s: float) -> Iterator[tuple[Array, Array]]:
        """Joint angles (rad) and speeds (rad/s) along the move, every ``step_s`` from its start to its end."""
        for t in np.linspace(0.0, self.duration_s, max(2, int(np.ceil(self.duration_s / step_s)) + 1)):
            position, velocity, _ = self.trajectory.at_time(float(t))
            yield np.asarray(position), np.asarray(velocity)

    @property
    def done(self) -> bool:
        return self.elapsed_s >= self.duration_s

    def next_command(self, dt_s: float, lead_s: float) -> tuple[Array, Array]:
        """The next cycle's joint speed (rad/s) and its rate (rad/s^2), ``dt_s`` further along: the
        trajectory's when the command acts, ``lead_s`` later."""
        _, velocity, acceleration = self.trajectory.at_time(min(self.duration_s, self.elapsed_s + lead_s))
        self.elapsed_s += dt_s
        return np.asarray(velocity), np.asarray(acceleration)


def plan_joint_move(q_rad: Array, qd_rad_s: Array, qdd_rad_s2: Array, q_target_rad: Array, qd_max_rad_s: Array,
                    accel_rad_s2: float, jerk_rad_s3: float, straight: bool = False) -> JointMove | None:
    """Time-optimal move from (q, qd, qdd) to rest at ``q_target_rad``; None if Ruckig finds none. ``straight``:
    phase-synchronized, so that a move from rest runs along the straight joint-space line (a path planned and
    checked as straight segments is the path driven)."""
    n = q_rad.size
    inp = InputParameter(n)
    if straight:
        inp.synchronization = Synchronization.Phase
    inp.current_position = list(q_rad)
    inp.current_velocity = list(np.clip(qd_rad_s, -qd_max_rad_s, qd_max_rad_s))
    inp.current_acceleration = list(np.clip(qdd_rad_s2, -accel_rad_s2, accel_rad_s2))
    inp.target_position = list(q_target_rad)
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = list(qd_max_rad_s)
    inp.max_acceleration = [accel_rad_s2] * n
    inp.max_jerk = [jerk_rad_s3] * n
    trajectory = Trajectory(n)
    try:
        if Ruckig(n).calculate(inp, trajectory) not in (Result.Working, Result.Finished):
            return None
    except RuckigError:  # input Ruckig refuses (a limit of zero, a non-finite value)
        return None
    return JointMove(trajectory)


def paced_joint_move(q_rad: Array, qd_rad_s: Array, qdd_rad_s2: Array, q_target_rad: Array, qd_max_rad_s: Array,
                     accel_rad_s2: float, jerk_rad_s3: float, camera_speed: Callable[[Array, Array], float],
                     limit_m_s: float, step_s: float, straight: bool = False) -> JointMove | None:
    """``plan_joint_move``, slowed until the camera's speed along it (``camera_speed(q, qd)``, m/s, sampled every
    ``step_s``) stays inside ``limit_m_s``; None if Ruckig finds no move, or none slow enough in PACING_TRIES.

    A joint move's limits say nothing of the camera's speed, which a long lever turns into metres a second.
    Scaling the speed, acceleration and jerk limits by k, k^2 and k^3 slows a move from rest k times along
    the same path (the time-optimal profile scales exactly), so k = limit / peak brings the peak inside.
    """
    scale = 1.0
    for _ in range(PACING_TRIES):
        move = plan_joint_move(q_rad, qd_rad_s, qdd_rad_s2, q_target_rad, scale * qd_max_rad_s, scale ** 2 * accel_rad_s2,
                               scale ** 3 * jerk_rad_s3, straight)
        if move is None:
            return None
        peak = max(camera_speed(q, qd) for q, qd in move.samples(step_s))
        if peak <= limit_m_s:
            return move
        scale *= PACING_MARGIN * limit_m_s / peak
    return None
