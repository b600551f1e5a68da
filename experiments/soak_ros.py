"""Soak test of the live node, ROS 1 or ROS 2: 6 cameras at 20 Hz for minutes; latency, drops and memory over time.

    .venv/bin/python experiments/soak_ros.py --ros 2 --duration 180 [--data data/test] [--model M.onnx]
        [--json runs/soak_ros2.json] [--plot docs/img/soak_ros2.png]

ROS 1: a private master on a free loopback port. ROS 2: a random ``ROS_DOMAIN_ID``, loopback discovery
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) and the node's shipped Fast DDS profile (32 MB shared-memory
segment + UDPv4 held to 127.0.0.1) for both processes. The node (``mucaslam ros1`` / ``mucaslam ros2``,
default parameters: queue of 2 sets, drop-oldest) runs in one process; the player (``tests/ros1_player.py`` /
``tests/ros2_player.py``: the dataset's frames looped, stamps shifted every loop, real time) in another,
which also records every selection message. The benchmark samples the node's RSS and CPU time every second
from ``/proc``. Reported:

* latency: end-to-end (last frame of a set published -> selection received, one monotonic clock) and in
  the node (newest frame of the set arrived -> choice made), p50/p95/p99;
* sets, counted at both ends: each answer is matched to the published set its frames came from (so a set
  that went out with a gap still counts as answered), and every published set without an answer is put
  where it went: never formed in the node (its frames lost on the way in), dropped by the node's queue,
  below ``min_cameras``, skipped on a selection error, or answered but the answer lost on the way back;
* memory: node RSS at start, end, max, and its slope after the first 30 s (MB/min);
* the machine: CPU, cores, load average before/after (the machine may be shared; say so).

Without ``--model`` the shipped default model is used when present, else a seeded random ``tiny-cnn``
(the cost of the tiny preset, not its quality, matters here).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import resource
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def stop_node(node: subprocess.Popen[bytes], timeout_s: float) -> tuple[int, float]:
    """SIGINT, then (the node runs with PYTHONFAULTHANDLER) SIGABRT so that node.log holds every thread's stack
    when it hangs, then SIGKILL. Returns the exit code and the seconds from SIGINT to exit."""
    start = time.monotonic()
    if node.poll() is None:
        node.send_signal(signal.SIGINT)
        try:
            node.wait(timeout_s)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(OSError):  # the stacks are wanted, not a core file in the working folder
                resource.prlimit(node.pid, resource.RLIMIT_CORE, (0, 0))
            node.send_signal(signal.SIGABRT)
            try:
                node.wait(10)
            except subprocess.TimeoutExpired:
                node.kill()
                node.wait()
    return int(node.returncode), time.monotonic() - start


def _rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def _cpu_s(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _dataset(args: argparse.Namespace, work: Path) -> Path:
    if args.data is not None:
        return Path(args.data)
    default = REPO / "data" / "test"
    if default.exists():
        return default
    sys.path.insert(0, str(REPO / "tests"))
    from ros_support import make_dataset

    print("soak: data/test not rendered; using generated textured frames")
    return Path(make_dataset(work / "data", n_sets=60))


def _model(args: argparse.Namespace, work: Path) -> tuple[str, str]:
    if args.model:
        return str(args.model), Path(args.model).name
    from mucaslam.select.selector import DEFAULT_MODEL

    if DEFAULT_MODEL.exists():
        return str(DEFAULT_MODEL), f"shipped default ({DEFAULT_MODEL.name})"
    import torch

    from mucaslam.nets.checkpoint import save_safetensors
    from mucaslam.nets.cnn import build_model

    torch.manual_seed(0)
    weights = save_safetensors(build_model("tiny-cnn").eval(), work / "tiny.safetensors")
    try:
        from mucaslam.nets.export import ExportConfig
        from mucaslam.nets.export import run as export

        onnx = export(ExportConfig(checkpoint=weights, out=work / "tiny.onnx"))
        return str(onnx), "tiny-cnn ONNX Runtime (random seeded weights; no shipped model yet)"
    except ImportError:
        return str(weights), "tiny-cnn PyTorch (random seeded weights; no shipped model yet)"


def _frame_owner(data: Path, sequence: str | None, n_published: int, period_ns: int) -> dict[tuple[str, int], int]:
    """``(camera, frame stamp) -> published set number`` for the player's looped, re-stamped stream."""
    from mucaslam.sources.folder import open_folder

    ds = open_folder(data)
    seq = ds.sequence(sequence) if sequence else next(iter(ds.sequences.values()))
    sets = list(seq.framesets())
    span = sets[-1].timestamp_ns - sets[0].timestamp_ns + period_ns
    out = {}
    for n in range(n_published):
        loop, i = divmod(n, len(sets))
        for cam, ref in sets[i].frames.items():
            if ref is not None:
                out[(cam, ref.timestamp_ns + loop * span)] = n
    return out


