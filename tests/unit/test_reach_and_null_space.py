"""The freedom the features leave and the reachability decision: the null space never changes the
features' rates, a locked joint stays still, and a pick out of reach ends before the arm moves."""

import numpy as np
import pytest

from fruitservo.config import FruitservoConfig, from_dict
from fruitservo.control.nullspace import (
    feature_interaction, feature_jacobian, joint_limit_gradient, joints_to_lock, orientation_drift,
    prioritized_joint_velocity, secondary_joint_velocity,
)
from fruitservo.control.servo import Servo, Status
from fruitservo.geometry import T_from_xyz_rpy
from fruitservo.loop import run_trial
from fruitservo.robot.reach import goal_pose
from fruitservo.sim.point import PointSensorNoise, PointSim, project_sphere
from fruitservo.sim.scenarios import PAPER_START_Q_DEG, fruit_ahead_of_camera, point_scenario

CFG = FruitservoConfig()
T_EE_CAM = T_from_xyz_rpy(CFG.hand_eye.xyz_m, CFG.hand_eye.rpy_rad)


def test_the_limit_band_and_the_lock_follow_their_definitions_over_random_joints():
    """Over seeded random joint states (some at rest, some exactly on a band's edge): the gradient is how far each
    joint is inside the band next to a limit (negative below, positive above, else 0), and a joint is locked when,
    moving towards a limit, braking at ``accel`` from its speed would stop it within ``zone`` of that limit."""
    rng = np.random.default_rng(3)
    q_min, q_max = np.full(6, -2.0), np.full(6, 2.5)
    for _ in range(3000):
        q = rng.uniform(-2.2, 2.7, 6)
        band, zone, accel = rng.uniform(0.0, 0.6), rng.uniform(0.0, 0.3), rng.uniform(0.5, 10.0)
        q[rng.integers(6)] = q_min[0] + band  # on the band's edge: not inside it
        qd = rng.uniform(-3.0, 3.0, 6) * (rng.uniform(size=6) > 0.2)
        inside_low, inside_high = q < q_min + band, q > q_max - band
        expected = np.where(inside_low, q - (q_min + band), 0.0) + np.where(inside_high, q - (q_max - band), 0.0)
        assert np.array_equal(joint_limit_gradient(q, q_min, q_max, band), expected)
        stop = q + np.sign(qd) * qd**2 / (2.0 * accel)
        locked = ((qd < 0) & (stop < q_min + zone)) | ((qd > 0) & (stop > q_max - zone))
        assert np.array_equal(joints_to_lock(q, qd, q_min, q_max, accel, zone), locked)
    assert not joints_to_lock(np.full(6, -1.99), np.zeros(6), q_min, q_max, 1.0, 0.1).any()  # at rest: never locked


def test_interaction_matrix_matches_the_motion_of_a_projected_point():
    """Each column of L6 is the rate of [du, dv, approach] when the camera moves along that twist axis."""
    f, rng = CFG.camera.f_px, np.random.default_rng(1)
    for _ in range(50):
        point = np.array([*rng.uniform(-0.1, 0.1, 2), rng.uniform(0.1, 0.6)])
        du, dv = f * point[0] / point[2], f * point[1] / point[2]
        L = feature_interaction(du, dv, point[2], f)
        for axis in range(6):
            twist, h = np.zeros(6), 1e-7
            twist[axis] = 1.0
            moved = point - h * (twist[:3] + np.cross(twist[3:], point))  # a static point in a moving camera
            rate = (np.array([f * moved[0] / moved[2], f * moved[1] / moved[2], -moved[2]])
                    - [du, dv, -point[2]]) / h
            assert np.allclose(rate, L[:, axis], rtol=1e-4, atol=1e-3)


