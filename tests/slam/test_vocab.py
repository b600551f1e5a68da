"""DBoW2 vocabulary: clustering, text format round trip, and acceptance by ORB-SLAM3."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mucaslam.core.errors import SlamError
from mucaslam.slam.vocab import (
    POPCOUNT,
    build_vocabulary,
    check_vocabulary_file,
    hamming,
    k_majority,
    load_vocabulary,
)


def photo_descriptors(n_images: int = 12) -> list[np.ndarray]:
    """ORB descriptors of rotated / scaled crops of scikit-image photos (one array per image)."""
    cv2 = pytest.importorskip("cv2")
    pytest.importorskip("skimage", reason="scikit-image (synth extra) provides the test photos")
    from mucaslam.slam.vocab_stage import orb_descriptors
    from slam_scene import textures

    rng = np.random.default_rng(0)
    out = []
    tex = textures()
    for i in range(n_images):
        im = tex[i % len(tex)]
        M = cv2.getRotationMatrix2D((256, 256), float(rng.uniform(-30, 30)), float(rng.uniform(0.8, 1.3)))
        out.append(orb_descriptors(cv2.warpAffine(im, M, (640, 480)), 500))
    return out


@pytest.fixture(scope="module")
def small_vocab(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[np.ndarray]]:
    images = photo_descriptors()
    path = tmp_path_factory.mktemp("vocab") / "voc.txt"
    build_vocabulary(images, k=6, levels=3, seed=1).save(path)
    return path, images


def test_hamming_matches_bit_count() -> None:
    rng = np.random.default_rng(0)
    a = rng.integers(0, 256, (5, 32), dtype=np.uint8)
    b = rng.integers(0, 256, (7, 32), dtype=np.uint8)
    expected = np.array(
        [[sum(bin(int(x) ^ int(y)).count("1") for x, y in zip(p, q, strict=False)) for q in b] for p in a]
    )
    assert np.array_equal(hamming(a, b), expected)
    assert POPCOUNT[255] == 8 and POPCOUNT[0] == 0


def test_k_majority_centres_are_bitwise_majorities() -> None:
    rng = np.random.default_rng(3)
    # two well separated groups: all-zero-ish and all-one-ish descriptors with a few flipped bits
    base = np.zeros((40, 256), np.float32)
    base[20:] = 1.0
    flips = rng.random((40, 256)) < 0.1
    bits = np.where(flips, 1.0 - base, base).astype(np.float32)
    centres, assign = k_majority(bits, 2, rng)
    assert len(centres) == 2
    assert len(set(assign[:20])) == 1 and len(set(assign[20:])) == 1 and assign[0] != assign[20]
    for c in range(2):
        majority = (bits[assign == c].mean(axis=0) >= 0.5).astype(np.uint8)
        assert np.array_equal(np.unpackbits(centres[c]), majority)


def test_text_round_trip_and_format(small_vocab: tuple[Path, list[np.ndarray]]) -> None:
    path, images = small_vocab
    text = path.read_text()
    assert not text.endswith("\n"), "a trailing newline makes ORB-SLAM3 read a garbage node"
    assert text.split("\n")[0] == "6 3 0 0"  # k L scoring(L1) weighting(TF-IDF)
    vocab = load_vocabulary(path)
    assert vocab.k == 6 and vocab.levels == 3
    for line in text.split("\n")[1:4]:
        assert len(line.split()) == 35  # parent isLeaf 32 bytes weight
    # breadth first: parents precede children and depths never decrease
    assert all(vocab.parents[i] < i for i in range(1, vocab.n_nodes))
    assert np.all(np.diff(vocab.parents[1:]) >= 0)
    again = load_vocabulary(vocab.save(path.with_name("again.txt")))
    assert np.array_equal(again.descriptors, vocab.descriptors)
    assert np.array_equal(again.is_leaf, vocab.is_leaf)
    assert np.allclose(again.weights, vocab.weights, rtol=1e-5)
    assert check_vocabulary_file(path) == []
    # idf: a word seen in n of N images weighs log(N / n); inner nodes weigh 0
    n_images = len(images)
    seen = np.zeros(vocab.n_nodes, int)
    for d in images:
        seen[np.unique(vocab.transform(d))] += 1
    leaf = np.flatnonzero(vocab.is_leaf & (seen > 0))
    assert np.allclose(vocab.weights[leaf], np.log(n_images / seen[leaf]), rtol=1e-5)
    assert np.all(vocab.weights[~vocab.is_leaf] == 0)
    assert vocab.weights[leaf].max() == pytest.approx(math.log(n_images), rel=1e-5)


def test_no_empty_clusters_and_words_reach_leaves(small_vocab: tuple[Path, list[np.ndarray]]) -> None:
    path, images = small_vocab
    vocab = load_vocabulary(path)
    children = vocab.children()
    assert all(children[i] for i in range(vocab.n_nodes) if not vocab.is_leaf[i])
    assert all(not children[i] for i in range(vocab.n_nodes) if vocab.is_leaf[i])
    words = vocab.transform(np.concatenate(images))
    assert vocab.is_leaf[words].all()
    assert len(np.unique(words)) > vocab.n_words // 2


def test_trailing_newline_is_flagged(small_vocab: tuple[Path, list[np.ndarray]], tmp_path: Path) -> None:
    path, _ = small_vocab
    bad = tmp_path / "bad.txt"
    bad.write_text(path.read_text() + "\n")
    assert any("newline" in p for p in check_vocabulary_file(bad))


def test_bad_header_and_empty_input_raise(tmp_path: Path) -> None:
    bad = tmp_path / "bad.txt"
    bad.write_text("99 6 0 0\n0 1 " + " ".join(["0"] * 32) + " 0")
    with pytest.raises(SlamError, match="out of DBoW2's range"):
        load_vocabulary(bad)
    with pytest.raises(SlamError, match="no ORB descriptors"):
        build_vocabulary([np.zeros((0, 32), np.uint8)])


def test_orbslam3_loads_the_vocabulary(small_vocab: tuple[Path, list[np.ndarray]], tmp_path: Path) -> None:
    pytest.importorskip("pyorbslam3", reason="slam extra (pyorbslam3) not installed")
    from mucaslam.core.rig import default_rig
    from mucaslam.slam.worker import SlamWorker

    path, _ = small_vocab
    with SlamWorker(default_rig().cameras[0], path, work_dir=tmp_path) as worker:
        assert worker.start(), worker.crash.describe() if worker.crash else "no crash recorded"
        log_text = worker.log_path.read_text()
    assert "Vocabulary loaded!" in log_text
    assert "failure" not in log_text.lower()


def test_vocab_build_is_skipped_only_when_frames_and_file_are_unchanged(tmp_path: Path) -> None:
    """The vocabulary stage's rerun check reads the frames' content (not their times) and the written file."""
    import os

    from mucaslam.core.rig import default_rig
    from mucaslam.slam.vocab_stage import VocabConfig, run
    from mucaslam.sources.folder import FolderWriter
    from slam_scene import textures

    pytest.importorskip("skimage", reason="scikit-image (synth extra) provides the test photos")
    tex = textures()
    writer = FolderWriter(tmp_path / "ds", default_rig(1, width=256, height=192))
    frames = [writer.write("seq1", "cam0", 10**9 + k * 10**8, tex[k % len(tex)][:192, :256]) for k in range(4)]
    cfg = VocabConfig(dataset=tmp_path / "ds", out=tmp_path / "voc.txt", k=4, levels=2, max_descriptors=2000)
    out = run(cfg)
    first = out.read_bytes()
    from mucaslam.slam.vocab import META_KEYS, meta_path, read_meta

    assert meta_path(out) == tmp_path / "voc.json"  # the one sidecar rule: same stem, .json
    record = read_meta(out)
    assert set(record) == set(META_KEYS) and record["n_words"] == load_vocabulary(out).n_words
    before = out.stat().st_mtime_ns
    run(cfg)
    assert out.stat().st_mtime_ns == before  # up to date: not rebuilt
    st = frames[0].stat()
    frames[0].write_bytes(frames[3].read_bytes())  # other pixels under the same name and time
    os.utime(frames[0], ns=(st.st_atime_ns, st.st_mtime_ns))
    run(cfg)
    assert out.stat().st_mtime_ns != before and load_vocabulary(out).n_words > 0
    out.write_bytes(first + b"\n")  # an edited vocabulary is rebuilt too
    run(cfg)
    assert not out.read_bytes().endswith(b"\n\n")
