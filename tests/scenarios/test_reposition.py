"""A pick whose straight servo path is blocked: a jerk-limited joint move to a viewing pose first, then the
servo from there; and the parts of it (the Ruckig move, the viewing pose) on their own."""

import numpy as np
import pytest

from fruitservo.config import FruitservoConfig, from_dict
from fruitservo.control.reposition import paced_joint_move, plan_joint_move
from fruitservo.control.servo import Servo, Status
from fruitservo.control.stages import Stage
from fruitservo.geometry import T_from_xyz_rpy, invert_T, transform_point
from fruitservo.loop import run_trial
from fruitservo.robot.reach import view_pose
from fruitservo.sim.scenarios import PAPER_START_Q_DEG, point_scenario

CFG = FruitservoConfig()
T_EE_CAM = T_from_xyz_rpy(CFG.hand_eye.xyz_m, CFG.hand_eye.rpy_rad)
BLOCKED_SEED = 4  # a wide pick whose straight path the rehearsal finds blocked (checked below)


def _run(arm, cfg, seed):
    scenario = point_scenario("wide", arm, cfg, seed, randomize=True)
    servo = Servo(arm, cfg)
    return servo, run_trial(scenario.point_sim(arm, cfg), servo), scenario


def test_a_blocked_pick_moves_to_a_viewing_pose_and_is_then_reached(jaka):
    off = from_dict({"limits": {"reposition": False}}, CFG)
    servo, record, scenario = _run(jaka, off, BLOCKED_SEED)
    assert servo.status is Status.BLOCKED  # the straight path does not get there
    assert np.array_equal(record.q_rad[-1], scenario.q0_rad)

    servo, record, _ = _run(jaka, CFG, BLOCKED_SEED)
    stages = [t.stage for t in record.telemetry]
    assert stages[0] is Stage.REPOSITION and Stage.APPROACH in stages
    assert servo.status is Status.REACHED
    assert np.linalg.norm(record.final_fruit_cam_m - [0.0, 0.0, CFG.control.z_star_m]) < 0.003


def test_the_joint_move_keeps_inside_the_speed_acceleration_and_jerk_limits(jaka):
    servo, record, _ = _run(jaka, CFG, BLOCKED_SEED)
    dt, lim = CFG.control.period_s, CFG.limits
    qd = np.array([t.qd_rad_s for t in record.telemetry if t.stage is Stage.REPOSITION])
    assert len(qd) > 5
    qd = np.vstack([np.zeros(jaka.n_joints), qd])  # from rest
    accel = np.diff(qd, axis=0) / dt
    jerk = np.diff(accel, axis=0) / dt
    assert np.all(np.abs(qd) <= jaka.limits.qd_max_rad_s + 1e-9)
    assert np.max(np.abs(accel)) <= lim.joint_accel_rad_s2 + 1e-6
    assert np.max(np.abs(jerk)) <= lim.joint_jerk_rad_s3 + 1e-6


@pytest.mark.parametrize("seed", range(5))
def test_a_planned_move_ends_at_rest_on_its_target(seed):
    rng = np.random.default_rng(seed)
    q0, qd0 = rng.uniform(-2, 2, 6), rng.uniform(-1, 1, 6)
    target = q0 + rng.uniform(-1.5, 1.5, 6)
    qd_max = np.full(6, 3.0)
    move = plan_joint_move(q0, qd0, np.zeros(6), target, qd_max, 6.0, 60.0)
    assert move is not None and move.duration_s > 0.0
    dt = 0.001
    q = q0.copy()
    while not move.done:
        qd, _ = move.next_command(dt, 0.0)
        assert np.all(np.abs(qd) <= qd_max + 1e-9)
        q = q + qd * dt
    assert np.allclose(q, target, atol=0.01)
    assert np.allclose(move.next_command(dt, 0.0)[0], 0.0, atol=1e-9)


def test_a_move_ruckig_cannot_plan_is_refused_not_raised():
    q = np.zeros(6)
    assert plan_joint_move(q, q, q, np.full(6, np.nan), np.full(6, 3.0), 6.0, 60.0) is None


