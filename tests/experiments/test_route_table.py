"""experiments/route_table.py: FAST-320 choices, where rows land, 6xSLAM composed from fixed cameras, the table."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest


@pytest.fixture(scope="module")
def tiny_render(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 10-frame ``test`` render of seq1 (six cameras, ground truth, wheel odometry)."""
    pytest.importorskip("moderngl", reason="synth extra renders the test data")
    from mucaslam.synth import SynthConfig
    from mucaslam.synth import run as synth
    from mucaslam.synth.presets import Preset

    out = tmp_path_factory.mktemp("route") / "data"
    synth(SynthConfig(out=out, preset=Preset.TEST, sequences=("seq1",), frames=10, workers=1, progress=False))
    return out


def test_fast_choices_pick_the_camera_with_most_corners(script: Callable[[str], ModuleType], tiny_render: Path,
                                                        tmp_path: Path) -> None:
    from mucaslam.core.choices import read_choices

    route = script("route_table")
    path = route.write_fast_choices(tiny_render, "seq1", tmp_path / "fast.parquet")
    table, meta = read_choices(path)
    assert meta["model"]["name"] == "fast-320" and len(table) == 10 * 6
    for _, group in table.groupby("timestamp_ns"):
        assert group["chosen"].sum() == 1
        best = group.loc[group["score"].idxmax()]
        assert bool(best["chosen"]) and int(best["rank"]) == 1
        assert sorted(group["rank"]) == [1, 2, 3, 4, 5, 6]


def test_every_row_lands_where_the_table_reads_it(script: Callable[[str], ModuleType], tmp_path: Path) -> None:
    from mucaslam.slam.config import SlamConfig, stream_label

    route = script("route_table")
    plan = route.rows(SlamConfig(vocab=tmp_path / "voc.txt"), tmp_path, selected_repeats=3, other_repeats=1)
    assert {r.name: r.repeats for r in plan if r.name.startswith("default")} == {
        "default selector, hysteresis + odometry": 3, "default selector, hysteresis, 1 standby + odometry": 3}
    for row in plan:
        assert route.LABELS[row.name] == (row.folder, stream_label(row.config, row.policy))
    assert set(route.LABELS) - {r.name for r in plan} == {"6xSLAM (all six cameras) + odometry"}


def _route_dataset(root: Path) -> Path:
    """rig.yaml, ground truth (body and cameras) and drifting wheel odometry of a 12 s legged drive, no images."""
    from mucaslam.core.poses import write_tum
    from mucaslam.core.rig import default_rig, save_rig
    from odometry_sim import legged_route, write_odometry

    rig = default_rig()
    save_rig(rig, root / "rig.yaml")
    gt = legged_route(240)
    stamps = 1_700_000_000_000_000_000 + np.arange(len(gt), dtype=np.int64) * 50_000_000
    seq = root / "seq1"
    seq.mkdir(parents=True)
    write_tum(seq / "groundtruth_body.txt", stamps, gt)
    for cam in rig.cameras:
        write_tum(seq / f"groundtruth_{cam.name}.txt", stamps, gt @ cam.pose)
    write_odometry(seq, seed=3)
    return root


def _perfect_fixed_runs(data: Path, rep: Path) -> None:
    """Fixed-camera run folders: cam0 and cam1 track with the true camera poses (a metric map each), the rest never."""
    from mucaslam.core.poses import read_tum
    from mucaslam.slam.evaluation import StreamRow
    from mucaslam.slam.fusion_run import write_rows
    from mucaslam.slam.worker import FrameResult

    for i in range(6):
        cam = f"cam{i}"
        stamps, poses = read_tum(data / "seq1" / f"groundtruth_{cam}.txt")
        rows = [StreamRow(cam, FrameResult(k, int(t), cam, "OK" if i < 2 else "NOT_INITIALIZED", 300,
                                           tuple(float(v) for v in p.ravel()) if i < 2 else None, 30.0))
                for k, (t, p) in enumerate(zip(stamps, poses, strict=True))]
        folder = rep / "fixed" / cam
        folder.mkdir(parents=True)
        write_rows(folder / "slam_rows.csv", {"stream": rows})
        summary = {"label": cam, "config": {"dataset": str(data), "sequence": "seq1"}, "slam_cpu_s": 10.0 + i,
                   "fusion": {"odometry": str(data / "seq1" / "odometry.txt")},
                   "streams": {"stream": {"coverage": 1.0 if i < 2 else 0.0}}}
        (folder / "summary.json").write_text(json.dumps(summary))


