"""Speed figures (``fruitservo bench``): printed, never asserted by the tests."""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from fruitservo.config import FruitservoConfig
from fruitservo.control.servo import Servo
from fruitservo.robot import DEFAULT_ARM
from fruitservo.robot.arm import load_arm
from fruitservo.runs import pick_trial
from fruitservo.sim.scenarios import paper_nonsingular


class _TimedServo(Servo):
    """A servo that times each of its steps, us."""

    def __init__(self, arm, cfg: FruitservoConfig, samples: list[float]) -> None:
        super().__init__(arm, cfg)
        self.samples = samples

    def step(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        t0 = time.perf_counter_ns()
        out = super().step(*args, **kwargs)
        self.samples.append((time.perf_counter_ns() - t0) / 1000.0)
        return out


def bench_servo_step(repeats: int = 20) -> dict[str, float]:
    """Time every ``Servo.step`` of ``repeats`` closed-loop runs of paper-nonsingular (through the pick
    loop, safety layer included), in microseconds; and whole trials per second. The first step of a pick,
    which sees the fruit first and takes the reachability decision (a few inverse-kinematics searches and
    rehearsals), is also timed apart: it is 1 in some 70 steps, so the p99 over all steps is that step's."""
    arm, cfg = load_arm(DEFAULT_ARM), FruitservoConfig()
    samples: list[float] = []
    firsts: list[int] = []
    trials_t0 = time.perf_counter()
    for _ in range(repeats):
        firsts.append(len(samples))
        pick_trial(arm, cfg, paper_nonsingular(arm, cfg), servo=_TimedServo(arm, cfg, samples))
    wall = time.perf_counter() - trials_t0
    us = np.array(samples)
    later = np.delete(us, firsts)
    return {
        "steps": float(us.size), "median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
        "first_median_us": float(np.median(us[firsts])), "later_p99_us": float(np.percentile(later, 99)),
        "share_of_period_pct": float(np.median(us) / (cfg.control.period_s * 1e6) * 100.0),
        "point_trials_per_s": repeats / wall,
    }


def bench_sim(repeats: int = 2) -> dict[str, float]:
    """MuJoCo engine: ms per rendered frame, ms per control cycle (render, perception, servo, safety,
    physics), real-time factor."""
    from fruitservo.sim.scenarios import sim_scenario

    arm, cfg = load_arm(DEFAULT_ARM), FruitservoConfig()
    scenario = sim_scenario("paper-nonsingular", arm, cfg)
    render_ms: list[float] = []
    cycle_ms: list[float] = []
    sim_s = wall_s = 0.0
    for _ in range(repeats):
        with scenario.make_sim(arm, cfg) as sim:
            for _ in range(20):
                t0 = time.perf_counter()
                sim.render()
                render_ms.append((time.perf_counter() - t0) * 1e3)
        stamps = [time.perf_counter()]
        record = pick_trial(arm, cfg, scenario, on_cycle=lambda *_: stamps.append(time.perf_counter()))
        cycle_ms.extend(np.diff(stamps)[1:] * 1e3)  # the first interval includes building the scene
        wall_s += stamps[-1] - stamps[0]
        sim_s += record.t_s[-1] - record.t_s[0]
    return {"render_ms": float(np.median(render_ms)), "cycle_ms": float(np.median(cycle_ms)),
            "cycle_p99_ms": float(np.percentile(cycle_ms, 99)), "real_time_factor": sim_s / wall_s}


def bench_perception(frames: int = 60) -> dict[str, dict[str, float]]:
    """Time per 640 x 480 frame of the whole perception chain (detector, fit, lock), ms: median and mean
    over ``frames`` frames of the orchard scene with the fruit locked. The YOLO paths run the shipped float
    and int8 models on the whole frame every time, and the int8 model tracking on a crop (the default:
    the whole frame every ``perception.full_frame_every`` frames)."""
    from fruitservo.config import from_dict
    from fruitservo.perception.factory import make_perception
    from fruitservo.sim.scenarios import sim_scenario

    arm, cfg = load_arm(DEFAULT_ARM), FruitservoConfig()
    with sim_scenario("orchard", arm, cfg).make_sim(arm, cfg) as sim:
        frame = sim.render()
    paths = {
        "color": {},
        "yolo_float_full_frame": {"detector": "yolo", "model": "builtin", "track_crop": False},
        "yolo_int8_full_frame": {"detector": "yolo", "track_crop": False},
        "yolo_float_tracking": {"detector": "yolo", "model": "builtin"},
        "yolo_int8_tracking": {"detector": "yolo"},
    }
    results = {}
    for name, overrides in paths.items():
        perception = make_perception(from_dict({"perception": overrides}, cfg))
        perception.observe(frame, 0.0)  # the first frame locks the fruit and warms the session up
        times = []
        for k in range(1, frames + 1):
            t0 = time.perf_counter()
            perception.observe(frame, 0.04 * k)
            times.append((time.perf_counter() - t0) * 1e3)
        results[name] = {"median": float(np.median(times)), "mean": float(np.mean(times))}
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


def collect(repeats: int = 20, campaign: bool = True) -> dict[str, float]:
    """Every benchmark figure (``repeats`` runs of each), flat: name -> value (units in the name)."""
    step = bench_servo_step(repeats)
    figures = {"servo_step_median_us": step["median_us"], "servo_step_p99_us": step["p99_us"],
               "servo_first_step_median_ms": step["first_median_us"] / 1000.0,
               "servo_later_step_p99_us": step["later_p99_us"],
               "point_trials_per_s_1_process": step["point_trials_per_s"]}
    sim = bench_sim(max(1, repeats // 10))
    figures |= {"mujoco_render_ms": sim["render_ms"], "mujoco_cycle_ms": sim["cycle_ms"],
                "mujoco_cycle_p99_ms": sim["cycle_p99_ms"], "mujoco_real_time_factor": sim["real_time_factor"]}
    for name, t in bench_perception().items():
        figures |= {f"perception_{name}_{stat}_ms": value for stat, value in t.items()}
    if campaign:
        c = bench_campaign(max(20, repeats * 10))
        figures |= {"campaign_point_trials_per_min_1_worker": 60.0 * c["point_1"],
                    "campaign_point_trials_per_min_2_workers": 60.0 * c["point_2"],
                    "campaign_mujoco_trials_per_min_2_workers": 60.0 * c["mujoco_2"]}
    return figures


def machine() -> dict[str, object]:
    """What the figures were measured on."""
    model = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        model = next((line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines()
                      if line.startswith("model name")), model)
    return {"cpu": model, "cores": os.cpu_count(), "python": platform.python_version(), "system": platform.system()}


def commit() -> str:
    """The source's git commit (with '+' when the tree has changes), or the package version outside a checkout."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True, text=True,
                              timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here, capture_output=True,
                               text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        from importlib.metadata import version

        return f"v{version('fruitservo')}"
    return head + ("+" if dirty else "")


def previous_record(history: Path, this_machine: dict[str, object]) -> dict | None:
    """The newest record of ``history`` (JSON lines) from the same machine, if any."""
    if not history.is_file():
        return None
    records = []
    for line in history.read_text(encoding="utf-8").splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # a damaged line is skipped, not fatal
    same = [r for r in records if isinstance(r, dict) and r.get("machine") == this_machine]
    return same[-1] if same else None


def main(repeats: int = 20, campaign: bool = True, json_path: Path | None = None, history: Path | None = None,
         record: bool = False) -> None:
    """Print every benchmark beside the previous figure of the same machine in ``history``; write the
    record as JSON to ``json_path`` and, with ``record``, append it to ``history``."""
    figures = collect(repeats, campaign)
    here = machine()
    entry = {"date": datetime.date.today().isoformat(), "commit": commit(), "machine": here, "repeats": repeats,
             "figures": figures}
    before = previous_record(history, here) if history is not None else None
    print(f"commit {entry['commit']} on {here['cpu']} ({here['cores']} cores)"
          + (f"; previous: commit {before['commit']} of {before['date']}" if before else ""))
    for name, value in figures.items():
        old = (before or {}).get("figures", {}).get(name)
        print(f"  {name:45s} {value:12.2f}" + (f"   (was {old:.2f})" if isinstance(old, (int, float)) else ""))
    if json_path is not None:
        json_path.write_text(json.dumps(entry, indent=1) + "\n", encoding="utf-8")
    if record and history is not None:
        with history.open("a", encoding="utf-8") as fh:
            fh.write(json.dumps(entry) + "\n")
