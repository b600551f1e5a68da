"""``mucaslam label DATASET``: count good ORB features per frame into a labels Parquet file."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, add_out_argument, from_namespace
from mucaslam.labels import LabelConfig, LabelRun, labels_config, read_labels, run
from mucaslam.labels.summary import percentile_lines, suggest_threshold
from mucaslam.sources.options import SourceConfig


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset folder (or bag / EuRoC / video source)")
    add_out_argument(parser, None, "labels file (default: DATASET/labels.parquet; BAG.labels.parquet beside a bag)")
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
    path = run(LabelRun(dataset=args.dataset, out=args.out, labels=config, source=source, overwrite=args.overwrite))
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
            from mucaslam.labels.plots import plot_curves, plot_histogram

            written = [plot_histogram(df, threshold, args.plot / "labels_histogram.png")]
            written += plot_curves(df, threshold, args.plot)
            for p in written:
                print(f"plot: {p}")
    return 0
