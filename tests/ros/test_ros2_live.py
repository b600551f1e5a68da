"""Live ROS 2 (rclpy): ``mucaslam ros2`` and a publisher as separate processes on a private loopback graph.

Random ``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the node's loopback Fast DDS profile
(:mod:`ros2_support`); every child runs under a timeout. Skipped, with the reason, without the ``ros2`` extra.
The machine these run on is shared: a frame the DDS layer delivers late or not at all is counted (the
node's stats, the player's record) and the choices are compared on every set the node saw complete.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from ros2_support import node2_cmd, player2_cmd, ros2_env, ros2_missing_reason
from ros_support import make_dataset, offline_choices, tiny_model

REASON = ros2_missing_reason()
pytestmark = [pytest.mark.ros, pytest.mark.skipif(REASON is not None, reason=REASON or "")]

N_SETS = 40
TOPICS = [f"/cam{i}/image_raw" for i in range(6)]


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("ros2")


@pytest.fixture(scope="module")
def dataset(work: Path) -> Path:
    return make_dataset(work / "data", n_sets=N_SETS)


def _run_pair(work: Path, name: str, node_opts: list[str], player_opts: list[str], timeout: float = 150) -> tuple[
        dict, list[dict], str]:
    """Start the node, play to it, stop it (SIGINT); the player's record and the node's terminal output."""
    env = ros2_env(work / f"home_{name}")
    log = work / f"{name}_node.log"
    with log.open("w") as fh:
        node = subprocess.Popen(node2_cmd("--image-topics", *TOPICS, *node_opts), env=env, stdout=fh,
                                stderr=subprocess.STDOUT)
    rec = work / f"{name}.jsonl"
    try:
        player = subprocess.run(player2_cmd(work / "data", "--record", str(rec), "--wait", "90", *player_opts),
                                env=env, capture_output=True, text=True, timeout=timeout)
        assert player.returncode == 0, player.stderr[-3000:] + log.read_text()[-3000:]
        assert node.poll() is None, log.read_text()[-3000:]  # still running after everything it was sent
    finally:
        node.send_signal(2)
        try:
            code = node.wait(30)
        except subprocess.TimeoutExpired:
            node.kill()
            code = node.wait()
    assert code == 0, log.read_text()[-3000:]
    lines = [json.loads(x) for x in rec.read_text().splitlines()]
    return lines[0], lines[1:], log.read_text()


def _offline(work: Path, dataset: Path, model: Path) -> dict[int, list[str]]:
    from mucaslam.select.selector import Backend
    from mucaslam.select.stage import SelectConfig, run

    return offline_choices(run(SelectConfig(dataset=dataset, out=work / "choices.parquet", model=model,
                                            stream=False, threads=1, backend=Backend.TORCH)))


def test_ros2_choices_equal_offline_and_the_fused_pose_is_published(work: Path, dataset: Path) -> None:
    model = tiny_model(work / "model" / "tiny.safetensors")
    ref = _offline(work, dataset, model)
    stats = work / "clean_stats.json"
    head, live, log = _run_pair(
        work, "clean",
        ["--model", str(model), "--backend", "torch", "--threads", "1", "--queue-size", "8",
         "--stats-path", str(stats), "--odometry-topic", "/odom"],
        # 5 Hz: the shared machine's cores score a set in 5-150 ms; this test is about what is chosen
        ["--odometry", "/odom", "--fused-topic", "/mucaslam/odometry_fused", "--rate", "5"],
    )
    assert head["published_sets"] == N_SETS
    node = json.loads(stats.read_text())
    complete = [x for x in live if len(x["present"]) == 6]
    print(f"\nROS 2 live: {len(live)} of {N_SETS} sets answered, {len(complete)} complete; node: "
          f"{node['cameras']['cam0']['messages']} messages per camera, {node['dropped_sets']} dropped; "
          f"e2e p50 {np.median([x['e2e_ms'] for x in live if x['e2e_ms'] is not None]):.1f} ms")
    # every set the node saw complete is one the player published, and chosen as `mucaslam select` chose
    assert len(complete) >= N_SETS // 2, (len(complete), node)
    assert {x["stamp_ns"] for x in complete} <= set(head["set_stamps_ns"])
    assert {x["stamp_ns"]: x["chosen"] for x in complete} == {x["stamp_ns"]: ref[x["stamp_ns"]] for x in complete}
    assert len({tuple(x["chosen"]) for x in complete}) > 1  # the choice does move between cameras
    # the chosen camera's own image went out on the reliable output, with its original stamp and frame
    images = {(s, cam) for s, cam, _ in head["images"]["/mucaslam/image_raw"]}
    assert {(x["frame_stamps_ns"][x["chosen"][0]], x["chosen"][0]) for x in complete} <= images
    # the fused pose: one nav_msgs/Odometry per answered set, in the odom frame, moving along x
    fused = head["fused"]
    assert len(fused) >= len(complete) and fused[0]["frame_id"] == "odom" and fused[0]["child_frame_id"] == "base_link"
    assert [f["stamp_ns"] for f in fused] == sorted(f["stamp_ns"] for f in fused)
    assert fused[-1]["xyz"][0] > fused[0]["xyz"][0] + 0.5
    assert node["fusion"]["published"] == len(fused)
    # the terminal says what the node subscribed to and when the first set went out
    assert "subscribed to 6 cameras: cam0 <- /cam0/image_raw" in log
    assert "first set out:" in log and "tf2_msgs" in log and "never published" not in log


def test_ros2_bad_messages_and_a_silent_camera_are_counted_and_the_node_keeps_running(
        work: Path, dataset: Path) -> None:
    stats = work / "faults_stats.json"
    head, live, log = _run_pair(
        work, "faults",
        ["--selector-factory", "ros_support:nan_on_dark_selector", "--diagnostics-period-s", "0.3",
         "--stats-path", str(stats)],
        ["--faults", "--duration", "3.0", "--linger", "2.0"],
    )
    n = head["published_sets"]
    assert n == 60
    node = json.loads(stats.read_text())
    cam1, cam2 = node["cameras"]["cam1"], node["cameras"]["cam2"]
    # step < row, unknown encoding, short data: undecodable; the half-size image and the return: 2 size changes
    assert cam1["bad_messages"] == 3 and cam1["resized"] == 2, cam1
    assert cam2["excluded_sets"] > 0 and cam2["returned"] == 1, cam2
    assert node["select_errors"] == 0 and node["cameras"]["cam0"]["bad_messages"] == 0
    # the same counters reached /diagnostics
    last = head["diagnostics"][-1]
    assert last["mucaslam: camera cam1"]["values"]["bad_messages"] == "3"
    assert last["mucaslam: camera cam1"]["values"]["resized"] == "2"
    assert last["mucaslam: camera cam2"]["values"]["returned"] == "1"
    # the node kept choosing: broken frames never chosen, and sets after the faults answered with cam2 back
    by_stamp = {x["stamp_ns"]: x for x in live}
    broken = [by_stamp[head["set_stamps_ns"][k]] for k in (5, 6, 7) if head["set_stamps_ns"][k] in by_stamp]
    # (a loaded machine may drop those sets in the queue: the counts above are what must always hold)
    assert all("cam1" not in x["chosen"] and x["frame_stamps_ns"]["cam1"] is None for x in broken)
    late = [x for x in live if x["stamp_ns"] > head["set_stamps_ns"][44]]  # the second loop: cam2 is back
    assert late and all("cam2" in x["present"] for x in late[-5:])
    assert "stopped:" in log
