"""Kinematics of the shipped arms against finite differences and the makers' DH tables."""

import shutil

import numpy as np
import pytest

from fruitservo.geometry import make_T, rot_x, rot_z
from fruitservo.robot.arm import ArmModelError, builtin_urdf, load_arm
from fruitservo.sim.scenarios import PAPER_START_Q_DEG


def smallest_sv(arm, q, unit_scale=1000.0):
    J = arm.jacobian_base(q, np.array([0, 0, 0.08])).copy()
    J[:3] *= unit_scale
    return np.linalg.svd(J, compute_uv=False)[-1]


def fk_jacobian_by_differences(arm, q, p_ee, h=1e-6):
    J = np.zeros((6, 6))
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        Tp, Tm = arm.T_base_ee(q + dq), arm.T_base_ee(q - dq)
        J[:3, i] = ((Tp[:3, :3] @ p_ee + Tp[:3, 3]) - (Tm[:3, :3] @ p_ee + Tm[:3, 3])) / (2 * h)
        dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ arm.T_base_ee(q)[:3, :3].T
        J[3:, i] = [dR[2, 1], dR[0, 2], dR[1, 0]]
    return J


@pytest.mark.parametrize("name", ["jaka_zu3", "ur5e"])
def test_jacobian_matches_finite_differences(name):
    arm = load_arm(name)
    rng = np.random.default_rng(7)
    for _ in range(10):
        q = rng.uniform(-3, 3, 6)
        for p_ee in (np.zeros(3), np.array([0.01, -0.02, 0.08])):
            assert np.max(np.abs(arm.jacobian_base(q, p_ee) - fk_jacobian_by_differences(arm, q, p_ee))) < 1e-6


def test_jaka_zero_configuration_flange_matches_spec(jaka):
    assert np.linalg.norm(jaka.T_base_ee(np.zeros(6))[:3, 3] - [0.474, 0.0085, 0.033]) < 1e-3


def test_jaka_limits_from_spec(jaka):
    assert jaka.limits.q_min_rad == pytest.approx([-6.28, -1.48, -3.05, -1.48, -6.28, -6.28])
    assert jaka.limits.q_max_rad == pytest.approx([6.28, 4.62, 3.05, 4.62, 6.28, 6.28])
    assert jaka.limits.qd_max_rad_s == pytest.approx([3.14, 3.14, 3.14, 3.84, 3.84, 3.84])


def dh(theta, d, a, alpha):
    return make_T(rot_z(theta), [0, 0, 0]) @ make_T(np.eye(3), [0, 0, d]) @ make_T(np.eye(3), [a, 0, 0]) @ make_T(rot_x(alpha), [0, 0, 0])


def test_ur5e_matches_its_dh_table(ur5e):
    d = [0.1625, 0, 0, 0.1333, 0.0997, 0.0996]
    a = [0, -0.425, -0.3922, 0, 0, 0]
    alpha = [np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0]
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 6)
        T = np.eye(4)
        for i in range(6):
            T = T @ dh(q[i], d[i], a[i], alpha[i])
        assert np.allclose(ur5e.T_base_ee(q), T, atol=1e-9)


def test_jaka_urdf_matches_the_spec_dh_table(jaka):
    table = [(0.15055, 0, np.pi / 2), (0, 0.248, 0), (0, 0.228, 0), (-0.115, 0, np.pi / 2), (0.1175, 0, -np.pi / 2), (0.1065, 0, 0)]
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 6)
        T = make_T(np.eye(3), [-0.002, 0, -0.00001])
        for qi, (d, a, alpha) in zip(q, table):
            T = T @ dh(qi, d, a, alpha)
        # the URDF's 0.0119 mm joint-4 offset is the only difference from the DH form
        assert np.linalg.norm(jaka.T_base_ee(q)[:3, 3] - T[:3, 3]) < 5e-5
        assert np.allclose(jaka.T_base_ee(q)[:3, :3], T[:3, :3], atol=1e-9)


@pytest.mark.parametrize(
    "q_deg",
    [
        (20, 70, -60, 30, 0, 10),     # wrist: q5 = 0
        (20, 70, -60, 30, 180, 10),   # wrist: q5 = pi
        (20, 70, 0, 30, 60, 10),      # elbow: q3 = 0
    ],
)
def test_singular_families_have_tiny_smallest_singular_value(jaka, q_deg):
    assert smallest_sv(jaka, np.deg2rad(q_deg)) < 1e-4


