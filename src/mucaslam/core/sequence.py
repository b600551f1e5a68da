"""Sequences and datasets, and the approximate time synchronisation of several camera streams into frame sets.

Same idea as ROS ``message_filters.ApproximateTime``: frames whose stamps lie within a tolerance form
one set, each frame is used at most once, and a camera with no frame close enough leaves an explicit
gap (never a silent shift to a neighbouring frame). Three ways to lay the time line:

* ``auto`` (default): greedy clustering of all stamps in time order; a set closes when a stamp is
  further than the tolerance from the set's first stamp or its camera is already in the set.
* ``reference``: one camera's stamps are the time line.
* ``rate``: a regular grid at ``rate_hz`` over the overlap of all cameras.

Only timestamps are used to plan; images are loaded as the sets are streamed.
"""

from __future__ import annotations

import enum
import heapq
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.config import opt, to_jsonable
from mucaslam.core.errors import SourceError, SyncError
from mucaslam.core.odometry import Odometry, read_odometry_file
from mucaslam.core.stamps import digest_files, digest_json, regular_file
from mucaslam.core.types import FrameRef, FrameSet, Rig

IntArray = NDArray[np.int64]


class Sequence(ABC):
    """One recording: per-camera frame streams plus their synchronised frame sets.

    Sources implement :meth:`timestamps` (cheap, no image decoding) and :meth:`frames`; synchronisation
    is shared (this module). Nothing is loaded until a frame's ``load()`` is called.
    """

    name: str
    rig: Rig
    odometry_file: Path | None = None  # a TUM odometry file given for this sequence; it replaces the source's own

    @abstractmethod
    def timestamps(self, camera: str) -> NDArray[np.int64]:
        """``(N,)`` strictly increasing timestamps of one camera's frames."""

    @abstractmethod
    def frames(self, camera: str) -> Iterator[FrameRef]:
        """One camera's frames in time order."""

    def frame_count(self, camera: str) -> int:
        return len(self.timestamps(camera))

    def rate_hz(self, camera: str) -> float:
        """Median frame rate of one camera (0.0 with fewer than two frames)."""
        ts = self.timestamps(camera)
        if len(ts) < 2:
            return 0.0
        return float(1e9 / np.median(np.diff(ts)))

    def framesets(self, config: SyncConfig | None = None) -> Iterator[FrameSet]:
        """Synchronised frame sets, streamed (see the functions below)."""
        return iter_framesets(self, config)

    def sync(self, config: SyncConfig | None = None) -> SyncResult:
        """The synchronisation plan (timestamps and per-camera frame indices) and its report."""
        return sync_sequence(self, config)

    def use_odometry_file(self, path: Path) -> None:
        """Read odometry from the TUM file ``path`` instead of the source's own (``--odometry FILE``)."""
        path = Path(path)
        if not path.is_file():
            raise SourceError(f"odometry file {path} does not exist; give a TUM file 't x y z qx qy qz qw'")
        self.odometry_file = path
        self.__dict__.pop("_odometry", None)

    def own_odometry(self) -> Odometry | None:
        """The odometry the source itself holds (a file in the layout, a bag topic), or None; readers override."""
        return None

    def odometry(self) -> Odometry | None:
        """Wheel odometry ``T_odom_body`` of this recording, read on first use (then kept), or None without any."""
        if "_odometry" not in self.__dict__:
            own = read_odometry_file(self.odometry_file) if self.odometry_file is not None else self.own_odometry()
            self.__dict__["_odometry"] = own
        odometry: Odometry | None = self.__dict__["_odometry"]
        return odometry

    def source_files(self) -> tuple[Path, ...]:
        """The files this sequence's frames are read from, for content fingerprints (readers of containers
        such as bags and videos override it). A frame that is not a regular file is left out here and
        refused when it is loaded."""
        files = {Path(f.origin) for cam in self.rig.names for f in self.frames(cam)}
        return tuple(sorted(f for f in files if regular_file(f)))

    def input_folders(self) -> tuple[Path, ...]:
        """Folders whose content this sequence reads as input (a folder sequence's camera folders): no output
        may be written into them. Containers (bags, videos) have none."""
        return ()

    def side_files(self) -> tuple[Path, ...]:
        """Files beside the frames that stages read (a folder sequence's ground truth and odometry)."""
        return ()

    def __iter__(self) -> Iterator[FrameSet]:
        return self.framesets()

    def __len__(self) -> int:
        """Number of synchronised frame sets (default sync options)."""
        return len(self.sync().timestamps)


