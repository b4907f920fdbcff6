"""Damped least squares (eq. 15-16) and the joint-velocity limiter."""

import numpy as np
import pytest

from fruitservo.control.dls import decelerate, dls_joint_velocity, limit_joint_velocity
from fruitservo.sim.scenarios import PAPER_START_Q_DEG


def test_plain_inverse_away_from_singularities(jaka):
    q = np.deg2rad(PAPER_START_Q_DEG)
    J = jaka.jacobian_base(q)
    twist = np.array([0.05, -0.02, 0.1, 0, 0, 0])
    sol = dls_joint_velocity(J, twist, 0.25, 0.30, 1000.0)
    assert sol.lam == 0.0 and sol.sigma_min > 0.3
    assert sol.qd_rad_s == pytest.approx(np.linalg.solve(J, twist))


def test_damping_engages_and_stays_bounded_at_an_exact_singularity(jaka):
    q = np.deg2rad([20, 70, -60, 30, 0, 10])  # q5 = 0
    J = jaka.jacobian_base(q)
    sol = dls_joint_velocity(J, np.array([0.0, 0.1, 0.0, 0, 0, 0]), 0.25, 0.30, 1000.0)
    assert sol.sigma_min < 1e-4 and sol.lam == pytest.approx(0.25, rel=1e-3)
    assert np.all(np.isfinite(sol.qd_rad_s)) and np.max(np.abs(sol.qd_rad_s)) < 10.0


def test_the_length_unit_decides_whether_damping_engages(jaka):
    q = np.deg2rad(PAPER_START_Q_DEG)
    J, twist = jaka.jacobian_base(q), np.array([0.0, 0.0, 0.1, 0, 0, 0])
    assert dls_joint_velocity(J, twist, 0.25, 0.30, 1000.0).lam == 0.0
    assert dls_joint_velocity(J, twist, 0.25, 0.30, 1.0).lam > 0.0


def test_speed_limit_scales_the_whole_vector():
    qd = limit_joint_velocity(np.array([6.0, 1.0, -3.0]), np.array([6.0, 1.0, -3.0]) / 2, np.array([3.0, 3.0, 3.0]), 1e9, 0.04)
    assert qd == pytest.approx([3.0, 0.5, -1.5])


def test_acceleration_limit_keeps_the_direction_of_motion():
    qd = limit_joint_velocity(np.array([2.0, 1.0, 0.0]), np.zeros(3), np.full(3, 3.0), 5.0, 0.04)
    assert qd == pytest.approx([0.2, 0.1, 0.0])


def test_reversal_moves_by_the_allowed_change():
    prev = np.array([1.0, 0.0])
    qd = limit_joint_velocity(np.array([-1.0, 0.0]), prev, np.full(2, 3.0), 5.0, 0.04)
    assert qd == pytest.approx([0.8, 0.0])


def test_decelerate_reaches_rest_inside_the_limit():
    qd = np.array([1.0, -0.5, 0.25])
    steps = 0
    while np.any(qd):
        nxt = decelerate(qd, 5.0, 0.04)
        assert np.max(np.abs(nxt - qd)) <= 5.0 * 0.04 + 1e-12
        assert np.all(np.sign(nxt) * np.sign(qd) >= 0)
        qd, steps = nxt, steps + 1
    assert steps == 5
