"""The MuJoCo engine: scene, sensors, kinematics and closed loop on rendered images."""

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from fruitservo.config import FruitservoConfig, from_dict
from fruitservo.geometry import T_from_xyz_rpy, invert_T, transform_point
from fruitservo.runs import run_sim
from fruitservo.sim.disturbance import Push, push_force
from fruitservo.sim.scene import build_scene
from fruitservo.sim.scenarios import SIM_SCENARIOS, sim_scenario
from fruitservo.sim.world import MujocoSim


@pytest.fixture(scope="module")
def cfg():
    return FruitservoConfig()


@pytest.mark.parametrize("name", SIM_SCENARIOS)
def test_every_scenario_loads_and_steps_without_warnings(jaka, cfg, name):
    scenario = sim_scenario(name, jaka, cfg, seed=1)
    with scenario.make_sim(jaka, cfg, render=False) as sim:
        for _ in range(50):
            sim.apply(np.full(6, 0.05))
        assert all(w.number == 0 for w in sim.data.warning)
        assert np.all(np.isfinite(sim.data.qpos))


def test_simulator_kinematics_match_the_controllers(jaka, cfg):
    scenario = sim_scenario("paper-nonsingular", jaka, cfg)
    T_ee_cam = T_from_xyz_rpy(cfg.hand_eye.xyz_m, cfg.hand_eye.rpy_rad)
    rng = np.random.default_rng(5)
    with scenario.make_sim(jaka, cfg, render=False) as sim:
        for _ in range(10):
            q = rng.uniform(-2.5, 2.5, 6)
            sim.data.qpos[sim._qadr] = q
            mujoco.mj_forward(sim.model, sim.data)
            assert np.max(np.abs(sim.T_world_cam() - jaka.T_base_ee(q) @ T_ee_cam)) < 1e-9


def test_a_projected_point_lands_where_it_renders(jaka, cfg):
    scenario = sim_scenario("paper-nonsingular", jaka, cfg)
    spec, handles = build_scene(jaka.urdf_path, jaka.ee_frame, cfg, scenario.layout)
    T_world_cam = jaka.T_base_ee(scenario.q0_rad) @ T_from_xyz_rpy(cfg.hand_eye.xyz_m, cfg.hand_eye.rpy_rad)
    markers = [np.array([-0.06, 0.04, 0.2]), np.array([0.08, -0.05, 0.25]), np.array([0.0, 0.0, 0.15])]
    spec.add_material(name="marker", rgba=[0, 0, 1, 1], emission=1.0, specular=0.0)
    for k, p_cam in enumerate(markers):
        spec.worldbody.add_geom(name=f"marker{k}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.003, 0, 0],
                                pos=transform_point(T_world_cam, p_cam), material="marker")
    with MujocoSim(spec.compile(), handles, cfg, scenario.q0_rad, scenario.laser, (), np.random.default_rng(0)) as sim:
        image = sim.render().astype(int)
    blue = (image[..., 2] > 200) & (image[..., 0] < 60) & (image[..., 1] < 60)
    for p_cam in markers:
        u = cfg.camera.f_px * p_cam[0] / p_cam[2] + cfg.camera.u0_px
        v = cfg.camera.f_px * p_cam[1] / p_cam[2] + cfg.camera.v0_px
        ys, xs = np.nonzero(blue[int(v) - 15:int(v) + 15, int(u) - 15:int(u) + 15])
        assert len(xs) > 5
        assert abs(xs.mean() + int(u) - 15 - u) < 1.0 and abs(ys.mean() + int(v) - 15 - v) < 1.0


def _laser_free(jaka, cfg):
    """The paper's scenario with a laser that neither adds noise nor drops readings."""
    scenario = sim_scenario("paper-nonsingular", jaka, cfg)
    return dataclasses.replace(scenario, laser=dataclasses.replace(scenario.laser, sigma_m=0.0, dropout=0.0))


def test_the_rangefinder_matches_the_geometric_distance(jaka, cfg):
    laser_free = _laser_free(jaka, cfg)
    with laser_free.make_sim(jaka, cfg, render=False) as sim:
        radius = laser_free.layout.apples[0].radius_m
        for step in range(40):  # walk the camera sideways until the beam crosses the apple
            T_cam_world = invert_T(sim.T_world_cam())
            c = transform_point(T_cam_world, sim.fruit_world_m())
            dx, dy = c[0] - cfg.depth.laser_offset_m[0], c[1] - cfg.depth.laser_offset_m[1]
            reading = sim.sense().laser_range_m
            if dx * dx + dy * dy < (0.8 * radius) ** 2:
                assert reading == pytest.approx(c[2] - np.sqrt(radius**2 - dx * dx - dy * dy), abs=1e-6)
                return
            J = jaka.jacobian_base(sim.data.qpos[sim._qadr], np.array(cfg.hand_eye.xyz_m))
            v_cam = np.array([dx, dy, 0.0]) * 2.0
            sim.apply(np.linalg.solve(J, np.r_[sim.T_world_cam()[:3, :3] @ v_cam, 0, 0, 0]))
    pytest.fail("the laser beam never reached the apple")


