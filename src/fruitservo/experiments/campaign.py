"""Campaigns: many seeded trials of one scenario and method, on local processes or a Dask cluster.

Every trial's seed derives from the campaign seed and the trial's index alone, so the table is the
same whether it runs on one process, K processes or a cluster. Rows are appended to the table as
trials finish (each flushed to disk), so an interrupted campaign resumes where it stopped: trials
already in the table are not run again. When the campaign completes, the table is rewritten
sorted by trial index.

Nothing measured is lost and nothing untrusted is kept: each row carries a CRC-32 of its cells,
so a row torn by a kill (cut inside a cell, a NUL-filled tail) is dropped and its trial run
again; a row whose seed is not the one its index derives from, a table without its
``campaign.json``, or a folder holding more trials than asked for is refused with the reason.
Worker processes end with the campaign's process, however it ends.

The ``tree`` scenario (MuJoCo engine only) is the harvest: a trial is a whole seeded tree, harvested
by ``harvest.run`` (scan, pick every apple, drop it in the bin), its row the tree's outcome counts,
cycle times, collisions and bruises; run locally, each tree runs in a process of its own (the joint
planner's random numbers are per process, so the table is the same however many workers) and leaves
its run folder (the per-apple table) under the campaign's ``trees/``. On a Dask cluster a worker
harvests several trees in one process: a tree whose straight paths are blocked may plan others.
"""

from __future__ import annotations

import csv
import functools
import json
import math
import os
import sys
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import TextIO

import numpy as np

from fruitservo.config import FruitservoConfig, from_dict, to_dict
from fruitservo.robot import DEFAULT_ARM

ENGINES = ("point", "mujoco")
RESULT_COLUMNS = (
    "status", "detail", "success", "motion_time_s", "alignment_time_s", "approach_time_s",
    "error_x_mm", "error_y_mm", "error_z_mm", "error_mm", "drift_roll_rad", "drift_pitch_rad", "drift_yaw_rad",
    "peak_joint_speed_rad_s", "peak_joint_accel_rad_s2", "peak_joint_jerk_rad_s3", "peak_camera_speed_m_s", "min_sigma", "cycles", "radius_est_mm", "radius_sigma_mm",
    "nearest_mm", "link_in_fruit",
)
TREE = "tree"  # the harvest scenario: one trial is one whole tree
CHECK_COLUMN = "row_crc32"  # last column: CRC-32 of the row's other cells as written


class CampaignFolderError(ValueError):
    """A campaign folder that cannot be resumed as asked (another campaign's, or more trials than asked)."""


@dataclass(frozen=True, slots=True)
class CampaignSpec:
    """What to run: scenario, method, number of trials, campaign seed, engine, configuration, arm."""

    scenario: str
    method: str
    trials: int
    seed: int = 0
    engine: str = "point"
    config: dict | None = None  # overrides of the paper defaults, as a TOML-like dict
    arm: str = DEFAULT_ARM  # a built-in arm's name or a URDF path

    def validate(self) -> None:
        """Refuse, before anything is written, a campaign no trial of which could run."""
        from fruitservo.sim.scenarios import POINT_SCENARIOS, SIM_SCENARIOS

        if self.engine not in ENGINES:
            raise ValueError(f"unknown engine {self.engine!r}: one of {', '.join(ENGINES)}")
        scenarios = POINT_SCENARIOS if self.engine == "point" else (*SIM_SCENARIOS, TREE)
        if self.scenario == TREE and self.engine != "mujoco":
            raise ValueError(f"scenario {TREE!r} is a harvest in MuJoCo: --engine mujoco")
        if self.scenario not in scenarios:
            raise ValueError(f"scenario {self.scenario!r} does not run on the {self.engine} engine: one of "
                             f"{', '.join(scenarios)}" + (" (orchard needs rendered images: --engine mujoco)"
                                                          if self.scenario == "orchard" else ""))
        if self.trials < 1:
            raise ValueError(f"--trials {self.trials}: at least 1")
        self.resolved_config()
        _arm(self.arm)  # an arm that does not load fails here, not in every trial

    def resolved_config(self) -> FruitservoConfig:
        """The configuration with the campaign's method (for a tree, the harvest's servo settings as well)."""
        cfg = from_dict(self.config or {})
        if self.scenario == TREE:
            from fruitservo.harvest.run import harvest_config

            return harvest_config(cfg, self.method)
        return from_dict({"control": {"method": self.method}}, cfg)


