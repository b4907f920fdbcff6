"""One harvest of a seeded tree (``fruitservo harvest``): build the scene, run the sequence, keep the score."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fruitservo.config import FruitservoConfig
from fruitservo.geometry import make_T
from fruitservo.harvest.scene import build_harvest_scene
from fruitservo.harvest.sequence import (
    AppleRecord, HarvestCell, Outcome, bin_pose, camera_looking_x, goal_unreachable, run_harvest_tree, scan_pose,
)
from fruitservo.harvest.tree import Tree, bin_under_fruit, draw_tree
from fruitservo.harvest.world import Collision, HarvestSim
from fruitservo.loop import Cycle
from fruitservo.robot.arm import Arm
from fruitservo.sim.scenarios import PAPER_START_Q_DEG, SIM_LASER, start_pose


class HarvestSetupError(RuntimeError):
    """The arm has no scan pose or no release pose for this configuration."""


@dataclass(slots=True)
class HarvestResult:
    """A harvest's score: every apple's record, the collisions, what was tried on phantoms, the sim time."""

    tree: Tree
    records: list[AppleRecord]
    reachable: list[bool]  # whether the arm can put the camera at the goal for each apple (ground truth)
    collisions: list[Collision]
    phantoms: list[str]
    duration_s: float
    peak_force_n: list[float] = field(default_factory=list)
    peak_grip_n: list[float] = field(default_factory=list)
    peak_load: list[float] = field(default_factory=list)
    final_command_rad_s: list[float] = field(default_factory=list)  # the last command the arm was sent


def tree_for(cfg: FruitservoConfig, seed: int, n_apples: int | None = None) -> Tree:
    """The seeded tree in front of the configured scan pose, the bin under the release pose."""
    T_scan = make_T(camera_looking_x(), np.array(cfg.harvest.scan_xyz_m))
    return draw_tree(seed, T_scan, bin_under_fruit(cfg.harvest.bin_xyz_m, cfg.control.z_star_m), cfg.camera.f_px,
                     (cfg.camera.width_px, cfg.camera.height_px), n_apples)


def ground_truth_reach(arm: Arm, cfg: FruitservoConfig, tree: Tree, q_scan: np.ndarray) -> list[bool]:
    """For the score: whether a goal pose exists for each apple's true centre (from the scan pose's configuration
    or another), whatever the harvest decided."""
    return [not goal_unreachable(arm, cfg, q_scan, np.array(apple.spec.centre_m)) for apple in tree.apples]


def harvest(arm: Arm, cfg: FruitservoConfig, tree: Tree, on_cycle: Callable[[HarvestCell, Cycle], None] | None = None,
            devices: Callable[[HarvestSim], object] | None = None) -> HarvestResult:
    """Harvest ``tree`` from the scan pose; ``devices`` wraps the simulator's devices (fault injection)."""
    q_scan = scan_pose(arm, cfg, [start_pose(arm, cfg, PAPER_START_Q_DEG)])
    if q_scan is None:
        raise HarvestSetupError(f"no joint angles put the camera at harvest.scan_xyz_m = {list(cfg.harvest.scan_xyz_m)} "
                                "looking along +x with a clear view")
    q_bin = bin_pose(arm, cfg, q_scan)
    if q_bin is None:
        raise HarvestSetupError(f"no joint angles put the camera at harvest.bin_xyz_m = {list(cfg.harvest.bin_xyz_m)} "
                                "looking along +x")
    spec, handles = build_harvest_scene(arm.urdf_path, arm.ee_frame, cfg, tree)
    sim = HarvestSim(spec.compile(), handles, cfg, q_scan, tree, SIM_LASER, np.random.default_rng([tree.seed, 1]))
    try:
        cell = HarvestCell(arm, cfg, sim, q_scan, q_bin, devices(sim) if devices else None, on_cycle)  # type: ignore[arg-type]
        run_harvest_tree(cell)
        return HarvestResult(tree, cell.records, ground_truth_reach(arm, cfg, tree, q_scan), list(sim.collisions),
                             cell.phantoms, cell.t_s, sim.peak_force_n.tolist(), sim.peak_grip_n.tolist(),
                             sim.peak_load.tolist(), cell.safety.output.tolist())
    finally:
        sim.close()


def cycle_time_s(record: AppleRecord) -> float:
    """From leaving the previous apple to releasing this one, s (NaN unless it was released)."""
    return record.t_released_s - record.t_start_s if math.isfinite(record.t_released_s) else math.nan


def outcome_counts(result: HarvestResult) -> dict[str, int]:
    """How many apples ended in each outcome (every outcome listed, zeros included)."""
    return {o.value: sum(r.outcome is o for r in result.records) for o in Outcome}


# The servo as the harvest runs it: the fast approach, and no joint moves of the servo's own (the harvest plans
# its viewing poses and checks their paths for collisions; the servo's repositioning would not be checked).
HARVEST_SERVO = {"control": {"method": "fast"}, "limits": {"reposition": False}}


def harvest_config(cfg: FruitservoConfig, method: str | None = None) -> FruitservoConfig:
    """``cfg`` with ``HARVEST_SERVO`` applied (``method``, when given, instead of ``fast``)."""
    from fruitservo.config import from_dict

    cfg = from_dict(HARVEST_SERVO, cfg)
    return from_dict({"control": {"method": method}}, cfg) if method else cfg


def run_tree(arm_name: str, overrides: dict, method: str | None, seed: int, out_dir: str | None,
             video: bool) -> dict:
    """One seeded tree, harvested and written to ``out_dir`` (a worker's task: plain arguments in, the summary out)."""
    from pathlib import Path

    from fruitservo.config import from_dict
    from fruitservo.harvest.report import HarvestVideo, summarize, write_run
    from fruitservo.robot.arm import load_arm

    arm, cfg = load_arm(arm_name), harvest_config(from_dict(overrides), method)
    folder = None if out_dir is None else Path(out_dir)
    writer = None
    if folder is not None and video:
        folder.mkdir(parents=True, exist_ok=True)
        writer = HarvestVideo(folder / "harvest.mp4")
    try:
        result = harvest(arm, cfg, tree_for(cfg, seed), on_cycle=writer)
    finally:
        if writer is not None:
            writer.close()
    bruise = cfg.harvest.bruise_force_n
    return write_run(result, folder, bruise) if folder is not None else summarize(result, bruise)
