"""Hand-computed values of the paper's equations and the sign conventions."""

import math

import numpy as np
import pytest

from fruitservo.control.dls import damping
from fruitservo.control.ibvs import (
    approach_speed, filtered_derivative, image_error, interaction_matrix, pd_camera_velocity, transition_weight,
)
from fruitservo.control.stages import Method, Stage, classify_stage, plan_depth_and_speed
from fruitservo.estimation.depth import laser_centre_depth, radius_depth

F = 437.8666


def test_eq8_at_400_mm_gives_145_8_mm_s():
    assert approach_speed(0.400, 0.060, 25.0) * 1000 == pytest.approx(145.8, abs=0.05)
    assert approach_speed(0.400, 0.060, 25.0) == pytest.approx(25 * math.log(341) / 1000)


def test_eq8_is_zero_at_and_inside_the_goal():
    assert approach_speed(0.060, 0.060, 25.0) == 0.0
    assert approach_speed(0.050, 0.060, 25.0) == 0.0
    assert approach_speed(0.061, 0.060, 25.0) * 1000 == pytest.approx(25 * math.log(2))


def test_eq12_weight_at_27_5_px_is_one_half_and_clipped_outside():
    assert transition_weight(27.5, 15.0, 40.0) == pytest.approx(0.5)
    assert transition_weight(40.0, 15.0, 40.0) == 1.0
    assert transition_weight(15.0, 15.0, 40.0) == 0.0
    assert transition_weight(100.0, 15.0, 40.0) == 1.0
    assert transition_weight(3.0, 15.0, 40.0) == 0.0


def test_eq16_lambda_at_sigma_0_15_is_0_125():
    assert damping(0.15, 0.25, 0.30) == pytest.approx(0.125)
    assert damping(0.0, 0.25, 0.30) == pytest.approx(0.25)
    assert damping(0.30, 0.25, 0.30) == 0.0
    assert damping(0.7, 0.25, 0.30) == 0.0


def test_eq7_radius_depth():
    # The paper's camera: 51 px at 400 mm, 69 px at 300 mm, 206 px at 100 mm.
    assert radius_depth(F * 0.047 / 0.400, F, 0.047) == pytest.approx(0.400)
    assert radius_depth(51.45, F, 0.047) == pytest.approx(0.400, rel=2e-3)
    assert radius_depth(205.8, F, 0.047) == pytest.approx(0.100, rel=1e-3)


def test_eq2_interaction_matrix_entries():
    L = interaction_matrix(64.0, -48.0, 0.34, F)
    assert L[0, 0] == pytest.approx(-F / 0.34) and L[1, 1] == pytest.approx(-F / 0.34)
    assert L[0, 2] == pytest.approx(64.0 / 0.34) and L[1, 2] == pytest.approx(-48.0 / 0.34)
    assert np.array_equal(L[2], [0.0, 0.0, 1.0])


def test_eq2_rows_match_finite_differences_of_the_projection():
    point = np.array([0.05, -0.037, 0.34])
    du, dv = F * point[0] / point[2], F * point[1] / point[2]
    L = interaction_matrix(du, dv, point[2], F)
    h = 1e-7
    for axis in range(3):
        v = np.zeros(3)
        v[axis] = 1.0
        moved = point - h * v  # the camera moves by +h v, so the static point moves by -h v in its frame
        rate = np.array([F * moved[0] / moved[2] - du, F * moved[1] / moved[2] - dv]) / h
        assert rate == pytest.approx(L[:2, axis], rel=1e-5, abs=1e-3)


def test_a_camera_step_along_plus_z_reduces_the_fruit_depth(jaka):
    """Through the whole chain: eq. 5 to the base frame, the joint solve, the arm moving one period."""
    from fruitservo.config import FruitservoConfig
    from fruitservo.control.dls import dls_joint_velocity
    from fruitservo.sim.scenarios import paper_nonsingular

    cfg = FruitservoConfig()
    sim = paper_nonsingular(jaka, cfg).point_sim(jaka, cfg)
    before = sim.sense().fruit_cam_m
    R_base_cam = sim.T_world_cam()[:3, :3]
    v_cam = np.array([0.0, 0.0, 0.1])  # +z_c: towards the fruit
    J = jaka.jacobian_base(sim.q, np.array(cfg.hand_eye.xyz_m))
    qd = dls_joint_velocity(J, np.r_[R_base_cam @ v_cam, 0, 0, 0], 0.25, 0.30, 1000.0).qd_rad_s
    sim.apply(qd)
    sim.apply(np.zeros(6))  # the command acts one period late
    after = sim.sense().fruit_cam_m
    # 4 mm closer; the joints move linearly over the period, so the path curves by some 0.05 mm
    assert after[2] == pytest.approx(before[2] - 0.1 * cfg.control.period_s, abs=1e-4)
    assert after[:2] == pytest.approx(before[:2], abs=1e-4)


def test_eq4_solves_the_interaction_matrix():
    error = np.array([-64.0, 48.0])
    rate = np.array([3.0, -2.0])
    v = pd_camera_velocity(error, rate, 0.34, 0.12, F, (0.85, 0.82, 0.0), (0.05, 0.05, 0.0), 64.0, -48.0)
    desired = np.array([0.85 * -64 + 0.05 * 3, 0.82 * 48 + 0.05 * -2, 0.12])
    assert v == pytest.approx(np.linalg.solve(interaction_matrix(64.0, -48.0, 0.34, F), desired))


