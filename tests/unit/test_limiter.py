"""The jerk-limited command limiter: over seeded random command streams and stops every command keeps
inside the speed, acceleration and jerk limits, brakes to exact rest, and says how far it will travel."""

import numpy as np
import pytest

from fruitservo.control.limiter import JointLimiter

QD_MAX = np.array([3.14, 3.14, 3.14, 3.84, 3.84, 3.84])
ACCEL, JERK, DT = 6.0, 150.0, 0.04


def _check_stream(commands: np.ndarray) -> None:
    """Speed, mean acceleration and mean jerk over each interval, from rest."""
    qd = np.vstack([np.zeros(commands.shape[1]), commands])
    accel = np.diff(qd, axis=0) / DT
    jerk = np.diff(accel, axis=0) / DT
    assert np.all(np.abs(commands) <= QD_MAX + 1e-9)
    assert np.max(np.abs(accel)) <= ACCEL + 1e-6
    assert np.max(np.abs(jerk)) <= JERK + 1e-6


@pytest.mark.parametrize("seed", range(20))
def test_random_streams_and_stops_keep_every_limit(seed):
    rng = np.random.default_rng(seed)
    limiter = JointLimiter(QD_MAX, ACCEL, JERK)
    out = []
    for k in range(150):
        if k % 50 < 35:  # a jumpy wanted velocity, at times far past the speed limits
            wanted = rng.normal(0.0, 2.0, 6) * (5.0 if rng.random() < 0.1 else 1.0)
            out.append(limiter.step(wanted, DT))
        else:
            out.append(limiter.brake(DT))
    _check_stream(np.array(out))


@pytest.mark.parametrize("seed", range(10))
def test_a_brake_ends_at_exact_rest_where_stopping_travel_said(seed):
    rng = np.random.default_rng(100 + seed)
    limiter = JointLimiter(QD_MAX, ACCEL, JERK)
    for _ in range(int(rng.integers(3, 30))):
        limiter.step(rng.uniform(-3, 3, 6), DT)
    predicted = limiter.stopping_travel()
    travelled, previous = np.zeros(6), limiter.qd_rad_s
    for _ in range(200):
        qd = limiter.brake(DT)
        travelled += 0.5 * (previous + qd) * DT  # the profile between samples, to second order
        previous = qd
        if not np.any(qd):
            break
    assert not np.any(limiter.qd_rad_s)
    assert np.allclose(travelled, predicted, atol=0.01)


def test_the_direction_of_a_speed_limited_command_is_kept():
    limiter = JointLimiter(QD_MAX, ACCEL, JERK)
    wanted = np.array([9.0, -3.0, 1.0, 0.0, 0.5, -2.0])
    for _ in range(100):
        qd = limiter.step(wanted, DT)
    assert np.max(np.abs(qd) / QD_MAX) == pytest.approx(1.0)
    assert np.allclose(qd / np.linalg.norm(qd), wanted / np.linalg.norm(wanted), atol=1e-9)


def test_retake_steps_again_from_where_the_last_step_started():
    limiter, fresh = JointLimiter(QD_MAX, ACCEL, JERK), JointLimiter(QD_MAX, ACCEL, JERK)
    for _ in range(5):
        limiter.step(np.full(6, 2.0), DT)
        fresh.step(np.full(6, 2.0), DT)
    limiter.step(np.full(6, 2.0), DT)
    again = limiter.retake(np.full(6, -1.0), DT)
    assert np.array_equal(again, fresh.step(np.full(6, -1.0), DT))
    assert np.array_equal(limiter.state.qdd_rad_s2, fresh.state.qdd_rad_s2)


def test_stopping_travel_is_always_that_of_the_present_command():
    """Asked again after a step, an undo or a retake, the travel is the present command's (it is kept between asks),
    the same as a limiter that never asked before."""
    rng = np.random.default_rng(7)
    limiter = JointLimiter(QD_MAX, ACCEL, JERK)
    for k in range(40):
        wanted = rng.uniform(-3, 3, 6)
        limiter.stopping_travel()
        limiter.step(wanted, DT)
        moved = limiter.stopping_travel()
        if k % 3 == 1:
            limiter.undo()
        elif k % 3 == 2:
            limiter.retake(0.5 * wanted, DT)
        fresh = JointLimiter(QD_MAX, ACCEL, JERK)
        fresh.state = limiter.state
        assert np.array_equal(limiter.stopping_travel(), fresh.stopping_travel())
        assert k % 3 != 0 or np.array_equal(limiter.stopping_travel(), moved)
