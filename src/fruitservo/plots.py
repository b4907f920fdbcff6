"""Figures of one trial (matplotlib, written to a file; nothing is shown on screen)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fruitservo.loop import TrialRecord  # noqa: E402


def plot_trial(record: TrialRecord, path: str | Path, title: str = "") -> Path:
    """Image errors, depths, v_z and joint velocities against time (paper Figs. 8-10)."""
    tel = record.telemetry
    t = np.array([x.t_s for x in tel]) - tel[0].t_s
    fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    ax = axes[0]
    ax.plot(t, [x.du_px for x in tel], label="du")
    ax.plot(t, [x.dv_px for x in tel], label="dv")
    ax.set_ylabel("image error (px)")
    ax = axes[1]
    ax.plot(t, np.array([x.z_radius_m for x in tel]) * 1e3, label="radius depth (eq. 7)")
    ax.plot(t, np.array([x.z_laser_m for x in tel]) * 1e3, label="laser, Kalman-filtered")
    ax.plot(t, np.array([f[2] for f in record.fruit_cam_m]) * 1e3, "k:", label="ground truth")
    ax.set_ylabel("depth z_c (mm)")
    ax = axes[2]
    ax.plot(t, np.array([x.v_cam_cmd_m_s[2] for x in tel]) * 1e3, label="commanded")
    ax.plot(t, np.array([x.v_z_radius_m_s for x in tel]) * 1e3, "--", label="v_z1 (radius)")
    ax.plot(t, np.array([x.v_z_laser_m_s for x in tel]) * 1e3, "--", label="v_z2 (laser)")
    ax.set_ylabel("v_z (mm/s)")
    ax = axes[3]
    qd = np.array([x.qd_rad_s for x in tel])
    for j in range(qd.shape[1]):
        ax.plot(t, qd[:, j], label=f"joint {j + 1}")
    ax.set_ylabel("joint speed (rad/s)")
    ax.set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
