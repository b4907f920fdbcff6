"""The pick loop: one cycle from what the sensors gave to the command the arm executes.

``PickLoop.cycle`` is the only place where readings meet ``Servo.step`` and the safety layer:
the simulators (``run_trial``), a plain-Python hardware loop (``run_devices``, see
``examples/``), the ROS 2 node and the benchmarks all go through it. Each cycle:

1. every reading's stamp is offered to the safety layer, which takes it only when it is new and
   not from the future (``backends.safety.StreamWatch``); a refused reading is dropped with its
   reason and the servo does not see it;
2. a camera image goes through perception (a simulator may hand over the observation itself); while
   the servo moves the arm to a viewing pose the lock starts afresh each cycle;
3. ``Servo.step`` on the loop's clock;
4. the safety layer filters the command, at the time it goes out where ``cycle`` is given the clock
   (the ROS 2 node, and ``run_devices`` on hardware: a long cycle, such as a pick's first, which
   takes the reach decision, has made its readings older by then, and the arm starts moving only
   then);
5. the pick ends (``active`` false) once the servo has stopped and the arm is at rest.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from fruitservo.backends.protocols import ArmInterface, Camera, CameraFrame, Clock, JointReading, RangeReading, RangeSensor
from fruitservo.backends.safety import SafetyLayer, SafetyStatus
from fruitservo.control.servo import FruitObservation, Servo, Status, Telemetry
from fruitservo.geometry import Array

if TYPE_CHECKING:
    from fruitservo.sim.sensors import SensorFrame


class Perception(Protocol):
    """Turns a camera image into the locked fruit's observation."""

    def observe(self, rgb: Array, t_s: float) -> FruitObservation | None: ...
    def reset(self, aim_px: tuple[float, float] | None = None) -> None: ...


@dataclass(frozen=True, slots=True)
class Inputs:
    """What arrived for one cycle, at ``now_s`` on the loop's clock (``None``: nothing new from that sensor)."""

    now_s: float
    joints: JointReading | None = None
    camera: CameraFrame | None = None
    range: RangeReading | None = None


@dataclass(frozen=True, slots=True)
class Cycle:
    """One cycle's outcome: the command sent, the servo's record (None while idle), the safety layer's
    verdict and the readings dropped with their reasons."""

    command_rad_s: Array
    telemetry: Telemetry | None
    safety: SafetyStatus
    dropped: tuple[str, ...] = ()


PASSED = SafetyStatus()


