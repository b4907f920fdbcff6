"""The ``fast`` method: a time-optimal approach that never passes z*, keeps the camera inside its speed
limit, and whose joint commands, like every method's, keep inside the jerk limit on real picks."""

import numpy as np
import pytest

from fruitservo.config import FastParams, FruitservoConfig, from_dict
from fruitservo.control.approach import ApproachProfile, stopping_distance, view_keeping_depth
from fruitservo.control.servo import Servo, Status
from fruitservo.control.stages import Stage
from fruitservo.loop import run_trial
from fruitservo.metrics import camera_speeds, summarize
from fruitservo.sim.point import PointSensorNoise, PointSim
from fruitservo.sim.scenarios import paper_nonsingular, point_scenario
from fruitservo.sim.sensors import LaserNoise

FAST = from_dict({"control": {"method": "fast"}})
LIMITS = FastParams(speed_m_s=0.3, accel_m_s2=1.5, jerk_m_s3=15.0, final_stretch_m=0.02, final_speed_m_s=0.06)
DT = 0.04


@pytest.mark.parametrize("speed_share, accel_share", [(2.5, 1.25), (0.5, 1.6), (4.0, 0.5)])
def test_the_joints_cut_the_profiles_speed_and_acceleration_each_by_its_own_share(speed_share, accel_share):
    """In a pose where 1 m/s of approach takes ``speed_share`` of a joint's speed limit and 1 m/s^2 ``accel_share`` of
    its acceleration limit, the profile reaches (to the cycle's jerk step) and never passes min(limit, 1 / share),
    speed and acceleration each by its own share."""
    profile = ApproachProfile(LIMITS, settle_m=0.0005)
    speed_cap, accel_cap = min(LIMITS.speed_m_s, 1 / speed_share), min(LIMITS.accel_m_s2, 1 / accel_share)
    z, speeds, accels = 0.5, [], []
    for _ in range(100):
        v = profile.speed(z - 0.06, DT, final=True, joint_share=(speed_share, accel_share))
        speeds.append(v)
        accels.append(profile.a_m_s2)
        z -= v * DT
    assert max(speeds) <= speed_cap + 1e-9 and max(accels) <= accel_cap + 1e-9
    assert max(speeds) > 0.95 * speed_cap and max(accels) > 0.95 * accel_cap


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


@pytest.mark.parametrize("seed", range(200))
def test_the_profile_never_backs_away_from_the_fruit_to_reach_the_final_stretch(seed):
    """A camera coming to the final stretch slower than its speed (after a wait, or with the depth estimate
    jumping) from anywhere just short of it: the profile never turns the camera back, it goes on into the
    stretch, and it covers it in about the time the final speed allows."""
    rng = np.random.default_rng(seed)
    profile = ApproachProfile(LIMITS, settle_m=0.0005)
    remaining = LIMITS.final_stretch_m + rng.uniform(0.0, 0.01)
    profile.v_m_s = rng.uniform(0.0, LIMITS.final_speed_m_s)
    t = 0.0
    while remaining > 0.001 and t < 2.0:
        v = profile.speed(remaining, DT, final=True)
        assert v >= -1e-9, f"backs away at {remaining * 1000:.1f} mm from z*: {v:.3f} m/s"
        remaining -= v * DT
        t += DT
    assert t < 1.5 * (LIMITS.final_stretch_m + 0.01) / LIMITS.final_speed_m_s + 0.4


@pytest.mark.parametrize("seed", range(300))
def test_a_camera_come_fast_to_the_final_stretch_slows_to_its_speed_not_to_a_standstill(seed):
    """A camera running at the profile's own speed towards the final stretch, whose depth reading jumps up to 6 mm nearer
    just short of it or inside it (the laser's depth replacing the radius's, a fresh reading): it comes in faster than
    the stretch's speed and still decelerating. The profile slows it to about that speed and goes on: never backing
    away, never down to a standstill before the goal (at d1c1453 it did both, in 169 of these 300 starts, down to
    -15 mm/s), and it covers what is left in about the time the final speed allows."""
    rng = np.random.default_rng(seed)
    profile = ApproachProfile(LIMITS, settle_m=0.0005)
    remaining, jump_at = rng.uniform(0.06, 0.3), LIMITS.final_stretch_m + rng.uniform(0.0, 0.015)
    while remaining >= jump_at:  # the approach, up to the jump
        remaining -= profile.speed(remaining, DT, final=True) * DT
    remaining -= rng.uniform(0.0, 0.006)
    t = 0.0
    while remaining > 0.001 and t < 2.0:
        v = profile.speed(remaining, DT, final=True)
        assert v >= 0.8 * LIMITS.final_speed_m_s or remaining < 0.005, \
            f"{v * 1000:.0f} mm/s at {remaining * 1000:.1f} mm from z*"
        remaining -= v * DT
        t += DT
    assert t < (LIMITS.final_stretch_m + 0.015) / LIMITS.final_speed_m_s + 0.3


