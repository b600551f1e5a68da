"""The ``mucaslam`` command: inspect on a real 6-camera bag, one-line errors, --help on every verb."""

from __future__ import annotations

import importlib
from pathlib import Path

import cv2
import pytest

from mucaslam.cli.main import COMMANDS, main
from rosbag_writer import six_cameras, write_bag


def test_inspect_six_camera_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_bag(tmp_path / "six.bag", "ros1", six_cameras(), n_frames=12)
    sheet = tmp_path / "sheet.png"
    assert main(["inspect", str(bag), "--sheet", str(sheet)]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "6 cameras: cam0, cam1, cam2, cam3, cam4, cam5"
    assert "sequence six: 12 synchronised frame sets" in out
    assert "cam2: 11 frames, 20.00 Hz" in out and "cam2: 1 gaps, 0 frames in no set" in out
    assert "12 frame sets (11 complete)" in out and "max 5.50 ms" in out
    img = cv2.imread(str(sheet))
    assert img is not None and img.shape == (6 * 150, 8 * 200, 3)  # one row per camera, 64x48 -> 200x150 tiles


def test_inspect_with_topics_and_sync_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_bag(tmp_path / "six_mcap", "mcap", six_cameras(), n_frames=6)
    args = ["inspect", str(bag), "--sheet", "none", "--topics", "a=/cam0/image_raw", "b=/cam2/image_raw",
            "--mode", "reference", "--reference", "b"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert out.startswith("2 cameras: a, b") and "5 synchronised frame sets" in out
    assert not (Path.cwd() / "none").exists()


def test_errors_are_one_line_and_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", str(tmp_path / "missing.bag")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"mucaslam: error: {tmp_path / 'missing.bag'} does not exist"]
    bag = write_bag(tmp_path / "two.bag", "ros1", six_cameras()[:2], n_frames=2)
    assert main(["inspect", str(bag), "--topics", "cam0=/nope"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "topic /nope (camera cam0) is not in the bag" in err[0]
    assert main(["convert", str(bag), str(tmp_path / "o"), "--topics", "broken"]) == 1
    assert "is not CAMERA=TOPIC" in capsys.readouterr().err


@pytest.mark.parametrize("verb", sorted(COMMANDS))
def test_help_on_every_verb(verb: str, capsys: pytest.CaptureFixture[str]) -> None:
    importlib.import_module(COMMANDS[verb][0])  # a missing verb module fails here, it is never skipped
    with pytest.raises(SystemExit) as exit_info:
        main([verb, "--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: mucaslam {verb}") and COMMANDS[verb][1] in " ".join(out.split())


def test_inspect_prints_what_the_reader_repaired(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from rosbag_writer import CamSpec

    bag = write_bag(tmp_path / "messy.bag", "ros1", [CamSpec("cam0"), CamSpec("cam1")], n_frames=5,
                    duplicate=("cam1", 2))
    assert main(["inspect", str(bag), "--sheet", "none"]) == 0
    out = capsys.readouterr().out
    assert "warning: /cam1/image_raw: 1 message(s) repeat an earlier header stamp and were dropped" in out


def test_os_errors_are_one_line_with_exit_code_1(monkeypatch, capsys):
    import mucaslam.cli.train_features as train_features
    from mucaslam.cli.main import main

    def denied(config):
        raise PermissionError(13, "Permission denied", str(config.out))

    monkeypatch.setattr(train_features, "run", denied)  # the verb module calls the stage's run
    assert main(["train-features", "data/x", "--out", "/root/locked"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Permission denied" in err[0] and "/root/locked" in err[0]


def test_every_verb_module_is_in_the_cli_package() -> None:
    """Verb modules live in mucaslam.cli and only parse and call: each one has add_cli and cli."""
    for verb, (module, _) in COMMANDS.items():
        assert module.startswith("mucaslam.cli."), verb
        mod = importlib.import_module(module)
        assert callable(mod.add_cli) and callable(mod.cli), verb


def _verb_parser(verb: str):
    import argparse

    from mucaslam.cli.main import build_parser

    def sub(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
        action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        return action.choices[name]

    parser = sub(build_parser([verb]), verb)
    return sub(parser, "build") if verb == "vocab" else parser


# the live nodes publish topics and write no file: the verbs without an output option
WRITING_VERBS = sorted(set(COMMANDS) - {"ros1", "ros2"})


@pytest.mark.parametrize("verb", WRITING_VERBS)
def test_every_verb_that_writes_takes_dash_o_and_dash_dash_out(verb: str) -> None:
    options = _verb_parser(verb)._option_string_actions
    assert "-o" in options and "--out" in options, verb
    assert options["-o"].dest == options["--out"].dest == "out", verb


SOURCE_VERBS = {  # verb -> arguments before the source options; the config the stage gets must carry them
    "inspect": ["inspect", "d"], "convert": ["convert", "d", "o"], "label": ["label", "d"],
    "train": ["train", "d"], "train-features": ["train-features", "d"], "fit": ["fit", "d", "-o", "m"],
    "evaluate": ["evaluate", "m", "--dataset", "d"], "bench": ["bench", "--dataset", "d"],
    "select": ["select", "d"], "view": ["view", "d", "-o", "v.rrd"], "vocab": ["vocab", "build", "d", "-o", "v.txt"],
    "slam": ["slam", "d", "-o", "s"],
}
MODULES = {"train-features": "train_features"}


@pytest.mark.parametrize("verb", sorted(SOURCE_VERBS))
def test_every_verb_that_opens_a_dataset_passes_the_source_options_to_its_stage(
    verb: str, monkeypatch: pytest.MonkeyPatch,
) -> None:
    module = importlib.import_module(f"mucaslam.cli.{MODULES.get(verb, verb)}")
    seen = []

    class Stop(Exception):
        pass

    def capture(config):
        seen.append(config)
        raise Stop

    monkeypatch.setattr(module, "run", capture)
    with pytest.raises(Stop):
        main([*SOURCE_VERBS[verb], "--topics", "a=/x", "--rig", "r.yaml", "--odometry", "o.txt"])
    config = seen[0]
    source = config.source
    assert source.topics == ("a=/x",) and source.rig == Path("r.yaml") and source.odometry == Path("o.txt"), verb
    assert config.dataset == Path("d"), verb


def test_inspect_writes_nothing_unless_asked(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_bag(tmp_path / "two.bag", "ros1", six_cameras()[:2], n_frames=4)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["inspect", str(bag)]) == 0
    assert list(work.iterdir()) == [] and "contact sheet" not in capsys.readouterr().out
    assert main(["inspect", str(bag), "-o", "sheet.png"]) == 0
    assert [p.name for p in work.iterdir()] == ["sheet.png"]


def test_python_dash_m_mucaslam_cli_runs_the_command() -> None:
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "mucaslam.cli", "--version"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0 and done.stdout.startswith("mucaslam ")
    degrade = subprocess.run([sys.executable, "-m", "mucaslam.train.degrade"], capture_output=True, text=True,
                             timeout=120)
    assert degrade.returncode == 1 and "mucaslam augment" in degrade.stderr


def test_labels_of_a_bag_are_found_where_label_wrote_them(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """One rule for every stage: `label BAG` writes BAG.labels.parquet, and `view BAG --labels` reads it."""
    from mucaslam.labels import labels_file

    bag = write_bag(tmp_path / "drive.bag", "ros1", six_cameras()[:2], n_frames=4, width=96, height=72)
    assert labels_file(bag) == tmp_path / "drive.bag.labels.parquet"
    assert labels_file(tmp_path) == tmp_path / "labels.parquet"
    assert main(["label", str(bag), "--workers", "1"]) == 0
    assert f"labels: {labels_file(bag)}" in capsys.readouterr().out
    pytest.importorskip("rerun", reason="rerun-sdk not installed")
    assert main(["view", str(bag), "--labels", "-o", str(tmp_path / "v.rrd")]) == 0, capsys.readouterr().err
    assert (tmp_path / "v.rrd").is_file()
