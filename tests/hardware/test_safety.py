"""The safety layer: fault injection through the pick loop, latches, stamps, malformed commands, and
seeded hostile command streams that must never take a joint past its limit or the camera out of its box."""

import math

import numpy as np
import pytest

from fruitservo.backends.safety import SafetyLayer, Stop, StreamWatch
from fruitservo.config import ConfigError, FruitservoConfig, from_dict
from fruitservo.control.servo import Servo
from fruitservo.experiments.faults import FAULTS, passed, run_fault_table, summarize_faults
from fruitservo.loop import Inputs, PickLoop, run_devices
from fruitservo.backends.protocols import JointReading
from fruitservo.sim.devices import EngineDevices
from fruitservo.sim.scenarios import paper_nonsingular

CFG = FruitservoConfig()
ACCEL, PERIOD = CFG.limits.joint_accel_rad_s2, CFG.control.period_s
Q_START = np.deg2rad([0.0, 163.8, 56.2, -28.0, 106.5, 0.0])


def fresh(layer, t):
    """Every stream stamped at ``t``."""
    for stream in ("image", "range", "joints"):
        layer.receive(stream, t, t)


@pytest.mark.parametrize("engine, trials", [("point", 6), ("mujoco", 1)])
def test_every_fault_ends_at_rest_inside_the_limits_with_its_reason(engine, trials):
    rows = run_fault_table(engine, trials, workers=1)
    failed = [r for r in rows if not passed(r)]
    assert not failed, failed[:3]
    assert sum(r["engaged"] for r in rows) == trials * len(FAULTS)
    for line in summarize_faults(rows):
        assert line["median_speed_at_onset_rad_s"] > 0.05 or line["fault"] == "workspace"  # the arm was moving


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["point", "mujoco"])
def test_fault_table_300_trials_per_fault(engine):
    rows = run_fault_table(engine, 300, workers=2)
    assert all(passed(r) for r in rows)


def test_estop_latches_until_reset_and_a_start_does_not_move_the_arm(jaka):
    safety = SafetyLayer(jaka, CFG)
    loop = PickLoop(Servo(jaka, CFG), safety, active=False)
    safety.estop("test")
    for k in range(5):
        t = PERIOD * k
        fresh(safety, t)
        out, status = safety.filter(np.full(6, 0.1), Q_START, t)
        assert not np.any(out) and status.latched and Stop.ESTOP in status.reasons
    assert "reset first" in loop.start() and not loop.active
    assert loop.reset() == ""
    fresh(safety, 0.2)
    out, status = safety.filter(np.full(6, 0.5), Q_START, 0.2)
    assert status.ok and np.allclose(out, np.full(6, ACCEL * PERIOD))  # the first step after rest: one acceleration step


def test_stamps_from_the_future_repeated_or_out_of_order_are_refused():
    watch = StreamWatch("image", 0.02)
    assert watch.receive(1.00, 1.00)
    assert not watch.receive(1.00, 1.04) and "not newer" in watch.refused
    assert not watch.receive(0.98, 1.04) and "not newer" in watch.refused
    assert not watch.receive(1.50, 1.04) and "ahead of the clock" in watch.refused
    assert not watch.receive(math.nan, 1.04) and "not a finite" in watch.refused
    assert watch.receive(1.05, 1.04)  # within the tolerance
    assert watch.age_s(1.20) == pytest.approx(0.15)


def test_a_stale_input_brakes_and_motion_resumes_once_fresh(jaka):
    safety = SafetyLayer(jaka, CFG)
    out = np.zeros(6)
    for k in range(10):
        fresh(safety, PERIOD * k)
        out, status = safety.filter(np.full(6, 0.2), Q_START, PERIOD * k)
    assert status.ok and np.allclose(out, 0.2)
    speeds = []
    for k in range(10, 20):  # the image stream stops
        t = PERIOD * k
        safety.receive("range", t, t), safety.receive("joints", t, t)
        out, status = safety.filter(np.full(6, 0.2), Q_START, t)
        speeds.append(out[0])
    assert Stop.STALE_IMAGE in status.reasons and not status.latched and "old" in status.detail
    assert speeds[-1] == 0.0 and np.all(np.diff(speeds) <= 1e-12)
    fresh(safety, 0.8)
    out, status = safety.filter(np.full(6, 0.2), Q_START, 0.8)
    assert status.ok and 0.0 < out[0] <= ACCEL * PERIOD + 1e-12  # ramped, not a jump


@pytest.mark.parametrize("late_s", [0.0, 2.0 * CFG.safety.max_input_age_s])
def test_on_hardware_a_command_is_judged_when_it_goes_out(jaka, late_s):
    """``run_devices`` with a ``send_clock`` (hardware) reads it when each command goes out: a cycle that took longer
    than ``safety.max_input_age_s`` (here every one, the send clock ``late_s`` after the cycle's start) sends its
    command on readings that old, and the safety layer brakes it; sent in time, the same pick moves the arm."""
    devices = EngineDevices(paper_nonsingular(jaka, CFG).point_sim(jaka, CFG))
    loop, cycles = PickLoop(Servo(jaka, CFG), SafetyLayer(jaka, CFG)), []
    run_devices(loop, devices.camera, devices.laser, devices.arm, devices.clock, PERIOD, cycles.append, max_cycles=25,
                send_clock=lambda: devices.time_s() + late_s)
    moved = [c for c in cycles if np.any(c.command_rad_s)]
    if late_s:
        assert not moved and all(Stop.STALE_IMAGE in c.safety.reasons for c in cycles)
    else:
        assert len(moved) > 10 and all(c.safety.ok for c in cycles)


