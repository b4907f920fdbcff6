"""Invariants over random inputs (hypothesis): finite, limited commands whatever the sensors say."""

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fruitservo.config import FruitservoConfig
from fruitservo.control.dls import dls_joint_velocity, limit_joint_velocity
from fruitservo.control.ibvs import interaction_matrix
from fruitservo.control.servo import DT_RANGE, FruitObservation, Servo
from fruitservo.estimation.kalman import DepthBelief, predict, update
from fruitservo.geometry import distance_to_path
from fruitservo.robot.arm import load_arm

ARM = load_arm("jaka_zu3")
CFG = FruitservoConfig()
finite = st.floats(-1e6, 1e6, allow_nan=False)
anything = st.floats(allow_nan=True, allow_infinity=True)
angle = st.floats(-3.0, 3.0)

observation = st.one_of(
    st.none(),
    st.builds(FruitObservation, anything, anything, anything),
    st.builds(FruitObservation, st.floats(0, 640), st.floats(0, 480), st.floats(1, 400)),
)
laser = st.one_of(st.none(), anything, st.floats(0.0, 1.2))
joint_state = st.one_of(
    st.lists(angle, min_size=6, max_size=6),
    st.lists(angle, min_size=6, max_size=6).map(lambda q: q[:4] + [0.0] + q[5:]),   # wrist singular, q5 = 0
    st.lists(angle, min_size=6, max_size=6).map(lambda q: q[:2] + [0.0] + q[3:]),   # elbow singular, q3 = 0
    st.lists(anything, min_size=6, max_size=6),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(observation, laser, joint_state, st.floats(0.0, 0.1)), min_size=1, max_size=25))
def test_servo_commands_are_always_finite_and_inside_the_limits(cycles):
    servo = Servo(ARM, CFG)
    qd_max = ARM.limits.qd_max_rad_s * CFG.limits.joint_speed_fraction
    step_max = CFG.limits.joint_accel_rad_s2 * DT_RANGE[1] * CFG.control.period_s  # the longest interval a command lasts
    previous, t = np.zeros(6), 0.0
    for obs, rng, q, dt in cycles:
        t += dt
        qd, tel = servo.step(obs, rng, np.array(q), t)
        assert qd.shape == (6,) and np.all(np.isfinite(qd))
        assert np.all(np.abs(qd) <= qd_max + 1e-9)
        assert np.max(np.abs(qd - previous)) <= step_max + 1e-9
        assert tel.status is servo.status
        previous = qd


@settings(max_examples=200, deadline=None)
@given(st.lists(finite, min_size=6, max_size=6), st.lists(st.floats(-3, 3), min_size=6, max_size=6),
       st.floats(0.1, 10.0), st.floats(0.01, 100.0))
def test_limiter_output_respects_both_limits(wanted, previous, qd_max, accel):
    prev = np.clip(np.array(previous), -qd_max, qd_max)
    qd = limit_joint_velocity(np.array(wanted), prev, np.full(6, qd_max), accel, 0.04)
    assert np.all(np.isfinite(qd))
    assert np.all(np.abs(qd) <= qd_max * (1 + 1e-12))
    assert np.max(np.abs(qd - prev)) <= accel * 0.04 * (1 + 1e-9) + 1e-12


@settings(max_examples=100, deadline=None)
@given(st.lists(angle, min_size=6, max_size=6), st.lists(st.floats(-1, 1), min_size=6, max_size=6))
def test_dls_is_bounded_everywhere_including_singularities(q, twist):
    q = np.array(q)
    for qq in (q, np.r_[q[:4], 0.0, q[5]], np.r_[q[:2], 0.0, q[3:]]):
        sol = dls_joint_velocity(ARM.jacobian_base(qq), np.r_[twist[:3], 0, 0, 0], 0.25, 0.30, 1000.0)
        assert np.all(np.isfinite(sol.qd_rad_s))
        # |qdot| <= |x| / (2 lambda) inside the damped region, |x| / sigma outside it
        # (math.hypot: np.linalg.norm squares first and underflows to 0 for a twist of 1e-163)
        bound = math.hypot(*twist[:3]) * 1000 / max(2 * sol.lam, sol.sigma_min) if sol.lam else math.inf
        assert np.linalg.norm(sol.qd_rad_s) <= bound * (1 + 1e-9)


@settings(max_examples=200, deadline=None)
@given(st.floats(-300, 300), st.floats(-220, 220), st.floats(0.07, 1.0), st.integers(0, 2))
def test_interaction_matrix_matches_projection_differences(du, dv, z, axis):
    f = CFG.camera.f_px
    point = np.array([du * z / f, dv * z / f, z])
    v = np.zeros(3)
    v[axis] = 1.0
    h = 1e-6
    moved = point - h * v
    rate = (np.array([f * moved[0] / moved[2], f * moved[1] / moved[2]]) - [du, dv]) / h
    assert np.allclose(rate, interaction_matrix(du, dv, z, f)[:2, axis], rtol=1e-4, atol=1e-2)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.02, 0.02), st.one_of(st.none(), st.floats(0.05, 1.0))), min_size=1, max_size=40))
def test_kalman_variance_stays_positive(steps):
    belief = DepthBelief(0.3, 1e-6)
    for advance, z in steps:
        belief = predict(belief, advance, 0.04, 0.02)
        if z is not None:
            belief, _ = update(belief, z, 1e-3, 5.0)
        assert belief.var_m2 > 0 and math.isfinite(belief.z_m)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3), min_size=1, max_size=6),
       st.lists(st.floats(-1.5, 1.5), min_size=3, max_size=3))
def test_distance_to_a_path_is_that_to_its_nearest_point(path, point):
    """Against the path sampled densely (2001 points a segment): never farther than the nearest sample, and no nearer
    than it less the samples' spacing."""
    path, p = np.array(path), np.array(point)
    dense = np.vstack([path[:1]] + [a + np.linspace(0.0, 1.0, 2001)[:, None] * (b - a) for a, b in zip(path, path[1:])])
    sampled = float(np.min(np.linalg.norm(dense - p, axis=1)))
    spacing = max([float(np.linalg.norm(b - a)) / 2000 for a, b in zip(path, path[1:])], default=0.0)
    assert sampled - spacing - 1e-12 <= distance_to_path(p, path) <= sampled + 1e-12
