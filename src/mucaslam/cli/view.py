"""``mucaslam view``: parses its options and calls :mod:`mucaslam.view.stage`."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from mucaslam.core.config import add_arguments, add_out_argument, from_namespace
from mucaslam.labels import labels_file
from mucaslam.sources.options import add_source_arguments, source_from_args
from mucaslam.view.stage import ViewConfig, run

DEFAULT_LABELS = "DATASET/labels.parquet"  # shown in --help; the file is labels_file(DATASET)


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset folder, bag or videos")
    add_out_argument(parser, None, "Rerun recording to write (.rrd)", aliases=("--output",))
    parser.add_argument("--labels", nargs="?", const=DEFAULT_LABELS, default=None, metavar="FILE",
                        help="log good features from this labels Parquet (no value: the one `label DATASET` wrote)")
    add_arguments(parser, ViewConfig, skip=("dataset", "out", "labels"))
    add_source_arguments(parser)


def cli(args: argparse.Namespace) -> int:
    labels = None
    if args.labels is not None:
        labels = labels_file(args.dataset) if args.labels == DEFAULT_LABELS else Path(args.labels)
    source, sync = source_from_args(args)
    config = from_namespace(ViewConfig, args, dataset=args.dataset, out=args.out, labels=labels, source=source,
                            sync=sync)
    out = run(config)
    print(out)
    if config.serve:  # the web viewer lives in this process: keep it up until Ctrl-C
        print("serving the recording at http://localhost:9090 (Ctrl-C to stop)")
        while True:
            time.sleep(3600)
    return 0
