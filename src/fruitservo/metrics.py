"""Scores of one trial: times, final positioning error (the paper's Table 1 figures), orientation drift, peaks."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from fruitservo.config import FruitservoConfig
from fruitservo.control.servo import Status
from fruitservo.control.stages import Stage
from fruitservo.geometry import Array, matrix_to_rpy, transform_point
from fruitservo.loop import TrialRecord
from fruitservo.robot.arm import Arm

SUCCESS_ERROR_M = 0.005  # a pick counts as a success when it reached z* with a combined error under this
SAFETY_STOP = "safety stop"  # a trial's status when the arm's safety layer latched a stop before the servo ended


@dataclass(frozen=True, slots=True)
class TrialSummary:
    """One trial's figures. Times in s, positions and errors in mm, drift in rad, speeds in rad/s."""

    status: str
    detail: str
    success: bool
    motion_time_s: float
    alignment_time_s: float
    approach_time_s: float
    final_x_mm: float
    final_y_mm: float
    final_z_mm: float
    error_x_mm: float
    error_y_mm: float
    error_z_mm: float
    error_mm: float
    drift_roll_rad: float
    drift_pitch_rad: float
    drift_yaw_rad: float
    peak_joint_speed_rad_s: float   # of the commands the arm got (after the safety layer)
    peak_joint_accel_rad_s2: float  # from successive commands over their measured intervals, from and to rest
    peak_joint_jerk_rad_s3: float
    peak_camera_speed_m_s: float    # the camera's true speed, from its positions cycle to cycle
    min_sigma: float
    cycles: int
    radius_est_mm: float    # the fruit's radius the servo ended with (R-hat, or r_a when fixed)
    radius_sigma_mm: float  # its standard deviation
    nearest_mm: float       # the camera's least distance to the fruit's true centre over the trial, at rest included

    def as_dict(self) -> dict:
        """Plain dict for JSON."""
        return asdict(self)


def command_rates(qd: np.ndarray, t_s: np.ndarray, period_s: float) -> tuple[float, float]:
    """Peak |acceleration| and |jerk| of a command stream (rows of joint speeds at stamps ``t_s``), from
    rest before the first command and to rest after the last, rad/s^2 and rad/s^3."""
    n = qd.shape[1]
    qd = np.vstack([np.zeros(n), qd, np.zeros(n)])
    dt = np.diff(np.concatenate([[t_s[0] - period_s], t_s, [t_s[-1] + period_s]]))
    dt[dt <= 0.0] = period_s  # a dropped input repeats its stamp: the command stood one period more
    accel = np.diff(qd, axis=0) / dt[:, None]
    jerk = np.diff(accel, axis=0) / (0.5 * (dt[1:] + dt[:-1]))[:, None]
    return float(np.max(np.abs(accel))), float(np.max(np.abs(jerk))) if len(jerk) else 0.0


def camera_speeds(record: TrialRecord) -> np.ndarray:
    """The camera's true speed over each interval between recorded cycles, m/s (joint moves included)."""
    if len(record.T_world_cam) < 2:
        return np.zeros(0)
    p = np.array([T[:3, 3] for T in record.T_world_cam])
    return np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(np.array(record.t_s))


def summarize(record: TrialRecord, cfg: FruitservoConfig) -> TrialSummary:
    """The paper's Table 1 figures from a recorded trial.

    Motion time runs from the first cycle to the cycle at which the servo declared its end (or the
    arm's safety layer latched a stop, if that came first: status ``safety stop``, with the layer's
    reason); alignment time to the first cycle in the approach stage. The final position is the fruit
    centre in the camera frame once the arm is at rest; the error is that minus (0, 0, z*). The peaks
    are those of the commands the arm got, and the camera's true speed. The nearest approach is the
    camera's least distance to the fruit's true centre at any recorded cycle or at rest: under the fruit's
    radius, the camera went into the fruit, whatever the status says.
    """
    tel = record.telemetry
    assert record.final_fruit_cam_m is not None and record.final_T_world_cam is not None, "an unfinished trial"
    t0 = tel[0].t_s
    end = next((x for x in tel if x.status is not Status.RUNNING), tel[-1])
    status, detail = str(end.status), end.detail
    latch = next((k for k, verdict in enumerate(record.safety) if verdict.latched), None)
    if latch is not None and (end.status is Status.RUNNING or record.t_s[latch] < end.t_s):
        verdict = record.safety[latch]
        status, detail = SAFETY_STOP, "; ".join([*(str(r) for r in verdict.reasons), verdict.detail])
        end = next((x for x in tel if x.t_s >= record.t_s[latch]), tel[-1])
    approach = next((x for x in tel if x.stage is Stage.APPROACH), None)
    motion = end.t_s - t0
    alignment = (approach.t_s - t0) if approach is not None else float("nan")
    final = record.final_fruit_cam_m * 1000.0
    error = final - np.array([0.0, 0.0, cfg.control.z_star_m * 1000.0])
    drift = matrix_to_rpy(record.T_world_cam[0][:3, :3].T @ record.final_T_world_cam[:3, :3])
    qd = np.array(record.commands)
    accel, jerk = command_rates(qd, np.array(record.t_s), cfg.control.period_s)
    camera = camera_speeds(record)
    sigmas = [x.sigma_min for x in tel if np.isfinite(x.sigma_min)]
    nearest = min(float(np.linalg.norm(p)) for p in [*record.fruit_cam_m, record.final_fruit_cam_m])
    combined = float(np.linalg.norm(error))
    last = tel[-1]
    return TrialSummary(
        status=status, detail=detail,
        success=status == str(Status.REACHED) and combined <= SUCCESS_ERROR_M * 1000.0,
        motion_time_s=motion, alignment_time_s=alignment, approach_time_s=motion - alignment,
        final_x_mm=float(final[0]), final_y_mm=float(final[1]), final_z_mm=float(final[2]),
        error_x_mm=float(error[0]), error_y_mm=float(error[1]), error_z_mm=float(error[2]), error_mm=combined,
        drift_roll_rad=float(drift[0]), drift_pitch_rad=float(drift[1]), drift_yaw_rad=float(drift[2]),
        peak_joint_speed_rad_s=float(np.max(np.abs(qd))), peak_joint_accel_rad_s2=accel, peak_joint_jerk_rad_s3=jerk,
        peak_camera_speed_m_s=float(camera.max(initial=0.0)), min_sigma=float(min(sigmas)) if sigmas else float("nan"),
        cycles=len(tel), radius_est_mm=last.radius_m * 1000.0, radius_sigma_mm=last.radius_sigma_m * 1000.0,
        nearest_mm=nearest * 1000.0,
    )


def link_in_fruit(arm: Arm, T_ee_cam: Array, record: TrialRecord, radius_m: float) -> str:
    """The first of the arm's links whose collision geometry went into the fruit (its true centre at each recorded
    cycle, ``radius_m``) over the trial, or '': the point engine lets a link pass through the fruit as it lets the
    camera (``TrialSummary.nearest_mm``), and a link sweeping through it on a joint move is as much a collision."""
    for q, fruit_cam in zip(record.q_rad, record.fruit_cam_m):
        T_base_cam = arm.T_base_ee(q) @ T_ee_cam
        link = arm.link_inside(q, [(transform_point(T_base_cam, fruit_cam), radius_m)])
        if link is not None:
            return link
    return ""