def test_a_fruit_pressed_against_the_laser_window_gives_no_reading(jaka, cfg):
    """With the laser's origin inside the fruit (the fruit pressed against its window, as in a gripper) MuJoCo's ray
    finds the fruit's far side from within; a rangefinder reads nothing so near, and neither does the simulated one.
    A millimetre clear of the window it reads the millimetre."""
    laser_free = _laser_free(jaka, cfg)
    with laser_free.make_sim(jaka, cfg, render=False) as sim:
        radius = laser_free.layout.apples[0].radius_m
        fruit = sim.model.geom(sim.handles.apple_geoms[0]).id
        apple = sim.model.geom_bodyid[fruit]
        site = sim.model.site(sim.handles.laser_site).id
        beam = sim.data.site_xmat[site].reshape(3, 3)[:, 2]
        for ahead_m, expected in ((0.6 * radius, None), (radius + 0.001, 0.001)):
            sim.model.body_pos[apple] += sim.data.site_xpos[site] + ahead_m * beam - sim.data.geom_xpos[fruit]
            mujoco.mj_forward(sim.model, sim.data)
            reading = sim.sense().laser_range_m
            assert reading == (None if expected is None else pytest.approx(expected, abs=1e-6)), (ahead_m, reading)


def test_a_push_moves_the_apple_and_it_swings_back(jaka, cfg):
    scenario = dataclasses.replace(sim_scenario("paper-nonsingular", jaka, cfg),
                                   pushes=(Push("apple0", 0.1, 0.6, (0.2, 0.0, 0.0)),))
    with scenario.make_sim(jaka, cfg, render=False) as sim:
        rest = sim.fruit_world_m()
        moved = []
        for _ in range(60):
            sim.apply(np.zeros(6))
            moved.append(sim.fruit_world_m()[0] - rest[0])
        mass = sim.model.body("apple0").subtreemass[0]
    apple = scenario.layout.apples[0]
    lever = apple.stem_m + apple.radius_m
    # static deflection of a sprung pendulum: F L = (m g L + k) theta
    expected = lever * 0.2 * lever / (mass * 9.81 * lever + scenario.layout.stem_stiffness)
    assert max(moved) == pytest.approx(expected, rel=0.3)
    assert abs(moved[-1]) < 0.3 * max(moved)  # and the damped stem brings it back
    assert push_force(scenario.pushes[0], 0.4)[0] == pytest.approx(0.2)
    assert not np.any(push_force(scenario.pushes[0], 0.05))


def test_closed_loop_on_rendered_images_reaches_the_fruit(jaka, tmp_path):
    cfg = from_dict({})
    run = run_sim(jaka, cfg, "paper-nonsingular", seed=0, out_dir=tmp_path, video=True)
    s = run.summary
    assert s.success and s.status == "reached"
    assert s.error_mm <= 2.0 and 2.2 <= s.motion_time_s <= 3.0
    for name in ("summary.json", "telemetry.csv", "config.toml", "camera.mp4", "fig07_path.png", "fig13_singular_value.png"):
        assert (tmp_path / name).stat().st_size > 0


@pytest.mark.parametrize("force_n", [(0.0, 0.2, 0.0), (0.15, -0.15, 0.0)])
def test_the_servo_waits_for_a_pushed_fruit_to_hold_still_before_it_overfills_the_image(jaka, force_n):
    """A push in the last stretch, where the fruit overfills the image and its place is dead-reckoned as if it
    stood still: without the wait the camera arrives millimetres beside it, with the wait centred on it."""
    from fruitservo.metrics import summarize
    from fruitservo.runs import pick_trial

    lateral, motion = {}, {}
    for wait_s in (0.0, FruitservoConfig().control.steady_wait_s):
        cfg = from_dict({"control": {"steady_wait_s": wait_s}})
        scenario = dataclasses.replace(sim_scenario("paper-nonsingular", jaka, cfg),
                                       pushes=(Push("apple0", 1.9, 0.8, force_n),))
        s = summarize(pick_trial(jaka, cfg, scenario), cfg)
        assert s.status == "reached"
        lateral[wait_s], motion[wait_s] = math.hypot(s.error_x_mm, s.error_y_mm), s.motion_time_s
    no_wait, wait = sorted(lateral)
    assert lateral[no_wait] > 2.5 and lateral[wait] < 0.5, lateral
    assert motion[wait] > motion[no_wait] + 0.3, motion  # it did wait


