"""A simulated pick written to a run folder: config, per-cycle telemetry, summary, figures, video."""

from __future__ import annotations

import csv
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tomli_w

from fruitservo.backends.safety import SafetyLayer
from fruitservo.config import FruitservoConfig, to_dict
from fruitservo.control.servo import Servo, Telemetry
from fruitservo.loop import TrialRecord, run_trial
from fruitservo.metrics import TrialSummary, summarize
from fruitservo.perception.factory import make_perception
from fruitservo.perception.pipeline import FruitPerception
from fruitservo.robot.arm import Arm
from fruitservo.sim.scenarios import Scenario, SimScenario, sim_scenario
from fruitservo.sim.sensors import SensorFrame


@dataclass(frozen=True, slots=True)
class SimRun:
    """What one simulated pick produced."""

    record: TrialRecord
    summary: TrialSummary
    scenario: str
    seed: int


def telemetry_rows(record: TrialRecord) -> tuple[list[str], list[list[object]]]:
    """Header and one row per cycle: telemetry, joint angles and the ground-truth fruit position."""
    n = len(record.q_rad[0])
    header = [
        "t_s", "stage", "status", "detail", "du_px", "dv_px", "e_px", "r_px", "z_radius_m", "z_laser_raw_m",
        "z_laser_m", "z_m", "weight", "v_z_radius_m_s", "v_z_laser_m_s", "laser_refusal",
        "v_cam_x_m_s", "v_cam_y_m_s", "v_cam_z_m_s", "v_cmd_x_m_s", "v_cmd_y_m_s", "v_cmd_z_m_s",
        *[f"q{j + 1}_rad" for j in range(n)], *[f"qd{j + 1}_rad_s" for j in range(n)],
        "sigma_min", "lambda", "fruit_cam_x_m", "fruit_cam_y_m", "fruit_cam_z_m",
    ]
    rows = []
    for t, q, fruit in zip(record.telemetry, record.q_rad, record.fruit_cam_m):
        qd = t.qd_rad_s or (np.nan,) * n
        rows.append([
            t.t_s, t.stage or "", t.status, t.detail, t.du_px, t.dv_px, t.e_px, t.r_px, t.z_radius_m, t.z_laser_raw_m,
            t.z_laser_m, t.z_m, t.weight, t.v_z_radius_m_s, t.v_z_laser_m_s, t.laser_refusal,
            *t.v_cam_m_s, *t.v_cam_cmd_m_s, *q, *qd, t.sigma_min, t.lam, *fruit,
        ])
    return header, rows


def write_telemetry_csv(record: TrialRecord, path: Path) -> None:
    """Per-cycle telemetry as CSV."""
    header, rows = telemetry_rows(record)
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        writer.writerows(rows)


