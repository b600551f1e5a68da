"""The comparison of every stream run into one output folder: ``comparison.md`` and ``tracking.png``."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mucaslam.core.atomic import write_text_atomic

log = logging.getLogger(__name__)


def _fmt(value: Any, spec: str) -> str:
    return "—" if value is None else format(value, spec)


def comparison_rows(runs: Mapping[str, Mapping[str, Any]]) -> list[list[str]]:
    """One table row per stream (per camera for ``all``, plus the any-camera coverage)."""
    rows = []
    for label, run_result in runs.items():
        for key, m in run_result["streams"].items():
            name = label if key == "stream" else f"{label}:{key}"
            rows.append(
                [
                    name,
                    f"{m['coverage'] * 100:.1f}%",
                    str(m["lost_events"]),
                    str(m["new_maps"]),
                    str(m["relocalisations"]),
                    str(m["switches"]),
                    _fmt(m["ate_rmse_m"], ".3f"),
                    _fmt(m["rpe_rmse_m"], ".3f"),
                    f"{m['ate_frames']}",
                    _fmt(m["median_ms"], ".1f"),
                ]
            )
        if "any_camera_coverage" in run_result:
            rows.append([f"{label}:any", f"{run_result['any_camera_coverage'] * 100:.1f}%"] + ["—"] * 8)
    return rows


HEADER = ["stream", "coverage", "lost", "maps", "reloc.", "switches", "ATE [m]", "RPE [m]", "ATE frames", "ms/frame"]


def markdown_table(rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def write_comparison(summary_path: Path, out: Path) -> tuple[str, Mapping[str, Any]]:
    """Write ``out/comparison.md`` and ``out/tracking.png`` from ``summary.json``; the table and the runs."""
    from mucaslam.slam.summary import read_runs

    runs = read_runs(Path(summary_path))
    table = markdown_table(comparison_rows(runs))
    write_text_atomic(Path(out) / "comparison.md", table)
    try:
        from mucaslam.slam.plots import plot_comparison

        plot_comparison(runs, Path(out) / "tracking.png", Path(out))
    except ImportError as err:
        log.warning("no comparison plot: %s", err)
    return table, runs
