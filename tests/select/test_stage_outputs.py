"""``mucaslam select`` outputs: exact epoch stamps, one writer, no aliasing of inputs, stamps covering the stream."""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from kill_support import cli_running
from mucaslam.cli.main import main
from mucaslam.core.choices import read_choices
from mucaslam.core.errors import OutputError
from mucaslam.core.outputs import LOCK_WAIT_S
from mucaslam.core.rig import default_rig
from mucaslam.select.policy import PolicyConfig, PolicyKind
from mucaslam.select.stage import SelectConfig, run
from mucaslam.sources.folder import FolderWriter

PERIOD = 50_000_000
T0 = 1_700_000_000 * 10**9  # epoch-like: a float64 holds these stamps only to 256 ns


def _dataset(root: Path, n: int = 6) -> Path:
    """3 cameras x ``n`` frames of 64x48 noise at epoch stamps; cam1 lags cam0 by 1 ns, cam2 by 3 ns."""
    rig = default_rig(n_cameras=3, width=64, height=48)
    writer = FolderWriter(root, rig)
    rng = np.random.default_rng(0)
    for i in range(n):
        for c, cam in enumerate(rig.names):
            writer.write("seq1", cam, T0 + i * PERIOD + (0, 1, 3)[c], rng.integers(0, 256, (48, 64, 3), np.uint8))
    return root