def test_a_seeded_run_is_repeatable(jaka):
    cfg = from_dict({})
    a = run_sim(jaka, cfg, "disturbed", seed=4).record
    b = run_sim(jaka, cfg, "disturbed", seed=4).record
    assert [dataclasses.astuple(t) for t in a.telemetry] == [dataclasses.astuple(t) for t in b.telemetry]


def test_the_singular_path_engages_the_damping_and_still_picks(jaka):
    run = run_sim(jaka, from_dict({}), "paper-singular", seed=0)
    tel = run.record.telemetry
    sigma = np.array([t.sigma_min for t in tel])
    t = np.array([x.t_s for x in tel])
    inside = t[sigma < 0.30]
    assert inside.size and 0.2 * t[-1] < np.mean(inside) < 0.8 * t[-1]  # the dip lies inside the run
    assert max(x.lam for x in tel if np.isfinite(x.lam)) > 0.2
    qd = np.array([x.qd_rad_s for x in tel])
    assert np.all(np.abs(qd) <= jaka.limits.qd_max_rad_s)
    assert run.summary.success and run.summary.error_mm <= 3.0


def test_after_a_move_to_a_viewing_pose_the_fruit_is_found_again(jaka):
    """The move sweeps the view far from the fruit (the lock loses it); at the viewing pose the chain must
    choose the target straight ahead again rather than stay lost."""
    from fruitservo.control.stages import Stage
    from fruitservo.runs import pick_trial

    cfg = FruitservoConfig()
    scenario = sim_scenario("wide", jaka, cfg, 2214077229, randomize=True)  # a wide pick that starts with a joint move
    record = pick_trial(jaka, cfg, scenario)
    stages = [t.stage for t in record.telemetry]
    assert stages[0] is Stage.REPOSITION
    after = [(t, p) for t, p in zip(record.telemetry, record.fruit_cam_m) if t.stage not in (Stage.REPOSITION, None)]
    assert len(after) >= 10, "the servo went on from the viewing pose"
    f = cfg.camera.f_px
    for t, p in after[:10]:  # the target itself, where the truth projects
        assert abs(t.du_px - f * p[0] / p[2]) < 5.0 and abs(t.dv_px - f * p[1] / p[2]) < 5.0


@pytest.fixture(scope="module")
def arm_in_view(jaka, cfg):
    """A wide pick whose camera looks at the fruit past the arm's own upper arm."""
    from fruitservo.runs import pick_trial

    return pick_trial(jaka, cfg, sim_scenario("wide", jaka, cfg, 2218153353, randomize=True))


def test_a_laser_range_off_the_arms_own_link_is_refused(arm_in_view, cfg):
    """At this pick's viewing pose the camera sees the fruit 0.39 m ahead past the upper arm, and the laser's beam
    meets the upper arm 60 mm out: taken as the fruit's range, it ended the pick `reached` 0.33 m from the fruit.
    The arm model tells the servo what the beam met."""
    from fruitservo.control.servo import Status
    from fruitservo.estimation.kalman import Refusal

    record = arm_in_view
    assert any(t.laser_refusal is Refusal.ON_ARM for t in record.telemetry)
    final = record.telemetry[-1]
    error_m = float(np.linalg.norm(record.final_fruit_cam_m - [0.0, 0.0, cfg.control.z_star_m]))
    assert final.status is not Status.REACHED or error_m < 0.003, (final.status, error_m)


def test_a_fit_the_arms_own_link_cuts_is_not_taken_for_the_fruit(arm_in_view, cfg):
    """Later in the same pick the upper arm comes across the fruit: the cycle it cuts the outline, the circle fitted
    to what is left was 18 px off in u and 9 in v and a fifth too small (its depth 385 mm against 299), and the
    fruit's place dead-reckoned from it while the link hid the fruit sent the camera away. The fit is refused; the
    place is the last good one, and the dead-reckoned image error stays on the truth."""
    hidden = [(t, p) for t, p in zip(arm_in_view.telemetry, arm_in_view.fruit_cam_m)
              if t.detail.startswith("hidden by the arm's own links")]
    assert len(hidden) >= 5
    f = cfg.camera.f_px
    for t, p in hidden[:5]:
        assert abs(t.du_px - f * p[0] / p[2]) < 2.0 and abs(t.dv_px - f * p[1] / p[2]) < 2.0, (t.t_s, t.du_px, t.dv_px)
        assert abs(t.z_m - p[2]) < 0.01
