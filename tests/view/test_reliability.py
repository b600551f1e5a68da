"""Recording targets that cannot work fail before any work, and a lost viewer never costs computed outputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mucaslam.core.errors import RecorderError
from mucaslam.core.recorder import check_target
from mucaslam.core.rig import default_rig
from mucaslam.sources.folder import FolderWriter

pytest.importorskip("rerun", reason="rerun extra not installed")


def _dataset(root: Path, n: int = 4) -> Path:
    writer = FolderWriter(root, default_rig(2, width=64, height=48))
    rng = np.random.default_rng(0)
    for i in range(n):
        for cam in ("cam0", "cam1"):
            writer.write("seq1", cam, 1_700_000_000 * 10**9 + i * 50_000_000, rng.integers(0, 255, (48, 64), np.uint8))
    return root


def test_view_on_a_dataset_without_frames_is_refused_and_writes_nothing(tmp_path: Path) -> None:
    from mucaslam.view.stage import ViewConfig, run

    root = tmp_path / "empty"
    FolderWriter(root, default_rig(2, width=64, height=48))
    for cam in ("cam0", "cam1"):
        (root / "seq1" / cam).mkdir(parents=True)  # the layout, without a frame
    out = tmp_path / "v.rrd"
    with pytest.raises(RecorderError, match="holds no frame sets"):
        run(ViewConfig(dataset=root, out=out))
    assert not out.exists() and not out.with_name("v.rrd.part").exists()


def test_spawn_without_a_display_is_refused_up_front(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from mucaslam.view.stage import ViewConfig, run

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    with pytest.raises(RecorderError, match="needs a display"):
        check_target("spawn")
    check_target(tmp_path / "x.rrd")  # files need none
    with pytest.raises(RecorderError, match="needs a display"):
        run(ViewConfig(dataset=_dataset(tmp_path / "ds"), spawn=True))


def test_select_with_spawn_and_no_display_keeps_the_earlier_choices_and_stamp(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from mucaslam.select.stage import SelectConfig, run

    ds = _dataset(tmp_path / "ds")
    out = tmp_path / "c.parquet"
    run(SelectConfig(dataset=ds, out=out, stream=False))
    stamp = Path(str(out) + ".stamp.json")
    before = (out.read_bytes(), stamp.read_bytes())
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    with pytest.raises(RecorderError, match="needs a display"):
        run(SelectConfig(dataset=ds, out=out, stream=False, rerun="spawn"))
    assert (out.read_bytes(), stamp.read_bytes()) == before


def test_a_viewer_that_goes_away_loses_the_view_not_the_choices(monkeypatch: pytest.MonkeyPatch,
                                                                tmp_path: Path) -> None:
    from mucaslam.core import recorder as recorder_module
    from mucaslam.select.stage import SelectConfig, run

    class GoneStream:  # logs like the real stream; its viewer has gone by the time it flushes
        def __init__(self, real: object) -> None:
            self.real = real

        def __getattr__(self, name: str) -> object:
            return getattr(self.real, name)

        def flush(self) -> None:
            raise RuntimeError("gRPC: connection refused")

    real_open = recorder_module.open_recorder

    def open_then_lose(*args: object, **kwargs: object) -> recorder_module.Recorder:
        rec = real_open(tmp_path / "live.rrd", *args[1:], **kwargs)  # type: ignore[arg-type]
        rec.stream = GoneStream(rec.stream)
        rec._part = None  # a live viewer has no part file
        return rec

    monkeypatch.setattr(recorder_module, "open_recorder", open_then_lose)
    out = tmp_path / "c.parquet"
    run(SelectConfig(dataset=_dataset(tmp_path / "ds"), out=out, stream=False, rerun="rerun+http://127.0.0.1:1/proxy"))
    assert out.is_file() and Path(str(out) + ".stamp.json").is_file()


def test_a_view_rerun_after_the_ground_truth_changed_records_again(tmp_path: Path) -> None:
    from mucaslam.view.stage import ViewConfig, run

    root = _dataset(tmp_path / "ds")
    gt = root / "seq1" / "groundtruth_body.txt"
    gt.write_text("1700000000.0 0 0 0 0 0 0 1\n1700000000.2 1 0 0 0 0 0 1\n")
    out = tmp_path / "v.rrd"
    run(ViewConfig(dataset=root, out=out))
    stamp = Path(str(out) + ".stamp.json").read_bytes()
    run(ViewConfig(dataset=root, out=out))
    assert Path(str(out) + ".stamp.json").read_bytes() == stamp  # unchanged: up to date
    gt.write_text("1700000000.0 0 0 0 0 0 0 1\n1700000000.2 2 0 0 0 0 0 1\n")
    run(ViewConfig(dataset=root, out=out))
    assert Path(str(out) + ".stamp.json").read_bytes() != stamp  # recorded again with the new ground truth
