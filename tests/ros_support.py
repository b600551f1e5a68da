"""Helpers of the ROS tests and the soak benchmark: a roscore on a free loopback port, frames, processes.

Not collected by pytest (no ``test_`` prefix). ``standin_selector`` is a cheap Selector-like object (FAST-ish
gradient energy + a real mucaslam policy) injected with ``~selector_factory`` where a test does not need
the network.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
PERIOD_NS = 50_000_000


def ros_missing_reason() -> str | None:
    """Why the live ROS tests cannot run here, or None."""
    if shutil.which("roscore") is None:
        return "Debian ROS 1 not installed (apt-get install ros-core python3-rospy ...; scripts/system-deps.sh)"
    try:
        import rosbag  # noqa: F401
        import rospy  # noqa: F401
        import sensor_msgs.msg  # noqa: F401
    except ImportError as err:
        return f"ROS 1 Python modules not importable in this venv ({err}); run scripts/link-ros.sh .venv/bin/python"
    return None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def ros_env(port: int, home: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        ROS_MASTER_URI=f"http://127.0.0.1:{port}",
        ROS_IP="127.0.0.1",
        ROS_HOSTNAME="127.0.0.1",
        ROS_HOME=str(home),
        ROS_LOG_DIR=str(home / "log"),
        PYTHONPATH=os.pathsep.join([str(REPO / "tests"), env.get("PYTHONPATH", "")]).rstrip(os.pathsep),
        PYTHONUNBUFFERED="1",
    )
    return env


@contextlib.contextmanager
def roscore(home: Path) -> Iterator[dict[str, str]]:
    """A private ROS master (``rosmaster --core``) on a free 127.0.0.1 port; yields the environment."""
    home.mkdir(parents=True, exist_ok=True)
    port = free_port()
    env = ros_env(port, home)
    log = (home / "roscore.log").open("w")
    proc = subprocess.Popen(["rosmaster", "--core", "-p", str(port)], env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            if proc.poll() is not None:
                raise RuntimeError(f"rosmaster exited: {(home / 'roscore.log').read_text()}")
            time.sleep(0.05)
        yield env
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def start(cmd: list[str], env: dict[str, str], log_path: Path) -> subprocess.Popen[bytes]:
    log = log_path.open("w")
    return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)


def stop(proc: subprocess.Popen[bytes], timeout: float = 10) -> int:
    """SIGINT (rospy shuts down cleanly and writes its stats), then wait."""
    import signal

    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return int(proc.returncode)


def node_cmd(*params: str) -> list[str]:
    """``mucaslam ros1`` with ``_name:=value`` private parameters (rospy puts them on the server)."""
    return [sys.executable, "-m", "mucaslam.cli", "ros1", *params]


def textured_frame(rng: np.random.Generator, contrast: float, h: int = 480, w: int = 640) -> np.ndarray:
    """A grey frame whose amount of texture grows with ``contrast`` (0 flat .. 1 busy)."""
    base = np.full((h, w), 110, np.float32)
    blocks = rng.random((h // 16, w // 16)).astype(np.float32)
    tex = np.kron(blocks, np.ones((16, 16), np.float32)) * 255 - 128
    ramp = np.linspace(-8, 8, w, dtype=np.float32)[None, :]  # smooth: PNG stays small and fast to write
    return np.clip(base + contrast * tex + ramp, 0, 255).astype(np.uint8)


def make_dataset(root: Path, n_sets: int = 60, n_cams: int = 6, seed: int = 0, skew_ms: int = 2) -> Path:
    """A 6-camera folder dataset (``seq1``) at 20 Hz whose best camera changes every few sets."""
    from mucaslam.rig import default_rig
    from mucaslam.sources.folder import FolderWriter

    rng = np.random.default_rng(seed)
    rig = default_rig(n_cams)
    writer = FolderWriter(root, rig)
    t0 = 1_700_000_000_000_000_000
    for k in range(n_sets):
        best = (k // 7) % n_cams
        for i, cam in enumerate(rig.names):
            contrast = 0.9 if i == best else rng.uniform(0.05, 0.5)
            stamp = t0 + k * PERIOD_NS + int(rng.integers(-skew_ms, skew_ms + 1)) * 1_000_000
            writer.write("seq1", cam, stamp, textured_frame(rng, contrast))
    return root


def dataset_from_synth(synth_root: Path, root: Path, n_sets: int = 60, seed: int = 0, skew_ms: int = 2) -> Path:
    """``n_sets`` 20 Hz sets made of the synth ``test`` preset's rendered frames (its sequences one after
    another, repeated), re-stamped as one sequence ``seq1`` with a small per-camera skew."""
    from mucaslam.sources.folder import FolderWriter, open_folder

    rng = np.random.default_rng(seed)
    src = open_folder(synth_root)
    pool = [fs for name in sorted(src.sequences) for fs in src.sequence(name).framesets()]
    pool = [fs for fs in pool if not fs.missing]
    writer = FolderWriter(root, src.rig)
    t0 = 1_700_000_000_000_000_000
    for k in range(n_sets):
        fs = pool[k % len(pool)]
        for cam, ref in fs.frames.items():
            stamp = t0 + k * PERIOD_NS + int(rng.integers(-skew_ms, skew_ms + 1)) * 1_000_000
            writer.write("seq1", cam, stamp, ref.load())  # type: ignore[union-attr]
    return root


class StandinSelector:
    """Selector-like (``choose``/``reset``): gradient energy on a 4x downscale + a real mucaslam policy."""

    def __init__(self, policy_config: object, cameras: tuple[str, ...]) -> None:
        from mucaslam.policy import PolicyConfig, make_policy

        cfg = policy_config if isinstance(policy_config, PolicyConfig) else PolicyConfig()
        self.policy = make_policy(cfg)
        self.cameras = cameras

    def score_image(self, img: np.ndarray) -> float:
        small = img[::4, ::4].astype(np.float32)
        return float(np.abs(np.diff(small, axis=1)).mean() + np.abs(np.diff(small, axis=0)).mean()) / 100.0

    def choose(self, frames, *, timestamp_ns=None, index=None):
        import math

        from mucaslam.types import Choice, Score

        scores = []
        for cam, ref in frames.frames.items():
            scores.append(Score(cam, self.score_image(ref.load()) if ref is not None else math.nan))
        present = [s.camera for s in scores if math.isfinite(s.score)]
        chosen = self.policy.update({s.camera: s.score for s in scores}, present)
        return Choice(index or 0, timestamp_ns or 0, chosen, tuple(scores))

    def reset(self) -> None:
        self.policy.reset()


def standin_selector(policy_config: object, cameras: tuple[str, ...]) -> StandinSelector:
    return StandinSelector(policy_config, cameras)


def tiny_model(path: Path) -> Path:
    """A real (randomly initialised, seeded) tiny-cnn model file the real Selector loads."""
    import torch

    from mucaslam.model import build_model, save_safetensors

    torch.manual_seed(0)
    net = build_model("tiny-cnn").eval()
    return save_safetensors(net, path)