def test_6xslam_is_composed_from_the_six_fixed_runs(script: Callable[[str], ModuleType], tmp_path: Path) -> None:
    pytest.importorskip("gtsam", reason="gtsam extra fuses the rows")
    pytest.importorskip("evo", reason="slam extra evaluates the trajectory")
    route = script("route_table")
    data = _route_dataset(tmp_path / "data")
    rep = tmp_path / "out" / "rep0"
    assert route.compose_all(rep) is None  # no fixed runs yet
    _perfect_fixed_runs(data, rep)
    summary = json.loads(route.compose_all(rep).read_text())
    assert summary["slam_cpu_s"] == pytest.approx(sum(10.0 + i for i in range(6)))
    assert summary["any_camera_coverage"] == 1.0 and set(summary["streams"]) == {f"cam{i}" for i in range(6)}
    fusion = summary["fusion"]
    assert fusion["slam_constrained"] > 0.9
    # two metric maps: never worse than odometry alone (their scale is free, so the wheel-scale error stays)
    assert fusion["fused"]["ate_rmse_m"] <= 1.05 * fusion["odometry_alone"]["ate_rmse_m"]
    assert fusion["segments"] == 2 and fusion["gate"]["dropped"] == 0


def test_table_gives_mean_spread_and_ratio_to_odometry(script: Callable[[str], ModuleType], tmp_path: Path) -> None:
    route = script("route_table")

    def summary(ate: float, cpu: float) -> dict[str, object]:
        return {"slam_cpu_s": cpu, "streams": {"stream": {"coverage": 0.5}},
                "fusion": {"slam_constrained": 0.8, "segments": 3,
                           "fused": {"ate_rmse_m": ate, "rpe_1m_rmse_m": 0.01, "rpe_10s_rmse_m": 0.05},
                           "odometry_alone": {"ate_rmse_m": 0.4, "rpe_1m_rmse_m": 0.02, "rpe_10s_rmse_m": 0.1}}}

    found = {"default selector, hysteresis + odometry": [summary(0.1, 100.0), summary(0.2, 120.0), summary(0.3, 110.0)],
             "cam0 + odometry": [summary(0.2, 90.0)]}
    table, ates = route.table_rows(found)
    assert table[0][:4] == ["odometry alone", "deterministic", "0.400", "1.00"]
    sel = next(r for r in table if r[0].startswith("default"))
    assert sel[1] == "3" and sel[2] == "0.200 ± 0.100 (0.100–0.300)" and sel[3] == "0.50"
    assert sel[-1].startswith("110 ± 10")
    assert ates["cam0 + odometry"] == [0.2] and np.isclose(ates["odometry alone"][0], 0.4)
    assert len(table[0]) == len(route.COLUMNS) == len(sel)


def test_goal_notes_say_met_and_not_met_from_the_numbers(script: Callable[[str], ModuleType]) -> None:
    route = script("route_table")

    def summary(ate: float, cpu: float, constrained: float, coverage: float) -> dict[str, object]:
        return {"slam_cpu_s": cpu, "streams": {"stream": {"coverage": coverage}},
                "fusion": {"slam_constrained": constrained, "fused": {"ate_rmse_m": ate}}}

    selected = [summary(0.1, 100.0, 0.95, 0.9), summary(0.12, 100.0, 0.92, 0.9)]
    found = {"default selector, hysteresis + odometry": selected,
             "cam0 + odometry": [summary(0.3, 100.0, 0.5, 0.5)], "cam1 + odometry": [summary(0.2, 100.0, 0.7, 0.7)],
             "6xSLAM (all six cameras) + odometry": [summary(0.105, 600.0, 0.97, 0.99)]}
    ates = {"odometry alone": [0.4]} | {n: [float(r["fusion"]["fused"]["ate_rmse_m"]) for r in runs]  # type: ignore[index]
                                        for n, runs in found.items()}
    notes = route.goal_notes(found, ates)
    first = notes[0]
    assert "ATE 0.110 m = 0.27 x odometry alone (goal <= 0.5: **met**)" in first
    assert "0.55 x the best fixed camera, cam1 0.200 m (goal <= 0.8: **met**)" in first
    assert "at 0.17 of its SLAM CPU (goal <= 1.1 at <= 1/3: **met**)" in first
    assert "constrained by SLAM 93.5 % (goal >= 90 %: **met**)" in first
    assert "**met**; the worst repeat is cam0 + odometry at 0.75 x" in notes[1]
    assert "cam0 50 %, cam1 70 % (design: every one < 60 %: **not met**)" in notes[2]
