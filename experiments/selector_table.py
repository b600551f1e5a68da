#!/usr/bin/env python
"""The accuracy-speed table of docs/selector.md from evaluation runs and one benchmark JSON.

    python experiments/selector_table.py --bench bench.json RUN_DIR [RUN_DIR ...]

Each RUN_DIR holds ``eval/evaluation.json`` (``mucaslam evaluate``) and ``model.onnx`` (``mucaslam export``);
the benchmark JSON must come from ``mucaslam bench --models RUN_DIR/model.onnx ...`` so that the same
model files were timed (rows are matched by the ``<run>/model.onnx`` prefix of the method name).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--bench", type=Path, required=True)
    parser.add_argument("--sequence", default=None, help="switch-to-best sequence (default: the first evaluated)")
    args = parser.parse_args(argv)
    bench = json.loads(args.bench.read_text())["methods"]
    orb = next(v for k, v in bench.items() if k.startswith("ORB"))
    print(f"ORB extract+match+F-RANSAC, 6 frames: {orb['median_ms']:.1f} ms median\n")
    print("| run | preset / head | input | accuracy | F1 | ROC-AUC | Spearman (net / FAST / grad) "
          "| % of oracle (net / FAST / grad) | ms / 6 frames | x faster than ORB |")
    print("|---|---|---|---:|---:|---:|---|---|---:|---:|")
    for run in args.runs:
        ev = json.loads((run / "eval" / "evaluation.json").read_text())
        seq = args.sequence or ev["sequences"][0]
        sw = ev["switch"][seq]
        rk = ev["ranking"]
        head = ev.get("training", {}).get("head") or json.loads((run / "model.json").read_text())["head"]
        timing = next((v for k, v in bench.items() if k.startswith(f"{run.name}/model.onnx")), None)
        ms = f"{timing['median_ms']:.2f}" if timing else "-"
        ratio = f"{timing['ratio_to_orb']:.1f}" if timing else "-"
        m = ev["table1"]["mean"]
        print(f"| {run.name} | {ev['preset']} / {head} | {ev['input']} | {m['accuracy']:.3f} | {m['f1']:.3f} | "
              f"{m['roc_auc']:.3f} | {rk['network']['spearman']:.3f} / {rk['fast']['spearman']:.3f} / "
              f"{rk['gradient']['spearman']:.3f} | {sw['network']['pct_of_oracle']:.1f} / "
              f"{sw['fast']['pct_of_oracle']:.1f} / {sw['gradient']['pct_of_oracle']:.1f} | {ms} | {ratio} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
