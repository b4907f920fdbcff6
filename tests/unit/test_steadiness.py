"""Whether the fruit holds still: its places' motion across the line of sight, smoothed, over a window."""

import numpy as np
import pytest

from fruitservo.config import FruitservoConfig
from fruitservo.estimation.steadiness import MIN_PLACES, FruitSteadiness

CONTROL = FruitservoConfig().control
PERIOD_S = CONTROL.period_s
AXIS = np.array([0.0, 0.0, 1.0])


def _watch(places, window_s=CONTROL.steady_window_s):
    """A FruitSteadiness fed (t, place) pairs; and the last stamp."""
    steadiness = FruitSteadiness(window_s)
    for t, place in places:
        steadiness.add(t, place)
    return steadiness, places[-1][0]


def _times(n=16):
    return [k * PERIOD_S for k in range(n)]


def test_a_still_fruit_seen_with_a_pixels_noise_holds_still_and_a_slow_drift_does_not():
    rng = np.random.default_rng(3)
    for _ in range(2000):  # 0.25 mm a coordinate: about a pixel at 0.11 m with this lens
        noisy = [(t, np.array([0.1, 0.2, 0.3]) + rng.normal(0.0, 0.00025, 3)) for t in _times()]
        still, t_end = _watch(noisy)
        assert still.motion_m(t_end, AXIS) < CONTROL.steady_motion_m
        drifting, t_end = _watch([(t, p + np.array([0.004 * t, 0.0, 0.0])) for t, p in noisy])  # 4 mm/s
        assert drifting.motion_m(t_end, AXIS) > CONTROL.steady_motion_m


def test_a_drift_is_measured_at_its_length_over_the_window():
    speed = np.array([0.003, -0.004, 0.0])  # 5 mm/s across the line of sight
    steadiness, t_end = _watch([(t, t * speed) for t in _times(40)], window_s=0.5)
    span = max(t for t in _times(40) if t >= t_end - 0.5) - min(t for t in _times(40) if t >= t_end - 0.5)
    assert steadiness.motion_m(t_end, AXIS) == pytest.approx(0.005 * span, rel=1e-6)


def test_a_swing_at_its_turn_still_counts_as_motion():
    # x = A cos(w t) about its turn at t = 0: the places come and go back, their straight-line fit stands still
    amplitude, omega = 0.003, 2 * np.pi / 0.8
    times = [t - 0.2 for t in _times(11)]
    steadiness, t_end = _watch([(t, np.array([amplitude * np.cos(omega * t), 0.0, 0.0])) for t in times], 0.4)
    true_range = amplitude * (1.0 - np.cos(omega * 0.2))
    assert steadiness.motion_m(t_end, AXIS) == pytest.approx(true_range, rel=0.15)


def test_motion_along_the_line_of_sight_is_left_out():
    steadiness, t_end = _watch([(t, np.array([0.0, 0.0, 0.05 * t])) for t in _times()])
    assert steadiness.motion_m(t_end, AXIS) == pytest.approx(0.0, abs=1e-12)
    tilted = np.array([0.0, 0.6, 0.8])
    steadiness, t_end = _watch([(t, 0.05 * t * tilted) for t in _times()])
    assert steadiness.motion_m(t_end, tilted) == pytest.approx(0.0, abs=1e-12)
    assert steadiness.motion_m(t_end, AXIS) > 0.01


def test_few_places_or_old_ones_say_nothing():
    moving = [(t, np.array([0.02 * t, 0.0, 0.0])) for t in _times(MIN_PLACES - 1)]
    steadiness, t_end = _watch(moving)
    assert steadiness.motion_m(t_end, AXIS) == 0.0
    steadiness, t_end = _watch([(t, np.array([0.02 * t, 0.0, 0.0])) for t in _times(20)])
    assert steadiness.motion_m(t_end, AXIS) > 0.005
    assert steadiness.motion_m(t_end + 1.0, AXIS) == 0.0  # all older than the window
    steadiness.reset()
    assert steadiness.motion_m(t_end, AXIS) == 0.0
