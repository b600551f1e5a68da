"""Per-camera video files: layouts, timestamps from frame index / fps, streaming decode."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from mucaslam.core.errors import SourceError
from mucaslam.core.rig import default_rig
from mucaslam.sources import detect_kind, open_dataset
from mucaslam.sources.video import open_video
from rosbag_writer import source_bgr
from source_files import write_video


def test_one_sequence_of_videos(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    for c, n in enumerate((12, 11, 12)):
        write_video(tmp_path / "walk" / f"cam{c}.mp4", c, n)
    assert detect_kind(tmp_path / "walk") == "video"
    with caplog.at_level(logging.WARNING, logger="mucaslam"):
        ds = open_dataset(tmp_path / "walk")
    assert "intrinsics are guessed" in caplog.text
    assert list(ds.sequences) == ["walk"] and ds.rig.names == ("cam0", "cam1", "cam2")
    assert ds.rig.camera("cam1").resolution == (64, 48) and ds.rig.camera("cam1").rate_hz == pytest.approx(15.0)
    seq = ds.sequence("walk")
    assert [seq.frame_count(c) for c in ds.rig.names] == [12, 11, 12]
    np.testing.assert_array_equal(seq.timestamps("cam0")[:3], [0, 66_666_667, 133_333_333])
    sets = list(seq.framesets())
    assert len(sets) == 12 and sets[-1].missing == ("cam1",)
    img = sets[5].frames["cam2"].load()  # type: ignore[union-attr]
    assert img.shape == (48, 64, 3) and np.abs(img.astype(int) - source_bgr(2, 5, 64, 48)).mean() < 12


def test_sequences_of_videos_with_fps_and_rig(tmp_path: Path) -> None:
    for seq in ("seq1", "seq2"):
        for c in range(2):
            write_video(tmp_path / seq / f"cam{c}.mp4", c, 6)
    rig = default_rig(n_cameras=2, width=64, height=48)
    ds = open_video(tmp_path, rig=rig, fps=20.0)
    assert sorted(ds.sequences) == ["seq1", "seq2"] and ds.rig is rig
    seq = ds.sequence("seq2")
    assert seq.rate_hz("cam1") == pytest.approx(20.0) and seq.timestamps("cam1")[-1] == 250_000_000
    assert sum(1 for _ in seq.iter_all_frames()) == 12
    with pytest.raises(SourceError, match=r"rig cameras \['cam2'\] have no video"):
        open_video(tmp_path, rig=default_rig(n_cameras=3, width=64, height=48))
    with pytest.raises(SourceError, match="fps must be positive"):
        open_video(tmp_path, fps=0.0)


def test_truncated_video_is_an_error(tmp_path: Path) -> None:
    path = write_video(tmp_path / "v" / "cam0.mp4", 0, 30)
    seq = open_video(path).sequence("v")
    assert seq.frame_count("cam0") == 30
    seq.counts["cam0"] = 40  # as if the index promised more frames than the file holds
    seq.pts_ns.pop("cam0", None)  # (stamped i / fps then, like a file without PTS)
    seq.timestamps.cache_clear()
    with pytest.raises(SourceError, match=r"cam0.mp4: decoding stopped at frame 30 of 40"):
        list(seq.frames("cam0"))


def test_variable_frame_rate_keeps_the_container_clock(tmp_path: Path) -> None:
    av = pytest.importorskip("av")
    from fractions import Fraction

    path = tmp_path / "vfr" / "cam0.mp4"
    path.parent.mkdir()
    times_ms = (0, 50, 100, 200, 250)  # 20 FPS with one frame dropped
    with av.open(str(path), "w") as out:
        stream = out.add_stream("mpeg4", rate=20)
        stream.width, stream.height, stream.pix_fmt = 64, 48, "yuv420p"
        stream.time_base = stream.codec_context.time_base = Fraction(1, 1000)
        rng = np.random.default_rng(0)
        for t in times_ms:
            frame = av.VideoFrame.from_ndarray(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), format="bgr24")
            frame.pts, frame.time_base = t, Fraction(1, 1000)
            for packet in stream.encode(frame):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    seq = open_video(path.parent).sequence("vfr")
    assert seq.timestamps("cam0").tolist() == [t * 1_000_000 for t in times_ms]
    assert [f.timestamp_ns for f in seq.frames("cam0")] == [t * 1_000_000 for t in times_ms]
    forced = open_video(path.parent, fps=20.0).sequence("vfr")  # --fps overrides the container's clock
    assert forced.timestamps("cam0").tolist() == [i * 50_000_000 for i in range(5)]
