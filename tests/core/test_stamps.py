"""The one up-to-date mechanism: content digests of config, inputs and outputs, never timestamps."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from mucaslam.core.stamps import Stamp, StampError, digest_file, digest_files, stamp_path


def _same_times(path: Path, like: os.stat_result) -> None:
    os.utime(path, ns=(like.st_atime_ns, like.st_mtime_ns))


def test_a_replaced_input_with_the_same_size_and_time_is_noticed(tmp_path: Path) -> None:
    frame = tmp_path / "a.png"
    frame.write_bytes(b"pixels-1")
    out = tmp_path / "out.parquet"
    out.write_bytes(b"result")
    stamp = Stamp("select", {"k": 1}, {"frames": digest_files([frame], tmp_path)})
    assert stamp.check(out) is not None  # no stamp yet
    stamp.write(out)
    assert stamp_path(out) == tmp_path / "out.parquet.stamp.json"
    assert stamp.check(out) is None
    before = frame.stat()
    frame.write_bytes(b"pixels-2")  # same size
    _same_times(frame, before)
    again = Stamp("select", {"k": 1}, {"frames": digest_files([frame], tmp_path)})
    assert again.check(out) == "input 'frames' changed"


def test_config_stage_and_output_changes_are_named(tmp_path: Path) -> None:
    out = tmp_path / "o.bin"
    out.write_bytes(b"x")
    extra = tmp_path / "o.bag"
    extra.write_bytes(b"bag")
    Stamp("label", {"a": 1, "b": 2}).write(out, [extra])
    assert Stamp("label", {"a": 1, "b": 3}).check(out, [extra]) == "the config changed (b)"
    assert "stage 'label'" in str(Stamp("select", {"a": 1, "b": 2}).check(out, [extra]))
    extra.write_bytes(b"other bag")
    assert "o.bag" in str(Stamp("label", {"a": 1, "b": 2}).check(out, [extra]))
    extra.unlink()
    assert "missing" in str(Stamp("label", {"a": 1, "b": 2}).check(out, [extra]))
    Stamp.clear(out)
    assert not stamp_path(out).exists()


def test_folder_output_and_unreadable_stamps(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "model.onnx").write_bytes(b"m")
    s = Stamp("train", {"epochs": 3})
    s.write(run, [run / "model.onnx"])
    assert stamp_path(run) == run / "stamp.json" and s.check(run, [run / "model.onnx"]) is None
    (run / "stamp.json").write_text("[1, 2")
    assert "unreadable" in str(s.check(run, [run / "model.onnx"]))


def test_only_regular_files_are_digested(tmp_path: Path) -> None:
    fifo = tmp_path / "frame.png"
    os.mkfifo(fifo)
    with pytest.raises(StampError, match="not a regular file"):
        digest_file(fifo)  # would block a reader forever
    with pytest.raises(StampError, match="does not exist"):
        digest_file(tmp_path / "none.png")
    a, b = tmp_path / "a", tmp_path / "b"
    a.write_bytes(b"1")
    b.write_bytes(b"2")
    assert digest_files([a, b], tmp_path) == digest_files([b, a], tmp_path)
    b.rename(tmp_path / "c")
    assert digest_files([a, tmp_path / "c"], tmp_path) != digest_files([a], tmp_path)
