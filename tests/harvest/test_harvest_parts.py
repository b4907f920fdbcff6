"""The harvest's parts on their own: seeded trees, the bin, the joint-path planner, its configuration."""

from types import SimpleNamespace

import numpy as np
import pytest

from fruitservo.config import ConfigError, FruitservoConfig, from_dict
from fruitservo.geometry import invert_T, make_T, transform_point
from fruitservo.harvest.planner import plan_path, segment_clear
from fruitservo.harvest.run import harvest_config, tree_for
from fruitservo.harvest.sequence import (
    BACK_OFF_M, _pose_starts, _unreachable, approach_sigma, backed_off, camera_looking_x, clear_approach,
    goal_unreachable, holds_fruit, scan_pose, sighting,
)
from fruitservo.perception.segment import CircleFit
from fruitservo.harvest.tree import APPLES, MIN_GAP_M, PULL_OFF_N, RADIUS_M, Bin
from fruitservo.robot.reach import pose_ik
from fruitservo.sim.scenarios import PAPER_START_Q_DEG, start_pose


@pytest.mark.parametrize("seed", range(40))
def test_trees_are_drawn_as_documented(seed):
    cfg = FruitservoConfig()
    tree = tree_for(cfg, seed)
    apples = tree.apples
    assert APPLES[0] <= len(apples) <= APPLES[1]
    T_cam_world = invert_T(make_T(camera_looking_x(), np.array(cfg.harvest.scan_xyz_m)))
    for i, a in enumerate(apples):
        assert RADIUS_M[2] <= a.spec.radius_m <= RADIUS_M[3]
        assert PULL_OFF_N[0] <= a.pull_off_n <= PULL_OFF_N[1]
        c = transform_point(T_cam_world, a.spec.centre_m)  # in view of the scan pose
        assert c[2] > 0 and abs(c[0] / c[2]) * cfg.camera.f_px < cfg.camera.width_px / 2
        assert abs(c[1] / c[2]) * cfg.camera.f_px < cfg.camera.height_px / 2
        for b in apples[i + 1:]:
            gap = np.linalg.norm(np.subtract(a.spec.centre_m, b.spec.centre_m)) - a.spec.radius_m - b.spec.radius_m
            assert gap >= MIN_GAP_M - 1e-12
        # the stem hangs from a spur in front of its branch, straight above the apple
        assert a.spec.stem_top_m[2] > a.spec.centre_m[2] + a.spec.radius_m
        assert a.spur_base_m[0] > a.spec.stem_top_m[0]
    assert tree_for(cfg, seed) == tree  # the seed fixes the tree


def test_the_bin_holds_what_lies_inside_it_only():
    b = Bin((0.0, -0.45, 0.0), (0.13, 0.13), 0.15)
    assert b.holds(np.array([0.05, -0.4, 0.05]))
    assert not b.holds(np.array([0.2, -0.45, 0.05]))   # beside it
    assert not b.holds(np.array([0.0, -0.45, 0.3]))    # above its rim
    assert not b.holds(np.array([0.0, -0.45, -0.05]))  # under its floor


def _walled(q):
    """Valid poses of a 2-joint toy: everything but a wall at |q0| < 0.2 that stops short of q1 = -0.8."""
    return not (abs(q[0]) < 0.2 and q[1] > -0.8)


BUDGET = FruitservoConfig().harvest.plan_checks  # the planner's default budget of pose checks


def test_planner_takes_the_straight_path_when_it_is_clear():
    path = plan_path(np.array([-0.5, -0.9]), np.array([0.5, -0.9]), _walled, np.full(2, -1.0), np.full(2, 1.0), BUDGET)
    assert len(path) == 1 and np.allclose(path[0], [0.5, -0.9])


def test_planner_goes_round_what_blocks_the_straight_path():
    start, goal = np.array([-0.5, 0.5]), np.array([0.5, 0.5])
    assert not segment_clear(start, goal, _walled)
    path = plan_path(start, goal, _walled, np.full(2, -1.0), np.full(2, 1.0), BUDGET)
    assert path is not None and np.allclose(path[-1], goal)
    points = [start, *path]
    assert all(segment_clear(a, b, _walled) for a, b in zip(points[:-1], points[1:]))
    assert min(p[1] for p in path) < -0.8  # under the wall's end


