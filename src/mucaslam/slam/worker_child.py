"""The worker process's side of :mod:`mucaslam.slam.worker`: one ORB-SLAM3 system serving requests.

Run as ``python -m mucaslam.slam.worker_child SOCKET VOCAB SETTINGS LOG PACE_MS MAPS_DIR`` by
:class:`~mucaslam.slam.worker.SlamWorker`; the auth key comes in ``MUCASLAM_WORKER_KEY``. It listens on
the Unix socket, accepts the parent, points fds 1 and 2 at the log and answers until told to stop.
"""

from __future__ import annotations

import os
import sys
import time
from multiprocessing.connection import Connection, Listener
from pathlib import Path
from typing import Any

import numpy as np

from mucaslam.slam.keyframes import snapshot_path
from mucaslam.slam.worker import TRACKING_STATES


def _redirect_output(log_path: str) -> None:
    """Point C/C++ stdout and stderr (fds 1, 2) at ``log_path``; ORB-SLAM3 prints there."""
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)


class _Snapshots:
    """Writes the active map's keyframes, refined by ORB-SLAM3's bundle adjustment and loop closing, when the
    map stops tracking and at the end (:mod:`mucaslam.slam.keyframes` reads them; later files supersede).

    The per-frame poses a track call returns are ORB-SLAM3's first estimate, never corrected afterwards; its
    keyframes keep being optimised while their map lives, and a monocular map's keyframes are the only
    optimised poses pyorbslam3 gives out (``save_keyframe_trajectory_tum`` writes the active map's)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.tracking = False
        self.last_index = 0

    def after_frame(self, system: Any, index: int, tracked: bool) -> None:
        if self.tracking and not tracked:  # the map stops tracking while it is still the active, live map
            self.write(system, index)
        self.tracking, self.last_index = tracked, index

    def write(self, system: Any, index: int) -> None:
        """A side output: a file that cannot be written is reported in the worker's log, never ends the worker."""
        final = snapshot_path(self.folder, index, os.getpid())
        tmp = final.with_suffix(".tmp")
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            system.save_keyframe_trajectory_tum(str(tmp))
            os.replace(tmp, final)
        except OSError as err:
            print(f"mucaslam: keyframes of the map not written to {final}: {err}", file=sys.stderr, flush=True)


def _worker_main(conn: Connection, vocabulary: str, settings: str, log_path: str, pace_ms: float,
                 maps_dir: str) -> None:
    """Child process: build the system, then serve track / save / stop until told to stop."""
    _redirect_output(log_path)
    sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115 - lives as long as the process
    sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
    try:
        import pyorbslam3 as pos

        system = pos.Slam(vocabulary, settings, pos.Sensor.MONOCULAR)
    except Exception as err:  # the binding's own errors: report them, the parent decides
        conn.send(("error", f"cannot start ORB-SLAM3: {type(err).__name__}: {err}"))
        return
    conn.send(("ready", {"pid": os.getpid()}))
    ever_tracked = False
    snapshots = _Snapshots(Path(maps_dir))
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            break
        try:
            reply, ever_tracked = _serve(system, msg, ever_tracked, pace_ms, snapshots)
        except Exception as err:  # a binding error ends this worker; the parent records it as a crash
            conn.send(("error", f"{msg[0]}: {type(err).__name__}: {err}"))
            break
        conn.send(reply)
        if reply[0] == "stopped":
            break


def _serve(system: Any, msg: tuple[Any, ...], ever_tracked: bool, pace_ms: float,
           snapshots: _Snapshots) -> tuple[tuple[Any, ...], bool]:
    """Answer one request inside the child; returns the reply and whether anything was ever tracked."""
    kind = msg[0]
    if kind == "track":
        _, index, t_s, image = msg
        start = time.perf_counter()
        result = system.track_monocular(image, t_s)
        wall = (time.perf_counter() - start) * 1000.0
        pose = result.pose_wc
        state = result.state.name
        reply = (
            "result",
            {
                "index": index,
                "state": state,
                "n_tracked": int(result.num_tracked_points),
                "pose_wc": tuple(float(v) for v in np.asarray(pose).ravel()) if pose is not None else None,
                "wall_ms": wall,
                "map_changed": bool(system.map_changed()),
            },
        )
        # local mapping runs in its own thread: frames faster than it keeps up starve it
        rest = pace_ms / 1000.0 - (time.perf_counter() - start)
        if rest > 0:
            time.sleep(rest)
        # after a map reset ORB-SLAM3's writers abort (futex error) or segfault: only save a live map
        snapshots.after_frame(system, index, state in TRACKING_STATES)
        if state in TRACKING_STATES:
            return reply, True
        return reply, ever_tracked and state not in ("NOT_INITIALIZED", "NO_IMAGES_YET")
    if kind == "save":
        folder = Path(msg[1])
        folder.mkdir(parents=True, exist_ok=True)
        system.shutdown()
        files = []
        if ever_tracked or msg[2]:  # an empty or just reset map crashes the writers
            path = folder / "keyframes_euroc.txt"
            system.save_keyframe_trajectory_euroc(str(path))
            files.append(str(path))
            if snapshots.tracking:  # the map still tracking at the end: its keyframes as they stand now
                snapshots.write(system, snapshots.last_index + 1)
        return ("saved", files), ever_tracked
    if kind == "reset":
        system.reset_active_map()
        return ("reset_done",), False
    if kind == "stop":
        if not system.is_shutdown():
            system.shutdown()
        return ("stopped",), ever_tracked
    raise ValueError(f"unknown request {kind!r}")


def _child(argv: list[str]) -> int:
    """Entry point of the worker process (``python -m mucaslam.slam.worker_child SOCKET ... MAPS_DIR``)."""
    address, vocabulary, settings, log_path, pace, maps_dir = argv
    key = os.environ.pop("MUCASLAM_WORKER_KEY", "").encode()
    with Listener(address, family="AF_UNIX", authkey=key) as listener, listener.accept() as conn:
        _worker_main(conn, vocabulary, settings, log_path, float(pace), maps_dir)
    return 0


if __name__ == "__main__":
    raise SystemExit(_child(sys.argv[1:]))
