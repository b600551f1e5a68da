import math

import numpy as np

from mucaslam.core.metrics import (
    binary_metrics,
    confusion_matrix,
    f1_score,
    rankdata,
    roc_auc,
    roc_curve,
    spearman,
)


def test_binary_metrics_by_hand():
    labels = [1, 1, 1, 0, 0, 0, 0, 1]
    scores = [0.9, 0.8, 0.3, 0.6, 0.2, 0.1, 0.4, 0.7]
    m = binary_metrics(labels, scores, 0.5)
    # predicted good: 0.9 0.8 0.6 0.7 -> tp = 3 (0.9, 0.8, 0.7), fp = 1 (0.6), fn = 1 (0.3), tn = 3
    assert m.confusion == ((3, 1), (1, 3))
    assert m.accuracy == 6 / 8
    assert m.precision == 3 / 4 and m.recall == 3 / 4
    assert math.isclose(m.f1, 2 * 3 / (2 * 3 + 1 + 1))
    # AUC: pairs (pos, neg) = 16; positives 0.9, 0.8, 0.7 beat all 4 negatives (12); 0.3 beats 0.2, 0.1 (2)
    assert math.isclose(m.roc_auc, 14 / 16)


def test_auc_ties_and_degenerate_cases():
    assert roc_auc([1, 0], [0.5, 0.5]) == 0.5
    assert math.isnan(roc_auc([1, 1], [0.1, 0.2]))
    assert math.isnan(f1_score([0, 0], [0, 0]))  # no positive anywhere: undefined, not 0
    assert f1_score([1, 0], [0, 0]) == 0.0
    np.testing.assert_array_equal(confusion_matrix([1, 0], [1, 1]), [[0, 1], [0, 1]])


def test_rank_and_spearman():
    np.testing.assert_array_equal(rankdata([10, 20, 20, 5]), [2, 3.5, 3.5, 1])
    assert math.isclose(spearman([1, 2, 3, 4], [10, 20, 30, 40]), 1.0)
    assert math.isclose(spearman([1, 2, 3, 4], [4, 3, 2, 1]), -1.0)
    assert math.isnan(spearman([1, 1, 1], [1, 2, 3]))


def test_roc_curve_area_matches_auc():
    rng = np.random.default_rng(1)
    y = rng.random(200) < 0.4
    s = y * 0.5 + rng.random(200)
    fpr, tpr = roc_curve(y, s)
    assert fpr[0] == 0 and tpr[0] == 0 and fpr[-1] == 1 and tpr[-1] == 1
    area = float(np.sum(np.diff(fpr) * (tpr[1:] + tpr[:-1]) / 2))
    assert math.isclose(area, roc_auc(y, s), rel_tol=1e-9)