def trial_seed(campaign_seed: int, index: int) -> int:
    """The seed of trial ``index``: independent streams from one campaign seed, whatever runs it."""
    return int(np.random.SeedSequence([campaign_seed, index]).generate_state(1)[0])


@functools.lru_cache(maxsize=4)
def _arm(name: str):  # one model per worker process
    from fruitservo.robot.arm import load_arm

    return load_arm(name)


def run_one(spec: CampaignSpec, index: int, trees_dir: str | None = None) -> dict:
    """Run trial ``index`` of a campaign and return its table row (plain values only); a tree's run folder goes
    under ``trees_dir`` when one is given."""
    from fruitservo.metrics import link_in_fruit, summarize
    from fruitservo.runs import pick_trial
    from fruitservo.sim.scenarios import point_scenario, sim_scenario

    if spec.scenario == TREE:
        return tree_row(spec, index, trees_dir)
    cfg = spec.resolved_config()
    arm = _arm(spec.arm)
    seed = trial_seed(spec.seed, index)
    if spec.engine not in ENGINES:
        raise ValueError(f"unknown engine {spec.engine!r}: one of {', '.join(ENGINES)}")
    make = point_scenario if spec.engine == "point" else sim_scenario
    scenario = make(spec.scenario, arm, cfg, seed, randomize=True)
    record = pick_trial(arm, cfg, scenario)
    summary = summarize(record, cfg).as_dict()
    summary["link_in_fruit"] = link_in_fruit(arm, cfg.hand_eye.T_ee_cam, record, scenario.draws["fruit_radius_m"])
    row = {"trial": index, "seed": seed}
    row |= {k: float(v) for k, v in sorted(scenario.draws.items())}
    row |= {k: summary[k] for k in RESULT_COLUMNS}
    return row


def tree_row(spec: CampaignSpec, index: int, trees_dir: str | None = None) -> dict:
    """Harvest tree ``index`` of a ``tree`` campaign; its row: apples, reachable ones, each outcome's count, the share
    of the reachable in the bin, every picked apple's cycle time (space-separated, s), the median of each phase
    over the picked apples, collisions, bruised apples, the harvest's simulated duration."""
    from fruitservo.harvest.run import run_tree

    seed = trial_seed(spec.seed, index)
    folder = None if trees_dir is None else str(Path(trees_dir) / f"tree-seed{seed}")
    s = run_tree(spec.arm, spec.config or {}, spec.method, seed, folder, False)
    row: dict = {"trial": index, "seed": seed, "apples": s["apples"], "reachable": s["reachable"]}
    row |= {f"outcome_{k.replace(' ', '_')}": v for k, v in s["outcomes"].items()}
    row |= {"picked_share_of_reachable": float(s["picked_share_of_reachable"]),
            "picked_cycles_s": " ".join(f"{c:.2f}" for c in s["picked_cycles_s"])}
    row |= {f"median_{p}_s": float(v) for p, v in s["median_phase_s"].items()}
    return row | {"collisions": s["collisions"], "bruised": s["bruised"], "duration_s": float(s["duration_s"])}


def row_checksum(cells: list[str]) -> str:
    """CRC-32 of a row's cells (as written, in column order), as 8 hex digits."""
    return f"{zlib.crc32(chr(31).join(cells).encode()):08x}"


def read_table(path: Path) -> list[dict]:
    """The rows of a campaign table that can be trusted: complete, with a matching checksum."""
    return _read_checked(path)[0]


def _read_checked(path: Path) -> tuple[list[dict], list[str]]:
    """(trusted rows, why each other line was dropped)."""
    if not path.exists():
        return [], []
    with open(path, newline="", encoding="utf-8", errors="replace") as fh:
        lines = fh.read().splitlines()
    if not lines:
        return [], []
    header = next(csv.reader([lines[0]]), [])
    if not header or header[-1] != CHECK_COLUMN:
        raise CampaignFolderError(f"{path} has no {CHECK_COLUMN} column: not a table of this version's campaigns")
    rows, dropped = [], []
    for number, values in enumerate(csv.reader(lines[1:]), start=2):
        if len(values) != len(header) or row_checksum(values[:-1]) != values[-1]:
            dropped.append(f"line {number}: torn or altered (checksum)")
            continue
        rows.append(dict(zip(header[:-1], values[:-1])))
    return rows, dropped
