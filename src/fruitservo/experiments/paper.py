"""The paper's experiments on the MuJoCo engine, with a Markdown report beside the paper's figures.

1. The three variants on paper-nonsingular: motion times and v_z in one figure (paper Fig. 10).
2. Table 1: N trials without and N with disturbance (mean, max |.|, variance of the X, Y, Z and
   combined errors, mean motion time, share under 4 mm).
3. The singular-path test: error, RPY drift, joint speeds and smallest singular value (Figs. 11-13).

Everything runs the paper's own method (``config.PAPER_METHOD``); Table 1 and the variants also
get a column for the servo's defaults (radius estimate, lateral finish, reachability, null space)
on the same seeds, so a reader sees both.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure
import numpy as np

from fruitservo.config import PAPER_METHOD, from_dict, paper_method
from fruitservo.experiments.campaign import CampaignSpec, run_campaign
from fruitservo.plots import save_figure
from fruitservo.robot import DEFAULT_ARM
from fruitservo.robot.arm import load_arm
from fruitservo.runs import SimRun, run_sim

METHODS = ("traditional", "discontinuous", "continuous")
# The paper's Table 1: (mean, max |.|, variance) per axis and combined, mm; mean motion time s; share under 4 mm.
PAPER_TABLE = {
    "no disturbance": {"x": (0.21, 1.41, 0.49), "y": (0.11, 1.54, 1.12), "z": (2.05, 3.41, 0.71),
                       "combined": (2.06, 4.00, 1.41), "time": 2.74, "under_4mm": None},
    "with disturbance": {"x": (-0.08, 2.29, 1.14), "y": (0.24, 2.71, 1.17), "z": (2.31, 3.89, 0.97),
                         "combined": (2.33, 5.27, 1.92), "time": 3.82, "under_4mm": 0.80},
}
PAPER_TIMES = {"traditional": 4.52, "continuous": 2.56}
PAPER_SINGULAR = {"final_mm": (-1.44, -0.38, 59.61), "error_mm": 1.53, "drift_rad": (0.0859, -0.0345, -0.1052)}


def _variants_figure(runs: dict[str, SimRun], path: Path) -> Path:
    fig = Figure(figsize=(7, 3.5))
    ax = fig.subplots()
    for method, run in runs.items():
        tel = run.record.telemetry
        t = np.array([x.t_s for x in tel]) - tel[0].t_s
        ax.plot(t, np.array([x.v_cam_cmd_m_s[2] for x in tel]) * 1e3,
                label=f"{method} ({run.summary.motion_time_s:.2f} s)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("v_z (mm/s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("paper-nonsingular: approach speed of the three variants (cf. paper Fig. 10)")
    return save_figure(fig, path, dpi=80)


def _stats(rows: list[dict]) -> dict[str, Any]:
    def col(key: str) -> np.ndarray:
        return np.array([float(r[key]) for r in rows])

    out: dict[str, Any] = {axis: (float(col(f"error_{axis}_mm").mean()), float(np.abs(col(f"error_{axis}_mm")).max()),
                  float(col(f"error_{axis}_mm").var())) for axis in ("x", "y", "z")}
    e = col("error_mm")
    out["combined"] = (float(e.mean()), float(e.max()), float(e.var()))
    out["time"] = float(col("motion_time_s").mean())
    out["under_4mm"] = float(np.mean(e < 4.0))
    out["success"] = float(np.mean([r["success"] == "True" for r in rows]))
    return out


def _fmt(triple: Any) -> str:
    return " / ".join(f"{v:.2f}" for v in triple)


def _table1(ours: dict[str, dict], improved: dict[str, dict], trials: int) -> str:
    lines = [f"| | paper, no disturbance | ours ({trials}) | defaults ({trials}) | paper, with disturbance | "
             f"ours ({trials}) | defaults ({trials}) |", "| --- | --- | --- | --- | --- | --- | --- |"]
    a, b = ours["no disturbance"], ours["with disturbance"]
    ia, ib = improved["no disturbance"], improved["with disturbance"]
    pa, pb = PAPER_TABLE["no disturbance"], PAPER_TABLE["with disturbance"]
    for key, label in (("x", "X error mean / max / var (mm)"), ("y", "Y error"), ("z", "Z error"), ("combined", "combined")):
        lines.append(f"| {label} | {_fmt(pa[key])} | {_fmt(a[key])} | {_fmt(ia[key])} | {_fmt(pb[key])} | {_fmt(b[key])} "
                     f"| {_fmt(ib[key])} |")
    lines.append(f"| mean motion time (s) | {pa['time']:.2f} | {a['time']:.2f} | {ia['time']:.2f} | {pb['time']:.2f} | "
                 f"{b['time']:.2f} | {ib['time']:.2f} |")
    lines.append(f"| share under 4 mm | - | {a['under_4mm']:.0%} | {ia['under_4mm']:.0%} | {pb['under_4mm']:.0%} | "
                 f"{b['under_4mm']:.0%} | {ib['under_4mm']:.0%} |")
    lines.append(f"| success (reached, error < 5 mm) | - | {a['success']:.0%} | {ia['success']:.0%} | - | "
                 f"{b['success']:.0%} | {ib['success']:.0%} |")
    return "\n".join(lines)


def run_paper_experiments(out_dir: Path, trials: int = 20, workers: int = 2, seed: int = 0,
                          arm_name: str = DEFAULT_ARM) -> Path:
    """Run everything on ``arm_name`` (the paper's JAKA Zu 3 by default) and write ``report.md`` (with its
    PNGs and ``results.json``) into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    arm = load_arm(arm_name)
    variants = {m: run_sim(arm, paper_method(from_dict({"control": {"method": m}})), "paper-nonsingular", seed)
                for m in METHODS}
    _variants_figure(variants, out_dir / "fig10_variants_vz.png")
    defaults = run_sim(arm, from_dict({}), "paper-nonsingular", seed).summary
    tables, improved = {}, {}
    for label, scenario in (("no disturbance", "paper-nonsingular"), ("with disturbance", "disturbed")):
        spec = CampaignSpec(scenario, "continuous", trials, seed, "mujoco", PAPER_METHOD, arm_name)
        tables[label] = _stats(run_campaign(spec, out_dir / f"campaign-{scenario}", workers).rows)
        spec = CampaignSpec(scenario, "continuous", trials, seed, "mujoco", arm=arm_name)
        improved[label] = _stats(run_campaign(spec, out_dir / f"campaign-{scenario}-defaults", workers).rows)
    singular_dir = out_dir / "singular"
    singular = run_sim(arm, paper_method(from_dict({})), "paper-singular", seed, singular_dir)
    for name in ("fig07_path.png", "fig08_image_error.png", "fig09_depth.png", "fig10_vz.png"):
        (singular_dir / name).unlink()  # the report shows the singular-value and joint-speed figures
    s = singular.summary
    sigma = np.array([x.sigma_min for x in singular.record.telemetry])
    t = np.array([x.t_s for x in singular.record.telemetry])
    inside = t[sigma < 0.30]
    region = (f"is below w0 = 0.30 from {inside[0]:.2f} s to {inside[-1]:.2f} s of a" if inside.size else
              "stays above w0 = 0.30 (no singular region on this arm's path) over a")
    results = {"variants": {m: r.summary.as_dict() for m, r in variants.items()}, "table1": tables,
               "defaults": {"continuous": defaults.as_dict(), "table1": improved},
               "singular": s.as_dict() | {"singular_from_s": float(inside[0]) if inside.size else None,
                                          "singular_to_s": float(inside[-1]) if inside.size else None}}
    (out_dir / "results.json").write_text(json.dumps(results, indent=1))
    cont, trad = variants["continuous"].summary, variants["traditional"].summary
    saving = 1.0 - cont.motion_time_s / trad.motion_time_s
    report = f"""# The paper's experiments, reproduced in simulation

MuJoCo engine, {arm.name}, rendered 640 x 480 camera, colour detector + HSV segmentation +
robust circle fit, rangefinder laser. Seed {seed}; Table 1 from {trials} randomised trials each
(fruit radius around 47 mm, fruit place around the start, leaves, light; with disturbance also
two slow pushes on the fruit). Regenerate with `fruitservo experiment paper --trials {trials}{'' if arm_name == DEFAULT_ARM else f' --arm {arm_name}'}`.

## 1. The three variants (paper Fig. 10)

| variant | ours: motion time (s) | alignment + approach (s) | final error (mm) | paper (s) |
| --- | --- | --- | --- | --- |
""" + "\n".join(
        f"| {m} | {r.summary.motion_time_s:.2f} | {r.summary.alignment_time_s:.2f} + {r.summary.approach_time_s:.2f} | "
        f"{r.summary.error_mm:.2f} | {PAPER_TIMES.get(m, '-')} |" for m, r in variants.items()) + f"""
| continuous, the servo's defaults | {defaults.motion_time_s:.2f} | {defaults.alignment_time_s:.2f} + \
{defaults.approach_time_s:.2f} | {defaults.error_mm:.2f} | - |

The continuous variant takes {saving:.1%} less time than the traditional one (paper: 43.36 %).

![v_z of the three variants](fig10_variants_vz.png)

## 2. Positioning error (paper Table 1)

Each cell: mean / maximum absolute value / variance, mm.

{_table1(tables, improved, trials)}

"ours" is the paper's method; "defaults" the servo as it ships, on the same seeds.

## 3. The singular path (paper Figs. 11-13)

On the JAKA Zu 3 the servo path crosses the wrist singularity (q5 through 0); another arm starts with
its camera in the same place. The smallest singular value (mm units) {region}
{s.motion_time_s:.2f} s motion and falls to {s.min_sigma:.4f}; the damping rises to lambda0 (1 - s/w0). Peak joint speed
{s.peak_joint_speed_rad_s:.3f} rad/s (limits {min(arm.limits.qd_max_rad_s):.2f}-{max(arm.limits.qd_max_rad_s):.2f} rad/s).

| | ours | paper |
| --- | --- | --- |
| final position (mm) | ({s.final_x_mm:.2f}, {s.final_y_mm:.2f}, {s.final_z_mm:.2f}) | {PAPER_SINGULAR['final_mm']} |
| error (mm) | {s.error_mm:.2f} | {PAPER_SINGULAR['error_mm']} |
| RPY drift (rad) | ({s.drift_roll_rad:.4f}, {s.drift_pitch_rad:.4f}, {s.drift_yaw_rad:.4f}) | {PAPER_SINGULAR['drift_rad']} |

![smallest singular value](singular/fig13_singular_value.png)

![joint speeds](singular/fig12_joint_speed.png)

## Where our figures differ from the paper's, and why

- Start pose: the paper gives none. Ours puts the fruit at (50, -37, 340) mm in the camera frame
  from a pose far from singularities; times depend on that start.
- Z error: the servo turns the laser's surface distance into the centre depth with the mean radius
  r_a, so a fruit a few mm larger or smaller than 47 mm shifts the final depth by about the same
  amount; the paper's Z bias (2.05 mm) is of that kind. Our spread in Z follows the radius spread
  we draw (2 mm standard deviation).
- Disturbance: ours are two slow pushes of 0.1-0.25 N on the fruit (a few mm of displacement); the
  paper's were by hand, of unknown size.
- The singular path: our path is one we designed to cross the wrist singularity; the paper's
  path and its larger RPY drift come from a start it does not give.
"""
    (out_dir / "report.md").write_text(report)
    return out_dir / "report.md"
