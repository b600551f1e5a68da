"""The one naming rule for JSON metadata beside a file: same folder, same stem, ``.json``.

``model.onnx`` / ``model.safetensors`` -> ``model.json`` (the model sidecar, :mod:`mucaslam.nets.sidecar`),
``voc.txt`` -> ``voc.json`` (the vocabulary's build record, :mod:`mucaslam.slam.vocab`). Up-to-date stamps
are the one other file beside an output and keep their own rule (:func:`mucaslam.core.stamps.stamp_path`).
"""

from __future__ import annotations

from pathlib import Path


def sidecar_path(path: Path) -> Path:
    """The JSON metadata file beside ``path``; a path that already ends in ``.json`` is that file itself."""
    return Path(path).with_suffix(".json")