def test_shoulder_singularity(jaka):
    q = np.deg2rad([30.0, 100.0, -40.0, 0.0, 50.0, 20.0])
    a2, a3, d5 = 0.248, 0.228, 0.1175
    q[3] = np.arcsin(-(a2 * np.cos(q[1]) + a3 * np.cos(q[1] + q[2])) / d5) - q[1] - q[2]
    assert np.rad2deg(q[3]) == pytest.approx(-97.14, abs=0.01)
    assert smallest_sv(jaka, q) < 1e-4


def test_ordinary_poses_are_outside_the_singular_region_in_mm_only(jaka):
    for q_deg in (PAPER_START_Q_DEG, (0, 152.6, 56.0, -19.0, 98.5, 0), (0, 159.0, 49.4, -23.4, 107.7, 0)):
        q = np.deg2rad(q_deg)
        assert 0.5 <= smallest_sv(jaka, q) <= 0.8
        assert smallest_sv(jaka, q, unit_scale=1.0) < 0.30  # in metres the damping would never switch off


def test_a_user_urdf_works_like_a_builtin(tmp_path, ur5e):
    text = builtin_urdf("ur5e").read_text().replace('link name="flange"', 'link name="my_tool"').replace(
        'child link="flange"', 'child link="my_tool"'
    )
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    arm = load_arm(path)
    assert arm.ee_frame == "my_tool"
    q = np.array([0.1, -1.0, 1.2, 0.3, -0.4, 0.5])
    assert np.allclose(arm.T_base_ee(q), ur5e.T_base_ee(q))
    assert np.allclose(arm.jacobian_base(q), ur5e.jacobian_base(q))


def test_bad_urdfs_are_refused(tmp_path):
    with pytest.raises(ArmModelError, match="no URDF"):
        load_arm(tmp_path / "missing.urdf")
    with pytest.raises(ArmModelError, match="unknown arm"):
        load_arm("kuka")
    two = tmp_path / "two.urdf"
    two.write_text(
        '<robot name="two"><link name="a"/><link name="b"/><link name="c"/>'
        '<joint name="j1" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" velocity="1" effort="1"/></joint>'
        '<joint name="j2" type="revolute"><parent link="b"/><child link="c"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" velocity="1" effort="1"/></joint></robot>'
    )
    with pytest.raises(ArmModelError, match="6 revolute joints"):
        load_arm(two)
    garbage = tmp_path / "garbage.urdf"
    garbage.write_text("not xml")
    with pytest.raises(ArmModelError):
        load_arm(garbage)
    shutil.copy(builtin_urdf("ur5e"), tmp_path / "u.urdf")
    with pytest.raises(ArmModelError, match="no frame"):
        load_arm(tmp_path / "u.urdf", ee_frame="nope")




def _cam_to_base(arm, q, p_cam):
    from fruitservo.config import FruitservoConfig

    T = arm.T_base_ee(q) @ FruitservoConfig().hand_eye.T_ee_cam
    return T[:3, 3], T[:3, :3] @ np.asarray(p_cam, dtype=float) + T[:3, 3]


def test_the_arm_own_links_block_a_sight_line_through_them(jaka, self_occluded_q):
    camera, hidden = _cam_to_base(jaka, self_occluded_q, [0.0, 0.0, 0.30])
    _, clear = _cam_to_base(jaka, self_occluded_q, [-0.05, -0.05, 0.30])
    assert jaka.sight_blocked(self_occluded_q, camera, hidden) == "link2"
    assert jaka.sight_blocked(self_occluded_q, camera, clear) is None
    assert jaka.sight_blocked(np.deg2rad(PAPER_START_Q_DEG), *_cam_to_base(jaka, np.deg2rad(PAPER_START_Q_DEG), [0, 0, 0.3])) is None


