"""The live ROS 2 tests' graph stays on loopback: counted on a network interface of a private network namespace.

``unshare --net`` gives the test a namespace with loopback and one veth interface holding the default route;
the node and the publisher run there with the environment of the live tests (:func:`ros2_support.ros2_env`),
and the interface's transmit counter must not move. A control run with ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``
shows that the counter does see DDS traffic. Skipped where network namespaces cannot be made (no privilege)
or without the ``ros2`` extra.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from ros2_support import REPO, ros2_missing_reason

REASON = ros2_missing_reason()
pytestmark = [pytest.mark.ros, pytest.mark.skipif(REASON is not None, reason=REASON or "")]

SETUP = """set -e
ip link add v0 type veth peer name v1
sysctl -qw net.ipv6.conf.all.disable_ipv6=1 2>/dev/null || true
sysctl -qw net.ipv6.conf.default.disable_ipv6=1 2>/dev/null || true
ip addr add 192.0.2.5/24 dev v0
ip link set v0 up; ip link set v1 up; ip link set lo up
ip route add default dev v0
tx() { ip -s link show v0 | awk '/TX:/{getline; print $2}'; }
before=$(tx)
"$@"
echo "TX_PACKETS $(( $(tx) - before ))"
"""

PAIR = """
import subprocess, sys
from pathlib import Path
from ros2_support import node2_cmd, player2_cmd, ros2_env
work, data, scope = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
env = ros2_env(work / "home")
if scope == "SUBNET":
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
node = subprocess.Popen(node2_cmd("--image-topics", "/cam0/image_raw", "/cam1/image_raw",
                                  "--selector-factory", "ros_support:standin_selector"),
                        env=env, stdout=open(work / "node.log", "w"), stderr=subprocess.STDOUT)
try:
    r = subprocess.run(player2_cmd(data, "--record", str(work / "rec.jsonl"), "--rate", "10", "--frames", "20"),
                       env=env, capture_output=True, text=True, timeout=120)
finally:
    node.send_signal(2)
    node.wait(30)
print("PLAYER", r.returncode, r.stdout.strip().splitlines()[-1:] if r.stdout else r.stderr[-500:])
"""


def _netns_reason() -> str | None:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "unshare or ip (iproute2) not installed"
    probe = subprocess.run(["unshare", "--net", "ip", "link", "add", "v0", "type", "veth", "peer", "name", "v1"],
                           capture_output=True, text=True, timeout=20)
    if probe.returncode != 0:
        return f"cannot make a network namespace with a veth pair: {probe.stderr.strip()}"
    return None


def _tx_packets(tmp_path: Path, scope: str) -> tuple[int, str]:
    from ros_support import make_dataset

    data = tmp_path / "data"
    if not data.exists():
        make_dataset(data, n_sets=20, n_cams=2)
    work = tmp_path / scope
    work.mkdir()
    (work / "pair.py").write_text(PAIR)
    out = subprocess.run(["unshare", "--net", "bash", "-c", SETUP, "setup", sys.executable, str(work / "pair.py"),
                          str(work), str(data), scope],
                         capture_output=True, text=True, timeout=200, cwd=REPO,
                         env={**_env(), "PYTHONPATH": f"{REPO / 'tests'}:{REPO / 'src'}"})
    assert out.returncode == 0, out.stderr[-2000:]
    assert "PLAYER 0" in out.stdout, out.stdout + (work / "node.log").read_text()[-2000:]
    line = next(x for x in out.stdout.splitlines() if x.startswith("TX_PACKETS"))
    return int(line.split()[1]), out.stdout


def _env() -> dict[str, str]:
    import os

    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def test_the_live_tests_graph_sends_nothing_beyond_loopback(tmp_path: Path) -> None:
    reason = _netns_reason()
    if reason is not None:
        pytest.skip(reason)
    sent, log = _tx_packets(tmp_path, "LOCALHOST")
    assert sent == 0, log
    control, log = _tx_packets(tmp_path, "SUBNET")
    assert control > 0, log  # the counter does see a graph that discovers beyond loopback
