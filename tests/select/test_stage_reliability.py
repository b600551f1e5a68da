"""``mucaslam select`` never keeps stale choices and never succeeds while choosing nothing."""

from __future__ import annotations

import hashlib
import logging
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kill_support import kill_cli_part_way
from mucaslam.cli.main import main
from mucaslam.core.choices import read_choices
from mucaslam.core.errors import SelectorError
from mucaslam.core.rig import default_rig
from mucaslam.select.selector import MODELS_DIR
from mucaslam.select.stage import SelectConfig, run
from mucaslam.sources.folder import FolderWriter

PERIOD = 50_000_000
T0 = 1_000_000_000


def _dataset(root: Path, n: int = 6, skip: tuple[str, int] | None = None) -> Path:
    """3 cameras x ``n`` frames of 64x48 noise (cam2 dim, so it scores lowest)."""
    rig = default_rig(n_cameras=3, width=64, height=48)
    writer = FolderWriter(root, rig)
    rng = np.random.default_rng(0)
    for i in range(n):
        for c, cam in enumerate(rig.names):
            if skip == (cam, i):
                continue
            writer.write("seq1", cam, T0 + i * PERIOD, rng.integers(0, 256 if c != 2 else 40, (48, 64, 3), np.uint8))
    return root


def _model_copy(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for suffix in (".onnx", ".safetensors", ".json"):
        shutil.copyfile(MODELS_DIR / f"default{suffix}", folder / f"m{suffix}")
    return folder / "m.onnx"


def _edit_weights(path: Path, name: str, change: object) -> None:
    """Apply ``change`` to tensor ``name`` of every ensemble member (``None``: remove it)."""
    from safetensors.numpy import load_file, save_file

    state = dict(load_file(str(path)))
    for key in [k for k in state if k == name or k.endswith("." + name)]:
        state[key] = change(state[key]) if callable(change) else change
    save_file({k: np.ascontiguousarray(v) for k, v in state.items() if v is not None}, str(path))


def _frame(root: Path, cam: str, i: int) -> Path:
    return root / "seq1" / cam / f"{T0 + i * PERIOD}.png"


def test_deleted_and_blanked_frames_are_selected_again(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    ds = _dataset(tmp_path / "ds")
    out = tmp_path / "c.parquet"
    cfg = SelectConfig(dataset=ds, out=out)
    run(cfg)
    df, _ = read_choices(out)
    best = df[df.chosen].set_index("index").camera
    assert df.present.all()
    _frame(ds, "cam0", 1).unlink()
    blank_cam = str(best.loc[3])
    FolderWriter(ds, default_rig(n_cameras=3, width=64, height=48)).write(
        "seq1", blank_cam, T0 + 3 * PERIOD, np.zeros((48, 64, 3), np.uint8))
    with caplog.at_level(logging.INFO, logger="mucaslam"):
        run(cfg)
    assert "selecting again: input 'frames' changed" in caplog.text
    df, _ = read_choices(out)
    row = df[(df["index"] == 1) & (df.camera == "cam0")]
    assert not row.present.any() and not row.chosen.any()
    assert not df[(df["index"] == 3) & (df.camera == blank_cam)].chosen.any()
    lines = (tmp_path / "c_stream" / "seq1" / "selected.csv").read_text().splitlines()[1:]
    assert [ln.split(",")[1] for ln in lines] == df[df.chosen].sort_values("index").camera.tolist()


def test_the_file_that_runs_is_the_one_checked_and_recorded(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    ds = _dataset(tmp_path / "ds")
    model = _model_copy(tmp_path / "model")
    model.write_bytes(b"not an onnx file")  # garbage .onnx beside a valid .safetensors: numpy runs the latter
    out = tmp_path / "c.parquet"
    cfg = SelectConfig(dataset=ds, out=out, model=model)
    with caplog.at_level(logging.INFO, logger="mucaslam"):
        run(cfg)
    weights = model.with_suffix(".safetensors")
    assert f"scoring with {weights} (numpy backend" in caplog.text and f"{model} itself does not run" in caplog.text
    _, meta = read_choices(out)
    assert meta["model"]["path"] == str(weights)
    assert meta["model"]["sha256"] == hashlib.sha256(weights.read_bytes()).hexdigest()
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="mucaslam"):
        run(cfg)
    assert "is up to date: the frames and rig of seq1, the model" in caplog.text
    before = read_choices(out)[0].score.to_numpy()
    _edit_weights(weights, "prior_shift", lambda v: v + 1.0)  # retrained weights, same .onnx
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="mucaslam"):
        run(cfg)
    assert "input 'model' changed" in caplog.text
    after, meta = read_choices(out)
    np.testing.assert_allclose(after.score.to_numpy(), before + 1.0, rtol=1e-5)
    assert meta["model"]["sha256"] == hashlib.sha256(weights.read_bytes()).hexdigest()


def test_a_changed_choice_rewrites_the_bag(tmp_path: Path) -> None:
    pytest.importorskip("rosbags", reason="needs the ros extra")
    ds = _dataset(tmp_path / "ds")
    bag = tmp_path / "sel.bag"
    cfg = SelectConfig(dataset=ds, out=tmp_path / "c.parquet", bag_out=bag)
    run(cfg)
    first = bag.read_bytes()
    FolderWriter(ds, default_rig(n_cameras=3, width=64, height=48)).write(
        "seq1", "cam0", T0 + 2 * PERIOD, np.zeros((48, 64, 3), np.uint8))
    run(cfg)
    fresh = SelectConfig(dataset=ds, out=tmp_path / "fresh" / "c.parquet", bag_out=tmp_path / "fresh" / "sel.bag")
    run(fresh)
    assert bag.read_bytes() != first and bag.read_bytes() == (tmp_path / "fresh" / "sel.bag").read_bytes()
    bag.unlink()  # a deleted output is noticed too
    run(cfg)
    assert bag.read_bytes() == (tmp_path / "fresh" / "sel.bag").read_bytes()


def test_a_nan_model_is_a_model_error_naming_model_and_camera(tmp_path: Path) -> None:
    ds = _dataset(tmp_path / "ds")
    model = _model_copy(tmp_path / "model")
    _edit_weights(model.with_suffix(".safetensors"), "mean", lambda v: np.full_like(v, np.nan))
    with pytest.raises(SelectorError, match=r"m\.safetensors .*non-finite score \(nan\) for camera cam0, cam1, cam2"):
        run(SelectConfig(dataset=ds, out=tmp_path / "c.parquet", model=model))
    assert not (tmp_path / "c.parquet").exists()


def test_select_refuses_to_succeed_while_choosing_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ds = _dataset(tmp_path / "ds", n=3)
    out = str(tmp_path / "c.parquet")
    assert main(["select", str(ds), "-o", out, "--stale-ms", "-1"]) == 1
    assert "--stale-ms must be a finite number >= 0" in capsys.readouterr().err
    for png in ds.rglob("*.png"):
        png.write_bytes(b"garbage")
    assert main(["select", str(ds), "-o", out]) == 1
    assert "no camera chosen in any of 3 frame sets (9 undecodable" in capsys.readouterr().err
    empty = tmp_path / "empty"
    FolderWriter(empty, default_rig(n_cameras=2, width=64, height=48))
    for cam in ("cam0", "cam1"):
        (empty / "seq" / cam).mkdir(parents=True)
    assert main(["select", str(empty), "-o", out]) == 1
    assert "hold no frame sets; nothing to select from" in capsys.readouterr().err
    assert not Path(out).exists()


def test_outputs_are_checked_before_any_frame_is_scored(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ds = _dataset(tmp_path / "ds", n=3)
    existing = tmp_path / "existing"
    existing.mkdir()
    assert main(["select", str(ds), "-o", str(existing)]) == 1
    assert f"output {existing} is a folder" in capsys.readouterr().err
    assert not (tmp_path / "existing_stream").exists()  # nothing was written: no work was done
    (tmp_path / "afile").write_text("x")
    assert main(["select", str(ds), "-o", str(tmp_path / "c.parquet"), "--stream-dir", str(tmp_path / "afile")]) == 1
    assert "is a file" in capsys.readouterr().err


def test_source_and_sync_options_are_taken_and_recorded(tmp_path: Path) -> None:
    ds = _dataset(tmp_path / "ds", skip=("cam1", 2))
    out = tmp_path / "c.parquet"
    assert main(["select", str(ds), "-o", str(out), "--no-stream", "--min-cameras", "3",
                 "--rig", str(ds / "rig.yaml")]) == 0
    df, meta = read_choices(out)
    assert sorted(set(df["timestamp_ns"])) == [T0 + i * PERIOD for i in (0, 1, 3, 4, 5)]  # the gap set dropped
    assert meta["config"]["sync"]["min_cameras"] == 3 and meta["config"]["source"]["rig"] == str(ds / "rig.yaml")


def test_stale_bag_temps_of_a_killed_run_are_removed(tmp_path: Path) -> None:
    pytest.importorskip("rosbags", reason="needs the ros extra")
    ds = _dataset(tmp_path / "ds", n=3)
    dead = int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                              text=True).stdout)
    stale = tmp_path / f".sel.bag.{dead}.0badf00d.tmp"
    (stale / "sel.bag").parent.mkdir()
    (stale / "sel.bag").write_bytes(b"half a bag")
    run(SelectConfig(dataset=ds, out=tmp_path / "c.parquet", bag_out=tmp_path / "sel.bag"))
    assert not stale.exists() and (tmp_path / "sel.bag").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_kill_9_part_way_then_rerun_is_bit_identical(tmp_path: Path) -> None:
    bag_extra = pytest.importorskip("rosbags", reason="needs the ros extra") is not None
    ds = _dataset(tmp_path / "ds", n=30)
    args = ["--bag-out", "{out}/sel.bag"] if bag_extra else []

    def argv(folder: Path) -> list[str]:
        return ["select", str(ds), "-o", str(folder / "c.parquet"), *[a.format(out=folder) for a in args]]

    out = tmp_path / "run"
    source = _tree(ds)
    assert main(argv(out)) == 0  # the clean run, into the same paths (the config and the stamp name them)
    reference = _tree(out)
    shutil.rmtree(out)
    slowed = (  # every frame set takes >= 0.05 s in the child, so the kill lands part-way whatever the load
        "from mucaslam.select.selector import Selector\nreal = Selector.choose\n"
        "Selector.choose = lambda self, *a, **k: (time.sleep(0.05), real(self, *a, **k))[1]"
    )
    kill_cli_part_way(slowed, argv(out), lambda: len(list(out.glob("c_stream/seq1/selected/*.png"))) >= 5)
    assert not (out / "c.parquet").exists() and 5 <= len(list(out.glob("c_stream/seq1/selected/*.png"))) < 30
    assert main(argv(out)) == 0
    assert _tree(out) == reference
    assert _tree(ds) == source  # the killed run never reached the source frames


def test_live_selectors_treat_a_nan_score_as_an_absent_camera(tmp_path: Path) -> None:
    """The ROS node builds its Selector with non_finite=absent: one set leaves that camera out, no error."""
    from mucaslam.select.selector import NonFinite, Selector, SelectorConfig

    model = _model_copy(tmp_path / "model")
    _edit_weights(model.with_suffix(".safetensors"), "mean", lambda v: np.full_like(v, np.nan))
    frames = {c: np.full((48, 64), 40 * k, np.uint8) for k, c in enumerate(("cam0", "cam1"))}
    with pytest.raises(SelectorError, match="non-finite"):
        Selector.load(model).choose(frames)
    live = Selector.load(model, config=SelectorConfig(non_finite=NonFinite.ABSENT))
    choice = live.choose(frames)
    assert choice.chosen == () and all(np.isnan(s.score) for s in choice.scores)
