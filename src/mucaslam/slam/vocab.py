"""DBoW2 ORB vocabularies for ORB-SLAM3, built from a dataset's own frames.

The 139 MB ``ORBvoc.txt`` cannot be downloaded here, so :func:`build_vocabulary` clusters ORB
descriptors the way DBoW2 does: a tree of branching factor ``k`` and depth ``L`` built by hierarchical
k-majority clustering (binary descriptors, Hamming distance, k-means++ seeding, each centre the bitwise
majority of its members); leaves are the words, weighted by idf ``log(N_images / n_images_with_word)``.

Text format (what ORB-SLAM3's ``loadFromTextFile`` reads)::

    k L scoring weighting           # "10 6 0 0": L1-norm scoring (0), TF-IDF weighting (0)
    parent isLeaf d0 ... d31 weight # one line per node except the root, breadth first

Node ids are line numbers (the root is 0), so every parent precedes its children. The file must NOT
end with a newline: the loader's ``while(!eof)`` would read the empty last line as one more node.

Descriptors are ``(N, 32)`` uint8 (256 bits, OpenCV ORB layout).
"""

from __future__ import annotations

import json
import logging
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.atomic import write_text_atomic
from mucaslam.core.errors import SlamError
from mucaslam.core.sidecar import sidecar_path

log = logging.getLogger(__name__)

DESCRIPTOR_BYTES = 32
SCORING_L1_NORM = 0
WEIGHTING_TF_IDF = 0

POPCOUNT = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint8)
"""Bits set in each byte value: Hamming distance of two descriptors = POPCOUNT[a ^ b].sum()."""

Descriptors = NDArray[np.uint8]