def test_the_secondary_task_never_changes_the_features_rates(jaka):
    """Projection check over 2,000 seeded random poses, images and drifts, near limits and away from them."""
    rng = np.random.default_rng(2)
    lim = jaka.limits
    worst = 0.0
    for _ in range(2000):
        q = rng.uniform(lim.q_min_rad + 0.01, lim.q_max_rad - 0.01)
        _, J = jaka.kinematics(q, T_EE_CAM[:3, 3])
        R = (jaka.T_base_ee(q) @ T_EE_CAM)[:3, :3]
        A = feature_jacobian(J, R, rng.uniform(-300, 300), rng.uniform(-220, 220), rng.uniform(0.07, 0.6), CFG.camera.f_px)
        drift = rng.normal(0, 0.4, 3)
        goal = rng.uniform(lim.q_min_rad, lim.q_max_rad)
        qd = secondary_joint_velocity(A, J, q, lim.q_min_rad, lim.q_max_rad, drift, 0.4, 2.0, 0.6, 0.5, goal, 1.0)
        if np.any(qd):
            worst = max(worst, float(np.linalg.norm(A @ qd) / np.linalg.norm(A, 2) / np.linalg.norm(qd)))
    assert worst < 1e-9


def test_locked_joints_stay_still_and_the_features_move_as_before(jaka):
    """One to three joints locked: with three, the free ones leave the features no null space, and the
    orientation's correction in it must be nothing (it was rounding divided by rounding: up to 1457 times the
    features' rates off)."""
    rng = np.random.default_rng(3)
    lim = jaka.limits
    checked = {1: 0, 2: 0, 3: 0}
    for _ in range(600):
        q = rng.uniform(lim.q_min_rad + 0.3, lim.q_max_rad - 0.3)
        _, J = jaka.kinematics(q, T_EE_CAM[:3, 3])
        R = (jaka.T_base_ee(q) @ T_EE_CAM)[:3, :3]
        A = feature_jacobian(J, R, rng.uniform(-200, 200), rng.uniform(-150, 150), rng.uniform(0.1, 0.5), CFG.camera.f_px)
        qd = rng.normal(0, 0.5, 6)
        locked = np.zeros(6, dtype=bool)
        locked[rng.choice(6, int(rng.integers(1, 4)), replace=False)] = True
        A_free = A[:, ~locked] / np.linalg.norm(A, axis=1)[:, None]
        if np.linalg.svd(A_free, compute_uv=False)[-1] < 1e-2:
            continue  # too close to a singular pose to ask the free joints for three rates
        checked[int(locked.sum())] += 1
        out = prioritized_joint_velocity(A, J[3:], A @ qd, ~locked, 1e-6)
        assert np.all(out[locked] == 0.0)
        assert np.allclose(A @ out, A @ qd, atol=1e-6 * max(1.0, float(np.linalg.norm(A @ qd))))
    assert min(checked.values()) >= 50


def test_goal_pose_is_found_in_reach_and_refused_out_of_it(jaka):
    q0 = np.deg2rad(PAPER_START_Q_DEG)
    near = fruit_ahead_of_camera(jaka, CFG, q0, np.array([0.05, -0.037, 0.34]))
    reach = goal_pose(jaka, T_EE_CAM, q0, near, 0.06, 0.15, 0.45, 0.05, 1000.0)
    assert reach.reachable and reach.q_goal_rad is not None
    T = jaka.T_base_ee(reach.q_goal_rad) @ T_EE_CAM
    assert np.allclose(T[:3, :3].T @ (near - T[:3, 3]), [0, 0, 0.06], atol=5e-4)
    assert np.linalg.norm(orientation_drift((jaka.T_base_ee(q0) @ T_EE_CAM)[:3, :3], T[:3, :3])) <= 0.45
    far = fruit_ahead_of_camera(jaka, CFG, q0, np.array([0.0, 0.0, 1.5]))  # 1.5 m ahead: past the arm's reach
    assert not goal_pose(jaka, T_EE_CAM, q0, far, 0.06, 0.15, 0.45, 0.05, 1000.0).reachable


def _out_of_reach_inside_the_bound(arm, q0):
    """A fruit straight ahead of the camera at ``q0``, out of the arm's reach (farther than any of 20,000 random
    poses puts the camera from the first joint, plus z*) but inside the bound of ``Arm.reach_m``: only a search
    can refuse it."""
    shoulder, bound = arm.reach_m(T_EE_CAM[:3, 3])
    rng = np.random.default_rng(1)
    farthest = max(float(np.linalg.norm((arm.T_base_ee(rng.uniform(arm.limits.q_min_rad, arm.limits.q_max_rad))
                                         @ T_EE_CAM)[:3, 3] - shoulder)) for _ in range(20000))
    for depth in np.arange(0.2, 2.0, 0.005):
        fruit = fruit_ahead_of_camera(arm, CFG, q0, np.array([0.0, 0.0, depth]))
        if float(np.linalg.norm(fruit - shoulder)) - 0.06 > (farthest + bound) / 2:
            return fruit
    raise AssertionError("no such place straight ahead")


