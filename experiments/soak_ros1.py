"""Soak test of the live ROS 1 node: 6 cameras at 20 Hz for minutes; latency, drops and memory over time.

    .venv/bin/python experiments/soak_ros1.py --duration 180 [--data data/test] [--model M.onnx]
        [--json runs/soak_ros1.json] [--plot docs/img/soak_ros1.png]

A private master on a free loopback port; the node (``mucaslam ros1``, default parameters: queue of 2 sets,
drop-oldest) in one process; the player (``mucaslam.ros.player``: the dataset's frames looped, stamps
shifted every loop, real time) in another, which also records every selection message. The benchmark
samples the node's RSS and CPU time every second from ``/proc``. Reported:

* latency: end-to-end (last frame of a set published -> selection received, one monotonic clock) and in
  the node (newest frame of the set arrived -> choice made), p50/p95/p99;
* dropped sets: published sets without an answer (sync misses, queue drops, anything);
* memory: node RSS at start, end, max, and its slope after the first 30 s (MB/min);
* the machine: CPU, cores, load average before/after (the machine may be shared; say so).

Without ``--model`` the shipped default model is used when present, else a seeded random ``tiny-cnn``
(the cost of the tiny preset, not its quality, matters here).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]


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
        help="extra node parameter, e.g. --param buff_size_mb:=4 (repeatable)",
    )
    p.add_argument("--json", type=Path, default=REPO / "runs" / "soak_ros1.json")
    p.add_argument("--plot", type=Path, default=None, help="PNG of latency and memory over time")
    args = p.parse_args(argv)

    from mucaslam.core.threads import cpu_model
    from mucaslam.ros.master import private_master, start_process, stop_process

    work = Path(tempfile.mkdtemp(prefix="soak_ros1_"))
    data = _dataset(args, work)
    model, model_name = _model(args, work)
    from mucaslam.sources.folder import open_folder

    ds = open_folder(data)
    topics = "[" + ",".join(f"/{c}/image_raw" for c in ds.rig.names) + "]"
    load_before = os.getloadavg()
    samples: list[dict[str, Any]] = []
    with private_master(work / "ros_home") as env:
        node = start_process(
            [
                sys.executable,
                "-m",
                "mucaslam.cli.main",
                "ros1",
                f"_image_topics:={topics}",
                f"_model:={model}",
                f"_backend:={args.backend}",
                f"_threads:={args.threads}",
                f"_policy:={args.policy}",
                f"_stats_path:={work / 'node_stats.json'}",
                *(f"_{x}" for x in args.param),
            ],
            env,
            work / "node.log",
        )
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
        cmd = [
            sys.executable,
            "-m",
            "mucaslam.ros.player",
            str(data),
            "--duration",
            str(args.duration),
            "--record",
            str(rec),
            "--wait",
            "120",
            "--linger",
            "2",
        ]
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
            node_rc = stop_process(node)
    if player_rc != 0:
        print((work / "player.log").read_text()[-3000:], (work / "node.log").read_text()[-3000:], file=sys.stderr)
        return 1
    lines = [json.loads(x) for x in rec.read_text().splitlines()]
    head, live = lines[0], lines[1:]
    node_stats = json.loads((work / "node_stats.json").read_text())
    answered = {x["stamp_ns"] for x in live}
    published = head["set_stamps_ns"]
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
        "title": f"ROS 1 soak: {len(ds.rig)} cameras x {head['rate_hz']:.0f} Hz, {args.duration:.0f} s, {model_name}",
        "duration_s": args.duration,
        "cameras": len(ds.rig),
        "image": "x".join(str(v) for v in ds.rig.cameras[0].resolution) + (" bgr8" if args.bgr else " as stored"),
        "model": model_name,
        "backend": args.backend,
        "threads": args.threads,
        "policy": args.policy,
        "node_params": list(args.param),
        "published_sets": len(published),
        "answered_sets": len(answered & set(published)),
        "dropped_sets": len(set(published) - answered),
        "node_dropped_sets": node_stats["dropped_sets"],
        "node_sync_misses": sum(c["sync_misses"] for c in node_stats["cameras"].values()),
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
