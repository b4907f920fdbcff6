"""A simulator's sensors and arm behind the hardware protocols (``backends.protocols``), so that a
simulated pick runs through the same loop (``loop.run_devices``) as a real one.

The engine is sensed once per cycle, when the loop's clock is read; the camera, the laser and the
joint state all report that one frame, stamped on the simulated clock; a command advances the
engine by one control period.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Generic, Protocol, TypeVar

from fruitservo.backends.protocols import CameraFrame, JointReading, RangeReading
from fruitservo.geometry import Array
from fruitservo.sim.sensors import SensorFrame

Reading = TypeVar("Reading")


class Engine(Protocol):
    """What the loop needs of a simulator: sensors now, a command, camera pose, rest."""

    def sense(self) -> SensorFrame: ...
    def apply(self, qd_command_rad_s: Array) -> None: ...
    def T_world_cam(self) -> Array: ...
    @property
    def at_rest(self) -> bool: ...


class EngineDevices:
    """Camera, laser, arm and clock of one engine (each a ``backends.protocols`` device)."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self.camera, self.laser = _Reader(self.camera_frame), _Reader(self.range_reading)
        self.arm, self.clock = _Arm(self), _Clock(self)
        self.frame: SensorFrame = engine.sense()
        self.T_world_cam: Array = engine.T_world_cam()

    def sense(self) -> float:
        """Sense the engine for a new cycle; returns the cycle's time on the loop's clock, s."""
        self.frame, self.T_world_cam = self.engine.sense(), self.engine.T_world_cam()
        return self.time_s()

    def time_s(self) -> float:
        """The present frame's time on the loop's clock, s: the engine's own (a subclass may run another clock)."""
        return self.frame.t_s

    def camera_frame(self) -> CameraFrame:
        f, now = self.frame, self.time_s()
        stamp = now - (f.t_s - f.image_t_s) if math.isfinite(f.image_t_s) else now  # the camera's latency kept
        return CameraFrame(f.image, stamp, f.observation if f.image is None else None)

    def range_reading(self) -> RangeReading:
        f = self.frame
        return RangeReading(f.laser_range_m, self.time_s(), "" if f.laser_range_m is not None else "nothing in the beam")

    def joint_reading(self) -> JointReading:
        return JointReading(self.frame.q_rad, self.time_s())


class _Reader(Generic[Reading]):
    """A sensor (``Camera`` or ``RangeSensor``) whose ``read`` is one of the devices' readings."""

    def __init__(self, read: Callable[[], Reading]) -> None:
        self._read = read

    def read(self) -> Reading:
        return self._read()

    def close(self) -> None:
        pass


class _Arm:
    def __init__(self, devices: EngineDevices) -> None:
        self._d = devices

    def joint_state(self) -> JointReading | None:
        return self._d.joint_reading()

    def command(self, qd_rad_s: Array) -> None:
        self._d.engine.apply(qd_rad_s)


class _Clock:
    """The simulated time: reading it senses the engine for the cycle; waiting is the engine's step."""

    def __init__(self, devices: EngineDevices) -> None:
        self._d = devices
        self._first = True

    def now(self) -> float:
        if self._first:  # the frame sensed when the devices were made is the first cycle's
            self._first = False
            return self._d.time_s()
        return self._d.sense()

    def wait_until(self, t_s: float) -> None:
        pass
