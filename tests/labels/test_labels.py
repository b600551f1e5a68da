"""Labels: counts on synthetic pairs with known motion, the Parquet file, resume, parallel and Dask paths."""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

from label_frames import PERIOD_NS, H, W, crop, label_rows_of, texture, write_dataset
from mucaslam.cli.main import main
from mucaslam.core.errors import ConfigError, LabelError
from mucaslam.labels import (
    NO_LABEL,
    SCHEMA,
    Extractor,
    Features,
    LabelConfig,
    Matcher,
    count_good,
    count_pair,
    extract,
    labels_config,
    read_labels,
    read_labels_table,
)
from mucaslam.labels import chunks as labels_run
from mucaslam.labels.orbslam_extractor import OrbSlamExtractor, distribute_quadtree, features_per_level
from mucaslam.labels.stage import LabelRun, run
from mucaslam.labels.table import CONFIG_KEY

# ---- counts on pairs with known motion ---------------------------------------------------------------


def test_identical_frames_match_almost_everything() -> None:
    img = crop(100)
    n_kp, n_m, n_good = count_good(img, img)
    assert n_kp > 300
    assert n_m > 0.9 * n_kp
    assert n_good > 0.9 * n_m


def test_small_motion_keeps_most_matches_and_large_jump_few() -> None:
    cfg = LabelConfig()
    _, _, small = count_good(crop(100), crop(103, 101), cfg)
    _, _, large = count_good(crop(100), crop(100 + W - 30), cfg)  # 30 px of overlap left
    unrelated = count_good(crop(100), np.ascontiguousarray(texture(seed=7)[:H, :W]), cfg)[2]
    assert small > 250
    assert large < 0.25 * small
    assert unrelated < 0.1 * small


def test_rotation_is_still_epipolar_consistent() -> None:
    img = crop(100)
    rot = cv2.getRotationMatrix2D((W / 2, H / 2), 4.0, 1.0)
    warped = np.asarray(cv2.warpAffine(img, rot, (W, H), borderMode=cv2.BORDER_REFLECT), np.uint8)
    n_kp, _, n_good = count_good(img, warped)
    assert n_good > 0.5 * n_kp


def test_textureless_frame_has_no_features_and_zero_label() -> None:
    flat = np.full((H, W), 128, np.uint8)
    assert count_good(flat, crop(100)) == (0, 0, 0)
    n_kp, n_m, n_good = count_good(crop(100), flat)
    assert n_kp > 0 and n_m == 0 and n_good == 0


def test_fewer_than_eight_matches_gives_zero_good() -> None:
    f = extract(crop(100), LabelConfig())
    few = Features(f.points[:5], f.descriptors[:5])
    n_m, n_good = count_pair(few, few, LabelConfig())
    assert n_m == 5 and n_good == 0


def test_counts_are_reproducible_and_crosscheck_works() -> None:
    a, b = crop(100), crop(104, 102)
    cfg = LabelConfig(matcher=Matcher.CROSSCHECK)
    first = count_good(a, b, cfg)
    assert first == count_good(a, b, cfg)
    assert first[2] > 200
    bgr = np.stack([a] * 3, axis=2)
    assert count_good(bgr, b, cfg) == first  # colour input is converted to grey


def test_invalid_config_names_the_field() -> None:
    with pytest.raises(ConfigError, match="ratio"):
        LabelConfig(ratio=1.5)
    with pytest.raises(ConfigError, match="min_th_fast"):
        LabelConfig(min_th_fast=30)


# ---- ORB-SLAM-style extractor --------------------------------------------------------------------------


def test_level_budget_matches_orbslam() -> None:
    budget = features_per_level(1000, 1.2, 8)
    assert sum(budget) == 1000
    assert budget[0] == 217 and all(a > b for a, b in itertools.pairwise(budget))


def test_quadtree_keeps_at_most_n_and_the_strongest_per_node() -> None:
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 200, size=(500, 2)).astype(np.float32)
    resp = rng.uniform(0, 1, 500).astype(np.float32)
    keep = distribute_quadtree(xy, resp, 200, 200, 50)
    assert 40 <= len(keep) <= 50
    assert len(set(keep.tolist())) == len(keep)
    two = distribute_quadtree(np.float32([[1, 1], [2, 2]]), np.float32([0.1, 0.9]), 200, 200, 1)
    assert two.tolist() == [1]


