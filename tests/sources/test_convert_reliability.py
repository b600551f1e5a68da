"""``mucaslam convert`` into an existing output: another source is refused, the same one resumes exactly."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from kill_support import cli_running, kill_cli_part_way
from mucaslam.cli.main import main
from mucaslam.core.errors import SourceError
from mucaslam.core.outputs import LOCK_WAIT_S
from mucaslam.core.rig import default_rig
from mucaslam.sources import convert, open_dataset
from mucaslam.sources.convert import ConvertConfig
from mucaslam.sources.folder import FolderWriter
from mucaslam.sources.images import read_image

PERIOD = 50_000_000


def _source(root: Path, seed: int, n: int = 6, shift_ns: int = 0) -> Path:
    rig = default_rig(n_cameras=2, width=64, height=48)
    writer = FolderWriter(root, rig)
    rng = np.random.default_rng(seed)
    for cam in rig.names:
        for i in range(n):
            writer.write("drive", cam, 1000 + shift_ns + i * PERIOD, rng.integers(0, 256, (48, 64, 3), np.uint8))
    return root


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_another_source_into_the_same_output_is_refused(tmp_path: Path) -> None:
    a = _source(tmp_path / "a", seed=1)
    b_same_stamps = _source(tmp_path / "b", seed=2)  # the same stamps, other pixels
    b_shifted = _source(tmp_path / "c", seed=3, shift_ns=7 * PERIOD)  # would merge into the same sequence
    out = convert.run(ConvertConfig(dataset=a, out=tmp_path / "out", progress=False))
    before = _files(out)
    for other in (b_same_stamps, b_shifted):
        with pytest.raises(SourceError, match=r"already holds a conversion of another source .*choose another "
                                              r"output folder or delete"):
            convert.run(ConvertConfig(dataset=other, out=out, progress=False))
        assert _files(out) == before
    code = main(["convert", str(b_same_stamps), str(out)])
    assert code == 1 and _files(out) == before


def test_same_source_is_up_to_date_and_edited_frames_are_rewritten(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    a = _source(tmp_path / "a", seed=1)
    out = convert.run(ConvertConfig(dataset=a, out=tmp_path / "out", progress=False))
    clean = _files(out)
    with caplog.at_level(logging.INFO, logger="mucaslam"):
        convert.run(ConvertConfig(dataset=a, out=out, progress=False))
    assert "is up to date: same source content" in caplog.text and _files(out) == clean
    victim = out / "drive" / "cam1" / f"{1000 + 2 * PERIOD}.png"
    FolderWriter(out, default_rig(n_cameras=2, width=64, height=48)).write(
        "drive", "cam1", 1000 + 2 * PERIOD, np.zeros((48, 64, 3), np.uint8))
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="mucaslam"):
        convert.run(ConvertConfig(dataset=a, out=out, progress=False))
    assert "1 frame(s) already in" in caplog.text and "rewritten" in caplog.text
    assert _files(out) == clean and read_image(victim).any()


def test_a_folder_no_record_vouches_for_is_checked_frame_by_frame(tmp_path: Path) -> None:
    a = _source(tmp_path / "a", seed=1)
    foreign = _source(tmp_path / "out", seed=9)  # someone else's frames under the same names, no record
    convert.run(ConvertConfig(dataset=a, out=foreign, progress=False))
    src, dst = open_dataset(a).sequence("drive"), open_dataset(foreign).sequence("drive")
    for cam in ("cam0", "cam1"):
        for s, d in zip(src.frames(cam), dst.frames(cam), strict=True):
            np.testing.assert_array_equal(d.load(), s.load())


def test_kill_9_half_way_then_rerun_is_bit_identical(tmp_path: Path) -> None:
    a = _source(tmp_path / "a", seed=1, n=30)
    reference = convert.run(ConvertConfig(dataset=a, out=tmp_path / "ref", progress=False))
    out = tmp_path / "out"
    slowed = (  # every frame takes >= 0.05 s in the child, so the kill lands part-way whatever the machine load
        "from mucaslam.sources.folder import FolderWriter\nreal = FolderWriter.write\n"
        "FolderWriter.write = lambda *a: (time.sleep(0.05), real(*a))[1]"
    )
    kill_cli_part_way(slowed, ["convert", str(a), str(out)], lambda: len(list(out.glob("drive/*/*.png"))) >= 8)
    n_done = len(list(out.glob("drive/*/*.png")))
    assert 8 <= n_done < 60 and not (out / "stamp.json").exists()
    convert.run(ConvertConfig(dataset=a, out=out, progress=False))
    assert _files(out) == _files(reference)
    assert not list(out.rglob(".*.tmp")) and not (out / convert.IN_PROGRESS).exists()


@pytest.mark.parametrize("rel", ["a", "a/drive", "a/drive/cam0/sub", "."])
def test_converting_onto_or_into_the_source_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                       rel: str) -> None:
    a = _source(tmp_path / "a", seed=1, n=3)
    before = _files(a)
    assert main(["convert", str(a), str(tmp_path / rel)]) == 1
    err = capsys.readouterr().err
    assert "contains the input" in err or "lies inside the input folder" in err
    assert _files(a) == before


def test_two_converts_into_one_folder_one_writes_the_other_refuses(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    a = _source(tmp_path / "a", seed=1, n=20)
    reference = _files(convert.run(ConvertConfig(dataset=a, out=tmp_path / "ref", progress=False)))
    source = _files(a)
    out = tmp_path / "out"
    # 40 frames that take 3 lock waits in all: the second run always meets the first still writing
    slowed = ("from mucaslam.sources.folder import FolderWriter\nreal = FolderWriter.write\n"
              f"FolderWriter.write = lambda *a: (time.sleep({3 * LOCK_WAIT_S / 40}), real(*a))[1]")
    argv = ["convert", str(a), str(out)]
    with cli_running(slowed, argv, lambda: bool(list(out.glob("drive/*/*.png")))) as first:
        capsys.readouterr()
        assert main(argv) == 1
        assert f"is being written by pid {first.pid} (mucaslam convert {a} {out})" in capsys.readouterr().err
    assert _files(out) == reference and _files(a) == source