def test_stopping_distance_is_the_distance_the_profile_takes_to_rest():
    """The closed form against Ruckig's own braking, on both sides of the speed at which the acceleration limit binds
    (v = a^2 / j = 0.15 m/s here)."""
    for v in (0.02, 0.06, 0.15, 0.3):
        profile = ApproachProfile(LIMITS, settle_m=0.0005)
        profile.v_m_s, travelled = v, 0.0
        while profile.v_m_s > 1e-9:
            before = profile.v_m_s
            travelled += 0.5 * (before + profile.brake(0.001)) * 0.001
        assert travelled == pytest.approx(stopping_distance(v, LIMITS.accel_m_s2, LIMITS.jerk_m_s3), rel=0.01, abs=1e-5)


def test_view_keeping_depth():
    assert view_keeping_depth(0.0, 0.0, 0.4, 320, 240, 60) == 0.0
    assert view_keeping_depth(130.0, 0.0, 0.4, 320, 240, 60) == pytest.approx(0.2)  # du doubles at half the depth
    assert view_keeping_depth(0.0, -90.0, 0.4, 320, 240, 60) == pytest.approx(0.2)
    # the whole outline: offset and radius both double at half the depth
    assert view_keeping_depth(0.0, 0.0, 0.4, 320, 240, 10, r_px=115.0) == pytest.approx(0.2)
    assert view_keeping_depth(100.0, 0.0, 0.4, 320, 240, 10, r_px=55.0) == pytest.approx(0.2)
    assert view_keeping_depth(100.0, 0.0, 0.4, 320, 240, 10, r_px=float("nan")) == 0.0  # nothing seen: no wait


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
    assert camera_speeds(record).max() <= FAST.fast.speed_m_s * 1.01  # the camera's true speed


def test_the_camera_keeps_inside_its_speed_limit_on_seeded_picks_joint_moves_included(jaka):
    """The camera's true speed, cycle to cycle, over wide picks, some of them after a joint move to a viewing
    pose: inside fast.speed_m_s (0.5 % allowed for the rounding of a jerk-limited command's last interval)."""
    moved, peaks = 0, []
    for seed in range(2000, 2064):  # 6 of them start with a joint move (2 in the first 24)
        scenario = point_scenario("wide", jaka, FAST, seed, randomize=True)
        record = run_trial(scenario.point_sim(jaka, FAST), Servo(jaka, FAST))
        moved += any(t.stage is Stage.REPOSITION for t in record.telemetry)
        peaks.append(camera_speeds(record).max(initial=0.0))
    assert moved >= 3  # the joint moves are covered
    assert max(peaks) <= FAST.fast.speed_m_s * 1.005, max(peaks)


def test_the_profile_holds_still_inside_its_settling_band():
    """Once settled, depth noise within twice the band does not set the camera hunting; past it, it drives."""
    rng = np.random.default_rng(3)
    profile = ApproachProfile(LIMITS, settle_m=0.0005)
    z = 0.065
    for _ in range(100):  # come to rest at z*
        z -= profile.speed(z - 0.06, DT, final=True, settle_m=0.001) * DT
    assert profile.settled and abs(z - 0.06) <= 0.001
    for _ in range(50):  # readings anywhere within twice the band of z*
        assert profile.speed(rng.uniform(-0.0019, 0.0019), DT, final=True, settle_m=0.001) == 0.0
    assert profile.speed(0.0025, DT, final=True, settle_m=0.001) > 0.0 and not profile.settled


