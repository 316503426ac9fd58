"""Figure-style plots of a lockstep run (the paper's Figs. 11-22): path, errors, distance, actuators.

Written with matplotlib's Agg backend (no display); one PNG per figure into a directory.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controller.offline.run_log import RunLog
from rigsim.config import RigConfig

NO_HAND_M = 10.0  # a distance beyond this [m] is "no hand" (the avoidance's far value), not a point


def distances_for_plot(d: np.ndarray) -> np.ndarray:
    """``d`` [m] with "no hand" (beyond NO_HAND_M, or not finite) as NaN: a gap in the line, so
    that the far value does not flatten the centimetres that matter."""
    d = np.asarray(d, dtype=float)
    return np.where(np.isfinite(d) & (d < NO_HAND_M), d, np.nan)


def write_plots(run: RunLog, cfg: RigConfig, out_dir: str | Path, title: str) -> list[Path]:
    """path.png, tracking_error.png, critical_distance.png, actuators.png, braking.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def save(fig, name: str) -> None:
        fig.suptitle(title)
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    # xy path: desired, measured, unavoided desired, hands
    fig, ax = plt.subplots(figsize=(6, 5))
    ax.plot(run.y_user[:, 0], run.y_user[:, 1], "k:", label="desired without avoidance")
    ax.plot(run.y_d[:, 0], run.y_d[:, 1], "b--", label="desired")
    if run.cam_ee.size:
        ax.plot(run.cam_ee[:, 0], run.cam_ee[:, 1], "r-", lw=0.8, label="measured (camera)")
    for i in range(run.hands.shape[1]):
        ax.plot(run.hands[:, i, 0], run.hands[:, i, 1], "g-", lw=0.8)
        ax.plot(run.hands[-1, i, 0], run.hands[-1, i, 1], "go", label="hand" if i == 0 else None)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.axis("equal")
    ax.legend(fontsize=8)
    save(fig, "path.png")

    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(run.cam_t, 1e3 * run.cam_err, "r-", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("EE position error [mm]")
    save(fig, "tracking_error.png")

    fig, ax = plt.subplots(figsize=(7, 3.5))
    d_crit, d_true = distances_for_plot(run.d_crit), distances_for_plot(run.d_true)
    if np.any(np.isfinite(d_crit)):
        ax.plot(run.t, d_crit, "b-", label="critical distance (model)")
        ax.plot(run.t, d_true, "r-", lw=0.8, label="clearance of the rig's link 3")
        ax.axhline(cfg.control_points.collision_radius_m, color="k", ls=":", label="collision radius")
        ax.legend(fontsize=8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance [m]")
    save(fig, "critical_distance.png")

    act = cfg.actuators
    limits = act.ranges
    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for k, (ax, name, unit) in enumerate(zip(axes, ("a", "b", "gamma"), ("m", "m", "rad"), strict=True)):
        ax.plot(run.t, run.q_a_d[:, k], "b--", label="desired")
        ax.plot(run.t, run.q_a_meas[:, k], "r-", lw=0.8, label="measured")
        for s in (-1, 1):
            ax.axhline(s * limits[k], color="k", ls=":")
        ax.set_ylabel(f"{name} [{unit}]")
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    save(fig, "actuators.png")

    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(run.t, run.b_pi, "k-", label="b_Pi")
    for k, name in enumerate(("a", "b", "gamma")):
        ax.plot(run.t, run.braking[:, k], lw=0.8, label=f"f_{name}")
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("braking factor")
    ax.legend(fontsize=8)
    save(fig, "braking.png")
    return written