def test_the_bounding_sphere_check_never_skips_a_link_the_sight_line_crosses(jaka):
    """Over seeded random poses and segments (many of them through the arm), ``sight_blocked`` names the first
    link that an exact collision test of the segment against every link finds, and None where none does: the
    cheap bounding-sphere check in front of the exact one only ever leaves out links the segment misses."""
    import coal
    import pinocchio as pin

    rng = np.random.default_rng(7)
    lo, hi = jaka.limits.q_min_rad, jaka.limits.q_max_rad
    geometry, data = jaka._geometry, jaka._geometry_data
    hits = 0
    for _ in range(1500):
        q = rng.uniform(lo, hi)
        pin.updateGeometryPlacements(jaka._model, jaka._data, geometry, data, q)
        a = rng.uniform([-0.5, -0.5, -0.1], [0.5, 0.5, 0.8])
        near = data.oMg[int(rng.integers(geometry.ngeoms))].translation + rng.normal(size=3) * rng.uniform(0.0, 0.1)
        b = a + (near - a) * rng.uniform(0.3, 1.5)  # towards a link, passing it by up to some link widths
        found = jaka.sight_blocked(q, a, b)
        length = float(np.linalg.norm(b - a))
        z = (b - a) / length
        x = np.cross(z, np.eye(3)[int(np.argmin(np.abs(z)))])
        x /= np.linalg.norm(x)
        pose = coal.Transform3s(np.column_stack([x, np.cross(z, x), z]), (a + b) / 2.0)
        crossed = [str(jaka._model.frames[obj.parentFrame].name)
                   for obj, placement in zip(geometry.geometryObjects, data.oMg)
                   if coal.collide(coal.Capsule(0.0, length), pose, obj.geometry,
                                   coal.Transform3s(placement.rotation, placement.translation),
                                   coal.CollisionRequest(), coal.CollisionResult())]
        assert found == (crossed[0] if crossed else None)
        hits += bool(crossed)
    assert 300 < hits < 1200  # both kinds of segment were drawn


def test_an_arm_without_collision_geometry_blocks_nothing(ur5e):
    assert ur5e.sight_blocked(np.zeros(6), [0.0, 0.0, 0.0], [2.0, 2.0, 2.0]) is None  # straight through the arm


@pytest.mark.parametrize("gap_m, inside", [(-0.001, True), (0.001, False)])
def test_a_sphere_touching_a_link_side_is_found_inside_and_one_a_millimetre_off_is_not(jaka, gap_m, inside):
    """A fruit-sized sphere beside the middle of the upper arm's cylinder (link2: radius 45 mm in the URDF), reaching
    1 mm into it or keeping 1 mm off it."""
    q = np.deg2rad(PAPER_START_Q_DEG)
    import pinocchio as pin

    pin.updateGeometryPlacements(jaka._model, jaka._data, jaka._geometry, jaka._geometry_data, q)
    k = next(k for k, obj in enumerate(jaka._geometry.geometryObjects)
             if jaka._model.frames[obj.parentFrame].name == "link2")
    placement, radius = jaka._geometry_data.oMg[k], 0.040
    side = placement.rotation @ np.array([1.0, 0.0, 0.0])  # across the cylinder's axis (its z)
    centre = placement.translation + (0.045 + radius + gap_m) * side
    assert (jaka.link_inside(q, [(centre, radius)]) == "link2") is inside
    assert jaka.link_inside(q, [(centre + 1.0, radius)]) is None  # a metre off: nothing


def test_an_arm_without_collision_geometry_has_no_link_inside_any_sphere(ur5e):
    assert ur5e.link_inside(np.zeros(6), [(np.zeros(3), 10.0)]) is None


def test_a_trial_record_whose_fruit_a_link_passes_through_names_that_link(jaka):
    """``metrics.link_in_fruit`` over a recorded trial: the fruit (true centre in the camera frame at each cycle) put
    where link2 stands at the second cycle is found inside it; left where the camera sees it, nothing is."""
    from fruitservo.config import FruitservoConfig
    from fruitservo.geometry import invert_T
    from fruitservo.loop import TrialRecord
    from fruitservo.metrics import link_in_fruit

    T_ee_cam = FruitservoConfig().hand_eye.T_ee_cam
    q0 = np.deg2rad(PAPER_START_Q_DEG)
    q1 = q0 + 0.1
    import pinocchio as pin

    pin.updateGeometryPlacements(jaka._model, jaka._data, jaka._geometry, jaka._geometry_data, q1)
    link2 = next(jaka._geometry_data.oMg[k].translation.copy() for k, obj in enumerate(jaka._geometry.geometryObjects)
                 if jaka._model.frames[obj.parentFrame].name == "link2")
    ahead = np.array([0.0, 0.0, 0.3])
    inside = invert_T(jaka.T_base_ee(q1) @ T_ee_cam)[:3] @ np.append(link2, 1.0)
    assert link_in_fruit(jaka, T_ee_cam, TrialRecord(fruit_cam_m=[ahead, inside], q_rad=[q0, q1]), 0.04) == "link2"
    assert link_in_fruit(jaka, T_ee_cam, TrialRecord(fruit_cam_m=[ahead, ahead], q_rad=[q0, q1]), 0.04) == ""
