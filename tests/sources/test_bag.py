"""Real ROS 1 / ROS 2 (sqlite3, mcap) bags written with rosbags, read back through mucaslam.sources.bag."""

from __future__ import annotations

import logging
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from mucaslam.core.errors import ImageDecodeError, SourceError
from mucaslam.core.types import Camera, Rig
from mucaslam.sources import detect_kind, open_dataset
from mucaslam.sources.bag import BagSequence
from mucaslam.sources.bagsplit import open_bag
from rosbag_writer import T0_NS, CamSpec, expected_image, six_cameras, source_bgr, write_bag

PERIOD = 50_000_000
STORAGES = ("ros1", "sqlite3", "mcap")


def _bag_path(root: Path, storage: str, stem: str = "run") -> Path:
    return root / (f"{stem}.bag" if storage == "ros1" else f"{stem}_{storage}")


@pytest.fixture(scope="module", params=STORAGES)
def six_cam_bag(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    path = _bag_path(tmp_path_factory.mktemp(request.param), request.param)
    write_bag(path, request.param, six_cameras())
    return request.param, path


def _only_sequence(path: Path, **kw: object) -> BagSequence:
    ds = open_bag(path, **kw)  # type: ignore[arg-type]
    assert len(ds.sequences) == 1
    seq = next(iter(ds.sequences.values()))
    assert isinstance(seq, BagSequence)
    return seq


def test_six_cameras_counts_gaps_and_stamps(six_cam_bag: tuple[str, Path]) -> None:
    _storage, path = six_cam_bag
    assert detect_kind(path) == "bag"
    ds = open_dataset(path)
    seq = ds.sequence(path.stem)
    assert ds.rig.names == ("cam0", "cam1", "cam2", "cam3", "cam4", "cam5")
    assert [seq.frame_count(c) for c in ds.rig.names] == [10, 10, 9, 10, 10, 10]
    # header stamps, not the bag's receive time (+2 ms)
    np.testing.assert_array_equal(seq.timestamps("cam1"), T0_NS + np.arange(10) * PERIOD + 1_000_000)
    assert seq.rate_hz("cam0") == pytest.approx(20.0)
    plan = seq.sync()
    assert len(plan.timestamps) == 10
    assert plan.report.complete_sets == 9
    assert plan.report.gaps["cam2"] == 1 and plan.report.unmatched["cam2"] == 0
    assert plan.report.max_skew_ns == 5_500_000  # cam5 +4 ms against cam3 -1.5 ms
    sets = list(seq.framesets())
    assert [s.missing for s in sets] == [()] * 3 + [("cam2",)] + [()] * 6
    assert sets[4].frames["cam2"] is not None and sets[4].frames["cam2"].index == 3


def test_six_cameras_pixels(six_cam_bag: tuple[str, Path]) -> None:
    _, path = six_cam_bag
    seq = _only_sequence(path)
    specs = six_cameras()
    for c, spec in enumerate(specs):
        for frame in seq.frames(spec.name):
            number = frame.index + (1 if spec.drop and frame.index >= spec.drop[0] else 0)
            want = expected_image(spec, c, number, 64, 48)
            got = frame.load()
            assert got.dtype == np.uint8 and got.shape == want.shape, spec.name
            if spec.encoding == "jpeg":
                assert np.abs(got.astype(int) - want).mean() < 4.0
            else:
                np.testing.assert_array_equal(got, want, err_msg=f"{spec.name} frame {frame.index}")


def test_rig_from_camera_info(six_cam_bag: tuple[str, Path]) -> None:
    _, path = six_cam_bag
    rig = open_bag(path).rig
    for c, cam in enumerate(rig.cameras):
        assert (cam.width, cam.height) == (64, 48)
        assert cam.fx == pytest.approx(0.8 * 64 + c) and cam.fy == pytest.approx(0.8 * 64 + c + 1)
        assert (cam.cx, cam.cy) == (32.0, 24.0)
        assert cam.distortion_model.value == "radtan"
        assert cam.distortion == pytest.approx((0.1, -0.05, 0.001, 0.002, 0.0))
        assert cam.rate_hz == pytest.approx(20.0)
    assert rig.camera("cam5").topic == "/cam5/image_raw/compressed"


def test_single_pass_stream_has_every_frame_once(six_cam_bag: tuple[str, Path]) -> None:
    _, path = six_cam_bag
    seq = _only_sequence(path)
    seen: dict[str, list[int]] = {}
    for frame in seq.iter_all_frames():
        seen.setdefault(frame.camera, []).append(frame.index)
        assert isinstance(frame.loader.args[0], bytes)  # type: ignore[attr-defined]
    assert {c: sorted(v) for c, v in seen.items()} == {c: list(range(seq.frame_count(c))) for c in seq.rig.names}


def test_bare_mcap_file_opens(tmp_path: Path) -> None:
    folder = write_bag(tmp_path / "rec", "mcap", six_cameras()[:2])
    bare = tmp_path / "bare.mcap"
    shutil.copy(next(folder.glob("*.mcap")), bare)
    seq = _only_sequence(bare)
    assert seq.name == "bare" and [seq.frame_count(c) for c in seq.rig.names] == [10, 10]
    np.testing.assert_array_equal(next(seq.frames("cam1")).load(), expected_image(CamSpec("cam1"), 1, 0, 64, 48))


@pytest.mark.parametrize("storage", ["ros1", "mcap"])
def test_encodings_padding_and_endianness(tmp_path: Path, storage: str) -> None:
    specs = [
        CamSpec("a", "mono16", bigendian=True),
        CamSpec("b", "mono16", pad=6),
        CamSpec("c", "rgb8", pad=5),
        CamSpec("d", "bgra8"),
        CamSpec("e", "rgba8"),
        CamSpec("f", "bayer_rggb8", info=False),
    ]
    path = write_bag(_bag_path(tmp_path, storage), storage, specs, n_frames=2)
    seq = _only_sequence(path)
    for c, spec in enumerate(specs):
        got = next(seq.frames(spec.name)).load()
        if spec.encoding == "bayer_rggb8":
            want = source_bgr(c, 0, 64, 48)
            err = np.abs(got.astype(int) - want)[2:-2, 2:-2]
            assert got.shape == (48, 64, 3) and np.median(err) <= 4, np.median(err)
        else:
            np.testing.assert_array_equal(got, expected_image(spec, c, 0, 64, 48), err_msg=spec.encoding)
    guessed = seq.rig.camera("f")  # no CameraInfo: size from the first frame
    assert (guessed.width, guessed.height, guessed.fx) == (64, 48, pytest.approx(0.8 * 64))


def test_unknown_encoding_names_topic_and_stamp(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "odd.bag", "ros1", [CamSpec("cam0", "yuv420")], n_frames=2)
    seq = _only_sequence(path)
    assert any("camera cam0: /cam0/image_raw (first message): unknown image encoding 'yuv420'" in w
               for w in seq.warnings)  # told at open time already
    frame = next(seq.frames("cam0"))
    with pytest.raises(ImageDecodeError, match=r"/cam0/image_raw@1700000000000000000.*unknown image encoding 'yuv420'"):
        frame.load()


def test_corrupt_jpeg_names_topic_and_stamp(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "bad.bag", "ros1", [CamSpec("cam0", "jpeg")], n_frames=3, corrupt=("cam0", 1))
    frames = list(_only_sequence(path).frames("cam0"))
    assert frames[0].load().shape == (48, 64, 3)
    with pytest.raises(ImageDecodeError, match=rf"/cam0/image_raw/compressed@{T0_NS + PERIOD}.*corrupt jpeg"):
        frames[1].load()


def test_missing_topic_lists_the_image_topics(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "two.bag", "ros1", six_cameras()[:2], n_frames=2)
    with pytest.raises(SourceError, match=r"/cam9/image_raw \(camera cam9\) is not in the bag.*/cam0/image_raw"):
        open_bag(path, topics={"cam9": "/cam9/image_raw"})
    with pytest.raises(SourceError, match=r"/rosout_text \(camera x\) is a std_msgs/msg/String, not an image"):
        open_bag(path, topics={"x": "/rosout_text"})


def test_empty_bags(tmp_path: Path) -> None:
    from rosbags.rosbag1 import Writer

    with Writer(tmp_path / "empty.bag"):
        pass
    with pytest.raises(SourceError, match="is empty"):
        open_bag(tmp_path / "empty.bag")
    no_images = write_bag(tmp_path / "text.bag", "ros1", [CamSpec("cam0", drop=(0, 1))], n_frames=2)
    with pytest.raises(SourceError, match=r"no sensor_msgs/Image or CompressedImage topics.*/rosout_text"):
        open_bag(no_images)


def test_backwards_and_duplicate_stamps_are_repaired_and_counted(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = write_bag(tmp_path / "messy.bag", "ros1", [CamSpec("cam0"), CamSpec("cam1")], n_frames=8,
                     shuffle=("cam0", 4), duplicate=("cam1", 2))
    with caplog.at_level(logging.WARNING, logger="mucaslam"):
        seq = _only_sequence(path)
    assert any("1 message(s) arrived with a stamp earlier" in w for w in seq.warnings)
    assert any("1 message(s) repeat an earlier header stamp and were dropped" in w for w in seq.warnings)
    assert "repeat an earlier header stamp" in caplog.text
    assert seq.frame_count("cam0") == 8 and seq.frame_count("cam1") == 8
    frames = list(seq.frames("cam0"))
    assert [f.index for f in frames] == list(range(8))
    assert [f.timestamp_ns for f in frames] == sorted(f.timestamp_ns for f in frames)
    np.testing.assert_array_equal(frames[4].load(), expected_image(CamSpec("cam0"), 0, 4, 64, 48))
    dup = next(f for f in seq.frames("cam1") if f.index == 2)
    np.testing.assert_array_equal(dup.load(), expected_image(CamSpec("cam1"), 1, 2, 64, 48))  # the first copy
    order: dict[str, list[int]] = {}
    for f in seq.iter_all_frames():
        order.setdefault(f.camera, []).append(f.index)
    assert order == {"cam0": list(range(8)), "cam1": list(range(8))}  # per camera in index order
    assert len(list(seq.framesets())) == 8


def test_camera_that_stops_halfway_is_a_counted_gap(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "stop.bag", "ros1", [CamSpec("cam0"), CamSpec("cam1", stop_after=5)], n_frames=20)
    seq = _only_sequence(path)
    assert any("camera cam1 stops at" in w and "after 5 frames" in w for w in seq.warnings)
    plan = seq.sync()
    assert plan.report.gaps == {"cam0": 0, "cam1": 15}
    assert len(list(seq.framesets())) == 20


def test_topic_option_and_given_rig(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = write_bag(tmp_path / "map.bag", "ros1", six_cameras(), n_frames=3)
    ds = open_bag(path, topics={"left": "/cam3/image_raw", "right": "/cam5/image_raw/compressed"})
    assert ds.rig.names == ("left", "right")
    assert ds.rig.camera("left").fx == pytest.approx(0.8 * 64 + 3)  # CameraInfo of /cam3
    seq = ds.sequence("map")
    np.testing.assert_array_equal(next(seq.frames("left")).load(), expected_image(six_cameras()[3], 3, 0, 64, 48))
    rig = Rig(cameras=(Camera("cam4", 64, 48, 10.0, 10.0, 5.0, 5.0), Camera("cam1", 64, 48, 20.0, 20.0, 5.0, 5.0)))
    with caplog.at_level(logging.WARNING, logger="mucaslam"):
        given = open_bag(path, rig=rig)
    assert given.rig is rig and given.sequence("map").frame_count("cam4") == 3
    assert "'/cam0/image_raw', '/cam2/image_raw'" in caplog.text and "are left out" in caplog.text
    with pytest.raises(SourceError, match=r"rig camera 'front' has no topic"):
        open_bag(path, rig=Rig(cameras=(Camera("front", 64, 48, 1.0, 1.0, 1.0, 1.0),)))


def test_folder_of_bags_is_one_dataset(tmp_path: Path) -> None:
    for stem in ("seq1", "seq2"):
        write_bag(tmp_path / f"{stem}.bag", "ros1", six_cameras()[:3], n_frames=4)
    assert detect_kind(tmp_path) == "bag"
    ds = open_dataset(tmp_path)
    assert sorted(ds.sequences) == ["seq1", "seq2"] and len(ds.rig) == 3
    assert all(len(s) == 4 for s in ds.sequences.values())


def test_split_ros1_bags_are_one_sequence(tmp_path: Path) -> None:
    cams = six_cameras()[:3]
    for part, first in enumerate((0, 4, 8)):
        write_bag(tmp_path / f"run_{part}.bag", "ros1", cams, n_frames=4, first_frame=first)
    write_bag(tmp_path / "other.bag", "ros1", cams, n_frames=3)
    ds = open_dataset(tmp_path)
    assert sorted(ds.sequences) == ["other", "run"]
    run = ds.sequence("run")
    assert run.frame_count("cam0") == 12 and len(run) == 12
    stamps = run.timestamps("cam0")
    assert stamps.tolist() == [T0_NS + i * PERIOD for i in range(12)]
    streamed = [f for f in run.frames("cam0")]
    assert [f.index for f in streamed] == list(range(12))
    assert [f.timestamp_ns for f in streamed] == stamps.tolist()
    got = streamed[5].load()  # frame 5 lives in run_1.bag, where it is local frame 1
    np.testing.assert_array_equal(got, expected_image(cams[0], 0, 5, 64, 48))
    direct = run.frame("cam0", 9)  # random access crosses into run_2.bag
    assert direct.index == 9 and direct.timestamp_ns == stamps[9]
    np.testing.assert_array_equal(direct.load(), expected_image(cams[0], 0, 9, 64, 48))
    every = list(run.iter_all_frames())  # cam2 of six_cameras() drops its frame 3
    assert len(every) == sum(run.frame_count(c.name) for c in cams) == 35
    for cam in ("cam0", "cam1", "cam2"):
        assert [f.index for f in every if f.camera == cam] == list(range(run.frame_count(cam)))


def test_overlapping_split_names_stay_separate(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    cams = six_cameras()[:2]
    for part in (0, 1):  # same stamps twice: not one recording cut in two
        write_bag(tmp_path / f"cam_test_{part}.bag", "ros1", cams, n_frames=3)
    with caplog.at_level(logging.WARNING):
        ds = open_dataset(tmp_path)
    assert sorted(ds.sequences) == ["cam_test_0", "cam_test_1"]
    assert "overlap" in caplog.text


def test_zero_header_stamps_fall_back_to_receive_time(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = write_bag(tmp_path / "zero.bag", "ros1", [CamSpec("cam0"), CamSpec("cam1", zero_stamps=True)], n_frames=4)
    with caplog.at_level(logging.WARNING, logger="mucaslam"):
        seq = _only_sequence(path)
    assert "/cam1/image_raw: header stamps are zero; using the bag's receive time" in caplog.text
    np.testing.assert_array_equal(seq.timestamps("cam1"), T0_NS + np.arange(4) * PERIOD + 2_000_000 + 1000)
    assert [f.timestamp_ns for f in seq.frames("cam1")] == list(seq.timestamps("cam1"))
    assert seq.sync().report.complete_sets == 4


def test_random_access_matches_the_stream(six_cam_bag: tuple[str, Path]) -> None:
    _, path = six_cam_bag
    seq = _only_sequence(path)
    for cam in ("cam2", "cam5"):
        streamed = list(seq.frames(cam))
        for i in (len(streamed) - 1, 0, 4):
            got = seq.frame(cam, i)
            assert (got.index, got.timestamp_ns, got.origin) == (i, streamed[i].timestamp_ns, streamed[i].origin)
            np.testing.assert_array_equal(got.load(), streamed[i].load())
    with pytest.raises(SourceError, match="camera cam2 has 9 frames, no frame 9"):
        seq.frame("cam2", 9)
    seq.close()
    assert seq.frame("cam0", 1).timestamp_ns == T0_NS + PERIOD  # reopens after close
    seq.close()


def test_random_access_after_repairs_and_pickling(tmp_path: Path) -> None:
    import pickle

    path = write_bag(tmp_path / "messy2.bag", "ros1", [CamSpec("cam0"), CamSpec("cam1")], n_frames=6,
                     shuffle=("cam0", 2), duplicate=("cam1", 3))
    seq = pickle.loads(pickle.dumps(_only_sequence(path)))
    for cam in ("cam0", "cam1"):
        for f in seq.frames(cam):
            np.testing.assert_array_equal(seq.frame(cam, f.index).load(), f.load())
    frame = pickle.loads(pickle.dumps(seq.frame("cam1", 3)))  # FrameRefs travel to worker processes
    np.testing.assert_array_equal(frame.load(), expected_image(CamSpec("cam1"), 1, 3, 64, 48))
    seq.close()


@pytest.mark.parametrize("storage", ["ros1", "mcap"])
def test_truncated_bag_says_how_to_repair(tmp_path: Path, storage: str) -> None:
    written = write_bag(_bag_path(tmp_path, storage, "full"), storage, six_cameras()[:2], n_frames=4)
    source = written if storage == "ros1" else next(written.glob("*.mcap"))
    cut = tmp_path / f"cut{source.suffix}"
    cut.write_bytes(source.read_bytes()[: source.stat().st_size * 3 // 4])
    hint = "rosbag reindex cut.bag" if storage == "ros1" else "mcap recover cut.mcap"
    with pytest.raises(SourceError, match=rf"cannot open bag {re.escape(str(cut))}: .*{hint}"):
        open_bag(cut)


def test_kalibr_rostopics_pick_the_topics(tmp_path: Path) -> None:
    import dataclasses

    from mucaslam.core.rig import default_rig, load_rig, save_kalibr

    path = write_bag(tmp_path / "k.bag", "ros1", six_cameras(), n_frames=3)
    base = default_rig(n_cameras=2, width=64, height=48)
    cams = (dataclasses.replace(base.cameras[0], topic="/cam5/image_raw/compressed"),
            dataclasses.replace(base.cameras[1], topic="/cam1/image_raw"))
    rig = load_rig(save_kalibr(Rig(cameras=cams), tmp_path / "camchain.yaml"))
    seq = open_bag(path, rig=rig).sequence("k")
    assert seq.rig.names == ("cam0", "cam1")
    got = next(seq.frames("cam0")).load()  # kalibr cam0 reads /cam5 (JPEG)
    assert np.abs(got.astype(int) - expected_image(six_cameras()[5], 5, 0, 64, 48)).mean() < 4.0