class VideoWriter:
    """MP4 of the camera view with the detection boxes, fitted circle, image centre and stage drawn on it."""

    def __init__(self, path: Path, perception: FruitPerception, fps: float) -> None:
        import cv2

        self._cv2, self.perception = cv2, perception
        self._writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), fps, (640, 480))

    def __call__(self, frame: SensorFrame, telemetry: Telemetry) -> None:
        cv2 = self._cv2
        if frame.image is None:
            return
        img = cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR)
        h, w = img.shape[:2]
        if (w, h) != (640, 480):
            img = cv2.resize(img, (640, 480))
        for b in self.perception.last_boxes:
            cv2.rectangle(img, (int(b.x0), int(b.y0)), (int(b.x1), int(b.y1)), (0, 255, 0), 1)
        fit = self.perception.last_fit
        if fit is not None:
            cv2.circle(img, (int(round(fit.u_px)), int(round(fit.v_px))), int(round(fit.edge_r_px)), (0, 255, 255), 2)
            cv2.circle(img, (int(round(fit.u_px)), int(round(fit.v_px))), 3, (0, 255, 255), -1)
        cv2.drawMarker(img, (w // 2, h // 2), (255, 255, 255), cv2.MARKER_CROSS, 20, 1)
        text = f"t={telemetry.t_s:.2f}s {telemetry.stage or '-'} e={telemetry.e_px:.1f}px z={telemetry.z_m * 1000:.0f}mm {telemetry.status}"
        cv2.putText(img, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        self._writer.write(img)

    def close(self) -> None:
        self._writer.release()


def progress_line(frame: SensorFrame, telemetry: Telemetry) -> None:
    """One status line on stderr: rewritten in place on a terminal, every half second of sim time otherwise."""
    line = (f"  t {telemetry.t_s:5.2f} s  {telemetry.stage or '-':10s} e {telemetry.e_px:6.1f} px  "
            f"z {telemetry.z_m * 1000:6.1f} mm  {telemetry.status:12s}")
    if sys.stderr.isatty():
        sys.stderr.write("\r" + line)
    elif round(telemetry.t_s / 0.04) % 12 == 0:
        sys.stderr.write(line + "\n")
    sys.stderr.flush()


def _fan_out(callbacks: list[Callable[[SensorFrame, Telemetry], None]]) -> Callable[[SensorFrame, Telemetry], None]:
    def call(frame: SensorFrame, telemetry: Telemetry) -> None:
        for callback in callbacks:
            callback(frame, telemetry)

    return call


def pick_trial(
    arm: Arm, cfg: FruitservoConfig, scenario: Scenario | SimScenario, perception: FruitPerception | None = None,
    on_cycle: Callable[[SensorFrame, Telemetry], None] | None = None, devices: Callable[[object], object] | None = None,
    servo: Servo | None = None,
) -> TrialRecord:
    """One simulated pick through the pick loop, the arm's safety layer included: a point-engine
    ``Scenario`` on its analytic observations, a MuJoCo ``SimScenario`` on rendered images through
    ``perception`` (the configured chain when not given). ``devices`` wraps the engine's devices (fault
    injection, ``experiments.faults``); ``servo`` replaces the configured one (an instrumented one)."""
    servo, safety = servo or Servo(arm, cfg), SafetyLayer(arm, cfg)
    if isinstance(scenario, Scenario):
        engine = scenario.point_sim(arm, cfg)
        return run_trial(engine, servo, None, safety, on_cycle=on_cycle, devices=devices and devices(engine))
    with scenario.make_sim(arm, cfg) as sim:
        return run_trial(sim, servo, perception or make_perception(cfg), safety, on_cycle=on_cycle,
                         devices=devices and devices(sim))


def run_sim(
    arm: Arm, cfg: FruitservoConfig, scenario: str, seed: int = 0, out_dir: Path | None = None, video: bool = False,
    progress: bool = False, randomize: bool = False,
) -> SimRun:
    """One MuJoCo pick on rendered images, perception as ``cfg.perception`` says; writes the run folder
    when ``out_dir`` is given."""
    spec = sim_scenario(scenario, arm, cfg, seed, randomize=randomize)
    perception = make_perception(cfg)
    callbacks: list[Callable[[SensorFrame, Telemetry], None]] = []
    writer = None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        if video:
            writer = VideoWriter(out_dir / "camera.mp4", perception, 1.0 / cfg.control.period_s)
            callbacks.append(writer)
    if progress:
        callbacks.append(progress_line)
    try:
        record = pick_trial(arm, cfg, spec, perception, _fan_out(callbacks))
    finally:
        if writer is not None:
            writer.close()
        if progress and sys.stderr.isatty():
            sys.stderr.write("\n")
    summary = summarize(record, cfg)
    if out_dir is not None:
        from fruitservo.plots import write_figures

        (out_dir / "config.toml").write_text(tomli_w.dumps(to_dict(cfg)))
        write_telemetry_csv(record, out_dir / "telemetry.csv")
        (out_dir / "summary.json").write_text(json.dumps(
            {"scenario": scenario, "method": cfg.control.method, "seed": seed, **summary.as_dict()}, indent=2))
        write_figures(record, out_dir, f"{scenario}, {cfg.control.method}, seed {seed}")
    return SimRun(record, summary, scenario, seed)
