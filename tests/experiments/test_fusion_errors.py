"""experiments/fusion_errors.py: relative errors of a map and of the odometry over frame-set pairs, against truth."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from mucaslam.fusion import Observation
from odometry_sim import yaw_pose


def _drive(n: int = 120) -> dict:
    """An arc driven for ``n`` frame sets; the odometry's yaw drifts, the map is exact up to its scale (0.5)."""
    t = np.arange(n) * 0.05
    gt = np.array([yaw_pose(0.3 * s, 2 * np.sin(0.3 * s), 2 * (1 - np.cos(0.3 * s))) for s in t])
    odo = np.array([yaw_pose(0.3 * s + 0.002 * k, *g[:2, 3]) for k, (s, g) in enumerate(zip(t, gt, strict=True))])
    front = np.eye(4)
    front[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # camera looking forward
    front[:3, 3] = [0.1, 0.0, 0.3]
    left = yaw_pose(np.pi / 2, 0.0, 0.1) @ front  # camera looking left
    rig = {"cam0": front, "cam1": left}
    observations = []
    for k, g in enumerate(gt):
        camera = "cam0" if (k // 7) % 2 == 0 else "cam1"  # one map fed two cameras: pairs across cameras too
        pose = g @ rig[camera]
        pose[:3, 3] *= 0.5  # a monocular map's scale
        observations.append([Observation("stream/0:1", camera, pose)] if k < 100 else [])  # lost after 100
    return {"odometry": odo, "gt": gt, "ok": np.ones(n, dtype=bool), "observations": observations,
            "T_body_cam": rig}


def test_an_exact_map_beats_a_drifting_odometry_in_every_pair(script: Callable[[str], ModuleType]) -> None:
    errors = script("fusion_errors").pair_errors(_drive(), 10)
    assert len(errors["rot_slam"]) == 90  # pairs (k, k + 10) with both ends in the map: k < 90
    assert np.max(errors["rot_slam"]) < 1e-5 and np.max(errors["dir_slam"]) < 1e-5  # scale-free direction
    assert np.allclose(errors["rot_odo"], np.degrees(0.002 * 10), atol=1e-6)
    assert len(errors["dir_odo"]) == len(errors["dir_slam"]) == 90  # 10 frame sets of the arc move ~0.1 m
    assert 0.05 < np.median(errors["dir_odo"]) < 5  # the drifted heading turns the camera's view of the path


def test_the_table_has_one_row_per_stream_and_separation(script: Callable[[str], ModuleType], tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    errors = script("fusion_errors")
    fusion_tune = script("fusion_tune")
    monkeypatch.setattr(fusion_tune, "load_stream", lambda stream: _drive())
    page = tmp_path / "tuning.json"
    assert errors.main(["runs/a", "--separations", "10", "200", "--json", str(page), "--date", "2026-12-22"]) == 0
    table = json.loads(page.read_text())["tables"][0]
    assert table["columns"] == errors.COLUMNS
    assert [r[:3] for r in table["rows"]] == [["runs/a", "10", "90"], ["runs/a", "200", "0"]]
    assert table["rows"][0][4] == "100 %" and table["rows"][0][5] == "90" and table["rows"][1][3] == "—"
    with pytest.raises(SystemExit):
        errors.main(["runs/a", "--separations", "0"])
