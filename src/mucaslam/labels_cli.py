"""``mucaslam label DATASET``: count good ORB features per frame into a labels Parquet file."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mucaslam.config import add_arguments, from_namespace
from mucaslam.labels import LabelConfig, labels_config, read_labels, run
from mucaslam.sources.options import SourceConfig

if TYPE_CHECKING:
    import pandas as pd

log = logging.getLogger(__name__)

PERCENTILES = (5, 25, 50, 75, 95)


def percentile_lines(df: pd.DataFrame, threshold: int) -> list[str]:
    """Per camera: labelled frames, ``n_good`` percentiles and the share at or above ``threshold``."""
    lab = df[df["n_good"] >= 0]
    head = " ".join(f"p{p:<4d}" for p in PERCENTILES)
    lines = [f"{'camera':<12s} {'frames':>7s}  {head} >={threshold}"]
    groups = [(str(c), g["n_good"].to_numpy()) for c, g in lab.groupby("camera", sort=True)]
    groups.append(("all", lab["n_good"].to_numpy()))
    for cam, good in groups:
        if len(good) == 0:
            lines.append(f"{cam:<12s} {0:>7d}  (no labelled frames)")
            continue
        pct = " ".join(f"{int(v):<5d}" for v in np.percentile(good, PERCENTILES))
        lines.append(f"{cam:<12s} {len(good):>7d}  {pct} {100 * float(np.mean(good >= threshold)):.0f}%")
    return lines


def suggest_threshold(df: pd.DataFrame) -> int | None:
    """The median ``n_good`` of all labelled frames: splits them into two equal classes (None if none)."""
    good = df.loc[df["n_good"] >= 0, "n_good"].to_numpy()
    return int(np.median(good)) if len(good) else None


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset folder (or bag / EuRoC / video source)")
    parser.add_argument("-o", "--out", type=Path, default=None, help="labels file (default: DATASET/labels.parquet)")
    parser.add_argument(
        "--suggest-threshold", action="store_true",
        help="print n_good percentiles per camera and suggest a class threshold (the median)",
    )
    parser.add_argument("--plot", type=Path, default=None, metavar="DIR",
                        help="write the good-feature histogram and per-camera curves as PNGs into DIR")
    parser.add_argument("--overwrite", action="store_true", help="relabel even if OUT exists with another config")
    add_arguments(parser, SourceConfig)
    add_arguments(parser, LabelConfig)


def cli(args: argparse.Namespace) -> int:
    config = from_namespace(LabelConfig, args)
    source = from_namespace(SourceConfig, args)
    path = run(config, args.dataset, args.out, source=source, overwrite=args.overwrite)
    print(f"labels: {path}")
    if args.suggest_threshold or args.plot:
        df = read_labels(path)
        threshold = labels_config(path).threshold
        if args.suggest_threshold:
            for line in percentile_lines(df, threshold):
                print(line)
            suggestion = suggest_threshold(df)
            if suggestion is None:
                print("no labelled frames: no threshold to suggest")
            else:
                print(f"suggested threshold: {suggestion} (median n_good; balanced classes). Paper: 350; "
                      f"current: {threshold}. Use it with --threshold {suggestion}")
        if args.plot:
            from mucaslam.labels_plot import plot_curves, plot_histogram

            written = [plot_histogram(df, threshold, args.plot / "labels_histogram.png")]
            written += plot_curves(df, threshold, args.plot)
            for p in written:
                print(f"plot: {p}")
    return 0
