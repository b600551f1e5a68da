"""Bag writer without ROS installed: rosbags writes, rosbags and mucaslam's own bag reader read back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from mucaslam.core.errors import RosError
from mucaslam.core.rig import default_rig
from mucaslam.sources.bagwriter import BagFormat, BagSink, write_camera_bag, write_selection_bag, write_selection_bags
from mucaslam.sources.folder import FolderWriter, open_folder

T0 = 1_700_000_000_000_000_000
PERIOD = 50_000_000


@pytest.fixture
def small(tmp_path: Path) -> Path:
    """3 cameras x 5 sets of 48x64 grey frames; camera i's pixels are 40*i + set."""
    rig = default_rig(3, width=64, height=48)
    w = FolderWriter(tmp_path / "data", rig)
    for k in range(5):
        for i, cam in enumerate(rig.names):
            w.write("seq1", cam, T0 + k * PERIOD + i * 1_000_000, np.full((48, 64), 40 * i + k, np.uint8))
    return tmp_path / "data"


def _choices(path: Path, ds, best: list[str]) -> Path:
    cols: dict[str, list] = {
        k: []
        for k in ("sequence", "timestamp_ns", "index", "camera", "present", "score", "probability", "chosen", "rank")
    }
    for fs, pick in zip(ds.sequence("seq1").framesets(), best, strict=True):
        for r, cam in enumerate(sorted(fs.frames, key=lambda c: c != pick)):
            cols["sequence"].append("seq1")
            cols["timestamp_ns"].append(fs.timestamp_ns)
            cols["index"].append(fs.index)
            cols["camera"].append(cam)
            cols["present"].append(True)
            cols["score"].append(1.0 - 0.1 * r)
            cols["probability"].append(None)
            cols["chosen"].append(cam == pick)
            cols["rank"].append(r + 1)
    meta = {b"mucaslam.select.config": json.dumps({"policy": {"name": "argmax"}}).encode()}
    pq.write_table(pa.Table.from_pydict(cols).replace_schema_metadata(meta), path)
    return path


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3", "mcap"])
def test_selection_bag_round_trip(small: Path, tmp_path: Path, fmt: str):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    ds = open_folder(small)
    best = ["cam0", "cam2", "cam2", "cam1", "cam0"]
    choices = _choices(tmp_path / "choices.parquet", ds, best)
    out = write_selection_bag(ds, choices, tmp_path / ("sel.bag" if fmt == "ros1" else f"sel_{fmt}"), fmt=fmt)
    store = get_typestore(Stores.ROS1_NOETIC if fmt == "ros1" else Stores.ROS2_HUMBLE)
    with AnyReader([out], default_typestore=store) as reader:
        by_topic: dict[str, list] = {}
        for conn, t, raw in reader.messages():
            by_topic.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    assert sorted(by_topic) == ["/mucaslam/camera_info", "/mucaslam/image_raw", "/mucaslam/selection"]
    images = by_topic["/mucaslam/image_raw"]
    assert [m.header.frame_id for _, m in images] == best
    for k, (_, m) in enumerate(images):
        i = int(best[k][-1])
        assert m.encoding == "mono8" and m.width == 64 and m.height == 48
        assert np.all(m.data == 40 * i + k)  # the chosen camera's own pixels
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == T0 + k * PERIOD + i * 1_000_000
    sel = [json.loads(m.data) for _, m in by_topic["/mucaslam/selection"]]
    assert [s["chosen"] for s in sel] == [[b] for b in best] and sel[0]["policy"] == "argmax"
    info = by_topic["/mucaslam/camera_info"][0][1]
    k_matrix = info.K if fmt == "ros1" else info.k
    assert k_matrix[0] == pytest.approx(ds.rig.camera("cam0").fx)