def account(published: int, live: list[dict[str, Any]], owner: dict[tuple[str, int], int],
            node_stats: dict[str, Any], sent_per_camera: int) -> dict[str, Any]:
    """Both ends' counts: which published sets were answered (complete or with gaps) and where the rest went."""
    answered: dict[int, bool] = {}
    for x in live:
        found = [owner.get((c, int(s))) for c, s in x["frame_stamps_ns"].items() if s is not None]
        sets = [k for k in found if k is not None]
        if sets:
            answered[max(set(sets), key=sets.count)] = len(x["present"]) == len(x["frame_stamps_ns"])
    lost = published - len(answered)
    formed = int(node_stats["sets"]) + int(node_stats["below_min_cameras"])
    where = {
        "never formed in the node (frames lost on the way in)": max(0, published - formed),
        "dropped by the node's queue (selector behind)": int(node_stats["dropped_sets"]),
        "below min_cameras": int(node_stats["below_min_cameras"]),
        "skipped on a selection error": int(node_stats["select_errors"]),
        "answered, answer lost on the way back": max(0, int(node_stats["selected"]) - len(live)),
    }
    received = {c: int(v["messages"]) for c, v in node_stats["cameras"].items()}
    return {
        "published_sets": published,
        "answered_sets": len(answered),
        "answered_complete": sum(answered.values()),
        "answered_with_gaps": len(answered) - sum(answered.values()),
        "lost_sets": lost,
        "lost_sets_where": where,
        "unexplained": lost - sum(where.values()),
        "frames_sent_per_camera": sent_per_camera,
        "frames_received_per_camera": received,
        "node_sync_misses": sum(int(c["sync_misses"]) for c in node_stats["cameras"].values()),
    }


