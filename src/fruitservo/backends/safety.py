"""The safety layer between ``Servo`` and any arm: defence in depth, on a code path of its own.

Every cycle of the pick loop it is told what arrived (the stamp of each input, the image's
content digest), and it filters the servo's joint-velocity command into the one the arm may
execute:

- **stamps**: each input stream (image, range, joint state) keeps the newest stamp it accepted.
  A stamp ahead of the loop's clock by more than ``safety.future_tolerance_s`` is refused, and
  so is one not newer than the last (repeated or out of order). An input is as old as its newest
  accepted stamp: a driver that re-sends one frame with one stamp, or future-dated stamps, go
  stale like a dead one. A stale input brakes the arm until it is fresh again (not latched);
- **frozen camera**: the same image content for ``max_input_age_s`` while the arm moves (new
  stamps or not) latches a stop;
- **the command**: one of the wrong shape, or non-finite, latches a stop with its reason; so does
  a non-finite joint state;
- **joint limits and workspace**: the command is checked along the whole path the arm would take
  if it were held for one interval and then braked to rest by this layer: no joint may come within
  ``safety.joint_margin_rad`` of its hard limit and the camera may not leave the workspace box on
  the way. A command that fails is not sent: the arm brakes from the last one (whose braking path
  was checked the cycle before) and the stop latches;
- **the emergency stop** latches;
- speed and acceleration limits on the output, over the measured interval.

Latched stops clear only through ``reset``. Braking here keeps the direction of motion (all joints
reach rest together), so the braking path is a straight line in joint space and is checked at
points along it. None of this shares code with the servo's own limiter or limit check.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from fruitservo.config import FruitservoConfig
from fruitservo.geometry import Array
from fruitservo.robot.arm import Arm

PATH_STEP_RAD = 0.02  # the braking path is checked at points this far apart (largest joint), rad
STREAMS = ("image", "range", "joints")


class Stop(enum.StrEnum):
    """Reasons the safety layer brings the arm to rest."""

    STALE_IMAGE = "stale image"
    STALE_RANGE = "stale range"
    STALE_JOINTS = "stale joint state"
    FROZEN_CAMERA = "frozen camera"
    ESTOP = "emergency stop"
    JOINT_MARGIN = "joint position margin"
    WORKSPACE = "camera leaving the workspace"
    BAD_COMMAND = "command of the wrong shape"
    NON_FINITE = "non-finite command or joint state"


LATCHING = frozenset({Stop.FROZEN_CAMERA, Stop.ESTOP, Stop.JOINT_MARGIN, Stop.WORKSPACE, Stop.BAD_COMMAND,
                      Stop.NON_FINITE})
STALE = {"image": Stop.STALE_IMAGE, "range": Stop.STALE_RANGE, "joints": Stop.STALE_JOINTS}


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


class StreamWatch:
    """The stamps of one input stream: which are new, and how old the newest accepted one is."""

    def __init__(self, name: str, future_tolerance_s: float) -> None:
        self.name, self.future_tolerance_s = name, future_tolerance_s
        self.reset()

    def reset(self) -> None:
        """Nothing received yet (after a reset a source may restart its clock)."""
        self.stamp_s = -math.inf
        self.refused = ""  # why the last stamp offered was refused ('' when it was taken)

    def receive(self, stamp_s: float, now_s: float) -> bool:
        """True when ``stamp_s`` is a new, believable stamp (then it is the stream's newest); else False,
        with the reason in ``refused``."""
        if not math.isfinite(stamp_s):
            self.refused = f"{self.name} stamp {stamp_s!r} is not a finite time"
        elif stamp_s > now_s + self.future_tolerance_s:
            self.refused = f"{self.name} stamp {stamp_s - now_s:.3f} s ahead of the clock"
        elif stamp_s <= self.stamp_s:
            self.refused = (f"{self.name} stamp {stamp_s:.6f} s is not newer than the last one "
                            f"({self.stamp_s:.6f} s)")
        else:
            self.stamp_s, self.refused = stamp_s, ""
            return True
        return False

    def age_s(self, now_s: float) -> float:
        """Time since the newest accepted stamp, s (infinite before the first)."""
        return now_s - self.stamp_s


@dataclass(slots=True)
class _Latch:
    reasons: set[Stop] = field(default_factory=set)
    detail: str = ""


@dataclass(slots=True)
class _Content:
    """The image content last seen and since when (a frozen camera shows the same one)."""

    digest: int | None = None
    since_s: float = math.nan


class SafetyLayer:
    """Filters every command on its way to the arm; one per arm, for as long as the process runs."""

    def __init__(self, arm: Arm, cfg: FruitservoConfig) -> None:
        self.arm, self.params, self.period_s = arm, cfg.safety, cfg.control.period_s
        self.T_ee_cam = cfg.hand_eye.T_ee_cam
        self.accel_rad_s2 = cfg.limits.joint_accel_rad_s2
        self.qd_max = np.asarray(arm.limits.qd_max_rad_s, dtype=float) * cfg.limits.joint_speed_fraction
        self.streams = {name: StreamWatch(name, cfg.safety.future_tolerance_s) for name in STREAMS}
        self._qd = np.zeros(arm.n_joints)
        self._q: Array | None = None  # the last finite joint state
        self._t_s = math.nan          # when the last command was sent
        self._latch = _Latch()
        self._content = _Content()

    def estop(self, why: str = "operator") -> None:
        """Latch an emergency stop: the arm decelerates to rest and stays there until ``reset``."""
        self._trip(Stop.ESTOP, f"emergency stop: {why}")

    @property
    def latched(self) -> str:
        """The latched stops, comma-separated ('' when none): they hold until ``reset``."""
        return ", ".join(sorted(self._latch.reasons))

    def reset(self) -> None:
        """Clear latched stops and forget the streams' stamps (the operator has checked the arm)."""
        self._latch = _Latch()
        self._content = _Content()
        for stream in self.streams.values():
            stream.reset()

    @property
    def output(self) -> Array:
        """The last command sent to the arm, rad/s."""
        return self._qd.copy()

    def receive(self, stream: str, stamp_s: float, now_s: float) -> bool:
        """An input arrived: True when its stamp is new and believable (the loop may use it)."""
        return self.streams[stream].receive(stamp_s, now_s)

    def see_image(self, digest: int | None, now_s: float) -> None:
        """The content digest of an image just accepted (None: no content to compare, such as a simulator's
        empty observation). The same content again for ``max_input_age_s`` while the arm moves is a frozen
        camera (latched); at rest an unchanged picture is what a still camera sees."""
        content, p = self._content, self.params
        moving = bool(np.any(np.abs(self._qd) > p.moving_rad_s))
        if digest is None or digest != content.digest or not moving:
            self._content = _Content(digest, now_s)
        elif now_s - content.since_s > p.max_input_age_s:
            self._trip(Stop.FROZEN_CAMERA, f"the same image for {now_s - content.since_s:.3f} s while the arm moves")

    def filter(self, qd_wanted: object, q_rad: object | None, now_s: float) -> tuple[Array, SafetyStatus]:
        """The command the arm may execute now, and why it differs from the servo's if it does (``q_rad``
        None: no joint state received yet, so nothing may move)."""
        dt = self._interval(now_s)
        q = self._joint_state(q_rad)
        wanted = self._command(qd_wanted)
        stale = self._stale(now_s)
        if wanted is not None and q is not None and not self._latch.reasons and not stale:
            candidate = self._limited(wanted, dt)
            why = self._path_fault(q, candidate, dt)
            if why is None:
                self._qd = candidate
                return self._qd.copy(), SafetyStatus()
            self._trip(*why)
        self._qd = self._limited(np.zeros_like(self._qd), dt)  # braking keeps the direction: a straight path
        reasons = tuple(sorted(self._latch.reasons)) + tuple(stop for stop, _ in stale)
        detail = "; ".join(filter(None, [self._latch.detail, *(why for _, why in stale)]))
        return self._qd.copy(), SafetyStatus(reasons, detail, bool(self._latch.reasons))

    # --- checks -----------------------------------------------------------------------------------
    def _interval(self, now_s: float) -> float:
        """The interval this command follows the last one, s: 0 for a clock that did not advance, at most
        two periods (a long gap does not allow a larger speed step)."""
        last, self._t_s = self._t_s, now_s if math.isfinite(now_s) else self._t_s
        if not (math.isfinite(last) and math.isfinite(now_s)):
            return self.period_s if math.isnan(last) and math.isfinite(now_s) else 0.0
        return min(max(now_s - last, 0.0), 2.0 * self.period_s)

    def _joint_state(self, q_rad: object | None) -> Array | None:
        if q_rad is None:
            return self._q  # none received yet: the joints' stream is stale, which brakes
        q = np.asarray(q_rad, dtype=float) if _is_vector(q_rad) else None
        if q is None or q.shape != self._qd.shape or not np.all(np.isfinite(q)):
            self._trip(Stop.NON_FINITE, f"joint state {_shape_of(q_rad)} is not {self._qd.size} finite angles")
            return self._q
        self._q = q
        return q

    def _command(self, qd_wanted: object) -> Array | None:
        if not _is_vector(qd_wanted):
            self._trip(Stop.BAD_COMMAND, f"command {_shape_of(qd_wanted)} is not a vector of {self._qd.size} numbers")
            return None
        qd = np.asarray(qd_wanted, dtype=float)
        if qd.shape != self._qd.shape:
            self._trip(Stop.BAD_COMMAND, f"command of shape {qd.shape}, the arm has {self._qd.size} joints")
            return None
        if not np.all(np.isfinite(qd)):
            self._trip(Stop.NON_FINITE, f"non-finite command {np.round(qd, 4).tolist()}")
            return None
        return qd

    def _stale(self, now_s: float) -> list[tuple[Stop, str]]:
        p, out = self.params, []
        for name, stream in self.streams.items():
            if name == "range" and not p.watch_range:
                continue
            age = stream.age_s(now_s)
            if not age <= p.max_input_age_s:
                why = f"{STALE[name]}: newest accepted stamp {age:.3f} s old" if math.isfinite(age) else \
                    f"{STALE[name]}: nothing accepted yet"
                out.append((STALE[name], why + (f" ({stream.refused})" if stream.refused else "")))
        return out

    def _limited(self, wanted: Array, dt: float) -> Array:
        """``wanted`` inside the speed limits (scaled as a whole), reached from the last output by at most
        the acceleration limit over ``dt`` (the change scaled as a whole: its direction kept)."""
        speed = float((np.abs(wanted) / self.qd_max).max())
        target = wanted / speed if speed > 1.0 else wanted
        change = target - self._qd
        largest, step = float(np.abs(change).max()), self.accel_rad_s2 * dt
        if largest <= step * (1.0 + 1e-9):  # within rounding of the limit: the command exactly as wanted
            return target
        return self._qd + change * (step / largest)

    def _path_fault(self, q: Array, qd: Array, dt: float) -> tuple[Stop, str] | None:
        """Why holding ``qd`` for the next interval and then braking here would bring a joint within the
        margin of its hard limit or take the camera out of its box (None: it would not)."""
        travel = self.braking_travel(qd, max(dt, self.period_s))
        stop_at = q + travel
        lim, margin = self.arm.limits, self.params.joint_margin_rad
        low, high = lim.q_min_rad + margin, lim.q_max_rad - margin
        bad = np.flatnonzero((stop_at < low) | (stop_at > high) | (q < low) | (q > high))
        if bad.size:
            j = int(bad[0])
            return Stop.JOINT_MARGIN, (f"{self.arm.joint_names[j]} at {q[j]:.3f} rad would come to rest at "
                                       f"{stop_at[j]:.3f} rad, within {margin:g} rad of its limit")
        box_low, box_high = np.array(self.params.workspace_min_m), np.array(self.params.workspace_max_m)
        points = max(2, math.ceil(float(np.abs(travel).max()) / PATH_STEP_RAD) + 1)
        cameras = np.array([(self.arm.T_base_ee(q + share * travel) @ self.T_ee_cam)[:3, 3]
                            for share in np.linspace(0.0, 1.0, points)])
        outside = np.flatnonzero(((cameras < box_low) | (cameras > box_high)).any(axis=1))
        if outside.size:
            p = cameras[outside[0]]
            return Stop.WORKSPACE, (f"the camera would reach {np.round(p, 3).tolist()} m, outside "
                                    f"{box_low.tolist()} - {box_high.tolist()} m")
        return None

    def braking_travel(self, qd: Array, hold_s: float) -> Array:
        """How far each joint moves when ``qd`` is held for ``hold_s`` and then braked to rest by this layer
        at the acceleration limit in steps of up to two periods, rad (signed).

        Braking scales the vector down together: the fastest joint slows at the limit, taking
        t = max|qd| / a, and every joint covers qd t / 2 in that time, plus half a braking step of
        discretisation (each step's command is held for its interval before the next)."""
        fastest = float(np.abs(qd).max())
        return qd * (hold_s + fastest / (2.0 * self.accel_rad_s2) + self.period_s)

    def _trip(self, stop: Stop, detail: str) -> None:
        if stop not in self._latch.reasons:
            self._latch.reasons.add(stop)
            self._latch.detail = "; ".join(filter(None, [self._latch.detail, detail]))


def _is_vector(value: object) -> bool:
    """A 1-D sequence of real numbers (no strings, no objects, no complex)."""
    try:
        array = np.asarray(value)
    except Exception:  # noqa: BLE001 - whatever it is, it is no vector
        return False
    return array.ndim == 1 and array.dtype.kind in "biuf"


def _shape_of(value: object) -> str:
    try:
        array = np.asarray(value)
    except Exception:  # noqa: BLE001
        return f"of type {type(value).__name__}"
    return f"of shape {array.shape} and kind {array.dtype.kind!r}"
