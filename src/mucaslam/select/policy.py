"""Switching policies: which camera(s) to feed the SLAM, given one score per camera per frame set.

A policy is a small stateful object. Each frame set, :meth:`Policy.update` gets the scores of the cameras
(higher is better) and which of them are present, and returns the chosen cameras in order of preference.
A camera that is missing (no frame), stale (the selector judged its frame too old) or has a non-finite
score is never chosen. With no camera present a policy returns ``()``.

* ``argmax`` — the paper's switch-to-best: the best present camera, every frame set.
* ``top-k`` — the ``k`` best present cameras (distinct; fewer when fewer are present).
* ``hysteresis`` — stay on the current camera until another one beats it by ``margin`` for
  ``confirm_frames`` consecutive frame sets and the current camera has been held for ``min_dwell`` frame
  sets; if the current camera goes missing, switch at once to the best present one.

Two rules sit on top of any policy, for consumers that run one SLAM instance per camera (``mucaslam slam``
and the live nodes): :class:`Standby` adds warm-standby cameras (the best-scored cameras not chosen, held
for a while), and :func:`sticky_order` keeps the camera whose SLAM still tracks first in line.

Ties are broken by camera order (the order of the ``scores`` mapping, i.e. rig order), so runs are
reproducible. :func:`apply_policy` runs a policy over a ``(T, C)`` score array; :func:`switch_to_best`,
:func:`oracle` and :func:`switch_stats` judge a whole stream against the true good-feature counts.
"""

from __future__ import annotations

import enum
import math
from abc import ABC, abstractmethod
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.config import opt
from mucaslam.core.errors import SelectorError
from mucaslam.core.metrics import pct_of_oracle


class PolicyKind(enum.Enum):
    ARGMAX = "argmax"
    TOP_K = "top-k"
    HYSTERESIS = "hysteresis"


@dataclass(frozen=True)
class PolicyConfig:
    """Which switching policy to run, and its knobs."""

    policy: PolicyKind = opt(PolicyKind.ARGMAX, "argmax (paper), top-k, or hysteresis (smooth switching)")
    k: int = opt(2, "top-k: number of cameras chosen per frame set")
    margin: float = opt(0.05, "hysteresis: another camera must beat the current one by this much (score units)")
    confirm_frames: int = opt(3, "hysteresis: ... for this many consecutive frame sets before a switch")
    min_dwell: int = opt(5, "hysteresis: frame sets to stay on a camera after switching to it")

    def __post_init__(self) -> None:
        if self.k < 1:
            raise SelectorError(f"top-k needs k >= 1, got k={self.k}")
        if self.confirm_frames < 1:
            raise SelectorError(f"hysteresis needs confirm_frames >= 1, got {self.confirm_frames}")
        if self.min_dwell < 0:
            raise SelectorError(f"hysteresis needs min_dwell >= 0, got {self.min_dwell}")
        if not math.isfinite(self.margin) or self.margin < 0:
            raise SelectorError(f"hysteresis needs a finite margin >= 0, got {self.margin}")

    def describe(self) -> str:
        if self.policy is PolicyKind.TOP_K:
            return f"top-k(k={self.k})"
        if self.policy is PolicyKind.HYSTERESIS:
            return (
                f"hysteresis(margin={self.margin}, confirm_frames={self.confirm_frames}, "
                f"min_dwell={self.min_dwell})"
            )
        return "argmax"


def usable(scores: Mapping[str, float], present: Collection[str] | None = None) -> dict[str, float]:
    """The cameras a policy may choose from: present (all scored ones when ``present`` is None), finite."""
    out: dict[str, float] = {}
    for cam, value in scores.items():
        if present is not None and cam not in present:
            continue
        v = float(value)
        if math.isfinite(v):
            out[cam] = v
    return out


def ranked(scores: Mapping[str, float], present: Collection[str] | None = None) -> tuple[str, ...]:
    """Usable cameras, best first; ties keep mapping order (Python's sort is stable)."""
    cands = usable(scores, present)
    return tuple(sorted(cands, key=lambda c: -cands[c]))