def _plot(result: dict[str, Any], samples: list[dict[str, Any]], live: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    t0 = live[0]["received_mono_ns"] if live else 0
    t = [(x["received_mono_ns"] - t0) / 1e9 for x in live]
    ax1.plot(t, [x["e2e_ms"] for x in live], ",", alpha=0.5, label="end-to-end")
    ax1.plot(t, [x["latency_ms"] for x in live], ",", alpha=0.5, label="in node")
    lat = result["latency_e2e_ms"]
    ax1.axhline(lat["p95"], color="C3", lw=1, label=f"p95 end-to-end {lat['p95']:.1f} ms")
    ax1.set_ylabel("latency (ms)")
    ax1.set_ylim(0, max(60.0, lat["p99"] * 1.5))
    ax1.legend(loc="upper right", fontsize=8, markerscale=20)
    ax1.set_title(result["title"], fontsize=9)
    ts = [(s["mono_ns"] - t0) / 1e9 for s in samples]
    ax2.plot(ts, [s["rss_mb"] for s in samples], color="C2")
    ax2.set_ylabel("node RSS (MB)")
    ax2.set_xlabel("time (s)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    print(f"soak: plot {path}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ros", type=int, choices=(1, 2), default=2, help="which node: ROS 1 (rospy) or ROS 2 (rclpy)")
    p.add_argument("--duration", type=float, default=180.0, help="seconds of playing (default 180)")
    p.add_argument("--data", type=Path, default=None, help="folder dataset (default data/test)")
    p.add_argument("--sequence", default=None)
    p.add_argument("--model", type=Path, default=None)
    p.add_argument("--backend", default="auto")
    p.add_argument("--threads", type=int, default=1, help="selector threads (default 1: the player needs a core)")
    p.add_argument("--policy", default="argmax")
    p.add_argument("--bgr", action="store_true", help="publish the frames as bgr8 (3x the bytes of mono8)")
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME:=VALUE",
        help="extra node parameter, e.g. --param queue_size:=4 (repeatable)",
    )
    p.add_argument("--json", type=Path, default=None, help="result JSON (default runs/soak_ros<N>.json)")
    p.add_argument("--plot", type=Path, default=None, help="PNG of latency and memory over time")
    args = p.parse_args(argv)
    args.json = args.json or REPO / "runs" / f"soak_ros{args.ros}.json"
    sys.path.insert(0, str(REPO / "tests"))  # the players and the private ROS 1 master / ROS 2 environment

    from mucaslam.core.threads import cpu_model
    from ros1_master import private_master, start_process, stop_process

    work = Path(tempfile.mkdtemp(prefix=f"soak_ros{args.ros}_"))
    data = _dataset(args, work)
    model, model_name = _model(args, work)
    from mucaslam.sources.folder import open_folder

    ds = open_folder(data)
    image_topics = [f"/{c}/image_raw" for c in ds.rig.names]
    load_before = os.getloadavg()
    samples: list[dict[str, Any]] = []
    node_stats_path = work / "node_stats.json"
    with contextlib.ExitStack() as stack:
        if args.ros == 1:
            env = stack.enter_context(private_master(work / "ros_home"))
            params = {"image_topics": "[" + ",".join(image_topics) + "]", "model": model, "backend": args.backend,
                      "threads": args.threads, "policy": args.policy, "stats_path": node_stats_path}
            node_cmd = [sys.executable, "-m", "mucaslam.cli", "ros1", *(f"_{k}:={v}" for k, v in params.items()),
                        *(f"_{x}" for x in args.param)]
        else:
            from ros2_support import ros2_env

            env = ros2_env(work / "ros_home")
            node_cmd = [sys.executable, "-m", "mucaslam.cli", "ros2", "--image-topics", *image_topics,
                        "--model", model, "--backend", args.backend, "--threads", str(args.threads),
                        "--policy", args.policy, "--stats-path", str(node_stats_path)]
            if args.param:
                node_cmd += ["--ros-args", *(a for x in args.param for a in ("-p", x))]
        node = start_process(node_cmd, {**env, "PYTHONFAULTHANDLER": "1"}, work / "node.log")
        stop = threading.Event()

        def sample() -> None:
            while not stop.is_set():
                samples.append(
                    {
                        "mono_ns": time.monotonic_ns(),
                        "rss_mb": _rss_mb(node.pid),
                        "cpu_s": _cpu_s(node.pid),
                        "load1": os.getloadavg()[0],
                    }
                )
                stop.wait(1.0)

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        rec = work / "live.jsonl"
        player = REPO / "tests" / ("ros1_player.py" if args.ros == 1 else "ros2_player.py")
        cmd = [sys.executable, str(player), str(data), "--duration", str(args.duration), "--record", str(rec),
               "--wait", "120", "--linger", "2"]
        if args.sequence:
            cmd += ["--sequence", args.sequence]
        if args.bgr:
            cmd.append("--bgr")
        player_proc = start_process(cmd, env, work / "player.log")
        try:
            player_rc = player_proc.wait(args.duration + 300)
        finally:  # Ctrl-C or a timeout must not leave the node or the player behind
            stop_process(player_proc)
            stop.set()
            sampler.join()
            node_rc, node_stop_s = stop_node(node, 30)
    if player_rc != 0:
        print((work / "player.log").read_text()[-3000:], (work / "node.log").read_text()[-3000:], file=sys.stderr)
        return 1
    lines = [json.loads(x) for x in rec.read_text().splitlines()]
    head, live = lines[0], lines[1:]
    node_stats = json.loads(node_stats_path.read_text())
    published = head["set_stamps_ns"]
    counts = account(len(published), live, _frame_owner(data, args.sequence, len(published),
                                                        round(1e9 / head["rate_hz"])), node_stats, len(published))
    e2e = np.array([x["e2e_ms"] for x in live if x["e2e_ms"] is not None])
    in_node = np.array([x["latency_ms"] for x in live])
    select = np.array([x["select_ms"] for x in live])
    first = live[0]["received_mono_ns"] if live else 0
    rss = [(s["mono_ns"], s["rss_mb"]) for s in samples if s["rss_mb"] is not None and s["mono_ns"] >= first]
    steady = [(t, m) for t, m in rss if t - first > 30e9]
    slope = float(np.polyfit([t / 60e9 for t, _ in steady], [m for _, m in steady], 1)[0]) if len(steady) > 10 else None
    cpu = [s["cpu_s"] for s in samples if s["cpu_s"] is not None and s["mono_ns"] >= first]
    span_s = (samples[-1]["mono_ns"] - first) / 1e9 if samples and first else 0.0

    def pct(a: np.ndarray) -> dict[str, float]:
        return {f"p{q}": round(float(np.percentile(a, q)), 2) for q in (50, 95, 99)} if len(a) else {}

    result = {
        "title": f"ROS {args.ros} soak: {len(ds.rig)} cameras x {head['rate_hz']:.0f} Hz, {args.duration:.0f} s, "
                 f"{model_name}",
        "ros": args.ros,
        "duration_s": args.duration,
        "cameras": len(ds.rig),
        "image": "x".join(str(v) for v in ds.rig.cameras[0].resolution) + (" bgr8" if args.bgr else " as stored"),
        "model": model_name,
        "backend": args.backend,
        "threads": args.threads,
        "policy": args.policy,
        "node_params": list(args.param),
        **counts,
        "latency_e2e_ms": pct(e2e),
        "latency_in_node_ms": pct(in_node),
        "select_ms": pct(select),
        "rss_mb": {
            "start": round(rss[0][1], 1),
            "end": round(rss[-1][1], 1),
            "max": round(max(m for _, m in rss), 1),
            "slope_mb_per_min_after_30s": None if slope is None else round(slope, 3),
        }
        if rss
        else {},
        "node_cpu_percent": round(100 * (cpu[-1] - cpu[0]) / span_s, 1) if len(cpu) > 1 and span_s else None,
        "node_exit_code": node_rc,
        "node_stop_s": round(node_stop_s, 2),
        "machine": {
            "cpu": cpu_model(),
            "cores": os.cpu_count(),
            "python": platform.python_version(),
            "load_before": [round(v, 2) for v in load_before],
            "load_after": [round(v, 2) for v in os.getloadavg()],
            "load1_median_during": round(float(np.median([s["load1"] for s in samples])), 2),
        },
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(
        json.dumps(
            {**result, "memory_samples": [{"t_s": round((t - first) / 1e9, 1), "rss_mb": round(m, 1)} for t, m in rss]},
            indent=1,
        )
    )
    print(json.dumps(result, indent=1))
    print(f"soak: {args.json}")
    if args.plot:
        _plot(result, samples, live, args.plot)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
