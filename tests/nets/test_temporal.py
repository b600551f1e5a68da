"""The temporal measurements of :mod:`mucaslam.nets.temporal`: a model reading only the thumbnail difference
gets the same number as one reading them all, without the phase correlation being run for it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mucaslam.nets import temporal
from mucaslam.nets.temporal import ALL_INPUTS, CameraHistory, TemporalConfig, motion, temporal_names, thumbnail


def _pair() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    scene = cv2.GaussianBlur((rng.random((300, 420)) * 255).astype(np.uint8), (0, 0), 2)
    cfg = TemporalConfig()
    return thumbnail(scene[:240, :320], cfg), thumbnail(scene[12:252, 30:350], cfg)


def test_diff_alone_matches_the_full_measurement_and_skips_the_phase_correlation(monkeypatch: pytest.MonkeyPatch):
    prev, cur = _pair()
    full = motion(prev, cur)
    assert set(full) == set(ALL_INPUTS) and full["shift"] > 0
    calls: list[int] = []
    real = cv2.phaseCorrelate
    monkeypatch.setattr(temporal.cv2, "phaseCorrelate", lambda *a: calls.append(1) or real(*a))
    assert motion(prev, cur, ("log_diff",)) == {"log_diff": full["log_diff"]} and not calls
    motion(prev, cur, ("log_diff", "overlap"))
    assert calls == [1]


def test_a_diff_history_row_is_the_full_rows_diff_column():
    prev, cur = _pair()
    rows = {}
    for inputs in (("log_diff",), ALL_INPUTS):
        cfg = TemporalConfig(inputs=inputs)
        history = CameraHistory(cfg)
        history.update(cv2.resize(prev, (320, 240)), 0, 0)
        row, reason = history.update(cv2.resize(cur, (320, 240)), 50_000_000, 1)
        assert reason is None and row[0] == 1.0
        rows[inputs] = dict(zip(temporal_names(cfg), row.tolist(), strict=True))
    assert rows[("log_diff",)]["t_log_diff"] == rows[ALL_INPUTS]["t_log_diff"] > 0


@pytest.mark.parametrize(("shape", "reused"), [
    ((480, 640, 3), True), ((480, 640), True), ((360, 640), True), ((720, 1280, 3), True), ((481, 641, 3), True),
    ((240, 320), True), ((384, 512, 3), False), ((241, 321), False), ((483, 640), False)])
def test_a_thumbnail_from_the_measurement_pyramid_is_the_same_pixels_or_none(shape, reused):
    """The selector makes a temporal model's thumbnails from the measurements' middle grey level; where that
    level is not a step of the thumbnail's own halving chain it is refused, so the numbers never change."""
    from mucaslam.nets.measurements import FeatureConfig, batch_features

    rng = np.random.default_rng(len(shape) + shape[1])
    image = cv2.GaussianBlur((rng.random(shape) * 255).astype(np.uint8), (0, 0), 1.5)
    levels: list = [None]
    batch_features([image], FeatureConfig(), levels=levels)
    cfg = TemporalConfig()
    made = None if levels[0] is None else temporal.thumbnail_from_level(levels[0], image.shape, cfg)
    if made is not None:
        np.testing.assert_array_equal(made, thumbnail(image, cfg))
    # reused where the 320 px level came from halvings and its middle level is the chain's next step
    assert (made is not None) == reused, shape