def test_positive_du_gives_camera_velocity_along_plus_x():
    v = pd_camera_velocity(np.array([-20.0, 0.0]), np.zeros(2), 0.3, 0.0, F, (0.85, 0.82, 0), (0.05, 0.05, 0), 20.0, 0.0)
    assert v[0] > 0 and v[1] == 0 and v[2] == 0
    v = pd_camera_velocity(np.array([0.0, -20.0]), np.zeros(2), 0.3, 0.0, F, (0.85, 0.82, 0), (0.05, 0.05, 0), 0.0, 20.0)
    assert v[1] > 0


def test_approach_compensates_the_outward_image_drift():
    # With du > 0 and the camera approaching, the feature drifts outward; eq. 4 solved in full adds v_x to cancel it.
    still = pd_camera_velocity(np.array([-20.0, 0]), np.zeros(2), 0.3, 0.0, F, (0.85, 0.82, 0), (0, 0, 0), 20.0, 0.0)
    moving = pd_camera_velocity(np.array([-20.0, 0]), np.zeros(2), 0.3, 0.1, F, (0.85, 0.82, 0), (0, 0, 0), 20.0, 0.0)
    assert moving[0] > still[0]


def test_filtered_derivative_raw_and_smoothed():
    raw = filtered_derivative(np.array([0.0, 0.0]), np.array([5.0, 5.0]), np.array([1.0, -1.0]), 0.04, 0.0)
    assert raw == pytest.approx([25.0, -25.0])
    smooth = filtered_derivative(np.array([0.0, 0.0]), np.array([0.0, 0.0]), np.array([1.0, -1.0]), 0.04, 0.08)
    assert smooth == pytest.approx([25.0 / 3, -25.0 / 3])


def test_image_error():
    assert image_error(3.0, 4.0) == 5.0


def test_stage_edges_per_method():
    assert classify_stage(Method.CONTINUOUS, 41, 15, 40) is Stage.ALIGN
    assert classify_stage(Method.CONTINUOUS, 40, 15, 40) is Stage.TRANSITION
    assert classify_stage(Method.CONTINUOUS, 15, 15, 40) is Stage.TRANSITION
    assert classify_stage(Method.CONTINUOUS, 14.9, 15, 40) is Stage.APPROACH
    assert classify_stage(Method.DISCONTINUOUS, 30, 15, 40) is Stage.ALIGN
    assert classify_stage(Method.TRADITIONAL, 14.9, 15, 40) is Stage.APPROACH


def test_plans_of_the_three_variants():
    args = dict(delta_m_px=15.0, delta_n_px=40.0, z_star_m=0.06, gain_mm_s=25.0)
    v_r, v_l = approach_speed(0.30, 0.06, 25), approach_speed(0.20, 0.06, 25)
    trad = plan_depth_and_speed(Method.TRADITIONAL, 60.0, 0.30, None, **args)
    assert trad.v_z_m_s == 0.0 and trad.z_m == 0.30
    disc = plan_depth_and_speed(Method.DISCONTINUOUS, 27.5, 0.30, 0.20, **args)
    assert disc.v_z_m_s == pytest.approx(v_r) and disc.stage is Stage.ALIGN
    cont = plan_depth_and_speed(Method.CONTINUOUS, 27.5, 0.30, 0.20, **args)
    assert cont.weight == pytest.approx(0.5)
    assert cont.v_z_m_s == pytest.approx(0.5 * v_r + 0.5 * v_l)
    assert cont.z_m == pytest.approx(0.25)
    near = plan_depth_and_speed(Method.CONTINUOUS, 5.0, 0.30, 0.20, **args)
    assert near.stage is Stage.APPROACH and near.v_z_m_s == pytest.approx(v_l) and near.z_m == 0.20


def test_no_blind_approach_without_laser():
    plan = plan_depth_and_speed(Method.CONTINUOUS, 5.0, 0.30, None, 15.0, 40.0, 0.06, 25.0)
    assert plan.laser_missing and plan.v_z_m_s == 0.0


def test_laser_centre_depth_adds_the_sphere_cap():
    # beam 20 mm off the axis, fruit centred: the beam meets the sphere sqrt(47^2 - 20^2) mm before its centre
    z = laser_centre_depth(0.2, 0.0, 0.0, 0.24, F, (0.02, 0.0), 0.047)
    assert z == pytest.approx(0.2 + math.sqrt(0.047**2 - 0.02**2))
    assert laser_centre_depth(0.2, 200.0, 0.0, 0.24, F, (0.02, 0.0), 0.047) is None


def test_an_error_growing_past_delta_m_mid_approach_makes_the_traditional_variant_align_again():
    """Stages follow this cycle's error alone: a push during the approach stops the traditional
    variant's z motion until it has re-aligned; the continuous one keeps approaching, blended."""
    args = dict(z_radius_m=0.20, z_laser_m=0.20, delta_m_px=15.0, delta_n_px=40.0, z_star_m=0.06, gain_mm_s=25.0)
    before = plan_depth_and_speed(Method.TRADITIONAL, e_px=10.0, **args)
    pushed = plan_depth_and_speed(Method.TRADITIONAL, e_px=22.0, **args)
    again = plan_depth_and_speed(Method.TRADITIONAL, e_px=12.0, **args)
    assert before.stage is Stage.APPROACH and before.v_z_m_s > 0.1
    assert pushed.stage is Stage.ALIGN and pushed.v_z_m_s == 0.0
    assert again.stage is Stage.APPROACH and again.v_z_m_s == before.v_z_m_s
    continuous = plan_depth_and_speed(Method.CONTINUOUS, e_px=22.0, **args)
    assert continuous.stage is Stage.TRANSITION and continuous.v_z_m_s == pytest.approx(before.v_z_m_s)
