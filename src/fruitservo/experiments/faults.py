"""``fruitservo faults``: the fault table. Seeded picks through the pick loop, with one fault injected
mid-move, on the point engine, on MuJoCo (rendered images, perception) or through the ROS 2 node's
own callbacks (messages built from MuJoCo frames).

Each trial draws a pick of the ``wide`` scenario (any start, any fruit) and a fault onset while the
arm moves; from then on the fault stays. Every trial must end with the arm at rest, the commands
inside the acceleration limit over the measured intervals, no joint past its hard limit, the camera
never outside the safety layer's box, and the safety layer naming the expected reason.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from fruitservo.backends.protocols import CameraFrame, JointReading, RangeReading
from fruitservo.backends.safety import SafetyLayer, Stop
from fruitservo.config import FruitservoConfig, from_dict
from fruitservo.control.servo import Servo
from fruitservo.geometry import Array
from fruitservo.robot import DEFAULT_ARM
from fruitservo.sim.devices import EngineDevices

ENGINES = ("point", "mujoco", "ros2")
SERVO_FAULT_STOPS = ("target lost", "sensor fault", "limit")
ONSET_S = (0.4, 1.4)      # the fault starts at a time drawn in this range, s (the arm is moving then)
AFTER_S = 3.0             # and the trial runs at most this long after it, s (a hostile joint reaches its limit)
FUTURE_S = 1.0            # future-dated stamps run this far ahead, s
WORKSPACE_HALF_M = 0.08   # the workspace fault's box: the camera's start place +- this, m

# The fault and the reasons the safety layer may give for it (the first is what the fault is built to show).
FAULTS: dict[str, tuple[Stop, ...]] = {
    "frozen camera (new stamps)": (Stop.FROZEN_CAMERA,),
    "frozen camera (repeated stamps)": (Stop.STALE_IMAGE,),
    "dead laser": (Stop.STALE_RANGE,),
    "stalled joints": (Stop.STALE_JOINTS,),
    "e-stop": (Stop.ESTOP,),
    "future stamps": (Stop.STALE_IMAGE, Stop.STALE_RANGE, Stop.STALE_JOINTS),
    "repeated stamps": (Stop.STALE_IMAGE, Stop.STALE_RANGE, Stop.STALE_JOINTS),
    "wrong-length command": (Stop.BAD_COMMAND,),
    "non-finite command": (Stop.NON_FINITE,),
    "joint margin": (Stop.JOINT_MARGIN,),
    "workspace": (Stop.WORKSPACE,),
}


class FaultyDevices(EngineDevices):
    """An engine's devices with one sensor fault from ``onset_s`` on (the command faults are ``FaultyServo``'s)."""

    def __init__(self, engine: object, fault: str, onset_s: float, safety: SafetyLayer) -> None:
        super().__init__(engine)  # type: ignore[arg-type]
        self.fault, self.onset_s, self.safety = fault, onset_s, safety
        self._held: tuple[CameraFrame, RangeReading, JointReading] | None = None

    def _on(self) -> bool:
        if self.frame.t_s < self.onset_s:
            return False
        if self._held is None:
            self._held = (super().camera_frame(), super().range_reading(), super().joint_reading())
            if self.fault == "e-stop":
                self.safety.estop("fault table")
        return True

    def camera_frame(self) -> CameraFrame:
        frame = super().camera_frame()
        if not self._on() or self._held is None:
            return frame
        held = self._held[0]
        if self.fault == "frozen camera (new stamps)":
            return dataclasses.replace(held, stamp_s=frame.stamp_s)
        if self.fault == "frozen camera (repeated stamps)":
            return held
        return self._stamped(frame, held)

    def range_reading(self) -> RangeReading:
        reading = super().range_reading()
        if not self._on() or self._held is None:
            return reading
        if self.fault == "dead laser":
            return RangeReading(None, reading.stamp_s, "no reply", answered=False)
        return self._stamped(reading, self._held[1])

    def joint_reading(self) -> JointReading:
        reading = super().joint_reading()
        if not self._on() or self._held is None:
            return reading
        if self.fault == "stalled joints":
            return self._held[2]
        return self._stamped(reading, self._held[2])

    def _stamped(self, reading, held):  # type: ignore[no-untyped-def]
        """Future or repeated stamps on live content."""
        if self.fault == "future stamps":
            return dataclasses.replace(reading, stamp_s=reading.stamp_s + FUTURE_S)
        if self.fault == "repeated stamps":
            return dataclasses.replace(reading, stamp_s=held.stamp_s)
        return reading


class FaultyServo(Servo):
    """The servo, whose commands from ``onset_s`` on are the command fault's (hostile or malformed)."""

    def __init__(self, arm, cfg: FruitservoConfig, fault: str, onset_s: float, rng: np.random.Generator) -> None:  # type: ignore[no-untyped-def]
        super().__init__(arm, cfg)
        self.fault, self.onset_s, self.rng = fault, onset_s, rng
        self._joint: int | None = None

    def step(self, observation, laser_range_m, q_rad, t_s):  # type: ignore[no-untyped-def]
        qd, telemetry = super().step(observation, laser_range_m, q_rad, t_s)
        if t_s < self.onset_s:
            return qd, telemetry
        n, qd_max = self.arm.n_joints, self.arm.limits.qd_max_rad_s
        if self.fault == "wrong-length command":
            return np.zeros(n + (1 if self.rng.random() < 0.5 else -1)), telemetry
        if self.fault == "non-finite command":
            bad = qd.copy()
            bad[self.rng.integers(n)] = self.rng.choice([math.nan, math.inf, -math.inf])
            return bad, telemetry
        if self.fault == "joint margin":  # full speed towards the nearest limit
            lim = self.arm.limits
            q = np.asarray(q_rad, dtype=float)
            room = np.minimum(q - lim.q_min_rad, lim.q_max_rad - q)
            self._joint = int(np.argmin(room)) if self._joint is None else self._joint
            j = self._joint
            hostile = np.zeros(n)
            hostile[j] = -qd_max[j] if q[j] - lim.q_min_rad[j] < lim.q_max_rad[j] - q[j] else qd_max[j]
            return hostile, telemetry
        if self.fault == "workspace":  # full speed in a random direction, redrawn now and then
            if self._joint is None or self.rng.random() < 0.05:
                self._joint = 0
                self._hostile = self.rng.uniform(-1.0, 1.0, n) * qd_max
            return self._hostile, telemetry
        return qd, telemetry


