"""The ``onnx`` selector backend: an ONNX Runtime session (the ``onnx`` extra).

CPU by default with ``intra_op_num_threads`` = the cores this process may use; the TensorRT and CUDA
execution providers are put first when this onnxruntime build has them (and ``device`` allows it).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import SelectorError
from mucaslam.core.extras import require
from mucaslam.core.sidecar import sidecar_path

log = logging.getLogger(__name__)

GPU_PROVIDERS = ("TensorrtExecutionProvider", "CUDAExecutionProvider")


def choose_providers(available: list[str], device: str = "auto") -> list[str]:
    """Execution providers in order of preference for ``device`` (auto, cpu, cuda)."""
    if device == "cpu":
        return ["CPUExecutionProvider"]
    gpu = [p for p in GPU_PROVIDERS if p in available]
    if device == "cuda" and not gpu:
        raise SelectorError(f"device=cuda but this onnxruntime has no GPU provider (available: {available})")
    return [*gpu, "CPUExecutionProvider"]


class OnnxBackend:
    """``(B, C, H, W)`` float32 -> ``(B,)`` scores through an ONNX Runtime session."""

    def __init__(self, path: Path, *, threads: int = 1, device: str = "auto",
                 input_shape: tuple[int, ...] | None = None) -> None:
        ort: Any = require("onnxruntime", "onnx", "the ONNX Runtime selector backend")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = max(1, int(threads))
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        providers = choose_providers(list(ort.get_available_providers()), device)
        try:
            self.session = ort.InferenceSession(str(path), sess_options=opts, providers=providers)
        except Exception as err:  # onnxruntime raises its own exception types
            raise SelectorError(f"cannot open ONNX model {path}: {err}") from err
        self.input_name = self.session.get_inputs()[0].name
        if input_shape is not None:
            check_input_shape(path, self.session.get_inputs()[0].shape, input_shape)
        self.providers = tuple(self.session.get_providers())
        gpu = self.providers[0] != "CPUExecutionProvider"
        self.name = "onnx-cuda" if gpu else "onnx-cpu"
        log.debug("ONNX Runtime session for %s on %s, %d threads", path, self.providers, threads)

    def run(self, batch: NDArray[np.float32]) -> NDArray[np.float32]:
        (out,) = self.session.run(None, {self.input_name: np.ascontiguousarray(batch, dtype=np.float32)})[:1]
        return np.asarray(out, dtype=np.float32).reshape(-1)


def check_input_shape(path: Path, graph_shape: list[Any], expected: tuple[int, ...]) -> None:
    """Refuse at load a graph whose fixed input sizes (all but the batch axis) differ from what its sidecar
    says the frames are turned into: ONNX Runtime would fail at the first frame with a multi-line error."""
    dims = list(graph_shape)[1:]
    fixed = [(i, d) for i, d in enumerate(dims) if isinstance(d, int)]
    if len(dims) != len(expected) or any(d != expected[i] for i, d in fixed):
        shown = "x".join(str(d) for d in dims)
        raise SelectorError(f"ONNX model {path} takes inputs of {shown} per item but its sidecar "
                            f"{sidecar_path(Path(path))} describes {'x'.join(map(str, expected))}; "
                            "the sidecar belongs to another model: export them together (mucaslam export)")
