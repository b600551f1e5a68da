"""``mucaslam vocab``: parses its options and calls :mod:`mucaslam.slam.vocab_stage`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, add_out_argument, from_namespace
from mucaslam.core.errors import SlamError
from mucaslam.slam.vocab import load_vocabulary
from mucaslam.slam.vocab_stage import VocabConfig, run
from mucaslam.sources.options import add_source_arguments, source_from_args


def add_cli(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="vocab_command", metavar="SUBCOMMAND")
    build = sub.add_parser("build", help="build a DBoW2 text vocabulary from a dataset's frames")
    build.add_argument("dataset", type=Path, help="dataset (folder, EuRoC, bag, video)")
    add_out_argument(build, None, "output vocabulary (.txt)", required=True)
    build.add_argument("--overwrite", action="store_true", help="rebuild even when up to date")
    build.add_argument("--force", action="store_true", dest="overwrite", help=argparse.SUPPRESS)
    add_arguments(build, VocabConfig)
    add_source_arguments(build, sync=False)
    check = sub.add_parser("check", help="check a vocabulary file loads the way ORB-SLAM3 reads it")
    check.add_argument("vocabulary", type=Path)


def cli(args: argparse.Namespace) -> int:
    if args.vocab_command == "check":
        from mucaslam.slam.vocab import check_vocabulary_file

        problems = check_vocabulary_file(args.vocabulary)
        vocab = load_vocabulary(args.vocabulary)
        print(f"{args.vocabulary}: k={vocab.k} L={vocab.levels}, {vocab.n_words} words, {vocab.n_nodes} nodes")
        for p in problems:
            print(f"problem: {p}")
        return 1 if problems else 0
    if args.vocab_command != "build":
        raise SlamError("use 'mucaslam vocab build DATASET -o voc.txt' (or 'mucaslam vocab check voc.txt')")
    source, _ = source_from_args(args)
    config = from_namespace(VocabConfig, args, dataset=args.dataset, out=args.out, source=source,
                            overwrite=args.overwrite)
    out = run(config)
    print(f"vocabulary written to {out}")
    return 0
