"""experiments/soak_ros.py: a short soak of each live node, its JSON report (both ends counted) and its plot."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ros2_support import ros2_missing_reason
from ros_support import make_dataset, ros_missing_reason

REASONS = {1: ros_missing_reason(), 2: ros2_missing_reason()}
pytestmark = pytest.mark.ros


@pytest.mark.parametrize("ros", [1, 2])
def test_soak_report_accounts_for_every_set(script, tmp_path: Path, ros: int) -> None:
    if REASONS[ros] is not None:
        pytest.skip(REASONS[ros])
    data = make_dataset(tmp_path / "data", n_sets=20)
    out, plot = tmp_path / "soak.json", tmp_path / "soak.png"
    argv = ["--ros", str(ros), "--duration", "3", "--data", str(data), "--json", str(out), "--plot", str(plot)]
    assert script("soak_ros").main(argv) == 0
    report = json.loads(out.read_text())
    assert report["ros"] == ros and report["cameras"] == 6 and report["duration_s"] == 3.0
    assert report["published_sets"] > 20
    assert report["answered_sets"] + report["lost_sets"] == report["published_sets"]
    assert report["answered_complete"] + report["answered_with_gaps"] == report["answered_sets"]
    assert sum(report["lost_sets_where"].values()) + report["unexplained"] == report["lost_sets"]
    assert report["frames_sent_per_camera"] == report["published_sets"]
    assert all(0 < n <= report["published_sets"] for n in report["frames_received_per_camera"].values())
    # how many sets the node answers is a benchmark (docs/results/ros.md), not a test: a loaded machine answers fewer
    assert report["answered_sets"] > 0
    assert set(report["latency_e2e_ms"]) == {"p50", "p95", "p99"} and report["latency_in_node_ms"]["p50"] > 0
    assert report["memory_samples"] and report["rss_mb"]["max"] >= report["rss_mb"]["start"]
    assert plot.stat().st_size > 1000
    assert report["node_exit_code"] == 0 and 0 <= report["node_stop_s"] < 30


def test_account_puts_each_lost_set_where_it_went(script) -> None:
    soak = script("soak_ros")
    owner = {(c, 1000 * k + i): k for k in range(5) for i, c in enumerate(("cam0", "cam1"))}
    # set 1 answered with a gap (cam1 lost), set 3 never formed, set 4 dropped by the queue
    live = [{"frame_stamps_ns": {"cam0": 1000 * k, "cam1": 1000 * k + 1}, "present": ["cam0", "cam1"]} for k in (0, 2)]
    live.insert(1, {"frame_stamps_ns": {"cam0": 1000, "cam1": None}, "present": ["cam0"]})
    stats = {"sets": 4, "below_min_cameras": 0, "dropped_sets": 1, "select_errors": 0, "selected": 3,
             "cameras": {"cam0": {"messages": 4, "sync_misses": 0}, "cam1": {"messages": 3, "sync_misses": 1}}}
    out = soak.account(5, live, owner, stats, 5)
    assert (out["answered_sets"], out["answered_complete"], out["answered_with_gaps"]) == (3, 2, 1)
    assert out["lost_sets"] == 2 and out["unexplained"] == 0
    where = out["lost_sets_where"]
    assert where["never formed in the node (frames lost on the way in)"] == 1
    assert where["dropped by the node's queue (selector behind)"] == 1


def test_a_node_that_ignores_sigint_leaves_its_stacks_in_the_log(script, tmp_path: Path) -> None:
    soak = script("soak_ros")
    log = tmp_path / "node.log"
    code = "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); print('up', flush=True); time.sleep(60)"
    with log.open("w") as out:
        node = subprocess.Popen([sys.executable, "-c", code], stdout=out, stderr=subprocess.STDOUT, cwd=tmp_path,
                                env={"PYTHONFAULTHANDLER": "1"})
    deadline = time.monotonic() + 30
    while "up" not in log.read_text():
        if node.poll() is not None or time.monotonic() > deadline:
            node.kill()
            pytest.fail(f"the child exited early or never started: {log.read_text()}")
        time.sleep(0.01)
    rc, stop_s = soak.stop_node(node, 0.5)
    assert rc == -signal.SIGABRT and 0.5 <= stop_s < 20
    assert "time.sleep" in log.read_text() or "<string>" in log.read_text()  # faulthandler's stack of the hang
    assert not list(tmp_path.glob("core*"))  # stacks, not a core file
