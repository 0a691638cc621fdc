"""Plots (PNG, matplotlib, no display needed): trajectories of truth / SPP / GNSS-IMU / fused
over each other (the paper's Figure 4), horizontal error over time, error CDF, and the
deviation between satellite positioning and aligned VO (Figure 2)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from givnav.evaluation.metrics import attitude_errors, enu_errors
from givnav.trajectory import Trajectory

STYLE = {"truth": ("k", 1.8), "spp": ("tab:red", 0.8), "gnss_imu": ("tab:blue", 1.0), "vo": ("tab:olive", 0.8),
         "fused": ("tab:green", 1.4), "fused_vo_velocity": ("tab:orange", 1.0), "fused_smoothed": ("tab:purple", 1.0),
         "gnss_imu_smoothed": ("tab:cyan", 0.8)}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_trajectories(trajs: dict, truth: Trajectory | None, path, title: str = "") -> Path:
    """East/north of each trajectory in ENU about the truth's (or the first one's) start."""
    plt = _plt()
    ref = tuple((truth if truth is not None else next(iter(trajs.values()))).to_llh().pos[0])
    fig, ax = plt.subplots(figsize=(7, 6))
    items = ([("truth", truth)] if truth is not None else []) + list(trajs.items())
    for name, tr in items:
        e = tr.to_enu(ref).pos
        c, lw = STYLE.get(name, (None, 1.0))
        if name == "spp":  # scattered fixes behind the lines, so they hide none of them
            ax.plot(e[:, 0], e[:, 1], color=c, lw=0, label=name, marker=".", ms=2, alpha=0.45, zorder=1)
        else:
            ax.plot(e[:, 0], e[:, 1], color=c, lw=lw, label=name, zorder=3 if name == "truth" else 2)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title or "Trajectories (ENU)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_errors(trajs: dict, truth: Trajectory, path_time, path_cdf, title: str = "") -> tuple:
    """Horizontal error against time, and its empirical CDF, for each trajectory."""
    plt = _plt()
    f1, a1 = plt.subplots(figsize=(8, 3.5))
    f2, a2 = plt.subplots(figsize=(5, 4))
    t0 = truth.t[0]
    for name, tr in trajs.items():
        t, err = enu_errors(tr, truth)
        h = np.hypot(err[:, 0], err[:, 1])
        c, lw = STYLE.get(name, (None, 1.0))
        a1.plot(t - t0, h, color=c, lw=lw, label=name)
        hs = np.sort(h)
        a2.plot(hs, np.arange(1, hs.size + 1) / hs.size, color=c, lw=lw, label=name)
    a1.set_xlabel("time since start [s]")
    a1.set_ylabel("horizontal error [m]")
    a1.grid(alpha=0.3)
    a1.legend(ncol=4, fontsize=8)
    a1.set_title(title or "Horizontal error")
    a2.set_xlabel("horizontal error [m]")
    a2.set_ylabel("fraction of epochs")
    a2.grid(alpha=0.3)
    a2.legend(fontsize=8)
    a2.set_title((title or "Horizontal error") + ": CDF")
    for f, p in ((f1, path_time), (f2, path_cdf)):
        f.tight_layout()
        f.savefig(p, dpi=110)
        plt.close(f)
    return Path(path_time), Path(path_cdf)


def plot_attitude_errors(trajs: dict, truth: Trajectory, path, title: str = "") -> Path:
    """Roll, pitch and yaw error [deg] against time for each trajectory (`attitude_errors`),
    one panel each: a heading that runs away while the position holds shows here first."""
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
    t0 = truth.t[0]
    for name, tr in trajs.items():
        t, err = attitude_errors(tr, truth)
        c, lw = STYLE.get(name, (None, 1.0))
        for i, ax in enumerate(axes):
            ax.plot(t - t0, np.degrees(err[:, i]), color=c, lw=lw, label=name)
    for ax, axis in zip(axes, ("roll", "pitch", "yaw")):
        ax.set_ylabel(f"{axis} error [deg]")
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=3, fontsize=8)
    axes[0].set_title(title or "Attitude error")
    axes[-1].set_xlabel("time since start [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_alignment(alignment, path, title: str = "") -> Path:
    """The paper's Figure 2: east/north deviation between the reference fixes and aligned VO."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.5))
    t = alignment.t - alignment.t[0]
    d = alignment.deviation_enu
    ax.plot(t, d[:, 0], label="east", lw=0.9)
    ax.plot(t, d[:, 1], label="north", lw=0.9)
    out = ~alignment.used
    if out.any():
        ax.plot(t[out], np.hypot(d[out, 0], d[out, 1]), "rx", label="trimmed fixes")
    ax.set_xlabel("time since start [s]")
    ax.set_ylabel("reference − aligned VO [m]")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title or f"Deviation between reference and VO ({alignment.mode})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
