"""One ORB-SLAM3 instance in its own process, so that its crashes cannot take mucaslam down.

ORB-SLAM3 ends the process on a bad settings key or a real-valued ``Camera.fps``, segfaults when asked
to save an empty map, and prints to the C++ ``stdout``. :class:`SlamWorker` therefore runs each instance
in a child process (``python -m mucaslam.slam.worker_child``, connected over a Unix socket) that sends back
small messages; the child points file descriptors
1 and 2 at a log file (``os.dup2``), so C++ output goes there, not into ours. A child that dies is
reported as a :class:`FrameResult` with state ``CRASHED`` and a :class:`WorkerCrash` naming the exit
signal and the log's last lines, never as an exception in the caller.

Protocol (parent -> child): ``("track", index, t_s, image)``, ``("save", folder, unsafe)``, ``("reset",)``,
``("stop",)``;
(child -> parent): ``("ready", info)``, ``("result", dict)``, ``("saved", files)``, ``("error", text)``.
Images are ``(H, W)`` uint8 grey or ``(H, W, 3)`` uint8 BGR.
"""

from __future__ import annotations

import contextlib
import logging
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from multiprocessing.connection import Client, Connection
from pathlib import Path
from typing import Any

import numpy as np

from mucaslam.core.errors import SlamError
from mucaslam.core.types import Camera, Image

log = logging.getLogger(__name__)

CRASHED = "CRASHED"
NOT_FED = "NOT_FED"
"""State of a stream row whose chosen camera had no frame (or no camera was chosen)."""
TRACKING_STATES = ("OK", "OK_KLT")
"""States whose pose counts as tracked (coverage). RECENTLY_LOST poses are motion-model guesses."""


@dataclass(frozen=True)
class FrameResult:
    """What one SLAM instance made of one frame. ``pose_wc``: 16 floats, row-major camera-to-map."""

    index: int
    timestamp_ns: int
    camera: str
    state: str
    n_tracked: int
    pose_wc: tuple[float, ...] | None
    wall_ms: float
    map_changed: bool = False

    @property
    def tracked(self) -> bool:
        return self.state in TRACKING_STATES and self.pose_wc is not None


@dataclass(frozen=True)
class WorkerCrash:
    """How a worker died: exit code (negative: killed by that signal), signal name, log tail."""

    camera: str
    exitcode: int | None
    signal: str | None
    during: str
    log_tail: str

    def describe(self) -> str:
        how = f"signal {self.signal}" if self.signal else f"exit code {self.exitcode}"
        return (
            f"ORB-SLAM3 worker for {self.camera} died ({how}) during {self.during}; log tail: {self.log_tail[-300:]!r}"
        )