class _TableWriter:
    """Appends rows to the CSV table, flushed and synced one by one."""

    def __init__(self, path: Path, existing: list[dict]) -> None:
        self.path = path
        self.header: list[str] | None = list(existing[0]) if existing else None
        if existing:
            self._rewrite(existing)  # drops the lines that could not be trusted
        self._fh: TextIO | None = None

    def _rewrite(self, rows: list[dict]) -> None:
        tmp = self.path.with_suffix(".tmp")
        with open(tmp, "w", newline="") as fh:
            self._write_header(fh)
            for row in rows:
                self._write_row(fh, row)
        os.replace(tmp, self.path)

    def _write_header(self, fh) -> None:
        assert self.header is not None
        csv.writer(fh).writerow([*self.header, CHECK_COLUMN])

    def _write_row(self, fh, row: dict) -> None:
        assert self.header is not None
        cells = [str(_cell(row[k])) for k in self.header]
        csv.writer(fh).writerow([*cells, row_checksum(cells)])

    def append(self, row: dict) -> None:
        if self.header is None:
            self.header = list(row)
            self._fh = open(self.path, "w", newline="")
            self._write_header(self._fh)
        if self._fh is None:
            self._fh = open(self.path, "a", newline="")
        self._write_row(self._fh, row)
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


def _local_results(spec: CampaignSpec, indices: list[int], workers: int, trees_dir: str) -> Iterator[dict]:
    tree = spec.scenario == TREE
    if workers <= 1 and not tree:
        for i in indices:
            yield run_one(spec, i, trees_dir)
        return
    # spawn: worker processes start clean (no inherited OpenGL contexts or Pinocchio data); a tree in a process of its
    # own, since OMPL draws its random numbers from one generator per process: so a tree repeats whatever ran before it
    with ProcessPoolExecutor(max_workers=max(1, workers), mp_context=get_context("spawn"), initializer=end_with_parent,
                             initargs=(os.getpid(),), max_tasks_per_child=1 if tree else None) as pool:
        futures = [pool.submit(run_one, spec, i, trees_dir) for i in indices]
        for future in as_completed(futures):
            yield future.result()


