"""Campaigns: many seeded trials of one scenario and method, on local processes or a Dask cluster.

Every trial's seed derives from the campaign seed and the trial's index alone, so the table is the
same whether it runs on one process, K processes or a cluster. Rows are appended to the table as
trials finish (each flushed to disk), so an interrupted campaign resumes where it stopped: trials
already in the table are not run again. When the campaign completes, the table is rewritten
sorted by trial index.
"""

from __future__ import annotations

import csv
import functools
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from fruitservo.config import FruitservoConfig, from_dict, to_dict

ENGINES = ("point", "mujoco")
RESULT_COLUMNS = (
    "status", "detail", "success", "motion_time_s", "alignment_time_s", "approach_time_s",
    "error_x_mm", "error_y_mm", "error_z_mm", "error_mm", "drift_roll_rad", "drift_pitch_rad", "drift_yaw_rad",
    "peak_joint_speed_rad_s", "min_sigma", "cycles",
)


@dataclass(frozen=True, slots=True)
class CampaignSpec:
    """What to run: scenario, method, number of trials, campaign seed, engine, configuration."""

    scenario: str
    method: str
    trials: int
    seed: int = 0
    engine: str = "point"
    config: dict | None = None  # overrides of the paper defaults, as a TOML-like dict

    def resolved_config(self) -> FruitservoConfig:
        """The configuration with the campaign's method."""
        cfg = from_dict(self.config or {})
        return from_dict({"control": {"method": self.method}}, cfg)


def trial_seed(campaign_seed: int, index: int) -> int:
    """The seed of trial ``index``: independent streams from one campaign seed, whatever runs it."""
    return int(np.random.SeedSequence([campaign_seed, index]).generate_state(1)[0])


@functools.lru_cache(maxsize=4)
def _arm(name: str):  # one model per worker process
    from fruitservo.robot.arm import load_arm

    return load_arm(name)


def run_one(spec: CampaignSpec, index: int) -> dict:
    """Run trial ``index`` of a campaign and return its table row (plain values only)."""
    from fruitservo.control.servo import Servo
    from fruitservo.loop import run_trial
    from fruitservo.metrics import summarize

    cfg = spec.resolved_config()
    arm = _arm("jaka_zu3")
    seed = trial_seed(spec.seed, index)
    if spec.engine == "point":
        from fruitservo.sim.scenarios import point_scenario

        scenario = point_scenario(spec.scenario, arm, cfg, seed, randomize=True)
        record = run_trial(scenario.point_sim(arm, cfg), Servo(arm, cfg))
    elif spec.engine == "mujoco":
        from fruitservo.perception.factory import make_perception
        from fruitservo.sim.scenarios import sim_scenario

        scenario = sim_scenario(spec.scenario, arm, cfg, seed, randomize=True)
        with scenario.make_sim(arm, cfg) as sim:
            record = run_trial(sim, Servo(arm, cfg), make_perception(cfg.perception, cfg.camera))
    else:
        raise ValueError(f"unknown engine {spec.engine!r}: one of {', '.join(ENGINES)}")
    summary = summarize(record, cfg).as_dict()
    row = {"trial": index, "seed": seed}
    row |= {k: float(v) for k, v in sorted(scenario.draws.items())}
    row |= {k: summary[k] for k in RESULT_COLUMNS}
    return row


def read_table(path: Path) -> list[dict]:
    """Rows of a campaign table; a last line cut short by an interruption is ignored."""
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        lines = fh.read().splitlines()
    if not lines:
        return []
    header = next(csv.reader([lines[0]]))
    rows = []
    for values in csv.reader(lines[1:]):
        if len(values) == len(header):
            rows.append(dict(zip(header, values)))
    return rows


class _TableWriter:
    """Appends rows to the CSV table, flushed and synced one by one."""

    def __init__(self, path: Path, existing: list[dict]) -> None:
        self.path = path
        self.header: list[str] | None = list(existing[0]) if existing else None
        if existing:
            self._rewrite(existing)  # drops a partial last line left by a kill
        self._fh = None

    def _rewrite(self, rows: list[dict]) -> None:
        tmp = self.path.with_suffix(".tmp")
        with open(tmp, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=self.header)
            writer.writeheader()
            writer.writerows(rows)
        os.replace(tmp, self.path)

    def append(self, row: dict) -> None:
        if self.header is None:
            self.header = list(row)
            self._fh = open(self.path, "w", newline="")
            csv.DictWriter(self._fh, fieldnames=self.header).writeheader()
        if self._fh is None:
            self._fh = open(self.path, "a", newline="")
        csv.DictWriter(self._fh, fieldnames=self.header).writerow({k: _cell(row[k]) for k in self.header})
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def finish(self) -> None:
        if self._fh is not None:
            self._fh.close()
        rows = read_table(self.path)
        if rows:
            self._rewrite(sorted(rows, key=lambda r: int(r["trial"])))


def _cell(value: object) -> object:
    return repr(value) if isinstance(value, float) else value