def test_the_reach_bound_holds_at_random_poses_and_refuses_without_a_search(jaka, ur5e, monkeypatch):
    """``Arm.reach_m`` bounds the camera's distance from the first joint at every one of 20,000 random poses of
    each arm; a fruit farther than it (and z*) is refused with that reason and no kinematics at all, while one out of
    reach but inside it is still searched for and refused."""
    for arm in (jaka, ur5e):
        shoulder, bound = arm.reach_m(T_EE_CAM[:3, 3])
        rng = np.random.default_rng(2)
        for _ in range(20000):
            camera = (arm.T_base_ee(rng.uniform(arm.limits.q_min_rad, arm.limits.q_max_rad)) @ T_EE_CAM)[:3, 3]
            assert float(np.linalg.norm(camera - shoulder)) <= bound
    q0 = np.deg2rad(PAPER_START_Q_DEG)
    inside_the_bound = _out_of_reach_inside_the_bound(jaka, q0)
    kinematics, calls = jaka.kinematics, []
    monkeypatch.setattr(jaka, "kinematics", lambda *a: calls.append(1) or kinematics(*a))
    beyond = goal_pose(jaka, T_EE_CAM, q0, fruit_ahead_of_camera(jaka, CFG, q0, np.array([0.0, 0.0, 1.5])),
                       0.06, 0.15, 0.45, 0.05, 1000.0)
    assert not beyond.reachable and "never comes farther" in beyond.reason and not calls
    inside = goal_pose(jaka, T_EE_CAM, q0, inside_the_bound, 0.06, 0.15, 0.45, 0.05, 1000.0)
    assert not inside.reachable and "optical axis at z*" in inside.reason and calls


def test_a_search_that_stops_getting_nearer_gives_up_with_the_same_answer(jaka, monkeypatch):
    """Searches from starts that cannot reach the goal end at a joint limit: giving up once the residual stops
    falling gives the answer that running every iteration gives, at a fraction of the iterations."""
    import fruitservo.robot.reach as reach_module

    q0 = np.deg2rad(PAPER_START_Q_DEG)
    far = _out_of_reach_inside_the_bound(jaka, q0)
    kinematics, calls = jaka.kinematics, []
    monkeypatch.setattr(jaka, "kinematics", lambda *a: calls.append(1) or kinematics(*a))
    decided = goal_pose(jaka, T_EE_CAM, q0, far, 0.06, 0.15, 0.45, 0.05, 1000.0)
    stalled_calls = len(calls)
    monkeypatch.setattr(reach_module, "IK_STALL_ITERATIONS", reach_module.IK_ITERATIONS)  # every search runs out
    calls.clear()
    full = goal_pose(jaka, T_EE_CAM, q0, far, 0.06, 0.15, 0.45, 0.05, 1000.0)
    assert (decided.reachable, decided.reason, decided.elsewhere) == (full.reachable, full.reason, full.elsewhere)
    assert not decided.reachable
    assert stalled_calls < len(calls) / 2


def test_a_pick_out_of_reach_is_declared_unreachable_with_zero_motion(jaka):
    q0 = np.deg2rad(PAPER_START_Q_DEG)
    fruit = fruit_ahead_of_camera(jaka, CFG, q0, np.array([0.02, 0.01, 1.5]))
    assert project_sphere(np.array([0.02, 0.01, 1.5]), 0.047, CFG.camera.f_px, 0, 0) is not None  # in view
    sim = PointSim(jaka, CFG, q0, fruit, 0.047, PointSensorNoise(), np.random.default_rng(0))
    servo = Servo(jaka, CFG)
    record = run_trial(sim, servo)
    assert servo.status is Status.UNREACHABLE and "optical axis" in record.telemetry[-1].detail
    assert all(not np.any(t.qd_rad_s) for t in record.telemetry)
    assert np.array_equal(record.q_rad[-1], q0)
    paper = Servo(jaka, from_dict({"limits": {"reach_check": False}}))  # without the check it moves, and fails
    moved = run_trial(PointSim(jaka, CFG, q0, fruit, 0.047, PointSensorNoise(), np.random.default_rng(0)), paper)
    assert paper.status is not Status.REACHED and np.any([np.any(t.qd_rad_s) for t in moved.telemetry])


