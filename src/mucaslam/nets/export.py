"""``mucaslam export CHECKPOINT -o model.onnx``: ONNX export, JSON sidecar, and a parity check.

The graph is :class:`mucaslam.nets.cnn.ScoringNet` (softmax included): input ``image`` float32
``(B, C, H, W)`` with a dynamic batch, output ``score`` ``(B,)`` (P(good), or predicted log1p(n_good) for a
regress head). The sidecar is :func:`mucaslam.nets.checkpoint.sidecar` plus an ``export`` section with the parity
result: ONNX Runtime (CPU) and PyTorch (CPU) scores on the same batches must agree within
``tolerance`` (max absolute difference; default 1e-4, on probabilities). A failed check removes nothing
already valid and raises :class:`~mucaslam.core.errors.ExportError`.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mucaslam.core.config import opt, to_jsonable
from mucaslam.core.errors import ExportError
from mucaslam.core.stamps import Stamp, digest_file
from mucaslam.nets.sidecar import is_feature_model, read_sidecar, sidecar_path, write_sidecar

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ExportConfig:
    """Which model to export and how strictly to check it."""

    checkpoint: Path = opt(Path("model.pt"), "checkpoint (.pt), .safetensors (+ .json) or run folder", cli=False)
    out: Path = opt(Path("model.onnx"), "ONNX file to write; the sidecar goes beside it (.json)", cli=False,
                    was=("output",))
    opset: int = opt(17, "ONNX opset version")
    tolerance: float = opt(1e-4, "max abs difference allowed between ONNX Runtime and PyTorch scores")
    check_batches: tuple[int, ...] = opt((1, 6), "batch sizes of the parity check (the batch axis is dynamic)")
    seed: int = opt(0, "seed of the random parity inputs")
    overwrite: bool = opt(False, "export again even if the output is up to date (its stamp matches)",
                          aliases=("--force",), was=("force",))


def default_output(checkpoint: Path) -> Path:
    """Where ``mucaslam export`` writes without ``-o``: beside the weights (``RUN/model.onnx`` for a run folder),
    so exporting several runs never overwrites one file."""
    return _source_file(Path(checkpoint)).with_suffix(".onnx")


def _source_file(path: Path) -> Path:
    if path.is_dir():
        for name in ("model.safetensors", "checkpoints/last.pt"):
            if (path / name).exists():
                return path / name
    return path


def parity_check(
    net: Any, onnx_path: Path, shape: tuple[int, ...], batches: tuple[int, ...], seed: int = 0,
    inputs: np.ndarray | None = None,
) -> float:
    """Max abs difference of ``(B,)`` scores, PyTorch vs ONNX Runtime CPU, over random ``(B, *shape)`` inputs
    (or over ``inputs``, real ``(N, *shape)`` network inputs, when given)."""
    import torch

    from mucaslam.core.extras import require

    ort: Any = require("onnxruntime", "onnx", "the ONNX parity check")
    # A plain CPU session: the check compares graphs, not the selector's runtime (select.backend_onnx).
    try:
        session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    except Exception as err:  # onnxruntime raises its own exception types
        raise ExportError(f"cannot open ONNX model {onnx_path}: {err}") from err
    input_name = session.get_inputs()[0].name
    rng = np.random.default_rng(seed)
    worst = 0.0
    for b in batches if inputs is None else (len(inputs),):
        # Normalised images live in about [-2.2, 2.7]; cover that range.
        x = rng.uniform(-2.2, 2.7, size=(b, *shape)).astype(np.float32) if inputs is None else inputs
        with torch.inference_mode():
            ref = net(torch.from_numpy(x)).numpy().reshape(-1)
        got = np.asarray(session.run(None, {input_name: np.ascontiguousarray(x, np.float32)})[0]).reshape(-1)
        if got.shape != ref.shape:
            raise ExportError(f"ONNX model returned shape {got.shape} for batch {b}, PyTorch {ref.shape}")
        worst = max(worst, float(np.max(np.abs(got - ref))))
    return worst


def export_onnx(net: Any, path: Path, shape: tuple[int, int, int], opset: int = 17) -> Path:
    """Trace ``net`` (``(B, *shape)`` -> ``(B,)``) to ONNX at ``path`` (atomic) with a dynamic batch axis."""
    import torch

    from mucaslam.core.atomic import atomic_path

    dummy = torch.zeros((2, *shape), dtype=torch.float32)
    with atomic_path(path) as tmp, warnings.catch_warnings():
        # The TorchScript exporter needs no onnxscript; torch flags it as legacy.
        warnings.simplefilter("ignore", DeprecationWarning)
        # The shape checks in model.scores() are constants for a traced graph.
        warnings.simplefilter("ignore", torch.jit.TracerWarning)  # type: ignore[attr-defined]
        try:
            torch.onnx.export(
                net, (dummy,), str(tmp), dynamo=False, opset_version=opset,
                input_names=["image"], output_names=["score"],
                dynamic_axes={"image": {0: "batch"}, "score": {0: "batch"}},
            )
        except Exception as err:
            raise ExportError(f"ONNX export of {type(net).__name__} failed: {err}") from err
    return path


def run(config: ExportConfig) -> Path:
    """As :func:`_run`, holding the output's write lock (:func:`mucaslam.core.outputs.output_lock`): one run
    at a time writes it; a second waits briefly, then refuses naming the first."""
    from mucaslam.core.outputs import output_lock

    with output_lock(config.out):
        return _run(config)


def _run(config: ExportConfig) -> Path:
    """Export ``config.checkpoint`` to ``config.out`` (+ sidecar); skipped when its stamp says the
    weights, their sidecar, the options and the exported files are all unchanged."""
    from mucaslam.core.extras import require

    require("onnxruntime", "onnx", "mucaslam export (parity check)")
    require("onnx", "onnx", "mucaslam export")
    source = _source_file(Path(config.checkpoint))
    if not source.exists():
        raise ExportError(f"checkpoint {source} does not exist; train a model first (mucaslam train)")
    sha = digest_file(source)
    stamp = _stamp(config, source, sha)
    sidecar_out = sidecar_path(config.out)
    reason = "--overwrite" if config.overwrite else stamp.check(config.out, [sidecar_out])
    if reason is None:
        log.info("%s is up to date with %s (weights, sidecar, options and the exported files checked by content)",
                 config.out, source)
        return config.out
    log.info("exporting %s: %s", config.out, reason)
    Stamp.clear(config.out)
    out = _export(config, source, sha)
    stamp.write(out, [sidecar_out])
    return out


def _stamp(config: ExportConfig, source: Path, sha: str) -> Stamp:
    inputs = {"weights": sha}
    side = sidecar_path(source)
    # model.safetensors -> model.onnx shares model.json: then the sidecar is an output, checked as one.
    if side.is_file() and side.resolve() != sidecar_path(config.out).resolve():
        inputs["sidecar"] = digest_file(side)
    options = {"opset": config.opset, "tolerance": config.tolerance, "check_batches": list(config.check_batches),
               "seed": config.seed}
    return Stamp("export", options, inputs)


def _export(config: ExportConfig, source: Path, sha: str) -> Path:
    """The export itself and its parity check (``run`` decides whether it is needed)."""
    import onnxruntime as ort
    import torch

    from mucaslam import __version__
    from mucaslam.nets.checkpoint import load_model, sidecar
    from mucaslam.nets.cnn import ScoringNet

    if source.suffix == ".safetensors" and _is_features(source):
        return _run_features(config, source, sha)
    net = load_model(source).cpu().eval()
    scoring = ScoringNet(net).eval()
    shape = net.config.preprocess.shape
    config.out.parent.mkdir(parents=True, exist_ok=True)
    export_onnx(scoring, config.out, shape, config.opset)
    diff = parity_check(scoring, config.out, shape, config.check_batches, config.seed)
    passed = diff <= config.tolerance
    training = {}
    if source.suffix == ".safetensors" and sidecar_path(source).exists():
        training = read_sidecar(source).get("training", {})
    elif source.suffix != ".safetensors":
        from mucaslam.nets.checkpoint import load_checkpoint

        ckpt = load_checkpoint(source)
        training = {"train_config": ckpt.train_config, "metrics": ckpt.metrics, "epoch": ckpt.epoch}
    meta = sidecar(net.config, training)
    meta["export"] = {
        "source": str(source),
        "source_sha256": sha,
        "opset": config.opset,
        "graph": "input image float32 (B, C, H, W), output score (B,); batch axis dynamic",
        "parity_max_abs_diff": diff,
        "tolerance": config.tolerance,
        "passed": passed,
        "check_batches": list(config.check_batches),
        "torch": torch.__version__,
        "onnxruntime": ort.__version__,
        "mucaslam": __version__,
        "config": to_jsonable(config),
    }
    write_sidecar(config.out, meta)
    if not passed:
        raise ExportError(
            f"ONNX Runtime and PyTorch disagree on {config.out}: max abs diff {diff:.3g} > tolerance "
            f"{config.tolerance:g}; try another --opset or report the model preset {net.config.preset!r}"
        )
    log.info("wrote %s (+ .json); parity ONNX Runtime vs PyTorch: max abs diff %.2e <= %g",
             config.out, diff, config.tolerance)
    return config.out


def _is_features(source: Path) -> bool:
    return sidecar_path(source).exists() and is_feature_model(read_sidecar(source))


def _run_features(config: ExportConfig, source: Path, sha: str) -> Path:
    """Export a ``features-mlp`` model (``mucaslam train-features`` writes one itself; this redoes it)."""
    from mucaslam.nets.features_mlp import export_onnx as export_features
    from mucaslam.nets.features_mlp import load

    net, _features = load(source)
    config.out.parent.mkdir(parents=True, exist_ok=True)
    export_features(net, config.out, config.opset)
    diff = parity_check(net, config.out, (net.n_features,), config.check_batches, config.seed)
    meta = read_sidecar(source)
    meta["export"] = {"source": str(source), "source_sha256": sha, "opset": config.opset,
                      "graph": "input features float32 (B, F), output score (B,); batch axis dynamic",
                      "parity_max_abs_diff": diff, "tolerance": config.tolerance, "passed": diff <= config.tolerance,
                      "check_batches": list(config.check_batches), "config": to_jsonable(config)}
    write_sidecar(config.out, meta)
    if diff > config.tolerance:
        raise ExportError(f"ONNX Runtime and PyTorch disagree on {config.out}: max abs diff {diff:.3g} > "
                          f"tolerance {config.tolerance:g}")
    return config.out


def save_feature_model(
    net: Any, out: Path, features: Any, threshold: float, training: dict[str, Any] | None,
    frame_periods: dict[str, float] | None, inputs: np.ndarray, checked_on: str, tolerance: float = 1e-4,
) -> Path:
    """``out/model.safetensors`` + ``out/model.onnx`` of a features model, each with its sidecar; the ONNX graph is
    checked against PyTorch on ``inputs`` (real feature rows; random ones when empty) and the check recorded in the
    ONNX sidecar's ``export``. Returns the ONNX path; :class:`ExportError` when the two differ by over ``tolerance``."""
    from mucaslam.nets.features_mlp import export_onnx, save

    weights = save(net, Path(out) / "model.safetensors", features, threshold, training, frame_periods)
    onnx_path = export_onnx(net, Path(out) / "model.onnx")
    parity = parity_check(net, onnx_path, (net.n_features,), (1, 6), inputs=inputs if len(inputs) else None)
    if parity > tolerance:
        raise ExportError(f"ONNX Runtime and PyTorch scores differ by {parity:.2e} (> {tolerance:g}) on {onnx_path}: "
                          "the export is wrong; report it with the model's sidecar")
    sidecar = read_sidecar(weights)
    sidecar["export"] = {"opset": 17, "parity_max_abs_diff": parity, "tolerance": tolerance, "passed": True,
                         "checked_on": checked_on}
    write_sidecar(onnx_path, sidecar)
    return onnx_path