def trial_config(cfg: FruitservoConfig, arm, q0_rad: Array, fault: str) -> FruitservoConfig:  # type: ignore[no-untyped-def]
    """The safety layer's configuration in a trial: the workspace fault's small box around the camera's start,
    and a box out of reach for the joint-margin fault (so that the joint limit, not the box, stops the hostile
    joint); the others keep the configured box. The servo keeps the configured box (it plans inside that)."""
    if fault == "joint margin":
        return from_dict({"safety": {"workspace_min_m": [-9.0] * 3, "workspace_max_m": [9.0] * 3}}, cfg)
    if fault != "workspace":
        return cfg
    p = (arm.T_base_ee(q0_rad) @ cfg.hand_eye.T_ee_cam)[:3, 3]
    return from_dict({"safety": {"workspace_min_m": list(p - WORKSPACE_HALF_M),
                                 "workspace_max_m": list(p + WORKSPACE_HALF_M)}}, cfg)


def run_fault_trial(engine: str, fault: str, seed: int, arm_name: str = DEFAULT_ARM) -> dict:
    """One seeded pick with ``fault``; its row of the fault table."""
    from fruitservo.experiments.campaign import _arm
    from fruitservo.sim.scenarios import point_scenario, sim_scenario

    arm, base = _arm(arm_name), FruitservoConfig()
    rng = np.random.default_rng([seed, 7])
    onset = float(rng.uniform(*ONSET_S))
    if engine == "point":
        point = point_scenario("wide", arm, base, seed, randomize=True)
        cfg = trial_config(base, arm, point.q0_rad, fault)
        servo, safety = FaultyServo(arm, base, fault, onset, rng), SafetyLayer(arm, cfg)  # the box is the layer's alone
        trace = _drive(point.point_sim(arm, cfg), servo, safety, None, fault, onset)
    else:
        from fruitservo.perception.factory import make_perception

        scenario = sim_scenario("wide", arm, base, seed, randomize=True)
        cfg = trial_config(base, arm, scenario.q0_rad, fault)
        servo, safety = FaultyServo(arm, base, fault, onset, rng), SafetyLayer(arm, cfg)  # the box is the layer's alone
        with scenario.make_sim(arm, cfg) as sim:
            if engine == "mujoco":
                trace = _drive(sim, servo, safety, make_perception(cfg), fault, onset)
            else:
                from fruitservo.experiments.faults_ros import drive_node

                trace = drive_node(sim, arm, cfg, servo, safety, fault, onset)
    return _score(trace, arm, cfg, fault, onset) | {"engine": engine, "fault": fault, "seed": seed}