def ranks(scores: Mapping[str, float], present: Collection[str] | None = None) -> dict[str, int]:
    """1-based rank of every camera in ``scores`` among the usable ones (1 = best); 0 for unusable ones."""
    order = ranked(scores, present)
    pos = {cam: i + 1 for i, cam in enumerate(order)}
    return {cam: pos.get(cam, 0) for cam in scores}


class Policy(ABC):
    """A switching policy; one instance per camera rig stream (it holds the stream's state)."""

    config: PolicyConfig

    def reset(self) -> None:
        """Forget the state (start of a new sequence); stateless policies have nothing to forget."""
        return None

    @abstractmethod
    def update(self, scores: Mapping[str, float], present: Collection[str] | None = None) -> tuple[str, ...]:
        """Chosen cameras for one frame set, best first; ``()`` when no camera is usable."""


class ArgmaxPolicy(Policy):
    def __init__(self, config: PolicyConfig | None = None) -> None:
        self.config = config or PolicyConfig(policy=PolicyKind.ARGMAX)

    def update(self, scores: Mapping[str, float], present: Collection[str] | None = None) -> tuple[str, ...]:
        return ranked(scores, present)[:1]


class TopKPolicy(Policy):
    def __init__(self, config: PolicyConfig | None = None) -> None:
        self.config = config or PolicyConfig(policy=PolicyKind.TOP_K)

    def update(self, scores: Mapping[str, float], present: Collection[str] | None = None) -> tuple[str, ...]:
        return ranked(scores, present)[: self.config.k]


class HysteresisPolicy(Policy):
    """Sticky argmax: switching costs SLAM a re-initialisation, so only switch for a sustained gain."""

    def __init__(self, config: PolicyConfig | None = None) -> None:
        self.config = config or PolicyConfig(policy=PolicyKind.HYSTERESIS)
        self.current: str | None = None
        self.dwell = 0  # frame sets held on ``current`` since switching to it (0 on the switch itself)
        self.streaks: dict[str, int] = {}  # consecutive frame sets each camera beat ``current`` by the margin

    def reset(self) -> None:
        self.current = None
        self.dwell = 0
        self.streaks = {}

    def _switch(self, cam: str) -> tuple[str, ...]:
        self.current = cam
        self.dwell = 0
        self.streaks = {}
        return (cam,)

    def update(self, scores: Mapping[str, float], present: Collection[str] | None = None) -> tuple[str, ...]:
        cands = usable(scores, present)
        if not cands:
            # Nothing to feed; keep the current camera so that it resumes when it comes back.
            self.streaks = {}
            return ()
        order = ranked(cands)
        if self.current is None or self.current not in cands:
            return self._switch(order[0])
        self.dwell += 1
        floor = cands[self.current] + self.config.margin
        self.streaks = {c: self.streaks.get(c, 0) + 1 for c in order if c != self.current and cands[c] > floor}
        ready = [c for c in order if self.streaks.get(c, 0) >= self.config.confirm_frames]
        if ready and self.dwell >= self.config.min_dwell:
            return self._switch(ready[0])  # ``order`` is best first, so this is the best confirmed camera
        return (self.current,)


@dataclass(frozen=True)
class StandbyConfig:
    """Warm standby and sticky switching, for one SLAM instance per camera (slam and the live nodes)."""

    standby: int = opt(0, "also feed this many next-best cameras (warm standby SLAM instances)")
    standby_hold: int = opt(20, "keep a standby camera at least this many frame sets")
    sticky: bool = opt(
        False, "stay on the camera whose SLAM tracks (the policy's cameras become its standby); "
        "switch when it stops tracking, to a tracking standby if there is one"
    )

    def __post_init__(self) -> None:
        if self.standby < 0 or self.standby_hold < 1:
            raise SelectorError(f"standby must be >= 0 and standby_hold >= 1, got {self.standby}, {self.standby_hold}")


