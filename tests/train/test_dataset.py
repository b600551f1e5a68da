import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from learning_toy import make_toy_dataset
from mucaslam.core.errors import DatasetError
from mucaslam.labels.table import read_frame_table
from mucaslam.nets.preprocess import ColorMode, PreprocessConfig, resize_frame
from mucaslam.sources import open_dataset
from mucaslam.train.dataset import (
    AugmentConfig,
    FrameDataset,
    build_cache,
    class_balance,
    make_augment,
    split_by_sequence,
)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return make_toy_dataset(tmp_path_factory.mktemp("toy") / "data", frames=6)


def test_labels_split_by_sequence_and_balance(toy):
    table = read_frame_table(toy / "labels.parquet")
    assert len(table) == 3 * 3 * 5  # the last frame of each camera is unlabelled (-1) and dropped
    assert (table.n_good >= 0).all()
    train, val = split_by_sequence(table, ("seq2", "seq3"), ("seq1",))
    assert set(train.sequence) == {"seq2", "seq3"} and set(val.sequence) == {"seq1"}
    assert len(train) + len(val) == len(table)
    bal = class_balance(val, 350)
    assert bal["all"]["good"] + bal["all"]["bad"] == len(val)
    assert bal["all"]["good"] == int((val.n_good >= 350).sum())
    with pytest.raises(DatasetError):
        split_by_sequence(table, ("seq1", "seq2"), ("seq1",))
    with pytest.raises(DatasetError):
        split_by_sequence(table, ("seq2",), ("seq9",))


def test_null_labels_are_skipped(tmp_path):
    cols = {"sequence": ["s", "s"], "camera": ["c", "c"], "frame": [0, 1], "timestamp_ns": [1, 2],
            "n_good": pa.array([5, None], pa.int32())}
    pq.write_table(pa.table(cols), tmp_path / "l.parquet")
    assert len(read_frame_table(tmp_path / "l.parquet")) == 1


def test_cache_matches_preprocessing_and_is_reused(toy, tmp_path):
    table = read_frame_table(toy / "labels.parquet").only(["seq1"])
    ds = open_dataset(toy)
    pre = PreprocessConfig(width=32, height=24, color=ColorMode.GREY, mean=(0.5,), std=(0.25,))
    cache = build_cache(ds, table, pre, tmp_path / "val.npy", workers=2)
    assert cache.shape == (len(table), 24, 32, 1) and cache.dtype == np.uint8
    first = ds.sequence("seq1").frame(str(table.camera[3]), int(table.frame[3])).load()
    np.testing.assert_array_equal(cache[3], resize_frame(first, pre))
    mtime = (tmp_path / "val.npy").stat().st_mtime_ns
    build_cache(ds, table, pre, tmp_path / "val.npy")
    assert (tmp_path / "val.npy").stat().st_mtime_ns == mtime  # reused, not rebuilt
    items = FrameDataset(cache, table.n_good, pre, threshold=350)
    x, label, log_count = items[3]
    assert x.shape == (1, 24, 32) and int(label) == int(table.n_good[3] >= 350)
    assert float(log_count) == pytest.approx(np.log1p(table.n_good[3]))


def test_augmentation_is_reproducible_and_keeps_shape():
    aug = make_augment(AugmentConfig(photometric=True, geometric=True))
    assert aug is not None and make_augment(AugmentConfig()) is None
    img = np.random.default_rng(0).integers(0, 256, (24, 32, 3), dtype=np.uint8)
    a = aug(img, np.random.default_rng(5))
    b = aug(img, np.random.default_rng(5))
    assert a.shape == img.shape and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, img)