def test_planner_refuses_a_goal_inside_an_obstacle():
    assert plan_path(np.array([-0.5, 0.5]), np.array([0.0, 0.5]), _walled, np.full(2, -1.0), np.full(2, 1.0), BUDGET) is None


def test_planner_stops_its_search_at_its_budget_of_pose_checks():
    """The search stops once it has spent its budget of pose checks (work, not time: the same plan on any
    machine), overshooting by at most one step of the search (the checks along its new segments); a budget too
    small for the way round the wall finds nothing, the default one finds it."""
    start, goal = np.array([-0.5, 0.5]), np.array([0.5, 0.5])
    checks = []

    def counted(q):
        checks.append(q)
        return _walled(q)

    straight = []
    segment_clear(start, goal, lambda q: straight.append(q) or _walled(q))
    before = 1 + len(straight)  # the goal's check and the straight path's, up to its first blocked pose
    assert plan_path(start, goal, counted, np.full(2, -1.0), np.full(2, 1.0), 20) is None
    assert 20 <= len(checks) - before <= 20 + 100
    assert plan_path(start, goal, _walled, np.full(2, -1.0), np.full(2, 1.0), BUDGET) is not None


def test_a_move_wedged_against_the_scene_first_backs_out_along_the_optical_axis(jaka):
    """A gripper that touches the tree backs out the way it came in, its orientation kept; not when the way back
    is blocked too."""
    cfg = harvest_config(FruitservoConfig())
    T_ee_cam = cfg.hand_eye.T_ee_cam

    def camera(q_rad):
        return jaka.T_base_ee(q_rad) @ T_ee_cam

    q_start = start_pose(jaka, cfg, PAPER_START_Q_DEG)
    T_in = camera(q_start)
    T_in[:3, 3] += BACK_OFF_M * T_in[:3, 2]  # the gripper moved in along its axis from the start pose
    q = pose_ik(jaka, T_ee_cam, T_in, [q_start], 0.0, 0.0, cfg.singularity.length_scale)

    cell = SimpleNamespace(arm=jaka, cfg=cfg, q=q)
    q_back = backed_off(cell, lambda _q: True)
    T0, T1 = camera(q), camera(q_back)
    assert np.allclose(T1[:3, :3], T0[:3, :3], atol=1e-3)
    assert np.linalg.norm(T1[:3, 3] - (T0[:3, 3] - BACK_OFF_M * T0[:3, 2])) < 1e-3
    blocked_behind = lambda q_rad: float((camera(q_rad)[:3, 3] - T0[:3, 3]) @ T0[:3, 2]) > -0.5 * BACK_OFF_M  # noqa: E731
    assert backed_off(cell, blocked_behind) is None


def test_a_bad_harvest_value_names_its_key():
    with pytest.raises(ConfigError, match="harvest.pattern"):
        from_dict({"harvest": {"pattern": "shake"}})
    with pytest.raises(ConfigError, match="harvest.grip_torque_n_m"):
        from_dict({"harvest": {"grip_torque_n_m": -1.0}})


@pytest.mark.parametrize("fruit", [(0.55, -0.15, 0.40), (0.45, -0.30, 0.40), (0.55, 0.30, 0.40)])
def test_the_viewing_pose_is_one_from_which_the_servo_need_not_damp(jaka, fruit):
    """Of the arm's joint solutions for a viewing pose (the fruit 0.22 m straight ahead), the one taken is one whose
    approach keeps off the poses where eq. 16 damps, though another is nearer the arm: from it the servo reaches the
    fruit without damping once; from the nearer one it damps (where it gives up the orientation, and can swing the
    camera round the fruit)."""
    from fruitservo.control.servo import Servo, Status
    from fruitservo.loop import run_trial
    from fruitservo.sim.point import PointSensorNoise, PointSim

    cfg, fruit_m = harvest_config(FruitservoConfig()), np.array(fruit)
    q_scan = scan_pose(jaka, cfg, [start_pose(jaka, cfg, PAPER_START_Q_DEG)])  # the solutions searched as the harvest does
    R, lim = camera_looking_x(), cfg.limits
    T_view = make_T(R, fruit_m - 0.22 * R[:, 2])
    found: list[np.ndarray] = []
    for start in _pose_starts(jaka, [q_scan])[:40]:
        q = pose_ik(jaka, cfg.hand_eye.T_ee_cam, T_view, [start], lim.reach_margin_rad, lim.reach_min_sigma,
                    cfg.singularity.length_scale)
        if q is not None and not any(np.allclose(q, p, atol=0.01) for p in found):
            found.append(q)
    distance = 0.22 - cfg.control.z_star_m
    damped = [q for q in found if approach_sigma(jaka, cfg, q, T_view, distance) < cfg.singularity.w0]
    assert damped and len(damped) < len(found)

    def damped_cycles(q_start):
        sim = PointSim(jaka, cfg, q_start, fruit_m, 0.042, PointSensorNoise(), np.random.default_rng(0))
        servo = Servo(jaka, cfg)
        record = run_trial(sim, servo)
        return servo.status, sum(t.lam > 0.0 for t in record.telemetry)

    chosen = clear_approach(jaka, cfg, damped[0], found, T_view, distance)  # the arm now at a damped one
    assert approach_sigma(jaka, cfg, chosen, T_view, distance) >= cfg.singularity.w0
    assert damped_cycles(chosen) == (Status.REACHED, 0)
    assert damped_cycles(damped[0])[1] > 0