def test_the_stop_band_at_the_sensors_noise_ends_the_hunt_for_a_tighter_one(jaka):
    """A laser of 1.5 mm noise against a 0.5 mm tolerance, over 24 noise seeds: with the band widened to the
    filtered depth's own standard deviation (control.stop_sigmas = 1) the picks end sooner in all than with the
    0.5 mm alone (the paper's rule, stop_sigmas = 0) by a second or more, more of them sooner than later, one at
    least 0.3 s or more sooner (a hunt cut short), and every one within 3 mm of z*, the error a pick counts as a
    success under (the stall rule can end a pick after a run of readings 1.5 sigma off: 2.5 mm, seed 10). Pick by
    pick either rule can end first: where the paper's band is met, it is met by a lucky pair of readings."""
    noisy = PointSensorNoise(laser=LaserNoise(sigma_m=0.0015))
    ends = {1.0: [], 0.0: []}
    for seed in range(24):
        for sigmas in ends:
            cfg = from_dict({"control": {"stop_sigmas": sigmas}}, FAST)
            scenario = paper_nonsingular(jaka, cfg)
            servo = Servo(jaka, cfg)
            sim = PointSim(jaka, cfg, scenario.q0_rad, scenario.fruit_world_m, scenario.fruit_radius_m, noisy,
                           np.random.default_rng(seed))
            record = run_trial(sim, servo)
            assert servo.status is Status.REACHED
            assert abs(record.final_fruit_cam_m[2] - cfg.control.z_star_m) < 0.003
            ends[sigmas].append(next(t.t_s for t in record.telemetry if t.status is not Status.RUNNING))
    sooner = np.array(ends[0.0]) - np.array(ends[1.0])
    assert sooner.sum() >= 1.0 and (sooner > 0).sum() > (sooner < 0).sum()
    assert sooner.max() >= 0.3  # at least one hunt cut short


OVERRUN_SEED = 3634486938  # a wide pick of a 43.5 mm fruit whose arm, its lateral motion growing, cannot follow the
# approach's deceleration: at 0895226 the camera ran on past z* to 15.8 mm inside the fruit, lost it, and stopped.
# The approach now slows where its path bends (fast.bend_accel_share) and this pick stops at a joint limit first;
# without that limit it is the case the stop below guards against, whatever else brings a camera in too fast.
UNBENT = from_dict({"fast": {"bend_accel_share": 0.0}}, FAST)


def test_a_camera_that_cannot_stop_short_of_the_fruit_stops_before_it_reaches_it(jaka):
    """Where the arm cannot brake the camera as fast as the approach slows (the speed of its joints, not the camera's,
    sets how long braking takes), the servo stops as soon as braking after the next command would bring the camera to
    rest nearer the fruit than its radius and ``limits.fruit_clearance_m``: it says so, and the camera stays outside
    the fruit."""
    scenario = point_scenario("wide", jaka, UNBENT, OVERRUN_SEED, randomize=True)
    servo = Servo(jaka, UNBENT)
    record = run_trial(scenario.point_sim(jaka, UNBENT), servo)
    assert servo.status is Status.LIMIT
    assert "cannot stop short of the fruit" in record.telemetry[-1].detail
    nearest = min(float(np.linalg.norm(c)) for c in record.fruit_cam_m)
    assert nearest > scenario.fruit_radius_m + 0.002


def test_a_trials_nearest_approach_is_the_cameras_least_distance_to_the_fruit(jaka):
    """The summary's nearest approach, taken in the camera's frame, is the least distance from the camera's place in
    the world to the fruit's: on the pick above, where the camera comes within a few mm of the fruit's surface."""
    scenario = point_scenario("wide", jaka, UNBENT, OVERRUN_SEED, randomize=True)
    record = run_trial(scenario.point_sim(jaka, UNBENT), Servo(jaka, UNBENT))
    places = [*record.T_world_cam, record.final_T_world_cam]
    nearest_m = min(float(np.linalg.norm(scenario.fruit_world_m - T[:3, 3])) for T in places)
    assert summarize(record, UNBENT).nearest_mm == pytest.approx(nearest_m * 1000.0, abs=1e-6)
    assert scenario.fruit_radius_m * 1000.0 < nearest_m * 1000.0 < FAST.control.z_star_m * 1000.0


OUTLINE_SEED = 3576138530  # a wide pick of a 52 mm fruit, far off-centre, 62 cycles with the laser's spot off it (the
# first seed chosen, 1915126788, a pick whose fruit overfilled the image before the laser's spot reached it and was lost,
# now goes to a viewing pose first: its forearm had passed through the fruit)


