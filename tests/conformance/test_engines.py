"""One suite that every simulated engine passes: what the closed loop relies on."""

import numpy as np
import pytest

from fruitservo.config import FruitservoConfig
from fruitservo.geometry import T_from_xyz_rpy
from fruitservo.sim.scenarios import point_scenario, sim_scenario

CFG = FruitservoConfig()


@pytest.fixture(params=["point", "mujoco"])
def engine(request, jaka):
    if request.param == "point":
        yield point_scenario("paper-nonsingular", jaka, CFG).point_sim(jaka, CFG)
    else:
        with sim_scenario("paper-nonsingular", jaka, CFG).make_sim(jaka, CFG) as sim:
            yield sim


def test_sensors_of_one_instant(engine):
    frame = engine.sense()
    assert frame.t_s == 0.0 and frame.q_rad.shape == (6,)
    assert (frame.observation is None) != (frame.image is None)  # one of the two, never both
    if frame.image is not None:
        assert frame.image.shape == (CFG.camera.height_px, CFG.camera.width_px, 3) and frame.image.dtype == np.uint8
    assert frame.fruit_cam_m == pytest.approx([0.050, -0.037, 0.340], abs=1e-6)
    assert frame.laser_range_m is None or 0.0 < frame.laser_range_m <= 2.0


def test_commands_act_one_period_late_and_time_advances_by_the_period(engine, jaka):
    q0 = engine.sense().q_rad
    qd = np.array([0.1, -0.05, 0.08, 0.0, 0.02, -0.1])
    engine.apply(qd)
    first = engine.sense()
    assert first.t_s == pytest.approx(CFG.control.period_s)
    assert first.q_rad == pytest.approx(q0)           # the command has not acted yet
    assert not engine.at_rest
    engine.apply(np.zeros(6))
    second = engine.sense()
    assert second.q_rad == pytest.approx(q0 + qd * CFG.control.period_s, abs=1e-9)
    engine.apply(np.zeros(6))
    assert engine.at_rest


def test_camera_pose_is_the_controllers(engine, jaka):
    q = engine.sense().q_rad
    T = jaka.T_base_ee(q) @ T_from_xyz_rpy(CFG.hand_eye.xyz_m, CFG.hand_eye.rpy_rad)
    assert np.max(np.abs(engine.T_world_cam() - T)) < 1e-9
