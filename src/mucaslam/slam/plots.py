"""Plots of SLAM runs (matplotlib, Agg): trajectory against ground truth, tracking state over time."""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.plotting import pyplot
from mucaslam.slam.evaluation import StreamRow

STATE_CODES = {
    "OK": 3,
    "OK_KLT": 3,
    "RECENTLY_LOST": 2,
    "LOST": 1,
    "NOT_INITIALIZED": 0,
    "NO_IMAGES_YET": 0,
    "SYSTEM_NOT_READY": 0,
    "NOT_FED": -1,
    "CRASHED": -2,
}
STATE_NAMES = {3: "tracking", 2: "recently lost", 1: "lost", 0: "not initialised", -1: "not fed", -2: "crashed"}
STATE_COLOURS = {3: "#2ca02c", 2: "#ffbf00", 1: "#d62728", 0: "#7f7f7f", -1: "#ffffff", -2: "#000000"}


def read_frames_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def state_strip(ax, states_by_stream: Mapping[str, Sequence[str]], seconds: NDArray[np.float64]) -> None:  # type: ignore[no-untyped-def]
    """One coloured row per stream: green tracking, amber recently lost, red lost, grey not initialised."""
    from matplotlib.colors import ListedColormap

    codes = sorted(STATE_COLOURS)
    cmap = ListedColormap([STATE_COLOURS[c] for c in codes])
    grid = np.array([[codes.index(STATE_CODES.get(s, 0)) for s in states] for states in states_by_stream.values()])
    extent = (float(seconds[0]), float(seconds[-1]) if len(seconds) > 1 else 1.0, len(grid) - 0.5, -0.5)
    ax.imshow(grid, aspect="auto", cmap=cmap, vmin=-0.5, vmax=len(codes) - 0.5, interpolation="nearest", extent=extent)
    ax.set_yticks(range(len(grid)), list(states_by_stream))
    ax.set_xlabel("time [s]")
    from matplotlib.patches import Patch

    ax.legend(
        handles=[Patch(color=STATE_COLOURS[c], label=STATE_NAMES[c]) for c in (3, 2, 1, 0)],
        loc="center left",
        bbox_to_anchor=(1.01, 0.5),
        ncol=1,
        fontsize=8,
        frameon=False,
    )


def plot_stream(
    folder: Path,
    streams: Mapping[str, Sequence[StreamRow]],
    ground_truth: tuple[NDArray[np.int64], NDArray[np.float64]] | None,
    label: str,
) -> None:
    """``tracking.png`` (state over time) and, with ground truth, ``trajectory.png`` in ``folder``."""
    plt = pyplot()
    first = next(iter(streams.values()))
    t0 = first[0].result.timestamp_ns if first else 0
    seconds = np.array([(r.result.timestamp_ns - t0) / 1e9 for r in first])
    fig, ax = plt.subplots(figsize=(10, 1.4 + 0.3 * len(streams)))
    state_strip(
        ax, {(label if k == "stream" else k): [r.result.state for r in rows] for k, rows in streams.items()}, seconds
    )
    ax.set_title(f"ORB-SLAM3 tracking state: {label}")
    fig.tight_layout()
    fig.savefig(Path(folder) / "tracking.png", dpi=90)
    plt.close(fig)
    if ground_truth is None:
        return
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(ground_truth[1][:, 0, 3], ground_truth[1][:, 1, 3], color="k", lw=1, label="ground truth")
    for key in streams:
        name = "stream" if key == "stream" else key
        rows = read_frames_csv(Path(folder) / f"frames_{name}.csv")
        xy = np.array([[float(r["x"]), float(r["y"])] if r["x"] else [np.nan, np.nan] for r in rows])
        ax.plot(xy[:, 0], xy[:, 1], ".", ms=2, label=label if key == "stream" else key)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{label}: Sim(3)-aligned per map segment")
    ax.legend(fontsize=8, markerscale=4)
    fig.tight_layout()
    fig.savefig(Path(folder) / "trajectory.png", dpi=90)
    plt.close(fig)


def plot_comparison(summary: Mapping[str, dict], out: Path, runs_dir: Path) -> Path:  # type: ignore[type-arg]
    """One strip per run (tracking state over time), read back from each run's ``frames_*.csv``."""
    plt = pyplot()
    states: dict[str, list[str]] = {}
    seconds = np.zeros(1)
    for label in summary:
        for path in sorted((Path(runs_dir) / label).glob("frames_*.csv")):
            rows = read_frames_csv(path)
            key = label if path.stem == "frames_stream" else f"{label}:{path.stem[7:]}"
            states[key] = [r["state"] for r in rows]
            if len(rows) > len(seconds):
                t = np.array([int(r["timestamp_ns"]) for r in rows])
                seconds = (t - t[0]) / 1e9
    n = max(len(s) for s in states.values()) if states else 0
    states = {k: v + ["NOT_FED"] * (n - len(v)) for k, v in states.items()}
    fig, ax = plt.subplots(figsize=(11, 1.4 + 0.3 * len(states)))
    state_strip(ax, states, seconds[:n] if n else seconds)
    ax.set_title("ORB-SLAM3 tracking state per stream")
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return Path(out)
