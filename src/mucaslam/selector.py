"""The runtime selector: score every camera of a frame set in one batch, then let a policy choose.

``Selector.load(path | None, backend=...)`` opens a model (ONNX + JSON sidecar, or a checkpoint /
safetensors + sidecar; ``None`` = the default shipped in ``mucaslam/models/``). ``score`` returns one
:class:`~mucaslam.types.Score` per camera (rig order; a missing, stale or undecodable frame gets NaN);
``choose`` also runs the switching policy (:mod:`mucaslam.policy`) and returns a
:class:`~mucaslam.types.Choice`. Backends live in ``selector_onnx`` / ``selector_torch`` and are
imported only when used; this module stays free of torch.

Every model outputs one ``score`` per image, higher is better: ``P(good)`` for the paper's two-class
head (``head="classify"``), ``log1p(predicted good features)`` for a count head (``head="regress"``).
Preprocessing is :func:`mucaslam.preprocess.preprocess`, the same function training uses.
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from mucaslam._threads import available_cores
from mucaslam.config import opt
from mucaslam.errors import MucaslamError, SelectorError
from mucaslam.frame_features import FeatureConfig, batch_features, features_from_jsonable, is_features_input
from mucaslam.policy import Policy, PolicyConfig, make_policy
from mucaslam.preprocess import PreprocessConfig, input_from_jsonable, preprocess, read_sidecar
from mucaslam.types import Choice, FrameRef, FrameSet, Image, Score

log = logging.getLogger(__name__)

MODELS_DIR = Path(__file__).parent / "models"
DEFAULT_MODEL = MODELS_DIR / "default.onnx"

FloatArray = NDArray[np.float32]
Frames = FrameSet | Mapping[str, Image | FrameRef | None]


class Backend(enum.Enum):
    AUTO = "auto"  # numpy for a features model with its .safetensors, ONNX Runtime for .onnx, else PyTorch
    ONNX = "onnx"
    TORCH = "torch"
    NUMPY = "numpy"  # features-mlp only, from its .safetensors: no ONNX Runtime or torch needed


@dataclass(frozen=True)
class ModelMeta:
    """What the selector needs from a model's JSON sidecar (written by ``mucaslam.model_io.sidecar``)."""

    preset: str
    input: PreprocessConfig | FeatureConfig  # an image network's input, or the measurements of features-mlp
    head: str = "classify"  # "classify": score = P(good); "regress": score = predicted log1p(n_good)
    threshold: float = 350.0  # good-feature count splitting good from bad frames
    score_threshold: float = 0.5  # the score at which a frame counts as good
    sidecar: Mapping[str, Any] = field(default_factory=dict, repr=False)  # the whole JSON, for reports

    @property
    def input_size(self) -> tuple[int, int]:
        """``(W, H)`` the frames are resized to (for features-mlp: its finest measurement level)."""
        if isinstance(self.input, FeatureConfig):
            return (self.input.width, self.input.width * 3 // 4)
        return (self.input.width, self.input.height)

    @property
    def input_note(self) -> str:
        """What the model looks at, for tables: ``128x96 grey`` or ``features of a 320 px grey pyramid``."""
        if isinstance(self.input, FeatureConfig):
            return f"features of a {self.input.width} px grey pyramid"
        return f"{self.input.width}x{self.input.height} {self.input.color.value}"

    def probability(self, score: float) -> float | None:
        """``P(good)`` where the head gives one; a count head has none."""
        return score if self.head == "classify" else None

    def predicts_good(self, score: float) -> bool:
        return score >= self.score_threshold

    @classmethod
    def from_sidecar(cls, data: Mapping[str, Any], origin: str = "sidecar") -> ModelMeta:
        try:
            head = str(data.get("head", "classify"))
            threshold = float(data.get("threshold", 350.0))
            default_cut = 0.5 if head == "classify" else math.log1p(threshold)
            return cls(
                preset=str(data["preset"]),
                input=(features_from_jsonable(data["input"]) if is_features_input(data["input"])
                       else input_from_jsonable(data["input"])),
                head=head,
                threshold=threshold,
                score_threshold=float(data.get("score_threshold", default_cut)),
                sidecar=dict(data),
            )
        except (KeyError, TypeError, ValueError, MucaslamError) as err:
            raise SelectorError(f"{origin}: malformed model sidecar ({err}); re-run `mucaslam export`") from err


def sidecar_path(model_path: Path) -> Path:
    """``model.onnx`` / ``model.safetensors`` / ``model.pt`` -> ``model.json``."""
    return Path(model_path).with_suffix(".json")


def read_meta(model_path: Path) -> ModelMeta:
    """The sidecar of ``model_path``; a checkpoint without one is read through torch (slower)."""
    path = sidecar_path(model_path)
    if not path.exists() and Path(model_path).suffix.lower() in (".pt", ".pth", ".ckpt"):
        from mucaslam.selector_torch import meta_from_checkpoint

        return meta_from_checkpoint(Path(model_path))
    if not path.exists():
        raise SelectorError(
            f"model {model_path} has no sidecar {path}; export it with `mucaslam export CHECKPOINT -o {model_path}`"
        )
    return ModelMeta.from_sidecar(read_sidecar(path), str(path))


class ScoringBackend(Protocol):
    """Runs the network: ``(B, C, H, W)`` images (or ``(B, F)`` measurements) float32 -> ``(B,)`` scores."""

    name: str

    def run(self, batch: FloatArray) -> FloatArray: ...


@dataclass(frozen=True)
class SelectorConfig:
    """How the selector runs its model."""

    backend: Backend = opt(Backend.AUTO, "auto (numpy for features models with .safetensors weights, ONNX Runtime "
                                         "for .onnx, PyTorch for checkpoints), onnx, torch or numpy")
    threads: int | None = opt(None, "intra-op threads (ONNX Runtime runs features-mlp on 1); default all cores")
    device: str = opt("auto", "torch backend device (auto, cpu, cuda); ONNX uses CUDA/TensorRT when present")
    stale_ms: float | None = opt(None, "treat a frame older than its frame set's stamp by more than this as missing")


def _open_backend(path: Path, meta: ModelMeta, config: SelectorConfig) -> ScoringBackend:
    threads = config.threads or available_cores()
    backend = config.backend
    is_onnx = path.suffix.lower() == ".onnx"
    features = isinstance(meta.input, FeatureConfig)
    weights = path if path.suffix.lower() == ".safetensors" else path.with_suffix(".safetensors")
    if backend is Backend.AUTO:
        backend = Backend.NUMPY if features and weights.exists() else Backend.ONNX if is_onnx else Backend.TORCH
    if backend is Backend.NUMPY:
        if not features:
            raise SelectorError(f"the numpy backend runs features-mlp models only; {path} is {meta.preset!r}")
        if not weights.exists():
            raise SelectorError(f"the numpy backend reads {weights}, which does not exist; use --backend onnx")
        from mucaslam.selector_numpy import NumpyMlpBackend

        return NumpyMlpBackend.from_file(weights, meta.sidecar.get("architecture", {}))
    if backend is Backend.ONNX:
        if not is_onnx:
            raise SelectorError(f"the onnx backend needs an .onnx file, got {path}; run `mucaslam export {path}`")
        from mucaslam.selector_onnx import OnnxBackend

        if features:
            # ~30k multiply-adds: a second thread buys nothing (0.01-0.04 ms slower for 6 frames, timed
            # right after ORB) and would spin on a core that the SLAM or the camera drivers need.
            if threads != 1:
                log.debug("%s: features model, ONNX Runtime on 1 thread instead of %d", path, threads)
            threads = 1
        return OnnxBackend(path, threads=threads, device=config.device)
    if is_onnx:
        raise SelectorError(f"the torch backend needs a checkpoint or .safetensors file, got {path}; use onnx")
    from mucaslam.selector_torch import TorchBackend

    return TorchBackend.from_file(path, meta, threads=threads, device=config.device)


class Selector:
    """Scores frame sets with one model and chooses cameras with one policy (one per stream)."""

    def __init__(
        self,
        backend: ScoringBackend,
        meta: ModelMeta,
        policy: Policy | PolicyConfig | None = None,
        config: SelectorConfig | None = None,
        model_path: Path | None = None,
    ) -> None:
        self.backend = backend
        self.meta = meta
        self.policy = policy if isinstance(policy, Policy) else make_policy(policy)
        self.config = config or SelectorConfig()
        self.model_path = model_path

    @classmethod
    def load(
        cls,
        path: str | Path | None = None,
        *,
        backend: Backend | str = Backend.AUTO,
        policy: Policy | PolicyConfig | None = None,
        config: SelectorConfig | None = None,
        threads: int | None = None,
    ) -> Selector:
        """Open a model file (``None``: the shipped default) with its sidecar."""
        model = Path(path) if path is not None else DEFAULT_MODEL
        if model.is_dir():  # a training run folder: its export, else its weights
            names = ("model.onnx", "model.safetensors", "checkpoints/last.pt")
            found = [model / n for n in names if (model / n).exists()]
            if not found:
                raise SelectorError(f"{model} holds no model.onnx, model.safetensors or checkpoints/last.pt")
            want_torch = backend in (Backend.TORCH, "torch")
            model = next((f for f in found if f.suffix != ".onnx"), found[0]) if want_torch else found[0]
        if not model.exists():
            hint = "this build ships no default model; pass --model" if path is None else "check the path"
            raise SelectorError(f"model file {model} does not exist ({hint})")
        try:
            chosen = backend if isinstance(backend, Backend) else Backend(backend)
        except ValueError as err:
            raise SelectorError(f"unknown backend {backend!r}; choose one of {[b.value for b in Backend]}") from err
        base = config or SelectorConfig()
        config = SelectorConfig(
            backend=chosen if chosen is not Backend.AUTO else base.backend,
            threads=threads if threads is not None else base.threads,
            device=base.device,
            stale_ms=base.stale_ms,
        )
        meta = read_meta(model)
        return cls(_open_backend(model, meta, config), meta, policy, config, model)

    @property
    def name(self) -> str:
        return f"{self.meta.preset}/{self.backend.name}"

    def reset(self) -> None:
        self.policy.reset()

    def score_images(self, images: Sequence[Image]) -> FloatArray:
        """``N`` images -> ``(N,)`` scores, in one network batch (empty input -> empty output)."""
        if not images:
            return np.zeros(0, dtype=np.float32)
        cfg = self.meta.input
        batch = batch_features(images, cfg) if isinstance(cfg, FeatureConfig) else preprocess(images, cfg)
        try:
            out = np.asarray(self.backend.run(batch), dtype=np.float32).reshape(-1)
        except MucaslamError:
            raise
        except Exception as err:  # backends raise their own runtime errors; name the model
            raise SelectorError(f"{self.name}: scoring a batch {batch.shape} failed: {err}") from err
        if out.shape[0] != len(images):
            raise SelectorError(f"{self.name}: model returned {out.shape[0]} scores for {len(images)} images")
        return out

    def _images(self, frames: Frames) -> tuple[tuple[str, ...], dict[str, Image]]:
        """Camera order and the decodable, fresh images; gaps, stale and corrupt frames are left out."""
        from mucaslam.errors import ImageDecodeError

        mapping = frames.frames if isinstance(frames, FrameSet) else frames
        stamp = frames.timestamp_ns if isinstance(frames, FrameSet) else None
        stale_ns = None if self.config.stale_ms is None else int(self.config.stale_ms * 1e6)
        images: dict[str, Image] = {}
        for cam, item in mapping.items():
            if item is None:
                continue
            if isinstance(item, FrameRef):
                if stale_ns is not None and stamp is not None and stamp - item.timestamp_ns > stale_ns:
                    log.debug("%s: frame %s is stale at %d", cam, item.origin, stamp)
                    continue
                try:
                    images[cam] = item.load()
                except ImageDecodeError as err:
                    log.warning("%s: treating an undecodable frame as missing: %s", cam, err)
                continue
            images[cam] = np.asarray(item)
        return tuple(mapping), images

    def score(self, frames: Frames) -> tuple[Score, ...]:
        """One Score per camera of ``frames`` in its order; missing ones get ``score=nan``."""
        cams, images = self._images(frames)
        present = list(images)
        values = self.score_images([images[c] for c in present])
        got = dict(zip(present, values.tolist(), strict=True))
        out = []
        for cam in cams:
            if cam in got:
                out.append(Score(cam, float(got[cam]), self.meta.probability(float(got[cam]))))
            else:
                out.append(Score(cam, math.nan, None))
        return tuple(out)

    def choose(self, frames: Frames, *, timestamp_ns: int | None = None, index: int | None = None) -> Choice:
        """Score ``frames`` and advance the policy; returns the scores and the chosen cameras."""
        scores = self.score(frames)
        present = [s.camera for s in scores if math.isfinite(s.score)]
        chosen = self.policy.update({s.camera: s.score for s in scores}, present)
        if isinstance(frames, FrameSet):
            timestamp_ns = frames.timestamp_ns if timestamp_ns is None else timestamp_ns
            index = frames.index if index is None else index
        return Choice(index=index or 0, timestamp_ns=timestamp_ns or 0, chosen=chosen, scores=scores)
