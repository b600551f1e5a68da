"""Real-frame evaluation of selector models beside the baselines (:mod:`mucaslam.evaluation.real`).

Usage::

    python experiments/real_eval.py data/real --models default runs/x/model.onnx \
        [--unseen corridor_sparse tum_fr2_desk --unseen-tail 0.3] --json out.json

``--unseen``: evaluate only what a model trained with ``--real-sequences`` (the other sequences) and
``--real-tail`` did not see: these whole sequences plus the last ``--unseen-tail`` of the others.
Prints one line per scorer; ``--json`` writes the full result (docs/results/real.json is made from it).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

from mucaslam.evaluation.real import RealEvalConfig, run_evaluation
from mucaslam.labels.table import read_frame_table
from mucaslam.train.feature_data import concat_tables, split_tail


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("data", type=Path)
    parser.add_argument("--models", nargs="*", default=["default"])
    parser.add_argument("--unseen", nargs="*", default=None, help="whole sequences unseen in training")
    parser.add_argument("--unseen-tail", type=float, default=0.3)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    cfg = RealEvalConfig(dataset=args.data, models=tuple(args.models))
    table = None
    if args.unseen is not None:
        full = read_frame_table(args.data / "labels.parquet")
        others = [s for s in full.sequences() if s not in args.unseen]
        table = concat_tables(full.only(args.unseen), split_tail(full.only(others), args.unseen_tail)[1])
    result = run_evaluation(cfg, table)
    for name, m in result["methods"].items():
        print(f"{name:40s} spearman {m['spearman']:.3f} across {m['pairwise_across']:.3f} "
              f"within {m['pairwise_within']:.3f} rig {m['pct_of_oracle_rig']:.1f} within-sets "
              f"{m['pct_of_oracle_within']:.1f} | " + " ".join(
                  f"{s}:{v['spearman']:.2f}/{v['pairwise_within']:.2f}" for s, v in m["sources"].items()))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
