"""Choice rules: the paper's ratio rule (and its powered form), argmax, random; their
vectorised probabilities agree with what they do; negative values never win."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.errors import KinesicsError
from kinesics.learn.value import choice_probability
from kinesics.runtime import ArgmaxRule, RandomRule, RatioRule, rule_from_dict
from kinesics.runtime.choice import _ratio


def _shares(rule, scores, cont, n=4000, seed=0):
    rng = np.random.default_rng(seed)
    picks = np.array([rule.choose(np.asarray(scores, float), cont, rng)[0] for _ in range(n)])
    return np.bincount(picks, minlength=len(scores)) / n


def test_ratio_rule_takes_the_best_with_the_printed_probability():
    # out-edges: continuation (value 1/3), best transition (score 1), two very bad ones
    scores = [1 / 3, 1.0, -1.0, -1.0]
    share = _shares(RatioRule(1.0), scores, cont=0)
    assert share[1] == pytest.approx(0.75, abs=0.03)  # 1 / (1 + 1/3)
    assert share[2] == share[3] == 0
    sharp = _shares(RatioRule(3.0), scores, cont=0)
    assert sharp[1] == pytest.approx(1 / (1 + (1 / 3) ** 3), abs=0.03)
    # all alternatives negative: the continuation (0 > -1) is taken, never a -1 edge
    assert _shares(RatioRule(1.0), [0.0, -1.0, -1.0], cont=0, n=200)[0] == 1.0
    # no continuation at the node: the best edge, always
    assert _shares(RatioRule(1.0), [0.2, 0.5], cont=-1, n=100)[1] == 1.0
    rng = np.random.default_rng(0)
    i, p = RatioRule(1.0).choose(np.array([1 / 3, 1.0]), 0, rng)
    assert p == pytest.approx(0.75 if i == 1 else 0.25)


def test_vectorised_probability_equals_the_scalar_one_and_what_is_played(rng):
    vals = np.concatenate([rng.normal(size=(500, 2)), rng.integers(-1, 2, (100, 2)) * 1.0])
    for power in (1.0, 3.0, 20.0):
        vec = RatioRule(power).p_best(vals[:, 0], vals[:, 1])
        np.testing.assert_allclose(vec, choice_probability(vals[:, 0], vals[:, 1], power))
        sca = [_ratio(a, b, power) for a, b in vals]
        np.testing.assert_allclose(sca, vec, atol=1e-12)
        assert np.all((vec >= 0) & (vec <= 1))
    share = _shares(RatioRule(2.0), [0.3, 0.6], cont=0, n=6000)
    assert share[1] == pytest.approx(float(RatioRule(2.0).p_best(0.6, 0.3)), abs=0.02)


def test_argmax_and_random():
    assert _shares(ArgmaxRule(), [0.2, 0.9, 0.5], cont=0, n=100)[1] == 1.0
    tie = _shares(ArgmaxRule(), [0.9, 0.2, 0.9], cont=0, n=4000)
    assert tie[0] == pytest.approx(0.5, abs=0.03) and tie[1] == 0
    assert np.all(ArgmaxRule().p_best(np.array([0.1, 2.0]), np.array([1.0, 1.0])) == 1.0)
    share = _shares(RandomRule(), [5.0, 0.0, -1.0, 0.0], cont=0, n=8000)
    np.testing.assert_allclose(share, 0.25, atol=0.03)
    assert not RandomRule.uses_values
    with pytest.raises(KinesicsError, match="ignores values"):
        RandomRule().p_best(np.zeros(2), np.zeros(2))


def test_rules_round_trip_and_bad_parameters():
    for rule in (RatioRule(1.0), RatioRule(3.0), ArgmaxRule(), RandomRule()):
        assert rule_from_dict(rule.to_dict()) == rule
    for bad in (0.0, -1.0, float("nan"), True, "3"):
        with pytest.raises(KinesicsError, match="power"):
            RatioRule(bad)
    with pytest.raises(KinesicsError, match="unknown choice rule"):
        rule_from_dict({"name": "clever"})
    with pytest.raises(KinesicsError, match="bad parameters"):
        rule_from_dict({"name": "argmax", "power": 2})
