"""What the fusion could reach with better SLAM: ground-truth poses in place of ORB-SLAM3's, on tuning renders.

Each STREAM is a finished ``slam`` stream folder with ground truth. Its SLAM rows are fused again (in memory, as
``fusion_tune.py`` does) with the poses replaced, to separate what the SLAM's accuracy costs from what its
coverage and its maps' gaps cost:

* ``SLAM as run``: the stream's own per-frame poses, FusionConfig defaults, without and with the drive's
  revisits (loop closures, ``slam/revisits.py``; with them is what ``mucaslam slam`` does);
* ``ground truth, maps as run``: every tracked row's camera pose replaced by ground truth, each ORB-SLAM3 map
  still its own segment (own scale, no factor across its gaps); defaults, and with a SLAM rotation sigma of
  0.002 rad that trusts the perfect poses;
* ``ground truth, one map per camera``: the same, with every return of a camera in one segment, as if each
  camera re-entered its own map after every gap (perfect map re-use); sigma 0.002 rad, no growth across gaps;
* ``refined keyframes``: only the rows ORB-SLAM3 kept as keyframes, with the poses its bundle adjustment left
  them (``trajectories/<instance>/maps``, :mod:`mucaslam.slam.keyframes`), one factor per keyframe pair;
* ``revisits`` without the gate: the drive's revisits on odometry alone (no SLAM) and on the stream's SLAM,
  beside the same fusion without them; once with their two-view yaw, once with the ground-truth yaw between
  the same two frame sets (the ceiling of such loop closures).

A second table compares, over every pair of consecutive keyframes of a map, the rotation error of the refined
keyframes, of the per-frame tracking poses of the same two frames, and of odometry::

    python experiments/fusion_ceiling.py runs/route_s11_kf/rep0/fixed/cam* runs/route_s11_kf/rep0/default/* \\
        --json docs/results/fusion-tuning.json

Run it on tuning renders only.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.fusion import FusionConfig, Observation, Revisit

TIGHT = dataclasses.replace(FusionConfig(), slam_rot_rad=0.002)
TIGHT_NO_GAP = dataclasses.replace(TIGHT, slam_span_sqrt=False)
NO_GATE = dataclasses.replace(FusionConfig(), gate=False)
KEYFRAMES = dataclasses.replace(FusionConfig(), slam_rot_rad=0.004, slam_span_sqrt=False)


def camera_ground_truth(dataset: Path, sequence: str, cameras: set[str]) -> dict[str, NDArray[np.float64]]:
    """``groundtruth_<cam>.txt`` of each camera as ``(N, 4, 4)`` world poses, one per frame set."""
    from mucaslam.core.poses import read_tum

    return {cam: read_tum(dataset / sequence / f"groundtruth_{cam}.txt")[1] for cam in cameras}


def with_ground_truth(observations: list[list[Observation]], gt: dict[str, NDArray[np.float64]],
                      one_map_per_camera: bool) -> list[list[Observation]]:
    return [[Observation(o.camera if one_map_per_camera else o.segment, o.camera, gt[o.camera][k], o.map_points)
             for o in obs] for k, obs in enumerate(observations)]


def keyframe_observations(stream: Path, streams: dict[str, Any], stamps: NDArray[np.int64]
                          ) -> tuple[list[list[Observation]], list[tuple[str, int, int]]]:
    """Observations at each map's keyframes, with their refined poses; and the keyframe pairs ``(camera, i, j)``.

    A map segment takes the last map file that holds any of its tracked frames."""
    from mucaslam.slam.evaluation import map_ids
    from mucaslam.slam.keyframes import MAPS_DIR, read_snapshots

    out: list[list[Observation]] = [[] for _ in range(len(stamps))]
    pairs: list[tuple[str, int, int]] = []
    for key, rows in streams.items():
        ids, _, _ = map_ids(rows)
        segments: dict[tuple[str, int], dict[int, int]] = {}
        for k, (row, map_id) in enumerate(zip(rows, ids, strict=True)):
            if map_id is not None and row.result.pose_wc is not None:
                segments.setdefault((row.instance, map_id), {})[row.result.timestamp_ns] = k
        snapshots: dict[str, Any] = {}
        for (instance, map_id), at in segments.items():
            if instance not in snapshots:
                folder = stream / "trajectories" / instance / MAPS_DIR
                snapshots[instance] = read_snapshots(folder, stamps) if folder.is_dir() else []
            chosen = [s for s in snapshots[instance] if any(int(t) in at for t in s.stamps_ns)]
            if not chosen:
                continue
            snap = chosen[-1]
            ks = sorted(((at[int(t)], T) for t, T in zip(snap.stamps_ns, snap.poses_wc, strict=True) if int(t) in at),
                        key=lambda p: p[0])
            for k, T in ks:
                row = rows[k]
                out[k].append(Observation(f"{key}/{instance}:{map_id}", row.result.camera, T, row.result.n_tracked))
            pairs += [(rows[a].result.camera, a, b) for (a, _), (b, _) in itertools.pairwise(ks)]
    return out, pairs


def _angle_deg(R: NDArray[np.float64]) -> float:
    from mucaslam.core.poses import rotation_angle

    return float(np.degrees(rotation_angle(R)))


def pair_errors(keyframes: list[list[Observation]], observations: list[list[Observation]],
                pairs: list[tuple[str, int, int]], odometry: NDArray[np.float64],
                gt: dict[str, NDArray[np.float64]], T_body_cam: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
    """``(P, 3)`` rotation errors [deg] of each keyframe pair: refined keyframes, tracking poses, odometry."""
    def pose(obs: list[Observation], camera: str) -> NDArray[np.float64]:
        return next(o.pose_wc for o in obs if o.camera == camera)

    errors = []
    for cam, i, j in pairs:
        truth = gt[cam][i][:3, :3].T @ gt[cam][j][:3, :3]
        cam_i, cam_j = odometry[i] @ T_body_cam[cam], odometry[j] @ T_body_cam[cam]
        estimates = [pose(keyframes[i], cam)[:3, :3].T @ pose(keyframes[j], cam)[:3, :3],
                     pose(observations[i], cam)[:3, :3].T @ pose(observations[j], cam)[:3, :3],
                     cam_i[:3, :3].T @ cam_j[:3, :3]]
        errors.append([_angle_deg(E.T @ truth) for E in estimates])
    return np.array(errors).reshape(-1, 3)


def _yaw(R: NDArray[np.float64]) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


def true_revisits(found: list[Revisit], gt_body: NDArray[np.float64]) -> list[Revisit]:
    """The same revisits with the ground-truth body yaw between their two frame sets."""
    return [dataclasses.replace(r, yaw_rad=_yaw(gt_body[r.first][:3, :3].T @ gt_body[r.second][:3, :3]))
            for r in found]


def fuse_with_revisits(data: dict[str, Any], observations: list[list[Observation]], loops: list[Revisit]) -> float:
    """ATE [m] of odometry + ``observations`` + the revisit factors ``loops``, without the gate."""
    from mucaslam.fusion import fuse, trajectory_metrics

    fused = fuse(data["stamps"], data["odometry"], observations, data["T_body_cam"], NO_GATE, loops)
    ok = data["ok"]
    return float(trajectory_metrics(fused.poses[ok], data["gt"][ok], data["stamps"][ok]).ate_rmse_m)


def main() -> int:
    from fusion_tune import fuse_and_judge, load_stream  # experiments/, next to this script
    from render_results import add_table_arguments, put_table

    from mucaslam.fusion import trajectory_metrics
    from mucaslam.slam.fusion_run import dataset_revisits, fusion_inputs
    from mucaslam.slam.summary import read_summary, summary_path

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("streams", nargs="+", type=Path)
    parser.add_argument("--json", type=Path, help="a results page (docs/results/*.json): the two tables")
    add_table_arguments(parser, "python experiments/fusion_ceiling.py STREAM ... --json "
                                "docs/results/fusion-tuning.json")
    args = parser.parse_args()
    rows_out, pair_rows = [], []
    # the revisits depend on the drive, not on the stream: found once per render (ORB on a dozen frames each)
    revisits_by_render: dict[tuple[str, str], list[Revisit]] = {}
    for stream in args.streams:
        summary = read_summary(summary_path(stream))
        config = summary.get("config") or read_summary(summary_path(Path(summary["composed_from"][0])))["config"]
        inputs = fusion_inputs(stream, run_config=config)
        render = (str(config["dataset"]), str(config["sequence"]))
        first = render not in revisits_by_render
        if first:
            revisits_by_render[render] = dataset_revisits(stream, inputs, config)
        data = {**load_stream(stream, revisits=False), "revisits": revisits_by_render[render]}
        streams = inputs.streams
        cameras = {o.camera for obs in data["observations"] for o in obs}
        gt = camera_ground_truth(Path(config["dataset"]), config["sequence"], cameras)
        ok = data["ok"]
        odo = trajectory_metrics(data["odometry"][ok], data["gt"][ok], data["stamps"][ok]).ate_rmse_m
        keyframes, pairs = keyframe_observations(stream, streams, data["stamps"])
        variants = [("SLAM as run, no revisits", data["observations"], FusionConfig()),
                    ("ground truth, maps as run", with_ground_truth(data["observations"], gt, False), FusionConfig()),
                    ("ground truth, maps as run, sigma 0.002", with_ground_truth(data["observations"], gt, False),
                     TIGHT),
                    ("ground truth, one map per camera, sigma 0.002",
                     with_ground_truth(data["observations"], gt, True), TIGHT_NO_GAP)]
        if pairs:
            variants.append(("refined keyframes, sigma 0.004 per pair", keyframes, KEYFRAMES))
        cell = fuse_and_judge(data, FusionConfig())  # what mucaslam slam does now: with the revisits
        rows_out.append([str(stream), f"SLAM as run + {len(data['revisits'])} revisits (the defaults)", f"{odo:.3f}",
                         f"{cell['ate_m']:.3f}", f"{cell['ate_m'] / odo:.2f}", f"{100 * cell['constrained']:.0f} %"])
        print(f"{stream}  defaults with revisits: x{cell['ate_m'] / odo:.2f}", flush=True)
        for name, observations, fusion in variants:
            cell = fuse_and_judge({**data, "observations": observations}, fusion, revisits=False)
            ratio = cell["ate_m"] / odo
            print(f"{stream}  {name}: x{ratio:.2f} ({cell['ate_m']:.3f} / {odo:.3f} m), "
                  f"constrained {100 * cell['constrained']:.0f} %", flush=True)
            rows_out.append([str(stream), name, f"{odo:.3f}", f"{cell['ate_m']:.3f}", f"{ratio:.2f}",
                             f"{100 * cell['constrained']:.0f} %"])
        loops = {"measured": data["revisits"], "ground truth": true_revisits(data["revisits"], data["gt"])}
        if first:
            yaw_err = [abs(np.degrees(np.angle(np.exp(1j * (m.yaw_rad - t.yaw_rad)))))
                       for m, t in zip(loops["measured"], loops["ground truth"], strict=True)]
            print(f"{render[0]}: {len(yaw_err)} revisits, two-view yaw error median {np.median(yaw_err):.2f} deg",
                  flush=True)
        no_slam: list[list[Observation]] = [[] for _ in data["observations"]]
        revisit_rows: list[tuple[str, list[list[Observation]], list[Revisit]]] = [
            ("SLAM as run, no gate", data["observations"], [])]
        revisit_rows += [(f"SLAM as run, no gate, revisits ({kind} yaw)", data["observations"], found)
                         for kind, found in loops.items()]
        if first:  # odometry + revisits does not depend on the stream: once per render
            revisit_rows += [(f"no SLAM, revisits ({kind} yaw), {len(found)} revisits", no_slam, found)
                             for kind, found in loops.items()]
        for name, observations, extra in revisit_rows:
            ate = fuse_with_revisits(data, observations, extra)
            print(f"{stream}  {name}: x{ate / odo:.2f} ({ate:.3f} / {odo:.3f} m)", flush=True)
            rows_out.append([str(stream), name, f"{odo:.3f}", f"{ate:.3f}", f"{ate / odo:.2f}", "—"])
        if pairs:
            err = pair_errors(keyframes, data["observations"], pairs, data["odometry"], gt, inputs.T_body_cam)
            med = np.median(err, axis=0)
            pair_rows.append([str(stream), str(len(pairs)), f"{med[0]:.2f}", f"{med[1]:.2f}", f"{med[2]:.2f}",
                              f"{100 * float(np.mean(err[:, 0] < err[:, 2])):.0f} %"])
            print(f"{stream}  keyframe pairs {len(pairs)}: median rotation error refined {med[0]:.2f}, tracking "
                  f"{med[1]:.2f}, odometry {med[2]:.2f} deg", flush=True)
    if args.json:
        common = {"command": args.command, "date": args.date, "machine": args.machine}
        put_table(args.json, {"title": "Fusion ceiling: ground-truth poses in place of ORB-SLAM3's", **common,
                              "columns": ["stream", "SLAM poses", "odometry ATE [m]", "fused ATE [m]", "x odometry",
                                          "constrained by SLAM"],
                              "rows": rows_out, "notes": args.note or []}, "Fusion tuning")
        put_table(args.json, {"title": "Refined keyframes against tracking poses: rotation error per keyframe pair",
                              **common,
                              "columns": ["stream", "keyframe pairs", "refined keyframes [deg]",
                                          "tracking poses, same frames [deg]", "odometry [deg]",
                                          "refined closer than odometry"],
                              "rows": pair_rows, "notes": []}, "Fusion tuning")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