def hamming(a: Descriptors, b: Descriptors) -> NDArray[np.int32]:
    """``(N, M)`` Hamming distances between ``(N, 32)`` and ``(M, 32)`` descriptors."""
    out = np.empty((len(a), len(b)), dtype=np.int32)
    step = max(1, 2_000_000 // max(1, len(b)))
    for i in range(0, len(a), step):
        x = a[i : i + step, None, :] ^ b[None, :, :]
        out[i : i + step] = POPCOUNT[x].sum(axis=2, dtype=np.int32)
    return out


@dataclass(frozen=True)
class Vocabulary:
    """A DBoW2 tree: node 0 is the root; arrays are indexed by node id.

    ``parents (M,)``, ``is_leaf (M,)``, ``descriptors (M, 32)``, ``weights (M,)`` (0 off the leaves).
    """

    k: int
    levels: int
    parents: NDArray[np.int64]
    is_leaf: NDArray[np.bool_]
    descriptors: Descriptors
    weights: NDArray[np.float64]
    scoring: int = SCORING_L1_NORM
    weighting: int = WEIGHTING_TF_IDF

    @property
    def n_nodes(self) -> int:
        return len(self.parents)

    @property
    def n_words(self) -> int:
        return int(self.is_leaf.sum())

    def children(self) -> list[list[int]]:
        kids: list[list[int]] = [[] for _ in range(self.n_nodes)]
        for node in range(1, self.n_nodes):
            kids[int(self.parents[node])].append(node)
        return kids

    def transform(self, desc: Descriptors) -> NDArray[np.int64]:
        """``(N,)`` leaf node id of each descriptor: greedy descent to the nearest child, as DBoW2 does."""
        desc = np.ascontiguousarray(desc, dtype=np.uint8)
        node = np.zeros(len(desc), dtype=np.int64)
        if len(desc) == 0:
            return node
        kids = self.children()
        width = max(1, max(len(c) for c in kids))
        table = np.full((self.n_nodes, width), -1, dtype=np.int64)
        for i, c in enumerate(kids):
            table[i, : len(c)] = c
        active = ~self.is_leaf[node]
        while active.any():
            idx = np.flatnonzero(active)
            cand = table[node[idx]]  # (n, width)
            valid = cand >= 0
            x = desc[idx, None, :] ^ self.descriptors[np.where(valid, cand, 0)]
            dist = POPCOUNT[x].sum(axis=2, dtype=np.int32)
            dist[~valid] = np.iinfo(np.int32).max
            node[idx] = cand[np.arange(len(idx)), dist.argmin(axis=1)]
            active = ~self.is_leaf[node]
        return node

    def to_text(self) -> str:
        header = f"{self.k} {self.levels} {self.scoring} {self.weighting}"
        lines = [header]
        for node in range(1, self.n_nodes):
            d = " ".join(str(int(v)) for v in self.descriptors[node])
            lines.append(f"{int(self.parents[node])} {int(self.is_leaf[node])} {d} {float(self.weights[node]):.6g}")
        return "\n".join(lines)  # no trailing newline: see the module docstring

    def save(self, path: Path) -> Path:
        write_text_atomic(Path(path), self.to_text())
        return Path(path)


def load_vocabulary(path: Path) -> Vocabulary:
    """Read a DBoW2 text vocabulary (ours or ``ORBvoc.txt``), checking what ORB-SLAM3's loader assumes."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise SlamError(f"cannot read vocabulary {path}: {err}") from err
    rows = text.split("\n")
    if rows and rows[-1] == "":
        rows.pop()  # tolerated here; ORB-SLAM3 would add a garbage node (see check_vocabulary_file)
    try:
        k, levels, scoring, weighting = (int(v) for v in rows[0].split())
    except (IndexError, ValueError) as err:
        raise SlamError(f"{path}: first line must be 'k L scoring weighting', got {rows[:1]!r}") from err
    if not (0 < k <= 20 and 1 <= levels <= 10 and 0 <= scoring <= 5 and 0 <= weighting <= 3):
        raise SlamError(f"{path}: header {rows[0]!r} is out of DBoW2's range (k<=20, 1<=L<=10)")
    n = len(rows)
    parents = np.zeros(n, dtype=np.int64)
    is_leaf = np.zeros(n, dtype=bool)
    descriptors = np.zeros((n, DESCRIPTOR_BYTES), dtype=np.uint8)
    weights = np.zeros(n, dtype=np.float64)
    for node in range(1, n):
        parts = rows[node].split()
        if len(parts) != DESCRIPTOR_BYTES + 3:
            raise SlamError(f"{path}: line {node + 1} has {len(parts)} fields, expected {DESCRIPTOR_BYTES + 3}")
        parent = int(parts[0])
        if not 0 <= parent < node:
            raise SlamError(f"{path}: line {node + 1}: parent {parent} does not precede node {node}")
        parents[node] = parent
        is_leaf[node] = int(parts[1]) > 0
        descriptors[node] = [int(v) for v in parts[2:-1]]
        weights[node] = float(parts[-1])
    return Vocabulary(k, levels, parents, is_leaf, descriptors, weights, scoring, weighting)


META_KEYS = ("config", "n_images", "n_descriptors", "n_nodes", "n_words", "seconds", "dataset")
"""The keys of a vocabulary's build record (``voc.txt`` -> ``voc.json``, written by ``mucaslam vocab build``)."""


def meta_path(vocab: Path) -> Path:
    """Where the build record of vocabulary file ``vocab`` lives (the one sidecar naming rule)."""
    return sidecar_path(vocab)


def write_meta(vocab: Path, meta: dict[str, Any]) -> Path:
    """Write the build record of ``vocab`` atomically; its keys are :data:`META_KEYS`."""
    if set(meta) != set(META_KEYS):
        raise SlamError(f"vocabulary record of {vocab}: keys {sorted(meta)} are not {sorted(META_KEYS)}; this is a bug")
    path = meta_path(vocab)
    write_text_atomic(path, json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return path


def read_meta(vocab: Path) -> dict[str, Any]:
    """The build record of ``vocab`` (how it was built: config, counts, seconds, dataset)."""
    path = meta_path(vocab)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise SlamError(f"cannot read the vocabulary record {path}: {err}; "
                        "rebuild it with 'mucaslam vocab build'") from err
    if not isinstance(data, dict):
        raise SlamError(f"{path}: a vocabulary record is a JSON object, not {type(data).__name__}")
    return data


def check_vocabulary_file(path: Path) -> list[str]:
    """Problems ORB-SLAM3 would silently mis-load (empty list when none)."""
    problems = []
    data = Path(path).read_bytes()
    if data.endswith(b"\n"):
        problems.append("ends with a newline: ORB-SLAM3 would read one extra garbage node")
    vocab = load_vocabulary(path)
    if vocab.n_words == 0:
        problems.append("has no leaves (words)")
    leaf_parents = set(int(p) for p in vocab.parents[1:])
    if any(vocab.is_leaf[p] for p in leaf_parents if p):
        problems.append("a leaf has children")
    return problems


# --- clustering -------------------------------------------------------------------------------------


def _unpack(desc: Descriptors) -> NDArray[np.float32]:
    """``(N, 256)`` bits as float32, so Hamming distances become one matrix product."""
    return np.unpackbits(desc, axis=1).astype(np.float32)


def _distances(
    bits: NDArray[np.float32], ones: NDArray[np.float32], centres: NDArray[np.float32]
) -> NDArray[np.float32]:
    """``(N, C)`` Hamming distances: |a| + |b| - 2 a.b on 0/1 vectors."""
    out = ones[:, None] + centres.sum(axis=1)[None, :] - 2.0 * (bits @ centres.T)
    return np.asarray(out, dtype=np.float32)


def _kmeans_pp(
    bits: NDArray[np.float32], ones: NDArray[np.float32], k: int, rng: np.random.Generator
) -> NDArray[np.float32]:
    """k-means++ seeds: each next centre drawn with probability proportional to squared distance."""
    first = int(rng.integers(len(bits)))
    centres = [bits[first]]
    nearest = _distances(bits, ones, bits[first : first + 1])[:, 0]
    while len(centres) < k:
        weights = np.maximum(nearest, 0.0) ** 2
        total = float(weights.sum())
        if total <= 0:
            break  # every point sits on a centre already: fewer clusters than k
        pick = int(rng.choice(len(bits), p=weights / total))
        centres.append(bits[pick])
        nearest = np.minimum(nearest, _distances(bits, ones, bits[pick : pick + 1])[:, 0])
    return np.stack(centres)


def k_majority(
    bits: NDArray[np.float32], k: int, rng: np.random.Generator, max_iter: int = 10
) -> tuple[NDArray[np.uint8], NDArray[np.int64]]:
    """Cluster ``(N, 256)`` 0/1 rows into at most ``k`` groups.

    Returns ``(C, 32)`` packed majority centres and ``(N,)`` assignments; empty clusters are dropped.
    """
    ones = bits.sum(axis=1)
    centres = _kmeans_pp(bits, ones, k, rng)
    assign = np.full(len(bits), -1, dtype=np.int64)
    for _ in range(max_iter):
        new = _distances(bits, ones, centres).argmin(axis=1)
        if np.array_equal(new, assign):
            break
        assign = new
        counts = np.bincount(assign, minlength=len(centres)).astype(np.float32)
        sums = np.zeros_like(centres)
        _scatter_sum(sums, assign, bits)
        keep = counts > 0
        centres = np.where(sums[keep] * 2 >= counts[keep, None], 1.0, 0.0).astype(np.float32)
        if not keep.all():
            remap = np.cumsum(keep) - 1
            assign = remap[assign]
    packed = np.packbits(centres.astype(np.uint8), axis=1)
    return packed, assign


def _scatter_sum(sums: NDArray[np.float32], assign: NDArray[np.int64], bits: NDArray[np.float32]) -> None:
    """Per-cluster bit sums via a one-hot product (much faster than ``np.add.at``)."""
    onehot = np.zeros((len(sums), len(bits)), dtype=np.float32)
    onehot[assign, np.arange(len(bits))] = 1.0
    sums += onehot @ bits


def cluster_tree(
    desc: Descriptors, k: int = 10, levels: int = 5, seed: int = 0, max_iter: int = 10, progress: bool = False
) -> tuple[list[int], list[bool], list[NDArray[np.uint8]], list[NDArray[np.int64]]]:
    """Hierarchical k-majority clustering, breadth first.

    Returns per node (root first): parent, is_leaf, descriptor ``(32,)`` and the indices of its members.
    A node with at most ``k`` members gets one leaf per distinct member (as DBoW2 does).
    """
    rng = np.random.default_rng(seed)
    parents, leaves, centres, members = [0], [False], [np.zeros(DESCRIPTOR_BYTES, np.uint8)], [np.arange(len(desc))]
    depth = [0]
    queue = deque([0])
    bar = None
    if progress:
        from mucaslam.core.progress import progress_bar

        bar = progress_bar(total=len(desc) * levels, desc="vocabulary", unit="desc", unit_scale=True)
    while queue:
        node = queue.popleft()
        idx = members[node]
        if len(idx) <= k:
            groups_c, _, groups_i = np.unique(desc[idx], axis=0, return_index=True, return_inverse=True)
            groups_i = groups_i.ravel()
            group_members = [idx[groups_i == g] for g in range(len(groups_c))]
        else:
            groups_c, assign = k_majority(_unpack(desc[idx]), k, rng, max_iter)
            group_members = [idx[assign == g] for g in range(len(groups_c))]
        child_depth = depth[node] + 1
        for c, m in zip(groups_c, group_members, strict=True):
            if len(m) == 0:
                continue
            is_leaf = child_depth >= levels or len(idx) <= k or len(m) == 1
            parents.append(node)
            leaves.append(is_leaf)
            centres.append(np.asarray(c, dtype=np.uint8))
            members.append(m)
            depth.append(child_depth)
            if not is_leaf:
                queue.append(len(parents) - 1)
        if bar is not None:
            bar.update(len(idx))
    if bar is not None:
        bar.close()
    return parents, leaves, centres, members


def build_vocabulary(
    descriptors_per_image: list[Descriptors],
    k: int = 10,
    levels: int = 5,
    seed: int = 0,
    max_iter: int = 10,
    progress: bool = False,
) -> Vocabulary:
    """Build a vocabulary from ``(n_i, 32)`` descriptors of each training image; idf from image counts."""
    if not 2 <= k <= 20 or not 1 <= levels <= 10:
        raise SlamError(f"vocabulary shape k={k}, L={levels} is out of range: use 2<=k<=20 and 1<=L<=10")
    images = [np.asarray(d, dtype=np.uint8).reshape(-1, DESCRIPTOR_BYTES) for d in descriptors_per_image]
    images = [d for d in images if len(d)]
    if not images:
        raise SlamError("no ORB descriptors to build a vocabulary from: the frames have no features (blank images?)")
    desc = np.concatenate(images)
    if len(desc) < k:
        raise SlamError(f"only {len(desc)} descriptors for a vocabulary with k={k}: use more or more textured frames")
    log.info("clustering %d descriptors from %d images into a k=%d, L=%d tree", len(desc), len(images), k, levels)
    parents, leaves, centres, _ = cluster_tree(desc, k, levels, seed, max_iter, progress)
    vocab = Vocabulary(
        k=k,
        levels=levels,
        parents=np.asarray(parents, dtype=np.int64),
        is_leaf=np.asarray(leaves, dtype=bool),
        descriptors=np.stack(centres),
        weights=np.zeros(len(parents), dtype=np.float64),
    )
    from mucaslam.core.progress import progress_bar

    n_images_with = np.zeros(vocab.n_nodes, dtype=np.int64)
    # idf: every training image's descriptors go down the tree once (about a minute for 150 000 descriptors)
    for d in progress_bar(images, desc="vocabulary weights", unit="img", disable=not progress):
        n_images_with[np.unique(vocab.transform(d))] += 1
    weights = np.zeros(vocab.n_nodes, dtype=np.float64)
    seen = vocab.is_leaf & (n_images_with > 0)
    weights[seen] = np.log(len(images) / n_images_with[seen])
    return Vocabulary(k, levels, vocab.parents, vocab.is_leaf, vocab.descriptors, weights)
