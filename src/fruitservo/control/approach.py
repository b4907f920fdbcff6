"""The ``fast`` method's approach speed: a time-optimal, jerk-limited profile to the goal depth (our addition).

The paper's log law (eq. 8), v_z = a ln(z - z* + 1), peaks near 140 mm/s and spends most of its
time crawling: from 340 mm it needs about 2.4 s of pure depth travel. ``fast`` keeps the
continuous method's structure (the stages, the blended depth, the converging lateral finish) and
replaces eq. 8 by the fastest approach the camera's Cartesian limits allow:

    remaining distance d = z - z_target, driven to 0 at rest under
    |v_z| <= v_max, |dv_z/dt| <= a_max, |d^2 v_z/dt^2| <= j_max,

with a gentle final stretch: the profile first aims at d = d_slow with v_z = v_slow, then covers
the last d_slow at no more than v_slow. A camera just short of the stretch and slower than v_slow
(after a wait, or where the depth estimate jumped) starts the stretch where it is: aimed at the
stretch's start, the time-optimal profile would first slow down, even back away from the fruit, to
gain a run-up to v_slow there. One that comes to the stretch faster than v_slow and still decelerating
(the depth reading jumped nearer) is slowed to v_slow on Ruckig's velocity profile, where it can still
stop by z* after it: aimed at rest with v_slow as its limit, Ruckig would first brake under the limit as
hard as the jerk allows, to a standstill and backwards. Ruckig computes the profile; it is recomputed every cycle
from the measured depth (which improves as the radius gives way to the laser) and the profile's
own speed and acceleration, so v_z never jumps even when the depth estimate does.

The approach also keeps the fruit in view: at a fixed lateral offset X the image offset
du = f X / z grows as z shrinks, so the profile's target is never nearer than the depth at which
the fruit's centre would reach ``margin`` pixels from the image border, z_view = z max(|du| /
(W/2 - margin), |dv| / (H/2 - margin)); it comes nearer as the lateral alignment closes du, dv.
Until the laser's spot can be on the fruit (e <= delta_n), the whole outline, not the centre only,
is kept inside the image (``|du| + r`` for ``|du|``): nearer, the fruit would overfill the image with
no laser depth to go on, and be lost. Where the arm damps its motion (eq. 16), the lateral alignment
falls behind the approach, and the approach then waits for it there.
"""

from __future__ import annotations

import math

from ruckig import ControlInterface, InputParameter, Result, Ruckig, RuckigError, Trajectory

from fruitservo.config import FastParams

SPEED_EPS = 1e-6  # m/s: speeds closer than this count as equal
SETTLED_RESUME = 2.0  # once settled, the profile drives again only past this many times the settling band


def view_keeping_depth(du_px: float, dv_px: float, z_m: float, half_width_px: float, half_height_px: float,
                       margin_px: float, r_px: float = 0.0) -> float:
    """The nearest depth at which the fruit seen at (du, dv) px and depth ``z_m`` stays ``margin_px`` inside the image,
    m: its centre, or with ``r_px`` its whole outline (offset and radius both grow as 1 / z)."""
    room_u, room_v = max(half_width_px - margin_px, 1.0), max(half_height_px - margin_px, 1.0)
    if not math.isfinite(du_px + dv_px + r_px):
        return 0.0
    return z_m * max((abs(du_px) + r_px) / room_u, (abs(dv_px) + r_px) / room_v)


def stopping_distance(v_m_s: float, accel_m_s2: float, jerk_m_s3: float) -> float:
    """How far a camera at ``v_m_s`` and no acceleration travels to rest under the acceleration and jerk limits, m: the
    braking is symmetric in time, so its mean speed is v / 2, over T = 2 sqrt(v / j) where the acceleration limit is not
    reached (v j <= a^2) and T = v / a + a / j where it is."""
    v = max(v_m_s, 0.0)
    duration = 2.0 * math.sqrt(v / jerk_m_s3) if v * jerk_m_s3 <= accel_m_s2**2 else v / accel_m_s2 + accel_m_s2 / jerk_m_s3
    return 0.5 * v * duration


