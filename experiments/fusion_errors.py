"""Why the fusion gains little over synth's odometry: SLAM's and odometry's relative errors, against ground truth.

For every pair of frame sets ``(k, k + s)`` that one SLAM map tracked at both ends, the body motion between them
is taken three ways, as the camera's motion: from the map, from the odometry (through the rig's ``T_body_cam``) and
from ground truth. Reported per separation ``s`` (median over the pairs): the rotation error of
each input, and the error of the direction of travel (scale-free, so monocular maps are judged fairly), with the
share of pairs where the map's rotation is the closer one::

    python experiments/fusion_errors.py runs/route_s11/rep0/fixed/cam1 runs/route_s11/rep0/v7/selected-hysteresis \\
        --separations 10 100 300 --json docs/results/fusion-tuning.json

Run it on tuning renders only. A map that is locally worse than the odometry cannot make the fused trajectory
better, whatever its noise model: this table is what the fusion's weights have to work with.
"""

from __future__ import annotations

import argparse
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.poses import rotation_angle

COLUMNS = ["stream", "separation [frame sets]", "pairs", "rotation error SLAM / odometry [deg]",
           "SLAM rotation closer", "pairs that moved >= 5 cm", "camera travel direction error SLAM / odometry [deg]"]
MIN_TRAVEL_M = 0.05  # pairs that moved less have no direction of travel to compare


def _angle_deg(R: NDArray[np.float64]) -> float:
    return math.degrees(rotation_angle(R))


def _direction_error_deg(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    cos = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def map_camera_poses(data: dict[str, Any]) -> dict[str, dict[int, tuple[str, NDArray[np.float64]]]]:
    """Per SLAM map: frame set -> (camera, ``T_map_cam``)."""
    poses: dict[str, dict[int, tuple[str, NDArray[np.float64]]]] = defaultdict(dict)
    for k, observations in enumerate(data["observations"]):
        if data["ok"][k]:
            for obs in observations:
                poses[obs.segment][k] = (obs.camera, obs.pose_wc)
    return poses


def pair_errors(data: dict[str, Any], separation: int) -> dict[str, NDArray[np.float64]]:
    """Rotation and direction-of-travel errors of the map and of the odometry over every tracked pair.

    Both are taken in the camera's frame: a monocular map's unknown scale leaves the camera's direction of travel
    alone, but not the body's (the lever arm to the camera is metric)."""
    odo, gt, T_bc = data["odometry"], data["gt"], data["T_body_cam"]
    rot_slam, rot_odo, dir_slam, dir_odo = [], [], [], []
    for frames in map_camera_poses(data).values():
        for i, (cam_i, C_i) in frames.items():
            j = i + separation
            if j not in frames:
                continue
            cam_j, C_j = frames[j]
            d_slam = np.linalg.inv(C_i) @ C_j
            d_odo = np.linalg.inv(odo[i] @ T_bc[cam_i]) @ odo[j] @ T_bc[cam_j]
            d_gt = np.linalg.inv(gt[i] @ T_bc[cam_i]) @ gt[j] @ T_bc[cam_j]
            rot_slam.append(_angle_deg(d_slam[:3, :3].T @ d_gt[:3, :3]))
            rot_odo.append(_angle_deg(d_odo[:3, :3].T @ d_gt[:3, :3]))
            moved = min(np.linalg.norm(d_slam[:3, 3]), np.linalg.norm(d_odo[:3, 3])) > 0
            if np.linalg.norm(d_gt[:3, 3]) >= MIN_TRAVEL_M and moved:
                dir_slam.append(_direction_error_deg(d_slam[:3, 3], d_gt[:3, 3]))
                dir_odo.append(_direction_error_deg(d_odo[:3, 3], d_gt[:3, 3]))
    return {"rot_slam": np.array(rot_slam), "rot_odo": np.array(rot_odo), "dir_slam": np.array(dir_slam),
            "dir_odo": np.array(dir_odo)}


def row(stream: str, separation: int, errors: dict[str, NDArray[np.float64]]) -> list[str]:
    n = len(errors["rot_slam"])
    if n == 0:
        return [stream, str(separation), "0", "—", "—", "0", "—"]
    closer = float(np.mean(errors["rot_slam"] < errors["rot_odo"]))
    direction = (f"{np.median(errors['dir_slam']):.2f} / {np.median(errors['dir_odo']):.2f}"
                 if len(errors["dir_slam"]) else "—")
    return [stream, str(separation), str(n),
            f"{np.median(errors['rot_slam']):.2f} / {np.median(errors['rot_odo']):.2f}", f"{100 * closer:.0f} %",
            str(len(errors["dir_slam"])), direction]


def main(argv: list[str] | None = None) -> int:
    from fusion_tune import load_stream  # experiments/fusion_tune.py, next to this script
    from render_results import add_table_arguments, put_table

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("streams", nargs="+", type=Path, help="finished slam stream folders of a tuning render")
    parser.add_argument("--separations", nargs="+", type=int, default=[10, 100, 300],
                        help="frame-set separations of the pairs (default: %(default)s)")
    parser.add_argument("--json", type=Path, help="a results page (docs/results/*.json): the rows as one table")
    parser.add_argument("--title", default="Relative errors of the SLAM maps and of the odometry, against ground truth")
    add_table_arguments(parser, "python experiments/fusion_errors.py STREAM ... --separations 10 100 300")
    args = parser.parse_args(argv)
    if any(s < 1 for s in args.separations):
        parser.error(f"--separations {args.separations}: each must be a positive number of frame sets")
    rows = []
    for stream in args.streams:
        data = load_stream(stream)
        for separation in args.separations:
            rows.append(row(str(stream), separation, pair_errors(data, separation)))
            print("  ".join(rows[-1]), flush=True)
    if args.json:
        entry = {"title": args.title, "command": args.command, "date": args.date, "machine": args.machine,
                 "columns": COLUMNS, "rows": rows, "notes": list(args.note or [])}
        print(f"fusion_errors: {put_table(args.json, entry, 'Fusion tuning')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