@dataclass(frozen=True)
class Dataset:
    """A rig plus named sequences (e.g. the paper's three recordings)."""

    rig: Rig
    sequences: Mapping[str, Sequence]
    root: Path | None = None

    def digest(self, sequences: Iterable[str] | None = None) -> str:
        """Content digest of the rig and every source file of ``sequences`` (default all): what a stage
        that reads this dataset was computed from. Reads every file; timestamps are not trusted."""
        names = sorted(self.sequences) if sequences is None else sorted(sequences)
        files = [f for name in names for f in self.sequence(name).source_files()]
        rig = digest_json(to_jsonable(self.rig))
        return digest_json({"rig": rig, "sequences": names, "files": digest_files(files, self.root)})

    def inputs(self, sequences: Iterable[str] | None = None) -> tuple[list[Path], list[Path]]:
        """What a stage reading ``sequences`` (default all) reads: the files (frames, containers, the root's
        rig file, given odometry files) and the folders read as input; for
        :func:`mucaslam.core.outputs.refuse_aliases`."""
        names = sorted(self.sequences) if sequences is None else sorted(sequences)
        files: list[Path] = []
        folders: list[Path] = []
        for name in names:
            seq = self.sequence(name)
            files += seq.source_files()
            folders += seq.input_folders()
            files += seq.side_files()
            if seq.odometry_file is not None:
                files.append(Path(seq.odometry_file))
        if self.root is not None and (Path(self.root) / "rig.yaml").is_file():
            files.append(Path(self.root) / "rig.yaml")
        return files, folders

    def sequence(self, name: str) -> Sequence:
        if name not in self.sequences:
            raise SourceError(f"no sequence {name!r} in {self.root}; sequences are {sorted(self.sequences)}")
        return self.sequences[name]


class SyncMode(enum.Enum):
    AUTO = "auto"
    REFERENCE = "reference"
    RATE = "rate"


@dataclass(frozen=True)
class SyncConfig:
    """How camera streams are grouped into frame sets."""

    mode: SyncMode = opt(SyncMode.AUTO, "time line: auto (cluster stamps), reference (one camera), rate (grid)")
    tolerance_ms: float | None = opt(None, "max distance of a frame from its set; default half the median period")
    reference: str | None = opt(None, "reference camera for mode=reference")
    rate_hz: float | None = opt(None, "grid rate for mode=rate; default the median camera rate")
    min_cameras: int = opt(1, "drop (and count) sets with fewer cameras present than this")


@dataclass(frozen=True)
class SyncReport:
    """What synchronisation did: every dropped frame and gap is counted."""

    n_sets: int
    complete_sets: int
    gaps: Mapping[str, int]  # sets without a frame of this camera
    unmatched: Mapping[str, int]  # frames of this camera that are in no set
    dropped_sets: int  # sets below min_cameras
    max_skew_ns: int
    median_skew_ns: int
    tolerance_ns: int

    def lines(self) -> list[str]:
        out = [
            f"{self.n_sets} frame sets ({self.complete_sets} complete), tolerance {self.tolerance_ns / 1e6:.1f} ms",
            f"skew within a set: median {self.median_skew_ns / 1e6:.2f} ms, max {self.max_skew_ns / 1e6:.2f} ms",
        ]
        for cam in self.gaps:
            out.append(f"  {cam}: {self.gaps[cam]} gaps, {self.unmatched[cam]} frames in no set")
        if self.dropped_sets:
            out.append(f"  {self.dropped_sets} sets dropped (fewer cameras than min_cameras)")
        return out


@dataclass(frozen=True)
class SyncResult:
    """``timestamps (S,)`` of the sets and ``indices (S, C)``: per camera the frame index, or -1 for a gap."""

    cameras: tuple[str, ...]
    timestamps: IntArray
    indices: IntArray
    report: SyncReport


