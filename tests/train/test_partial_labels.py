"""Labels that only partly match the frames they are joined to (by index) are refused, or warned with counts."""

from __future__ import annotations

import logging
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from label_frames import PERIOD_NS, write_dataset
from mucaslam.core.coverage import MAX_UNMATCHED_SHARE
from mucaslam.core.errors import DatasetError
from mucaslam.labels import LabelConfig
from mucaslam.labels.stage import LabelRun
from mucaslam.labels.stage import run as label
from mucaslam.labels.table import read_frame_table as read_labels
from mucaslam.sources import open_dataset
from mucaslam.train.dataset import frame_loader


@pytest.fixture(scope="module")
def labelled(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = write_dataset(tmp_path_factory.mktemp("ds") / "ds", frames=10)
    return root, label(LabelRun(dataset=root, labels=LabelConfig(workers=1, chunk_frames=5, progress=False)))


def _edited(labels: Path, out: Path, shift_ns: int = 0, shifted_rows: int | None = None) -> Path:
    table = pq.read_table(labels)
    stamps = table.column("timestamp_ns").to_pylist()
    n = len(stamps) if shifted_rows is None else shifted_rows
    stamps = [t + shift_ns if i < n else t for i, t in enumerate(stamps)]
    index = table.schema.get_field_index("timestamp_ns")
    pq.write_table(table.set_column(index, table.schema.field(index), pa.array(stamps, pa.int64())), out)
    return out


def test_labels_whose_stamps_are_shifted_by_an_hour_are_refused(labelled: tuple[Path, Path], tmp_path: Path) -> None:
    root, labels = labelled
    shifted = _edited(labels, tmp_path / "labels.parquet", shift_ns=3600 * 10**9)
    table = read_labels(shifted)
    with pytest.raises(DatasetError) as err:
        frame_loader(open_dataset(root), table)
    text = str(err.value)
    assert str(shifted) in text and f"matches 0 of {len(table)}" in text and "stamped" in text


def test_labels_of_another_recording_are_refused(labelled: tuple[Path, Path], tmp_path: Path) -> None:
    _, labels = labelled
    other = write_dataset(tmp_path / "other", frames=10)
    for png in sorted((other / "seq1" / "cam0").glob("*.png")):  # same layout, another clock
        png.rename(png.with_name(f"{int(png.stem) + 7 * PERIOD_NS // 3}.png"))
    with pytest.raises(DatasetError, match="unmatched"):
        frame_loader(open_dataset(other), read_labels(labels))


def test_a_few_unmatched_rows_are_warned_with_counts(labelled: tuple[Path, Path], tmp_path: Path,
                                                     caplog: pytest.LogCaptureFixture) -> None:
    root, labels = labelled
    table = read_labels(labels)
    few = max(1, int(len(table) * MAX_UNMATCHED_SHARE) - 1)
    edited = read_labels(_edited(labels, tmp_path / "labels.parquet", shift_ns=1, shifted_rows=few))
    with caplog.at_level(logging.WARNING):
        load = frame_loader(open_dataset(root), edited)
    assert f"matches {len(edited) - few} of {len(edited)}" in caplog.text
    assert load(0).size > 0  # the matched rows still load


def test_the_table_digest_sees_the_stamps(labelled: tuple[Path, Path], tmp_path: Path) -> None:
    _, labels = labelled
    shifted = read_labels(_edited(labels, tmp_path / "labels.parquet", shift_ns=10**9))
    assert shifted.digest() != read_labels(labels).digest()  # caches keyed by it are rebuilt
