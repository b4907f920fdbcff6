"""Any 6-DOF arm: the scenarios start another arm where the JAKA Zu 3's camera starts, a URDF whose flange
is called tool0 builds the MuJoCo scene, and campaigns run on the arm they are given."""

import numpy as np
import pytest

from fruitservo.config import FruitservoConfig
from fruitservo.control.servo import Servo, Status
from fruitservo.experiments.campaign import CampaignSpec, run_one
from fruitservo.geometry import T_from_xyz_rpy
from fruitservo.loop import run_trial
from fruitservo.robot.arm import builtin_urdf, load_arm
from fruitservo.sim.scenarios import PAPER_START_Q_DEG, paper_nonsingular

CFG = FruitservoConfig()
T_EE_CAM = T_from_xyz_rpy(CFG.hand_eye.xyz_m, CFG.hand_eye.rpy_rad)


@pytest.fixture(scope="module")
def tool0_urdf(tmp_path_factory):
    path = tmp_path_factory.mktemp("arm") / "ur5e_tool0.urdf"
    path.write_text(builtin_urdf("ur5e").read_text().replace('"flange"', '"tool0"'))
    return path


def test_another_arm_starts_with_its_camera_where_the_jakas_is(jaka, ur5e):
    scenario = paper_nonsingular(ur5e, CFG)
    T_ur = ur5e.T_base_ee(scenario.q0_rad) @ T_EE_CAM
    T_jaka = jaka.T_base_ee(np.deg2rad(PAPER_START_Q_DEG)) @ T_EE_CAM
    assert np.allclose(T_ur, T_jaka, atol=1e-3)
    lim = ur5e.limits
    assert np.all(scenario.q0_rad > lim.q_min_rad + 0.29) and np.all(scenario.q0_rad < lim.q_max_rad - 0.29)


@pytest.mark.parametrize("arm_name", ["ur5e", "tool0"])
def test_the_paper_pick_is_reached_on_another_arm(ur5e, tool0_urdf, arm_name):
    arm = ur5e if arm_name == "ur5e" else load_arm(tool0_urdf)
    assert arm.ee_frame == ("flange" if arm_name == "ur5e" else "tool0")
    servo = Servo(arm, CFG)
    record = run_trial(paper_nonsingular(arm, CFG).point_sim(arm, CFG), servo)
    assert servo.status is Status.REACHED
    assert np.linalg.norm(record.final_fruit_cam_m - [0.0, 0.0, CFG.control.z_star_m]) < 0.0015


def test_a_tool0_flange_carries_the_camera_in_the_mujoco_scene(tool0_urdf):
    pytest.importorskip("mujoco")
    from fruitservo.sim.layout import SceneLayout
    from fruitservo.sim.scene import build_scene

    arm = load_arm(tool0_urdf)
    spec, _ = build_scene(arm.urdf_path, arm.ee_frame, CFG, SceneLayout(apples=(), trunk_xy_m=(3.0, 3.0)))
    model = spec.compile()
    assert model.camera("cam") is not None and model.site("laser") is not None
    with pytest.raises(ValueError, match="no link 'flange'"):
        build_scene(arm.urdf_path, "flange", CFG, SceneLayout(apples=(), trunk_xy_m=(3.0, 3.0)))


def test_a_campaign_runs_on_the_arm_it_is_given():
    row = run_one(CampaignSpec("paper-nonsingular", "continuous", 1, arm="ur5e"), 0)
    assert row["status"] == "reached" and row["error_mm"] < 3.0