def end_with_parent(parent_pid: int, poll_s: float = 0.2) -> None:
    """Worker initializer: end this process as soon as the campaign's process is gone (a SIGKILL
    gives the pool no chance to stop its workers, which would otherwise run on)."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="end-with-parent", daemon=True).start()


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
        pace = f"{rate:.1f}/s" if not rate < 1.0 else f"{1.0 / rate:.0f} s each"  # a tree takes a minute
        sys.stderr.write(f"{chr(13) if tty else ''}[{'#' * filled}{'-' * (30 - filled)}] {self.done}/{self.total} trials, "
                         f"{pace}, {left:.0f} s left   {end}")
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
    spec.validate()
    out_dir.mkdir(parents=True, exist_ok=True)
    meta_path, table_path = out_dir / "campaign.json", out_dir / "trials.csv"
    meta = {"scenario": spec.scenario, "method": spec.method, "trials": spec.trials, "seed": spec.seed,
            "engine": spec.engine, "config": to_dict(spec.resolved_config()), "arm": spec.arm}
    existing, dropped = _resumable_rows(spec, out_dir, meta)
    tmp = meta_path.with_suffix(".tmp")
    tmp.write_text(json.dumps(meta, indent=1))
    os.replace(tmp, meta_path)  # a kill never leaves half a record
    done = {int(r["trial"]) for r in existing}
    todo = [i for i in range(spec.trials) if i not in done]
    writer = _TableWriter(table_path, existing)
    bar = Progress(spec.trials, len(done), progress)
    started = time.perf_counter()
    results: Iterable[dict] = (_dask_results(spec, todo, scheduler) if scheduler
                               else _local_results(spec, todo, workers, str(out_dir / "trees")))
    for row in results:
        writer.append(row)
        bar.step()
        if on_row is not None:
            on_row(row)
    writer.finish()
    rows = read_table(table_path)
    summary = summarize_table(rows) | {"wall_time_s": time.perf_counter() - started, "trials_run_now": len(todo),
                                       "rows_dropped": dropped,
                                       "workers": workers if not scheduler else f"dask {scheduler}"}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1))
    return CampaignResult(rows, summary, table_path)


def _resumable_rows(spec: CampaignSpec, out_dir: Path, meta: dict) -> tuple[list[dict], list[str]]:
    """The rows of ``out_dir`` this campaign can keep, and why any others were dropped; refuses a
    folder it cannot resume (CampaignFolderError with the reason)."""
    meta_path, table_path = out_dir / "campaign.json", out_dir / "trials.csv"
    if not meta_path.exists():
        if table_path.exists():
            raise CampaignFolderError(f"{out_dir} holds a trials.csv without its campaign.json: it cannot be told "
                                      "apart from another campaign's; use another --out")
        return [], []
    try:
        previous = json.loads(meta_path.read_text())
        same = {k: previous.get(k) for k in meta if k != "trials"} == {k: v for k, v in meta.items() if k != "trials"}
        previous_trials = int(previous["trials"])
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        raise CampaignFolderError(f"{meta_path} is unreadable ({exc}): use another --out") from exc
    if not same:
        raise CampaignFolderError(f"{out_dir} holds a different campaign ({previous.get('scenario')}, "
                                  f"{previous.get('method')}, seed {previous.get('seed')}, engine "
                                  f"{previous.get('engine')}, arm {previous.get('arm')}, or another configuration): use another --out")
    rows, dropped = _read_checked(table_path)
    kept, seen = [], set()
    for row in rows:
        try:
            index, seed = int(row["trial"]), int(row["seed"])
        except (KeyError, ValueError) as exc:
            raise CampaignFolderError(f"{table_path} has a row without a trial index and seed ({exc})") from exc
        if seed != trial_seed(spec.seed, index):
            raise CampaignFolderError(f"{table_path}: trial {index} has seed {seed}, not the {trial_seed(spec.seed, index)} "
                                      f"of campaign seed {spec.seed}: another campaign's table; use another --out")
        if index in seen:
            dropped.append(f"trial {index}: a second row")
            continue
        seen.add(index)
        kept.append(row)
    larger = max([previous_trials, *(i + 1 for i in seen)])
    if spec.trials < larger:
        raise CampaignFolderError(f"{out_dir} holds a campaign of {larger} trials and {spec.trials} were asked for: "
                                  f"pass --trials {larger} or more to resume it, or use another --out")
    return kept, dropped


BEFORE_MOVING = ("unreachable", "blocked")  # statuses the servo decides before the arm moves
RADIUS_BAND_MM = 5.0
REACHED_WITHIN_MM = 3.0  # a reachable pick counts as done when reached with an error under this


def moved(row: dict) -> bool:
    """Whether the arm moved in this pick before it ended (a refusal after moving, not before)."""
    return float(row["motion_time_s"]) > 0.0


def _reachable_summary(rows: list[dict]) -> dict:
    """The picks not declared out of reach: how many end reached under 3 mm, their errors (reached ones: median, p95,
    max, mean X and Y), the median error per 5 mm band of true radius; the shares declared unreachable or blocked
    before moving, found out of reach once the fruit's size was measured (after moving), blocked once it was measured
    (after moving: its path rehearsed again for it as measured failed), and stopped at a joint limit after moving."""
    n = len(rows)
    declared = {s: sum(r["status"] == s and not moved(r) for r in rows) / n for s in BEFORE_MOVING}
    reachable = [r for r in rows if r["status"] != "unreachable"]
    attempted = [r for r in reachable if r["status"] != "blocked"]
    reached = [r for r in attempted if r["status"] == "reached"]
    out: dict = {"share_declared": declared, "share_limit_after_moving": sum(r["status"] == "limit" for r in rows) / n,
                 "share_unreachable_after_moving": sum(r["status"] == "unreachable" and moved(r) for r in rows) / n,
                 "share_blocked_after_moving": sum(r["status"] == "blocked" and moved(r) for r in rows) / n}
    if not reached:
        return out
    e = np.array([float(r["error_mm"]) for r in reached])
    within = int(np.sum(e < REACHED_WITHIN_MM))
    out["reachable"] = {
        "picks": len(reachable), "attempted": len(attempted),
        "share_reached_under_3mm": float(within / max(1, len(reachable))),
        "share_of_attempted_reached_under_3mm": float(within / max(1, len(attempted))),
        "reached_error_mm": {"median": float(np.median(e)), "p95": float(np.percentile(e, 95)), "max": float(e.max()),
                             "mean_x": float(np.mean([float(r["error_x_mm"]) for r in reached])),
                             "mean_y": float(np.mean([float(r["error_y_mm"]) for r in reached]))},
    }
    if "fruit_radius_m" in reached[0]:
        bands: dict[str, list[float]] = {}
        for r, err in zip(reached, e):
            lo = RADIUS_BAND_MM * np.floor(float(r["fruit_radius_m"]) * 1000.0 / RADIUS_BAND_MM)
            bands.setdefault(f"{lo:.0f}-{lo + RADIUS_BAND_MM:.0f} mm", []).append(float(err))
        out["reachable"]["median_error_by_radius_mm"] = {k: float(np.median(v)) for k, v in sorted(bands.items())}
    return out


def summarize_tree_table(rows: list[dict]) -> dict:
    """A tree campaign's totals: apples, reachable ones, the share of those in the bin (over all trees, and the
    lowest and median tree), each outcome, the cycle time over every picked apple (median, p95), each phase's median
    over the trees' medians, collisions and bruised apples (and on how many trees)."""
    def total(key: str) -> int:
        return sum(int(r[key]) for r in rows)

    outcomes = {k.removeprefix("outcome_").replace("_", " "): total(k) for k in rows[0] if k.startswith("outcome_")}
    cycles = np.array([float(c) for r in rows for c in str(r["picked_cycles_s"]).split()])
    shares = np.array([float(r["picked_share_of_reachable"]) for r in rows])
    shares = shares[np.isfinite(shares)]
    phases = {k.removeprefix("median_").removesuffix("_s"): np.array([float(r[k]) for r in rows])
              for k in rows[0] if k.startswith("median_")}
    reachable = total("reachable")
    return {
        "trees": len(rows), "apples": total("apples"), "reachable": reachable, "outcomes": outcomes,
        "picked_share_of_reachable": outcomes.get("picked", 0) / reachable if reachable else math.nan,
        "tree_share": {"min": float(shares.min()), "median": float(np.median(shares))} if shares.size else {},
        "cycle_s": ({"picked": int(cycles.size), "median": float(np.median(cycles)), "p95": float(np.percentile(cycles, 95))}
                    if cycles.size else {"picked": 0}),
        "median_phase_s": {p: float(np.nanmedian(v)) if np.isfinite(v).any() else math.nan for p, v in phases.items()},
        "collisions": total("collisions"), "trees_with_collisions": sum(int(r["collisions"]) > 0 for r in rows),
        "bruised": total("bruised"), "trees_with_bruises": sum(int(r["bruised"]) > 0 for r in rows),
    }


