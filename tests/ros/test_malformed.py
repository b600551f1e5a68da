"""The ROS 1 node against a real roscore, fed malformed messages: it keeps running, answers every set and
counts each problem per camera in /diagnostics (a wrong step, an unknown encoding, data shorter than
height x step, a camera that stops and comes back, a NaN score from the model)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ros_support import DARK_SET, MALFORMED, REPO, SILENT_SETS, node_cmd, ros_missing_reason, roscore, start, stop

REASON = ros_missing_reason()
pytestmark = [pytest.mark.ros, pytest.mark.skipif(REASON is not None, reason=REASON or "")]

N_SETS = 40


def _log(path: Path) -> str:
    return path.read_text()[-3000:] if path.exists() else ""


def test_malformed_messages_are_counted_and_the_node_keeps_running(tmp_path: Path) -> None:
    stats = tmp_path / "stats.json"
    rec = tmp_path / "live.jsonl"
    with roscore(tmp_path / "ros_home") as master:
        node = start(node_cmd(
            "_image_topics:=[/cam0/image_raw,/cam1/image_raw,/cam2/image_raw]",
            "_selector_factory:=ros_support:nan_on_dark_selector",
            "_camera_timeout_s:=0.5", "_diagnostics_period_s:=0.3", f"_stats_path:={stats}",
        ), master, tmp_path / "node.log")
        listener = start([
            sys.executable, str(REPO / "tests" / "ros1_player.py"), "--listen-only", "60", "--record", str(rec),
            "--image-topics", "/mucaslam/image_raw", "--diagnostics", "--linger", "1.5", "--wait", "60",
        ], master, tmp_path / "listener.log")
        try:
            deadline = time.monotonic() + 60
            while "ready" not in _log(tmp_path / "listener.log") and time.monotonic() < deadline:
                assert listener.poll() is None, _log(tmp_path / "listener.log")
                time.sleep(0.1)
            pub = subprocess.run(
                [sys.executable, "-c", f"import ros_support; ros_support.publish_malformed({N_SETS})"],
                env=master, capture_output=True, text=True, timeout=90,
            )
            assert pub.returncode == 0, pub.stderr[-2000:]
            listener.wait(60)
            assert node.poll() is None, _log(tmp_path / "node.log")  # still running after every bad message
        finally:
            stop(listener)
            assert stop(node) == 0, _log(tmp_path / "node.log")
    lines = rec.read_text().splitlines()
    head, live = json.loads(lines[0]), [json.loads(x) for x in lines[1:]]
    assert len(live) == N_SETS  # every set answered, the bad ones included
    for k in (*MALFORMED, DARK_SET):
        assert "cam1" not in live[k]["chosen"]
    node_stats = json.loads(stats.read_text())
    cam1, cam2 = node_stats["cameras"]["cam1"], node_stats["cameras"]["cam2"]
    assert cam1["bad_messages"] == len(MALFORMED) and cam1["model_nan"] == 1
    assert cam2["returned"] == 1 and node_stats["select_errors"] == 0
    assert node_stats["cameras"]["cam0"]["bad_messages"] == 0
    last = head["diagnostics"][-1]
    assert last["mucaslam: camera cam1"]["values"]["bad_messages"] == str(len(MALFORMED))
    assert last["mucaslam: camera cam1"]["values"]["model_nan"] == "1"
    assert last["mucaslam: camera cam1"]["level"] >= 1  # WARN (ERROR once every camera has gone quiet at the end)
    assert last["mucaslam: camera cam2"]["values"]["returned"] == "1"
    assert len(SILENT_SETS) * 0.05 > 0.5  # the silence is longer than the camera timeout
