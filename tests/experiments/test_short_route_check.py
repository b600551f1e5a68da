"""experiments/short_route_check.py: one row per run from the fused blocks of its five fusion variants."""

from __future__ import annotations

from collections.abc import Callable
from types import ModuleType


def test_row_gives_each_variant_as_a_ratio_of_odometry(script: Callable[[str], ModuleType]) -> None:
    check = script("short_route_check")
    gate = {"dropped": 2, "down_weighted": 1, "segments": [{}, {}, {}, {}]}
    blocks = {
        "before": {"fused": {"ate_rmse_m": 0.08}, "odometry_alone": {"ate_rmse_m": 0.04}},
        "no gate": {"fused": {"ate_rmse_m": 0.05}, "odometry_alone": {"ate_rmse_m": 0.04}},
        "SLAM translation 0.01": {"fused": {"ate_rmse_m": 0.042}, "odometry_alone": {"ate_rmse_m": 0.04}},
        "one-step gap sigma": {"fused": {"ate_rmse_m": 0.044}, "odometry_alone": {"ate_rmse_m": 0.04}},
        "defaults": {"fused": {"ate_rmse_m": 0.038}, "odometry_alone": {"ate_rmse_m": 0.04}, "slam_constrained": 0.5,
                     "gate": gate},
    }
    assert check.row("s23_n240", blocks) == ["s23_n240", "0.0400", "0.0800 (2.00)", "0.0500 (1.25)",
                                             "0.0420 (1.05)", "0.0440 (1.10)", "0.0380 (0.95)", "50 %",
                                             "2 / 1 of 4"]
    assert len(check.COLUMNS) == 9 and not check.VARIANTS["before"].gate and check.VARIANTS["defaults"].gate
    # the older columns pin the SLAM translation floor they were measured with, whatever today's default is
    assert all(check.VARIANTS[v].slam_trans_m == 0.01 for v in ("before", "no gate", "SLAM translation 0.01"))
    assert check.VARIANTS["no gate"].slam_rot_rad == 0.002
    # and the gap sigma: one step's in every column but the defaults
    assert [v for v, c in check.VARIANTS.items() if c.slam_span_sqrt] == ["defaults"]
    assert check.VARIANTS["one-step gap sigma"].slam_trans_m == 0.05
