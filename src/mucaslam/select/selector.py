"""The runtime selector: score every camera of a frame set in one batch, then let a policy choose.

``Selector.load(path | None, backend=...)`` opens a model (ONNX + JSON sidecar, or a checkpoint /
safetensors + sidecar; ``None`` = the default shipped in ``mucaslam/models/``). ``score`` returns one
:class:`~mucaslam.core.types.Score` per camera (rig order; a missing, stale or undecodable frame gets NaN);
``choose`` also runs the switching policy (:mod:`mucaslam.select.policy`) and returns a
:class:`~mucaslam.core.types.Choice`. Backends live in ``selector_onnx`` / ``selector_torch`` and are
imported only when used; this module stays free of torch.

Every model outputs one ``score`` per image, higher is better: ``P(good)`` for the paper's two-class
head (``head="classify"``), ``log1p(predicted good features)`` for a count head (``head="regress"``).
Preprocessing is :func:`mucaslam.nets.preprocess.preprocess`, the same function training uses.
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.config import opt
from mucaslam.core.errors import MucaslamError, SelectorError
from mucaslam.core.threads import available_cores
from mucaslam.core.types import Choice, FrameRef, FrameSet, Image, Score
from mucaslam.nets.measurements import (
    FeatureConfig,
    batch_features,
    feature_names,
    frame_features,
    single_frame_names,
)
from mucaslam.nets.preprocess import normalise, preprocess, resize_frame
from mucaslam.nets.sidecar import ModelMeta, read_sidecar, sidecar_path
from mucaslam.nets.temporal import thumbnail_from_level
from mucaslam.select.history import Histories
from mucaslam.select.policy import Policy, PolicyConfig, make_policy

log = logging.getLogger(__name__)

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
DEFAULT_MODEL = MODELS_DIR / "default.onnx"
DEFAULT_NAME = "default"  # what --model takes for the shipped model, where the option has a value


def is_default_model(model: str | Path | None) -> bool:
    """Whether a ``--model`` value names the shipped model: none given, or ``default`` (and no such file)."""
    return model is None or (str(model) == DEFAULT_NAME and not Path(model).exists())


def resolve_model(model: str | Path | None) -> Path:
    """The model path a ``--model`` value names; the one place the shipped default is resolved."""
    return DEFAULT_MODEL if is_default_model(model) else Path(str(model))

FloatArray = NDArray[np.float32]
Frames = FrameSet | Mapping[str, Image | FrameRef | None]


class Backend(enum.Enum):
    AUTO = "auto"  # numpy for a features model with its .safetensors, ONNX Runtime for .onnx, else PyTorch
    ONNX = "onnx"
    TORCH = "torch"
    NUMPY = "numpy"  # features-mlp only, from its .safetensors: no ONNX Runtime or torch needed


def read_meta(model_path: Path) -> ModelMeta:
    """The sidecar of ``model_path``; a checkpoint without one is read through torch (slower)."""
    path = sidecar_path(model_path)
    if not path.exists() and Path(model_path).suffix.lower() in (".pt", ".pth", ".ckpt"):
        from mucaslam.nets.checkpoint import meta_from_checkpoint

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


class NonFinite(enum.Enum):
    """What a NaN or infinite model score means."""

    ERROR = "error"  # offline: a broken model is an error, never a camera that looks dark
    ABSENT = "absent"  # live: that camera is absent for this frame set (the node counts it as model_nan)


@dataclass(frozen=True)
class SelectorConfig:
    """How the selector runs its model."""

    backend: Backend = opt(Backend.AUTO, "auto (numpy for features models with .safetensors weights, ONNX Runtime "
                                         "for .onnx, PyTorch for checkpoints), onnx, torch or numpy")
    threads: int | None = opt(None, "intra-op threads (ONNX Runtime runs features-mlp on 1); default all cores")
    device: str = opt("auto", "torch backend device (auto, cpu, cuda); ONNX uses CUDA/TensorRT when present")
    stale_ms: float | None = opt(None, "treat a frame older than its frame set's stamp by more than this as missing")
    non_finite: NonFinite = opt(NonFinite.ERROR, "a NaN or infinite score: error (offline) or absent (live node)",
                                cli=False)


def _open_backend(path: Path, meta: ModelMeta, config: SelectorConfig) -> tuple[ScoringBackend, Path]:
    """The backend for ``path`` and the file it actually runs (the ``.safetensors`` beside an ``.onnx`` for the
    numpy backend): that file is what an up-to-date check and a report must fingerprint."""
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
        from mucaslam.select.backend_numpy import NumpyMlpBackend

        architecture = meta.sidecar.get("architecture", {})
        n_features = len(feature_names(meta.input)) if isinstance(meta.input, FeatureConfig) else None
        return NumpyMlpBackend.from_file(weights, architecture if isinstance(architecture, Mapping) else {},
                                         n_features), weights
    if backend is Backend.ONNX:
        if not is_onnx:
            raise SelectorError(f"the onnx backend needs an .onnx file, got {path}; run `mucaslam export {path}`")
        from mucaslam.select.backend_onnx import OnnxBackend

        if features:
            # ~30k multiply-adds: a second thread buys nothing (0.01-0.04 ms slower for 6 frames, timed
            # right after ORB) and would spin on a core that the SLAM or the camera drivers need.
            if threads != 1:
                log.debug("%s: features model, ONNX Runtime on 1 thread instead of %d", path, threads)
            threads = 1
        shape = ((len(feature_names(meta.input)),) if isinstance(meta.input, FeatureConfig)
                 else (meta.input.color.channels, meta.input.height, meta.input.width))
        return OnnxBackend(path, threads=threads, device=config.device, input_shape=shape), path
    if is_onnx:
        raise SelectorError(f"the torch backend needs a checkpoint or .safetensors file, got {path}; use onnx")
    from mucaslam.select.backend_torch import TorchBackend

    return TorchBackend.from_file(path, meta, threads=threads, device=config.device), path


class Selector:
    """Scores frame sets with one model and chooses cameras with one policy (one per stream)."""

    def __init__(
        self,
        backend: ScoringBackend,
        meta: ModelMeta,
        policy: Policy | PolicyConfig | None = None,
        config: SelectorConfig | None = None,
        model_path: Path | None = None,
        weights_path: Path | None = None,
    ) -> None:
        self.backend = backend
        self.meta = meta
        self.policy = policy if isinstance(policy, Policy) else make_policy(policy)
        self.config = config or SelectorConfig()
        self.model_path = model_path
        self.weights_path = weights_path or model_path  # the file the backend runs
        self.skipped: dict[str, int] = {"stale": 0, "undecodable": 0}  # frames left out, counted
        cfg = meta.input
        temporal = cfg.temporal if isinstance(cfg, FeatureConfig) else None
        section = meta.sidecar.get("input", {}).get("temporal", {}) if temporal is not None else {}
        # One history per camera for a temporal model (None otherwise): score() fills the temporal columns.
        self.history = None if temporal is None else Histories(
            temporal, section.get("frame_period_s") if isinstance(section, Mapping) else None,
            str(model_path or meta.preset))

    def model_files(self) -> dict[str, Path]:
        """The files this selector's scores depend on: the weights the backend runs and the sidecar."""
        files: dict[str, Path] = {}
        if self.weights_path is not None:
            files["model"] = self.weights_path
        if self.model_path is not None and sidecar_path(self.model_path).is_file():
            files["sidecar"] = sidecar_path(self.model_path)
        return files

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
        model = resolve_model(path)
        if model.is_dir():  # a training run folder: its export, else its weights
            names = ("model.onnx", "model.safetensors", "checkpoints/last.pt")
            found = [model / n for n in names if (model / n).exists()]
            if not found:
                raise SelectorError(f"{model} holds no model.onnx, model.safetensors or checkpoints/last.pt")
            want_torch = backend in (Backend.TORCH, "torch")
            model = next((f for f in found if f.suffix != ".onnx"), found[0]) if want_torch else found[0]
        if not model.exists():
            hint = "this build ships no default model; pass --model" if is_default_model(path) else "check the path"
            raise SelectorError(f"model file {model} does not exist ({hint})")
        try:
            chosen = backend if isinstance(backend, Backend) else Backend(backend)
        except ValueError as err:
            raise SelectorError(f"unknown backend {backend!r}; choose one of {[b.value for b in Backend]}") from err
        base = config or SelectorConfig()
        if base.stale_ms is not None and not (math.isfinite(base.stale_ms) and base.stale_ms >= 0):
            raise SelectorError(f"stale_ms must be a finite number >= 0 (milliseconds), got {base.stale_ms}")
        config = SelectorConfig(
            backend=chosen if chosen is not Backend.AUTO else base.backend,
            threads=threads if threads is not None else base.threads,
            device=base.device,
            stale_ms=base.stale_ms,
            non_finite=base.non_finite,
        )
        meta = read_meta(model)
        scoring, weights = _open_backend(model, meta, config)
        return cls(scoring, meta, policy, config, model, weights)

    @property
    def name(self) -> str:
        return f"{self.meta.preset}/{self.backend.name}"

    def reset(self) -> None:
        """A new stream: forget the policy state and every camera's history (the counts are kept)."""
        self.policy.reset()
        if self.history is not None:
            self.history.reset()

    def score_images(self, images: Sequence[Image], cameras: Sequence[str] | None = None) -> FloatArray:
        """``N`` images -> ``(N,)`` scores, in one network batch (empty input -> empty output).

        A NaN or infinite score is a model error (raised naming the model and the ``cameras``), never a
        missing camera: a broken model must not look like a rig whose cameras all went dark. A live node
        that must keep running sets ``non_finite=absent``: the score stays NaN and the policy skips it.

        The images are unrelated frames: a temporal model scores them on its single-frame cue (no history is
        read or kept); :meth:`score` and :meth:`choose` keep each camera's history."""
        return self._score_batch(images, cameras)

    def _score_batch(self, images: Sequence[Image], cameras: Sequence[str] | None) -> FloatArray:
        if not images:
            return np.zeros(0, dtype=np.float32)
        cfg = self.meta.input
        batch = batch_features(images, cfg) if isinstance(cfg, FeatureConfig) else preprocess(images, cfg)
        return self._run(batch, len(images), cameras)

    def _score_with_history(self, images: dict[str, Image], stamps: dict[str, int | None],
                            indices: dict[str, int | None], cams: tuple[str, ...]) -> FloatArray:
        """A temporal features model: measure, then fill each camera's temporal entries from its history, the
        thumbnails made from the measurement pyramid where that gives the same pixels (one grey conversion
        and halving of each frame, not two)."""
        cfg = self.meta.input
        if not isinstance(cfg, FeatureConfig) or cfg.temporal is None or self.history is None:
            raise SelectorError(f"{self.name}: not a temporal features model")
        present = list(images)
        levels: list[NDArray[np.uint8] | None] = [None] * len(present)
        batch = batch_features([images[c] for c in present], cfg, levels=levels)
        thumbs = {}
        for cam, level in zip(present, levels, strict=True):
            thumb = None if level is None else thumbnail_from_level(level, images[cam].shape, cfg.temporal)
            if thumb is not None:
                thumbs[cam] = thumb
        temporal = self.history.rows(images, stamps, indices, cams, thumbs)
        first = len(single_frame_names(cfg))
        for i, cam in enumerate(present):
            batch[i, first:] = temporal[cam]
        return self._run(batch, len(present), present)

    def prepare(self, image: Image) -> NDArray[Any]:
        """One frame -> what the model reads: its measurements (features-mlp) or the resized uint8 frame.

        With :meth:`score_prepared` this splits :meth:`score_images` so that callers can prepare frames in
        worker threads (``mucaslam evaluate`` does) and score them in large batches.
        """
        cfg = self.meta.input
        return frame_features(image, cfg) if isinstance(cfg, FeatureConfig) else resize_frame(image, cfg)

    def score_prepared(self, batch: NDArray[Any]) -> FloatArray:
        """``(B, ...)`` stacked :meth:`prepare` outputs -> ``(B,)`` scores."""
        cfg = self.meta.input
        return self._run(batch if isinstance(cfg, FeatureConfig) else normalise(batch, cfg), len(batch))

    def _run(self, batch: FloatArray, n: int, cameras: Sequence[str] | None = None) -> FloatArray:
        try:
            out = np.asarray(self.backend.run(batch), dtype=np.float32).reshape(-1)
        except MucaslamError:
            raise
        except Exception as err:  # backends raise their own runtime errors; name the model
            raise SelectorError(f"{self.name}: scoring a batch {batch.shape} failed: {err}") from err
        if out.shape[0] != n:
            raise SelectorError(f"{self.name}: model returned {out.shape[0]} scores for {n} images")
        bad = np.nonzero(~np.isfinite(out))[0]
        if len(bad) and self.config.non_finite is NonFinite.ERROR:
            names = [cameras[int(i)] if cameras is not None else f"image {int(i)}" for i in bad]
            raise SelectorError(
                f"model {self.weights_path} ({self.name}) gave a non-finite score ({out[bad[0]]}) for camera "
                f"{', '.join(map(str, names))}; the model is broken (retrain or re-export it)"
            )
        return out

    def _images(self, frames: Frames, stamps: dict[str, int | None] | None = None,
                indices: dict[str, int | None] | None = None) -> tuple[tuple[str, ...], dict[str, Image]]:
        """Camera order and the decodable, fresh images; gaps, stale and corrupt frames are left out.
        ``stamps`` / ``indices`` receive each present frame's own stamp and stream index (None for an image)."""
        from mucaslam.core.errors import ImageDecodeError

        mapping = frames.frames if isinstance(frames, FrameSet) else frames
        stamp = frames.timestamp_ns if isinstance(frames, FrameSet) else None
        stale_ns = None if self.config.stale_ms is None else int(self.config.stale_ms * 1e6)
        images: dict[str, Image] = {}
        for cam, item in mapping.items():
            if item is None:
                continue
            if stamps is not None and indices is not None:
                stamps[cam] = item.timestamp_ns if isinstance(item, FrameRef) else stamp
                indices[cam] = item.index if isinstance(item, FrameRef) else None
            if isinstance(item, FrameRef):
                if stale_ns is not None and stamp is not None and stamp - item.timestamp_ns > stale_ns:
                    log.debug("%s: frame %s is stale at %d", cam, item.origin, stamp)
                    self.skipped["stale"] += 1
                    continue
                try:
                    images[cam] = item.load()
                except ImageDecodeError as err:
                    log.warning("%s: treating an undecodable frame as missing: %s", cam, err)
                    self.skipped["undecodable"] += 1
                continue
            images[cam] = np.asarray(item)
        return tuple(mapping), images

    def score(self, frames: Frames) -> tuple[Score, ...]:
        """One Score per camera of ``frames`` in its order; missing ones get ``score=nan``.

        A temporal model reads each camera's previous frame from :attr:`history` (frame sets in stream
        order; a plain mapping of images counts as the next frame of every camera in it)."""
        stamps: dict[str, int | None] = {}
        indices: dict[str, int | None] = {}
        cams, images = self._images(frames, stamps, indices)
        present = list(images)
        if self.history is not None and isinstance(self.meta.input, FeatureConfig) and present:
            values = self._score_with_history(images, stamps, indices, cams)
        else:
            if self.history is not None:  # a set without a frame still makes its cameras absent
                self.history.rows(images, stamps, indices, cams)
            values = self._score_batch([images[c] for c in present], present)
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
