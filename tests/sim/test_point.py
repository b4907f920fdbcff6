"""The point engine's camera: what it sees of the fruit."""

import numpy as np

from fruitservo.config import FruitservoConfig
from fruitservo.sim.point import PointSensorNoise, PointSim

CFG = FruitservoConfig()


def _seen(arm, q, fruit_cam_m):
    T = arm.T_base_ee(q) @ CFG.hand_eye.T_ee_cam
    fruit_base = T[:3, :3] @ np.asarray(fruit_cam_m) + T[:3, 3]
    sim = PointSim(arm, CFG, q, fruit_base, 0.04, PointSensorNoise(), np.random.default_rng(0))
    return sim.sense().observation


def test_a_fruit_behind_the_arm_own_link_is_not_seen(jaka, self_occluded_q):
    assert _seen(jaka, self_occluded_q, [0.0, 0.0, 0.30]) is None  # in the image, behind link2
    beside = _seen(jaka, self_occluded_q, [-0.05, -0.05, 0.30])
    assert beside is not None  # the same distance off to one side is in plain view
    f, u0, v0 = CFG.camera.f_px, CFG.camera.u0_px, CFG.camera.v0_px
    assert abs(beside.u_px - (u0 - f * 0.05 / 0.30)) < 1e-6 and abs(beside.v_px - (v0 - f * 0.05 / 0.30)) < 1e-6
