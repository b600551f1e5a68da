"""One results table (docs/results/ros.json) from the raw JSON files that ``experiments/soak_ros.py`` writes.

Usage::

    python experiments/soak_table.py docs/results/raw/ros/soak_ros2_300s_run{1,2}.json --title "..." \
        --json docs/results/ros.json --machine "..." --note "..."
    python experiments/render_results.py

One row per soak run (the file's stem names it), in the columns of the other soak tables, plus how the node
stopped: its exit code and the seconds from SIGINT to exit. A summary note against the goals (0 sets lost on a
quiet machine, p95 end to end <= 30 ms, RSS flat, the node out with 0 after SIGINT) is computed from the rows.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

COLUMNS = [
    "run",
    "sets published / answered / lost",
    "where the lost sets went",
    "frames received per camera",
    "end-to-end p50 / p95 / p99",
    "in node p95",
    "select p50 / p95",
    "node RSS start -> max -> end (slope after 30 s)",
    "node CPU",
    "load (median)",
    "node stop: exit code (s after SIGINT)",
]
P95_BUDGET_MS = 30.0
FLAT_MB_PER_MIN = 1.0  # |slope| below this after the first 30 s counts as flat


def _where(lost: dict[str, int]) -> str:
    never = lost.get("never formed in the node (frames lost on the way in)", 0)
    queue = lost.get("dropped by the node's queue (selector behind)", 0)
    other = sum(lost.values()) - never - queue
    return f"{never} never formed, {queue} queue drops, {other} other"


def row(name: str, soak: dict[str, Any]) -> list[str]:
    """The table row of one soak result."""
    e2e, node, sel, rss = soak["latency_e2e_ms"], soak["latency_in_node_ms"], soak["select_ms"], soak["rss_mb"]
    received = soak["frames_received_per_camera"]
    slope = rss.get("slope_mb_per_min_after_30s")
    stop_s = soak.get("node_stop_s")
    cpu = soak["node_cpu_percent"]
    return [
        name,
        f"{soak['published_sets']} / {soak['answered_sets']} ({soak['answered_complete']} complete, "
        f"{soak['answered_with_gaps']} with gaps) / **{soak['lost_sets']}**",
        f"{_where(soak['lost_sets_where'])}, {soak['unexplained']} unexplained",
        f"{min(received.values(), default=0)} of {soak['frames_sent_per_camera']}",
        f"{e2e['p50']:.1f} / {e2e['p95']:.1f} / {e2e['p99']:.1f} ms",
        f"{node['p95']:.1f} ms",
        f"{sel['p50']:.1f} / {sel['p95']:.1f} ms",
        f"{rss['start']:.0f} -> {rss['max']:.0f} -> {rss['end']:.0f} MB"
        + (" (no slope: under 40 s)" if slope is None else f" ({slope:+.2f} MB/min)"),
        "—" if cpu is None else f"{cpu:.0f} %",
        f"{soak['machine']['load1_median_during']:.2f}",
        f"{soak['node_exit_code']}" + ("" if stop_s is None else f" ({stop_s:.1f} s)"),
    ]


def summary(soaks: dict[str, dict[str, Any]]) -> str:
    """One line against the goals, computed from the runs: a run without an RSS slope (under 40 s) or whose node
    did not exit 0 after SIGINT does not meet them."""
    lost = [s["lost_sets"] for s in soaks.values()]
    p95 = [s["latency_e2e_ms"]["p95"] for s in soaks.values()]
    slopes = [s["rss_mb"].get("slope_mb_per_min_after_30s") for s in soaks.values()]
    exits = [s["node_exit_code"] for s in soaks.values()]
    flat = all(v is not None and abs(v) < FLAT_MB_PER_MIN for v in slopes)
    met = max(lost) == 0 and max(p95) <= P95_BUDGET_MS and flat and all(code == 0 for code in exits)
    worst_slope = "unknown" if any(v is None for v in slopes) else f"at most {max(abs(v) for v in slopes):.2f} MB/min"
    return (f"Against the goals (0 sets lost, p95 end to end <= {P95_BUDGET_MS:.0f} ms, RSS flat, the node out "
            f"with 0 after SIGINT) over {len(soaks)} run(s) of {max(s['duration_s'] for s in soaks.values()):.0f} s: "
            f"**{'met' if met else 'NOT met'}**: lost {', '.join(map(str, lost))} sets, p95 "
            f"{', '.join(f'{v:.1f}' for v in p95)} ms, RSS slope {worst_slope}; node exit codes after SIGINT "
            f"{', '.join(map(str, exits))}.")


def main(argv: list[str] | None = None) -> int:
    from render_results import add_table_arguments, put_table  # experiments/render_results.py, next to this script

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="raw soak JSON files (experiments/soak_ros.py --json)")
    parser.add_argument("--title", required=True, help="the table's title (a table of the same title is replaced)")
    parser.add_argument("--json", type=Path, default=Path("docs/results/ros.json"), help="the results page")
    add_table_arguments(parser, "python experiments/soak_ros.py --ros 2 --duration 300 --json RUN.json")
    args = parser.parse_args(argv)
    soaks: dict[str, dict[str, Any]] = {}
    for path in args.runs:
        try:
            soaks[path.stem] = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as err:
            print(f"soak_table: cannot read soak result {path}: {err}; pass the --json file of soak_ros.py",
                  file=sys.stderr)
            return 1
    try:
        rows = [row(name, soak) for name, soak in soaks.items()]
    except (KeyError, TypeError) as err:
        print(f"soak_table: a soak result lacks {err} or has it empty; rerun experiments/soak_ros.py to write it",
              file=sys.stderr)
        return 1
    entry = {"title": args.title, "command": args.command, "date": args.date, "machine": args.machine,
             "columns": COLUMNS, "rows": rows, "notes": [*(args.note or []), summary(soaks)]}
    print(f"soak_table: {put_table(args.json, entry, 'ROS nodes')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