def test_fast_keeps_the_whole_fruit_in_view_until_the_laser_can_reach_it(jaka):
    """Until the laser's spot can be on the fruit (e > delta_n), the approach goes no nearer than where the whole
    fruit, offset and outline, still fits the image: there it waits for the lateral alignment, then goes on."""
    scenario = point_scenario("wide", jaka, FAST, OUTLINE_SEED, randomize=True)
    servo = Servo(jaka, FAST)
    record = run_trial(scenario.point_sim(jaka, FAST), servo)
    assert servo.status is Status.REACHED, record.telemetry[-1].detail
    assert np.linalg.norm(record.final_fruit_cam_m - [0.0, 0.0, FAST.control.z_star_m]) < 0.003
    half_w, half_h = FAST.camera.width_px / 2, FAST.camera.height_px / 2
    off_laser = [t for t in record.telemetry if np.isfinite(t.r_px) and np.hypot(t.du_px, t.dv_px) > FAST.control.delta_n_px]
    assert off_laser
    assert all(abs(t.du_px) + t.r_px <= half_w and abs(t.dv_px) + t.r_px <= half_h for t in off_laser)


def test_the_lateral_error_closes_by_the_time_the_approach_comes_to_where_it_would_wait_for_it(jaka):
    """While the laser cannot be on the fruit the approach heads for the outline depth, not z*, and the converging
    finish closes the lateral error by the time the camera gets there: on the wide picks of seeds 0-19 that start
    150 px or more off-centre (eleven), the camera spends less than 1.2 s in all within 10 mm of that depth with
    e > delta_n, waiting (0.52 s, two picks waiting). Closing it towards z* instead, as the other methods do, left
    3.44 s of such waiting on the same picks (six of them waited, one for 1.96 s)."""
    cam, ctl = FAST.camera, FAST.control
    far, waiting = 0, 0
    for seed in range(20):
        scenario = point_scenario("wide", jaka, FAST, seed, randomize=True)
        record = run_trial(scenario.point_sim(jaka, FAST), Servo(jaka, FAST))
        seen = [t for t in record.telemetry if np.isfinite(t.e_px) and np.isfinite(t.r_px)]
        if not seen or seen[0].e_px < 150.0:
            continue
        far += 1
        waiting += sum(t.e_px > ctl.delta_n_px and t.z_m <= 0.01 + view_keeping_depth(  # the outline 10 px inside
            t.du_px, t.dv_px, t.z_m, cam.width_px / 2, cam.height_px / 2, 10.0, t.r_px) for t in seen)
    assert far >= 10
    assert waiting * ctl.period_s < 1.2


SINGULAR_PATH_SEEDS = (465537921, 180735306, 2629773747)  # wide picks (trials 106, 158 and 140 of seed 0) whose
# straight approach runs towards a near-singular goal: at full speed joint 4 needed up to 155 rad/s^2 to follow the path
# (the limit is 6), the lateral motion went the wrong way, the fruit left the image and the pick was lost (trial 747 was
# the third until the lateral finish closed towards the outline depth; it is now reached without the limit as well)


@pytest.mark.parametrize("seed", SINGULAR_PATH_SEEDS)
def test_the_approach_slows_where_its_path_bends_towards_a_singular_pose(jaka, seed):
    """Where the joint speeds an approach takes change steeply along its path (a near-singular pose ahead), the profile
    slows so that the joints can follow (``fast.bend_accel_share``) and the pick is reached; with no such limit the
    camera comes into the near-singular poses fast and the pick is lost. (The recheck once the fruit is measured,
    ``limits.recheck_when_measured``, rescues some of those picks another way: off here, to see the limit alone.)"""
    ends = {}
    for share in (FAST.fast.bend_accel_share, 0.0):
        cfg = from_dict({"fast": {"bend_accel_share": share}, "limits": {"recheck_when_measured": False}}, FAST)
        scenario = point_scenario("wide", jaka, cfg, seed, randomize=True)
        servo = Servo(jaka, cfg)
        record = run_trial(scenario.point_sim(jaka, cfg), servo)
        near_singular = [abs(t.v_cam_cmd_m_s[2]) for t in record.telemetry if t.sigma_min < 0.25]
        ends[share] = servo.status, max(near_singular, default=0.0), record.final_fruit_cam_m
    (status, slowed, final), (unlimited_status, unlimited, _) = ends[FAST.fast.bend_accel_share], ends[0.0]
    assert status is Status.REACHED and np.linalg.norm(final - [0.0, 0.0, FAST.control.z_star_m]) < 0.003
    assert unlimited_status is not Status.REACHED
    assert slowed < unlimited  # the approach's speed where sigma < 0.25