def test_a_small_apple_beyond_its_plausible_places_is_not_refused_from_the_scan(jaka):
    """Placed by its image radius, a small apple lies nearer than its places for the plausible radii (the prior's
    r_a -+ 2 sigma: 35-59 mm). An apple of 30 mm seen straight ahead of the scan camera, within reach where it is
    but beyond it at the nearest of those places (and so at all of them: the reachable part of a line of sight is an
    interval), is not refused from the scan: the search along its line of sight spans
    ``harvest.fruit_radius_range_m``, down to 30 mm."""
    cfg = harvest_config(FruitservoConfig())
    q_scan = scan_pose(jaka, cfg, [start_pose(jaka, cfg, PAPER_START_Q_DEG)])
    T_scan = jaka.T_base_ee(q_scan) @ cfg.hand_eye.T_ee_cam
    radius, smallest_plausible = 0.030, min(cfg.depth.plausible_radii_m)
    assert cfg.harvest.fruit_radius_range_m[0] <= radius < smallest_plausible

    def at(z_m):
        return transform_point(T_scan, np.array([0.0, 0.0, z_m]))

    # the farthest depth straight ahead at which the goal can be reached, to 5 mm: bisected between one reached
    # and one beyond
    near, far = 0.8, 1.0
    assert not goal_unreachable(jaka, cfg, q_scan, at(near)) and goal_unreachable(jaka, cfg, q_scan, at(far))
    while far - near > 0.005:
        mid = 0.5 * (near + far)
        near, far = (mid, far) if not goal_unreachable(jaka, cfg, q_scan, at(mid)) else (near, mid)
    z_true = near
    assert goal_unreachable(jaka, cfg, q_scan, at(z_true * smallest_plausible / radius))

    circle = CircleFit(cfg.camera.u0_px, cfg.camera.v0_px, cfg.camera.f_px * radius / z_true, 1.0)
    seen = sighting(circle, T_scan, cfg, None)
    assert np.linalg.norm(seen.span_m[0] - at(z_true)) < 1e-9
    assert _unreachable(SimpleNamespace(arm=jaka, cfg=cfg, q_scan=q_scan), seen) == ""


def test_the_grasp_check_reads_the_fingers_and_the_laser():
    """What the gripper senses decides whether it holds a fruit: two fingers held open by something and the laser
    on something within the goal depth; no reading right after a near one is a fruit on the laser's window (held);
    no reading after a far one tells nothing yet (None); fingers closed on nothing, or a laser seeing only what lies
    beyond the goal depth, are no grasp, each with its reason."""
    cfg = FruitservoConfig()
    on_fruit, shut = np.array([0.3, 0.25, 0.35]), np.full(3, 0.9)

    def check(fingers, range_m, last_m):
        frame = SimpleNamespace(laser_range_m=range_m)
        cell = SimpleNamespace(cfg=cfg, sim=SimpleNamespace(finger_angles_rad=fingers),
                               devices=SimpleNamespace(frame=frame), last_range_m=last_m)
        return holds_fruit(cell)

    assert check(on_fruit, 0.014, 0.014) == ""
    assert check(on_fruit, None, 0.002) == ""
    assert check(on_fruit, None, 0.034) is None
    assert "nothing nearer than 90 mm" in check(on_fruit, 0.09, 0.09)
    assert check(shut, 0.014, 0.014).startswith("0 finger(s)")
