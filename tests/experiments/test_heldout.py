"""experiments/heldout.py: the shipped default against the cheap scores on degraded photos and a rendered sequence."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


def test_heldout_writes_every_check_and_scorer(
    synth_test_root: Path, script, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "heldout.json"
    argv = ["--groups", "2", "--data", str(synth_test_root), "--sequence", "seq1", "--json", str(out)]
    assert script("heldout").main(argv) == 0
    result = json.loads(out.read_text())
    assert result["config"]["groups"] == 2 and result["config"]["sequence"] == "seq1"
    checks = ["photo", "photo-unseen", "seq1 as rendered", "seq1 degraded"]
    assert [k for k in result if k != "config"] == checks
    for name in checks:
        res = result[name]
        assert res["groups"] == 2 and res["cameras"] == 6
        scorers = [k for k, v in res.items() if isinstance(v, dict)]
        assert scorers[0].startswith("model (features-mlp") and "random" in scorers and "FAST count 320 px" in scorers
        for st in (res[s] for s in scorers):
            assert st["chosen_mean_good"] <= st["oracle_mean_good"] + 1e-9
            assert st["mean_camera_good"] <= st["oracle_mean_good"] + 1e-9
    table = capsys.readouterr().out
    assert table.count("| seq1 degraded (2 sets") == len([k for k, v in result["seq1 degraded"].items()
                                                           if isinstance(v, dict)])


def test_rank_stats_by_hand(script) -> None:
    import numpy as np

    heldout = script("heldout")
    n_good = np.array([[100.0, 300.0, 50.0], [400.0, 10.0, 200.0]])
    perfect = heldout.rank_stats(n_good.copy(), n_good)
    assert perfect.pairwise_accuracy == 1.0 and perfect.pct_of_oracle == 100.0
    reversed_ = heldout.rank_stats(-n_good, n_good)
    assert reversed_.pairwise_accuracy == 0.0
    assert reversed_.chosen_mean_good == (50.0 + 10.0) / 2 and reversed_.oracle_mean_good == 350.0