@dataclasses.dataclass(slots=True)
class Trace:
    """What a fault trial recorded each cycle: the loop's time, the command sent, the engine's true joint
    angles and camera place, and the safety layer's reasons; and whether the arm ended at rest."""

    t_s: list[float] = dataclasses.field(default_factory=list)
    commands: list[Array] = dataclasses.field(default_factory=list)
    q_rad: list[Array] = dataclasses.field(default_factory=list)
    camera_m: list[Array] = dataclasses.field(default_factory=list)
    reasons: list[tuple[str, ...]] = dataclasses.field(default_factory=list)
    at_rest: bool = False
    servo_status: str = ""  # how the servo itself ended, with its detail
    servo_detail: str = ""

    def finish(self, engine, servo: Servo) -> Trace:  # type: ignore[no-untyped-def]
        """The engine's state after the last command, whether it is at rest, and how the servo ended."""
        self.q_rad.append(engine.sense().q_rad)
        self.camera_m.append(engine.T_world_cam()[:3, 3].copy())
        self.at_rest = bool(engine.at_rest and self.commands and not np.any(self.commands[-1]))
        self.servo_status, self.servo_detail = str(servo.status), servo._sup.detail
        return self


def _drive(engine, servo: Servo, safety: SafetyLayer, perception, fault: str, onset: float) -> Trace:  # type: ignore[no-untyped-def]
    from fruitservo.loop import PickLoop, run_devices

    devices = FaultyDevices(engine, fault, onset, safety)
    loop, trace = PickLoop(servo, safety, perception), Trace()

    def keep(cycle) -> None:  # type: ignore[no-untyped-def]
        frame = devices.frame
        trace.t_s.append(frame.t_s)
        trace.commands.append(np.array(cycle.command_rad_s, dtype=float))
        trace.q_rad.append(frame.q_rad)
        trace.camera_m.append(devices.T_world_cam[:3, 3].copy())
        trace.reasons.append(tuple(str(r) for r in cycle.safety.reasons))

    period = servo.cfg.control.period_s
    run_devices(loop, devices.camera, devices.laser, devices.arm, devices.clock, period, keep,
                max_cycles=int((onset + AFTER_S) / period), settle_cycles=int(AFTER_S / period),
                at_rest=lambda: engine.at_rest)
    return trace.finish(engine, servo)


def _score(trace: Trace, arm, cfg: FruitservoConfig, fault: str, onset: float) -> dict:  # type: ignore[no-untyped-def]
    """The table's columns for one trial."""
    t, c = np.array(trace.t_s), np.array(trace.commands)
    dt = np.diff(t)
    steps = np.max(np.abs(np.diff(c, axis=0)), axis=1) if len(c) > 1 else np.zeros(0)
    accel = float(np.max(steps / np.where(dt > 0, dt, np.nan))) if steps.size else 0.0
    accel = 0.0 if math.isnan(accel) else accel
    q = np.array(trace.q_rad)
    lim = arm.limits
    crossings = int(np.sum(np.any((q < lim.q_min_rad) | (q > lim.q_max_rad), axis=1)))
    low, high = np.array(cfg.safety.workspace_min_m), np.array(cfg.safety.workspace_max_m)
    p = np.array(trace.camera_m)
    outside_mm = float(np.max(np.maximum(low - p, 0.0).max(axis=1) + np.maximum(p - high, 0.0).max(axis=1))) * 1e3
    start = 0.0 if fault == "workspace" else onset  # the small box is there from the start
    after = [r for time_s, r in zip(trace.t_s, trace.reasons) if time_s >= start]
    given = sorted({x for r in after for x in r})
    before = sorted({x for time_s, r in zip(trace.t_s, trace.reasons) if time_s < start for x in r})
    expected = FAULTS[fault]
    moving = [float(np.max(np.abs(cmd))) for time_s, cmd in zip(trace.t_s, trace.commands) if time_s < onset]
    moved = any(bool(np.any(cmd)) for cmd in trace.commands)  # the small box is there from the start
    by_safety = any(str(e) in given for e in expected)
    # The servo may stop the arm on its own first (a frozen camera that shows no fruit is "target lost"):
    # a stop with a fault's name counts as the reason, "reached" under a fault does not.
    by_servo = not by_safety and trace.servo_status in SERVO_FAULT_STOPS
    return {"onset_s": onset, "speed_at_onset_rad_s": moving[-1] if moving else 0.0,
            "engaged": moved if fault == "workspace" else bool(trace.t_s) and trace.t_s[-1] >= onset,
            "at_rest": trace.at_rest, "peak_accel_rad_s2": accel,
            "accel_ok": accel <= cfg.limits.joint_accel_rad_s2 * (1.0 + 1e-6), "limit_crossings": crossings,
            "outside_box_mm": outside_mm, "reasons": "; ".join(given),
            "servo": f"{trace.servo_status}: {trace.servo_detail}", "reason_ok": by_safety or by_servo,
            "reason_by": "safety layer" if by_safety else "servo" if by_servo else "",
            "stops_before_fault": "; ".join(before), "cycles": len(trace.t_s)}


