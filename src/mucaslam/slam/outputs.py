"""The pose files of a stream run, readable without ground truth and by evo as written.

* ``frames_<stream>.csv``: one row per frame set; for every tracked frame the raw ORB-SLAM3 camera pose
  ``T_map_cam`` (``map_x .. map_qw``, in the frame and scale of the map named in ``map``), and with ground truth
  also the Sim(3)-aligned body pose ``T_world_body`` (``x .. qw``).
* ``camera_poses_<stream>.txt``: the same raw poses as a TUM file (seconds).
* ``trajectories/<instance>/keyframes_tum.txt`` (TUM, seconds) and ``keyframes_euroc.csv`` (EuRoC: a
  ``#timestamp [ns],p_RS_R_x [m],...,q_RS_w [],...`` header, comma separated, nanoseconds, ``qw`` first; evo's
  ``euroc`` reader divides by 1e9), made from ORB-SLAM3's keyframe writer, whose output is TUM-shaped with
  nanosecond stamps (evo would read them as seconds) and is removed once converted.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.sequence import Dataset
from mucaslam.slam.evaluation import StreamRow, map_ids

FRAMES_HEAD = ("index,timestamp_ns,camera,instance,state,n_tracked,wall_ms,map_changed,"
               "map,map_x,map_y,map_z,map_qx,map_qy,map_qz,map_qw,x,y,z,qx,qy,qz,qw")
EUROC_HEAD = "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []"
ORBSLAM3_KEYFRAMES = "keyframes_euroc.txt"  # what ORB-SLAM3's SaveKeyFrameTrajectoryEuRoC is given (worker_child)
SNAP_NS = 1_000_000  # a keyframe stamp this close to a frame set's stamp is that stamp (float64 seconds lose ~100 ns)


def _pose_fields(T: NDArray[np.float64]) -> str:
    from mucaslam.core.poses import matrix_to_quat

    return ",".join(f"{v:.6f}" for v in (*T[:3, 3], *matrix_to_quat(T[:3, :3])))


def frames_table(rows: Sequence[StreamRow], aligned: dict[int, NDArray[np.float64]]) -> str:
    """The ``frames_*.csv`` text: every row, the raw map pose of every tracked row, the aligned pose where known."""
    ids, _, _ = map_ids(rows)
    lines = [FRAMES_HEAD]
    for k, (row, map_id) in enumerate(zip(rows, ids, strict=True)):
        r = row.result
        raw = ",,,,,,,"
        if r.tracked and r.pose_wc is not None:
            raw = f"{map_id if map_id is not None else ''}," + _pose_fields(np.asarray(r.pose_wc).reshape(4, 4))
        world = _pose_fields(aligned[k]) if k in aligned else ",,,,,,"
        lines.append(f"{r.index},{r.timestamp_ns},{r.camera},{row.instance},{r.state},{r.n_tracked},"
                     f"{r.wall_ms:.2f},{int(r.map_changed)},{raw},{world}")
    return "\n".join(lines) + "\n"


def write_camera_poses(path: Path, rows: Sequence[StreamRow]) -> None:
    """TUM file (seconds) of the raw map-frame camera pose ``T_map_cam`` of every tracked frame (each instance and
    map has its own frame and scale: the ``frames_*.csv`` rows say which)."""
    from mucaslam.core.poses import write_tum

    tracked = [r.result for r in rows if r.result.tracked and r.result.pose_wc is not None]
    stamps = np.array([r.timestamp_ns for r in tracked], dtype=np.int64)
    poses = np.array([np.asarray(r.pose_wc, dtype=np.float64).reshape(4, 4) for r in tracked]).reshape(-1, 4, 4)
    write_tum(path, stamps, poses)


def snap_stamps(ns: NDArray[np.int64], stamps: NDArray[np.int64]) -> NDArray[np.int64]:
    """Each of ``ns`` replaced by the nearest of the sorted frame-set ``stamps`` when within :data:`SNAP_NS`
    (ORB-SLAM3 writes float seconds), else kept as it is."""
    ns = np.asarray(ns, dtype=np.int64)
    if len(stamps) == 0:
        return ns
    k = np.searchsorted(stamps, ns)
    lo, hi = stamps[np.clip(k - 1, 0, len(stamps) - 1)], stamps[np.clip(k, 0, len(stamps) - 1)]
    near = np.where(np.abs(ns - lo) <= np.abs(hi - ns), lo, hi)
    return np.where(np.abs(near - ns) <= SNAP_NS, near, ns)


def convert_keyframes(folder: Path, frame_stamps_ns: NDArray[np.int64] | None = None) -> list[Path]:
    """Each ORB-SLAM3 keyframe file under ``folder`` as ``keyframes_tum.txt`` and ``keyframes_euroc.csv`` beside it
    (stamps snapped to ``frame_stamps_ns``, the frame sets' exact stamps); returns the files written."""
    from mucaslam.core.atomic import write_text_atomic

    stamps = np.sort(np.asarray(frame_stamps_ns if frame_stamps_ns is not None else [], dtype=np.int64))
    written = []
    for path in sorted(Path(folder).rglob(ORBSLAM3_KEYFRAMES)):
        tum, euroc = ["# timestamp tx ty tz qx qy qz qw"], [EUROC_HEAD]
        for line in path.read_text().splitlines():
            parts = line.split()
            if len(parts) != 8 or line.startswith("#"):
                continue
            ns = int(snap_stamps(np.array([round(float(parts[0]))]), stamps)[0])
            x, y, z, qx, qy, qz, qw = parts[1:]
            tum.append(f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d} {x} {y} {z} {qx} {qy} {qz} {qw}")
            euroc.append(f"{ns},{x},{y},{z},{qw},{qx},{qy},{qz}")
        for name, lines in (("keyframes_tum.txt", tum), ("keyframes_euroc.csv", euroc)):
            write_text_atomic(path.with_name(name), "\n".join(lines) + "\n")
            written.append(path.with_name(name))
        path.unlink()  # its nanosecond stamps in a TUM layout are what evo misreads
    return written


def record_stream(target: str | None, dataset: Dataset, sequence: str, label: str, streams: dict[str, list[StreamRow]],
            aligned: dict[str, dict[int, NDArray[np.float64]]], stream_dir: Path) -> None:
    """``--rerun``: the rig, ground truth, each stream's aligned body poses and the fused trajectory."""
    from mucaslam.core.recorder import open_optional

    recorder = open_optional(target, (sequence,), dataset.rig.names)
    if recorder is None:
        return
    with recorder:
        recorder.log_dataset_context(dataset, sequence)
        for key, rows in streams.items():
            done = sorted(aligned.get(key, {}))
            name = f"slam/{label}" if key == "stream" else f"slam/{label}/{key}"
            recorder.log_poses(sequence, name, [rows[k].result.timestamp_ns for k in done],
                               [aligned[key][k] for k in done])
        fused = stream_dir / "trajectory_body.txt"
        if fused.is_file():
            from mucaslam.core.poses import read_tum

            stamps, poses = read_tum(fused)
            recorder.log_trajectory(sequence, f"fused/{label}", poses, stamps)
