"""experiments/fusion_tune.py: variants over FusionConfig fields, and the cells as one results-page table."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from mucaslam.fusion import FusionConfig


def test_a_variant_replaces_the_named_fields_with_their_types(script: Callable[[str], ModuleType]) -> None:
    tune = script("fusion_tune")
    name, config = tune.parse_variant("tight:slam_rot_rad=0.002,gate=false,gate_passes=1")
    assert name == "tight"
    assert config == FusionConfig(slam_rot_rad=0.002, gate=False, gate_passes=1)
    with pytest.raises(SystemExit, match="'slam_rot' is not a FusionConfig field"):
        tune.parse_variant("bad:slam_rot=1")


def test_the_table_names_what_each_variant_changed_and_its_worst_ratio(script: Callable[[str], ModuleType],
                                                                      tmp_path: Path) -> None:
    tune = script("fusion_tune")
    variants = {"defaults": FusionConfig(), "previous": FusionConfig(slam_rot_rad=0.002)}
    cells = [{"stream": s, "variant": v, "odometry_ate_m": 0.2, "ate_m": 0.2 * r, "ratio": r, "constrained": 0.5,
              "dropped": 1, "segments": 4} for s, v, r in
             [("a", "defaults", 0.98), ("a", "previous", 1.3), ("b", "defaults", 1.02), ("b", "previous", 0.9)]]
    page = tmp_path / "tuning.json"
    args = argparse.Namespace(json=page, title=None, command="python experiments/fusion_tune.py ...",
                              date="2026-12-22", machine="test", note=["tuning renders only"])
    tune.write_table(args, variants, cells)
    table = json.loads(page.read_text())["tables"][0]
    assert table["title"] == tune.TITLE and len(table["rows"]) == 4
    assert table["rows"][1] == ["a", "previous", "0.200", "0.260", "1.30", "50 %", "1 of 4"]
    assert table["notes"][0] == "tuning renders only"
    assert "defaults (the defaults): worst 1.02 x odometry, mean 1.00 x over 2 streams." in table["notes"]
    assert "previous (slam_rot_rad=0.002): worst 1.30 x odometry, mean 1.10 x over 2 streams." in table["notes"]
    tune.write_table(args, variants, cells[:2])  # the same title again: replaced, not appended
    assert len(json.loads(page.read_text())["tables"]) == 1


def test_the_live_path_is_judged_on_the_poses_it_publishes(script: Callable[[str], ModuleType]) -> None:
    pytest.importorskip("gtsam", reason="gtsam extra not installed")
    from mucaslam.core.rig import default_rig
    from mucaslam.fusion import Observation
    from odometry_sim import legged_route, simulate_odometry

    tune = script("fusion_tune")
    gt = legged_route(240, 60, turn_speed=0.03)
    T_bc = default_rig().camera("cam0").pose
    observations = []
    for T in gt:
        pose = T @ T_bc
        pose[:3, 3] *= 0.4  # an exact map at its own scale
        observations.append([Observation("s/cam0:0", "cam0", pose, 300)])
    data = {"stamps": np.arange(len(gt), dtype=np.int64) * 50_000_000, "odometry": simulate_odometry(gt, seed=3),
            "observations": observations, "gt": gt, "ok": np.ones(len(gt), dtype=bool),
            "T_body_cam": {c.name: c.pose for c in default_rig().cameras}}
    live = tune.fuse_and_judge(data, FusionConfig(slam_rot_rad=0.002), live=True)
    batch = tune.fuse_and_judge(data, FusionConfig(slam_rot_rad=0.002))
    assert live["segments"] > 0 and live["dropped"] == 0  # windows of the live gate: all admitted
    assert 0 < live["constrained"] <= 1 and live["ate_m"] > 0 and batch["segments"] == 1