def _local_results(spec: CampaignSpec, indices: list[int], workers: int) -> Iterator[dict]:
    if workers <= 1:
        for i in indices:
            yield run_one(spec, i)
        return
    # spawn: worker processes start clean (no inherited OpenGL contexts or Pinocchio data)
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        futures = [pool.submit(run_one, spec, i) for i in indices]
        for future in as_completed(futures):
            yield future.result()


def _dask_results(spec: CampaignSpec, indices: list[int], scheduler: str) -> Iterator[dict]:
    from distributed import Client, as_completed as dask_completed

    with Client(scheduler) as client:
        futures = client.map(run_one, [spec] * len(indices), indices, pure=False)
        for future in dask_completed(futures):
            yield future.result()


class Progress:
    """A progress bar with trials per second and the time left, on stderr."""

    def __init__(self, total: int, done: int, enabled: bool = True) -> None:
        self.total, self.done, self.enabled = total, done, enabled
        self._start, self._start_done = time.perf_counter(), done

    def step(self) -> None:
        self.done += 1
        tty = sys.stderr.isatty()
        if not self.enabled or (not tty and self.done % max(1, self.total // 10) and self.done != self.total):
            return
        elapsed = time.perf_counter() - self._start
        rate = (self.done - self._start_done) / elapsed if elapsed > 0 else math.nan
        left = (self.total - self.done) / rate if rate > 0 else math.nan
        filled = int(30 * self.done / max(self.total, 1))
        end = "\n" if self.done == self.total or not tty else ""
        sys.stderr.write(f"{chr(13) if tty else ''}[{'#' * filled}{'-' * (30 - filled)}] {self.done}/{self.total} trials, "
                         f"{rate:.1f}/s, {left:.0f} s left   {end}")
        sys.stderr.flush()


@dataclass(frozen=True, slots=True)
class CampaignResult:
    """The finished table and its summary."""

    rows: list[dict]
    summary: dict
    table_path: Path


def run_campaign(
    spec: CampaignSpec, out_dir: Path, workers: int = 1, scheduler: str | None = None, progress: bool = True,
    on_row: Callable[[dict], None] | None = None,
) -> CampaignResult:
    """Run (or resume) a campaign into ``out_dir``: ``trials.csv``, ``campaign.json``, ``summary.json``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    meta_path, table_path = out_dir / "campaign.json", out_dir / "trials.csv"
    meta = {"scenario": spec.scenario, "method": spec.method, "trials": spec.trials, "seed": spec.seed,
            "engine": spec.engine, "config": to_dict(spec.resolved_config())}
    if meta_path.exists():
        previous = json.loads(meta_path.read_text())
        if {k: previous.get(k) for k in meta if k != "trials"} != {k: v for k, v in meta.items() if k != "trials"}:
            raise ValueError(f"{out_dir} holds a different campaign ({previous['scenario']}, {previous['method']}, "
                             f"seed {previous['seed']}, engine {previous['engine']}): use another --out")
    meta_path.write_text(json.dumps(meta, indent=1))
    existing = read_table(table_path)
    done = {int(r["trial"]) for r in existing}
    todo = [i for i in range(spec.trials) if i not in done]
    writer = _TableWriter(table_path, existing)
    bar = Progress(spec.trials, len(done), progress)
    started = time.perf_counter()
    results: Iterable[dict] = (_dask_results(spec, todo, scheduler) if scheduler
                               else _local_results(spec, todo, workers))
    for row in results:
        writer.append(row)
        bar.step()
        if on_row is not None:
            on_row(row)
    writer.finish()
    rows = read_table(table_path)
    summary = summarize_table(rows) | {"wall_time_s": time.perf_counter() - started, "trials_run_now": len(todo),
                                       "workers": workers if not scheduler else f"dask {scheduler}"}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1))
    return CampaignResult(rows, summary, table_path)


def summarize_table(rows: list[dict]) -> dict:
    """Success rate, error statistics per axis (mean, max |.|, variance), time distribution."""
    n = len(rows)
    if n == 0:
        return {"trials": 0}

    def column(key: str) -> np.ndarray:
        return np.array([float(r[key]) for r in rows])

    out: dict = {"trials": n, "success_rate": float(np.mean([r["success"] in (True, "True") for r in rows])),
                 "statuses": {s: sum(r["status"] == s for r in rows) for s in sorted({r["status"] for r in rows})}}
    for axis in ("x", "y", "z"):
        e = column(f"error_{axis}_mm")
        out[f"error_{axis}_mm"] = {"mean": float(e.mean()), "max_abs": float(np.abs(e).max()), "variance": float(e.var())}
    e = column("error_mm")
    t = column("motion_time_s")
    out["error_mm"] = {"mean": float(e.mean()), "median": float(np.median(e)), "max": float(e.max()),
                       "variance": float(e.var()), "p95": float(np.percentile(e, 95))}
    out["share_under_4mm"] = float(np.mean(e < 4.0))
    out["motion_time_s"] = {"mean": float(t.mean()), "median": float(np.median(t)), "p95": float(np.percentile(t, 95)),
                            "min": float(t.min()), "max": float(t.max())}
    return out