def test_the_viewing_pose_looks_along_the_line_of_sight(jaka):
    q0 = np.deg2rad(PAPER_START_Q_DEG)
    T0 = jaka.T_base_ee(q0) @ T_EE_CAM
    near, far = transform_point(T0, [0.08, -0.05, 0.30]), transform_point(T0, [0.12, -0.075, 0.45])
    view = view_pose(jaka, T_EE_CAM, [q0], near, far, 0.2, T0[:3, :3], 0.15, 0.05, 1000.0)
    assert view.reachable and view.q_goal_rad is not None
    T = jaka.T_base_ee(view.q_goal_rad) @ T_EE_CAM
    seen_near, seen_far = (T[:3, :3].T @ (p - T[:3, 3]) for p in (near, far))
    assert np.allclose(seen_near, [0.0, 0.0, 0.2], atol=5e-4)
    assert np.allclose(seen_far[:2], 0.0, atol=5e-4) and seen_far[2] > 0.2
    lim = jaka.limits
    assert np.all(view.q_goal_rad >= lim.q_min_rad + 0.15 - 1e-9) and np.all(view.q_goal_rad <= lim.q_max_rad - 0.15 + 1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_a_paced_move_keeps_the_camera_under_its_limit_on_the_same_path(jaka, seed):
    """A joint move across the workspace swings the camera faster than it may go; paced to 0.3 m/s it is
    slower, ends at the same target, and passes the same joint angles (a time-scaled copy)."""
    rng = np.random.default_rng(seed)
    q0 = np.deg2rad(PAPER_START_Q_DEG)
    target = q0 + rng.uniform(-1.2, 1.2, 6)
    qd_max, accel, jerk = jaka.limits.qd_max_rad_s, 6.0, 150.0
    speed = lambda q, qd: float(np.linalg.norm(jaka.kinematics(q, T_EE_CAM[:3, 3])[1][:3] @ qd))  # noqa: E731
    fast = plan_joint_move(q0, np.zeros(6), np.zeros(6), target, qd_max, accel, jerk)
    assert max(speed(q, qd) for q, qd in fast.samples(0.01)) > 0.36  # 20 % over at least
    paced = paced_joint_move(q0, np.zeros(6), np.zeros(6), target, qd_max, accel, jerk, speed, 0.3, 0.02)
    assert paced is not None and paced.duration_s > fast.duration_s
    assert max(speed(q, qd) for q, qd in paced.samples(0.005)) <= 0.3 * 1.01  # finer than it was checked at
    assert np.allclose(paced.trajectory.at_time(paced.duration_s)[0], target, atol=1e-9)
    k = fast.duration_s / paced.duration_s
    for t in np.linspace(0.0, paced.duration_s, 7):
        assert np.allclose(paced.trajectory.at_time(t)[0], fast.trajectory.at_time(k * t)[0], atol=1e-6)


def test_the_servo_stops_at_a_joint_limit_before_the_safety_layer_has_to(jaka):
    """Picks driven into a joint limit (no reach check, no null space to steer clear): the servo checks the
    command it is about to send, not only the last one, so it brakes inside its own margin and the safety
    layer's stop, with its smaller margin, never latches."""
    from fruitservo.runs import pick_trial

    cfg = from_dict({"control": {"method": "fast"}, "limits": {"reach_check": False}, "null_space": {"enabled": False}})
    stopped = 0
    for seed in range(3100, 3136):
        record = pick_trial(jaka, cfg, point_scenario("wide", jaka, cfg, seed, randomize=True))
        assert not any(verdict.latched for verdict in record.safety), seed
        stopped += any(t.status is Status.LIMIT for t in record.telemetry)
    assert stopped >= 5  # the limit is met, and met in time


PARTLY_BLOCKED_TRIAL = 158  # a wide pick (campaign seed 0) whose straight path fails for the larger plausible radii


def test_a_pick_whose_straight_path_fails_for_some_plausible_sizes_only_is_tried_and_reached(jaka):
    """The first sighting places the fruit along its line of sight by each plausible radius; the rehearsal of the
    straight path fails for the deeper places of the larger radii here, but not for the true fruit, and no viewing
    pose is found: the servo goes straight (it used to end ``blocked`` when two of three radii failed) and is
    reached within 3 mm."""
    from fruitservo.experiments.campaign import trial_seed

    scenario = point_scenario("wide", jaka, CFG, trial_seed(0, PARTLY_BLOCKED_TRIAL), randomize=True)
    T_base_cam = jaka.T_base_ee(scenario.q0_rad) @ T_EE_CAM
    fruit_cam = transform_point(invert_T(T_base_cam), scenario.fruit_world_m)
    rehearsed = {}
    for radius in CFG.depth.plausible_radii_m:  # the fruit where the first sighting puts it for this radius
        seen_there = transform_point(T_base_cam, fruit_cam * radius / scenario.fruit_radius_m)
        rehearsed[radius] = Servo(jaka, CFG)._rehearse(scenario.q0_rad, seen_there, radius)
    assert "" in rehearsed.values() and any(rehearsed.values()), rehearsed  # gets there for some radii only

    off = from_dict({"limits": {"reposition": False}}, CFG)
    for cfg in (CFG, off):
        servo, record, _ = _run(jaka, cfg, trial_seed(0, PARTLY_BLOCKED_TRIAL))
        assert servo.status is Status.REACHED, record.telemetry[-1].detail
        assert np.linalg.norm(record.final_fruit_cam_m - [0.0, 0.0, CFG.control.z_star_m]) < 0.003


def test_a_rehearsal_that_does_not_arrive_in_time_counts_as_a_path_that_fails(jaka):
    """A path on which the servo does not arrive within ``limits.max_duration_s`` (an arm stuck where eq. 16 damps
    its motion to nothing waits there until the time is up) is no path to go: the rehearsal says so, as it does for
    a joint limit or a lost view, and the pick then looks for a viewing pose instead (it used to count as one that
    gets there)."""
    scenario = point_scenario("paper-nonsingular", jaka, CFG, 0)  # the point engine's world is the arm's base
    assert Servo(jaka, CFG)._rehearse(scenario.q0_rad, scenario.fruit_world_m, 0.047) == ""  # there in 2.7 s
    short = from_dict({"limits": {"max_duration_s": 1.0}}, CFG)
    why = Servo(jaka, short)._rehearse(scenario.q0_rad, scenario.fruit_world_m, 0.047)
    assert "would not get there" in why and "no arrival within 1 s" in why


MEASURED_AT_VIEW_TRIAL = 355  # a wide pick (campaign seed 0) whose paths fail for most plausible sizes


def test_a_pick_blocked_for_most_plausible_sizes_moves_to_measure_the_fruit_and_is_reached(jaka):
    """The straight path fails for every plausible radius of this fruit and every viewing pose's path for all but one:
    without ``limits.measure_at_view`` the pick is blocked. With it the servo moves to the viewing pose whose path
    fails for fewest, measures the fruit there, rehearses again for the fruit as measured, and goes on to reach it."""
    from fruitservo.experiments.campaign import trial_seed

    seed = trial_seed(0, MEASURED_AT_VIEW_TRIAL)
    off = from_dict({"limits": {"measure_at_view": False}}, CFG)
    servo, record, scenario = _run(jaka, off, seed)
    assert servo.status is Status.BLOCKED and np.array_equal(record.q_rad[-1], scenario.q0_rad)

    servo, record, scenario = _run(jaka, CFG, seed)
    stages = [t.stage for t in record.telemetry]
    assert stages[0] is Stage.REPOSITION and Stage.APPROACH in stages
    assert servo.status is Status.REACHED, record.telemetry[-1].detail
    assert abs(servo.fruit_radius_m - scenario.fruit_radius_m) < 0.001
    assert np.linalg.norm(record.final_fruit_cam_m - [0.0, 0.0, CFG.control.z_star_m]) < 0.003


MEASURED_AGAIN_TRIAL = 888  # a wide pick (campaign seed 0, fast) whose path fails for the fruit as measured at the view


def test_a_pick_moved_to_measure_the_fruit_whose_path_fails_from_there_moves_on_to_another_viewing_pose(jaka,
                                                                                                    monkeypatch):
    """The other outcome of ``limits.measure_at_view``: at the viewing pose the fruit is measured (37 mm here) and the
    rehearsal from there fails for it as well. The servo brakes to rest and searches again from there for the fruit
    as measured: a second joint move, to a pose looking along a line tilted off the fruit's line of sight (on that
    line no pose gets there), and the fruit is reached (it used to stop there, blocked)."""
    from fruitservo.control import servo as servo_module
    from fruitservo.experiments.campaign import trial_seed
    from fruitservo.metrics import link_in_fruit

    fast = from_dict({"control": {"method": "fast"}}, CFG)
    with monkeypatch.context() as untilted:  # viewing poses on the fruit's line of sight only: none gets there
        untilted.setattr(servo_module, "VIEW_TILT_AZIMUTHS", 0)
        servo, record, _ = _run(jaka, fast, trial_seed(0, MEASURED_AGAIN_TRIAL))
        assert servo.status is Status.BLOCKED and "from the viewing pose" in record.telemetry[-1].detail
    servo, record, scenario = _run(jaka, fast, trial_seed(0, MEASURED_AGAIN_TRIAL))
    stages = [t.stage for t in record.telemetry]
    moves = sum(1 for a, b in zip([None, *stages], stages) if b is Stage.REPOSITION and a is not Stage.REPOSITION)
    assert stages[0] is Stage.REPOSITION and moves == 2
    second = next(k for k in range(1, len(stages)) if stages[k] is Stage.REPOSITION and stages[k - 1] is not Stage.REPOSITION)
    assert not np.any(record.telemetry[second - 1].qd_rad_s)  # searched at rest
    assert servo.status is Status.REACHED, record.telemetry[-1].detail
    assert abs(servo.fruit_radius_m - scenario.fruit_radius_m) < 0.001
    assert link_in_fruit(jaka, T_EE_CAM, record, scenario.fruit_radius_m) == ""
    assert np.linalg.norm(record.final_fruit_cam_m - [0.0, 0.0, CFG.control.z_star_m]) < 0.003


RECHECKED_TRIAL = 443  # a wide pick (campaign seed 0) whose rest of path, rehearsed once the fruit is measured, fails
RECHECKED_BLOCKED_TRIAL = 909  # one whose rest of path fails for the fruit as measured, with no viewing pose to go to


def test_a_pick_whose_path_fails_for_the_fruit_as_measured_brakes_moves_to_a_viewing_pose_and_is_reached(jaka):
    """The first sighting's rehearsals were for the plausible sizes; once the fruit's size is measured the rest of
    the path is rehearsed for it as measured (``limits.recheck_when_measured``). Here it fails: the servo brakes to
    rest, finds a viewing pose from there, moves to it and reaches the fruit; without the recheck the pick stops at
    joint 4's limit."""
    from fruitservo.experiments.campaign import trial_seed

    seed = trial_seed(0, RECHECKED_TRIAL)
    off = from_dict({"limits": {"recheck_when_measured": False}}, CFG)
    servo, record, _ = _run(jaka, off, seed)
    assert servo.status is Status.LIMIT and "joint4" in record.telemetry[-1].detail

    servo, record, _ = _run(jaka, CFG, seed)
    assert servo.status is Status.REACHED, record.telemetry[-1].detail
    details = [t.detail for t in record.telemetry]
    braking = next(k for k, d in enumerate(details) if d.endswith("braking to look for a viewing pose"))
    assert details[braking].startswith("measured at ")
    moved = next(k for k, t in enumerate(record.telemetry) if t.stage is Stage.REPOSITION)
    assert moved > braking and not np.any(record.telemetry[moved - 1].qd_rad_s)  # the search ran at rest
    assert np.linalg.norm(record.final_fruit_cam_m - [0.0, 0.0, CFG.control.z_star_m]) < 0.003


def test_a_pick_whose_path_fails_for_the_fruit_as_measured_and_no_viewing_pose_helps_stops_blocked_at_rest(jaka):
    from fruitservo.experiments.campaign import trial_seed

    servo, record, scenario = _run(jaka, CFG, trial_seed(0, RECHECKED_BLOCKED_TRIAL))
    assert servo.status is Status.BLOCKED
    assert record.telemetry[-1].detail.endswith("and no viewing pose gets there (stopped after moving)")
    assert np.linalg.norm(record.q_rad[-1] - scenario.q0_rad) > 0.1
    assert np.all(np.abs(record.telemetry[-1].qd_rad_s) < 1e-9)


# wide picks whose joint move to a viewing pose swept the upper arm (link2) through the fruit, and then reached it (the
# point engine lets a link pass through the fruit; an orchard does not): one is now blocked, one reached another way
SWEPT_SEEDS = (2317383871, 2240185022)


@pytest.mark.parametrize("seed", SWEPT_SEEDS)
def test_no_joint_move_to_a_viewing_pose_takes_the_arm_through_the_fruit(jaka, seed):
    from fruitservo.metrics import link_in_fruit

    servo, record, scenario = _run(jaka, CFG, seed)
    assert link_in_fruit(jaka, T_EE_CAM, record, scenario.fruit_radius_m) == ""
    clearance = min(np.linalg.norm(p) for p in record.fruit_cam_m) - scenario.fruit_radius_m
    assert clearance > 0.0  # nor the camera
    assert servo.status in (Status.REACHED, Status.BLOCKED), record.telemetry[-1].detail
    if servo.status is Status.BLOCKED:  # no other move would do: refused at rest, before moving
        assert np.array_equal(record.q_rad[-1], scenario.q0_rad)


LINK_ON_THE_WAY_SEED = 1793894966  # a wide pick whose servo path, once the fruit is measured, runs link2 into it


def test_a_pick_whose_path_would_take_a_link_into_the_fruit_brakes_moves_to_a_viewing_pose_and_is_reached(jaka):
    """A folded arm's upper arm can stand where the fruit is while the camera sits at z* in front of it: the pick was
    reached with link2 through the fruit. The rehearsal for the fruit as measured now finds it, and the servo brakes,
    moves to a viewing pose and reaches the fruit with every link clear of it."""
    from fruitservo.metrics import link_in_fruit

    servo, record, scenario = _run(jaka, CFG, LINK_ON_THE_WAY_SEED)
    details = [t.detail for t in record.telemetry]
    braking = next(k for k, d in enumerate(details) if d.endswith("braking to look for a viewing pose"))
    assert "would take link2 into the fruit" in details[braking]
    assert Stage.REPOSITION in [t.stage for t in record.telemetry[braking:]]
    assert servo.status is Status.REACHED, details[-1]
    assert link_in_fruit(jaka, T_EE_CAM, record, scenario.fruit_radius_m) == ""
    assert np.linalg.norm(record.final_fruit_cam_m - [0.0, 0.0, CFG.control.z_star_m]) < 0.003
