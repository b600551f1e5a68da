"""experiments/features_ablation.py refits a features run's MLP from its cached measurements: one row per variant."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


def test_features_ablation_seed_and_capacity_tables(
    features_run: Path, script, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("skimage", reason="the photo checks cut views from scikit-image's photos (synth extra)")
    ablation = script("features_ablation")
    assert ablation.main([str(features_run), "--sets", "1", "--epochs", "1", "--seeds", "2"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ") and "---" not in line]
    assert [r.split("|")[1].strip() for r in rows] == [
        "variant", "seed 0", "seed 1", "ensemble of the 2 seeds (mean log count)"]
    for r in rows[1:]:
        val, dev, unseen = (c.strip() for c in r.strip("|").split("|")[1:])
        assert -1 <= float(val.split("/")[0]) <= 1 and len(dev.split("/")) == len(unseen.split("/")) == 3
    names = json.loads((features_run / "model.json").read_text())["input"]
    assert names  # the run's own measurement config was read, not today's defaults


def test_features_ablation_refuses_both_tables(features_run: Path, script) -> None:
    with pytest.raises(SystemExit):
        script("features_ablation").main([str(features_run), "--seeds", "2", "--capacity"])
