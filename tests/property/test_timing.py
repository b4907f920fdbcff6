"""Timing from the clock: the servo takes each command to last the interval it measures, so the joints'
acceleration stays inside its limit whatever the camera's rate; a repeated or older stamp is dropped
with its reason, and only a run of them is a fault."""

import numpy as np
import pytest

from fruitservo.backends.safety import SafetyLayer
from fruitservo.config import FruitservoConfig, from_dict
from fruitservo.control.servo import Servo, Status
from fruitservo.loop import run_trial
from fruitservo.robot.arm import load_arm
from fruitservo.sim.devices import EngineDevices
from fruitservo.sim.scenarios import paper_nonsingular

ARM = load_arm("jaka_zu3")
CFG = FruitservoConfig()


class JitteredClock(EngineDevices):
    """The engine's devices on a clock whose ticks come at ``rate_hz`` jittered by 20 % (a camera whose
    frames do not come at control.period_s)."""

    def __init__(self, engine, rate_hz, rng):
        self.rate_hz, self.rng, self.t = rate_hz, rng, 0.0
        super().__init__(engine)

    def sense(self):
        self.t += (1.0 / self.rate_hz) * self.rng.uniform(0.8, 1.2)
        return super().sense()

    def time_s(self):
        return self.t


@pytest.mark.parametrize("rate_hz", [15, 25, 30, 50])
def test_peak_joint_acceleration_stays_inside_the_limit_at_any_camera_rate(rate_hz):
    """The paper's pick through the pick loop and the safety layer, the point engine run at ``rate_hz``
    (the servo's control.period_s left at 40 ms) with stamps jittered by 20 %: the acceleration from
    successive commands over the measured intervals is inside the limit."""
    plant = from_dict({"control": {"period_s": 1.0 / rate_hz, "finish_gain_max_s": 7.0}})  # the engine: the camera's rate
    sim = paper_nonsingular(ARM, plant).point_sim(ARM, plant)
    servo = Servo(ARM, CFG)
    record = run_trial(sim, servo, safety=SafetyLayer(ARM, CFG), max_cycles=int(10 * rate_hz),
                       devices=JitteredClock(sim, rate_hz, np.random.default_rng(rate_hz)))
    t, qd = np.array(record.t_s), np.array(record.commands)
    peak = float(np.max(np.max(np.abs(np.diff(qd, axis=0)), axis=1) / np.diff(t)))
    print(f"\n{rate_hz} Hz, stamps jittered 20 %: peak joint acceleration {peak:.3f} rad/s^2")
    assert servo.status is Status.REACHED and all(s.ok for s in record.safety)
    assert peak <= CFG.limits.joint_accel_rad_s2 * (1 + 1e-6), peak


def test_a_repeated_stamp_is_dropped_with_its_reason_and_the_pick_goes_on():
    sim = paper_nonsingular(ARM, CFG).point_sim(ARM, CFG)
    servo = Servo(ARM, CFG)
    for _ in range(20):
        frame = sim.sense()
        qd, tel = servo.step(frame.observation, frame.laser_range_m, frame.q_rad, frame.t_s)
        sim.apply(qd)
    frame = sim.sense()
    again, tel = servo.step(frame.observation, frame.laser_range_m, frame.q_rad, frame.t_s - 0.04)  # an older one
    assert tel.status is Status.RUNNING and "input dropped" in tel.detail and "stamp" in tel.detail
    assert np.array_equal(again, qd)  # the last command stands
    for _ in range(400):
        frame = sim.sense()
        qd, tel = servo.step(frame.observation, frame.laser_range_m, frame.q_rad, frame.t_s)
        sim.apply(qd)
        if servo.status is not Status.RUNNING:
            break
    assert servo.status is Status.REACHED