def check_increasing(camera: str, stamps: IntArray, origin: str = "") -> None:
    """Raise :class:`SyncError` naming the first backwards or duplicate stamp of a camera."""
    if len(stamps) < 2:
        return
    bad = np.nonzero(np.diff(stamps) <= 0)[0]
    if len(bad):
        i = int(bad[0])
        kind = "duplicate" if stamps[i + 1] == stamps[i] else "backwards"
        where = f" in {origin}" if origin else ""
        raise SyncError(
            f"camera {camera}{where}: {kind} timestamp {int(stamps[i + 1])} ns at frame {i + 1} "
            f"(previous {int(stamps[i])} ns); fix the stamps or drop the frame before synchronising"
        )


def _match_nearest(ref: IntArray, stamps: IntArray, tol: int) -> IntArray:
    """For each ref stamp the nearest stamp index within tol, one-to-one (the closer claim wins)."""
    out = np.full(len(ref), -1, dtype=np.int64)
    if len(stamps) == 0 or len(ref) == 0:
        return out
    pos = np.searchsorted(stamps, ref)
    left = np.clip(pos - 1, 0, len(stamps) - 1)
    right = np.clip(pos, 0, len(stamps) - 1)
    pick = np.where(np.abs(stamps[left] - ref) <= np.abs(stamps[right] - ref), left, right)
    dist = np.abs(stamps[pick] - ref)
    ok = dist <= tol
    best: dict[int, int] = {}
    for r in np.nonzero(ok)[0]:
        j = int(pick[r])
        if j not in best or dist[r] < dist[best[j]]:
            best[j] = int(r)
    for j, winner in best.items():
        out[winner] = j
    return out


def _cluster(stamps: Mapping[str, IntArray], tol: int) -> tuple[IntArray, IntArray]:
    cams = list(stamps)
    events = sorted(
        (int(t), c, i) for c, cam in enumerate(cams) for i, t in enumerate(stamps[cam])
    )
    sets: list[dict[int, tuple[int, int]]] = []
    current: dict[int, tuple[int, int]] = {}
    anchor = 0
    for t, c, i in events:
        if current and (c in current or t - anchor > tol):
            sets.append(current)
            current = {}
        if not current:
            anchor = t
        current[c] = (t, i)
    if current:
        sets.append(current)
    idx = np.full((len(sets), len(cams)), -1, dtype=np.int64)
    ts = np.zeros(len(sets), dtype=np.int64)
    for s, group in enumerate(sets):
        for c, (_, i) in group.items():
            idx[s, c] = i
        ts[s] = median_ns([t for t, _ in group.values()])
    return ts, idx


def median_ns(stamps: Iterable[int]) -> int:
    """Median of integer ns stamps in integer arithmetic (``np.median`` goes through float64, which at epoch
    times such as 1.7e9 s rounds to a multiple of 256 ns); for an even count, the floor of the middle two's mean."""
    ordered = sorted(int(t) for t in stamps)
    if not ordered:
        raise SyncError("no stamps to take the median of")
    mid = len(ordered) // 2
    if len(ordered) % 2:
        return ordered[mid]
    low, high = ordered[mid - 1], ordered[mid]
    return low + (high - low) // 2