class ApproachProfile:
    """Online time-optimal approach speed, with its state (the last speed and acceleration it gave)."""

    def __init__(self, limits: FastParams, settle_m: float) -> None:
        """``settle_m``: this close to the target the profile brakes to rest rather than chase the depth's noise."""
        self.limits, self.settle_m = limits, settle_m
        self._ruckig, self._trajectory = Ruckig(1), Trajectory(1)
        self._input, self._stop, self._slow = InputParameter(1), InputParameter(1), InputParameter(1)
        for inp in (self._stop, self._slow):  # speed targets only, no position
            inp.control_interface = ControlInterface.Velocity
            inp.current_position = [0.0]
        for inp in (self._input, self._stop, self._slow):
            inp.max_velocity = [limits.speed_m_s]
            inp.max_acceleration = [limits.accel_m_s2]
            inp.max_jerk = [limits.jerk_m_s3]
            inp.target_velocity, inp.target_acceleration = [0.0], [0.0]
        self.reset()

    def reset(self) -> None:
        """At rest."""
        self.v_m_s, self.a_m_s2 = 0.0, 0.0
        self.settled = False  # inside the settling band, and not since out of SETTLED_RESUME times it

    def speed(self, remaining_m: float, dt_s: float, final: bool, joint_share: tuple[float, float] = (0.0, 0.0),
              settle_m: float | None = None) -> float:
        """Approach speed v_z for the cycle, ``dt_s`` on along the profile from ``remaining_m`` = z - z_target.

        ``final``: the target is the goal depth z*, and the last ``final_stretch_m`` is taken slowly;
        otherwise (a depth to wait at) the profile goes straight to rest there. ``joint_share``: the
        largest share of a joint's speed limit that 1 m/s of approach takes in the present pose, and of
        its acceleration limit that 1 m/s^2 takes; the profile's speed and acceleration limits are cut to
        what the joints can follow, each by its own share. ``settle_m``:
        this cycle's settling band, where wider than the one the profile was made with.
        """
        lim, inp = self.limits, self._input
        band = max(self.settle_m, settle_m or 0.0)
        self.settled = abs(remaining_m) <= (SETTLED_RESUME if self.settled else 1.0) * band
        if self.settled:
            return self.brake(dt_s)
        speed_share, accel_share = joint_share
        speed = min(lim.speed_m_s, 1.0 / speed_share) if speed_share > 0.0 else lim.speed_m_s
        accel = min(lim.accel_m_s2, 1.0 / accel_share) if accel_share > 0.0 else lim.accel_m_s2
        final_speed = min(lim.final_speed_m_s, speed)
        # The profile runs on p = -d, moving towards 0 (so that v_z = dp/dt).
        inp.current_position = [-remaining_m]
        inp.max_acceleration = [accel]
        if final and remaining_m > lim.final_stretch_m:  # to the final stretch, arriving at its speed
            inp.target_position, inp.target_velocity, inp.max_velocity = [-lim.final_stretch_m], [final_speed], [speed]
            if self._calculate(inp) and self._runs_up_to_the_stretch(final_speed):
                return self._sample(dt_s)
            # too near the stretch to gain anything by aiming at its start: the final stretch starts here
        if final and self.v_m_s > final_speed + SPEED_EPS and self._slows_in_time(final_speed, accel, remaining_m):
            return self._sample(dt_s)
        inp.target_position, inp.target_velocity = [0.0], [0.0]
        inp.max_velocity = [final_speed if final else speed]
        return self._advance(inp, dt_s)

    def brake(self, dt_s: float) -> float:
        """No depth to approach on this cycle: slow towards rest inside the same limits, m/s."""
        return self._advance(self._stop, dt_s)

    def _advance(self, inp: InputParameter, dt_s: float) -> float:
        if not self._calculate(inp):  # not expected inside the limits: stop the approach
            self.reset()
            return 0.0
        return self._sample(dt_s)

    def _slows_in_time(self, final_speed: float, accel: float, remaining_m: float) -> bool:
        """Whether the camera, come into the final stretch faster than its speed, can slow to it and still stop by the
        goal; if so the profile just calculated is that slowing down. (Aimed at rest with the stretch's speed as its
        limit, the profile would first brake under the limit as hard as the jerk allows, down to a standstill and
        even backing away, before running up again.)"""
        slow = self._slow
        slow.target_velocity, slow.max_acceleration = [final_speed], [accel]
        if not self._calculate(slow):
            return False
        slowing_m = float(self._trajectory.at_time(self._trajectory.duration)[0][0])
        return slowing_m + stopping_distance(final_speed, accel, self.limits.jerk_m_s3) <= remaining_m

    def _runs_up_to_the_stretch(self, final_speed: float) -> bool:
        """Whether the profile just calculated (to the final stretch's start, at its speed) is worth taking: faster than
        the final speed somewhere before the stretch, and never slower on the way than both its start and its end (a
        camera just short of the stretch and slower than its speed would first slow down, even back away, to gain a
        run-up to it)."""
        v = self._trajectory.profiles[0][0].v  # the speed at each phase's ends: its extremes among them
        return max(v) > final_speed + SPEED_EPS and min(v) >= min(self.v_m_s, final_speed) - SPEED_EPS

    def _calculate(self, inp: InputParameter) -> bool:
        """The profile from the present speed and acceleration to ``inp``'s target; whether Ruckig found one."""
        inp.current_velocity = [self.v_m_s]
        inp.current_acceleration = [self.a_m_s2]
        try:
            result = self._ruckig.calculate(inp, self._trajectory)
        except RuckigError:
            result = Result.Error
        return result in (Result.Working, Result.Finished)

    def _sample(self, dt_s: float) -> float:
        """Step ``dt_s`` along the profile just calculated: its speed, m/s."""
        _, velocity, acceleration = self._trajectory.at_time(min(dt_s, self._trajectory.duration))
        self.v_m_s, self.a_m_s2 = float(velocity[0]), float(acceleration[0])
        return self.v_m_s
