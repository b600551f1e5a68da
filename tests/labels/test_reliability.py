"""Labels that must not go stale: content-keyed reuse and resume, a dead worker, malformed labels files,
frames of different sizes within a camera."""

from __future__ import annotations

import json
import logging
import multiprocessing as mp
import os
import signal
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from label_frames import PERIOD_NS, crop, write_dataset
from label_frames import label_rows_of as _rows
from mucaslam.core.config import to_jsonable
from mucaslam.core.errors import LabelError, MucaslamError
from mucaslam.labels import NO_LABEL, LabelConfig, read_frame_table, read_labels, read_labels_table
from mucaslam.labels import chunks as labels_chunks
from mucaslam.labels.stage import LabelRun, run
from mucaslam.labels.table import CONFIG_KEY

CFG = LabelConfig(workers=1, chunk_frames=4, progress=False)


def _frame(root: Path, seq: str, cam: str, k: int) -> Path:
    return root / seq / cam / f"{10**9 + k * PERIOD_NS}.png"


def _replace_keeping_mtime(path: Path, img: np.ndarray) -> None:
    """New pixels under the same name and modification time (what a re-export with preserved times does)."""
    st = path.stat()
    cv2.imwrite(str(path), img)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))


def _counting(monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, str, int]]:
    real = labels_chunks.label_chunk
    computed: list[tuple[str, str, int]] = []

    def counting(job: labels_chunks.ChunkJob, *args: object) -> labels_chunks.ChunkResult:
        computed.append((job.sequence, job.camera, job.start))
        return real(job, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(labels_chunks, "label_chunk", counting)
    return computed


def test_unchanged_rerun_is_a_checked_skip(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                           caplog: pytest.LogCaptureFixture) -> None:
    root = write_dataset(tmp_path / "ds", frames=6)
    out = run(LabelRun(dataset=root, labels=CFG))
    assert Path(str(out) + ".stamp.json").is_file()
    mtime = out.stat().st_mtime_ns
    computed = _counting(monkeypatch)
    with caplog.at_level(logging.INFO, logger="mucaslam.labels"):
        run(LabelRun(dataset=root, labels=CFG))
    assert computed == [] and out.stat().st_mtime_ns == mtime
    assert "frames unchanged (content checked)" in caplog.text


def test_replaced_pixels_are_relabelled_even_with_the_same_name_and_mtime(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = write_dataset(tmp_path / "ds", frames=6)
    first = read_labels(run(LabelRun(dataset=root, labels=CFG)))
    before = first[(first.sequence == "seq2") & (first.camera == "cam0")].set_index("frame")
    assert before.loc[1, "n_good"] > 150
    _replace_keeping_mtime(_frame(root, "seq2", "cam0", 2), np.full((180, 240), 90, np.uint8))
    computed = _counting(monkeypatch)
    second = read_labels(run(LabelRun(dataset=root, labels=CFG)))
    assert computed == [("seq2", "cam0", 0)]  # the chunk holding the frame (and its predecessor)
    after = second[(second.sequence == "seq2") & (second.camera == "cam0")].set_index("frame")
    assert after.loc[1, "n_good"] == 0 and after.loc[2, "n_keypoints"] == 0
    fresh = run(LabelRun(dataset=root, out=tmp_path / "fresh.parquet", labels=CFG))
    assert list(second.itertuples(index=False, name=None)) == _rows(fresh)


def test_a_replaced_successor_frame_relabels_the_chunk_before_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = write_dataset(tmp_path / "ds", frames=6)
    run(LabelRun(dataset=root, labels=CFG))
    _replace_keeping_mtime(_frame(root, "seq2", "cam1", 4), np.full((180, 240), 90, np.uint8))
    computed = _counting(monkeypatch)
    df = read_labels(run(LabelRun(dataset=root, labels=CFG)))
    assert sorted(computed) == [("seq2", "cam1", 0), ("seq2", "cam1", 4)]  # frame 3 pairs with frame 4
    cam = df[(df.sequence == "seq2") & (df.camera == "cam1")].set_index("frame")
    assert cam.loc[3, "n_good"] == 0


def test_part_files_of_an_interrupted_run_are_reused_only_for_unchanged_frames(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = write_dataset(tmp_path / "ds", frames=6)
    out = tmp_path / "l.parquet"
    real = labels_chunks.label_chunk
    calls: list[tuple[str, str, int]] = []

    def failing(job: labels_chunks.ChunkJob, *args: object) -> labels_chunks.ChunkResult:
        if len(calls) == 3:
            raise RuntimeError("simulated crash")
        calls.append((job.sequence, job.camera, job.start))
        return real(job, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(labels_chunks, "label_chunk", failing)
    with pytest.raises(RuntimeError, match="simulated"):
        run(LabelRun(dataset=root, out=out, labels=CFG))
    seq, cam, start = calls[0]
    _replace_keeping_mtime(_frame(root, seq, cam, start + 1), np.full((180, 240), 90, np.uint8))
    monkeypatch.setattr(labels_chunks, "label_chunk", real)
    computed = _counting(monkeypatch)
    run(LabelRun(dataset=root, out=out, labels=CFG))
    assert (seq, cam, start) in computed and not set(calls[1:]) & set(computed)
    assert _rows(out) == _rows(run(LabelRun(dataset=root, out=tmp_path / "fresh.parquet", labels=CFG)))


def test_a_worker_killed_mid_chunk_is_one_line_error_and_the_rerun_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = write_dataset(tmp_path / "ds", frames=6)
    reference = _rows(run(LabelRun(dataset=root, out=tmp_path / "ref.parquet", labels=CFG)))
    parent = os.getpid()
    real_extract = labels_chunks.extract
    marker = tmp_path / "killed-once"

    def dying(img: np.ndarray, config: LabelConfig) -> object:
        if os.getpid() != parent and not marker.exists():
            marker.touch()
            os.kill(os.getpid(), signal.SIGKILL)  # what the OOM killer does to one pool process
        return real_extract(img, config)

    # Forked workers inherit the patched extract (forkserver workers would start from a clean import).
    fork = mp.get_context("fork")
    monkeypatch.setattr(labels_chunks.mp, "get_context", lambda method=None: fork)
    monkeypatch.setattr(labels_chunks, "extract", dying)
    out = tmp_path / "l.parquet"
    cfg = LabelConfig(workers=2, chunk_frames=4, progress=False)
    with pytest.raises(LabelError, match=r"worker process died.*rerun") as err:
        run(LabelRun(dataset=root, out=out, labels=cfg))
    assert "\n" not in str(err.value)
    assert not out.exists()
    run(LabelRun(dataset=root, out=out, labels=cfg))
    assert _rows(out) == reference


def _write_rows(path: Path, table: pa.Table) -> Path:
    meta = {CONFIG_KEY: json.dumps(to_jsonable(LabelConfig())).encode()}
    pq.write_table(table.replace_schema_metadata(meta), path)
    return path


def _table(n_good: list[object], frames: list[int] | None = None) -> pa.Table:
    n = len(n_good)
    frames = list(range(n)) if frames is None else frames
    return pa.table({
        "sequence": ["s"] * n, "camera": ["c"] * n, "frame": frames, "timestamp_ns": [10 + f for f in frames],
        "n_keypoints": [500] * n, "n_matches": [400] * n, "n_good": n_good,
    })


def test_n_good_stored_as_strings_is_one_line_error_naming_column_and_file(tmp_path: Path) -> None:
    path = _write_rows(tmp_path / "l.parquet", _table(["400", "380"]))
    for reader in (read_labels_table, read_frame_table):
        with pytest.raises(MucaslamError, match=r"l\.parquet: column 'n_good' holds string"):
            reader(path)


def test_duplicated_rows_are_dropped_with_a_warning_and_conflicting_ones_refused(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = _write_rows(tmp_path / "dup.parquet", _table([400, 380, 380, 370], frames=[0, 1, 1, 2]))
    with caplog.at_level(logging.WARNING):
        table = read_frame_table(path)
    assert len(table) == 3 and table.n_good.tolist() == [400, 380, 370]
    assert "1 duplicated row" in caplog.text and "dup.parquet" in caplog.text
    bad = _write_rows(tmp_path / "bad.parquet", _table([400, 380, 10, 370], frames=[0, 1, 1, 2]))
    with pytest.raises(LabelError, match=r"bad\.parquet.*s/c frame 1.*different counts"):
        read_labels_table(bad)


def test_frames_of_different_sizes_in_one_camera_are_not_paired(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    root = write_dataset(tmp_path / "ds", frames=5)
    odd = _frame(root, "seq2", "cam0", 2)
    cv2.imwrite(str(odd), cv2.resize(crop(20 + 6 + 400), (200, 150)))
    with caplog.at_level(logging.WARNING):
        df = read_labels(run(LabelRun(dataset=root, labels=CFG)))
    cam = df[(df.sequence == "seq2") & (df.camera == "cam0")].set_index("frame")
    assert cam.loc[1, "n_good"] == NO_LABEL and cam.loc[2, "n_good"] == NO_LABEL
    assert cam.loc[2, "n_keypoints"] > 0 and cam.loc[0, "n_good"] > 150 and cam.loc[3, "n_good"] > 150
    assert "seq2/cam0" in caplog.text and odd.name in caplog.text and "240x180" in caplog.text


def test_a_frame_too_small_for_orb_is_counted_not_a_traceback(tmp_path: Path,
                                                              caplog: pytest.LogCaptureFixture) -> None:
    from mucaslam.labels.orb import MIN_FRAME_SIDE, extract

    for side in (1, 2, MIN_FRAME_SIDE - 1):
        assert len(extract(np.full((side, side), 128, np.uint8), CFG)) == 0
    root = write_dataset(tmp_path / "ds", frames=5)
    tiny = _frame(root, "seq1", "cam0", 2)
    cv2.imwrite(str(tiny), np.full((1, 1), 128, np.uint8))
    with caplog.at_level(logging.WARNING):
        df = read_labels(run(LabelRun(dataset=root, labels=CFG)))
    cam = df[(df.sequence == "seq1") & (df.camera == "cam0")].set_index("frame")
    assert cam.loc[2, "n_good"] == NO_LABEL and cam.loc[1, "n_good"] == NO_LABEL and cam.loc[3, "n_good"] > 150
    assert tiny.name in caplog.text and "1x1" in caplog.text
