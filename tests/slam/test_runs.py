"""SLAM streams: map segmentation, Sim(3) alignment per segment, and ``mucaslam slam`` end to end."""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from mucaslam.slam.evaluation import StreamRow, align_body, evaluate_stream, lost_events, map_ids
from mucaslam.slam.worker import FrameResult


def row(i: int, state: str, instance: str = "cam0", pose: np.ndarray | None = None) -> StreamRow:
    tracked = state in ("OK", "OK_KLT")
    p = tuple((np.eye(4) if pose is None else pose).ravel()) if tracked else None
    return StreamRow(instance, FrameResult(i, 1_000_000_000 + i * 50_000_000, instance, state, 100 * tracked, p, 20.0))


def test_map_ids_count_new_maps_and_relocalisations() -> None:
    states = ["NOT_INITIALIZED", "OK", "OK", "RECENTLY_LOST", "OK", "LOST", "NOT_INITIALIZED", "OK"]
    rows = [row(i, s) for i, s in enumerate(states)]
    ids, started, relocalised = map_ids(rows)
    assert ids == [None, 0, 0, None, 0, None, None, 1]
    assert started == {"cam0": 2}
    assert relocalised == 1
    assert lost_events([r.result.tracked for r in rows]) == 2


def test_instances_keep_their_own_maps() -> None:
    rows = [row(0, "OK", "cam0"), row(1, "OK", "cam1"), row(2, "OK", "cam0"), row(3, "OK", "cam1")]
    ids, started, _ = map_ids(rows)
    assert ids == [0, 1, 0, 1]
    assert started == {"cam0": 1, "cam1": 1}


