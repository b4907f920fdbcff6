"""What the pick loop needs of the hardware, whatever drives it (simulator, ROS 2, serial, USB).

Every reading carries the stamp of the instant it describes, on the loop's clock (``Clock``):
the safety layer refuses stamps from the future, repeated or out of order, and stops the arm on
an input whose newest stamp is too old.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from fruitservo.control.servo import FruitObservation
from fruitservo.geometry import Array


@dataclass(frozen=True, slots=True)
class RangeReading:
    """One laser reading: a distance in m, or ``None`` with the reason; the stamp in s.

    ``answered`` is False when the sensor gave nothing (a timeout, a lost port, a garbled or stale
    reply): such a reading does not keep the laser's stream fresh. A sensor that answers "no target in
    range" has answered."""

    range_m: float | None
    stamp_s: float
    reason: str = ""
    answered: bool = True


@dataclass(frozen=True, slots=True)
class CameraFrame:
    """One camera image (RGB, H x W x 3 uint8, undistorted where the camera knows its distortion) and its stamp.

    A simulator that projects the fruit analytically gives the ``observation`` instead of an image."""

    rgb: Array | None
    stamp_s: float
    observation: FruitObservation | None = None


@dataclass(frozen=True, slots=True)
class JointReading:
    """The arm's joint angles (rad) and their stamp (s)."""

    q_rad: Array
    stamp_s: float


class RangeSensor(Protocol):
    """A distance sensor along the camera's optical axis."""

    def read(self) -> RangeReading: ...
    def close(self) -> None: ...


class Camera(Protocol):
    """A camera with known intrinsics."""

    def read(self) -> CameraFrame | None: ...
    def close(self) -> None: ...


class ArmInterface(Protocol):
    """A velocity-commanded arm: joint angles in, joint velocities out."""

    def joint_state(self) -> JointReading | None: ...
    def command(self, qd_rad_s: Array) -> None: ...


class Clock(Protocol):
    """The loop's clock, s: monotonic on hardware, the simulated time in a simulator."""

    def now(self) -> float: ...
    def wait_until(self, t_s: float) -> None: ...


def validated_range(value_m: float | None, stamp_s: float, min_m: float, max_m: float, reason: str = "") -> RangeReading:
    """A reading checked against the sensor's range: never a made-up distance."""
    if value_m is None:
        return RangeReading(None, stamp_s, reason or "no reading")
    if not min_m <= value_m <= max_m:
        return RangeReading(None, stamp_s, f"out of range: {value_m:.4f} m not in [{min_m:g}, {max_m:g}] m")
    return RangeReading(value_m, stamp_s)