class SlamWorker:
    """A monocular ORB-SLAM3 for one camera, living in a child process.

    ``settings`` is the ORB-SLAM3 YAML text (default: :func:`mucaslam.slam.settings.orbslam3_settings`);
    ``pace_ms`` is the least time one frame takes, so local mapping keeps up.
    """

    def __init__(
        self,
        camera: Camera,
        vocabulary: Path,
        *,
        work_dir: Path | None = None,
        settings: str | None = None,
        pace_ms: float = 40.0,
        start_timeout_s: float = 300.0,
        frame_timeout_s: float = 60.0,
        maps_dir: Path | None = None,
    ) -> None:
        self.camera = camera
        self.vocabulary = Path(vocabulary)
        if not self.vocabulary.is_file():
            raise SlamError(f"vocabulary {self.vocabulary} does not exist: build one with 'mucaslam vocab build'")
        self.work_dir = Path(work_dir) if work_dir else Path(tempfile.mkdtemp(prefix=f"mucaslam-{camera.name}-"))
        self.work_dir.mkdir(parents=True, exist_ok=True)
        self.settings_path = self.work_dir / f"orbslam3_{camera.name}.yaml"
        if settings is None:
            from mucaslam.slam.settings import orbslam3_settings

            settings = orbslam3_settings(camera)
        self.settings_path.write_text(settings)
        self.log_path = self.work_dir / f"orbslam3_{camera.name}.log"
        # each map's keyframes as ORB-SLAM3 optimised them, written when the map stops tracking (slam.keyframes)
        self.maps_dir = Path(maps_dir) if maps_dir else self.work_dir / "maps"
        self.pace_ms = pace_ms
        self.start_timeout_s = start_timeout_s
        self.frame_timeout_s = frame_timeout_s
        self.crash: WorkerCrash | None = None
        self._last_t: float | None = None
        self._pending: tuple[int, int] | None = None
        self._process: Any = None
        self._conn: Connection | None = None
        self._socket_dir: str | None = None
        self._cpu_s: float | None = None
        self._frames_seen = 0

    # -- lifecycle ------------------------------------------------------------------------------------

    def start(self) -> bool:
        """Start the child and load the vocabulary; False (and :attr:`crash`) when it does not come up."""
        from mucaslam.core.extras import require

        require("pyorbslam3", "slam", "running ORB-SLAM3")
        # Unix socket paths are limited to ~107 bytes: keep it in a short private folder, not work_dir
        self._socket_dir = tempfile.mkdtemp(prefix="mucaslam-")
        address = os.path.join(self._socket_dir, "worker.sock")
        key = secrets.token_hex(16)
        env = dict(os.environ, MUCASLAM_WORKER_KEY=key)
        command = [
            sys.executable,
            "-m",
            "mucaslam.slam.worker_child",
            address,
            str(self.vocabulary),
            str(self.settings_path),
            str(self.log_path),
            str(self.pace_ms),
            str(self.maps_dir),
        ]
        with open(self.log_path, "ab") as log_file:
            self._process = subprocess.Popen(
                command, stdin=subprocess.DEVNULL, stdout=log_file, stderr=subprocess.STDOUT, env=env
            )
        deadline = time.monotonic() + self.start_timeout_s
        while self._conn is None:
            if self._process.poll() is not None:
                self._record_crash("start", "")
                return False
            try:
                self._conn = Client(address, family="AF_UNIX", authkey=key.encode())
            except (FileNotFoundError, ConnectionRefusedError):
                if time.monotonic() > deadline:
                    self._record_crash("start", "worker did not open its socket (killed)", hung=True)
                    self._stop_process()
                    return False
                time.sleep(0.05)
        reply = self._receive("start", self.start_timeout_s)
        if reply is None:
            return False
        if reply[0] == "error":
            self._record_crash("start", reply[1])
            self._stop_process()
            return False
        return True

    def close(self) -> None:
        """Stop the child (gracefully when it still answers)."""
        if self._process is None:
            return
        self._sample_cpu()
        if self.crash is None and self._process.poll() is None and self._conn is not None:
            try:
                self._conn.send(("stop",))
                self._receive("stop", 30.0)
            except (BrokenPipeError, OSError):
                pass
        self._stop_process()

    def __enter__(self) -> SlamWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def pid(self) -> int | None:
        return self._process.pid if self._process is not None else None

    @property
    def cpu_seconds(self) -> float | None:
        """CPU time (user + system, every thread) the child used, read from ``/proc`` on :meth:`close` and every
        200 frames; for a child that crashed, the last reading (a lower bound). None where ``/proc`` is missing."""
        return self._cpu_s

    @property
    def alive(self) -> bool:
        return self.crash is None and self._process is not None and self._process.poll() is None

    # -- tracking -------------------------------------------------------------------------------------

    def submit(self, image: Image, timestamp_ns: int, index: int) -> None:
        """Send one frame without waiting (see :meth:`collect`); several workers then run in parallel."""
        if self._pending is not None:
            raise SlamError(f"worker {self.camera.name}: collect() the previous frame before submitting another")
        t_s = timestamp_ns / 1e9
        if self._last_t is not None and t_s <= self._last_t:
            raise SlamError(
                f"worker {self.camera.name}: timestamp {t_s:.9f} s does not increase "
                f"(last {self._last_t:.9f} s); ORB-SLAM3 needs strictly increasing times"
            )
        self._last_t = t_s
        self._pending = (index, timestamp_ns)
        if not self.alive or self._conn is None:
            return
        try:
            self._conn.send(("track", index, t_s, np.ascontiguousarray(image)))
        except (BrokenPipeError, OSError):
            self._record_crash(f"frame {index}", "")

    def collect(self) -> FrameResult:
        """The result of the last :meth:`submit`; a dead worker gives state ``CRASHED``."""
        if self._pending is None:
            raise SlamError(f"worker {self.camera.name}: nothing submitted")
        index, ts = self._pending
        self._pending = None
        self._frames_seen += 1
        if self._frames_seen % 200 == 0:
            self._sample_cpu()
        reply = self._receive(f"frame {index}", self.frame_timeout_s) if self.alive else None
        if reply is not None and reply[0] == "error":
            self._record_crash(f"frame {index}", reply[1])
            self._stop_process()
        if reply is None or reply[0] != "result":
            return FrameResult(index, ts, self.camera.name, CRASHED, 0, None, 0.0)
        r = reply[1]
        return FrameResult(
            index, ts, self.camera.name, r["state"], r["n_tracked"], r["pose_wc"], r["wall_ms"], r["map_changed"]
        )

    def track(self, image: Image, timestamp_ns: int, index: int = 0) -> FrameResult:
        self.submit(image, timestamp_ns, index)
        return self.collect()

    def reset_map(self) -> bool:
        """Drop the active map (ORB-SLAM3 initialises a new one from the next frames)."""
        if not self.alive or self._conn is None:
            return False
        self._conn.send(("reset",))
        reply = self._receive("reset", self.frame_timeout_s)
        return reply is not None and reply[0] == "reset_done"

    def save(self, folder: Path, *, unsafe: bool = False) -> list[Path]:
        """Shut the system down and write its keyframe trajectory (EuRoC format) when its map has any.

        ``unsafe`` writes even when nothing was ever tracked, which segfaults ORB-SLAM3 (kept to show
        that such a crash is reported, not raised).
        """
        if not self.alive or self._conn is None:
            return []
        self._conn.send(("save", str(folder), unsafe))
        reply = self._receive("save", 120.0)
        if reply is not None and reply[0] == "error":
            self._record_crash("save", reply[1])
            self._stop_process()
        if reply is None or reply[0] != "saved":
            return []
        return [Path(p) for p in reply[1]]

    # -- internals ------------------------------------------------------------------------------------

    def _sample_cpu(self) -> None:
        if self._process is not None and self._process.poll() is None:
            cpu = process_cpu_seconds(self._process.pid)
            if cpu is not None:
                self._cpu_s = cpu

    def _receive(self, during: str, timeout_s: float) -> tuple[Any, ...] | None:
        if self._conn is None or self._process is None:
            return None
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                if self._conn.poll(0.2):
                    return tuple(self._conn.recv())
            except (EOFError, OSError):
                _wait(self._process, 5.0)
                self._record_crash(during, "")
                return None
            if self._process.poll() is not None:
                self._record_crash(during, "")
                return None
            if time.monotonic() > deadline:
                self._record_crash(during, f"no answer within {timeout_s:.0f} s (killed)", hung=True)
                self._stop_process()
                return None

    def _record_crash(self, during: str, message: str, *, hung: bool = False) -> None:
        if self.crash is not None:
            return
        if self._process is not None and not hung:
            _wait(self._process, 5.0)  # a dying child may not be reaped yet: wait for its exit status
        code = self._process.poll() if self._process is not None else None
        sig = None
        if code is not None and code < 0:
            try:
                sig = signal.Signals(-code).name
            except ValueError:
                sig = str(-code)
        tail = ""
        with contextlib.suppress(OSError):
            tail = self.log_path.read_text(errors="replace")[-2000:]
        self.crash = WorkerCrash(self.camera.name, code, sig, during, (message + "\n" + tail).strip())
        log.warning("%s", self.crash.describe())

    def _stop_process(self) -> None:
        proc = self._process
        if proc is None:
            return
        if not _wait(proc, 2.0):
            proc.terminate()
            if not _wait(proc, 5.0):
                proc.kill()
                _wait(proc, 5.0)
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._socket_dir is not None:
            shutil.rmtree(self._socket_dir, ignore_errors=True)
            self._socket_dir = None


def process_cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of a live process (all its threads) from ``/proc/PID/stat``; None off Linux."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # the command name (field 2) may hold spaces and parentheses: the fields after the last ')' are plain
    fields = stat[stat.rindex(")") + 2:].split()
    utime, stime = int(fields[11]), int(fields[12])  # fields 14 and 15 of proc(5), counted from 'state' (3)
    return (utime + stime) / os.sysconf("SC_CLK_TCK")


def _wait(proc: subprocess.Popen[bytes], timeout_s: float) -> bool:
    try:
        proc.wait(timeout_s)
        return True
    except subprocess.TimeoutExpired:
        return False
