"""Figures of one trial (matplotlib to files; nothing is shown on screen), after the paper's Figs. 7-13."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from matplotlib.axes import Axes
from matplotlib.figure import Figure  # figures drawn off screen, without pyplot: no GUI backend is chosen
import numpy as np

from fruitservo.loop import TrialRecord

Panel = Callable[[Axes, TrialRecord, np.ndarray], None]


def _times(record: TrialRecord) -> np.ndarray:
    return np.array([x.t_s for x in record.telemetry]) - record.telemetry[0].t_s


def image_error_panel(ax: Axes, record: TrialRecord, t: np.ndarray) -> None:
    """du and dv against time (paper Fig. 8)."""
    ax.plot(t, [x.du_px for x in record.telemetry], label="du")
    ax.plot(t, [x.dv_px for x in record.telemetry], label="dv")
    ax.set_ylabel("image error (px)")


def depth_panel(ax: Axes, record: TrialRecord, t: np.ndarray) -> None:
    """Radius depth, filtered laser depth and the truth (paper Fig. 9)."""
    tel = record.telemetry
    ax.plot(t, np.array([x.z_radius_m for x in tel]) * 1e3, label="radius depth (eq. 7)")
    ax.plot(t, np.array([x.z_laser_m for x in tel]) * 1e3, label="laser, Kalman-filtered")
    ax.plot(t, np.array([f[2] for f in record.fruit_cam_m]) * 1e3, "k:", label="ground truth")
    ax.set_ylabel("depth z_c (mm)")


def vz_panel(ax: Axes, record: TrialRecord, t: np.ndarray) -> None:
    """Commanded approach speed with its two sources (paper Fig. 10)."""
    tel = record.telemetry
    ax.plot(t, np.array([x.v_cam_cmd_m_s[2] for x in tel]) * 1e3, label="commanded")
    ax.plot(t, np.array([x.v_z_radius_m_s for x in tel]) * 1e3, "--", label="v_z1 (radius)")
    ax.plot(t, np.array([x.v_z_laser_m_s for x in tel]) * 1e3, "--", label="v_z2 (laser)")
    ax.set_ylabel("v_z (mm/s)")


def joint_speed_panel(ax: Axes, record: TrialRecord, t: np.ndarray) -> None:
    """Joint velocity commands (paper Fig. 12)."""
    qd = np.array([x.qd_rad_s for x in record.telemetry])
    for j in range(qd.shape[1]):
        ax.plot(t, qd[:, j], label=f"joint {j + 1}")
    ax.set_ylabel("joint speed (rad/s)")


def singularity_panel(ax: Axes, record: TrialRecord, t: np.ndarray) -> None:
    """Smallest singular value and the damping it calls for (paper Figs. 11, 13)."""
    tel = record.telemetry
    ax.plot(t, [x.sigma_min for x in tel], label="smallest singular value")
    ax.plot(t, [x.lam for x in tel], label="damping lambda")
    ax.set_ylabel("Jacobian (mm units)")


def _figure(record: TrialRecord, panels: list[Panel], path: str | Path, title: str, height: float) -> Path:
    t = _times(record)
    fig = Figure(figsize=(8, height))
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)
    for ax, panel in zip(axes[:, 0], panels):
        panel(ax, record, t)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[-1, 0].set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def save_figure(fig: Figure, path: str | Path, dpi: int = 90) -> Path:
    """Lay out and write a figure."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    return Path(path)


def plot_trial(record: TrialRecord, path: str | Path, title: str = "") -> Path:
    """Image errors, depths, v_z and joint velocities against time in one figure."""
    return _figure(record, [image_error_panel, depth_panel, vz_panel, joint_speed_panel], path, title, 10)


def plot_path(record: TrialRecord, path: str | Path, title: str = "") -> Path:
    """The camera's path in the base frame, from start to rest (paper Fig. 7)."""
    p = np.array([T[:3, 3] for T in record.T_world_cam]) * 1e3
    fig = Figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    ax.plot(p[:, 0], p[:, 1], p[:, 2], label="camera")
    ax.scatter(*p[0], color="g", label="start")
    ax.scatter(*p[-1], color="r", label="end")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.legend(fontsize=7)
    if title:
        ax.set_title(title)
    return save_figure(fig, path)


def write_figures(record: TrialRecord, out_dir: Path, title: str) -> list[Path]:
    """One file per paper figure: path, image errors, depths, v_z, joint speeds, singular values."""
    figures = [plot_path(record, out_dir / "fig07_path.png", title)]
    for name, panel in (("fig08_image_error", image_error_panel), ("fig09_depth", depth_panel), ("fig10_vz", vz_panel),
                        ("fig12_joint_speed", joint_speed_panel), ("fig13_singular_value", singularity_panel)):
        figures.append(_figure(record, [panel], out_dir / f"{name}.png", title, 3.2))
    return figures
