"""Method comparison: the same seeded trials for every method, a table and box plots."""

from __future__ import annotations

import json
from pathlib import Path

from matplotlib.figure import Figure
import numpy as np

from fruitservo.experiments.campaign import CampaignSpec, run_campaign
from fruitservo.plots import save_figure
from fruitservo.robot import DEFAULT_ARM


def method_row(method: str, rows: list[dict]) -> dict:
    """Success rate, motion time (median, 95th percentile) and error (median, max) of one method."""
    t = np.array([float(r["motion_time_s"]) for r in rows])
    e = np.array([float(r["error_mm"]) for r in rows])
    return {
        "method": method, "trials": len(rows),
        "success_rate": float(np.mean([r["success"] in (True, "True") for r in rows])),
        "motion_time_median_s": float(np.median(t)), "motion_time_p95_s": float(np.percentile(t, 95)),
        "error_median_mm": float(np.median(e)), "error_max_mm": float(e.max()),
    }


def markdown_table(table: list[dict]) -> str:
    """The comparison as a Markdown table."""
    lines = ["| method | trials | success | time median (s) | time p95 (s) | error median (mm) | error max (mm) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in table:
        lines.append(f"| {r['method']} | {r['trials']} | {r['success_rate']:.0%} | {r['motion_time_median_s']:.2f} | "
                     f"{r['motion_time_p95_s']:.2f} | {r['error_median_mm']:.2f} | {r['error_max_mm']:.2f} |")
    return "\n".join(lines)


def box_plots(rows_by_method: dict[str, list[dict]], path: Path, title: str) -> Path:
    """Box plots of motion time and final error per method."""
    fig = Figure(figsize=(9, 3.8))
    axes = fig.subplots(1, 2)
    names = list(rows_by_method)
    for ax, key, label in ((axes[0], "motion_time_s", "motion time (s)"), (axes[1], "error_mm", "final error (mm)")):
        ax.boxplot([[float(r[key]) for r in rows_by_method[m]] for m in names], tick_labels=names)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return save_figure(fig, path)


def compare_methods(
    scenario: str, methods: list[str], trials: int, out_dir: Path, seed: int = 0, engine: str = "point",
    workers: int = 1, scheduler: str | None = None, config: dict | None = None, arm: str = DEFAULT_ARM,
) -> list[dict]:
    """Run one campaign per method on the same seeds; writes compare.md, compare.json and compare.png."""
    rows_by_method = {}
    for method in methods:
        spec = CampaignSpec(scenario, method, trials, seed, engine, config, arm)
        rows_by_method[method] = run_campaign(spec, out_dir / method, workers, scheduler).rows
    table = [method_row(m, rows) for m, rows in rows_by_method.items()]
    (out_dir / "compare.json").write_text(json.dumps(table, indent=1))
    (out_dir / "compare.md").write_text(f"# {scenario}, {trials} trials per method, seed {seed}, {engine} engine\n\n"
                                        f"{markdown_table(table)}\n\n![box plots](compare.png)\n")
    box_plots(rows_by_method, out_dir / "compare.png", f"{scenario}: {trials} seeded trials per method")
    return table
