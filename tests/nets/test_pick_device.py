"""One device picker for every network (selector backend, training, evaluation)."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from mucaslam.core.errors import ModelError  # noqa: E402
from mucaslam.nets.cnn import pick_device  # noqa: E402


def test_auto_cpu_and_missing_cuda() -> None:
    assert pick_device("cpu") == torch.device("cpu")
    assert pick_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ModelError, match="no CUDA"):
            pick_device("cuda")
    with pytest.raises(ModelError, match="not a torch device"):
        pick_device("tpu-ish")
