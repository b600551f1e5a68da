"""``mucaslam vocab build DATASET -o voc.txt``: an ORB vocabulary for ORB-SLAM3 from a dataset's frames."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mucaslam.core.config import opt, to_jsonable
from mucaslam.core.errors import SlamError
from mucaslam.core.outputs import holds_output_lock
from mucaslam.core.sequence import Dataset
from mucaslam.core.stamps import Stamp
from mucaslam.core.types import FrameRef, Image
from mucaslam.labels import LabelConfig, extract
from mucaslam.slam.vocab import Descriptors, build_vocabulary, meta_path, write_meta
from mucaslam.sources.options import SourceConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class VocabConfig:
    """Which frames, how to sample them and how to shape the DBoW2 tree; where the vocabulary goes."""

    dataset: Path = opt(Path("."), "dataset (any source open_dataset reads)", cli=False)
    out: Path = opt(Path("voc.txt"), "vocabulary file to write (DBoW2 text); a JSON record goes beside it", cli=False)
    source: SourceConfig = opt(SourceConfig(), "how the source is opened (--rig, --topics, --fps)", cli=False)
    overwrite: bool = opt(False, "rebuild even when the vocabulary is up to date", cli=False, was=("force",))

    k: int = opt(10, "branching factor of the tree (ORBvoc.txt: 10)")
    levels: int = opt(5, "depth L of the tree: k**L words at most (ORBvoc.txt: 6; keep L <= 5 for small data)")
    max_descriptors: int = opt(150_000, "cap on training descriptors; frames are subsampled evenly to fit")
    n_features: int = opt(1000, "ORB features per frame (as ORB-SLAM3's ORBextractor.nFeatures)")
    sequences: tuple[str, ...] = opt((), "sequences to use (default: all)")
    cameras: tuple[str, ...] = opt((), "cameras to use (default: all)")
    seed: int = opt(0, "random seed of the k-means++ seeding")
    max_iter: int = opt(10, "k-majority iterations per node")


def orb_descriptors(image: Image, n_features: int = 1000) -> Descriptors:
    """``(n, 32)`` ORB descriptors of one frame (``(0, 32)`` when it has no features), from the labeller's
    ORB (:func:`mucaslam.labels.extract` with ORB-SLAM's pyramid: 1.2 scale, 8 levels, FAST 20)."""
    return extract(image, LabelConfig(n_features=n_features)).descriptors


def dataset_descriptors(dataset: Dataset, config: VocabConfig, progress: bool = True) -> list[Descriptors]:
    """Descriptors of evenly spaced frames of every chosen sequence and camera, ``max_descriptors`` in all."""
    refs: list[FrameRef] = []
    for name, seq in dataset.sequences.items():
        if config.sequences and name not in config.sequences:
            continue
        for cam in seq.rig.names:
            if config.cameras and cam not in config.cameras:
                continue
            refs.extend(seq.frames(cam))
    if not refs:
        raise SlamError(
            f"no frames to build a vocabulary from (sequences={config.sequences}, cameras={config.cameras})"
        )
    # random order, so that stopping at the cap still samples the whole dataset evenly
    order = np.random.default_rng(config.seed).permutation(len(refs))
    from mucaslam.core.progress import progress_bar

    out: list[Descriptors] = []
    total = 0
    with progress_bar(
        total=config.max_descriptors, desc="ORB descriptors", unit="desc", unit_scale=True, disable=not progress
    ) as bar:
        for i in order:
            d = orb_descriptors(refs[int(i)].load(), config.n_features)
            d = d[: config.max_descriptors - total]
            if len(d):
                out.append(d)
                total += len(d)
                bar.update(len(d))
            if total >= config.max_descriptors:
                break
    return out


@holds_output_lock
def run(config: VocabConfig) -> Path:
    """Build the vocabulary into ``config.out``; skipped when its stamp shows the same frames (by content), the
    same sampling and tree options, and an unchanged vocabulary file."""
    out = Path(config.out)
    sidecar = meta_path(out)
    dataset = config.source.open(config.dataset)
    wanted = to_jsonable(config)
    options = {k: v for k, v in wanted.items() if k not in ("dataset", "out", "overwrite")}
    names = [n for n in dataset.sequences if not config.sequences or n in config.sequences]
    stamp = Stamp("vocab", options, {"frames": dataset.digest(names)})
    reason = "--overwrite" if config.overwrite else stamp.check(out, [sidecar])
    if reason is None:
        log.info("vocabulary %s is up to date (frames, options and the file checked by content)", out)
        return out
    log.info("building vocabulary %s: %s", out, reason)
    Stamp.clear(out)
    start = time.perf_counter()
    images = dataset_descriptors(dataset, config)
    vocab = build_vocabulary(images, config.k, config.levels, config.seed, config.max_iter, progress=True)
    log.info("writing %s (%d nodes)", out, vocab.n_nodes)
    vocab.save(out)
    meta = {
        "config": wanted,
        "n_images": len(images),
        "n_descriptors": int(sum(len(d) for d in images)),
        "n_nodes": vocab.n_nodes,
        "n_words": vocab.n_words,
        "seconds": round(time.perf_counter() - start, 2),
        "dataset": str(dataset.root) if dataset.root else None,
    }
    write_meta(out, meta)
    stamp.write(out, [sidecar])
    log.info(
        "vocabulary: %d words, %d nodes from %d descriptors of %d frames in %.1f s",
        vocab.n_words,
        vocab.n_nodes,
        meta["n_descriptors"],
        len(images),
        meta["seconds"],
    )
    return out