class PickLoop:
    """One servo, its perception chain and the arm's safety layer (``None`` only for the servo's own
    rehearsals on its arm model, which command nothing)."""

    def __init__(self, servo: Servo, safety: SafetyLayer | None, perception: Perception | None = None,
                 active: bool = True) -> None:
        self.servo, self.safety, self.perception = servo, safety, perception
        self.active = active
        self._q: Array | None = None  # the newest accepted joint angles

    # --- operator ----------------------------------------------------------------------------------
    def start(self, aim_px: tuple[float, float] | None = None) -> str:
        """Start a new pick: '' when started, else why not (moving, or latched: ``reset`` first). ``aim_px``: the
        fruit to lock on is the one nearest this point of the image (else perception's own choice)."""
        if self.safety is not None and self.safety.output.any():
            return "the arm is still moving"
        if self.safety is not None and self.safety.latched:
            return f"stopped and latched ({self.safety.latched}): reset first"
        self.servo.reset()
        if self.perception is not None:
            self.perception.reset(aim_px)
        self.active = True
        return ""

    def stop(self, why: str) -> None:
        """Stop the pick: the arm brakes to rest and stays stopped (latched) until ``reset``."""
        if self.safety is not None:
            self.safety.estop(why)
        self.active = False

    def reset(self) -> str:
        """Clear the safety latches and go idle: '' when done, else why not (the arm still moves)."""
        if self.safety is not None and self.safety.output.any():
            return "the arm is still moving"
        self.active = False
        if self.safety is not None:
            self.safety.reset()
        self.servo.reset()
        return ""

    # --- the cycle ---------------------------------------------------------------------------------
    def cycle(self, inputs: Inputs, planned: Array | None = None, clock: Callable[[], float] | None = None) -> Cycle:
        """Readings in, the command out (see the module's docstring). ``planned``: a joint-velocity command
        planned elsewhere (a task sequence's joint move or pull, rad/s) to send instead of the servo's, while
        no pick is active; it meets the same stamp checks and the same safety layer, and perception rests.
        ``clock``: the loop's clock, read once more when the command goes out (None: at ``inputs.now_s``)."""
        now, dropped = inputs.now_s, list[str]()
        if inputs.joints is not None and self._accept("joints", inputs.joints.stamp_s, now, dropped):
            self._q = np.asarray(inputs.joints.q_rad, dtype=float)
        if self.servo.repositioning and self.perception is not None:
            self.perception.reset()  # choose the fruit afresh, straight ahead, once the move has ended
        observation = self._observe(inputs.camera, now, dropped, perceive=planned is None)
        range_m = None
        reading = inputs.range
        if reading is not None and reading.answered and self._accept("range", reading.stamp_s, now, dropped):
            range_m = reading.range_m
        telemetry = None
        qd = np.zeros(self.servo.arm.n_joints)
        if self.active and self._q is not None:
            qd, telemetry = self.servo.step(observation, range_m, self._q, now)
        elif planned is not None:
            qd = planned
        if self.safety is None:
            out, verdict = qd, PASSED
        else:
            out, verdict = self.safety.filter(qd, self._q, now if clock is None else clock())
        if self.active and self.servo.status is not Status.RUNNING and not np.any(out):
            self.active = False
        return Cycle(out, telemetry, verdict, tuple(dropped))

    def _accept(self, stream: str, stamp_s: float, now_s: float, dropped: list[str]) -> bool:
        if self.safety is None or self.safety.receive(stream, stamp_s, now_s):
            return True
        dropped.append(self.safety.streams[stream].refused)
        return False

    def _observe(self, frame: CameraFrame | None, now_s: float, dropped: list[str],
                 perceive: bool = True) -> FruitObservation | None:
        """The fruit in a newly accepted frame (perception on an image, when ``perceive``), and its content to the
        frozen-camera watch."""
        if frame is None or not self._accept("image", frame.stamp_s, now_s, dropped):
            return None
        if frame.rgb is not None:
            digest: int | None = zlib.crc32(np.ascontiguousarray(frame.rgb).data)
            observation = (self.perception.observe(frame.rgb, frame.stamp_s)
                           if self.perception is not None and perceive else None)
        else:
            observation = frame.observation
            digest = None if observation is None else hash((observation.u_px, observation.v_px, observation.r_px))
        if self.safety is not None:
            self.safety.see_image(digest, now_s)
        return observation


# --- drivers ---------------------------------------------------------------------------------------
def device_cycle(loop: PickLoop, camera: Camera, laser: RangeSensor | None, arm: ArmInterface, now_s: float,
                 planned: Array | None = None, clock: Callable[[], float] | None = None) -> Cycle:
    """One cycle on devices at ``now_s``: read the arm, the camera and the laser, cycle (``planned``, ``clock``: see
    ``PickLoop.cycle``), command the arm."""
    inputs = Inputs(now_s, arm.joint_state(), camera.read(), laser.read() if laser is not None else None)
    cycle = loop.cycle(inputs, planned, clock)
    arm.command(cycle.command_rad_s)
    return cycle


