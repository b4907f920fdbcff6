"""The closed loop: an engine's sensors into ``Servo.step``, its command back to the engine, recorded."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from fruitservo.control.servo import FruitObservation, Servo, Status, Telemetry
from fruitservo.geometry import Array
from fruitservo.sim.sensors import SensorFrame


class Engine(Protocol):
    """What the loop needs of a simulator: sensors now, a command, camera pose, rest."""

    def sense(self) -> SensorFrame: ...
    def apply(self, qd_command_rad_s: Array) -> None: ...
    def T_world_cam(self) -> Array: ...
    @property
    def at_rest(self) -> bool: ...


@dataclass(slots=True)
class TrialRecord:
    """Per-cycle telemetry with the ground truth of the same instant."""

    telemetry: list[Telemetry] = field(default_factory=list)
    fruit_cam_m: list[Array] = field(default_factory=list)
    q_rad: list[Array] = field(default_factory=list)
    T_world_cam: list[Array] = field(default_factory=list)
    final_fruit_cam_m: Array | None = None
    final_T_world_cam: Array | None = None


class Perception(Protocol):
    """Turns a rendered frame into the locked fruit's observation."""

    def observe(self, rgb: Array, t_s: float) -> FruitObservation | None: ...


def run_trial(
    engine: Engine, servo: Servo, perception: Perception | None = None, max_cycles: int = 2000, settle_cycles: int = 100,
    on_cycle: Callable[[SensorFrame, Telemetry], None] | None = None,
) -> TrialRecord:
    """Run until the servo ends and the arm is at rest (or ``max_cycles``); ground truth at every cycle.

    Engines that render give an image, which ``perception`` turns into the observation; ``on_cycle``
    sees each frame with its telemetry (progress lines, video).
    """
    record = TrialRecord()
    ended_at = None
    for k in range(max_cycles):
        frame = engine.sense()
        observation = frame.observation
        if frame.image is not None and perception is not None:
            observation = perception.observe(frame.image, frame.image_t_s)
        qd, telemetry = servo.step(observation, frame.laser_range_m, frame.q_rad, frame.t_s)
        if on_cycle is not None:
            on_cycle(frame, telemetry)
        record.telemetry.append(telemetry)
        record.fruit_cam_m.append(frame.fruit_cam_m)
        record.q_rad.append(frame.q_rad)
        record.T_world_cam.append(engine.T_world_cam())
        engine.apply(qd)
        if servo.status is not Status.RUNNING:
            ended_at = k if ended_at is None else ended_at
            if (not np.any(qd) and engine.at_rest) or k - ended_at > settle_cycles:
                break
    final = engine.sense()
    record.final_fruit_cam_m = final.fruit_cam_m
    record.final_T_world_cam = engine.T_world_cam()
    return record
