"""The README's usage tour runs as written, in order, on small data in an empty folder.

``data/`` is the tiny ``test`` synthetic render (the tour's ``synth data/ --preset demo`` renders for minutes, so the
session's render is copied in its place), the bags are small real ROS 1 / ROS 2 bags (``tests/rosbag_writer.py``).
A few steps only have their options parsed (what ``PARSE_ONLY`` says why), and the long steps get options that make
them small (``FAST``), appended after the README's own so they win. Nothing may appear in the folder that no step
asked for.
"""

from __future__ import annotations

import re
import shlex
import shutil
import time
from pathlib import Path

import pytest

from mucaslam.cli.main import build_parser, main
from rosbag_writer import CamSpec, six_cameras, write_bag

ROOT = Path(__file__).resolve().parents[2]

PARSE_ONLY = {
    "inspect run.bag --rig": "needs a Kalibr camchain of the user's rig",
    "inspect videos/": "needs one video file per camera",
    "synth data/": "renders for minutes; the session's test render stands in for it",
    "ros1": "a live ROS 1 node",
    "slam": "ORB-SLAM3 runs take minutes (tests/slam runs them)",
    "--rerun spawn": "opens a Rerun viewer",
}
SKIPPED_OPTIONS = {"--slam": "the slam steps that write runs/slam are parse-only"}
FAST = {  # verb -> options that keep the step small
    "train": ["--epochs", "1", "--width", "32", "--height", "32", "--batch-size", "64", "--threads", "2",
              "--frame-stride", "2", "--val-stride", "2"],
    "train-features": ["--epochs", "2", "--workers", "1"],
    "fit": ["--epochs", "2", "--members", "1", "--photo-sets", "0", "--real-sets", "20", "--workers", "1"],
    "evaluate": ["--workers", "1"],
    "vocab": ["--max-descriptors", "4000", "--levels", "2"],
    "label": ["--workers", "1"],
}


def tour() -> list[str]:
    """The commands of the README's ``## Usage tour`` code block, comments dropped."""
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Usage tour\s+```bash\n(.*?)```", text, re.S)
    assert block, "README.md has no '## Usage tour' bash block"
    return [line.split(" # ")[0].strip() for line in block.group(1).splitlines() if line.strip()]


def _parse_only(argv: list[str]) -> str | None:
    """Why a step is only parsed (None: it runs). Keys are verbs, or phrases of the command line."""
    line = " ".join(argv)
    for key, why in PARSE_ONLY.items():
        if argv[0] == key or ((" " in key or key.startswith("-")) and key in line):
            return why
    return None


def _without_skipped(argv: list[str]) -> list[str]:
    """``argv`` less the options that name what a parse-only step would have written (``--slam runs/slam``)."""
    out, skip = [], False
    for token in argv:
        if skip:
            skip = False
        elif token in SKIPPED_OPTIONS:
            skip = True
        else:
            out.append(token)
    return out


def _check_parses(argv: list[str]) -> None:
    parser = build_parser(argv)
    try:
        parser.parse_args(argv)
    except SystemExit as err:  # argparse exits 2 on an unknown option or a missing argument
        raise AssertionError(f"`mucaslam {' '.join(argv)}` does not parse") from err


def _fixtures(work: Path, synth: Path) -> None:
    write_bag(work / "recording.bag", "ros1", six_cameras(), n_frames=12, width=160, height=120)
    write_bag(work / "my_robot.bag", "ros1", six_cameras(), n_frames=40, width=160, height=120)
    write_bag(work / "run.mcap", "mcap", [CamSpec("cam0"), CamSpec("cam3", "jpeg")], n_frames=6)
    shutil.copytree(synth, work / "data")


@pytest.mark.slow
def test_the_readme_tour_runs_as_written(synth_test_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("rerun", reason="rerun-sdk not installed (the tour's view step)")
    work = tmp_path / "tour"
    work.mkdir()
    _fixtures(work, synth_test_root)
    monkeypatch.chdir(work)
    before = {p.name for p in work.iterdir()}
    asked: set[str] = set()
    ran = []
    seconds: dict[str, float] = {}
    for command in tour():
        argv = shlex.split(command)[1:]
        _check_parses(argv)
        if _parse_only(argv):
            continue
        verb = argv[0]
        start = time.perf_counter()
        code = main([*_without_skipped(argv), *FAST.get(verb, [])])
        seconds[command] = time.perf_counter() - start
        out = capsys.readouterr()
        assert code == 0, f"`{command}` exited {code}: {out.err.strip()[-2000:]}"
        ran.append(verb)
        for token in argv:  # what a step names as an output or input is allowed to exist
            asked.add(Path(token).parts[0] if token and not token.startswith("-") else "")
    with capsys.disabled():  # how long each step took, for keeping the tour small
        print("".join(f"\n{t:6.1f} s  {c}" for c, t in seconds.items()))
    assert {"inspect", "convert", "label", "train", "train-features", "fit", "evaluate", "select", "vocab",
            "view"} <= set(ran), ran
    assert (work / "sheet.png").is_file() and (work / "mine" / "rig.yaml").is_file()
    assert (work / "runs" / "paper" / "eval" / "report.html").is_file()
    assert (work / "choices.parquet").is_file() and (work / "run.rrd").is_file() and (work / "data/voc.txt").is_file()
    # the stream of the selected cameras goes beside the choices file, named after it
    unasked = {p.name for p in work.iterdir()} - before - asked - {"choices_stream"}
    unasked -= {p for p in unasked if p.startswith("selected")}  # --bag-out selected.bag: one bag per sequence
    unasked -= {p for p in unasked if p.removesuffix(".stamp.json") in asked}  # an output's up-to-date stamp
    assert not unasked, f"the tour wrote files nobody asked for: {sorted(unasked)}"
