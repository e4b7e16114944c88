"""PNG plots of scenario series (matplotlib, headless Agg backend)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_series(
    out_dir: Path,
    filename: str,
    t_s: np.ndarray,
    panels: Sequence[tuple[str, dict[str, np.ndarray]]],
    title: str = "",
) -> Path:
    """One figure, one panel per (ylabel, {label: series}) entry, shared time axis."""
    plt = _pyplot()
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.4 * len(panels)), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, (ylabel, lines) in zip(axes, panels, strict=True):
        for label, y in lines.items():
            style = "--" if label.endswith("ref") else "-"
            ax.plot(t_s, y, style, label=label, lw=1.2)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = out_dir / filename
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_path_3d(
    out_dir: Path,
    filename: str,
    paths_ned_m: dict[str, np.ndarray],
    title: str = "",
) -> Path:
    """3D paths (N, 3) in NED, drawn with altitude up."""
    plt = _pyplot()
    out_dir.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for label, p in paths_ned_m.items():
        style = "--" if label.endswith("ref") else "-"
        ax.plot(p[:, 1], p[:, 0], -p[:, 2], style, label=label, lw=1.2)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_zlabel("altitude [m]")
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    path = out_dir / filename
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
