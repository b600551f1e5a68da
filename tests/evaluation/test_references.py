import numpy as np
import pandas as pd
import pytest

from mucaslam.core.metrics import f1_score
from mucaslam.evaluation.references import best_f1, orb_keypoints, previous_frame, reference_scores
from mucaslam.labels.table import FrameTable


def _table(rows):
    seq, cam, frame, n = zip(*rows, strict=True)
    return FrameTable(np.asarray(seq), np.asarray(cam), np.asarray(frame, np.int64),
                      np.asarray(frame, np.int64) * 50, np.asarray(n, np.int64))


def test_best_f1_matches_brute_force_over_cuts():
    rng = np.random.default_rng(3)
    labels = rng.random(200) < 0.2
    scores = np.round(labels * 0.6 + rng.random(200), 1)  # ties on purpose
    f1, cut = best_f1(labels, scores)
    brute = max(f1_score(labels, scores >= c) for c in np.unique(scores))
    assert f1 == pytest.approx(brute)
    assert f1_score(labels, scores >= cut) == pytest.approx(f1)


def test_best_f1_edges():
    assert best_f1([True, False, True], [3.0, 1.0, 2.0]) == (1.0, 2.0)
    f1, cut = best_f1([True, False, True], [np.nan, 1.0, 2.0])  # NaN rows left out
    assert f1 == 1.0 and cut == 2.0
    assert np.isnan(best_f1([False, False], [1.0, 2.0])[0])
    assert np.isnan(best_f1([True], [np.nan])[0])


def test_previous_frame_stays_within_a_camera_and_marks_gaps():
    table = _table([("s", "a", 0, 10), ("s", "a", 1, 20), ("s", "a", 3, 40), ("s", "b", 0, 7), ("s", "b", 1, 8),
                    ("t", "a", 1, 99)])
    prev = previous_frame(table)
    np.testing.assert_array_equal(prev, [np.nan, 10, np.nan, np.nan, 7, np.nan])
    every_other = table.take(np.asarray([1, 2, 4]))  # frames 1 and 3 of a, 1 of b: their previous frames are in full
    np.testing.assert_array_equal(previous_frame(every_other), [np.nan, np.nan, np.nan])
    np.testing.assert_array_equal(previous_frame(every_other, table), [10, np.nan, 7])


def test_orb_keypoints_aligned_to_the_table(tmp_path):
    path = tmp_path / "labels.parquet"
    pd.DataFrame({"sequence": ["s", "s", "s"], "camera": ["b", "a", "a"], "frame": [0, 1, 0],
                  "timestamp_ns": [0, 50, 0], "n_keypoints": [300, 200, 100], "n_good": [30, 20, 10]}).to_parquet(path)
    table = _table([("s", "a", 0, 10), ("s", "a", 1, 20), ("s", "b", 0, 30)])
    np.testing.assert_array_equal(orb_keypoints(path, table), [100, 200, 300])
    refs = reference_scores(path, table)
    assert set(refs) == {"orb-keypoints", "previous-frame"}
    np.testing.assert_array_equal(refs["previous-frame"], [np.nan, 10, np.nan])
    np.testing.assert_array_equal(reference_scores(path, table.take(np.asarray([1])))["previous-frame"], [10])
    first_frames = table.take(np.asarray([0, 2]))
    assert set(reference_scores(path, first_frames)) == {"orb-keypoints"}  # no previous frame anywhere
    pd.DataFrame({"sequence": ["s", "s"], "camera": ["a", "a"], "frame": [0, 1], "timestamp_ns": [0, 50],
                  "n_good": [10, 20]}).to_parquet(path)
    assert orb_keypoints(path, table) is None
    assert set(reference_scores(path, table)) == {"previous-frame"}
