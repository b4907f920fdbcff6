"""What the servo loop needs of the hardware, whatever drives it (simulator, ROS 2, serial, USB)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from fruitservo.geometry import Array


@dataclass(frozen=True, slots=True)
class RangeReading:
    """One laser reading: a distance in m, or ``None`` with the reason; the monotonic stamp in s."""

    range_m: float | None
    stamp_s: float
    reason: str = ""


@dataclass(frozen=True, slots=True)
class CameraFrame:
    """One camera image (RGB, H x W x 3 uint8, undistorted where the camera knows its distortion)."""

    rgb: Array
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

    def joint_state(self) -> tuple[Array, float] | None: ...
    def command(self, qd_rad_s: Array) -> None: ...


class Clock(Protocol):
    """Monotonic time in s."""

    def now(self) -> float: ...


def validated_range(value_m: float | None, stamp_s: float, min_m: float, max_m: float, reason: str = "") -> RangeReading:
    """A reading checked against the sensor's range: never a made-up distance."""
    if value_m is None:
        return RangeReading(None, stamp_s, reason or "no reading")
    if not min_m <= value_m <= max_m:
        return RangeReading(None, stamp_s, f"out of range: {value_m:.4f} m not in [{min_m:g}, {max_m:g}] m")
    return RangeReading(value_m, stamp_s)