def test_camera_bag_reads_back_with_the_source_reader(small: Path, tmp_path: Path):
    from mucaslam.sources import open_dataset

    ds = open_folder(small)

    def sets():
        for k, fs in enumerate(ds.sequence("seq1").framesets()):
            yield {c: (None if (c == "cam1" and k == 2) else (f.timestamp_ns, f.load())) for c, f in fs.frames.items()}

    bag = write_camera_bag(
        tmp_path / "cams.bag", sets(), {c.name: c for c in ds.rig.cameras}, compressed={"cam2": "png"}
    )
    back = open_dataset(bag)
    seq = next(iter(back.sequences.values()))
    assert sorted(back.rig.names) == ["cam0", "cam1", "cam2"]
    assert {c: seq.frame_count(c) for c in back.rig.names} == {"cam0": 5, "cam1": 4, "cam2": 5}
    first = next(iter(seq.frames("cam2")))
    assert np.all(first.load() == 80)  # PNG-compressed camera: lossless pixels


def test_bag_sink_refuses_existing_and_leaves_nothing_on_error(tmp_path: Path):
    (tmp_path / "x.bag").write_bytes(b"")
    with pytest.raises(RosError, match="already exists"):
        BagSink(tmp_path / "x.bag")
    with pytest.raises(RosError, match="expected a uint8"), BagSink(tmp_path / "y.bag") as bag:
        bag.image("/a", 1, np.zeros((4, 4), np.float32), "a")  # type: ignore[arg-type]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.bag"]
    assert BagFormat.for_path(Path("a.bag")) is BagFormat.ROS1
    assert BagFormat.for_path(Path("a.mcap")) is BagFormat.MCAP
    assert BagFormat.for_path(Path("a")) is BagFormat.SQLITE3
    with pytest.raises(RosError, match="unknown bag format"):
        BagFormat.for_path(Path("a"), "zip")


def test_selection_bags_one_per_sequence_and_resume(small: Path, tmp_path: Path):
    ds = open_folder(small)
    choices = _choices(tmp_path / "choices.parquet", ds, ["cam0"] * 5)
    [path] = write_selection_bags(ds, choices, tmp_path / "out.bag")
    stamp = path.stat().st_mtime_ns
    assert write_selection_bags(ds, choices, tmp_path / "out.bag") == [path]  # kept, not rewritten
    assert path.stat().st_mtime_ns == stamp
    with pytest.raises(RosError, match="holds no frame sets of sequence 'seq9'"):
        write_selection_bag(ds, choices, tmp_path / "z.bag", sequence="seq9")


def test_mcap_bag_is_the_file_the_user_named_and_rclpy_reads_it(small: Path, tmp_path: Path):
    from rosbags.highlevel import AnyReader

    ds = open_folder(small)
    best = ["cam1", "cam1", "cam0", "cam2", "cam2"]
    choices = _choices(tmp_path / "choices.parquet", ds, best)
    out = write_selection_bag(ds, choices, tmp_path / "sel.mcap")
    assert out == tmp_path / "sel.mcap" and out.is_file()  # one MCAP file, not a folder sel.mcap/sel.mcap.mcap
    assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["choices.parquet", "data", "sel.mcap"]
    with AnyReader([out]) as reader:  # the schemas come from the file itself
        raw = [(c.topic, c.msgtype, bytes(r)) for c, _, r in reader.messages()]
        chosen = [json.loads(reader.deserialize(r, t).data)["chosen"] for topic, t, r in raw
                  if topic == "/mucaslam/selection"]
    assert chosen == [[b] for b in best]
    rclpy_ser = pytest.importorskip("rclpy.serialization", reason="ros2 extra (rclpy) not installed")
    from sensor_msgs.msg import CameraInfo, Image
    from std_msgs.msg import String

    types = {"sensor_msgs/msg/Image": Image, "sensor_msgs/msg/CameraInfo": CameraInfo, "std_msgs/msg/String": String}
    msgs = [(topic, rclpy_ser.deserialize_message(r, types[t])) for topic, t, r in raw]
    images = [m for topic, m in msgs if topic == "/mucaslam/image_raw"]
    assert [m.header.frame_id for m in images] == best and images[2].encoding == "mono8"
    assert np.all(np.frombuffer(bytes(images[2].data), np.uint8) == 2)  # cam0's pixels at set 2
    info = next(m for topic, m in msgs if topic == "/mucaslam/camera_info")
    assert info.k[0] == pytest.approx(ds.rig.camera("cam1").fx)
    # rewritten in place when asked (the select stage does so when the choices change)
    assert write_selection_bag(ds, choices, out, overwrite=True) == out and out.is_file()
