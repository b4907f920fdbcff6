"""What the servo learns on the way, and acts on: a fruit the arm's own links hide is followed to where it was last
seen (the arm model tells it what hides the fruit) and seen again past the link, rather than stopped for as a lost
view; a fruit whose measured size puts it out of reach is refused then, before the arm reaches the edge of its reach
(the arm brought to rest first for the search)."""

import numpy as np
import pytest

from fruitservo.config import FruitservoConfig, from_dict
from fruitservo.control.servo import Servo, Status
from fruitservo.loop import run_trial
from fruitservo.sim.scenarios import point_scenario

CFG = FruitservoConfig()
# wide picks whose straight path crosses the upper arm (link2) or the forearm (link3) between camera and fruit (a third,
# 1205035877, ran link2 through the fruit behind it and now goes to a viewing pose first)
HIDDEN_SEEDS = (2218153353, 180735306)


def _run(arm, cfg, seed):
    scenario = point_scenario("wide", arm, cfg, seed, randomize=True)
    servo = Servo(arm, cfg)
    return servo, run_trial(scenario.point_sim(arm, cfg), servo)


@pytest.mark.parametrize("seed", HIDDEN_SEEDS)
def test_a_fruit_hidden_by_the_arm_on_the_way_is_still_reached(jaka, seed):
    from fruitservo.metrics import link_in_fruit

    scenario = point_scenario("wide", jaka, CFG, seed, randomize=True)
    servo, record = _run(jaka, CFG, seed)
    hidden = [t for t in record.telemetry if t.detail.startswith("hidden by the arm")]
    assert hidden, "this pick no longer passes behind the arm: choose another seed"
    assert servo.status is Status.REACHED, record.telemetry[-1].detail
    assert np.linalg.norm(record.final_fruit_cam_m - [0.0, 0.0, CFG.control.z_star_m]) < 0.003
    assert all(np.all(np.isfinite(t.qd_rad_s)) for t in record.telemetry)
    assert link_in_fruit(jaka, CFG.hand_eye.T_ee_cam, record, scenario.fruit_radius_m) == ""  # past the link, not through

    off = from_dict({"limits": {"hidden_by_arm_s": 0.0}}, CFG)  # the same pick, the gap taken as a lost view
    servo, _ = _run(jaka, off, seed)
    assert servo.status in (Status.TARGET_LOST, Status.BLOCKED)


SMALL_HIDDEN_SEED = 412510313  # a wide pick of a 33 mm fruit, hidden by the arm before its size is measured


def test_a_small_fruit_hidden_before_its_size_is_known_is_followed_behind_the_arm(jaka):
    """Taken for one of the prior's size, a small fruit is placed too far along the line it was seen on; as the camera
    moves sideways behind the arm, the line to that place clears the link while the fruit's own is still behind it.
    Until its size is measured, the servo takes the fruit as hidden while any of its places for the plausible radii
    is: it follows it past the link and reaches it (it used to stop there, the fruit lost from view)."""
    scenario = point_scenario("wide", jaka, CFG, SMALL_HIDDEN_SEED, randomize=True)
    assert scenario.fruit_radius_m < 0.035 < CFG.depth.fruit_radius_m
    servo, record = _run(jaka, CFG, SMALL_HIDDEN_SEED)
    hidden = [k for k, t in enumerate(record.telemetry) if t.detail.startswith("hidden by the arm")]
    assert hidden and all(np.isnan(record.telemetry[k].radius_sigma_m) or record.telemetry[k].radius_m > 0.04
                          for k in hidden)  # followed on the prior's size: not measured yet
    assert servo.status is Status.REACHED, record.telemetry[-1].detail
    assert np.linalg.norm(record.final_fruit_cam_m - [0.0, 0.0, CFG.control.z_star_m]) < 0.003


# wide picks a plausible size of the fruit put in reach at the first sighting, its true size out of it (at the edge of
# the arm's reach: the servo used to go on there, the elbow straightening, and lose the fruit)
OUT_OF_REACH_SEEDS = (2512055177, 4233257848)


@pytest.mark.parametrize("seed", OUT_OF_REACH_SEEDS)
def test_a_fruit_measured_out_of_reach_is_refused_once_its_size_is_known(jaka, seed):
    from fruitservo.robot.reach import goal_pose

    scenario = point_scenario("wide", jaka, CFG, seed, randomize=True)
    lim = CFG.limits
    truth = goal_pose(jaka, CFG.hand_eye.T_ee_cam, scenario.q0_rad, scenario.fruit_world_m, CFG.control.z_star_m,
                      0.0, CFG.reach_drift_rad, 0.0, CFG.singularity.length_scale)
    assert not truth.reachable  # the true fruit's goal is out of reach, even without margins

    servo, record = _run(jaka, CFG, seed)
    assert servo.status is Status.UNREACHABLE, record.telemetry[-1].detail
    assert "measured at" in record.telemetry[-1].detail
    moving = [t for t in record.telemetry if np.any(t.qd_rad_s)]
    assert moving  # decided on the way, not before
    # and at rest: the search from every start takes many control periods, too long for a cycle of a moving arm
    decided = next(k for k, t in enumerate(record.telemetry) if t.status is Status.UNREACHABLE)
    assert not np.any(record.telemetry[decided - 1].qd_rad_s)
    assert any(t.detail.endswith("braking to search for it at rest") for t in record.telemetry[:decided])
    assert min(t.sigma_min for t in record.telemetry if np.isfinite(t.sigma_min)) >= lim.reach_min_sigma
    assert not np.any(record.telemetry[-1].qd_rad_s)


def test_behind_the_arm_fast_approaches_no_faster_than_the_log_law(jaka):
    """fast's time-optimal profile, carried on behind the arm's links on a dead-reckoned depth, took the camera in at
    full speed while the arm could not follow the fruit sideways, and lost it; there the approach is eq. 8's."""
    cfg = from_dict({"control": {"method": "fast"}}, CFG)
    servo, record = _run(jaka, cfg, 2190281949)
    hidden = [t for t in record.telemetry if t.detail.startswith("hidden by the arm")]
    assert hidden, "this pick no longer passes behind the arm: choose another seed"
    assert servo.status is Status.REACHED, record.telemetry[-1].detail
    for t in hidden:  # eq. 8 on the depths of the cycle: the radius (here dead-reckoned) depth's, the laser's
        log_law = max(v for v in (t.v_z_radius_m_s, t.v_z_laser_m_s, 0.0) if np.isfinite(v))
        assert t.v_cam_m_s[2] <= log_law + 1e-9