def test_wide_picks_are_seeded_draws_in_view(jaka):
    a = point_scenario("wide", jaka, CFG, 5)
    b = point_scenario("wide", jaka, CFG, 5)
    c = point_scenario("wide", jaka, CFG, 6)
    assert a.draws == b.draws and a.draws != c.draws
    assert 0.030 <= a.draws["fruit_radius_m"] <= 0.055 and 0.20 <= a.draws["fruit_depth_m"] <= 0.55
    assert [a.draws[f"q0_{k}_rad"] for k in range(1, 7)] == pytest.approx(list(a.q0_rad))
    for seed in range(20):
        s = point_scenario("wide", jaka, CFG, seed)
        frame = s.point_sim(jaka, CFG).sense()
        assert frame.observation is not None  # every pick starts with the fruit in view


def _paper_pick(jaka, servo_cfg, safety_cfg):
    from fruitservo.backends.safety import SafetyLayer

    scenario = point_scenario("paper-nonsingular", jaka, CFG)
    servo = Servo(jaka, servo_cfg)
    return servo, run_trial(scenario.point_sim(jaka, CFG), servo, None, SafetyLayer(jaka, safety_cfg)), scenario


def _box_around_the_start(jaka, scenario, below_m, above_m):
    start = (jaka.T_base_ee(scenario.q0_rad) @ T_EE_CAM)[:3, 3]
    return from_dict({"safety": {"workspace_min_m": list(start - below_m), "workspace_max_m": list(start + above_m)}}, CFG)


def test_a_path_out_of_the_workspace_box_is_declared_blocked_before_moving(jaka):
    scenario = point_scenario("paper-nonsingular", jaka, CFG)
    tight = _box_around_the_start(jaka, scenario, 0.05, 0.05)  # the goal is some 0.28 m from the start
    servo, record, _ = _paper_pick(jaka, tight, tight)
    assert servo.status is Status.BLOCKED and "workspace" in record.telemetry[-1].detail
    assert np.array_equal(record.q_rad[-1], scenario.q0_rad)
    assert all(verdict.ok for verdict in record.safety)  # the servo stopped itself, not the layer


def test_a_pick_the_safety_layer_stops_is_reported_so_with_the_commands_it_sent(jaka):
    """A box the servo does not know (a fault): the layer latches a stop and brakes; the summary says so and
    its peaks are those of the commands the arm got, inside the acceleration limit."""
    from fruitservo.metrics import SAFETY_STOP, summarize

    scenario = point_scenario("paper-nonsingular", jaka, CFG)
    servo, record, _ = _paper_pick(jaka, CFG, _box_around_the_start(jaka, scenario, 0.05, 0.05))
    s = summarize(record, CFG)
    assert servo.status is Status.RUNNING and any(v.latched for v in record.safety)
    assert s.status == SAFETY_STOP and "workspace" in s.detail and not s.success
    assert s.peak_joint_accel_rad_s2 <= CFG.limits.joint_accel_rad_s2 + 1e-6


def test_the_search_stall_watch_follows_its_definition_over_random_residuals():
    """Over seeded random residual sequences (falling, flat, with ties), the running minima say stalled exactly when
    the smallest of the last ``window`` residuals is more than ``share`` of the smallest before them, and never
    within the first ``window``."""
    from fruitservo.robot.reach import _StallWatch

    rng = np.random.default_rng(5)
    stalls = 0
    for _ in range(2000):
        n, window, share = int(rng.integers(1, 320)), int(rng.integers(1, 120)), rng.uniform(0.9, 1.0)
        residuals = np.round(rng.uniform(0, 1, n) * np.linspace(1, rng.uniform(0.01, 2), n), int(rng.integers(1, 4)))
        watch = _StallWatch(window)
        for i, e in enumerate(residuals.tolist()):
            expected = i >= window and min(residuals[i - window + 1:i + 1]) > share * min(residuals[:i - window + 1])
            assert watch.stalled(e, share) == expected
            stalls += expected
    assert stalls > 1000  # both answers were asked for
