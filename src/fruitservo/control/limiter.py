"""Joint-velocity commands inside the arm's speed, acceleration and jerk limits (Ruckig's velocity interface).

Real arm controllers (and MoveIt Servo) bound jerk as well as speed and acceleration: a velocity
command that steps at full acceleration every cycle shakes the arm and the camera on it. Each
cycle the wanted joint velocity is first scaled, as a whole, inside the speed limits (the
direction of motion kept); then Ruckig computes the time-optimal, jerk-limited profile from the
command's present velocity and acceleration to it, phase-synchronized so that all joints change
along one straight line in velocity space (the direction of the change kept), and the command
is that profile one interval on. Braking is the same with a target of rest. The joints' travel
until they could be at rest, from where a command stands now, is read off the braking profile.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, RuckigError, Synchronization, Trajectory

from fruitservo.control.dls import limit_joint_velocity
from fruitservo.geometry import Array


@dataclass(slots=True)
class CommandState:
    """The command the arm is executing: joint velocity (rad/s) and its rate of change (rad/s^2)."""

    qd_rad_s: Array
    qdd_rad_s2: Array

    @classmethod
    def steady(cls, qd_rad_s: Array) -> CommandState:
        """A command held at ``qd_rad_s`` (no acceleration)."""
        return cls(qd_rad_s, np.zeros_like(qd_rad_s))


class JointLimiter:
    """Speed, acceleration and jerk limits on a stream of joint-velocity commands, with its state."""

    def __init__(self, qd_max_rad_s: Array, accel_rad_s2: float, jerk_rad_s3: float) -> None:
        self.qd_max = np.asarray(qd_max_rad_s, dtype=float)
        n = self.qd_max.size
        self.accel_rad_s2, self.jerk_rad_s3 = accel_rad_s2, jerk_rad_s3
        self._ruckig, self._trajectory = Ruckig(n), Trajectory(n)
        self._input = InputParameter(n)
        self._input.control_interface = ControlInterface.Velocity
        self._input.synchronization = Synchronization.Phase
        self._input.max_velocity = list(self.qd_max)
        self._input.max_acceleration = [accel_rad_s2] * n
        self._input.max_jerk = [jerk_rad_s3] * n
        self._input.current_position = [0.0] * n
        self._input.target_acceleration = [0.0] * n
        self._travel: tuple[CommandState, Array] | None = None
        self.reset()

    @property
    def qd_rad_s(self) -> Array:
        """The present command, rad/s (a copy)."""
        return self.state.qd_rad_s.copy()

    def reset(self) -> None:
        """At rest."""
        self.state = CommandState.steady(np.zeros(self.qd_max.size))
        self._before = self.state

    def undo(self) -> None:
        """Back to where the last step started."""
        self.state = self._before

    def retake(self, qd_wanted_rad_s: Array, dt_s: float) -> Array:
        """``step`` again from where the last step started, towards another wanted velocity, rad/s."""
        self.undo()
        return self.step(qd_wanted_rad_s, dt_s)

    def step(self, qd_wanted_rad_s: Array, dt_s: float) -> Array:
        """The command ``dt_s`` on, on the way to ``qd_wanted_rad_s`` (scaled inside the speed limits), rad/s."""
        wanted = np.asarray(qd_wanted_rad_s, dtype=float)
        ratio = float((np.abs(wanted) / self.qd_max).max())
        if ratio > 1.0:
            wanted = wanted / ratio
        return self._advance(wanted, dt_s)

    def brake(self, dt_s: float) -> Array:
        """One interval of braking towards rest, rad/s."""
        return self._advance(np.zeros_like(self.state.qd_rad_s), dt_s)

    def follow(self, qd_rad_s: Array, qdd_rad_s2: Array) -> Array:
        """Take a command planned elsewhere inside the same limits (a joint trajectory's sample), rad/s."""
        self.state = CommandState(np.asarray(qd_rad_s, dtype=float).copy(), np.asarray(qdd_rad_s2, dtype=float).copy())
        return self.qd_rad_s

    def stopping_travel(self) -> Array:
        """How far each joint still travels when braking starts now, rad (signed); kept for the state it was
        computed for (the servo asks before and after each step, and the state is replaced, never changed)."""
        state = self.state
        if self._travel is not None and self._travel[0] is state:
            return self._travel[1].copy()
        if not state.qd_rad_s.any() and not state.qdd_rad_s2.any():
            travel = np.zeros_like(state.qd_rad_s)
        elif (trajectory := self._profile(np.zeros_like(state.qd_rad_s))) is None:
            travel = state.qd_rad_s * np.abs(state.qd_rad_s) / (2.0 * self.accel_rad_s2)  # cannot happen inside the limits
        else:
            travel = np.asarray(trajectory.at_time(trajectory.duration)[0])
        self._travel = (state, travel)
        return travel.copy()

    def _advance(self, target: Array, dt_s: float) -> Array:
        self._before = self.state
        trajectory = self._profile(target)
        if trajectory is None:  # refused input (not expected from checked values): the acceleration limit alone
            qd = limit_joint_velocity(target, self.state.qd_rad_s, self.qd_max, self.accel_rad_s2, dt_s)
            self.state = CommandState.steady(qd)
            return self.qd_rad_s
        if dt_s >= trajectory.duration:  # arrived within the interval: exactly there (rest is all zeros)
            self.state = CommandState.steady(target.copy())
        else:
            _, velocity, acceleration = trajectory.at_time(dt_s)
            self.state = CommandState(np.asarray(velocity), np.asarray(acceleration))
        return self.qd_rad_s

    def _profile(self, target: Array) -> Trajectory | None:
        inp = self._input  # its position stays 0: the profile's position is the travel from now
        inp.current_velocity = self.state.qd_rad_s.tolist()
        inp.current_acceleration = self.state.qdd_rad_s2.tolist()
        inp.target_velocity = target.tolist()
        try:
            result = self._ruckig.calculate(inp, self._trajectory)
        except RuckigError:
            return None
        return self._trajectory if result in (Result.Working, Result.Finished) else None
