"""Peak acceleration and jerk of a command stream, as the run summary and the campaign table report them."""

import numpy as np
import pytest

from fruitservo.metrics import command_rates


def test_a_ramp_and_its_stop_by_hand():
    # 0.24, 0.48, 0.48 rad/s at 40 ms steps, from rest and back to rest one period after the last:
    # accelerations 6, 6, 0, -12 rad/s^2; jerks 0, -150, -300 rad/s^3
    qd = np.array([[0.24, 0.0], [0.48, 0.0], [0.48, 0.0]])
    accel, jerk = command_rates(qd, np.array([0.04, 0.08, 0.12]), 0.04)
    assert accel == pytest.approx(12.0) and jerk == pytest.approx(300.0)


def test_the_measured_intervals_count_not_the_nominal_period():
    qd = np.array([[0.24], [0.24]])
    accel, _ = command_rates(qd, np.array([0.0, 0.08]), 0.04)  # the first from rest over one period
    assert accel == pytest.approx(6.0)
    accel, _ = command_rates(np.array([[0.24]]), np.array([0.0]), 0.02)
    assert accel == pytest.approx(12.0)
