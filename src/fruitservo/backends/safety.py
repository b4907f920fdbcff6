"""The safety layer between ``Servo`` and any arm: defence in depth, independent of the servo's own checks.

Every cycle it takes the servo's joint-velocity command, the joint angles and the age of every
input, and returns the command the arm may execute:

- a watchdog on each input (image, range, joint state): one older than ``max_input_age_s`` makes
  the arm decelerate to zero; motion resumes (ramped) once all inputs are fresh again;
- an emergency stop that latches until ``reset``;
- joint position margins and a workspace box the camera may not leave (checked where the command
  would take it next period): both latch until ``reset``;
- speed and acceleration limits enforced on the output, and a non-finite command refused.

Every stop says why (``SafetyStatus.reasons``).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from fruitservo.config import FruitservoConfig
from fruitservo.control.dls import decelerate, limit_joint_velocity
from fruitservo.geometry import Array, T_from_xyz_rpy
from fruitservo.robot.arm import Arm


class Stop(enum.StrEnum):
    """Reasons the safety layer brings the arm to rest."""

    STALE_IMAGE = "stale image"
    STALE_RANGE = "stale range"
    STALE_JOINTS = "stale joint state"
    ESTOP = "emergency stop"
    JOINT_MARGIN = "joint position margin"
    WORKSPACE = "camera leaving the workspace"
    NON_FINITE = "non-finite command or joint state"


LATCHING = frozenset({Stop.ESTOP, Stop.JOINT_MARGIN, Stop.WORKSPACE, Stop.NON_FINITE})


@dataclass(frozen=True, slots=True, kw_only=True)
class SafetyParams:
    """Watchdog ages (s), joint margin (rad) and the camera's allowed box in the base frame (m)."""

    max_input_age_s: float = 0.1
    joint_margin_rad: float = 0.05
    workspace_min_m: tuple[float, float, float] = (-0.8, -0.8, 0.02)
    workspace_max_m: tuple[float, float, float] = (0.8, 0.8, 1.2)
    watch_range: bool = True  # the laser may be switched off for tests of the image path alone


@dataclass(frozen=True, slots=True)
class SafetyStatus:
    """What the layer did this cycle: the reasons it is stopping (empty when it passed the command)."""

    reasons: tuple[Stop, ...] = ()
    detail: str = ""
    latched: bool = False

    @property
    def ok(self) -> bool:
        """True when the servo's command went through (possibly limited)."""
        return not self.reasons


@dataclass(slots=True)
class _Latch:
    reasons: set[Stop] = field(default_factory=set)
    detail: str = ""


class SafetyLayer:
    """Filters every command on its way to the arm."""

    def __init__(self, arm: Arm, cfg: FruitservoConfig, params: SafetyParams | None = None) -> None:
        self.arm, self.cfg, self.params = arm, cfg, params or SafetyParams()
        self.T_ee_cam = T_from_xyz_rpy(cfg.hand_eye.xyz_m, cfg.hand_eye.rpy_rad)
        self._qd_max = arm.limits.qd_max_rad_s * cfg.limits.joint_speed_fraction
        self._qd = np.zeros(arm.n_joints)
        self._latch = _Latch()

    def estop(self, why: str = "operator") -> None:
        """Latch an emergency stop: the arm decelerates to rest and stays there until ``reset``."""
        self._latch.reasons.add(Stop.ESTOP)
        self._latch.detail = f"emergency stop: {why}"

    @property
    def latched(self) -> str:
        """The latched stops, comma-separated ('' when none): they hold until ``reset``."""
        return ", ".join(sorted(self._latch.reasons))

    def reset(self) -> None:
        """Clear latched stops (the operator has checked the arm)."""
        self._latch = _Latch()

    @property
    def output(self) -> Array:
        """The last command sent to the arm, rad/s."""
        return self._qd.copy()

    def filter(
        self, qd_wanted: Array, q_rad: Array, now_s: float, image_stamp_s: float, range_stamp_s: float,
        joints_stamp_s: float,
    ) -> tuple[Array, SafetyStatus]:
        """The command the arm may execute now, and why it differs from the servo's if it does."""
        p, dt = self.params, self.cfg.control.period_s
        accel = self.cfg.limits.joint_accel_rad_s2
        q = np.asarray(q_rad, dtype=float)
        wanted = np.asarray(qd_wanted, dtype=float)
        if not (np.all(np.isfinite(wanted)) and np.all(np.isfinite(q)) and q.shape == self._qd.shape):
            self._trip(Stop.NON_FINITE, "a non-finite command or joint angle reached the safety layer")
        else:
            self._check_position(q, wanted, dt)
        stale = []
        for stop, stamp, watched in ((Stop.STALE_IMAGE, image_stamp_s, True), (Stop.STALE_RANGE, range_stamp_s, p.watch_range),
                                     (Stop.STALE_JOINTS, joints_stamp_s, True)):
            age = now_s - stamp
            if watched and not age <= p.max_input_age_s:
                stale.append((stop, age))
        reasons = tuple(sorted(self._latch.reasons)) + tuple(s for s, _ in stale)
        if reasons:
            detail = "; ".join(filter(None, [self._latch.detail] + [f"{s}: {a:.3f} s old" for s, a in stale]))
            self._qd = decelerate(self._qd, accel, dt)
            return self._qd.copy(), SafetyStatus(reasons, detail, bool(self._latch.reasons))
        self._qd = limit_joint_velocity(wanted, self._qd, self._qd_max, accel, dt)
        return self._qd.copy(), SafetyStatus()

    def _trip(self, stop: Stop, detail: str) -> None:
        if stop not in self._latch.reasons:
            self._latch.reasons.add(stop)
            self._latch.detail = "; ".join(filter(None, [self._latch.detail, detail]))

    def _check_position(self, q: Array, wanted: Array, dt: float) -> None:
        """Joint margins on the braking distance, and the camera's place after the next period."""
        lim, margin = self.arm.limits, self.params.joint_margin_rad
        accel = self.cfg.limits.joint_accel_rad_s2
        stop_at = q + np.sign(self._qd) * self._qd**2 / (2.0 * accel)
        bad = np.flatnonzero((stop_at < lim.q_min_rad + margin) | (stop_at > lim.q_max_rad - margin))
        if bad.size:
            self._trip(Stop.JOINT_MARGIN, f"{self.arm.joint_names[bad[0]]} at {q[bad[0]]:.3f} rad would stop "
                                          f"within {margin:g} rad of its limit")
        p_next = (self.arm.T_base_ee(q + wanted * dt) @ self.T_ee_cam)[:3, 3]
        low, high = np.array(self.params.workspace_min_m), np.array(self.params.workspace_max_m)
        if np.any(p_next < low) or np.any(p_next > high):
            self._trip(Stop.WORKSPACE, f"the camera would reach {np.round(p_next, 3).tolist()} m, outside "
                                       f"{list(low)} - {list(high)} m")


def never() -> float:
    """A stamp older than any watchdog (for inputs never received)."""
    return -math.inf
