"""Atomic writes: the umask's normal mode, recognisable temporary names, stale ones of killed writers removed."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

from mucaslam.core.atomic import atomic_path, clean_stale_temps, make_temp_dir, temp_name, write_text_atomic


def test_outputs_get_the_umask_mode_not_0600(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        write_text_atomic(tmp_path / "a.txt", "x")
        with atomic_path(tmp_path / "b.bin") as tmp:
            tmp.write_bytes(b"y")
    finally:
        os.umask(old)
    for name in ("a.txt", "b.bin"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o644


def test_temps_of_a_killed_writer_are_removed_at_the_next_write(tmp_path: Path) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)  # a process that has exited
    target = tmp_path / "out.parquet"
    stale_file = tmp_path / f".out.parquet.{dead_pid}.0123abcd.tmp"
    stale_dir = tmp_path / f".out.parquet.{dead_pid}.89abcdef.tmp"
    other = tmp_path / f".other.txt.{dead_pid}.0123abcd.tmp"  # another output's: left to that output's writer
    live = temp_name(target)  # this process's: still being written
    stale_file.write_bytes(b"half")
    stale_dir.mkdir()
    (stale_dir / "part").write_bytes(b"half")
    other.write_bytes(b"half")
    live.write_bytes(b"mine")
    assert temp_name(target).name.startswith(f".out.parquet.{os.getpid()}.")
    write_text_atomic(target, "done")
    assert not stale_file.exists() and not stale_dir.exists()
    assert other.exists() and live.exists() and target.read_text() == "done"
    assert clean_stale_temps(tmp_path) == 1 and not other.exists()  # a folder-wide clean takes every dead one
    fresh = make_temp_dir(tmp_path / "bag.bag")
    assert fresh.is_dir() and fresh.name.startswith(f".bag.bag.{os.getpid()}.")
