"""Information measures on hand-computed cases."""

from __future__ import annotations

from itertools import product

import numpy as np
import pytest

from kinesics.errors import KinesicsError
from kinesics.learn.mi import (
    conditional_entropy,
    contingency,
    entropy,
    joint_labels,
    mutual_information,
    mutual_information_from_counts,
)


def test_entropy_of_uniform_labels_is_log2_of_their_number():
    assert entropy(np.repeat(np.arange(4), 5)) == pytest.approx(2.0)
    assert entropy(np.array([7, 7, 7])) == 0.0
    # p = (1/4, 3/4): H = -(1/4 log2 1/4 + 3/4 log2 3/4)
    assert entropy(np.array([0, 1, 1, 1])) == pytest.approx(0.25 * 2 + 0.75 * np.log2(4 / 3))


def test_mutual_information_hand_computed_table():
    # x = (0, 1, 1, 1), y = (0, 0, 1, 1): cells (0,0)=1, (1,0)=1, (1,1)=2 of 4
    x = np.array([0, 1, 1, 1])
    y = np.array([0, 0, 1, 1])
    expected = 0.25 * np.log2(0.25 / (0.25 * 0.5)) + 0.25 * np.log2(0.25 / (0.75 * 0.5)) \
        + 0.5 * np.log2(0.5 / (0.75 * 0.5))
    assert mutual_information(x, y) == pytest.approx(expected, abs=1e-12)
    assert mutual_information(y, x) == pytest.approx(expected, abs=1e-12)
    assert conditional_entropy(y, x) == pytest.approx(1.0 - expected, abs=1e-12)


def test_determined_variable_carries_its_entropy_and_leaves_none():
    m = np.repeat(np.arange(8), 3)  # H = 3 bits
    a = m * 10 + 1  # a function of m, one-to-one
    assert mutual_information(m, a) == pytest.approx(3.0)
    assert conditional_entropy(m, a) == pytest.approx(0.0, abs=1e-12)
    half = m // 4  # a coarsening of m: 1 bit
    assert mutual_information(m, half) == pytest.approx(1.0)
    assert conditional_entropy(m, half) == pytest.approx(2.0)


def test_independent_by_construction_is_exactly_zero():
    x, y = np.array(list(product(range(3), range(4)))).T
    assert mutual_information(x, y) == pytest.approx(0.0, abs=1e-12)
    assert conditional_entropy(y, x) == pytest.approx(np.log2(4))


def test_labels_need_not_be_dense(rng):
    x = rng.integers(0, 5, 200)
    y = rng.integers(0, 3, 200)
    ref = mutual_information(x, y)
    assert mutual_information(x * 1000 - 7, np.array(["a", "b", "c"])[y]) == pytest.approx(ref)
    assert mutual_information_from_counts(contingency(x, y)) == pytest.approx(ref)


def test_identity_h_minus_conditional(rng):
    x = rng.integers(0, 6, 500)
    y = (x + rng.integers(0, 3, 500)) % 6
    assert mutual_information(x, y) == pytest.approx(entropy(x) - conditional_entropy(x, y))
    assert 0.0 < mutual_information(x, y) < entropy(x)


def test_joint_labels_follow_product_order():
    n = np.array([2, 3, 2])
    combos = np.array(list(product(*[range(k) for k in n])))
    np.testing.assert_array_equal(joint_labels(combos, n), np.arange(len(combos)))
    assert joint_labels(np.zeros((4, 0), dtype=int)).tolist() == [0, 0, 0, 0]


def test_bad_inputs_raise():
    with pytest.raises(KinesicsError, match="same length"):
        mutual_information(np.zeros(3, int), np.zeros(4, int))
    with pytest.raises(KinesicsError, match="empty"):
        entropy(np.zeros(0, int))
    with pytest.raises(KinesicsError, match="1-D"):
        entropy(np.zeros((2, 2), int))