def synchronise(stamps: Mapping[str, IntArray], config: SyncConfig | None = None) -> SyncResult:
    """Plan frame sets from per-camera ``(N_c,)`` timestamps (ns, strictly increasing)."""
    config = config or SyncConfig()
    cams = tuple(stamps)
    if not cams:
        raise SyncError("no cameras to synchronise")
    arrays = {c: np.asarray(stamps[c], dtype=np.int64) for c in cams}
    for c in cams:
        check_increasing(c, arrays[c])
    periods = [float(np.median(np.diff(a))) for a in arrays.values() if len(a) > 1]
    period = float(np.median(periods)) if periods else 5e7
    if config.tolerance_ms is not None:
        if config.tolerance_ms <= 0:
            raise SyncError(f"tolerance_ms must be positive, got {config.tolerance_ms}")
        tol = round(config.tolerance_ms * 1e6)
    else:
        tol = round(period / 2) - 1
    if config.mode is SyncMode.AUTO:
        ts, idx = _cluster(arrays, tol)
    else:
        if config.mode is SyncMode.REFERENCE:
            ref_cam = config.reference or cams[0]
            if ref_cam not in arrays:
                raise SyncError(f"reference camera {ref_cam!r} not among {list(cams)}")
            ts = arrays[ref_cam]
        else:
            rate = config.rate_hz if config.rate_hz is not None else 1e9 / period
            if rate <= 0:
                raise SyncError(f"rate_hz must be positive, got {rate}")
            nonempty = [a for a in arrays.values() if len(a)]
            if not nonempty:
                raise SyncError("no frames in any camera")
            start, stop = min(int(a[0]) for a in nonempty), max(int(a[-1]) for a in nonempty)
            ts = np.arange(start, stop + 1, round(1e9 / rate), dtype=np.int64)
        idx = np.stack([_match_nearest(ts, arrays[c], tol) for c in cams], axis=1)
        if config.mode is SyncMode.RATE:
            keep = (idx >= 0).any(axis=1)
            ts, idx = ts[keep], idx[keep]
    present = (idx >= 0).sum(axis=1)
    keep = present >= max(1, config.min_cameras)
    dropped = int((~keep).sum())
    ts, idx = ts[keep], idx[keep]
    skews = []
    for row in idx:
        t = [int(arrays[c][i]) for c, i in zip(cams, row, strict=True) if i >= 0]
        skews.append(max(t) - min(t) if t else 0)
    used = {c: set(int(i) for i in idx[:, k] if i >= 0) for k, c in enumerate(cams)}
    report = SyncReport(
        n_sets=len(ts),
        complete_sets=int((idx >= 0).all(axis=1).sum()) if len(ts) else 0,
        gaps={c: int((idx[:, k] < 0).sum()) for k, c in enumerate(cams)},
        unmatched={c: len(arrays[c]) - len(used[c]) for c in cams},
        dropped_sets=dropped,
        max_skew_ns=int(max(skews)) if skews else 0,
        median_skew_ns=median_ns(skews) if skews else 0,
        tolerance_ns=int(tol),
    )
    return SyncResult(cameras=cams, timestamps=ts, indices=idx, report=report)


def sync_sequence(sequence: Sequence, config: SyncConfig | None = None) -> SyncResult:
    return synchronise({c: sequence.timestamps(c) for c in sequence.rig.names}, config)


def all_frames(sequence: Sequence) -> Iterator[FrameRef]:
    """Every frame of every camera, in one pass over the source when it offers ``iter_all_frames``
    (bags, videos); else the cameras' streams merged by time. Each camera's frames come in index order."""
    merged = getattr(sequence, "iter_all_frames", None)
    if callable(merged):
        frames: Iterator[FrameRef] = merged()
        return frames
    return heapq.merge(*(sequence.frames(c) for c in sequence.rig.names), key=lambda f: f.timestamp_ns)


def iter_framesets(
    sequence: Sequence, config: SyncConfig | None = None, plan: SyncResult | None = None
) -> Iterator[FrameSet]:
    """Stream the sequence's frame sets; only frames of not-yet-complete sets are held in memory."""
    plan = plan or sync_sequence(sequence, config)
    cams = plan.cameras
    wanted: list[dict[int, int]] = [
        {int(i): s for s, i in enumerate(plan.indices[:, k]) if i >= 0} for k in range(len(cams))
    ]
    pending: dict[int, dict[str, FrameRef]] = {}
    need = (plan.indices >= 0).sum(axis=1)
    cam_pos = {c: k for k, c in enumerate(cams)}
    next_set = 0
    for frame in all_frames(sequence):
        k = cam_pos.get(frame.camera)
        if k is None:
            continue
        s = wanted[k].get(frame.index)
        if s is None:
            continue
        pending.setdefault(s, {})[frame.camera] = frame
        while next_set < len(plan.timestamps) and len(pending.get(next_set, {})) == need[next_set]:
            got = pending.pop(next_set, {})
            yield FrameSet(
                index=next_set,
                timestamp_ns=int(plan.timestamps[next_set]),
                frames={c: got.get(c) for c in cams},
            )
            next_set += 1
    if next_set < len(plan.timestamps):
        raise SyncError(
            f"sequence {sequence.name}: stream ended before frame set {next_set} of {len(plan.timestamps)} "
            "was complete (frames listed in the index are missing from the data)"
        )
