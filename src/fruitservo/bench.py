"""Speed figures (``fruitservo bench``): printed, never asserted by the tests."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from fruitservo.config import FruitservoConfig
from fruitservo.control.servo import Servo
from fruitservo.loop import run_trial
from fruitservo.robot.arm import load_arm
from fruitservo.sim.scenarios import paper_nonsingular


def bench_servo_step(repeats: int = 20) -> dict[str, float]:
    """Time every ``Servo.step`` of ``repeats`` closed-loop runs of paper-nonsingular, in microseconds."""
    arm, cfg = load_arm("jaka_zu3"), FruitservoConfig()
    samples: list[float] = []
    trials_t0 = time.perf_counter()
    for _ in range(repeats):
        sim = paper_nonsingular(arm, cfg).point_sim(arm, cfg)
        servo = Servo(arm, cfg)
        while True:
            frame = sim.sense()
            t0 = time.perf_counter_ns()
            qd, _ = servo.step(frame.observation, frame.laser_range_m, frame.q_rad, frame.t_s)
            samples.append((time.perf_counter_ns() - t0) / 1000.0)
            sim.apply(qd)
            if servo.status.value != "running" and sim.at_rest:
                break
    wall = time.perf_counter() - trials_t0
    us = np.array(samples)
    return {
        "steps": float(us.size), "median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
        "share_of_period_pct": float(np.median(us) / (cfg.control.period_s * 1e6) * 100.0),
        "point_trials_per_s": repeats / wall,
    }


def bench_point_trial(repeats: int = 20) -> float:
    """Whole point-engine trials per second (servo, engine and recording)."""
    arm, cfg = load_arm("jaka_zu3"), FruitservoConfig()
    t0 = time.perf_counter()
    for _ in range(repeats):
        run_trial(paper_nonsingular(arm, cfg).point_sim(arm, cfg), Servo(arm, cfg))
    return repeats / (time.perf_counter() - t0)


def bench_sim(repeats: int = 2) -> dict[str, float]:
    """MuJoCo engine: ms per rendered frame, ms per control cycle (render, perception, servo, physics), real-time factor."""
    from fruitservo.perception.factory import make_perception
    from fruitservo.sim.scenarios import sim_scenario

    arm, cfg = load_arm("jaka_zu3"), FruitservoConfig()
    scenario = sim_scenario("paper-nonsingular", arm, cfg)
    render_ms, cycle_ms, sim_s, wall_s = [], [], 0.0, 0.0
    for _ in range(repeats):
        with scenario.make_sim(arm, cfg) as sim:
            for _ in range(20):
                t0 = time.perf_counter()
                sim.render()
                render_ms.append((time.perf_counter() - t0) * 1e3)
            servo, perception = Servo(arm, cfg), make_perception(cfg.perception, cfg.camera)
            t_run = time.perf_counter()
            while True:
                t0 = time.perf_counter()
                frame = sim.sense()
                observation = perception.observe(frame.image, frame.image_t_s)
                qd, _ = servo.step(observation, frame.laser_range_m, frame.q_rad, frame.t_s)
                sim.apply(qd)
                cycle_ms.append((time.perf_counter() - t0) * 1e3)
                if servo.status.value != "running" and sim.at_rest:
                    break
            wall_s += time.perf_counter() - t_run
            sim_s += sim.t_s
    return {"render_ms": float(np.median(render_ms)), "cycle_ms": float(np.median(cycle_ms)),
            "cycle_p99_ms": float(np.percentile(cycle_ms, 99)), "real_time_factor": sim_s / wall_s}


def bench_perception(repeats: int = 30) -> dict[str, dict[str, float]]:
    """Per-stage perception time on a rendered 640 x 480 frame of paper-nonsingular, ms (median)."""
    from fruitservo.perception.factory import builtin_model_path, make_detector
    from fruitservo.perception.segment import FitParams, PinholeIntrinsics, fit_mask, segment_box
    from fruitservo.sim.scenarios import sim_scenario

    arm, cfg = load_arm("jaka_zu3"), FruitservoConfig()
    with sim_scenario("paper-nonsingular", arm, cfg).make_sim(arm, cfg) as sim:
        frame = sim.render()
    cam = PinholeIntrinsics(cfg.camera.f_px, cfg.camera.u0_px, cfg.camera.v0_px)
    params, results = FitParams(), {}
    detectors = {"color": cfg.perception}
    if builtin_model_path().exists():
        detectors["yolo"] = dataclasses.replace(cfg.perception, detector="yolo", color_fallback=False)
    for name, perception_params in detectors.items():
        detector = make_detector(perception_params)
        times = {"detector": [], "segmentation": [], "fit": []}
        for _ in range(repeats):
            t0 = time.perf_counter()
            boxes = detector.detect(frame)
            t1 = time.perf_counter()
            segmented = segment_box(frame, boxes[0], params) if boxes else None
            t2 = time.perf_counter()
            if segmented is not None:
                fit_mask(*segmented, frame.shape[:2], params, cam)
            t3 = time.perf_counter()
            for key, dt in zip(times, (t1 - t0, t2 - t1, t3 - t2)):
                times[key].append(dt * 1e3)
        results[name] = {k: float(np.median(v)) for k, v in times.items()}
        results[name]["total"] = sum(results[name].values())
    return results


def bench_campaign(trials: int = 200) -> dict[str, float]:
    """Campaign throughput, trials per second: point engine on 1 and 2 workers, MuJoCo engine on 2."""
    import tempfile
    from pathlib import Path

    from fruitservo.experiments.campaign import CampaignSpec, run_campaign

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for engine, workers, n in (("point", 1, trials), ("point", 2, trials), ("mujoco", 2, max(4, trials // 50))):
            t0 = time.perf_counter()
            run_campaign(CampaignSpec("paper-nonsingular", "continuous", n, engine=engine), Path(tmp) / f"{engine}{workers}",
                         workers, progress=False)
            out[f"{engine}_{workers}"] = n / (time.perf_counter() - t0)
    return out


def main(repeats: int = 20, campaign: bool = True) -> None:
    """Print every benchmark (``repeats`` runs of each)."""
    step = bench_servo_step(repeats)
    print(f"Servo.step: median {step['median_us']:.1f} us, p99 {step['p99_us']:.1f} us over {int(step['steps'])} steps "
          f"({step['share_of_period_pct']:.3f} % of the 40 ms period)")
    print(f"point engine: {bench_point_trial(repeats):.1f} paper-nonsingular trials/s on one process")
    sim = bench_sim(max(1, repeats // 10))
    print(f"MuJoCo engine: {sim['render_ms']:.1f} ms per rendered 640 x 480 frame, {sim['cycle_ms']:.1f} ms per control "
          f"cycle (p99 {sim['cycle_p99_ms']:.1f} ms) with rendering and perception, "
          f"{sim['real_time_factor']:.1f} x faster than real time")
    for name, t in bench_perception().items():
        print(f"perception ({name}) on a 640 x 480 frame: detector {t['detector']:.2f} ms, segmentation "
              f"{t['segmentation']:.2f} ms, fit {t['fit']:.2f} ms, total {t['total']:.2f} ms")
    if campaign:
        c = bench_campaign(max(20, repeats * 10))
        print(f"campaigns: point engine {c['point_1']:.1f} trials/s on 1 worker, {c['point_2']:.1f} on 2 "
              f"(x{c['point_2'] / c['point_1']:.2f}); MuJoCo engine {c['mujoco_2']:.2f} trials/s on 2 workers")
