"""The ROS 1 node against a real roscore (Debian ROS 1, private master on a free loopback port).

1. A player process plays 6 cameras at 20 Hz; the node (real Selector, tiny seeded model) answers every
   set, and its choices equal ``mucaslam select`` on the same frames.
2. A 6-camera bag written by our bag writer (one JPEG CompressedImage camera, one camera silent for
   1.5 s) passes ``rosbag info`` and is played with ``rosbag play`` into the node running top-k (k=2)
   with an injected stand-in selector: two output streams, the silent camera excluded and back.
3. The selected stream written as ROS 1 / ROS 2 bags: ``rosbag info`` and Debian's rosbag reader accept
   the ROS 1 bag (md5sums), rosbags reads the ROS 2 ones, pixels survive.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ros_support import (
    REPO,
    dataset_from_synth,
    make_dataset,
    node_cmd,
    offline_choices,
    ros_missing_reason,
    roscore,
    start,
    stop,
    tiny_model,
)

REASON = ros_missing_reason()
pytestmark = [pytest.mark.ros, pytest.mark.skipif(REASON is not None, reason=REASON or "")]

N_SETS = 40
TOPICS = "[" + ",".join(f"/cam{i}/image_raw" for i in range(6)) + "]"


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("ros")


@pytest.fixture(scope="module")
def dataset(work: Path, request: pytest.FixtureRequest) -> Path:
    """60 sets of the synthetic test renders (our own textured frames where the renderer cannot run)."""
    try:
        synth = request.getfixturevalue("synth_test_root")
    except pytest.skip.Exception as why:
        print(f"\nsynthetic renders unavailable ({why}); using generated textured frames")
        return make_dataset(work / "data", n_sets=N_SETS)
    return dataset_from_synth(synth, work / "data", n_sets=N_SETS)


@pytest.fixture(scope="module")
def model(work: Path) -> Path:
    return tiny_model(work / "model" / "tiny.safetensors")


@pytest.fixture(scope="module")
def master(work: Path):
    with roscore(work / "ros_home") as env:
        yield env


@pytest.fixture(scope="module")
def offline(work: Path, dataset: Path, model: Path) -> Path:
    """``mucaslam select`` on the same frames (the offline reference)."""
    from mucaslam.select.stage import SelectConfig, run

    return run(
        SelectConfig(
            dataset=dataset,
            out=work / "choices.parquet",
            model=model,
            stream=False,
            threads=1,
            bag_out=work / "select_cli.bag",
        )
    )


def _read_record(path: Path) -> tuple[dict, list[dict]]:
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    return lines[0], lines[1:]


def _node_log(work: Path, name: str) -> str:
    p = work / f"{name}.log"
    return p.read_text()[-3000:] if p.exists() else ""


def test_live_choices_equal_offline_selection(work, dataset, model, master, offline):
    stats = work / "node1_stats.json"
    node = start(
        node_cmd(
            f"_image_topics:={TOPICS}",
            f"_model:={model}",
            "_backend:=torch",
            "_threads:=1",
            "_queue_size:=8",  # the machine is shared: absorb scheduling stalls, count drops
            f"_stats_path:={stats}",
        ),
        master,
        work / "node1.log",
    )
    try:
        rec = work / "live1.jsonl"
        player = subprocess.run(
            [sys.executable, str(REPO / "tests" / "ros1_player.py"), str(dataset), "--record", str(rec),
             "--wait", "60"],
            env=master,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert player.returncode == 0, player.stderr[-2000:] + _node_log(work, "node1")
    finally:
        assert stop(node) == 0, _node_log(work, "node1")
    head, live = _read_record(rec)
    assert head["published_sets"] == N_SETS
    # no synchronised set lost: one answer per published set, in order, all complete
    assert [x["stamp_ns"] for x in live] == head["set_stamps_ns"]
    assert all(len(x["present"]) == 6 for x in live)
    node_stats = json.loads(stats.read_text())
    assert node_stats["sets"] == node_stats["complete_sets"] == node_stats["selected"] == N_SETS
    assert node_stats["dropped_sets"] == 0
    # the same choices as `mucaslam select` on the same frames
    ref = offline_choices(offline)
    assert {x["stamp_ns"]: x["chosen"] for x in live} == {t: ref[t] for t in head["set_stamps_ns"]}
    assert len({tuple(x["chosen"]) for x in live}) > 1  # the choice does move between cameras
    # the chosen camera's own image went out, with its original stamp
    images = head["images"]["/mucaslam/image_raw"]
    assert [(s, cam) for s, cam, _ in images] == [(x["frame_stamps_ns"][x["chosen"][0]], x["chosen"][0]) for x in live]
    e2e = np.array([x["e2e_ms"] for x in live])
    node_lat = np.array([x["latency_ms"] for x in live])
    p = {q: (float(np.percentile(e2e, q)), float(np.percentile(node_lat, q))) for q in (50, 95, 99)}
    print(
        "\nROS 1 live latency (6 cameras 640x480 mono8 @ 20 Hz, tiny-cnn, torch 1 thread): "
        + ", ".join(f"p{q} end-to-end {a:.1f} ms / in node {b:.1f} ms" for q, (a, b) in p.items())
    )
    assert np.isfinite(e2e).all()


def test_rosbag_play_topk_compressed_and_silent_camera(work, dataset, master):
    from mucaslam.sources.bagwriter import write_camera_bag
    from mucaslam.sources.folder import open_folder

    ds = open_folder(dataset)
    silent = range(12, 32)  # cam3 publishes nothing for 1 s (timeout 0.5 s)

    def sets():
        for k, fs in enumerate(ds.sequence("seq1").framesets()):
            yield {
                c: (None if (c == "cam3" and k in silent) else (f.timestamp_ns, f.load())) for c, f in fs.frames.items()
            }

    bag = write_camera_bag(work / "cams.bag", sets(), {c.name: c for c in ds.rig.cameras}, compressed={"cam5": "jpeg"})
    info = subprocess.run(
        ["rosbag", "info", "--yaml", str(bag)], env=master, capture_output=True, text=True, timeout=60
    )
    assert info.returncode == 0, info.stderr
    import yaml

    summary = yaml.safe_load(info.stdout)
    counts = {t["topic"]: t["messages"] for t in summary["topics"]}
    assert counts["/cam0/image_raw"] == N_SETS and counts["/cam3/image_raw"] == N_SETS - len(silent)
    assert counts["/cam5/image_raw/compressed"] == N_SETS

    topics = TOPICS.replace("/cam5/image_raw", "/cam5/image_raw/compressed")
    stats = work / "node2_stats.json"
    node = start(
        node_cmd(
            f"_image_topics:={topics}",
            "_selector_factory:=ros_support:standin_selector",
            "_policy:=top-k",
            "_k:=2",
            "_camera_timeout_s:=0.5",
            "_diagnostics_period_s:=0.5",
            f"_stats_path:={stats}",
        ),
        master,
        work / "node2.log",
    )
    rec = work / "live2.jsonl"
    listener = start(
        [
            sys.executable,
            str(REPO / "tests" / "ros1_player.py"),
            "--listen-only",
            "60",
            "--record",
            str(rec),
            "--image-topics",
            "/mucaslam/image_raw",
            "/mucaslam/image_raw_2",
            "--diagnostics",
            "--linger",
            "1.5",
            "--wait",
            "60",
        ],
        master,
        work / "listener2.log",
    )
    try:
        deadline = time.monotonic() + 60
        while "ready" not in (work / "listener2.log").read_text() and time.monotonic() < deadline:
            assert listener.poll() is None, (work / "listener2.log").read_text() + _node_log(work, "node2")
            time.sleep(0.1)
        play = subprocess.run(
            ["rosbag", "play", "--quiet", "--wait-for-subscribers", str(bag)],
            env=master,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert play.returncode == 0, play.stderr
        listener.wait(60)
    finally:
        stop(listener)
        assert stop(node) == 0, _node_log(work, "node2")
    head, live = _read_record(rec)
    stamps = [x["stamp_ns"] for x in live]
    assert len(live) == N_SETS and stamps == sorted(stamps)  # every set of the bag answered once
    assert all(len(set(x["chosen"])) == 2 for x in live)  # top-2: two distinct cameras
    for k, x in enumerate(live):
        if k in silent:
            assert "cam3" not in x["present"] and "cam3" not in x["chosen"]
    excluded = [k for k, x in enumerate(live) if "cam3" in x["excluded"]]
    # the returning camera's first frame may find its set already complete without it (it was excluded)
    assert excluded and set(excluded) <= {*silent, silent.stop} and "cam3" in live[-1]["present"]
    node_stats = json.loads(stats.read_text())
    assert node_stats["cameras"]["cam3"]["returned"] == 1 and node_stats["dropped_sets"] == 0
    first, second = head["images"]["/mucaslam/image_raw"], head["images"]["/mucaslam/image_raw_2"]
    assert [c for _, c, _ in first] == [x["chosen"][0] for x in live]
    assert [c for _, c, _ in second] == [x["chosen"][1] for x in live]
    assert {enc for _, c, enc in first + second if c == "cam5"} <= {"mono8"}  # JPEG in, raw Image out
    assert head["n_diagnostics"] >= 1
    assert any("camera cam3" in name for d in head["diagnostics"] for name in d)


def test_selected_stream_bags(work, dataset, offline):
    from rosbags.highlevel import AnyReader

    from mucaslam.sources.bagwriter import write_selection_bag
    from mucaslam.sources.folder import open_folder

    ds = open_folder(dataset)
    chosen = offline_choices(offline)
    assert (work / "select_cli.bag").is_file()  # `mucaslam select --bag-out` wrote one too
    ros1 = write_selection_bag(ds, offline, work / "selected.bag")
    assert (work / "selected.bag").read_bytes() == (work / "select_cli.bag").read_bytes()
    info = subprocess.run(["rosbag", "info", "--yaml", str(ros1)], capture_output=True, text=True, timeout=60)
    assert info.returncode == 0, info.stderr
    import yaml

    counts = {t["topic"]: t["messages"] for t in yaml.safe_load(info.stdout)["topics"]}
    assert counts == {"/mucaslam/image_raw": N_SETS, "/mucaslam/camera_info": N_SETS, "/mucaslam/selection": N_SETS}
    # Debian's own reader (genpy classes, md5sum checks) deserialises every message
    code = (
        "import rosbag, json, sys\n"
        "b = rosbag.Bag(sys.argv[1])\n"
        "out = [(m.header.frame_id, m.header.stamp.to_nsec(), m.encoding, len(m.data))"
        " for _, m, _ in b.read_messages(['/mucaslam/image_raw'])]\n"
        "sel = [json.loads(m.data)['chosen'] for _, m, _ in b.read_messages(['/mucaslam/selection'])]\n"
        "print(json.dumps([out, sel]))\n"
    )
    res = subprocess.run(["/usr/bin/python3", "-c", code, str(ros1)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    images, selections = json.loads(res.stdout)
    assert [cam for cam, *_ in images] == [chosen[t][0] for t in sorted(chosen)]
    assert selections == [chosen[t] for t in sorted(chosen)]
    assert {(enc, n) for _, _, enc, n in images} == {("mono8", 640 * 480)}
    # ROS 2 bags (sqlite3 and mcap) read back with rosbags, pixels intact
    first_t = sorted(chosen)[0]
    fs = next(iter(ds.sequence("seq1").framesets()))
    want = fs.frames[chosen[first_t][0]].load()
    for fmt in ("sqlite3", "mcap"):
        path = write_selection_bag(ds, offline, work / f"selected_{fmt}", fmt=fmt)
        with AnyReader([path]) as reader:
            conns = [c for c in reader.connections if c.topic == "/mucaslam/image_raw"]
            msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
        assert len(msgs) == N_SETS and msgs[0].header.frame_id == chosen[first_t][0]
        assert np.array_equal(msgs[0].data.reshape(480, 640), want)


def test_launch_file_and_rosrun_entry(master):
    import os

    import mucaslam.ros

    pkg = Path(mucaslam.ros.__file__).parent
    env = {
        **master,
        "ROS_PACKAGE_PATH": str(pkg),
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
    }
    launch = pkg / "mucaslam.launch"
    nodes = subprocess.run(
        ["roslaunch", "--nodes", str(launch), "slam:=true"], env=env, capture_output=True, text=True, timeout=60
    )
    assert nodes.returncode == 0, nodes.stderr
    assert nodes.stdout.split() == ["/mucaslam", "/orb_slam"]
    args = subprocess.run(
        ["roslaunch", "--args", "/mucaslam", str(launch), f"python:={sys.executable}"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert args.returncode == 0, args.stderr
    assert "mucaslam_node" in args.stdout and "mucaslam/image_raw:=/camera/image_raw" in args.stdout
    run = subprocess.run(
        ["rosrun", "mucaslam", "mucaslam_node", "--help"], env=env, capture_output=True, text=True, timeout=60
    )
    assert run.returncode == 0, run.stderr
    assert "--image-topics" in run.stdout and "--tolerance-ms" in run.stdout


def test_no_master_is_one_line_error(work):
    from ros1_master import free_port, ros_env

    env = ros_env(free_port(), work / "nomaster")
    res = subprocess.run(
        node_cmd("--image-topics", "/cam0/image_raw"), env=env, capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 1
    assert res.stderr.strip().splitlines()[-1].startswith("mucaslam: error: no ROS master at http://127.0.0.1:")
