"""The default servo on apples of any size: the radius estimated online, the lateral error finished."""

import numpy as np
import pytest

from conftest import run_paper
from fruitservo.metrics import summarize
from fruitservo.sim.point import PointSensorNoise
from fruitservo.sim.sensors import LaserNoise

NOISE = PointSensorNoise(pixel_sigma_px=0.5, radius_sigma_px=0.5, laser=LaserNoise(sigma_m=0.0008, dropout=0.02))


@pytest.mark.parametrize("radius_mm", [35, 47, 55])
def test_fruit_of_any_size_is_reached_within_1_mm_in_depth(jaka, radius_mm):
    record, cfg = run_paper(jaka, paper=False, fruit_radius_m=radius_mm / 1000)  # ideal sensors
    s = summarize(record, cfg)
    assert s.status == "reached" and abs(s.error_z_mm) <= 0.5 and np.hypot(s.error_x_mm, s.error_y_mm) <= 0.3
    assert record.telemetry[-1].radius_m * 1000 == pytest.approx(radius_mm, abs=0.2)
    noisy = [summarize(*run_paper(jaka, paper=False, fruit_radius_m=radius_mm / 1000, seed=seed, noise=NOISE))
             for seed in range(10)]  # pixel and radius noise 0.5 px, laser 0.8 mm, 2 % dropouts
    assert all(n.status == "reached" for n in noisy)
    assert sum(abs(n.error_z_mm) <= 1.0 for n in noisy) >= 9
    assert np.median([abs(n.radius_est_mm - radius_mm) for n in noisy]) <= 0.5


def test_with_the_papers_fixed_radius_the_same_fruit_misses_by_the_radius_difference(jaka):
    record, cfg = run_paper(jaka, fruit_radius_m=0.035, seed=35, noise=NOISE)
    # the beam meets the surface 20 mm beside the centre: the centre is sqrt(R^2 - 20^2) mm behind it
    offset_mm = cfg.depth.laser_offset_m[0] * 1000
    expected = -(np.sqrt(47.0**2 - offset_mm**2) - np.sqrt(35.0**2 - offset_mm**2))
    assert summarize(record, cfg).error_z_mm == pytest.approx(expected, abs=1.5)


@pytest.mark.parametrize("prior_mm", [30.0, 54.0])
def test_the_radius_estimate_converges_from_a_wrong_prior(jaka, prior_mm):
    record, _ = run_paper(jaka, paper=False, overrides={"depth": {"fruit_radius_m": prior_mm / 1000}},
                          fruit_radius_m=0.042, seed=4, noise=NOISE)
    radii = np.array([t.radius_m for t in record.telemetry]) * 1000
    sigmas = np.array([t.radius_sigma_m for t in record.telemetry]) * 1000
    assert radii[0] == pytest.approx(prior_mm) and sigmas[0] == pytest.approx(6.0)
    assert radii[-1] == pytest.approx(42.0, abs=0.5) and sigmas[-1] < 0.3


def test_the_defaults_keep_the_papers_motion_time(jaka):
    record, cfg = run_paper(jaka, paper=False)
    s = summarize(record, cfg)
    assert s.status == "reached" and s.error_mm < 0.5
    assert s.motion_time_s == pytest.approx(2.56, rel=0.10)  # the paper's 2.56 s


STOPPED_AT_SPEED_SEED = 3868530649  # a wide pick (33 mm fruit) whose depth and lateral error met the stop rule with
# the camera still moving at 37 mm/s, backing off a 2.5 mm overshoot of z*


def test_the_approach_ends_only_with_the_camera_nearly_at_rest(jaka):
    """The arm brakes after the stop, one period late and inside its limits, and carries the camera on: a camera
    stopped at speed ends off the goal however well the depth and the lateral error met the stop rule. This pick,
    stopped at 37 mm/s, ended 4.0 mm off the goal (Z 3.5 mm); it now ends within 1.5 mm, from under
    ``control.stop_speed_m_s``."""
    from fruitservo.config import FruitservoConfig
    from fruitservo.control.servo import Servo, Status
    from fruitservo.loop import run_trial
    from fruitservo.sim.scenarios import point_scenario

    cfg = FruitservoConfig()
    scenario = point_scenario("wide", jaka, cfg, STOPPED_AT_SPEED_SEED, randomize=True)
    servo = Servo(jaka, cfg)
    record = run_trial(scenario.point_sim(jaka, cfg), servo)
    assert servo.status is Status.REACHED, record.telemetry[-1].detail
    assert np.linalg.norm(record.final_fruit_cam_m - [0.0, 0.0, cfg.control.z_star_m]) < 0.0015
    stop = next(k for k, t in enumerate(record.telemetry) if t.status is Status.REACHED)
    carried_on = np.linalg.norm(record.final_T_world_cam[:3, 3] - record.T_world_cam[stop][:3, 3])
    assert carried_on < 0.001  # the camera's travel from the stop to rest
