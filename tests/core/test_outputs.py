"""Output guards: one writer per output, no output on or in an input, nothing outside OUT, stage owners."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mucaslam.core.atomic import copy_file_atomic
from mucaslam.core.errors import OutputError
from mucaslam.core.outputs import claim_folder, holds_output_lock, inside, lock_path, output_lock, refuse_aliases

HOLD = """
import sys, time
from pathlib import Path
from mucaslam.core.outputs import output_lock
with output_lock(Path(sys.argv[1])):
    print("held", flush=True)
    time.sleep(float(sys.argv[2]))
"""


def _holder(out: Path, hold_s: float) -> subprocess.Popen[str]:
    child = subprocess.Popen([sys.executable, "-c", HOLD, str(out), str(hold_s)], stdout=subprocess.PIPE, text=True,
                             env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert child.stdout is not None and child.stdout.readline().strip() == "held"
    return child


def test_a_second_writer_is_refused_naming_the_holder(tmp_path: Path) -> None:
    out = tmp_path / "c.parquet"
    child = _holder(out, 30)
    try:
        start = time.monotonic()
        refused = rf"c\.parquet is being written by pid {child.pid} \(-c .*c\.parquet 30\)"
        with pytest.raises(OutputError, match=refused), output_lock(out, wait_s=0.3):
            pass
        assert time.monotonic() - start >= 0.3  # it waited briefly first
    finally:
        child.kill()
        child.wait()
    with output_lock(out, wait_s=0):  # kill -9 released it: the OS drops the lock with the process
        pass
    assert lock_path(out) == tmp_path / ".c.parquet.lock"


def test_a_second_writer_waits_for_a_short_first_one(tmp_path: Path) -> None:
    out = tmp_path / "run"
    child = _holder(out, 0.3)
    try:
        with output_lock(out, wait_s=20):
            assert child.poll() is not None or child.wait(5) == 0
    finally:
        child.wait()


def test_the_lock_is_reentrant_in_one_process_and_released_after(tmp_path: Path) -> None:
    out = tmp_path / "c.parquet"
    with output_lock(out, None), output_lock(out, wait_s=0):  # a stage running another stage on the same output
        pass
    child = _holder(out, 0)  # released: another process takes it at once
    child.wait()
    assert child.returncode == 0


def test_a_stage_run_holds_its_outputs_lock_while_it_runs(tmp_path: Path) -> None:
    from types import SimpleNamespace

    seen: list[bool] = []

    @holds_output_lock
    def run(config: SimpleNamespace) -> Path:
        """Write OUT."""
        child = subprocess.run([sys.executable, "-c", HOLD, str(config.out), "0"], capture_output=True, text=True,
                               env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}, timeout=60)
        seen.append(child.returncode != 0 and "is being written by pid" in child.stderr)
        return Path(config.out)

    out = tmp_path / "run"
    assert run(SimpleNamespace(out=str(out))) == out
    assert seen == [True]  # a second process was refused while run() ran
    assert run.__name__ == "run" and run.__doc__ is not None and "Write OUT." in run.__doc__
    assert "write lock" in run.__doc__
    child = _holder(out, 0)  # released after run() returned
    child.wait()
    assert child.returncode == 0


def test_kill_9_of_the_holder_releases_the_lock(tmp_path: Path) -> None:
    out = tmp_path / "c.parquet"
    child = _holder(out, 60)
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    with output_lock(out, wait_s=0):
        pass


def _dataset(root: Path) -> list[Path]:
    frames = [root / "seq1" / "cam0" / "1.png", root / "seq1" / "cam1" / "1.png", root / "rig.yaml"]
    for f in frames:
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_bytes(b"x")
    return frames


@pytest.mark.parametrize(("rel", "why"), [
    ("ds/rig.yaml", "is an input"),
    ("ds/seq1/cam0", "is an input"),
    ("ds", "contains the input"),
    ("ds/seq1", "is an input"),
    ("ds/seq1/cam0/x.parquet", "lies inside the input folder"),
    ("ds/seq1/groundtruth_body.txt", "lies inside the input folder"),
    ("ds/seq1/../seq1/cam0/1.png", "is an input"),
    ("link/rig.yaml", "is an input"),
])
def test_outputs_aliasing_inputs_are_refused(tmp_path: Path, rel: str, why: str) -> None:
    files = _dataset(tmp_path / "ds")
    (tmp_path / "link").symlink_to(tmp_path / "ds")
    with pytest.raises(OutputError, match=f"output {tmp_path / rel} {why}"):
        refuse_aliases({"output": tmp_path / rel}, files, [tmp_path / "ds" / "seq1", *(f.parent for f in files[:2])])


def test_outputs_beside_or_above_the_sequences_are_allowed(tmp_path: Path) -> None:
    files = _dataset(tmp_path / "ds")
    refuse_aliases({"output": tmp_path / "ds" / "labels.parquet", "stream": tmp_path / "c_stream"}, files,
                   [tmp_path / "ds" / "seq1"])


def test_a_symlink_out_of_the_output_folder_is_refused(tmp_path: Path) -> None:
    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    (out / "seq1").mkdir(parents=True)
    elsewhere.mkdir()
    (out / "seq1" / "selected").symlink_to(elsewhere)
    assert inside(out, out / "seq1" / "x.png") == out / "seq1" / "x.png"
    with pytest.raises(OutputError, match="outside the output folder"):
        inside(out, out / "seq1" / "selected" / "1.png")
    with pytest.raises(OutputError, match="outside the output folder"):
        inside(out, out / ".." / "elsewhere")


def test_a_stage_never_takes_over_another_stages_folder(tmp_path: Path) -> None:
    run = tmp_path / "run"
    claim_folder(run, "train", overwrite=False)
    claim_folder(run, "train", overwrite=False)  # its own stage: a rerun or resume
    with pytest.raises(OutputError, match=r"holds a 'train' run; 'mucaslam fit' would replace it.*--overwrite"):
        claim_folder(run, "fit", overwrite=False)
    claim_folder(run, "fit", overwrite=True)
    with pytest.raises(OutputError, match="holds a 'fit' run"):
        claim_folder(run, "train", overwrite=False)


def test_copy_is_independent_of_its_source(tmp_path: Path) -> None:
    src, dst = tmp_path / "src.png", tmp_path / "out" / "dst.png"
    src.write_bytes(b"frame bytes")
    copy_file_atomic(src, dst)
    assert dst.read_bytes() == b"frame bytes" and os.stat(src).st_nlink == 1
    with open(dst, "r+b") as fh:  # a tool editing the copy in place
        fh.write(b"EDITED")
    assert src.read_bytes() == b"frame bytes"


def test_a_full_disk_leaves_no_truncated_copy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import shutil

    import mucaslam.core.atomic as atomic

    src, dst = tmp_path / "src.png", tmp_path / "dst.png"
    src.write_bytes(b"x" * 100_000)

    def half_then_full(fin: object, fout: object, length: int = 0) -> None:
        fout.write(b"x" * 10)  # type: ignore[attr-defined]
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic, "_FICLONE", 0)  # no reflink: the byte copy runs
    monkeypatch.setattr(shutil, "copyfileobj", half_then_full)
    with pytest.raises(OSError, match="No space left"):
        copy_file_atomic(src, dst)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["src.png"]
