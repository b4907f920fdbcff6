"""Closed-loop runs of paper-nonsingular on the point engine (the paper's scenario and figures)."""

import dataclasses

import numpy as np
import pytest

from conftest import commanded_vz_mm_s, run_paper
from fruitservo.config import FruitservoConfig
from fruitservo.control.servo import Servo, Status
from fruitservo.control.stages import Stage
from fruitservo.loop import run_trial
from fruitservo.metrics import summarize
from fruitservo.sim.point import PointSensorNoise
from fruitservo.sim.sensors import LaserNoise
from fruitservo.sim.scenarios import paper_nonsingular


@pytest.fixture(scope="module")
def runs(jaka):
    return {m: run_paper(jaka, m) for m in ("continuous", "discontinuous", "traditional")}


@pytest.mark.parametrize("method", ["continuous", "discontinuous", "traditional"])
def test_every_variant_ends_within_1_5_mm_of_the_goal(runs, method):
    record, cfg = runs[method]
    s = summarize(record, cfg)
    assert s.status == "reached" and s.success
    assert np.linalg.norm(record.final_fruit_cam_m - [0, 0, 0.060]) * 1000 <= 1.5


def test_motion_times_match_the_paper(runs):
    cont = summarize(*runs["continuous"])
    trad = summarize(*runs["traditional"])
    assert 2.3 <= cont.motion_time_s <= 2.9   # paper 2.56 s
    assert 4.2 <= trad.motion_time_s <= 5.0   # paper 4.52 s
    assert cont.alignment_time_s == pytest.approx(2.0, abs=0.15)  # paper 2.00 s


def test_continuous_vz_has_no_jump_after_its_ramp_up(runs):
    vz = commanded_vz_mm_s(runs["continuous"][0])
    vz = vz[np.isfinite(vz)]
    after_peak = vz[int(np.argmax(vz)):]
    assert np.max(np.abs(np.diff(after_peak))) <= 15.0


def switch_jump_mm_s(record):
    """The step in commanded v_z where the depth source changes: how far a cycle's change departs from
    the average of its neighbours' (the trend of the log law), around the entry to the approach stage."""
    vz = commanded_vz_mm_s(record)
    switch = next(i for i, t in enumerate(record.telemetry) if t.stage is Stage.APPROACH)
    d = np.diff(vz)
    return max(abs(d[k] - (d[k - 1] + d[k + 1]) / 2.0) for k in range(switch - 3, switch + 3))


@pytest.mark.parametrize("scale", [1.1, 0.9])
def test_with_a_fruit_10_percent_off_the_hard_switch_jumps_more(jaka, scale):
    radius = scale * FruitservoConfig().depth.fruit_radius_m
    cont, _ = run_paper(jaka, "continuous", fruit_radius_m=radius)
    disc, _ = run_paper(jaka, "discontinuous", fruit_radius_m=radius)
    exact, _ = run_paper(jaka, "discontinuous")
    assert switch_jump_mm_s(disc) > 2.0 > 0.5 > switch_jump_mm_s(cont)
    assert switch_jump_mm_s(exact) < 0.5  # with the radius right, the two depths agree and nothing jumps


def test_same_seed_same_telemetry(jaka):
    noise = PointSensorNoise(pixel_sigma_px=0.8, radius_sigma_px=0.8, laser=LaserNoise(sigma_m=0.001, dropout=0.1))
    a, _ = run_paper(jaka, "continuous", seed=11, noise=noise)
    b, _ = run_paper(jaka, "continuous", seed=11, noise=noise)
    c, _ = run_paper(jaka, "continuous", seed=12, noise=noise)
    as_rows = lambda r: [dataclasses.astuple(t) for t in r.telemetry]  # noqa: E731
    assert repr(as_rows(a)) == repr(as_rows(b))
    assert repr(as_rows(a)) != repr(as_rows(c))


def test_noisy_sensors_still_reach_the_fruit(jaka):
    noise = PointSensorNoise(pixel_sigma_px=1.0, radius_sigma_px=1.0, laser=LaserNoise(sigma_m=0.001, dropout=0.1))
    record, cfg = run_paper(jaka, "continuous", seed=3, noise=noise)
    s = summarize(record, cfg)
    assert s.status == "reached" and s.error_mm < 4.0


def _run_with_faults(jaka, blind_from_s=None, laser_dead=False):
    cfg = FruitservoConfig()
    sim = paper_nonsingular(jaka, cfg).point_sim(jaka, cfg)
    servo = Servo(jaka, cfg)
    commands = []
    for _ in range(300):
        frame = sim.sense()
        obs = None if blind_from_s is not None and frame.t_s >= blind_from_s else frame.observation
        laser = None if laser_dead else frame.laser_range_m
        qd, tel = servo.step(obs, laser, frame.q_rad, frame.t_s)
        commands.append(qd)
        sim.apply(qd)
        if servo.status is not Status.RUNNING and not np.any(qd):
            break
    return servo, tel, np.array(commands), cfg


def test_losing_the_fruit_brakes_inside_the_limit_and_says_why(jaka):
    servo, tel, commands, cfg = _run_with_faults(jaka, blind_from_s=1.0)
    assert servo.status is Status.TARGET_LOST and "no fruit seen" in tel.detail
    assert not np.any(commands[-1])
    assert np.max(np.abs(np.diff(commands, axis=0))) <= cfg.limits.joint_accel_rad_s2 * cfg.control.period_s + 1e-9


def test_a_dead_laser_is_a_sensor_fault_not_a_blind_approach(jaka):
    servo, tel, commands, cfg = _run_with_faults(jaka, laser_dead=True)
    assert servo.status is Status.SENSOR_FAULT and "laser" in tel.detail
    assert not np.any(commands[-1])


def test_timeout(jaka):
    """A pick that cannot arrive within ``limits.max_duration_s`` is blocked before moving when its path is rehearsed
    (the reach check), and times out when it is not."""
    cfg = dataclasses.replace(FruitservoConfig(), limits=dataclasses.replace(FruitservoConfig().limits, max_duration_s=1.0))
    record = run_trial(paper_nonsingular(jaka, cfg).point_sim(jaka, cfg), Servo(jaka, cfg))
    assert summarize(record, cfg).status == "blocked" and "would not get there" in record.telemetry[-1].detail
    assert not any(np.any(c) for c in record.commands)
    unchecked = dataclasses.replace(cfg, limits=dataclasses.replace(cfg.limits, reach_check=False))
    record = run_trial(paper_nonsingular(jaka, unchecked).point_sim(jaka, unchecked), Servo(jaka, unchecked))
    assert summarize(record, unchecked).status == "timeout"
