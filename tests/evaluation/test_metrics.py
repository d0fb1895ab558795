"""Evaluation metrics on hand-made cases whose answers are known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kinesics.errors import KinesicsError
from kinesics.evaluation import metrics as M
from kinesics.evaluation.run import fold_takes
from kinesics.motion import Motion, quat
from kinesics.synth.figure import standing_skeleton


# ----------------------------------------------------------------------------- JSD
def test_jsd_identical_is_zero_and_disjoint_is_one():
    p = np.array([0.2, 0.3, 0.5])
    assert M.js_divergence(p, p) == pytest.approx(0.0, abs=1e-12)
    assert M.js_divergence(p * 7, p) == pytest.approx(0.0, abs=1e-12)  # counts are normalised
    assert M.js_divergence([1, 1, 0, 0], [0, 0, 2, 3]) == pytest.approx(1.0)


def test_jsd_hand_computed_and_symmetric():
    # p = (1, 0), q = (1/2, 1/2), m = (3/4, 1/4):
    # KL(p||m) = log2(4/3); KL(q||m) = 1/2 log2(2/3) + 1/2 log2(2)
    want = 0.5 * math.log2(4 / 3) + 0.5 * (0.5 * math.log2(2 / 3) + 0.5)
    assert M.js_divergence([1, 0], [0.5, 0.5]) == pytest.approx(want)
    assert M.js_divergence([0.5, 0.5], [1, 0]) == pytest.approx(want)


def test_jsd_rejects_bad_input():
    with pytest.raises(KinesicsError):
        M.js_divergence([1, 0], [1, 0, 0])
    with pytest.raises(KinesicsError):
        M.js_divergence([0, 0], [1, 0])
    with pytest.raises(KinesicsError):
        M.js_divergence([-1, 2], [1, 0])


def test_conditional_divergence_weights_by_reference_frequency():
    # combination 0 (3/4 of the reference frames): same code distribution -> 0
    # combination 1 (1/4): disjoint codes -> 1; weighted: 0.25
    fb = np.array([0] * 30 + [1] * 10)
    cb = np.array([0, 1, 2] * 10 + [3] * 10)
    fa = fb.copy()
    ca = np.array([0, 1, 2] * 10 + [4] * 10)
    assert M.conditional_divergence(fa, ca, fb, cb) == pytest.approx(0.25)
    assert M.conditional_divergence(fb, cb, fb, cb) == pytest.approx(0.0, abs=1e-12)
    # a combination the generated motion never saw counts as 1
    assert M.conditional_divergence(fb[:30], cb[:30], fb, cb) == pytest.approx(0.25)


def test_mi_with_chance_separates_dependence_from_bias(rng):
    x = np.repeat(rng.integers(0, 3, size=40), 25)  # slowly changing labels
    dep = M.mi_with_chance(x, x, n_shifts=20, min_shift_frames=30, seed=1)
    assert dep["mi_bits"] == pytest.approx(M.mutual_information(x, x))
    assert dep["excess_bits"] > 0.5
    y = np.repeat(rng.integers(0, 3, size=44), 23)[:1000]  # independent of x
    ind = M.mi_with_chance(x, y, n_shifts=50, min_shift_frames=30, seed=1)
    assert ind["mi_bits"] > 0.01  # the plug-in estimate is biased up ...
    assert abs(ind["excess_bits"]) < 0.05  # ... and the chance baseline accounts for it
    short = M.mi_with_chance(x[:50], y[:50], min_shift_frames=30)
    assert math.isnan(short["chance_mean_bits"])


# ----------------------------------------------------------------------------- states
def test_state_share_skips_settling_frames():
    truth = np.array([0] * 10 + [1] * 10)
    measured = np.zeros(20, dtype=int)
    # fps 1, settle 2 s: frames 10 and 11 are skipped; 10 right out of 18
    assert M.state_share(measured, truth, fps=1.0, settle_s=2.0) == pytest.approx(10 / 18)
    assert M.state_share(truth, truth, fps=1.0, settle_s=2.0) == 1.0
    with pytest.raises(KinesicsError):
        M.state_share(measured[:5], truth, fps=1.0)


def test_state_chance_hand_computed():
    truth = np.array([1] * 6 + [-1] * 4)
    measured = np.array([1] * 5 + [0] * 5)
    ch = M.state_chance(measured, truth, fps=1.0, settle_s=0.0)
    # P_m: {1: .5, 0: .5}; P_t: {1: .6, -1: .4} -> independent = .5 * .6
    assert ch["independent"] == pytest.approx(0.3)
    assert ch["constant"] == pytest.approx(0.6)


def test_change_points_and_lag_on_a_step():
    truth = np.array([0] * 10 + [1] * 10 + [-1] * 10)
    frames, states = M.change_points(truth)
    assert frames.tolist() == [10, 20] and states.tolist() == [1, -1]
    measured = np.zeros(30, dtype=int)
    measured[13:20] = 1  # reaches +1 3 frames late
    # never reaches -1 within its window
    lag = M.response_lags(measured, frames, states, fps=10.0)
    assert lag["n_changes"] == 2
    assert lag["lags_s"][0] == pytest.approx(0.3)
    assert math.isnan(lag["lags_s"][1])
    assert lag["reached_share"] == 0.5
    assert lag["median_s"] == pytest.approx(0.3)


def test_segment_changes_take_the_settled_answer_state():
    truth = np.array([0] * 10 + [1] * 10 + [1] * 3 + [-1] * 17)  # answer lags the style
    segs = [{"style": "a", "start_s": 0.0, "end_s": 1.0},
            {"style": "b", "start_s": 1.0, "end_s": 2.0},
            {"style": "b", "start_s": 2.0, "end_s": 2.0},  # same style: no change
            {"style": "a", "start_s": 2.0, "end_s": 4.0}]
    frames, states = M.segment_changes(segs, truth, fps=10.0)
    assert frames.tolist() == [10, 20]
    assert states.tolist() == [1, -1]


# ----------------------------------------------------------------------------- naturalness
def _spinning(speed_rad_s: np.ndarray, fps: float = 30.0) -> Motion:
    """Built-in figure, still except joint 1, which turns about y at the given speeds."""
    sk = standing_skeleton()
    F = len(speed_rad_s) + 1
    J = len(sk.names)
    angle = np.concatenate([[0.0], np.cumsum(speed_rad_s) / fps])
    rot = np.zeros((F, J, 4))
    rot[..., 0] = 1.0
    rot[:, 1] = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), angle)
    trans = np.broadcast_to(sk.offsets, (F, J, 3)).copy()
    return Motion(sk, trans, rot, fps)


def test_speed_distance_of_shifted_distributions():
    real = _spinning(np.full(60, 2.0))
    gen = _spinning(np.full(60, 2.5))
    d = M.speed_distance(gen, real)
    # one moving joint: W1 between constant speeds 2.5 and 2.0 is 0.5, relative to 2.0
    assert d["relative_w1"] == pytest.approx(0.25, rel=1e-6)
    assert d["speed_ratio"] == pytest.approx(1.25, rel=1e-6)
    assert M.speed_distance(real, real)["relative_w1"] == pytest.approx(0.0, abs=1e-9)
    # pooling a list of motions
    assert M.speed_distance([gen, gen], real)["relative_w1"] == pytest.approx(0.25, rel=1e-6)


def test_jerk_of_a_cubic_root_path():
    sk = standing_skeleton()
    fps = 10.0
    F, J = 40, len(sk.names)
    t = np.arange(F) / fps
    trans = np.broadcast_to(sk.offsets, (F, J, 3)).copy()
    trans[:, 0, 0] += t ** 3  # every joint moves with the root: x(t) = t^3
    rot = np.zeros((F, J, 4))
    rot[..., 0] = 1.0
    m = Motion(sk, trans, rot, fps)
    assert M.jerk(m) == pytest.approx(6.0, rel=1e-6)
    still = Motion(sk, np.broadcast_to(sk.offsets, (F, J, 3)).copy(), rot, fps)
    assert M.jerk(still) == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(KinesicsError):
        M.jerk(m[:3])


def test_transition_jump_and_source_percentile():
    speed = np.zeros(60)
    speed[20] = np.radians(10.0) * 30.0  # one 10-degree step from frame 20 to 21
    m = _spinning(speed)
    assert M.transition_jump(m, np.array([19]), blend_frames=3) == pytest.approx(10.0)
    assert M.transition_jump(m, np.array([40]), blend_frames=3) == pytest.approx(0.0, abs=1e-9)
    assert M.transition_jump(m, np.array([], dtype=int), blend_frames=3) == 0.0
    assert M.rotation_change_p999([_spinning(np.zeros(60))]) == pytest.approx(0.0, abs=1e-9)


# ----------------------------------------------------------------------------- folds
def test_fold_takes_partitions_the_takes():
    assert fold_takes(3) == [[0], [1], [2]]
    assert len(fold_takes(8)) == 5  # leave-one-out capped at 5 folds
    folds = fold_takes(7, 3, seed=4)
    assert sorted(i for f in folds for i in f) == list(range(7))
    assert fold_takes(7, 3, seed=4) == folds  # seeded
    with pytest.raises(KinesicsError):
        fold_takes(1)
    with pytest.raises(KinesicsError):
        fold_takes(3, 4)


# ----------------------------------------------------------------------------- diagnosis helpers
def test_state_reach_on_a_hand_made_graph():
    from kinesics.evaluation.diagnose import state_reach_s
    from kinesics.learn.value import EdgeTable

    # chain 0 -> 1 (1 s), 1 -> 2 (1 s), 2 -> 0 (2 s) at 30 fps; states -1, -1, +1
    tab = EdgeTable(n_nodes=3, src=np.array([0, 1, 2]), next_node=np.array([1, 2, 0]),
                    kind=np.zeros(3, dtype=np.int8), distance=np.zeros(3),
                    duration_frames=np.array([30, 30, 60]), motion_start=np.array([0, 30, 60]),
                    motion_stop=np.array([30, 60, 120]))
    r = state_reach_s(tab, np.array([-1, -1, 1]), fps=30.0)
    # to +1: from node 0 2 s, node 1 1 s; to -1: from node 2 2 s
    assert r["median_s"] == pytest.approx(2.0)
    assert r["mean_s"] == pytest.approx(5 / 3)
    assert r["unreachable_share"] == 0.0


def test_balanced_accuracy_by_hand():
    """Per-state recall averaged: holding the majority scores 1/states, not its share."""
    fps = 10.0
    truth = np.array([0] * 40 + [1] * 10)
    majority = np.zeros(50, dtype=int)
    assert M.state_share(majority, truth, fps, settle_s=0.0) == pytest.approx(0.8)
    assert M.state_balanced_accuracy(majority, truth, fps, settle_s=0.0) == pytest.approx(0.5)
    half = truth.copy()
    half[45:] = 0  # half of state 1 right, all of state 0
    assert M.state_balanced_accuracy(half, truth, fps, settle_s=0.0) == pytest.approx(0.75)
    # settled frames only: the 1 s after the change at frame 40 is not counted
    late = np.array([0] * 45 + [1] * 5)
    assert M.state_balanced_accuracy(late, truth, fps, settle_s=0.5) == pytest.approx(1.0)
    # pooled over takes: a take holding one state is not a perfect score on its own
    a, b = (np.zeros(20, int), np.zeros(20, int)), (np.zeros(20, int), np.ones(20, int))
    assert M.balanced_accuracy_pooled([a, b], fps, settle_s=0.0) == pytest.approx(0.5)