def _cell_coverage(points: np.ndarray, grid: int = 6) -> float:
    cx = np.clip((points[:, 0] / (640 / grid)).astype(int), 0, grid - 1)
    cy = np.clip((points[:, 1] / (480 / grid)).astype(int), 0, grid - 1)
    return len(set(zip(cx.tolist(), cy.tolist(), strict=True))) / grid**2


def test_orbslam_extractor_is_bounded_and_spreads_keypoints_wider_than_opencv() -> None:
    # Strong texture on the left third, faint texture elsewhere: cv2.ORB piles its corners on the left.
    img = (texture(3, 480, 640).astype(np.float32) - 128) * 0.08 + 128
    img[:, :200] = texture(4, 480, 640)[:, :200]
    img = np.clip(img, 0, 255).astype(np.uint8)
    ex = OrbSlamExtractor(n_features=500)
    kp = ex.detect(img)
    assert 0 < len(kp) <= 500
    assert all(np.bincount(kp.level, minlength=8)[lv] <= ex.budget[lv] for lv in range(8))
    points, desc = ex.detect_and_compute(img)
    assert desc.shape == (len(points), 32) and len(points) <= 500
    cv_points = extract(img, LabelConfig(n_features=500)).points
    assert _cell_coverage(points) > _cell_coverage(cv_points) + 0.15
    cfg = LabelConfig(extractor=Extractor.ORBSLAM)
    assert count_good(crop(100), crop(103, 101), cfg)[2] > 200


# ---- whole datasets: file, resume, parallel, Dask ---------------------------------------------------------


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("labels") / "ds")