class Standby:
    """Warm-standby picks, one frame set at a time: the best-scored usable cameras the policy did not choose.

    A standby camera's SLAM instance is fed (it keeps a live map) but its result is used only when the
    chosen camera does not track. Picks are kept for at least ``hold`` frame sets unless they become the
    chosen camera, so the standby instances are not fed in flickering bursts.
    """

    def __init__(self, n: int, hold: int = 20) -> None:
        self.n = n
        self.hold = hold
        self.reset()

    def reset(self) -> None:
        self.current: list[str] = []
        self.since = 0

    def update(
        self, chosen: Sequence[str], scores: Mapping[str, float], present: Collection[str] | None = None
    ) -> tuple[str, ...]:
        if self.n <= 0:
            return ()
        others = [c for c in ranked(scores, present) if c not in chosen]
        kept = [c for c in self.current if c not in chosen]
        if self.since >= self.hold or len(kept) < min(self.n, len(others)):
            self.current, self.since = others[: self.n], 0
        else:
            self.current = kept
        self.since += 1
        return tuple(c for c in self.current if c in others)  # a held camera without a frame now is not fed


def with_standby(
    plan: Sequence[tuple[str, ...]], scores: NDArray[np.float64], cameras: Sequence[str], standby: int, hold: int
) -> list[tuple[str, ...]]:
    """A whole stream's plan (chosen cameras per frame set) with :class:`Standby` picks appended to each entry;
    ``scores`` is ``(T, C)`` in ``cameras`` order, NaN where a camera is missing."""
    picker = Standby(standby, hold)
    out = []
    for t, chosen in enumerate(plan):
        row = {cam: float(scores[t, j]) for j, cam in enumerate(cameras)}
        out.append(tuple(chosen) + picker.update(chosen, row))
    return out


def sticky_order(current: str | None, wanted: Sequence[str], present: Collection[str]) -> tuple[str, ...]:
    """``wanted`` (the policy's cameras, then standby) led by ``current``, the camera whose SLAM tracked last,
    while it has a frame; as many cameras as ``wanted`` (at least one)."""
    if current is None or current not in present:
        return tuple(wanted)
    return (current, *(c for c in wanted if c != current))[: max(1, len(wanted))]


def make_policy(config: PolicyConfig | None = None) -> Policy:
    """A fresh policy object for ``config`` (argmax by default)."""
    config = config or PolicyConfig()
    if config.policy is PolicyKind.ARGMAX:
        return ArgmaxPolicy(config)
    if config.policy is PolicyKind.TOP_K:
        return TopKPolicy(config)
    if config.policy is PolicyKind.HYSTERESIS:
        return HysteresisPolicy(config)
    raise SelectorError(f"unknown policy {config.policy!r}; choose one of {[k.value for k in PolicyKind]}")


