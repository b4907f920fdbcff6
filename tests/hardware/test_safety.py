"""Fault injection through the safety layer on closed-loop runs of the point engine."""

import numpy as np
import pytest

from fruitservo.backends.safety import SafetyLayer, SafetyParams, Stop
from fruitservo.config import FruitservoConfig
from fruitservo.control.servo import Servo
from fruitservo.sim.scenarios import paper_nonsingular

CFG = FruitservoConfig()
STEP = CFG.limits.joint_accel_rad_s2 * CFG.control.period_s


def run_with_fault(jaka, fault, at_s=1.0, params=None):
    """The paper pick with the servo's commands going through the safety layer; returns (commands, statuses)."""
    sim = paper_nonsingular(jaka, CFG).point_sim(jaka, CFG)
    servo, safety = Servo(jaka, CFG), SafetyLayer(jaka, CFG, params)
    stamps = {"image": 0.0, "range": 0.0, "joints": 0.0}
    frozen = None
    commands, statuses = [], []
    for _ in range(150):
        frame = sim.sense()
        t = frame.t_s
        faulty = t >= at_s
        for key in stamps:
            stamps[key] = t
        obs, q = frame.observation, frame.q_rad
        if faulty and fault == "frozen camera":
            frozen = frozen or (obs, stamps["image"])
            obs, stamps["image"] = frozen[0], at_s  # the same picture again and again
        if faulty and fault == "dead laser":
            stamps["range"] = at_s
        if faulty and fault == "stalled joints":
            stamps["joints"] = at_s
        if faulty and fault == "e-stop" and not safety._latch.reasons:
            safety.estop("test button")
        qd, _ = servo.step(obs, frame.laser_range_m if not (faulty and fault == "dead laser") else None, q, t)
        out, status = safety.filter(qd, q, t, stamps["image"], stamps["range"], stamps["joints"])
        commands.append(out)
        statuses.append(status)
        sim.apply(out)
    return np.array(commands), statuses


@pytest.mark.parametrize(
    ("fault", "reason"),
    [("frozen camera", Stop.STALE_IMAGE), ("dead laser", Stop.STALE_RANGE), ("stalled joints", Stop.STALE_JOINTS),
     ("e-stop", Stop.ESTOP)],
)
def test_each_fault_brings_the_arm_to_rest_inside_the_limits(jaka, fault, reason):
    commands, statuses = run_with_fault(jaka, fault)
    assert np.all(np.isfinite(commands))
    assert np.all(np.abs(commands) <= jaka.limits.qd_max_rad_s + 1e-12)
    assert np.max(np.abs(np.diff(commands, axis=0))) <= STEP + 1e-9
    assert np.any(np.abs(commands[20]) > 0.05)        # it was moving when the fault came
    assert not np.any(commands[-1])                     # and is at rest now
    stopped = [s for s in statuses[30:] if not s.ok]
    assert stopped and all(reason in s.reasons for s in stopped) and all(s.detail for s in stopped)


def test_estop_latches_until_reset(jaka):
    safety = SafetyLayer(jaka, CFG)
    q = np.deg2rad([0.0, 163.8, 56.2, -28.0, 106.5, 0.0])
    safety.estop("test")
    for k in range(5):
        out, status = safety.filter(np.full(6, 0.1), q, 0.04 * k, 0.04 * k, 0.04 * k, 0.04 * k)
        assert not np.any(out) and status.latched and Stop.ESTOP in status.reasons
    safety.reset()
    out, status = safety.filter(np.full(6, 0.1), q, 0.2, 0.2, 0.2, 0.2)
    assert status.ok and np.allclose(out, 0.1 * np.minimum(1.0, STEP / 0.1))


def test_workspace_box_and_non_finite_commands_latch(jaka):
    q = np.deg2rad([0.0, 163.8, 56.2, -28.0, 106.5, 0.0])
    small = SafetyLayer(jaka, CFG, SafetyParams(workspace_min_m=(-0.1, -0.1, 0.0), workspace_max_m=(0.1, 0.1, 0.5)))
    out, status = small.filter(np.zeros(6), q, 0.0, 0.0, 0.0, 0.0)
    assert Stop.WORKSPACE in status.reasons and "outside" in status.detail
    layer = SafetyLayer(jaka, CFG)
    out, status = layer.filter(np.array([np.nan, 0, 0, 0, 0, 0]), q, 0.0, 0.0, 0.0, 0.0)
    assert Stop.NON_FINITE in status.reasons and np.all(np.isfinite(out))
    out, status = layer.filter(np.zeros(6), q, 0.04, 0.04, 0.04, 0.04)
    assert status.latched  # stays stopped after the bad command


def test_joint_margin(jaka):
    q = np.deg2rad([0.0, 163.8, 56.2, -28.0, 106.5, 0.0])
    q[2] = jaka.limits.q_max_rad[2] - 0.01
    out, status = SafetyLayer(jaka, CFG).filter(np.zeros(6), q, 0.0, 0.0, 0.0, 0.0)
    assert Stop.JOINT_MARGIN in status.reasons and "joint3" in status.detail
