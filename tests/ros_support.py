"""Helpers of the ROS tests: a private roscore, test frames, a stand-in selector, a tiny real model.

Not collected by pytest (no ``test_`` prefix). ``standin_selector`` is a cheap Selector-like object (FAST-ish
gradient energy + a real mucaslam policy) injected with ``~selector_factory`` where a test does not need
the network.
"""

from __future__ import annotations

import contextlib
import os
import shutil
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
    # checked in a child: this process may hold the ros2 extra's sensor_msgs already (same package names)
    check = subprocess.run([sys.executable, "-c", "import ros_support; ros_support.import_ros1()"],
                           capture_output=True, text=True, timeout=60,
                           env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    if check.returncode != 0:
        last = (check.stderr.strip().splitlines() or ["?"])[-1]
        return f"ROS 1 Python modules not importable in this venv ({last}); run scripts/link-ros.sh .venv/bin/python"
    return None


def import_ros1() -> None:
    """Import what the ROS 1 tests' children import, as the ROS 1 node does (link-ros.sh's modules first)."""
    from mucaslam.ros.node import ros1_modules_first

    ros1_modules_first()
    import rosbag  # noqa: F401
    import rospy  # noqa: F401
    import sensor_msgs.msg

    if not hasattr(sensor_msgs.msg.Image, "_md5sum"):
        raise ImportError(f"sensor_msgs from {sensor_msgs.msg.__file__} is not ROS 1's")


@contextlib.contextmanager
def roscore(home: Path) -> Iterator[dict[str, str]]:
    """A private master; children also import this module (``~selector_factory:=ros_support:...``)."""
    from ros1_master import private_master

    with private_master(home, extra_pythonpath=(str(REPO / "tests"),)) as env:
        yield env


def start(cmd: list[str], env: dict[str, str], log_path: Path) -> subprocess.Popen[bytes]:
    from ros1_master import start_process

    return start_process(cmd, env, log_path)


def stop(proc: subprocess.Popen[bytes], timeout: float = 10) -> int:
    from ros1_master import stop_process

    return stop_process(proc, timeout)


def node_cmd(*params: str) -> list[str]:
    """``mucaslam ros1`` with ``_name:=value`` private parameters (rospy puts them on the server)."""
    return [sys.executable, "-m", "mucaslam.cli", "ros1", *params]


def offline_choices(choices: Path) -> dict[int, list[str]]:
    """``set stamp -> chosen cameras`` of a ``mucaslam select`` choices file (the reference of the live tests)."""
    import pyarrow.parquet as pq

    out: dict[int, list[str]] = {}
    for row in pq.read_table(choices).to_pylist():
        out.setdefault(int(row["timestamp_ns"]), [])
        if row["chosen"]:
            out[int(row["timestamp_ns"])].append(row["camera"])
    return out


def textured_frame(rng: np.random.Generator, contrast: float, h: int = 480, w: int = 640) -> np.ndarray:
    """A grey frame whose amount of texture grows with ``contrast`` (0 flat .. 1 busy)."""
    base = np.full((h, w), 110, np.float32)
    blocks = rng.random((h // 16, w // 16)).astype(np.float32)
    tex = np.kron(blocks, np.ones((16, 16), np.float32)) * 255 - 128
    ramp = np.linspace(-8, 8, w, dtype=np.float32)[None, :]  # smooth: PNG stays small and fast to write
    return np.clip(base + contrast * tex + ramp, 0, 255).astype(np.uint8)


def make_dataset(root: Path, n_sets: int = 60, n_cams: int = 6, seed: int = 0, skew_ms: int = 2) -> Path:
    """A 6-camera folder dataset (``seq1``) at 20 Hz whose best camera changes every few sets."""
    from mucaslam.core.rig import default_rig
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
        from mucaslam.select.policy import PolicyConfig, make_policy

        cfg = policy_config if isinstance(policy_config, PolicyConfig) else PolicyConfig()
        self.policy = make_policy(cfg)
        self.cameras = cameras

    def score_image(self, img: np.ndarray) -> float:
        small = img[::4, ::4].astype(np.float32)
        return float(np.abs(np.diff(small, axis=1)).mean() + np.abs(np.diff(small, axis=0)).mean()) / 100.0

    def choose(self, frames, *, timestamp_ns=None, index=None):
        import math

        from mucaslam.core.types import Choice, Score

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

    from mucaslam.nets.checkpoint import save_safetensors
    from mucaslam.nets.cnn import build_model

    torch.manual_seed(0)
    net = build_model("tiny-cnn").eval()
    return save_safetensors(net, path)


class NanOnDarkSelector(StandinSelector):
    """The stand-in, handling undecodable frames like the real Selector (absent), and scoring NaN on an
    all-black image, as a model that fails on an input does."""

    def choose(self, frames, *, timestamp_ns=None, index=None):
        import math

        from mucaslam.core.errors import ImageDecodeError
        from mucaslam.core.types import Choice, Score

        scores = []
        for cam, ref in frames.frames.items():
            try:
                img = ref.load() if ref is not None else None
            except ImageDecodeError:
                img = None
            value = math.nan if img is None or not img.any() else self.score_image(img)
            scores.append(Score(cam, value))
        present = [s.camera for s in scores if math.isfinite(s.score)]
        chosen = self.policy.update({s.camera: s.score for s in scores}, present)
        return Choice(index or 0, timestamp_ns or 0, chosen, tuple(scores))


def nan_on_dark_selector(policy_config: object, cameras: tuple[str, ...]) -> NanOnDarkSelector:
    return NanOnDarkSelector(policy_config, cameras)


MALFORMED = {5: "step smaller than a row", 6: "unknown encoding", 7: "data shorter than height x step"}
DARK_SET = 9  # cam1's image is black: the stand-in model scores NaN
SILENT_SETS = range(12, 32)  # cam2 publishes nothing for 1 s


def publish_malformed(n_sets: int = 40, width: int = 64, height: int = 48) -> None:
    """Publish ``n_sets`` sets on /cam0..2/image_raw at 20 Hz: cam1 sends the :data:`MALFORMED` messages and
    one black image, cam2 stops for :data:`SILENT_SETS` and comes back (run in a child process)."""
    import rospy
    from sensor_msgs.msg import Image

    rospy.init_node("malformed_publisher", anonymous=True, disable_signals=True)
    pubs = {c: rospy.Publisher(f"/{c}/image_raw", Image, queue_size=50) for c in ("cam0", "cam1", "cam2")}
    deadline = time.monotonic() + 30
    while any(p.get_num_connections() == 0 for p in pubs.values()) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    rng = np.random.default_rng(0)
    for k in range(n_sets):
        stamp = rospy.Time(1000, k * PERIOD_NS)
        for cam, pub in pubs.items():
            if cam == "cam2" and k in SILENT_SETS:
                continue
            pixels = textured_frame(rng, 1.0, height, width)
            msg = Image(height=height, width=width, encoding="mono8", is_bigendian=0, step=width)
            msg.header.stamp = stamp
            msg.data = pixels.tobytes()
            if cam == "cam1":
                if k == 5:
                    msg.step = width // 2
                elif k == 6:
                    msg.encoding = "weird16"
                elif k == 7:
                    msg.data = pixels.tobytes()[: width * height // 2]
                elif k == DARK_SET:
                    msg.data = bytes(width * height)
            pub.publish(msg)
        time.sleep(PERIOD_NS / 1e9)
    time.sleep(1.0)