@pytest.mark.parametrize("command", [np.zeros(5), np.zeros(7), np.zeros((2, 6)), "fast", None, [1, 2, "x", 4, 5, 6],
                                     np.full(6, 1j), object()])
def test_a_command_of_the_wrong_shape_latches_a_stop_with_its_reason(jaka, command):
    safety = SafetyLayer(jaka, CFG)
    fresh(safety, 0.0)
    out, status = safety.filter(command, Q_START, 0.0)
    assert not np.any(out) and status.latched and Stop.BAD_COMMAND in status.reasons
    assert "command" in status.detail and "6" in status.detail


def test_hostile_command_streams_never_cross_a_joint_limit_or_leave_the_box(jaka):
    """2000 seeded streams of random and adversarial commands on an ideal velocity-tracking arm (jittered
    intervals): no joint past its hard limit, the camera never outside the box, every step inside the
    acceleration limit over its interval."""
    rng = np.random.default_rng(3)
    lim = jaka.limits
    box_half = 0.12
    worst_outside, worst_accel = 0.0, 0.0
    for case in range(2000):
        q = rng.uniform(lim.q_min_rad + 0.1, lim.q_max_rad - 0.1)
        p0 = (jaka.T_base_ee(q) @ CFG.hand_eye.T_ee_cam)[:3, 3]
        cfg = from_dict({"safety": {"workspace_min_m": list(p0 - box_half), "workspace_max_m": list(p0 + box_half)}})
        safety = SafetyLayer(jaka, cfg)
        t, last = 0.0, np.zeros(6)
        style = case % 3
        for k in range(40):
            if style == 0:    # random, full scale
                wanted = rng.uniform(-1, 1, 6) * lim.qd_max_rad_s
            elif style == 1:  # one joint flat out towards its nearest limit
                j = int(np.argmin(np.minimum(q - lim.q_min_rad, lim.q_max_rad - q)))
                wanted = np.zeros(6)
                wanted[j] = lim.qd_max_rad_s[j] * (1 if lim.q_max_rad[j] - q[j] < q[j] - lim.q_min_rad[j] else -1)
            else:             # a steady random direction
                wanted = (rng.uniform(-1, 1, 6) if k == 0 else wanted)
                wanted = wanted / np.max(np.abs(wanted)) * lim.qd_max_rad_s
            dt = PERIOD * rng.uniform(0.8, 1.2)
            fresh(safety, t)
            out, _ = safety.filter(wanted, q, t)
            worst_accel = max(worst_accel, float(np.max(np.abs(out - last))) / (dt if k else PERIOD))
            q = q + out * dt  # the arm runs this command until the next one
            t += dt
            last = out
            assert np.all(q >= lim.q_min_rad) and np.all(q <= lim.q_max_rad), (case, k, q)
            p = (jaka.T_base_ee(q) @ CFG.hand_eye.T_ee_cam)[:3, 3]
            worst_outside = max(worst_outside, float(np.max(np.abs(p - p0))) - box_half)
    assert worst_outside <= 0.0, worst_outside
    # A step follows the layer's own measured interval, and the arm then ran for the jittered one: the
    # acceleration over the interval that preceded the step stays inside 1.2 / 0.8 of the limit.
    assert worst_accel <= ACCEL * 1.5 + 1e-9


def test_the_safety_parameters_are_config_values_refused_by_name():
    with pytest.raises(ConfigError, match="safety.workspace_max_m"):
        from_dict({"safety": {"workspace_min_m": [0.0, 0.0, 0.0], "workspace_max_m": [0.1, -0.1, 0.1]}})
    with pytest.raises(ConfigError, match="safety.max_input_age_s"):
        from_dict({"safety": {"max_input_age_s": -1.0}})
    with pytest.raises(ConfigError, match="safety.max_input_age_s"):
        from_dict({"safety": {"max_input_age_s": 0.01}})  # shorter than a control period


def test_the_loop_drops_a_refused_joint_state_with_its_reason(jaka):
    loop = PickLoop(Servo(jaka, CFG), SafetyLayer(jaka, CFG))
    first = loop.cycle(Inputs(0.0, JointReading(Q_START, 0.0)))
    assert first.dropped == ()
    again = loop.cycle(Inputs(0.04, JointReading(Q_START, 0.0)))
    assert again.dropped and "not newer" in again.dropped[0]
    future = loop.cycle(Inputs(0.08, JointReading(Q_START, 5.0)))
    assert future.dropped and "ahead of the clock" in future.dropped[0]


def test_no_joint_state_yet_brakes_without_latching(jaka):
    loop = PickLoop(Servo(jaka, CFG), SafetyLayer(jaka, CFG))
    waiting = loop.cycle(Inputs(0.0))
    assert not np.any(waiting.command_rad_s) and Stop.STALE_JOINTS in waiting.safety.reasons
    assert not waiting.safety.latched and waiting.telemetry is None
    moving = loop.cycle(Inputs(0.04, JointReading(Q_START, 0.04)))
    assert moving.safety.latched is False and Stop.STALE_JOINTS not in moving.safety.reasons
