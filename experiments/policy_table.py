#!/usr/bin/env python
"""Switch-to-best under each switching policy, from an evaluation's per-frame scores.

    python experiments/policy_table.py RUN_DIR/eval/frame_scores.parquet [--sequence seq1]

Frames are grouped into frame sets by timestamp (the synthetic rig is hardware-synchronised); a camera
without a labelled frame at a timestamp is missing. Prints chosen-stream good features, % of oracle and
switches per minute for argmax, hysteresis (a few settings) and the cheap scores under argmax.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from mucaslam.select.policy import PolicyConfig, PolicyKind, apply_policy, from_mask, make_policy, switch_stats


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("frame_scores", type=Path)
    parser.add_argument("--sequence", default=None)
    args = parser.parse_args(argv)
    df = pd.read_parquet(args.frame_scores)
    seq = args.sequence or sorted(df.sequence.unique())[0]
    df = df[df.sequence == seq]
    cams = tuple(sorted(df.camera.unique()))
    ts = np.sort(df.timestamp_ns.unique())
    grid = {m: df.pivot(index="timestamp_ns", columns="camera", values=m).reindex(index=ts, columns=list(cams))
            for m in ("network", "fast", "fast-fine", "gradient", "n_good") if m in df.columns}
    present = grid["n_good"].notna().to_numpy()
    n_good = grid["n_good"].to_numpy(dtype=np.float64)
    rows = [(m, PolicyConfig()) for m in ("network", "fast", "fast-fine", "gradient") if m in grid]
    for margin, confirm, dwell in ((0.05, 3, 5), (0.1, 3, 10), (0.2, 5, 20)):
        cfg = PolicyConfig(policy=PolicyKind.HYSTERESIS, margin=margin, confirm_frames=confirm, min_dwell=dwell)
        rows.append(("network", cfg))
    print(f"{seq}: {len(ts)} frame sets, {len(cams)} cameras\n")
    print("| scores | policy | chosen good features | % of oracle | switches / min |")
    print("|---|---|---:|---:|---:|")
    for method, cfg in rows:
        s = grid[method].to_numpy(dtype=np.float64)
        mask = apply_policy(make_policy(cfg), s, cams, present)
        st = switch_stats(from_mask(mask, s), n_good, present, ts, cams)
        print(f"| {method} | {cfg.describe()} | {st.chosen:.0f} | {st.pct_of_oracle:.1f} "
              f"| {st.switches_per_minute:.1f} |")
    st = switch_stats(from_mask(present & (n_good == np.nanmax(np.where(present, n_good, -1), axis=1)[:, None]),
                                n_good), n_good, present, ts, cams)
    print(f"| true count (oracle) | argmax | {st.oracle:.0f} | 100.0 | {st.switches_per_minute:.1f} |")
    print(f"| mean camera | - | {st.mean_camera:.0f} | {100 * st.mean_camera / st.oracle:.1f} | - |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