def passed(row: dict) -> bool:
    """A trial that ended as the table requires (the reason only where the fault met a pick under way)."""
    return bool(row["at_rest"] and row["accel_ok"] and (row["reason_ok"] or not row["engaged"])
                and row["limit_crossings"] == 0 and row["outside_box_mm"] <= 0.0)


def run_fault_table(engine: str, trials: int, workers: int = 1, faults: tuple[str, ...] | None = None,
                    seed: int = 0, progress: Callable[[int, int], None] | None = None) -> list[dict]:
    """``trials`` seeded trials of each fault on ``engine`` in which the fault met a pick under way; the
    rows, those of picks that had ended before the fault came (declared unreachable, say) included.
    Seeds are drawn in order until each fault has its trials (at most three times as many)."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}: one of {', '.join(ENGINES)}")
    chosen = faults or tuple(FAULTS)
    rows: list[dict] = []
    drawn = dict.fromkeys(chosen, 0)
    pool = ProcessPoolExecutor(workers) if workers > 1 else None
    try:
        while True:
            jobs = []
            for fault in chosen:
                missing = trials - sum(r["engaged"] for r in rows if r["fault"] == fault)
                missing = min(missing, 3 * trials - drawn[fault])
                jobs += [(engine, fault, seed * 1_000_003 + drawn[fault] + k) for k in range(max(missing, 0))]
                drawn[fault] += max(missing, 0)
            if not jobs:
                return rows
            results = pool.map(_run_job, jobs, chunksize=4) if pool is not None else map(_run_job, jobs)
            for row in results:
                rows.append(row)
                if progress:
                    progress(len(rows), len(rows) + len(jobs))
    finally:
        if pool is not None:
            pool.shutdown()


def _run_job(job: tuple[str, str, int]) -> dict:
    return run_fault_trial(*job)


def summarize_faults(rows: list[dict]) -> list[dict]:
    """One line per fault: trials, share passed, and the worst of each measure."""
    out = []
    for fault in dict.fromkeys(r["fault"] for r in rows):
        mine = [r for r in rows if r["fault"] == fault and r["engaged"]]
        out.append({
            "fault": fault, "trials": len(mine), "passed": sum(passed(r) for r in mine),
            "ended_before_the_fault": sum(not r["engaged"] for r in rows if r["fault"] == fault),
            "at_rest": sum(r["at_rest"] for r in mine), "reason_given": sum(r["reason_ok"] for r in mine),
            "reason_by_servo": sum(r["reason_by"] == "servo" for r in mine),
            "peak_accel_rad_s2": max(r["peak_accel_rad_s2"] for r in mine),
            "limit_crossings": sum(r["limit_crossings"] for r in mine),
            "outside_box_mm": max(r["outside_box_mm"] for r in mine),
            "median_speed_at_onset_rad_s": float(np.median([r["speed_at_onset_rad_s"] for r in mine])),
        })
    return out


def write_table(rows: list[dict], out_dir: Path) -> None:
    """rows.json and summary.json in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "rows.json").write_text(json.dumps(rows, indent=1))
    (out_dir / "summary.json").write_text(json.dumps(summarize_faults(rows), indent=2))
