"""slam: what a stream's stamp covers, and inputs that only partly match its frame sets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mucaslam.core.rig import default_rig
from mucaslam.select.policy import PolicyConfig
from mucaslam.slam.runs import SlamConfig, relevant, stream_stamp
from mucaslam.sources import open_dataset
from mucaslam.sources.folder import FolderWriter


def _dataset(root: Path, cams: int = 2, n: int = 4) -> Path:
    writer = FolderWriter(root, default_rig(cams, width=32, height=24))
    rng = np.random.default_rng(0)
    for c in range(cams):
        for k in range(n):
            writer.write("seq1", f"cam{c}", 1_700_000_000 * 10**9 + k * 10**8, rng.integers(0, 255, (24, 32), np.uint8))
    return root


def _inputs(root: Path, vocab: Path, **options: object) -> dict[str, str]:
    ds = open_dataset(root)
    kept, _ = relevant(SlamConfig(**options), PolicyConfig())  # type: ignore[arg-type]
    stamp = stream_stamp({"slam": {}}, ds, ds.sequence("seq1"), kept, vocab)
    assert stamp is not None
    return dict(stamp.inputs)


def test_the_stream_stamp_covers_ground_truth_and_the_default_labels(tmp_path: Path) -> None:
    root = _dataset(tmp_path / "ds")
    vocab = tmp_path / "voc.txt"
    vocab.write_text("10 5 0 0\n")
    gt = root / "seq1" / "groundtruth_body.txt"
    gt.write_text("1700000000.0 0 0 0 0 0 0 1\n1700000000.3 1 0 0 0 0 0 1\n")
    (root / "labels.parquet").write_bytes(b"labels-1")
    before = _inputs(root, vocab, stream="oracle")
    assert {"ground_truth", "labels"} <= set(before)
    gt.write_text("1700000000.0 0 0 0 0 0 0 1\n1700000000.3 2 0 0 0 0 0 1\n")
    after = _inputs(root, vocab, stream="oracle")
    assert after["ground_truth"] != before["ground_truth"] and after["labels"] == before["labels"]
    (root / "labels.parquet").write_bytes(b"labels-2")
    assert _inputs(root, vocab, stream="oracle")["labels"] != before["labels"]
    assert "labels" not in _inputs(root, vocab, stream="cam0")  # a fixed camera does not read the labels


@pytest.mark.parametrize("stream", ["cam0", "oracle"])
def test_an_absent_ground_truth_is_part_of_the_stamp(tmp_path: Path, stream: str) -> None:
    root = _dataset(tmp_path / "ds")
    vocab = tmp_path / "voc.txt"
    vocab.write_text("10 5 0 0\n")
    (root / "labels.parquet").write_bytes(b"labels")
    without = _inputs(root, vocab, stream=stream)
    (root / "seq1" / "groundtruth_body.txt").write_text("1700000000.0 0 0 0 0 0 0 1\n")
    assert _inputs(root, vocab, stream=stream) != without


def _choices(root: Path, path: Path, drop_cameras: tuple[str, ...] = ()) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    seq = open_dataset(root).sequence("seq1")
    rows: dict[str, list[object]] = {"sequence": [], "timestamp_ns": [], "camera": [], "score": [], "chosen": []}
    for fs in seq.framesets():
        for cam in fs.frames:
            if cam in drop_cameras:
                continue
            rows["sequence"].append("seq1")
            rows["timestamp_ns"].append(fs.timestamp_ns)
            rows["camera"].append(cam)
            rows["score"].append(1.0 if cam == "cam1" else 0.5)
            rows["chosen"].append(cam == "cam1")
    pq.write_table(pa.table(rows), path)
    return path


def test_choices_missing_cameras_rows_are_refused_with_counts(tmp_path: Path) -> None:
    from mucaslam.core.errors import SlamError
    from mucaslam.slam.plans import choice_scores

    root = _dataset(tmp_path / "ds", cams=3, n=6)
    seq = open_dataset(root).sequence("seq1")
    framesets = list(seq.framesets())
    full = _choices(root, tmp_path / "full.parquet")
    _, chosen = choice_scores(full, "seq1", framesets, list(seq.rig.names))
    assert chosen[:, 1].all()
    partial = _choices(root, tmp_path / "partial.parquet", drop_cameras=("cam0", "cam2"))
    with pytest.raises(SlamError, match=r"partial.parquet matches 0 of 6 frame sets .* unmatched, 100%"):
        choice_scores(partial, "seq1", framesets, list(seq.rig.names))


def test_oracle_labels_of_another_recording_are_refused(tmp_path: Path) -> None:
    from mucaslam.core.errors import SlamError
    from mucaslam.labels import LabelConfig
    from mucaslam.labels.stage import LabelRun
    from mucaslam.labels.stage import run as label
    from mucaslam.slam.plans import oracle_scores

    root = _dataset(tmp_path / "ds", cams=2, n=6)
    labels = label(LabelRun(dataset=root, labels=LabelConfig(workers=1, progress=False)))
    seq = open_dataset(root).sequence("seq1")
    scores = oracle_scores(labels, "seq1", list(seq.framesets()), list(seq.rig.names))
    assert scores.shape == (6, 2)
    other = _dataset(tmp_path / "other", cams=2, n=6)
    for png in (other / "seq1").glob("cam*/*.png"):  # the same layout on another clock
        png.rename(png.with_name(f"{int(png.stem) + 3600 * 10**9}.png"))
    seq = open_dataset(other).sequence("seq1")
    with pytest.raises(SlamError, match=r"matches 0 of 12 frames of 'seq1'"):
        oracle_scores(labels, "seq1", list(seq.framesets()), list(seq.rig.names))


def test_ground_truth_of_another_recording_is_refused_before_slam_runs(tmp_path: Path) -> None:
    from mucaslam.core.errors import SlamError
    from mucaslam.slam.runs import run_stream

    root = _dataset(tmp_path / "ds", cams=1, n=6)
    (root / "voc.txt").write_text("10 5 0 0\n")
    (root / "seq1" / "groundtruth_body.txt").write_text(
        "".join(f"{1_600_000_000 + k * 0.1:.1f} {k} 0 0 0 0 0 1\n" for k in range(6)))
    with pytest.raises(SlamError, match=r"groundtruth_body.txt matches 0 of 6 frame sets"):
        run_stream(SlamConfig(stream="cam0", fuse=False), open_dataset(root), tmp_path / "out")
    assert not (tmp_path / "out" / "cam0" / "work").exists()  # no SLAM instance was started


def test_revisits_only_count_towards_a_rerun_when_the_stream_is_fused() -> None:
    fused = [relevant(SlamConfig(stream="cam0", revisits=r), PolicyConfig())[0] for r in (True, False)]
    unfused = [relevant(SlamConfig(stream="cam0", fuse=False, revisits=r), PolicyConfig())[0] for r in (True, False)]
    assert fused[0] != fused[1], "loop closures change the fused trajectory: a rerun"
    assert unfused[0] == unfused[1], "without fusion they change nothing: the finished stream is up to date"
