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

Ties are broken by camera order (the order of the ``scores`` mapping, i.e. rig order), so runs are
reproducible. :func:`apply_policy` runs a policy over a ``(T, C)`` score array.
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
