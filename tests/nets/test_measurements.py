import cv2
import numpy as np
import pytest

from mucaslam.core.errors import ModelError
from mucaslam.nets.measurements import (
    FeatureConfig,
    Level,
    batch_features,
    feature_names,
    features_from_jsonable,
    features_to_jsonable,
    frame_features,
)


def _textured(seed: int = 0, size: tuple[int, int] = (640, 480)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    w, h = size
    return cv2.resize(rng.integers(0, 256, (h // 6, w // 6), dtype=np.uint8), (w, h), interpolation=cv2.INTER_LINEAR)


def test_blank_frame_has_no_corners_and_textured_frame_has_many():
    names = feature_names(FeatureConfig())
    blank = dict(zip(names, frame_features(np.full((480, 640), 120, np.uint8)), strict=True))
    rich = dict(zip(names, frame_features(_textured()), strict=True))
    for key in ("log_fast_fine_ge20", "log_grad_mid", "log_lap_mid", "contrast"):
        assert blank[key] == 0.0, key
        assert rich[key] > 0.0, key
    assert rich["log_fast_fine_ge20"] > np.log1p(500)
    assert rich["log_fast_fine_ge20"] >= rich["log_fast_fine_ge25"] >= rich["log_fast_fine_ge40"]


def test_features_shape_colour_and_size_independence():
    grey = _textured(1)
    feats = frame_features(grey)
    assert feats.shape == (len(feature_names(FeatureConfig())),) and feats.dtype == np.float32
    np.testing.assert_allclose(frame_features(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)), feats, atol=1e-6)
    # a 1280x960 camera is halved to the same 320 px pyramid; a small frame is resized up, not refused
    big = cv2.resize(grey, (1280, 960), interpolation=cv2.INTER_NEAREST)
    assert np.isfinite(frame_features(big)).all()
    assert np.isfinite(frame_features(_textured(2, (100, 75)))).all()


def test_batch_features_empty_and_stacked():
    cfg = FeatureConfig(width=160)
    assert batch_features([], cfg).shape == (0, len(feature_names(cfg)))
    out = batch_features([_textured(0), _textured(1)], cfg)
    assert out.shape == (2, len(feature_names(cfg)))
    np.testing.assert_array_equal(out[1], frame_features(_textured(1), cfg))


def test_bad_input_and_config_are_named():
    with pytest.raises(ModelError, match="uint8"):
        frame_features(np.zeros((48, 64), np.float32))
    with pytest.raises(ModelError, match="too small"):
        FeatureConfig(width=8)
    with pytest.raises(ModelError, match="fast_threshold"):
        FeatureConfig(fast_threshold=0)
    with pytest.raises(ModelError, match="strengths"):
        FeatureConfig(fast_threshold=30, strengths=(20,))


def test_sidecar_round_trip_refuses_other_versions_and_names():
    cfg = FeatureConfig(width=256, fast_threshold=25, strengths=(25, 35))
    data = features_to_jsonable(cfg)
    assert data["kind"] == "features" and data["names"] == list(feature_names(cfg))
    assert features_from_jsonable(data) == cfg
    with pytest.raises(ModelError, match="version"):
        features_from_jsonable({**data, "version": 0})
    with pytest.raises(ModelError, match="names"):
        features_from_jsonable({**data, "names": ["something_else"]})


def test_shipped_default_model_matches_these_measurements():
    """The shipped default must load with this code (a measurement change needs a retrained default)."""
    pytest.importorskip("onnxruntime")
    from mucaslam.select.selector import Selector

    sel = Selector.load(None)
    assert sel.meta.preset == "features-mlp" and sel.meta.head == "regress"
    blank, rich = np.full((480, 640), 120, np.uint8), _textured(3)
    scores = sel.score_images([blank, rich, cv2.cvtColor(rich, cv2.COLOR_GRAY2BGR)])
    assert scores.shape == (3,) and np.isfinite(scores).all()
    assert scores[1] > scores[0] + 2.0  # a textured frame is predicted many times the good features of a wall
    assert scores[2] == pytest.approx(scores[1], abs=1e-5)


def test_border_corners_are_not_counted():
    """Corners within fast_border of the fine level's edge are left out, as ORB leaves them out."""
    frame = np.full((480, 640), 120, np.uint8)
    frame[:, :20] = _textured(4)[:, :20]  # texture only in a 20 px strip = 10 px at the 320 px level
    names = feature_names(FeatureConfig())
    with_border = dict(zip(names, frame_features(frame, FeatureConfig(fast_border=16)), strict=True))
    without = dict(zip(names, frame_features(frame, FeatureConfig(fast_border=0)), strict=True))
    assert with_border["log_fast_fine_ge20"] == 0.0 < without["log_fast_fine_ge20"]
    assert with_border["log_lap_mid"] == without["log_lap_mid"] > 0  # only the corner counts skip the border
    sliver = _textured(5, (640, 40))  # 20 rows at 320 px: the border shrinks so that 8 rows stay
    assert frame_features(sliver, FeatureConfig(fast_border=16))[0] > 0
    with pytest.raises(ModelError, match="fast_border"):
        FeatureConfig(width=64, fast_border=17)


def test_laplacian_level_and_old_sidecars():
    fine = FeatureConfig(laplacian=Level.FINE)
    assert "log_lap_fine" in feature_names(fine) and "log_lap_mid" not in feature_names(fine)
    assert features_from_jsonable(features_to_jsonable(fine)) == fine
    assert FeatureConfig().laplacian is Level.MID  # version 6: the Laplacian on the 160 px level
    old = features_to_jsonable(FeatureConfig(laplacian=Level.FINE))  # a version-5 sidecar (the old default)
    with pytest.raises(ModelError, match="version 5 is not 7; retrain"):
        features_from_jsonable({**old, "version": 5})
    # version 7 added temporal measurements after the single-frame ones, which are version 6's: a
    # version-6 sidecar (the previous default) still reads
    assert features_from_jsonable({**old, "version": 6}) == FeatureConfig(laplacian=Level.FINE)


def test_threaded_batches_measure_the_same():
    frames = [_textured(k) for k in range(5)] + [np.full((360, 640), 90, np.uint8)]
    serial = batch_features(frames)
    np.testing.assert_array_equal(batch_features(frames, workers=2), serial)
    np.testing.assert_array_equal(serial[5], frame_features(frames[5]))


def test_colour_frames_go_grey_before_halving():
    bgr = np.stack([_textured(6), _textured(7), _textured(8)], axis=-1)
    grey_first = cv2.resize(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), (320, 240), interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(frame_features(bgr), frame_features(grey_first))
