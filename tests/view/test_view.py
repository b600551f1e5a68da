"""``mucaslam view`` and ``select --rerun`` on the ``test`` render, read back with Rerun's own CLI."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from rerun_support import column_values, entity_rows, verify

pytest.importorskip("rerun", reason="extra 'rerun' (rerun-sdk) not installed")

from mucaslam.core.choices import read_choices
from mucaslam.core.errors import RecorderError
from mucaslam.core.recorder import open_recorder
from mucaslam.select.stage import SelectConfig
from mucaslam.select.stage import run as select
from mucaslam.view.stage import ViewConfig
from mucaslam.view.stage import run as view

CAMERAS = [f"cam{i}" for i in range(6)]


@pytest.fixture(scope="module")
def staged(synth_test_root: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Labels and choices of the render, and the selection's own recording (select --rerun)."""
    from mucaslam.labels import LabelConfig, LabelRun
    from mucaslam.labels import run as label

    tmp = tmp_path_factory.mktemp("view")
    labels = label(LabelRun(dataset=synth_test_root, out=tmp / "labels.parquet",
                            labels=LabelConfig(workers=2, progress=False)))
    choices = select(SelectConfig(dataset=synth_test_root, out=tmp / "choices.parquet", stream=False,
                                  rerun=str(tmp / "select.rrd")))
    return {"labels": labels, "choices": choices, "select_rrd": tmp / "select.rrd", "tmp": tmp}


def test_view_recording_has_every_camera_the_scores_and_the_choice(synth_test_root: Path,
                                                                    staged: dict[str, Path]) -> None:
    out = staged["tmp"] / "view.rrd"
    config = ViewConfig(dataset=synth_test_root, out=out, choices=staged["choices"], labels=staged["labels"])
    assert view(config) == out
    verify(out)
    rows = entity_rows(out)
    df, _ = read_choices(staged["choices"])
    for seq, part in df.groupby("sequence"):
        n_sets = part["index"].nunique()
        for cam in CAMERAS:
            present = part[(part["camera"] == cam) & part["present"]]
            assert rows[f"/{seq}/cameras/{cam}/image"] == len(present), (seq, cam)
            finite = sum(math.isfinite(s) for s in present["score"])
            assert rows[f"/{seq}/scores/{cam}"] == finite + 1, (seq, cam)  # + the static series style
            assert rows[f"/{seq}/good_features/{cam}"] >= 2
            assert rows[f"/{seq}/world/body/{cam}"] >= 2  # pose on the body + frustum
        assert rows[f"/{seq}/choice"] == n_sets
        assert rows[f"/{seq}/world/ground_truth"] == 1
        assert rows[f"/{seq}/world/body"] == n_sets
    # the logged choice is the choices file's, frame set by frame set
    seq1 = df[(df["sequence"] == "seq1") & df["chosen"]].sort_values("timestamp_ns")
    logged = [text.strip("[]") for _, text in column_values(out, "/seq1/choice", "TextLog:text")]
    assert logged == list(seq1["camera"])
    # a second run with the same inputs is skipped (stamped), the file is untouched
    before = out.stat().st_mtime_ns
    assert view(config) == out
    assert out.stat().st_mtime_ns == before


def test_select_records_the_same_entities_as_view(synth_test_root: Path, staged: dict[str, Path]) -> None:
    live = staged["select_rrd"]
    verify(live)
    offline = staged["tmp"] / "offline.rrd"
    view(ViewConfig(dataset=synth_test_root, out=offline, choices=staged["choices"]))

    def data_entities(path: Path) -> set[str]:
        return {e for e in entity_rows(path) if e.startswith("/seq")}

    assert data_entities(live) == data_entities(offline)
    assert "/seq2/cameras/cam5/image" in data_entities(live)


def test_slam_folder_trajectories_are_logged(synth_test_root: Path, tmp_path: Path) -> None:
    import json

    from mucaslam.core.poses import read_tum, write_tum

    stamps, poses = read_tum(synth_test_root / "seq1" / "groundtruth_body.txt")
    stream = tmp_path / "slam" / "selected"
    stream.mkdir(parents=True)
    (stream / "summary.json").write_text(json.dumps({"config": {"sequence": "seq1"}}))
    lines = ["index,timestamp_ns,camera,instance,state,n_tracked,wall_ms,map_changed,x,y,z,qx,qy,qz,qw"]
    for k, (t, T) in enumerate(zip(stamps[:5], poses[:5], strict=True)):
        lines.append(f"{k},{t},cam0,cam0,OK,100,1.0,0,{T[0, 3]},{T[1, 3]},{T[2, 3]},0,0,0,1")
    lines.append(f"5,{stamps[5]},cam0,cam0,LOST,0,1.0,0,,,,,,,")
    (stream / "frames_stream.csv").write_text("\n".join(lines) + "\n")
    write_tum(stream / "trajectory_body.txt", stamps, poses)
    out = tmp_path / "slam.rrd"
    view(ViewConfig(dataset=synth_test_root, out=out, slam=tmp_path / "slam", sequences=("seq1",), max_frames=3))
    rows = entity_rows(out)
    assert rows["/seq1/world/slam/selected"] == 1
    assert rows["/seq1/world/fused/selected"] == 1
    assert rows["/seq1/cameras/cam0/image"] == 3
    assert not any(e.startswith("/seq2") for e in rows)


def test_bad_targets_name_what_to_give(synth_test_root: Path, tmp_path: Path) -> None:
    with pytest.raises(RecorderError, match=r"FILE\.rrd"):
        open_recorder(tmp_path / "out.txt", ["seq1"], CAMERAS)
    with pytest.raises(RecorderError, match="no output"):
        view(ViewConfig(dataset=synth_test_root))
    with pytest.raises(RecorderError, match="choose one"):
        view(ViewConfig(dataset=synth_test_root, spawn=True, serve=True))


def test_cli_view_writes_a_recording(synth_test_root: Path, tmp_path: Path) -> None:
    from mucaslam.cli.main import main

    out = tmp_path / "cli.rrd"
    assert main(["view", str(synth_test_root), "--sequences", "seq3", "--max-frames", "2", "-o", str(out)]) == 0
    verify(out)
    assert entity_rows(out)["/seq3/cameras/cam1/image"] == 2
