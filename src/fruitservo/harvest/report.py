"""A harvest's run folder: the per-apple table, the summary, a figure of the phase times and a video."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from fruitservo.harvest.run import HarvestResult, cycle_time_s, outcome_counts
from fruitservo.harvest.sequence import HarvestCell, Outcome, Phase
from fruitservo.loop import Cycle

CYCLE_PHASES = (Phase.VIEW, Phase.SERVO, Phase.GRASP, Phase.DETACH, Phase.PLACE, Phase.RELEASE)
TABLE_FIELDS = ("apple", "radius_mm", "pull_off_n", "reachable", "outcome", "reason", "attempts", "cycle_s",
                *(f"{p.value}_s" for p in (*CYCLE_PHASES, Phase.RECOVER)), "servo_error_mm", "peak_grip_n",
                "peak_contact_n", "bruised", "peak_stem_load")


def apple_rows(result: HarvestResult, bruise_n: float) -> list[dict]:
    """One row per apple of the tree (every apple, whatever became of it)."""
    rows = []
    for r, reach, grip, force, load in zip(result.records, result.reachable, result.peak_grip_n, result.peak_force_n,
                                          result.peak_load):
        rows.append({
            "apple": r.index, "radius_mm": round(1000 * r.radius_m, 1), "pull_off_n": round(r.pull_off_n, 1),
            "reachable": reach, "outcome": r.outcome.value if r.outcome else "", "reason": r.reason,
            "attempts": r.attempts, "cycle_s": _round(cycle_time_s(r)),
            **{f"{p.value}_s": round(r.phase_s.get(p, 0.0), 2) for p in (*CYCLE_PHASES, Phase.RECOVER)},
            "servo_error_mm": _round(r.servo_error_mm), "peak_grip_n": round(grip, 1), "peak_contact_n": round(force, 1),
            "bruised": force > bruise_n, "peak_stem_load": round(load, 2),
        })
    return rows


def _round(x: float, digits: int = 2) -> float | str:
    return round(x, digits) if math.isfinite(x) else ""


def summarize(result: HarvestResult, bruise_n: float) -> dict:
    """The tree's figures: outcomes, the share of the reachable apples in the bin, cycle times per picked apple
    (median, and the median of each phase), collisions, bruises."""
    picked = [r for r in result.records if r.outcome is Outcome.PICKED]
    reachable = sum(result.reachable)
    in_bin_reachable = sum(r.outcome is Outcome.PICKED and reach for r, reach in zip(result.records, result.reachable))
    cycles = [cycle_time_s(r) for r in picked]
    return {
        "seed": result.tree.seed, "apples": len(result.records), "reachable": reachable,
        "outcomes": outcome_counts(result),
        "picked_share_of_reachable": in_bin_reachable / reachable if reachable else float("nan"),
        "median_cycle_s": float(np.median(cycles)) if cycles else float("nan"),
        "picked_cycles_s": [float(c) for c in cycles],
        "median_phase_s": {p.value: float(np.median([r.phase_s.get(p, 0.0) for r in picked])) if picked else float("nan")
                           for p in CYCLE_PHASES},
        "collisions": len(result.collisions),
        "collision_list": [f"{c.t_s:.2f} s: {c.part} with {c.obstacle}" for c in result.collisions],
        "bruised": int(sum(f > bruise_n for f in result.peak_force_n)),
        "bruise_threshold_n": bruise_n, "phantoms": result.phantoms, "duration_s": result.duration_s,
    }


def write_run(result: HarvestResult, out_dir: Path, bruise_n: float) -> dict:
    """``apples.csv``, ``summary.json`` and ``phases.png`` in ``out_dir``; returns the summary."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = apple_rows(result, bruise_n)
    with (out_dir / "apples.csv").open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=TABLE_FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    summary = summarize(result, bruise_n)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    phase_figure(rows, out_dir / "phases.png", f"tree seed {result.tree.seed}")
    return summary


def phase_figure(rows: list[dict], path: Path, title: str) -> Path:
    """Stacked bars of each apple's phase times, labelled with its outcome."""
    from matplotlib.figure import Figure

    from fruitservo.plots import save_figure

    fig = Figure(figsize=(8, 3.5))
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(rows))
    bottom = np.zeros(len(rows))
    for phase in (*CYCLE_PHASES, Phase.RECOVER):
        heights = np.array([r[f"{phase.value}_s"] for r in rows], dtype=float)
        ax.bar(x, heights, bottom=bottom, label=phase.value)
        bottom += heights
    ax.set_xticks(x, [f"{r['apple']}\n{r['outcome']}" for r in rows], fontsize=6)
    ax.set_ylabel("time, s")
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=4)
    return save_figure(fig, path)


class HarvestVideo:
    """MP4 of the overview camera beside the hand camera, with the phase and the apple in hand written on it."""

    def __init__(self, path: Path, every: int = 2, size: tuple[int, int] = (480, 360)) -> None:
        import cv2

        self._cv2, self.every, self.size = cv2, every, size
        self._writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), 25.0 / every, (2 * size[0], size[1]))
        self._renderer: Any = None  # mujoco.Renderer, made with the first frame (it needs the model)
        self._k = 0

    def __call__(self, cell: HarvestCell, cycle: Cycle) -> None:
        import mujoco

        self._k += 1
        if self._k % self.every or cell.devices.frame.image is None:
            return
        cv2, (w, h) = self._cv2, self.size
        renderer = self._renderer = self._renderer or mujoco.Renderer(cell.sim.model, h, w)
        renderer.update_scene(cell.sim.data, camera=cell.sim.handles.overview_camera)  # type: ignore[attr-defined]
        overview = renderer.render()
        hand = cv2.resize(cell.devices.frame.image, (w, h))
        img = cv2.cvtColor(np.hstack([overview, hand]), cv2.COLOR_RGB2BGR)
        apple = "-" if cell.current is None else str(cell.current.apple)
        cv2.putText(img, f"t={cell.t_s:.2f}s {cell.phase} apple {apple}", (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (255, 255, 255), 1, cv2.LINE_AA)
        self._writer.write(img)

    def close(self) -> None:
        self._writer.release()
        if self._renderer is not None:
            self._renderer.close()
