"""A temporal selector's per-camera history: gaps, drops, restarts, absent cameras, and one implementation
whether frames come offline (``mucaslam select``) or one frame set at a time (a live node)."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from mucaslam.core.errors import ModelError  # noqa: E402
from mucaslam.core.types import FrameRef, FrameSet  # noqa: E402
from mucaslam.nets import features_mlp  # noqa: E402
from mucaslam.nets.measurements import (  # noqa: E402
    FeatureConfig,
    feature_names,
    features_from_jsonable,
    features_to_jsonable,
    frame_features,
)
from mucaslam.nets.temporal import CameraHistory, Fallback, TemporalConfig, temporal_names  # noqa: E402
from mucaslam.select.selector import Selector  # noqa: E402

PERIOD = 50_000_000  # 20 Hz


def _scene(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    big = cv2.GaussianBlur((rng.random((600, 900)) * 255).astype(np.uint8), (0, 0), 3)
    return cv2.normalize(big, None, 0, 255, cv2.NORM_MINMAX)


def _frame(scene: np.ndarray, shift: int) -> np.ndarray:
    return np.ascontiguousarray(scene[40:280, 20 + shift:340 + shift])


@pytest.fixture(scope="module")
def temporal_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    fcfg = FeatureConfig(temporal=TemporalConfig())
    torch.manual_seed(0)
    net = features_mlp.FeatureNet(len(feature_names(fcfg)), (8,), prior=1).eval()
    path = tmp_path_factory.mktemp("tm") / "model.safetensors"
    return features_mlp.save(net, path, fcfg, 350.0, frame_period_s={"min": 0.04, "median": 0.05, "max": 0.06})


def test_history_falls_back_on_first_drop_gap_restart_and_size():
    scene = _scene()
    h = CameraHistory(TemporalConfig())
    reasons = []
    steps = [(0, 0, 0), (1, PERIOD, 4), (2, 2 * PERIOD, 8), (4, 4 * PERIOD, 12),  # index 3 dropped
             (5, 5 * PERIOD, 16), (6, 9 * PERIOD, 20),  # a gap of 4 periods with consecutive indices
             (7, 10 * PERIOD, 24), (0, 11 * PERIOD, 28),  # the stream restarts
             (1, 12 * PERIOD, 32)]
    for index, stamp, shift in steps:
        row, reason = h.update(_frame(scene, shift), stamp, index)
        assert row.shape == (len(temporal_names(TemporalConfig())),) and np.isfinite(row).all()
        assert (row[0] == 1.0) == (reason is None)
        if reason is not None:
            assert not row.any()
        reasons.append(reason)
    assert reasons == [Fallback.FIRST, None, None, Fallback.DROPPED, None, Fallback.GAP, None, Fallback.RESTART, None]
    _, reason = h.update(np.zeros((100, 120), np.uint8), 13 * PERIOD, 2)
    assert reason is Fallback.SIZE
    row, reason = h.update(np.zeros((100, 120), np.uint8), 14 * PERIOD, 3)  # flat frames: no NaN
    assert reason is None and np.isfinite(row).all()


def test_motion_measurements_see_a_shift():
    scene = _scene(1)
    h = CameraHistory(TemporalConfig())
    h.update(_frame(scene, 0), 0, 0)
    still, _ = h.update(_frame(scene, 0), PERIOD, 1)
    moved, _ = h.update(_frame(scene, 40), 2 * PERIOD, 2)
    names = temporal_names(TemporalConfig())
    assert still[names.index("t_shift")] < 0.01 < moved[names.index("t_shift")]
    assert still[names.index("t_overlap")] > 0.99 > moved[names.index("t_overlap")]
    assert moved[names.index("t_log_diff")] > still[names.index("t_log_diff")]


def _frameset(i: int, images: dict[str, np.ndarray | None], index_of: dict[str, int]) -> FrameSet:
    frames = {cam: None if img is None else FrameRef(cam, 1_000 + i * PERIOD, index_of[cam], f"{cam}:{i}",
                                                     loader=lambda img=img: img)
              for cam, img in images.items()}
    return FrameSet(i, 1_000 + i * PERIOD, frames)


def _feed():
    scene = _scene(2)
    cams = ("a", "b", "c")
    sets = []
    for i in range(8):
        images: dict[str, np.ndarray | None] = {c: _frame(scene, 5 * i * (k + 1)) for k, c in enumerate(cams)}
        if i in (3, 4):
            images["b"] = None  # b is missing for two sets, then comes back
        sets.append((i, images, {c: i for c in cams}))
    return sets


def test_selector_keeps_history_and_counts_fallbacks(temporal_model: Path):
    sel = Selector.load(temporal_model)
    assert sel.history is not None
    for i, images, idx in _feed():
        choice = sel.choose(_frameset(i, images, idx))
        assert all(math.isfinite(s.score) for s in choice.scores if images[s.camera] is not None)
    counts = sel.history.counts
    # a, c: 1 first + 7 with history each; b: first, history in sets 1, 2, 6, 7, dropped in set 5
    assert counts["first"] == 3
    assert counts["dropped"] == 1  # b's index jumped from 2 to 5
    assert counts["with_history"] == 7 + 7 + 4
    assert sel.history.fallbacks() == 4
    sel.reset()
    sel.choose(_frameset(0, _feed()[0][1], {"a": 0, "b": 0, "c": 0}))
    assert sel.history.counts["first"] == 6  # a reset forgets every camera


def test_absent_camera_with_plain_images_comes_back_without_history(temporal_model: Path):
    sel = Selector.load(temporal_model)
    scene = _scene(3)
    sel.score({"a": _frame(scene, 0), "b": _frame(scene, 0)})
    sel.score({"a": _frame(scene, 4), "b": None})
    sel.score({"a": _frame(scene, 8), "b": _frame(scene, 8)})
    assert sel.history is not None and sel.history.counts["absent"] == 1 and sel.history.counts["with_history"] == 2


def test_a_frame_set_with_no_camera_present_makes_every_camera_absent(temporal_model: Path):
    """A set where every frame is missing still counts: the cameras come back without history, not against the
    frame before the empty set."""
    sel = Selector.load(temporal_model)
    scene = _scene(3)
    sel.score({"a": _frame(scene, 0), "b": _frame(scene, 0)})
    empty = sel.score({"a": None, "b": None})
    assert all(math.isnan(s.score) for s in empty)
    back = sel.score({"a": _frame(scene, 8), "b": _frame(scene, 8)})
    assert sel.history is not None and sel.history.counts["absent"] == 2 and sel.history.counts["with_history"] == 0
    fresh = Selector.load(temporal_model).score({"a": _frame(scene, 8), "b": _frame(scene, 8)})
    assert [s.score for s in back] == pytest.approx([s.score for s in fresh])  # their single-frame cue


def test_offline_and_live_feeds_choose_the_same_cameras(temporal_model: Path):
    """One Selector object, fed whole (as `mucaslam select` does) or set by set with fresh FrameRefs (as the
    ROS node's to_frameset does), gives the same scores and choices; score_images is the single-frame cue."""
    feed = _feed()
    offline = Selector.load(temporal_model)
    live = Selector.load(temporal_model)
    a = [offline.choose(_frameset(i, imgs, idx)) for i, imgs, idx in feed]
    b = []
    for i, imgs, idx in feed:  # live: each set built when it arrives, from copies of the images
        b.append(live.choose(_frameset(i, {c: None if v is None else v.copy() for c, v in imgs.items()}, idx),
                             timestamp_ns=1_000 + i * PERIOD, index=i))
    assert [c.chosen for c in a] == [c.chosen for c in b]
    np.testing.assert_allclose([s.score for c in a for s in c.scores], [s.score for c in b for s in c.scores],
                               equal_nan=True)
    # the temporal scores differ from the single-frame fallback once there is motion
    single = offline.score_images([feed[5][1]["a"]])
    assert not np.isclose(single[0], a[5].scores[0].score)


def test_rate_outside_training_warns_once(temporal_model: Path, caplog: pytest.LogCaptureFixture):
    sel = Selector.load(temporal_model)
    scene = _scene(4)
    with caplog.at_level(logging.WARNING):
        for i in range(10):
            ref = FrameRef("a", i * 1_000_000_000, i, "a", loader=lambda i=i: _frame(scene, i))
            sel.score(FrameSet(i, i * 1_000_000_000, {"a": ref}))
    assert sum("outside" in r.message for r in caplog.records) == 1


def test_sidecar_refuses_features_computed_another_way(temporal_model: Path):
    import json

    data = json.loads(temporal_model.with_suffix(".json").read_text())["input"]
    assert data["temporal"]["frame_period_s"]["median"] == 0.05
    assert features_from_jsonable(data) == FeatureConfig(temporal=TemporalConfig())
    for change in ({"version": 99}, {"names": ["t_has_prev"]}, {"inputs": ["optical_flow"]}):
        bad = dict(data, temporal=dict(data["temporal"], **change))
        with pytest.raises(ModelError):
            features_from_jsonable(bad)
    with pytest.raises(ModelError):  # a version-6 sidecar cannot carry temporal inputs
        features_from_jsonable(dict(data, version=6))
    v6 = features_to_jsonable(FeatureConfig())
    assert "temporal" not in v6 and features_from_jsonable(dict(v6, version=6)) == FeatureConfig()
    fewer = dict(data, temporal=dict(data["temporal"], inputs=["log_diff"], names=["t_has_prev", "t_log_diff"]))
    with pytest.raises(ModelError):  # the names then differ from the weights' measurement count
        Selector.load(_rewrite(temporal_model, fewer))


def _rewrite(model: Path, input_json: dict) -> Path:
    import json
    import shutil

    folder = model.parent / "rewritten"
    folder.mkdir(exist_ok=True)
    shutil.copy(model, folder / model.name)
    side = json.loads(model.with_suffix(".json").read_text())
    side["input"] = dict(input_json, names=list(feature_names(features_from_jsonable(input_json))))
    (folder / "model.json").write_text(json.dumps(side))
    return folder / model.name


def test_mucaslam_select_and_a_frame_by_frame_feed_choose_the_same_cameras(temporal_model: Path, tmp_path: Path):
    _select_and_feed(temporal_model, tmp_path)


def test_mucaslam_select_without_a_model_runs_the_shipped_temporal_default_with_history(tmp_path: Path):
    """`mucaslam select DATA` with no flag: the shipped default keeps every camera's history, offline and fed
    frame set by frame set, and both choose the same cameras."""
    assert Selector.load(None).history is not None, "the shipped default is a temporal model"
    _select_and_feed(None, tmp_path)


def _select_and_feed(model: Path | None, tmp_path: Path) -> None:
    from mucaslam.core.choices import read_choices
    from mucaslam.core.rig import default_rig
    from mucaslam.core.sequence import iter_framesets
    from mucaslam.select.stage import SelectConfig, run
    from mucaslam.sources import open_dataset
    from mucaslam.sources.folder import FolderWriter

    rig = default_rig(n_cameras=3, width=320, height=240)
    writer = FolderWriter(tmp_path / "ds", rig)
    scenes = [_scene(10 + c) for c in range(3)]
    for i in range(8):
        for c, cam in enumerate(rig.names):
            if c == 1 and i == 4:
                continue  # a dropped frame
            writer.write("seq1", cam, 1_000_000_000 + i * PERIOD, _frame(scenes[c], (3 * c + 2) * i))
    out = run(SelectConfig(dataset=tmp_path / "ds", out=tmp_path / "c.parquet", model=model, stream=False))
    df, meta = read_choices(out)
    # a folder stream indexes the frames it has, so cam1's missing frame shows as a 2-period gap
    assert meta["history"]["first"] == 3 and meta["history"]["gap"] == 1
    offline = [tuple(g[g.chosen].camera) for _, g in df.groupby("timestamp_ns", sort=True)]
    live = Selector.load(model)
    seq = open_dataset(tmp_path / "ds").sequence("seq1")
    fed = []
    for fs in iter_framesets(seq):  # as the node builds its sets: fresh FrameRefs of the arriving frames
        frames = {cam: None if ref is None else FrameRef(cam, ref.timestamp_ns, ref.index, f"live:{cam}",
                                                         loader=ref.load) for cam, ref in fs.frames.items()}
        fed.append(live.choose(FrameSet(fs.index, fs.timestamp_ns, frames)).chosen)
    assert fed == offline and len(fed) == 8
    assert live.history is not None and live.history.counts["with_history"] > 0


def test_selector_scores_equal_a_history_fed_frame_by_frame_from_full_frames(temporal_model: Path):
    """The selector's thumbnails come from the measurement pyramid where that is exact; its scores are those of
    a CameraHistory fed the full frames (the way training measures them), for frame sizes of both kinds."""
    fcfg = Selector.load(temporal_model).meta.input
    assert isinstance(fcfg, FeatureConfig) and fcfg.temporal is not None
    for size in ((640, 480), (512, 384)):
        scene = cv2.resize(_scene(7), (size[0] + 200, size[1] + 200))
        frames = [np.ascontiguousarray(scene[20:20 + size[1], 10 * k:10 * k + size[0]]) for k in range(4)]
        sel = Selector.load(temporal_model)
        got = [sel.score({"a": f})[0].score for f in frames]
        history = CameraHistory(fcfg.temporal)
        net, _ = features_mlp.load(temporal_model)
        want = []
        for f in frames:
            row, _ = history.update(f)
            x = np.concatenate([frame_features(f, fcfg)[:-len(row)], row])[None].astype(np.float32)
            with torch.inference_mode():
                want.append(float(net(torch.from_numpy(x))[0]))
        np.testing.assert_allclose(got, want, atol=1e-5)
