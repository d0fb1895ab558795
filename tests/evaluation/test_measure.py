"""Measuring posture and nods back from motion: hand-made cases."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.errors import KinesicsError
from kinesics.evaluation import measure as Q

DEG = np.pi / 180.0


def test_classify_and_thresholds_by_hand():
    sig = np.array([-0.2, -0.05, 0.0, 0.05, 0.2])
    np.testing.assert_array_equal(Q.classify_posture(sig, (-0.1, 0.1)), [-1, 0, 0, 0, 1])
    with pytest.raises(KinesicsError):
        Q.classify_posture(sig, (0.1, -0.1))
    truth = np.array([0] * 40 + [1] * 40 + [-1] * 40, dtype=np.int8)
    s = np.where(truth == 1, 0.2, np.where(truth == -1, -0.1, 0.0))
    lo, hi = Q.fit_posture_thresholds(s, truth, fps=10.0, settle_s=1.0)
    assert (lo, hi) == pytest.approx((-0.05, 0.1))
    assert Q.fit_posture_thresholds(np.array([1.0, 2.0, 3.0]), margin_rad=0.5) == (1.5, 2.5)
    # Agreement skips the settle time after each change of the truth.
    measured = truth.copy()
    measured[40:45] = 0  # late by 0.5 s: inside the 1 s settle window, not counted
    assert Q.posture_agreement(measured, truth, 10.0, settle_s=1.0) == 1.0
    measured[60] = 0
    assert Q.posture_agreement(measured, truth, 10.0, settle_s=1.0) == pytest.approx(
        1 - 1 / (120 - 20))


def test_score_nods_by_hand():
    r = Q.score_nods(np.array([1.0, 2.1, 5.0]), np.array([1.2, 2.0, 9.0, 10.0]), margin_s=0.3)
    assert r["n_matched"] == 2
    assert r["precision"] == pytest.approx(2 / 3) and r["recall"] == pytest.approx(0.5)
    assert r["f1"] == pytest.approx(2 * (2 / 3) * 0.5 / (2 / 3 + 0.5))
    assert r["mean_abs_error_s"] == pytest.approx(0.15)
    # One-to-one: two detections near one true nod match once.
    assert Q.score_nods(np.array([1.0, 1.1]), np.array([1.05]))["n_matched"] == 1
    assert Q.score_nods(np.zeros(0), np.zeros(0))["f1"] == 1.0
