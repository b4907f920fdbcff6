"""The ``fast`` method: a time-optimal approach that never passes z*, keeps the camera inside its speed
limit, and whose joint commands, like every method's, keep inside the jerk limit on real picks."""

import numpy as np
import pytest

from fruitservo.config import FastParams, FruitservoConfig, from_dict
from fruitservo.control.approach import ApproachProfile, view_keeping_depth
from fruitservo.control.servo import Servo, Status
from fruitservo.loop import run_trial
from fruitservo.sim.scenarios import paper_nonsingular, point_scenario

FAST = from_dict({"control": {"method": "fast"}})
LIMITS = FastParams(speed_m_s=0.3, accel_m_s2=1.5, jerk_m_s3=15.0, final_stretch_m=0.02, final_speed_m_s=0.06)
DT = 0.04


@pytest.mark.parametrize("seed", range(30))
def test_the_profile_never_passes_its_target_whatever_the_depth_estimate_does(seed):
    """A 1-D camera driven by the profile, seeing its depth through noise and one jump (the radius
    depth giving way to the laser, up to 30 % off): it comes to rest at the target, never past it."""
    rng = np.random.default_rng(seed)
    z_star, z = 0.06, rng.uniform(0.15, 0.6)
    bias = rng.uniform(-0.3, 0.3) * z  # the radius depth's error until the laser takes over
    switch = rng.uniform(0.1, 0.3)  # the laser arrives at this true depth
    profile = ApproachProfile(LIMITS, settle_m=0.0005)
    for _ in range(400):
        laser = z < switch
        seen = z + (0.0 if laser else bias * (z / 0.6)) + rng.normal(0.0, 0.0002)  # a filtered laser depth
        v = profile.speed(seen - z_star, DT, final=True)
        assert abs(v) <= LIMITS.speed_m_s + 1e-9
        z -= v * DT
        if laser:
            assert z >= z_star - 0.001  # within the noise of the depth reading (0.2 mm sd): no overshoot
    assert abs(z - z_star) < 0.003 and abs(profile.v_m_s) < 0.01


def test_view_keeping_depth():
    assert view_keeping_depth(0.0, 0.0, 0.4, 320, 240, 60) == 0.0
    assert view_keeping_depth(130.0, 0.0, 0.4, 320, 240, 60) == pytest.approx(0.2)  # du doubles at half the depth
    assert view_keeping_depth(0.0, -90.0, 0.4, 320, 240, 60) == pytest.approx(0.2)


def test_fast_reaches_the_paper_pick_quicker_than_the_paper_and_inside_its_limits(jaka):
    records = {}
    for name, cfg in (("continuous", FruitservoConfig()), ("fast", FAST)):
        scenario = paper_nonsingular(jaka, cfg)
        servo = Servo(jaka, cfg)
        records[name] = (servo, run_trial(scenario.point_sim(jaka, cfg), servo))
    servo, record = records["fast"]
    assert servo.status is Status.REACHED
    assert np.linalg.norm(record.final_fruit_cam_m - [0.0, 0.0, 0.06]) < 0.0015
    end = lambda rec: next(t.t_s for t in rec.telemetry if t.status is not Status.RUNNING)  # noqa: E731
    assert end(record) < 0.8 * end(records["continuous"][1])
    depths = np.array([f[2] for f in record.fruit_cam_m])
    assert depths.min() >= 0.06 - 0.0005  # the camera never passes z*
    speeds = [np.linalg.norm(t.v_cam_cmd_m_s) for t in record.telemetry if np.all(np.isfinite(t.v_cam_cmd_m_s))]
    assert max(speeds) <= FAST.fast.speed_m_s * 1.05  # the joints' own limiting adds a little (5 %) at most


@pytest.mark.parametrize("method", ["fast", "continuous"])
def test_the_jerk_limit_holds_on_every_cycle_of_seeded_picks(jaka, method):
    cfg = from_dict({"control": {"method": method}})
    dt, lim = cfg.control.period_s, cfg.limits
    for seed in range(6):
        scenario = point_scenario("wide", jaka, cfg, 1000 + seed, randomize=True)
        record = run_trial(scenario.point_sim(jaka, cfg), Servo(jaka, cfg))
        qd = np.vstack([np.zeros(6), [t.qd_rad_s for t in record.telemetry], np.zeros((2, 6))])  # from and to rest
        accel = np.diff(qd, axis=0) / dt
        jerk = np.diff(accel, axis=0) / dt
        assert np.max(np.abs(accel)) <= lim.joint_accel_rad_s2 + 1e-6
        assert np.max(np.abs(jerk)) <= lim.joint_jerk_rad_s3 + 1e-6, (seed, np.max(np.abs(jerk)))
