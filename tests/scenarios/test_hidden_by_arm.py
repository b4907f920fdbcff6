"""A fruit the arm's own links hide on the way: the servo goes on towards where it was last seen (the arm model
tells it what hides the fruit) and sees it again past the link, rather than stopping as for a lost view."""

import numpy as np
import pytest

from fruitservo.config import FruitservoConfig, from_dict
from fruitservo.control.servo import Servo, Status
from fruitservo.loop import run_trial
from fruitservo.sim.scenarios import point_scenario

CFG = FruitservoConfig()
# wide picks whose straight path crosses the upper arm (link2) or the forearm (link3) between camera and fruit
HIDDEN_SEEDS = (2218153353, 1205035877, 2628861556)


def _run(arm, cfg, seed):
    scenario = point_scenario("wide", arm, cfg, seed, randomize=True)
    servo = Servo(arm, cfg)
    return servo, run_trial(scenario.point_sim(arm, cfg), servo)


@pytest.mark.parametrize("seed", HIDDEN_SEEDS)
def test_a_fruit_hidden_by_the_arm_on_the_way_is_still_reached(jaka, seed):
    servo, record = _run(jaka, CFG, seed)
    hidden = [t for t in record.telemetry if t.detail.startswith("hidden by the arm")]
    assert hidden, "this pick no longer passes behind the arm: choose another seed"
    assert servo.status is Status.REACHED, record.telemetry[-1].detail
    assert np.linalg.norm(record.final_fruit_cam_m - [0.0, 0.0, CFG.control.z_star_m]) < 0.003
    assert all(np.all(np.isfinite(t.qd_rad_s)) for t in record.telemetry)

    off = from_dict({"limits": {"hidden_by_arm_s": 0.0}}, CFG)  # the same pick, the gap taken as a lost view
    servo, _ = _run(jaka, off, seed)
    assert servo.status in (Status.TARGET_LOST, Status.BLOCKED)
