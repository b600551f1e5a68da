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