def run_devices(
    loop: PickLoop, camera: Camera, laser: RangeSensor | None, arm: ArmInterface, clock: Clock, period_s: float,
    on_cycle: Callable[[Cycle], None] | None = None, max_cycles: int | None = None, settle_cycles: int = 100,
    at_rest: Callable[[], bool] | None = None, send_clock: Callable[[], float] | None = None,
) -> int:
    """Run ``loop`` on devices until the pick has ended and the arm is at rest (or ``max_cycles``): each
    period, read the arm, the camera and the laser, cycle, command the arm. Returns the cycles run.

    The arm is at rest once a zero command went out and ``at_rest`` (when the arm can tell) says so;
    ``settle_cycles`` bounds how long an ended pick waits for that. ``send_clock``: on hardware, the clock's own
    reading, taken again when each command goes out (``PickLoop.cycle``); a simulator's ``clock`` senses its engine
    when read, so a simulated run gives none."""
    k, ended = 0, None
    while max_cycles is None or k < max_cycles:
        start = clock.now()
        cycle = device_cycle(loop, camera, laser, arm, start, clock=send_clock)
        if on_cycle is not None:
            on_cycle(cycle)
        k += 1
        if not loop.active or (loop.safety is not None and loop.safety.latched):
            ended = k if ended is None else ended
            if (not np.any(cycle.command_rad_s) and (at_rest is None or at_rest())) or k - ended > settle_cycles:
                break
        clock.wait_until(start + period_s)
    return k


@dataclass(slots=True)
class TrialRecord:
    """Per-cycle telemetry with the ground truth of the same instant, the commands sent and the safety verdicts."""

    telemetry: list[Telemetry] = field(default_factory=list)
    fruit_cam_m: list[Array] = field(default_factory=list)
    q_rad: list[Array] = field(default_factory=list)
    T_world_cam: list[Array] = field(default_factory=list)
    t_s: list[float] = field(default_factory=list)  # the loop's clock at each cycle
    commands: list[Array] = field(default_factory=list)
    safety: list[SafetyStatus] = field(default_factory=list)
    final_fruit_cam_m: Array | None = None
    final_T_world_cam: Array | None = None


def run_trial(
    engine: object, servo: Servo, perception: Perception | None = None, safety: SafetyLayer | None = None,
    max_cycles: int = 2000, settle_cycles: int = 100, on_cycle: Callable[[SensorFrame, Telemetry], None] | None = None,
    devices: object | None = None,
) -> TrialRecord:
    """A simulated pick through the pick loop (``run_devices`` on the engine's devices), ground truth at
    every cycle. ``safety`` is the arm's safety layer (``None`` only for rehearsals); ``devices`` replaces
    the engine's own (``sim.devices.EngineDevices``), for fault injection; ``on_cycle`` sees each
    sensor frame with its telemetry (progress lines, video)."""
    from fruitservo.sim.devices import EngineDevices

    dev = devices if devices is not None else EngineDevices(engine)  # type: ignore[arg-type]
    loop = PickLoop(servo, safety, perception)
    record = TrialRecord()

    def keep(cycle: Cycle) -> None:
        frame = dev.frame  # type: ignore[attr-defined]
        if cycle.telemetry is not None:
            record.telemetry.append(cycle.telemetry)
            record.fruit_cam_m.append(frame.fruit_cam_m)
            record.q_rad.append(frame.q_rad)
            record.T_world_cam.append(dev.T_world_cam)  # type: ignore[attr-defined]
            if on_cycle is not None:
                on_cycle(frame, cycle.telemetry)
        record.t_s.append(dev.time_s())  # type: ignore[attr-defined]  # the loop's clock
        record.commands.append(cycle.command_rad_s)
        record.safety.append(cycle.safety)

    run_devices(loop, dev.camera, dev.laser, dev.arm, dev.clock, servo.cfg.control.period_s,  # type: ignore[attr-defined]
                keep, max_cycles, settle_cycles, lambda: engine.at_rest)  # type: ignore[attr-defined]
    final = engine.sense()  # type: ignore[attr-defined]
    record.final_fruit_cam_m = final.fruit_cam_m
    record.final_T_world_cam = engine.T_world_cam()  # type: ignore[attr-defined]
    return record
