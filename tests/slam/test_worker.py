"""ORB-SLAM3 worker subprocess: a textured sequence initialises; crashes are results, not exceptions."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyorbslam3", reason="slam extra (pyorbslam3) not installed")

from mucaslam.core.errors import SlamError
from mucaslam.core.rig import default_rig
from mucaslam.slam.settings import orbslam3_settings
from mucaslam.slam.vocab import build_vocabulary
from mucaslam.slam.vocab_stage import orb_descriptors
from mucaslam.slam.worker import CRASHED, SlamWorker, process_cpu_seconds
from slam_scene import circle_poses, render, textures

CAMERA = default_rig().camera("cam1")


@pytest.fixture(scope="module")
def room_frames() -> list[np.ndarray]:
    pytest.importorskip("skimage", reason="scikit-image (synth extra) provides the room's textures")
    tex = textures()
    return [render(T @ CAMERA.pose, CAMERA.K, tex) for T in circle_poses(40)]


@pytest.fixture(scope="module")
def room_vocab(room_frames: list[np.ndarray], tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("voc") / "voc.txt"
    build_vocabulary([orb_descriptors(f) for f in room_frames[::4]], k=8, levels=3).save(path)
    return path


def stamp(i: int) -> int:
    return 1_000_000_000 + i * 50_000_000


def test_textured_sequence_initialises_and_tracks(
    room_frames: list[np.ndarray], room_vocab: Path, tmp_path: Path
) -> None:
    with SlamWorker(CAMERA, room_vocab, work_dir=tmp_path, pace_ms=30) as worker:
        assert worker.start()
        results = [worker.track(f, stamp(i), i) for i, f in enumerate(room_frames)]
        saved = worker.save(tmp_path / "out")
    states = [r.state for r in results]
    assert states[0] == "NOT_INITIALIZED"
    first = next(i for i, r in enumerate(results) if r.tracked)
    assert first < 15, states
    tracked = [r for r in results[first:] if r.tracked]
    assert len(tracked) >= 0.8 * len(results[first:]), states
    pose = np.asarray(tracked[-1].pose_wc).reshape(4, 4)
    assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-4)
    assert all(r.n_tracked > 50 for r in tracked)
    assert all(r.wall_ms > 0 for r in results)
    assert saved and saved[0].read_text().strip(), "keyframe trajectory written"
    assert "Vocabulary loaded" in worker.log_path.read_text(), "C++ output went to the worker's log"
    # the child's own CPU (tracking + local mapping threads), read before it exits; pacing sleeps are not counted
    assert worker.cpu_seconds is not None
    assert 0.0 < worker.cpu_seconds < 60.0


def test_process_cpu_seconds_reads_this_process() -> None:
    busy = sum(i * i for i in range(200_000))  # some CPU of our own
    cpu = process_cpu_seconds(os.getpid())
    assert busy > 0 and cpu is not None and cpu > 0.0
    assert process_cpu_seconds(2**22 + 12345) is None  # no such process


def test_bad_settings_are_a_reported_crash(room_vocab: Path, tmp_path: Path, room_frames: list[np.ndarray]) -> None:
    bad = orbslam3_settings(CAMERA).replace("Camera.fps: 20", "Camera.fps: 20.5")
    worker = SlamWorker(CAMERA, room_vocab, work_dir=tmp_path, settings=bad)
    assert worker.start() is False
    assert worker.crash is not None and worker.crash.during == "start"
    assert "fps" in worker.crash.log_tail
    result = worker.track(room_frames[0], stamp(0), 0)
    assert result.state == CRASHED and not result.tracked
    worker.close()


def test_killed_worker_is_a_result_not_an_exception(
    room_vocab: Path, tmp_path: Path, room_frames: list[np.ndarray]
) -> None:
    worker = SlamWorker(CAMERA, room_vocab, work_dir=tmp_path, pace_ms=0)
    assert worker.start()
    assert worker.track(room_frames[0], stamp(0), 0).state != CRASHED
    assert worker.pid is not None
    os.kill(worker.pid, signal.SIGSEGV)  # what ORB-SLAM3 does on an empty-map save in some builds
    result = worker.track(room_frames[1], stamp(1), 1)
    assert result.state == CRASHED
    assert worker.crash is not None and worker.crash.signal == "SIGSEGV"
    assert "SIGSEGV" in worker.crash.describe()
    assert worker.save(tmp_path / "out") == []
    worker.close()


def test_empty_map_save_is_skipped_or_reported(room_vocab: Path, tmp_path: Path) -> None:
    blank = np.full((480, 640), 128, np.uint8)
    with SlamWorker(CAMERA, room_vocab, work_dir=tmp_path / "a", pace_ms=0) as worker:
        assert worker.start()
        worker.track(blank, stamp(0), 0)
        assert worker.save(tmp_path / "a" / "out") == []  # guarded: nothing tracked, nothing written
        assert worker.crash is None
    with SlamWorker(CAMERA, room_vocab, work_dir=tmp_path / "b", pace_ms=0) as worker:
        assert worker.start()
        worker.track(blank, stamp(0), 0)
        assert worker.save(tmp_path / "b" / "out", unsafe=True) == []
        assert worker.crash is not None and worker.crash.during == "save"


def test_timestamps_must_increase(room_vocab: Path, tmp_path: Path, room_frames: list[np.ndarray]) -> None:
    worker = SlamWorker(CAMERA, room_vocab, work_dir=tmp_path, pace_ms=0)
    worker.submit(room_frames[0], stamp(1), 0)
    worker.collect()  # not started: answered as crashed, still no exception
    with pytest.raises(SlamError, match="does not increase"):
        worker.submit(room_frames[1], stamp(1), 1)
    with pytest.raises(SlamError, match="does not exist"):
        SlamWorker(CAMERA, tmp_path / "missing.txt")


def test_a_map_that_stops_tracking_leaves_its_refined_keyframes(
    room_frames: list[np.ndarray], room_vocab: Path, tmp_path: Path
) -> None:
    from mucaslam.slam.keyframes import read_snapshots

    blank = np.full_like(room_frames[0], 128)
    frames = [*room_frames[:30], blank, blank, blank]
    maps = tmp_path / "maps"
    with SlamWorker(CAMERA, room_vocab, work_dir=tmp_path, pace_ms=30, maps_dir=maps) as worker:
        assert worker.start()
        results = [worker.track(f, stamp(i), i) for i, f in enumerate(frames)]
        worker.save(tmp_path / "out")
    tracked = {stamp(i): np.asarray(r.pose_wc).reshape(4, 4) for i, r in enumerate(results) if r.tracked}
    lost = next(i for i, r in enumerate(results) if i >= 30 and not r.tracked)
    snapshots = read_snapshots(maps, np.array([stamp(i) for i in range(len(frames))]))
    assert [s.index for s in snapshots] == [lost], "one file, written at the first frame the map stopped tracking"
    (snap,) = snapshots
    assert len(snap.stamps_ns) >= 2
    # every keyframe is a frame the map tracked, but the first: the reference frame monocular initialisation used
    first = min(tracked)
    assert snap.stamps_ns[0] < first and set(snap.stamps_ns[1:].tolist()) <= set(tracked)
    for t, T in zip(snap.stamps_ns[1:], snap.poses_wc[1:], strict=True):
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-5)
        R = T[:3, :3].T @ tracked[int(t)][:3, :3]  # optimised, yet the same frame: within a few degrees
        assert np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))) < 5.0
