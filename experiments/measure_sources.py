"""Measure the bag reader on a paper-sized recording: index pass, full-deserialise baseline, streaming.

    .venv/bin/python experiments/measure_sources.py /tmp/measure [--seconds 10] [--storage ros1|mcap|sqlite3]

Writes a 6-camera 640x480 @ 20 Hz bag (mono8, one camera JPEG), then runs each step in a fresh
subprocess so peak memory (VmHWM) belongs to that step alone. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _step(name: str, bag: str) -> dict[str, float]:
    from mucaslam.core.sequence import all_frames
    from mucaslam.sources.bag import BagSequence
    from mucaslam.sources.bagreader import reading
    from mucaslam.sources.bagsplit import JoinedBagSequence, open_bag

    t = time.perf_counter()
    out: dict[str, float] = {}
    if name == "index":
        ds = open_bag(Path(bag))
        out["frames"] = sum(s.frame_count(c) for s in ds.sequences.values() for c in ds.rig.names)
    elif name == "deserialise_all":  # the baseline: what a naive reader does to learn the stamps
        n = 0
        with reading(Path(bag)) as reader:
            for conn, _, raw in reader.messages():
                if conn.msgtype.startswith("sensor_msgs/msg/") and "Image" in conn.msgtype:
                    reader.deserialize(raw, conn.msgtype)
                    n += 1
        out["frames"] = n
    elif name == "stream_framesets":
        ds = open_bag(Path(bag))
        t = time.perf_counter()  # streaming only
        seq = next(iter(ds.sequences.values()))
        sets = 0
        for fs in seq.framesets():
            fs.images()
            sets += 1
        out["sets"] = sets
    elif name == "stream_raw":  # one pass, FrameRefs only (what convert's skip path costs)
        ds = open_bag(Path(bag))
        t = time.perf_counter()
        out["frames"] = sum(1 for _ in all_frames(next(iter(ds.sequences.values()))))
    elif name == "random_access":  # what labelling/training do: frame(cam, i) in any order
        import random

        ds = open_bag(Path(bag))
        seq = next(iter(ds.sequences.values()))
        if not isinstance(seq, BagSequence | JoinedBagSequence):
            raise SystemExit(f"{bag}: opened as {type(seq).__name__}, which has no random access")
        n_frames = seq.frame_count("cam3")
        picks = random.Random(0).sample(range(n_frames), min(100, n_frames))
        t = time.perf_counter()
        for i in picks:
            seq.frame("cam3", i).load()
        out["frames"] = len(picks)
        out["ms_per_frame"] = (time.perf_counter() - t) * 1000 / len(picks)
    out["seconds"] = time.perf_counter() - t
    out["peak_rss_mb"] = _peak_rss_mb()
    return out


def _peak_rss_mb() -> float:
    # VmHWM belongs to this exec'd image; ru_maxrss would inherit the parent's peak across fork+exec
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("out", type=Path)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--storage", default="ros1", choices=["ros1", "mcap", "sqlite3"])
    parser.add_argument("--step", help=argparse.SUPPRESS)
    parser.add_argument("--bag", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.step:
        print(json.dumps(_step(args.step, args.bag)))
        return 0
    sys.path.insert(0, str(HERE.parent / "tests"))
    from rosbag_writer import CamSpec, write_bag

    args.out.mkdir(parents=True, exist_ok=True)
    bag = args.out / (f"paper_{args.storage}.bag" if args.storage == "ros1" else f"paper_{args.storage}")
    n = round(args.seconds * 20)
    if not bag.exists():
        cams = [CamSpec(f"cam{i}", "mono8", skew_ns=i * 700_000) for i in range(5)] + [CamSpec("cam5", "jpeg")]
        write_bag(bag, args.storage, cams, n_frames=n, width=640, height=480)
    size = sum(f.stat().st_size for f in ([bag] if bag.is_file() else bag.iterdir()))
    result: dict[str, object] = {"bag": str(bag), "storage": args.storage, "bag_mb": round(size / 2**20, 1),
                                 "frames_per_camera": n}
    for step in ("index", "deserialise_all", "stream_raw", "stream_framesets", "random_access"):
        proc = subprocess.run([sys.executable, __file__, str(args.out), "--step", step, "--bag", str(bag)],
                              capture_output=True, text=True, check=True)
        result[step] = json.loads(proc.stdout.strip().splitlines()[-1])
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
