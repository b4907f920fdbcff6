"""Seeded fuzz of ``Servo.step`` with hostile arguments: it never raises, and every command is finite,
inside the speed limit, inside one acceleration step and one jerk step of the last ones, and once
stopped it gains no more speed than a jerk-limited brake must (the acceleration it had winds down
first) and comes to rest in the time such a brake takes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fruitservo.config import FruitservoConfig
from fruitservo.control.servo import DT_RANGE, FruitObservation, Servo, Status
from fruitservo.robot.arm import load_arm

ARM = load_arm("jaka_zu3")
CFG = FruitservoConfig()
QD_MAX = ARM.limits.qd_max_rad_s * CFG.limits.joint_speed_fraction
DT = CFG.control.period_s
ACCEL, JERK = CFG.limits.joint_accel_rad_s2, CFG.limits.joint_jerk_rad_s3
LONGEST = DT_RANGE[1] * DT  # the longest interval a command is taken to last, whatever the stamps say
STEP_MAX = ACCEL * LONGEST
JERK_STEP_MAX = JERK * LONGEST * LONGEST  # the most two successive velocity steps may differ
BRAKE_GAIN = ACCEL * ACCEL / (2.0 * JERK)  # speed a brake may still gain while its acceleration winds down
START_Q = np.deg2rad([0.0, 163.8, 56.2, -28.0, 106.5, 0.0])

HOSTILE_NUMBERS = (math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0, 1e-300, 1e300, -1e300, 10**400, True,
                   "1.0", None, 1 + 2j, np.float32(3.0), np.int64(7), np.array([1.0]), [1.0], {}, object())


class Hostile:
    """Draws the arguments of one call: mostly plausible values, often hostile ones."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def _number(self, lo: float, hi: float) -> object:
        if self.rng.random() < 0.25:
            return HOSTILE_NUMBERS[self.rng.integers(len(HOSTILE_NUMBERS))]
        return float(self.rng.uniform(lo, hi))

    def observation(self) -> object:
        roll = self.rng.random()
        if roll < 0.1:
            return None
        if roll < 0.15:
            return HOSTILE_NUMBERS[self.rng.integers(len(HOSTILE_NUMBERS))]  # not an observation at all
        if roll < 0.6:  # near the image centre, the usual case during a pick
            return FruitObservation(float(self.rng.normal(319.5, 30)), float(self.rng.normal(239.5, 30)),
                                    float(self.rng.uniform(30, 250)))
        return FruitObservation(self._number(-2000, 2000), self._number(-2000, 2000), self._number(-10, 2000),
                                self._number(-1, 2))

    def laser(self) -> object:
        return None if self.rng.random() < 0.1 else self._number(-0.5, 1.5)

    def joints(self, q: np.ndarray) -> object:
        roll = self.rng.random()
        if roll < 0.8:
            return q + self.rng.normal(0, 0.01, 6)
        options = (q[:5], np.r_[q, 0.0], q.astype(complex) + 1j, q.astype(str), np.array([q, q]), [math.nan] * 6,
                   [math.inf] * 6, None, "q", list(q), tuple(q), np.full(6, 1e300), q.reshape(2, 3), {"q": q})
        return options[self.rng.integers(len(options))]

    def time(self, t: float) -> tuple[object, float]:
        roll = self.rng.random()
        if roll < 0.85:
            t += float(self.rng.uniform(0.0, 0.08))
            return t, t
        choice = HOSTILE_NUMBERS[self.rng.integers(len(HOSTILE_NUMBERS))]
        return (t - 1.0 if roll < 0.9 else choice), t