def curve(n: int) -> np.ndarray:
    poses = []
    for i in range(n):
        a = 0.05 * i
        T = np.eye(4)
        T[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
        T[:3, 3] = [2 * np.sin(a), 2 * (1 - np.cos(a)), 0.0]
        poses.append(T)
    return np.array(poses)


def test_align_body_undoes_a_similarity_and_the_lever_arm() -> None:
    pytest.importorskip("evo", reason="slam extra (evo) not installed")
    from mucaslam.core.rig import default_rig

    cam = default_rig().camera("cam1")
    gt_body = curve(40)
    # the SLAM map: an arbitrary rotation, offset and scale 0.3 of the true camera poses
    S = np.eye(4)
    ang = 0.7
    S[:3, :3] = [[1, 0, 0], [0, np.cos(ang), -np.sin(ang)], [0, np.sin(ang), np.cos(ang)]]
    S[:3, 3] = [5.0, -1.0, 2.0]
    est = []
    for T in gt_body:
        Tc = S @ (T @ cam.pose)
        Tc[:3, 3] = 0.3 * Tc[:3, 3]
        est.append(Tc)
    stamps = np.arange(40, dtype=np.int64) * 50_000_000
    poses, ate, rpe, scale = align_body(np.array(est), gt_body, ["cam1"] * 40, {"cam1": cam.pose}, stamps)
    assert ate.max() < 1e-6
    assert rpe.max() < 1e-6
    assert scale == pytest.approx(1 / 0.3, rel=1e-6)
    assert np.allclose(poses[:, :3, 3], gt_body[:, :3, 3], atol=1e-6)


def test_evaluate_stream_pools_segments() -> None:
    pytest.importorskip("evo", reason="slam extra (evo) not installed")
    gt = curve(30)
    rows = [row(i, "OK", pose=gt[i]) for i in range(12)] + [row(12, "LOST"), row(13, "NOT_INITIALIZED")]
    rows += [row(i, "OK", pose=gt[i] @ np.diag([1, 1, 1, 1.0])) for i in range(14, 30)]
    stamps = np.array([r.result.timestamp_ns for r in rows], dtype=np.int64)
    metrics, aligned = evaluate_stream(rows, {"cam0": np.eye(4)}, (stamps, gt), min_segment=10)
    assert metrics.frames == 30 and metrics.tracked == 28
    assert metrics.coverage == pytest.approx(28 / 30)
    assert metrics.new_maps == 2 and metrics.reinitialisations == 1 and metrics.lost_events == 1
    assert metrics.aligned_segments == 2 and metrics.ate_frames == 28
    assert metrics.ate_rmse_m is not None and metrics.ate_rmse_m < 1e-6
    assert len(aligned) == 28


@pytest.fixture(scope="module")
def room_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("pyorbslam3", reason="slam extra (pyorbslam3) not installed")
    pytest.importorskip("skimage", reason="scikit-image (synth extra) renders the test room")
    from slam_scene import write_room_dataset

    # cam1 sees a blank wall from frame 16 on: a fixed cam1 loses tracking, a switch to cam4 keeps it
    return write_room_dataset(tmp_path_factory.mktemp("room") / "room", 30, ("cam1", "cam4"), {"cam1": (16, 30)})


def write_choices(root: Path) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = []
    stamps = sorted(int(p.stem) for p in (root / "seq1" / "cam1").glob("*.png"))
    for i, t in enumerate(stamps):
        best = "cam1" if i < 16 else "cam4"
        for cam in ("cam1", "cam4"):
            rows.append(
                {
                    "sequence": "seq1",
                    "timestamp_ns": t,
                    "camera": cam,
                    "score": 0.9 if cam == best else 0.1,
                    "chosen": cam == best,
                    "rank": 1 if cam == best else 2,
                }
            )
    path = root / "choices.parquet"
    pq.write_table(pa.Table.from_pylist(rows), path)
    return path


def test_slam_cli_fixed_and_selected_streams(
    room_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from mucaslam.cli.main import main

    assert (
        main(
            [
                "vocab",
                "build",
                str(room_dataset),
                "-o",
                str(room_dataset / "voc.txt"),
                "--levels",
                "3",
                "--max-descriptors",
                "8000",
            ]
        )
        == 0
    )
    choices = write_choices(room_dataset)
    out = tmp_path / "runs"
    code = main(
        [
            "slam",
            str(room_dataset),
            "--stream",
            "cam1",
            "selected",
            "--choices",
            str(choices),
            "--out",
            str(out),
            "--pace-ms",
            "30",
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "| cam1 |" in printed and "| selected |" in printed
    runs = json.loads((out / "summary.json").read_text())["runs"]
    fixed, selected = runs["cam1"]["streams"]["stream"], runs["selected"]["streams"]["stream"]
    assert fixed["frames"] == selected["frames"] == 30
    assert selected["switches"] == 1
    assert fixed["coverage"] <= 16 / 30 + 1e-9, "cam1 cannot track a blank wall"
    assert selected["coverage"] > fixed["coverage"] - 0.15
    assert selected["tracked"] > 0 and fixed["tracked"] > 0
    assert runs["cam1"]["crashes"] == []
    for label in ("cam1", "selected"):
        assert (out / label / "tracking.png").stat().st_size > 1000
        assert (out / label / "frames_stream.csv").read_text().count("\n") == 31
        with (out / label / "frames_stream.csv").open() as fh:
            frames = list(csv.DictReader(fh))
        assert all(f["map_x"] and f["map_qw"] for f in frames if f["state"] in ("OK", "OK_KLT"))  # every tracked one
        assert runs[label]["initialisation"]["stream"]["initialised"]
        keyframes = [p.name for p in (out / label / "trajectories").rglob("keyframes_*")]  # of each live map
        assert set(keyframes) <= {"keyframes_euroc.csv", "keyframes_tum.txt"}
        assert keyframes.count("keyframes_euroc.csv") == keyframes.count("keyframes_tum.txt")
    assert list((out / "selected" / "trajectories").rglob("keyframes_tum.txt")), "cam4 tracks to the end"
    assert (out / "comparison.md").exists() and (out / "tracking.png").exists()
    # a second run with the same config is skipped (the stream's summary is reused)
    before = (out / "cam1" / "summary.json").stat().st_mtime_ns
    assert main(["slam", str(room_dataset), "--stream", "cam1", "--out", str(out), "--pace-ms", "30"]) == 0
    assert (out / "cam1" / "summary.json").stat().st_mtime_ns == before


class FakeWorker:
    """Answers OK for cameras in ``good``, NOT_INITIALIZED otherwise (no ORB-SLAM3 needed)."""

    def __init__(self, name: str, good: set[str]) -> None:
        self.name, self.good, self.fed, self.resets = name, good, [], 0

    def submit(self, image: np.ndarray, timestamp_ns: int, index: int) -> None:
        self.fed.append((index, int(image[0, 0])))
        self._last = (index, timestamp_ns)

    def collect(self) -> FrameResult:
        index, ts = self._last
        cam = f"cam{self.fed[-1][1]}"
        state = "OK" if cam in self.good else "NOT_INITIALIZED"
        return FrameResult(index, ts, self.name, state, 10, tuple(np.eye(4).ravel()) if state == "OK" else None, 1.0)

    def reset_map(self) -> bool:
        self.resets += 1
        return True


class FakeInstances:
    def __init__(self, good: set[str]) -> None:
        self.good, self.workers, self.resets = good, {}, 0

    def get(self, instance: str, camera: str) -> FakeWorker:
        return self.workers.setdefault(instance, FakeWorker(instance, self.good))


def framesets(n: int, cams: tuple[str, ...]) -> list:
    from mucaslam.core.types import FrameRef, FrameSet

    def image(c: str):  # the image's first pixel names its camera
        return lambda: np.full((4, 4), int(c[3:]), np.uint8)

    return [FrameSet(i, 1_000 + i, {c: FrameRef(c, 1_000 + i, i, "fake", image(c)) for c in cams}) for i in range(n)]


def test_feed_records_the_fed_camera_and_prefers_a_tracking_instance() -> None:
    from mucaslam.slam.runs import Switching, feed

    sets = framesets(4, ("cam0", "cam1"))
    single = FakeInstances({"cam1"})
    rows = feed([("cam0",), ("cam1",), ("cam1",), ("cam0",)], sets, single, False, Switching.SINGLE)["stream"]
    assert [r.result.camera for r in rows] == ["cam0", "cam1", "cam1", "cam0"]
    assert list(single.workers) == ["slam"]
    per_camera = FakeInstances({"cam1"})
    rows = feed([("cam0", "cam1")] * 4, sets, per_camera, False, Switching.PER_CAMERA)["stream"]
    assert sorted(per_camera.workers) == ["cam0", "cam1"]
    assert all(r.instance == "cam1" and r.result.tracked for r in rows), "top-2: the tracking instance wins"


class _ScriptedWorker:
    """Tracks on the frame indices of ``good`` (a stand-in for an ORB-SLAM3 worker)."""

    def __init__(self, camera: str, good: set[int], fed: list[tuple[int, str]]) -> None:
        self.camera, self.good, self.fed, self.crash = camera, good, fed, None
        self._last: FrameResult | None = None

    def submit(self, image: object, timestamp_ns: int, index: int) -> None:
        self.fed.append((index, self.camera))
        state = "OK" if index in self.good else "NOT_INITIALIZED"
        self._last = FrameResult(index, timestamp_ns, self.camera, state, 100, tuple(np.eye(4).ravel()), 1.0)

    def collect(self) -> FrameResult:
        assert self._last is not None
        return self._last

    def reset_map(self) -> None:
        pass


def test_sticky_stream_stays_on_a_tracking_camera_and_falls_back_to_a_tracking_standby() -> None:
    from mucaslam.core.types import FrameRef, FrameSet
    from mucaslam.slam.runs import Switching, feed

    good = {"cam0": set(range(0, 6)), "cam1": set(range(2, 10))}
    fed: list[tuple[int, str]] = []
    workers = {c: _ScriptedWorker(c, g, fed) for c, g in good.items()}

    class Instances:
        resets = 0

        def get(self, instance: str, camera: str) -> _ScriptedWorker:
            return workers[camera]

    def fs(i: int) -> FrameSet:
        refs = {c: FrameRef(c, i, i, "x", lambda: np.zeros((2, 2), np.uint8)) for c in good}
        return FrameSet(i, 1_000_000_000 + i * 50_000_000, refs)

    # the plan flickers between the cameras, the standby is the other one
    plan = [("cam1", "cam0") if i % 2 else ("cam0", "cam1") for i in range(10)]
    rows = feed(plan, [fs(i) for i in range(10)], Instances(), False, Switching.PER_CAMERA,  # type: ignore[arg-type]
                sticky=True)["stream"]
    cams = [r.result.camera for r in rows]
    assert cams == ["cam0"] * 6 + ["cam1"] * 4  # no flicker: cam0 until it stops, then the tracking standby
    assert all(r.result.tracked for r in rows)
    plain = feed(plan, [fs(i) for i in range(10)], Instances(), False, Switching.PER_CAMERA)["stream"]  # type: ignore[arg-type]
    assert sum(a.result.camera != b.result.camera for a, b in itertools.pairwise(plain)) >= 3  # the plan's flicker


def test_a_stream_is_rerun_when_its_frames_vocabulary_or_choices_change(tmp_path: Path) -> None:
    """The stream stamp covers inputs by content; a fixed camera's stream ignores the choices file."""
    import os

    from mucaslam.core.rig import default_rig
    from mucaslam.select.policy import PolicyConfig
    from mucaslam.slam.runs import SlamConfig, relevant, stream_stamp
    from mucaslam.sources import open_dataset
    from mucaslam.sources.folder import FolderWriter

    writer = FolderWriter(tmp_path / "ds", default_rig(2, width=32, height=24))
    rng = np.random.default_rng(0)
    frames = [writer.write("seq1", f"cam{c}", 10**9 + k * 10**8, rng.integers(0, 255, (24, 32), np.uint8))
              for c in range(2) for k in range(3)]
    vocab, choices = tmp_path / "voc.txt", tmp_path / "c.parquet"
    vocab.write_text("10 5 0 0\n")
    choices.write_bytes(b"choices-1")

    def inputs(stream: str) -> dict[str, str]:
        ds = open_dataset(tmp_path / "ds")
        kept, _ = relevant(SlamConfig(stream=stream, choices=choices), PolicyConfig())
        stamp = stream_stamp({"slam": {}}, ds, ds.sequence("seq1"), kept, vocab)
        assert stamp is not None
        return dict(stamp.inputs)

    fixed, selected = inputs("cam0"), inputs("selected")
    assert "choices" not in fixed and "choices" in selected
    choices.write_bytes(b"choices-2")
    assert inputs("cam0") == fixed and inputs("selected")["choices"] != selected["choices"]
    st = frames[0].stat()
    frames[0].write_bytes(frames[1].read_bytes())
    os.utime(frames[0], ns=(st.st_atime_ns, st.st_mtime_ns))
    assert inputs("cam0")["frames"] != fixed["frames"]
    vocab.write_text("10 5 0 1\n")
    assert inputs("cam0")["vocabulary"] != fixed["vocabulary"]


def test_guessed_intrinsics_are_refused_unless_allowed(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """A folder without rig.yaml gets fx = 0.8 * width: SLAM refuses it, naming the way out."""
    from PIL import Image

    from mucaslam.core.errors import SlamError
    from mucaslam.slam.config import SlamConfig
    from mucaslam.slam.runs import run_stream
    from mucaslam.sources.folder import open_folder

    for i in range(3):
        (tmp_path / "seq1" / "cam0").mkdir(parents=True, exist_ok=True)
        Image.fromarray(np.full((24, 32), 40 * i, np.uint8)).save(tmp_path / "seq1" / "cam0" / f"{1_000_000 + i}.png")
    dataset = open_folder(tmp_path)
    assert dataset.rig.cameras[0].guessed
    with pytest.raises(SlamError, match=r"guessed.*--allow-guessed-intrinsics"):
        run_stream(SlamConfig(stream="cam0", fuse=False), dataset, tmp_path / "out")
    with pytest.raises(SlamError, match="vocabulary"):  # allowed: it goes on (and stops at the missing vocabulary)
        run_stream(SlamConfig(stream="cam0", fuse=False, allow_guessed_intrinsics=True), dataset, tmp_path / "out")
    assert "GUESSED INTRINSICS" in caplog.text


def test_the_cli_refuses_guessed_intrinsics_naming_the_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from PIL import Image

    from mucaslam.cli.main import main

    (tmp_path / "seq1" / "cam0").mkdir(parents=True)
    for i in range(3):
        Image.fromarray(np.full((24, 32), 40 * i, np.uint8)).save(tmp_path / "seq1" / "cam0" / f"{1_000_000 + i}.png")
    assert main(["slam", str(tmp_path), "--stream", "cam0", "--out", str(tmp_path / "out")]) != 0
    assert "--allow-guessed-intrinsics" in capsys.readouterr().err
    assert not (tmp_path / "out" / "cam0" / "summary.json").exists()


class _ReturningWorker:
    """Tracks when fed in a row; a return after a switch away is RECENTLY_LOST for ``lost`` fed frames, then it
    relocalises (OK) unless its map was reset, after which it is NOT_INITIALIZED for two frames."""

    def __init__(self, lost: int) -> None:
        self.lost, self.last, self.left, self.resets, self.fresh = lost, None, 0, 0, 0
        self._result: FrameResult | None = None

    def submit(self, image: object, timestamp_ns: int, index: int) -> None:
        if self.last is not None and index > self.last + 1 and not self.fresh:
            self.left = self.lost
        self.last = index
        if self.fresh:
            self.fresh -= 1
            state = "NOT_INITIALIZED"
        elif self.left:
            self.left -= 1
            state = "RECENTLY_LOST"
        else:
            state = "OK"
        self._result = FrameResult(index, 1_000_000_000 + index * 50_000_000, "cam0", state, 100,
                                   tuple(np.eye(4).ravel()) if state != "NOT_INITIALIZED" else None, 1.0)

    def collect(self) -> FrameResult:
        assert self._result is not None
        return self._result

    def reset_map(self) -> bool:
        self.resets, self.left, self.fresh = self.resets + 1, 0, 2
        return True


def test_a_returning_camera_gets_a_grace_to_relocalise_in_its_own_map() -> None:
    """cam0 away for 10 frame sets, then RECENTLY_LOST for 15 fed frames: the lost reset (10) drops its map; a
    grace of 20 lets it relocalise, so its rows stay one map (one fusion segment) with one relocalisation."""
    from mucaslam.core.types import FrameRef, FrameSet
    from mucaslam.slam.runs import Switching, feed

    plan = [("cam0",)] * 20 + [("cam1",)] * 10 + [("cam0",)] * 30
    sets = [FrameSet(i, 1_000_000_000 + i * 50_000_000, {c: FrameRef(c, i, i, "x", lambda: np.zeros((2, 2), np.uint8))
                                                         for c in ("cam0", "cam1")}) for i in range(60)]

    def run(grace: int | None) -> tuple[list[StreamRow], _ReturningWorker]:
        workers = {"cam0": _ReturningWorker(15), "cam1": _ReturningWorker(15)}

        class Instances:
            resets = 0

            def get(self, instance: str, camera: str) -> _ReturningWorker:
                return workers[instance]

        rows = feed(plan, sets, Instances(), False, Switching.PER_CAMERA, 10,  # type: ignore[arg-type]
                    return_grace=grace)["stream"]
        return rows, workers["cam0"]

    reset_rows, reset_worker = run(0)
    assert reset_worker.resets == 1
    kept_rows, kept_worker = run(20)
    assert kept_worker.resets == 0
    cam0 = [r for r in kept_rows if r.result.camera == "cam0"]
    ids, started, relocalised = map_ids(cam0)
    assert started == {"cam0": 1} and relocalised == 1 and {i for i in ids if i is not None} == {0}
    _, started, _ = map_ids([r for r in reset_rows if r.result.camera == "cam0"])
    assert started == {"cam0": 2}  # the reset map is a second map: a second scale segment
    assert run(None)[1].resets == 0