def apply_policy(
    policy: Policy,
    scores: NDArray[np.floating] | Sequence[Sequence[float]],
    cameras: Sequence[str],
    present: NDArray[np.bool_] | None = None,
    *,
    reset: bool = True,
) -> NDArray[np.bool_]:
    """Run ``policy`` over a stream of frame sets.

    ``scores`` is ``(T, C)`` (NaN marks a missing camera), ``present`` an optional ``(T, C)`` bool mask;
    returns the ``(T, C)`` bool mask of chosen cameras.
    """
    arr = np.asarray(scores, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != len(cameras):
        raise SelectorError(f"scores must be (T, {len(cameras)}) for cameras {list(cameras)}, got {arr.shape}")
    mask = np.isfinite(arr) if present is None else (np.asarray(present, dtype=bool) & np.isfinite(arr))
    if mask.shape != arr.shape:
        raise SelectorError(f"present mask shape {mask.shape} does not match scores {arr.shape}")
    if reset:
        policy.reset()
    col = {cam: j for j, cam in enumerate(cameras)}
    chosen = np.zeros(arr.shape, dtype=bool)
    for t in range(arr.shape[0]):
        row = {cam: float(arr[t, j]) for j, cam in enumerate(cameras)}
        here = [cam for j, cam in enumerate(cameras) if mask[t, j]]
        for cam in policy.update(row, here):
            chosen[t, col[cam]] = True
    return chosen


def switches(chosen_first: Iterable[str | None]) -> int:
    """Number of camera changes in a stream of first choices (gaps, ``None``, don't count as changes)."""
    count = 0
    last: str | None = None
    for cam in chosen_first:
        if cam is None:
            continue
        if last is not None and cam != last:
            count += 1
        last = cam
    return count


# Grids of a whole stream: ``(T, C)`` scores, one row per frame set, one column per camera in rig order;
# ``present`` is False where a camera has no (labelled) frame. Used by evaluation and the policy table.


def switch_to_best(scores: NDArray[np.float64], present: NDArray[np.bool_]) -> NDArray[np.int64]:
    """``(T,)`` the paper's switch-to-best over a ``(T, C)`` score grid: :class:`ArgmaxPolicy` run by
    :func:`apply_policy` (NaN scores count as absent); -1 where no camera is present."""
    s = np.asarray(scores, dtype=np.float64)
    p = np.asarray(present, dtype=bool)
    if s.shape != p.shape or s.ndim != 2:
        raise SelectorError(f"scores {s.shape} and present {p.shape} must both be (T, C)")
    cameras = [str(j) for j in range(s.shape[1])]
    return from_mask(apply_policy(ArgmaxPolicy(), s, cameras, p), s)


def oracle(n_good: NDArray[np.float64], present: NDArray[np.bool_]) -> NDArray[np.int64]:
    """The camera with the most true good features at each timestamp."""
    return switch_to_best(np.asarray(n_good, dtype=np.float64), present)


def from_mask(chosen_mask: NDArray[np.bool_], scores: NDArray[np.float64]) -> NDArray[np.int64]:
    """``(T, C)`` bool mask of a policy (e.g. :func:`apply_policy`) -> ``(T,)`` columns.

    With several cameras chosen (top-k), the best-scored chosen one is the stream's frame.
    """
    mask = np.asarray(chosen_mask, dtype=bool)
    masked = np.where(mask, np.asarray(scores, dtype=np.float64), -np.inf)
    chosen = np.argmax(masked, axis=1).astype(np.int64) if mask.shape[1] else np.zeros(len(mask), np.int64)
    chosen[~mask.any(axis=1)] = -1
    return chosen


@dataclass(frozen=True)
class SwitchStats:
    """Average true good features per frame set of a stream; ``pct_of_oracle`` = chosen / oracle."""

    chosen: float
    mean_camera: float
    oracle: float
    per_camera: dict[str, float]
    pct_of_oracle: float
    oracle_agreement: float  # fraction of timestamps where the chosen camera is the oracle's
    switches: int
    switches_per_minute: float
    n_timestamps: int


def switch_stats(
    chosen: NDArray[np.int64], n_good: NDArray[np.float64], present: NDArray[np.bool_],
    timestamps_ns: NDArray[np.int64], cameras: Sequence[str],
) -> SwitchStats:
    """Score a choice sequence against the true counts; rows with nothing present are left out."""
    n = np.asarray(n_good, dtype=np.float64)
    p = np.asarray(present, dtype=bool)
    c = np.asarray(chosen, dtype=np.int64)
    if n.shape != p.shape or c.shape != (len(n),) or len(cameras) != n.shape[1]:
        raise SelectorError(
            f"shapes disagree: n_good {n.shape}, present {p.shape}, chosen {c.shape}, {len(cameras)} cameras"
        )
    if ((c >= 0) & ~p[np.arange(len(c)), np.clip(c, 0, None)]).any():
        raise SelectorError("a policy chose a camera that has no frame at that timestamp")
    rows = p.any(axis=1)
    if not rows.any():
        raise SelectorError("no timestamp has any labelled camera; nothing to evaluate")
    n, p, c, ts = n[rows], p[rows], c[rows], np.asarray(timestamps_ns)[rows]
    got = np.where(c >= 0, n[np.arange(len(c)), np.clip(c, 0, None)], 0.0)
    best = np.where(p, n, -np.inf).max(axis=1)
    mean_cam = np.where(p, n, 0).sum(axis=1) / p.sum(axis=1)
    switched = switches(cameras[k] if k >= 0 else None for k in c)
    minutes = (int(ts[-1]) - int(ts[0])) / 60e9 if len(ts) > 1 else 0.0
    oracle_mean = float(best.mean())
    return SwitchStats(
        chosen=float(got.mean()),
        mean_camera=float(mean_cam.mean()),
        oracle=oracle_mean,
        per_camera={
            cam: float(n[p[:, k], k].mean()) if p[:, k].any() else float("nan") for k, cam in enumerate(cameras)
        },
        pct_of_oracle=pct_of_oracle(got, best),
        oracle_agreement=float(np.mean(got >= best)),
        switches=switched,
        switches_per_minute=switched / minutes if minutes > 0 else float("nan"),
        n_timestamps=len(c),
    )