def fuzz(seed: int, calls: int) -> dict[str, int]:
    """Run ``calls`` hostile steps on fresh servos (a new pick every 200 calls); count what happened."""
    gen, counts = Hostile(seed), {"calls": 0, "stopped": 0}
    servo, previous, step_before, t, stop = Servo(ARM, CFG), np.zeros(6), np.zeros(6), 0.0, None
    q = START_Q.copy()
    for k in range(calls):
        if k % 200 == 0:
            servo.reset()
            previous, step_before, stop, q = np.zeros(6), np.zeros(6), None, START_Q + gen.rng.normal(0, 0.2, 6)
        stamp, t = gen.time(t)
        qd, tel = servo.step(gen.observation(), gen.laser(), gen.joints(q), stamp)
        counts["calls"] += 1
        assert isinstance(qd, np.ndarray) and qd.shape == (6,) and qd.dtype == float
        assert np.all(np.isfinite(qd)), (k, qd)
        assert np.all(np.abs(qd) <= QD_MAX + 1e-9), (k, qd)
        step = qd - previous
        assert np.max(np.abs(step)) <= STEP_MAX + 1e-9, (k, qd, previous)
        assert np.max(np.abs(step - step_before)) <= JERK_STEP_MAX + 1e-9, (k, step, step_before)
        assert tel.status is servo.status
        if servo.status is not Status.RUNNING:
            if stop is None:
                stop, counts["stopped"] = (k, np.abs(previous)), counts["stopped"] + 1
            assert np.all(np.abs(qd) <= stop[1] + BRAKE_GAIN + 1e-9), "a stopped servo sped up past its brake"
            cycles_to_rest = (np.max(stop[1]) + BRAKE_GAIN) / (ACCEL * DT_RANGE[0] * DT) + 2.0 * ACCEL / JERK / (DT_RANGE[0] * DT) + 2
            if k - stop[0] > cycles_to_rest:
                assert not np.any(qd), "a stopped servo is still moving"
        q = q + qd * DT
        previous, step_before = qd, step
    return counts


@pytest.mark.parametrize("seed", range(4))
def test_hostile_calls_never_raise_and_commands_stay_inside_the_limits(seed):
    counts = fuzz(seed, 1000)
    assert counts["calls"] == 1000 and counts["stopped"] > 0  # the hostile inputs do stop picks


@pytest.mark.slow
def test_hostile_fuzz_of_100k_calls():
    counts = [fuzz(100 + seed, 10_000) for seed in range(10)]
    assert sum(c["calls"] for c in counts) == 100_000


def test_a_crafted_radius_that_would_put_the_fruit_behind_the_lead_is_refused():
    """A huge image radius gave a radius depth below the actuation lead (a division by zero once)."""
    servo = Servo(ARM, CFG)
    t, qd = 0.0, np.zeros(6)
    for _ in range(10):  # get moving towards an ordinary fruit first
        t += 0.04
        qd, _ = servo.step(FruitObservation(400.0, 300.0, 60.0), None, START_Q, t)
    assert np.any(qd)
    for r_px in (437.8666, 1e9, 0.0, -5.0):
        t += 0.04
        qd2, tel = servo.step(FruitObservation(400.0, 300.0, r_px), None, START_Q, t)
        assert tel.status is Status.RUNNING and "radius" in tel.detail and "slowing down" in tel.detail
        assert np.all(np.abs(qd2) <= np.abs(qd) + 1e-12)
        qd = qd2


def test_a_complex_joint_state_is_refused_not_cut_to_its_real_part():
    servo = Servo(ARM, CFG)
    qd, tel = servo.step(FruitObservation(330.0, 230.0, 60.0), None, START_Q + 0.1j, 0.04)
    assert tel.status is Status.RUNNING and "input dropped" in tel.detail and "complex" in tel.detail
    assert not np.any(qd)
    for k in range(CFG.limits.max_dropped_inputs):  # a run of them is a fault
        qd, tel = servo.step(FruitObservation(330.0, 230.0, 60.0), None, START_Q + 0.1j, 0.08 + 0.04 * k)
    assert tel.status is Status.SENSOR_FAULT and "in a row" in tel.detail and not np.any(qd)


def test_a_fruit_imaged_smaller_than_a_pixel_is_no_target():
    """Hypothesis found r = 1.7e-169 px: its depth f r_a / r overflowed the reachability search."""
    servo = Servo(ARM, CFG)
    qd, tel = servo.step(FruitObservation(0.0, 0.0, 1.6518632956666932e-169), None, np.zeros(6), 0.0)
    assert tel.status is Status.RUNNING and "radius" in tel.detail and not np.any(qd)
    qd, tel = servo.step(FruitObservation(320.0, 240.0, 1.0), None, START_Q, 0.04)  # 20 m away
    assert tel.status is Status.UNREACHABLE and not np.any(qd)
