"""``mucaslam select DATASET [--model M] [--policy ...] -o choices.parquet``: score, choose, write.

Outputs (both atomic; a rerun with the same config and model is skipped):

* ``choices.parquet`` in long form, one row per (sequence, timestamp_ns, camera): ``index`` (frame set),
  ``present`` (the camera had a fresh, decodable frame), ``score`` (higher is better; NaN when not
  present), ``probability`` (P(good) for a classify head, else null), ``chosen`` (bool), ``rank``
  (1 = best among present cameras, 0 = not present). Key-value metadata ``mucaslam.select.config``
  holds the resolved config, the policy, and the model (path, sha256, preset, sidecar).
* the selected stream as a folder dataset (``--stream-dir``, default ``<output stem>_stream/``):
  ``<stream>/<sequence>/selected/<timestamp_ns>.png`` (the first choice of each frame set; frame sets with
  no camera present are skipped), ``<stream>/<sequence>/selected.csv`` (``timestamp_ns,camera`` of each
  frame) and ``<stream>/rig.yaml`` with one camera ``selected`` (intrinsics of the rig's first camera,
  so a monocular SLAM can run on it; the per-frame camera in ``selected.csv`` gives the extrinsics).
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from mucaslam.core.atomic import sha256_file
from mucaslam.core.config import opt, to_jsonable
from mucaslam.core.errors import SelectorError
from mucaslam.core.sequence import Dataset
from mucaslam.core.types import FrameRef
from mucaslam.select.policy import PolicyConfig, PolicyKind, ranks
from mucaslam.select.selector import DEFAULT_MODEL, Backend, Selector, SelectorConfig

log = logging.getLogger(__name__)

CONFIG_KEY = b"mucaslam.select.config"
STREAM_CAMERA = "selected"


@dataclass(frozen=True)
class SelectConfig:
    """Which data, model and policy; where the choices and the selected stream go."""

    dataset: Path = opt(Path("."), "dataset (any source open_dataset reads)", cli=False)
    output: Path = opt(Path("choices.parquet"), "Parquet file of scores and choices", cli=False)
    model: Path | None = opt(None, "model: .onnx (+ .json), checkpoint or .safetensors; default the shipped one")
    backend: Backend = opt(Backend.AUTO, "auto (numpy for features models with .safetensors), onnx, torch or numpy")
    threads: int | None = opt(None, "inference threads; default all available cores")
    stale_ms: float | None = opt(None, "treat frames older than their set's stamp by more than this as missing")
    sequences: tuple[str, ...] = opt((), "sequences to process; default all")
    policy: PolicyKind = opt(PolicyKind.ARGMAX, "argmax (paper), top-k, or hysteresis")
    k: int = opt(2, "top-k: cameras chosen per frame set")
    margin: float = opt(0.05, "hysteresis: score margin a challenger must beat the current camera by")
    confirm_frames: int = opt(3, "hysteresis: consecutive frame sets the challenger must win")
    min_dwell: int = opt(5, "hysteresis: frame sets to stay on a camera after a switch")
    stream: bool = opt(True, "write the selected stream as a folder dataset")
    stream_dir: Path | None = opt(None, "folder of the selected stream; default <output stem>_stream")
    bag_out: Path | None = opt(None, "also write the selected stream as a bag (NAME.bag: ROS 1; NAME.mcap, DIR: ROS 2)")
    bag_format: str | None = opt(None, "bag format: ros1, sqlite3 or mcap (default: from --bag-out's name)")

    @property
    def policy_config(self) -> PolicyConfig:
        return PolicyConfig(
            policy=self.policy, k=self.k, margin=self.margin, confirm_frames=self.confirm_frames,
            min_dwell=self.min_dwell,
        )

    @property
    def stream_root(self) -> Path:
        return self.stream_dir or self.output.with_name(self.output.stem + "_stream")


def _metadata(config: SelectConfig, selector: Selector, model: Path) -> dict[str, Any]:
    return {
        "config": to_jsonable(config),
        "policy": {"name": config.policy_config.describe(), **to_jsonable(config.policy_config)},
        "model": {
            "path": str(model),
            "sha256": sha256_file(model) if model.is_file() else None,
            "preset": selector.meta.preset,
            "head": selector.meta.head,
            "backend": selector.backend.name,
            "sidecar": dict(selector.meta.sidecar),
        },
        "columns": "sequence, timestamp_ns, index, camera, present, score, probability, chosen, rank",
    }


def _done(config: SelectConfig, meta: dict[str, Any]) -> bool:
    if not config.output.exists():
        return False
    import pyarrow.parquet as pq

    try:
        old = json.loads((pq.read_schema(config.output).metadata or {}).get(CONFIG_KEY, b"{}"))
    except (OSError, ValueError):
        return False
    same = old.get("config") == meta["config"] and old.get("model", {}).get("sha256") == meta["model"]["sha256"]
    return bool(same and (not config.stream or config.stream_root.exists()))


def _write_bags(config: SelectConfig, dataset: Dataset) -> None:
    if config.bag_out is not None:
        from mucaslam.sources.bagwriter import write_selection_bags

        for path in write_selection_bags(dataset, config.output, config.bag_out, config.bag_format):
            print(path)


def _write_frame(ref: FrameRef, path: Path) -> None:
    """Link or copy the source PNG when there is one (no re-encoding), else decode and write a PNG."""
    path.parent.mkdir(parents=True, exist_ok=True)
    src = Path(ref.origin)
    if src.suffix.lower() == ".png" and src.is_file():
        try:
            os.link(src, path)
        except OSError:
            shutil.copyfile(src, path)
        return
    from mucaslam.sources.images import write_png

    write_png(path, ref.load())


def _stream_rig(dataset: Dataset, root: Path) -> None:
    from mucaslam.core.rig import save_rig
    from mucaslam.core.types import IDENTITY_4X4, Rig

    if not dataset.rig.cameras:
        raise SelectorError("the dataset's rig has no cameras; nothing to select from")
    first = dataset.rig.cameras[0]
    cam = replace(first, name=STREAM_CAMERA, T_body_cam=IDENTITY_4X4, topic=None)
    root.mkdir(parents=True, exist_ok=True)
    save_rig(Rig(cameras=(cam,), name=f"{dataset.rig.name}-selected"), root / "rig.yaml")


def run(config: SelectConfig, dataset: Dataset | None = None) -> Path:
    """Score every frame set of every (chosen) sequence, apply the policy, write Parquet (+ the stream)."""
    import pyarrow as pa
    from tqdm import tqdm

    from mucaslam.core.atomic import write_text_atomic
    from mucaslam.labels.table import write_table_atomic

    if dataset is None:
        from mucaslam.sources import open_dataset

        dataset = open_dataset(config.dataset)
    model = config.model or DEFAULT_MODEL
    selector = Selector.load(
        model, backend=config.backend, policy=config.policy_config,
        config=SelectorConfig(backend=config.backend, threads=config.threads, stale_ms=config.stale_ms),
    )
    meta = _metadata(config, selector, Path(model))
    if _done(config, meta):
        log.info("%s is up to date (same config and model); delete it to select again", config.output)
        _write_bags(config, dataset)
        return config.output
    names = list(config.sequences) or sorted(dataset.sequences)
    cols: dict[str, list[Any]] = {k: [] for k in
                                  ("sequence", "timestamp_ns", "index", "camera", "present", "score",
                                   "probability", "chosen", "rank")}
    if config.stream:
        _stream_rig(dataset, config.stream_root)
    for name in names:
        seq = dataset.sequence(name)
        selector.reset()
        if config.stream:  # a stale stream from another model or policy must not survive in part
            shutil.rmtree(config.stream_root / name / STREAM_CAMERA, ignore_errors=True)
        picked: list[str] = []
        for fs in tqdm(seq.framesets(), desc=f"select {name}", unit="set", total=len(seq)):
            choice = selector.choose(fs)
            values = {s.camera: s.score for s in choice.scores}
            order = ranks(values)
            for s in choice.scores:
                cols["sequence"].append(name)
                cols["timestamp_ns"].append(fs.timestamp_ns)
                cols["index"].append(fs.index)
                cols["camera"].append(s.camera)
                cols["present"].append(math.isfinite(s.score))
                cols["score"].append(s.score)
                cols["probability"].append(s.probability)
                cols["chosen"].append(s.camera in choice.chosen)
                cols["rank"].append(order[s.camera])
            best = choice.best
            ref = fs.frames.get(best) if best is not None else None
            if config.stream and ref is not None:
                _write_frame(ref, config.stream_root / name / STREAM_CAMERA / f"{fs.timestamp_ns}.png")
                picked.append(f"{fs.timestamp_ns},{best}")
        if config.stream:
            write_text_atomic(config.stream_root / name / "selected.csv", "timestamp_ns,camera\n" + "".join(
                line + "\n" for line in picked))
        log.info("%s: %d frame sets, %d frames in the selected stream", name, len(seq), len(picked))
    schema = pa.schema([
        pa.field("sequence", pa.string(), nullable=False),
        pa.field("timestamp_ns", pa.int64(), nullable=False),
        pa.field("index", pa.int64(), nullable=False),
        pa.field("camera", pa.string(), nullable=False),
        pa.field("present", pa.bool_(), nullable=False),
        pa.field("score", pa.float64(), nullable=False),
        pa.field("probability", pa.float64(), nullable=True),
        pa.field("chosen", pa.bool_(), nullable=False),
        pa.field("rank", pa.int16(), nullable=False),
    ], metadata={CONFIG_KEY: json.dumps(meta, sort_keys=True).encode()})
    table = pa.Table.from_pydict(cols, schema=schema)
    config.output.parent.mkdir(parents=True, exist_ok=True)
    write_table_atomic(table, config.output)
    _write_bags(config, dataset)
    return config.output


def read_choices(path: Path) -> tuple[Any, dict[str, Any]]:
    """The choices table as a pandas DataFrame, and its metadata (config, policy, model)."""
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except (OSError, ValueError) as err:
        raise SelectorError(f"cannot read choices file {path}: {err}") from err
    meta = json.loads((table.schema.metadata or {}).get(CONFIG_KEY, b"{}"))
    return table.to_pandas(), meta
