"""Read a Rerun recording back with Rerun's own CLI (``rerun rrd verify`` / ``rerun rrd print -vvv``)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

CHUNK = re.compile(r"^Chunk\(\S+\) with (\d+) rows \([^)]*\) - (\S+) - ")


def rerun_cli() -> Path:
    exe = Path(sys.executable).with_name("rerun")
    if not exe.is_file():
        pytest.skip("the rerun CLI of the rerun-sdk wheel is not installed (extra 'rerun')")
    return exe


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "RERUN_TELEMETRY_ENABLED": "false"}
    return subprocess.run([str(rerun_cli()), *args], capture_output=True, text=True, env=env, check=False,
                          timeout=120)


def verify(path: Path) -> None:
    done = _run("rrd", "verify", str(path))
    assert done.returncode == 0, done.stderr[-2000:]


def entity_rows(path: Path) -> dict[str, int]:
    """Rows logged per entity path (static rows included), summed over chunks."""
    done = _run("rrd", "print", str(path))
    assert done.returncode == 0, done.stderr[-2000:]
    rows: dict[str, int] = defaultdict(int)
    for line in done.stdout.splitlines():
        m = CHUNK.match(line)
        if m:
            rows[m.group(2)] += int(m.group(1))
    return dict(rows)


def column_values(path: Path, entity: str, column: str) -> list[tuple[str, str]]:
    """``(stamp, value)`` of one data column of one entity, in stamp order, from ``rrd print -vvv`` tables."""
    done = _run("rrd", "print", "-vvv", str(path))
    assert done.returncode == 0, done.stderr[-2000:]
    out: list[tuple[str, str]] = []
    current, header = None, None
    for line in done.stdout.splitlines():
        m = CHUNK.match(line)
        if m:
            current, header = m.group(2), None
            continue
        if current != entity or "┆" not in line:
            continue
        cells = [c.strip(" │") for c in line.split("┆")]
        if cells[0] == "RowId":
            header = cells
        elif header is not None and cells[0].startswith("row_") and column in header:
            out.append((cells[header.index("stamp")], cells[header.index(column)]))
    return sorted(out)