@pytest.fixture(scope="module")
def reference(dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Labels from one in-process worker: what every other path must reproduce."""
    out = tmp_path_factory.mktemp("ref") / "l.parquet"
    return run(LabelRun(dataset=dataset, out=out, labels=LabelConfig(workers=1, chunk_frames=4, progress=False)))


def test_file_schema_metadata_and_special_labels(reference: Path) -> None:
    table = read_labels_table(reference)
    assert table.schema.remove_metadata() == SCHEMA
    assert pq.read_schema(reference).names == list(SCHEMA.names)
    meta = json.loads(pq.read_schema(reference).metadata[CONFIG_KEY])
    assert meta["ransac_px"] == 2.0 and meta["extractor"] == "opencv"
    assert labels_config(reference) == LabelConfig(workers=1, chunk_frames=4, progress=False)
    df = read_labels(reference)
    assert len(df) == 2 * 2 * 12 - 2
    cam1 = df[(df.sequence == "seq1") & (df.camera == "cam1")].set_index("frame")
    assert cam1.loc[3, ["n_keypoints", "n_matches", "n_good"]].tolist() == [0, 0, 0]  # blank frame
    assert cam1.loc[2, "n_good"] == 0 and cam1.loc[2, "n_keypoints"] > 0  # successor is blank
    assert cam1.loc[5, "n_good"] == NO_LABEL  # next frame is 3 periods later: a gap
    assert cam1.loc[6, "timestamp_ns"] == 10**9 + 8 * PERIOD_NS  # frame = index in the camera's own stream
    last = df.groupby(["sequence", "camera"]).tail(1)
    assert (last.n_good == NO_LABEL).all() and (last.n_matches == NO_LABEL).all()
    ok = df[df.n_good >= 0]
    normal = ok[~((ok.sequence == "seq1") & (ok.camera == "cam1") & ok.frame.isin([2, 3]))]
    assert (normal.n_good > 150).all()
    assert len(read_labels(reference, labelled_only=True)) == len(ok)


def test_rerun_skips_and_different_config_is_refused(dataset: Path, reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "l.parquet"
    out.write_bytes(reference.read_bytes())
    mtime = out.stat().st_mtime_ns
    assert run(LabelRun(dataset=dataset, out=out, labels=LabelConfig(workers=1, chunk_frames=4, progress=False))) == out
    assert out.stat().st_mtime_ns == mtime
    with pytest.raises(LabelError, match="ransac_px"):
        run(LabelRun(dataset=dataset, out=out, labels=LabelConfig(workers=1, ransac_px=1.0, progress=False)))


def test_resume_after_a_failure_recomputes_only_missing_chunks(
    dataset: Path, reference: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg = LabelConfig(workers=1, chunk_frames=4, progress=False)
    real = labels_run.label_chunk
    calls: list[str] = []
    crash_after = [5]

    def failing(job: labels_run.ChunkJob, *args: object) -> labels_run.ChunkResult:
        if len(calls) == crash_after[0]:
            raise RuntimeError("simulated crash")
        calls.append(job.name)
        return real(job, *args)  # type: ignore[arg-type]

    out = tmp_path / "l.parquet"
    monkeypatch.setattr(labels_run, "label_chunk", failing)
    with pytest.raises(RuntimeError, match="simulated"):
        run(LabelRun(dataset=dataset, out=out, labels=cfg))
    assert not out.exists()
    parts = sorted(p.name for p in (tmp_path / "l.parquet.parts").glob("*.parquet"))
    assert parts == sorted(calls)
    with pytest.raises(LabelError, match="different config"):
        other = LabelConfig(workers=1, chunk_frames=4, ratio=0.7, progress=False)
        run(LabelRun(dataset=dataset, out=out, labels=other))
    first_run = list(calls)
    calls.clear()
    crash_after[0] = -1
    run(LabelRun(dataset=dataset, out=out, labels=cfg))
    assert not set(calls) & set(first_run)
    assert len(first_run) + len(calls) == 12
    assert label_rows_of(out) == label_rows_of(reference)
    assert not (tmp_path / "l.parquet.parts").exists()


def test_kill_9_leaves_no_corrupt_file_and_resumes(dataset: Path, reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "l.parquet"
    parts = tmp_path / "l.parquet.parts"
    # Each chunk takes >= 0.4 s in the child, so the kill lands mid-run whatever the machine load.
    code = (
        "import time, mucaslam.labels.chunks as r; real = r.label_chunk\n"
        "r.label_chunk = lambda *a: (time.sleep(0.4), real(*a))[1]\n"
        "from mucaslam.cli.main import main\n"
        f"main(['label', {str(dataset)!r}, '-o', {str(out)!r}, '--workers', '1', '--chunk-frames', '4', "
        "'--no-progress'])\n"
    )
    child = subprocess.Popen([sys.executable, "-c", code])
    try:
        deadline = time.monotonic() + 60
        while not list(parts.glob("*.parquet")) and time.monotonic() < deadline:
            time.sleep(0.02)
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait()
    assert child.returncode == -signal.SIGKILL
    assert not out.exists()
    done = list(parts.glob("*.parquet"))
    assert 1 <= len(done) < 12
    for p in done:
        pq.read_table(p)  # every part that exists is complete
    run(LabelRun(dataset=dataset, out=out, labels=LabelConfig(workers=1, chunk_frames=4, progress=False)))
    assert label_rows_of(out) == label_rows_of(reference)


def test_two_processes_give_the_same_labels(dataset: Path, reference: Path, tmp_path: Path) -> None:
    two = LabelConfig(workers=2, chunk_frames=5, progress=False)
    out = run(LabelRun(dataset=dataset, out=tmp_path / "l.parquet", labels=two))
    assert label_rows_of(out) == label_rows_of(reference)


def test_dask_local_cluster_gives_the_samelabel_rows_of(dataset: Path, reference: Path, tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed", reason="needs the dask extra")
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
    ) as cluster:
        cfg = LabelConfig(scheduler=cluster.scheduler_address, chunk_frames=3, progress=False)
        out = run(LabelRun(dataset=dataset, out=tmp_path / "l.parquet", labels=cfg))
    assert label_rows_of(out) == label_rows_of(reference)


def test_cli_label_suggest_threshold_and_plots(
    dataset: Path, reference: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "l.parquet"
    out.write_bytes(reference.read_bytes())
    args = ["label", str(dataset), "-o", str(out), "--workers", "1", "--chunk-frames", "4", "--no-progress"]
    assert main([*args, "--suggest-threshold", "--plot", str(tmp_path / "plots"), "--threshold", "200"]) == 0
    text = capsys.readouterr().out
    median = int(np.median(read_labels(out, labelled_only=True).n_good))
    assert f"suggested threshold: {median}" in text
    assert "cam0" in text and "p50" in text
    assert labels_config(out).threshold == 200  # a new threshold does not relabel, but is stored
    assert label_rows_of(out) == label_rows_of(reference)
    pngs = sorted(p.name for p in (tmp_path / "plots").glob("*.png"))
    assert pngs == ["labels_histogram.png", "labels_seq1_curves.png", "labels_seq2_curves.png"]
    assert main(["label", str(dataset), "-o", str(out), "--ransac-px", "1", "--no-progress"]) == 1
    assert "different config" in capsys.readouterr().err


def test_scheduler_without_the_dask_extra_names_it(monkeypatch: pytest.MonkeyPatch) -> None:
    from mucaslam.core.errors import MissingExtraError
    from mucaslam.labels.dask_map import connect

    monkeypatch.setitem(sys.modules, "distributed", None)  # makes 'import distributed' fail
    with pytest.raises(MissingExtraError, match=r"mucaslam\[dask\]"):
        connect("tcp://127.0.0.1:8786")


def test_frames_added_after_a_run_are_labelled_on_the_next_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = write_dataset(tmp_path / "ds", frames=6)
    cfg = LabelConfig(workers=1, chunk_frames=4, progress=False)
    first = read_labels(run(LabelRun(dataset=root, labels=cfg)))
    old_last = first[(first.sequence == "seq2") & (first.camera == "cam0") & (first.frame == 5)]
    assert old_last.n_good.item() == NO_LABEL
    for k in (6, 7):
        cv2.imwrite(str(root / "seq2" / "cam0" / f"{10**9 + k * PERIOD_NS}.png"), crop(20 + 3 * k + 400))
    real = labels_run.label_chunk
    computed: list[tuple[str, str, int]] = []

    def counting(job: labels_run.ChunkJob, *args: object) -> labels_run.ChunkResult:
        computed.append((job.sequence, job.camera, job.start))
        return real(job, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(labels_run, "label_chunk", counting)
    second = read_labels(run(LabelRun(dataset=root, labels=cfg)))
    assert computed == [("seq2", "cam0", 4)]  # every other chunk is taken from the first file
    assert len(second) == len(first) + 2
    cam = second[(second.sequence == "seq2") & (second.camera == "cam0")].set_index("frame")
    assert cam.loc[5, "n_good"] > 150 and cam.loc[7, "n_good"] == NO_LABEL
    fresh = run(LabelRun(dataset=root, out=tmp_path / "fresh.parquet", labels=cfg))
    assert list(second.itertuples(index=False, name=None)) == label_rows_of(fresh)


def test_unreadable_image_gets_no_label_and_so_does_its_predecessor(tmp_path: Path) -> None:
    root = write_dataset(tmp_path / "ds", frames=5)
    (root / "seq2" / "cam1" / f"{10**9 + 2 * PERIOD_NS}.png").write_bytes(b"\x89PNG\r\n\x1a\n broken")
    df = read_labels(run(LabelRun(dataset=root, labels=LabelConfig(workers=1, chunk_frames=2, progress=False))))
    cam = df[(df.sequence == "seq2") & (df.camera == "cam1")].set_index("frame")
    assert cam.loc[2, ["n_keypoints", "n_matches", "n_good"]].tolist() == [NO_LABEL] * 3
    assert cam.loc[1, "n_good"] == NO_LABEL and cam.loc[1, "n_keypoints"] > 0
    assert cam.loc[0, "n_good"] > 150 and cam.loc[3, "n_good"] > 150


def test_a_second_run_on_the_same_output_is_refused(dataset: Path, tmp_path: Path) -> None:
    import fcntl

    out = tmp_path / "l.parquet"
    parts = tmp_path / "l.parquet.parts"
    parts.mkdir()
    with open(parts / ".lock", "a") as held:
        fcntl.flock(held.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)  # what a running labeller holds
        with pytest.raises(LabelError, match="another 'mucaslam label' run"):
            run(LabelRun(dataset=dataset, out=out, labels=LabelConfig(workers=1, progress=False)))
    assert not out.exists()