def summarize_table(rows: list[dict]) -> dict:
    """Success rate, error statistics per axis (mean, max |.|, variance), time distribution, and where the true
    radius is drawn the camera's nearest approach to the fruit's surface (a tree campaign's rows:
    ``summarize_tree_table``)."""
    n = len(rows)
    if n == 0:
        return {"trials": 0}
    if "apples" in rows[0]:
        return {"trials": n} | summarize_tree_table(rows)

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
    out |= _reachable_summary(rows)
    reached = [r for r in rows if r["status"] == "reached"]
    if "fruit_radius_m" in rows[0] and reached:  # a pick that never got close has only the prior to show
        radius_error = np.array([float(r["radius_est_mm"]) - float(r["fruit_radius_m"]) * 1000.0 for r in reached])
        out["radius_error_mm"] = {"picks": len(reached), "mean": float(radius_error.mean()),
                                  "median_abs": float(np.median(np.abs(radius_error))),
                                  "max_abs": float(np.abs(radius_error).max())}
    if "fruit_radius_m" in rows[0] and "nearest_mm" in rows[0]:  # a table from before the column has none
        clearance = column("nearest_mm") - column("fruit_radius_m") * 1000.0
        out["nearest_surface_mm"] = {"min": float(clearance.min()), "trial_of_min": int(rows[int(clearance.argmin())]["trial"]),
                                     "picks_inside_fruit": int((clearance < 0.0).sum())}
    if "link_in_fruit" in rows[0]:  # likewise
        out["picks_link_in_fruit"] = sum(bool(r["link_in_fruit"]) for r in rows)
    if "peak_joint_jerk_rad_s3" in rows[0]:
        out["peaks"] = {k: float(column(k).max()) for k in ("peak_joint_speed_rad_s", "peak_joint_accel_rad_s2",
                                                           "peak_joint_jerk_rad_s3", "peak_camera_speed_m_s")}
    out["motion_time_s"] = {"mean": float(t.mean()), "median": float(np.median(t)), "p95": float(np.percentile(t, 95)),
                            "min": float(t.min()), "max": float(t.max())}
    return out
