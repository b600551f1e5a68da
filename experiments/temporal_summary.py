#!/usr/bin/env python
"""Turn ``experiments/temporal_loso.py`` runs with several seeds into the tables of docs/results/temporal.json
(``columns`` and ``rows`` of its leave-one-sequence-out tables).

    python experiments/temporal_summary.py loso_s0.json loso_s1.json loso_s2.json --out loso_tables.json

Each cell of a fitted variant is ``mean (min-max)`` over the seeds; the baselines do not depend on a seed.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

FIXED = ("fast-320", "gradient")  # and every row named "... default ...": none depends on a seed
FOLD_METRICS = (("pairwise", "pairwise ranking within the held-out sequence's sets", 3),
                ("pct_of_oracle", "switch-to-best % of oracle on the held-out sequence's sets", 1),
                ("spearman", "Spearman with n_good on the held-out sequence", 3))


def fixed(method: str) -> bool:
    return method in FIXED or "default" in method


def cell(values: list[float], digits: int, constant: bool) -> str:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if not len(v):
        return "–"
    if constant or len(v) == 1 or np.ptp(v) == 0:
        return f"{v.mean():.{digits}f}"
    return f"{v.mean():.{digits}f} ({v.min():.{digits}f}-{v.max():.{digits}f})"


def ordered(methods: list[str]) -> list[str]:
    """Baselines and shipped models first, then the fitted variants in the harness's order, then their
    history-removed rows (the JSON holds them sorted by name)."""
    from temporal_loso import VARIANTS

    rank = {name: k for k, name in enumerate(VARIANTS)}

    def key(m: str) -> tuple[int, int, str]:
        base = m.removesuffix(", history removed")
        return (0 if fixed(m) else 2 if base != m else 1, rank.get(base, len(rank)), m)

    return sorted(methods, key=key)


def tables(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per metric one table (a column per fold and the mean over folds), then the pooled real-sequence table."""
    folds = list(runs[0]["folds"])
    methods = ordered(list(runs[0]["pooled_out_of_fold"]))
    out = []
    for key, title, digits in FOLD_METRICS:
        rows = []
        for m in methods:
            rows.append([m, *(cell([r["folds"][f]["methods"][m][key] for r in runs], digits, fixed(m))
                              for f in folds),
                         cell([r["pooled_out_of_fold"][m][f"mean_{key}"] for r in runs], digits, fixed(m)),
                         *([cell([r["pooled_out_of_fold"][m][f"pooled_{key}"] for r in runs], digits, fixed(m))]
                           if key != "spearman" else [])])
        heads = [f"{f} ({runs[0]['folds'][f]['frames']} frames)" for f in folds]
        pooled = ["every fold's sets pooled"] if key != "spearman" else []
        out.append({"title": title, "columns": ["scorer", *heads, "mean over folds", *pooled], "rows": rows})
    rows = [[m, cell([r["pooled_out_of_fold"][m]["pairwise_across"] for r in runs], 3, fixed(m)),
             cell([r["pooled_out_of_fold"][m]["pct_of_oracle_rig"] for r in runs], 1, fixed(m))] for m in methods]
    out.append({"title": "across the real sequences (out-of-fold scores pooled)", "columns": [
        "scorer", "pairwise across sequences", "switch-to-best % of oracle (pseudo-rig)"], "rows": rows})
    return out


def summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """One row per scorer over the folds: the real folds' and the synthetic folds' means, across the real
    sequences, the mean over every fold and the pooled held-out sets (each cell mean (min-max) over seeds)."""
    folds = list(runs[0]["folds"])
    kinds = {k: [f for f in folds if runs[0]["folds"][f]["kind"] == k] for k in ("stream", "rig")}

    def over(m: str, kind: str, key: str) -> list[float]:
        return [float(np.mean([r["folds"][f]["methods"][m][key] for f in kinds[kind]])) for r in runs]

    def pooled(m: str, key: str) -> list[float]:
        return [r["pooled_out_of_fold"][m][key] for r in runs]

    rows = []
    for m in ordered(list(runs[0]["pooled_out_of_fold"])):
        c = fixed(m)
        rows.append([m, cell(over(m, "stream", "pairwise"), 3, c), cell(over(m, "stream", "pct_of_oracle"), 1, c),
                     cell(over(m, "stream", "spearman"), 3, c), cell(pooled(m, "pairwise_across"), 3, c),
                     cell(pooled(m, "pct_of_oracle_rig"), 1, c), cell(over(m, "rig", "pairwise"), 3, c),
                     cell(over(m, "rig", "pct_of_oracle"), 1, c), cell(pooled(m, "mean_pct_of_oracle"), 1, c),
                     cell(pooled(m, "pooled_pct_of_oracle"), 1, c)])
    return {"title": "summary over the folds", "columns": [
        "scorer", f"real folds ({len(kinds['stream'])}): pairwise within", "real folds: % of oracle",
        "real folds: Spearman", "real, across sequences: pairwise", "real, pseudo-rig: % of oracle",
        f"synthetic folds ({len(kinds['rig'])}): pairwise", "synthetic folds: % of oracle",
        "all folds: mean % of oracle", "all folds' sets pooled: % of oracle"], "rows": rows}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    runs = [json.loads(p.read_text()) for p in args.runs]
    made = [summary(runs), *tables(runs)]
    for t in made:
        print(t["title"])
        for row in t["rows"]:
            print("  " + " | ".join(row))
    args.out.write_text(json.dumps({"seeds": len(runs), "tables": made}, indent=1, ensure_ascii=False) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