def _hashes(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_epoch_stamps_are_exact_in_choices_stream_and_labels(tmp_path: Path) -> None:
    from mucaslam.labels.stage import LabelRun
    from mucaslam.labels.stage import run as label

    ds = _dataset(tmp_path / "ds")
    out = tmp_path / "c.parquet"
    run(SelectConfig(dataset=ds, out=out))
    df, _ = read_choices(out)
    assert sorted(set(df.timestamp_ns)) == [T0 + i * PERIOD + 1 for i in range(6)]  # the median of 0, 1, 3 ns
    stream = tmp_path / "c_stream" / "seq1"
    names = sorted(int(p.stem) for p in (stream / "selected").glob("*.png"))
    assert names == [T0 + i * PERIOD + 1 for i in range(6)]
    csv_stamps = [int(line.split(",")[0]) for line in (stream / "selected.csv").read_text().splitlines()[1:]]
    assert csv_stamps == names
    labels = tmp_path / "labels.parquet"
    label(LabelRun(dataset=ds, out=labels))
    import pandas as pd

    lab = pd.read_parquet(labels)
    frames = pd.DataFrame({"camera": lab.camera, "timestamp_ns": lab.timestamp_ns})
    expected = {(c, T0 + i * PERIOD + k) for i in range(6) for c, k in (("cam0", 0), ("cam1", 1), ("cam2", 3))}
    assert set(map(tuple, frames.to_numpy().tolist())) == expected
    joined = df.merge(frames, on=["camera", "timestamp_ns"])
    assert len(joined) == 6  # cam1's frames carry the set's stamp exactly: every set joins on (camera, stamp)


def test_stream_frames_are_copies_a_writer_cannot_reach_the_source_through(tmp_path: Path) -> None:
    ds = _dataset(tmp_path / "ds")
    before = _hashes(ds)
    run(SelectConfig(dataset=ds, out=tmp_path / "c.parquet"))
    frames = sorted((tmp_path / "c_stream" / "seq1" / "selected").glob("*.png"))
    assert len(frames) == 6
    for frame in frames:
        assert os.stat(frame).st_nlink == 1
        with open(frame, "r+b") as fh:  # a user's tool writing in place
            fh.write(b"\x00" * 16)
    assert _hashes(ds) == before


# 20 frame sets that take 3 lock waits in all: the second run always meets the first still writing
SLOW = ("from mucaslam.select.selector import Selector\nreal = Selector.choose\n"
        f"Selector.choose = lambda self, *a, **k: (time.sleep({3 * LOCK_WAIT_S / 20}), real(self, *a, **k))[1]")


def test_two_selects_into_one_output_one_writes_the_other_refuses(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    ds = _dataset(tmp_path / "ds", n=20)
    (tmp_path / "one.yaml").write_text((ds / "rig.yaml").read_text().split("- name: cam1")[0])
    out = tmp_path / "run"
    argv = ["select", str(ds), "-o", str(out / "c.parquet")]
    assert main(argv) == 0
    reference = _tree(out)
    shutil.rmtree(out)
    source = _hashes(ds)
    with cli_running(SLOW, argv, lambda: bool(list(out.glob("c_stream/seq1/selected/*.png")))) as first:
        capsys.readouterr()
        assert main([*argv, "--rig", str(tmp_path / "one.yaml")]) == 1  # the second run: one camera
        error = [line for line in capsys.readouterr().err.splitlines() if line.startswith("mucaslam: error:")]
        assert len(error) == 1 and f"c.parquet is being written by pid {first.pid} (mucaslam select {ds}" in error[0]
    assert _tree(out) == reference  # the first run's outputs, byte for byte those of a clean run
    assert _hashes(ds) == source  # and the source frames untouched


@pytest.mark.parametrize("args", [
    ["-o", "{tmp}/c/ch.parquet", "--stream-dir", "{ds}"],
    ["-o", "{ds}/rig.yaml", "--no-stream"],
    ["-o", "{ds}/seq1/cam0/c.parquet", "--no-stream"],
    ["-o", "{tmp}/c.parquet", "--stream-dir", "{ds}/seq1"],
    ["-o", "{tmp}/c.parquet", "--bag-out", "{ds}/seq1/cam1"],
])
def test_outputs_on_or_in_the_dataset_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                  args: list[str]) -> None:
    ds = _dataset(tmp_path / "ds", n=3)
    before = _hashes(ds)
    assert main(["select", str(ds), *[a.format(tmp=tmp_path, ds=ds) for a in args]]) == 1
    err = capsys.readouterr().err
    assert "is an input of this run" in err or "contains the input" in err or "lies inside the input folder" in err
    assert _hashes(ds) == before


def test_a_symlinked_stream_folder_never_leads_writes_outside_out(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    ds = _dataset(tmp_path / "ds", n=4)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "c_stream" / "seq1").mkdir(parents=True)
    (tmp_path / "c_stream" / "seq1" / "selected").symlink_to(elsewhere)
    run(SelectConfig(dataset=ds, out=tmp_path / "c.parquet"))
    assert list(elsewhere.iterdir()) == []  # the link was replaced by a real folder, its target untouched
    assert len(list((tmp_path / "c_stream" / "seq1" / "selected").glob("*.png"))) == 4
    shutil.rmtree(tmp_path / "c_stream" / "seq1")
    (tmp_path / "c_stream" / "seq1").symlink_to(elsewhere)  # a sequence folder of the stream pointing out
    with pytest.raises(OutputError, match="outside the output folder"):
        run(SelectConfig(dataset=ds, out=tmp_path / "c.parquet", policy=PolicyConfig(policy=PolicyKind.HYSTERESIS)))
    assert list(elsewhere.iterdir()) == []


def test_a_full_disk_leaves_no_truncated_frame_in_the_stream(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import mucaslam.core.atomic as atomic

    ds = _dataset(tmp_path / "ds", n=6)
    copies = 0
    real = shutil.copyfileobj

    def fills_up(fin: object, fout: object, length: int = 0) -> None:
        nonlocal copies
        copies += 1
        if copies == 4:
            fout.write(b"\x89PNG")  # type: ignore[attr-defined]
            raise OSError(28, "No space left on device")
        real(fin, fout, length)  # type: ignore[arg-type]

    monkeypatch.setattr(atomic, "_FICLONE", 0)  # no reflink: the byte copy runs (and fills the disk)
    monkeypatch.setattr(shutil, "copyfileobj", fills_up)
    with pytest.raises(OSError, match="No space left"):
        run(SelectConfig(dataset=ds, out=tmp_path / "c.parquet"))
    written = list((tmp_path / "c_stream" / "seq1").rglob("*"))
    pngs = [p for p in written if p.suffix == ".png"]
    assert len(pngs) == 3 and not [p for p in written if p.name.endswith(".tmp")]
    sources = {p.name: p.read_bytes() for p in ds.rglob("*.png")}
    assert all(p.read_bytes() in sources.values() for p in pngs)  # every frame there is whole


@pytest.mark.parametrize("damage", ["delete", "truncate"])
def test_a_damaged_stream_frame_is_noticed_and_rewritten(tmp_path: Path, caplog: pytest.LogCaptureFixture,
                                                         damage: str) -> None:
    ds = _dataset(tmp_path / "ds", n=4)
    cfg = SelectConfig(dataset=ds, out=tmp_path / "c.parquet")
    run(cfg)
    reference = _tree(tmp_path / "c_stream")
    frame = sorted((tmp_path / "c_stream" / "seq1" / "selected").glob("*.png"))[2]
    frame.unlink() if damage == "delete" else frame.write_bytes(b"")
    with caplog.at_level(logging.INFO, logger="mucaslam"):
        run(cfg)
    assert "selecting again: output" in caplog.text and frame.name in caplog.text
    assert _tree(tmp_path / "c_stream") == reference


def test_a_rerun_without_the_stream_removes_the_old_stream(tmp_path: Path) -> None:
    ds = _dataset(tmp_path / "ds", n=4)
    (tmp_path / "c_stream").mkdir()
    (tmp_path / "c_stream" / "notes.txt").write_text("the user's own file")
    assert main(["select", str(ds), "-o", str(tmp_path / "c.parquet")]) == 0
    assert (tmp_path / "c_stream" / "seq1" / "selected.csv").is_file()
    assert main(["select", str(ds), "-o", str(tmp_path / "c.parquet"), "--no-stream", "--policy", "hysteresis"]) == 0
    left = sorted(str(p.relative_to(tmp_path / "c_stream")) for p in (tmp_path / "c_stream").rglob("*"))
    assert left == ["notes.txt"]  # the old stream is gone (it disagreed with the new choices), the rest kept
