"""MI-optimal thresholds, the paper's selection rule and the chance baseline, on toy cases."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesics.errors import KinesicsError, NotFittedError
from kinesics.fileio import load_archive, save_archive
from kinesics.learn import MIQuantizer, best_threshold, best_thresholds, levels_of
from kinesics.learn.mi import entropy, mutual_information
from kinesics.learn.quantize import _shifted_index, _take_bounds, shift_permutations

NAMES = ("pitch_mean", "pitch_var", "intensity_mean", "intensity_var", "voiced_share")


def brute_best(values, codes, n_cuts=1, given_thresholds=()):
    """Best MI over every choice of n_cuts midpoints between distinct values (from scratch)."""
    d = np.unique(values)
    mids = [(a + b) / 2 for a, b in zip(d[:-1], d[1:], strict=True)]
    best = 0.0
    for comb in itertools.combinations(mids, n_cuts):
        th = np.sort(np.array(list(given_thresholds) + list(comb)))
        best = max(best, mutual_information(levels_of(values, th), codes))
    return best


def slow_codes(T, n_codes, run, rng):
    """Codes that stay the same for `run` frames, like motion codes do."""
    return np.repeat(rng.integers(0, n_codes, T // run + 1), run)[:T]


# ---------------------------------------------------------------- single threshold
def test_dimension_that_determines_m_gives_its_entropy():
    m = np.repeat([0, 1], 50)  # H(m) = 1 bit
    rng = np.random.default_rng(0)
    a = np.where(m == 0, rng.uniform(0, 1, 100), rng.uniform(2, 3, 100))
    t, mi = best_threshold(a, m, 2)
    assert mi == pytest.approx(1.0)
    assert a[m == 0].max() < t < a[m == 1].min()


def test_binary_cut_of_four_codes_tells_one_bit():
    m = np.repeat([0, 1, 2, 3], 25)  # H(m) = 2 bits; a cut can only tell which half
    a = m.astype(float) + 0.1 * np.tile(np.arange(25), 4) / 25
    t, mi = best_threshold(a, m, 4)
    assert mi == pytest.approx(1.0)
    assert 1.1 < t < 2.0  # between the codes 1 and 2: the balanced cut


def test_independent_dimension_by_construction_has_zero_mi():
    m, a = np.array(list(itertools.product(range(3), range(5)))).T
    t, mi = best_threshold(a.astype(float), m, 3)
    assert mi == pytest.approx(0.0, abs=1e-12)


def test_ties_are_never_split_and_threshold_sits_between_values():
    a = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])
    m = np.array([0, 0, 1, 1, 1, 1])  # best split would be inside the zeros: forbidden
    t, mi = best_threshold(a, m, 2)
    assert t == 0.5
    lv = levels_of(a, [t])
    assert lv.tolist() == [0, 0, 0, 1, 1, 1]
    assert mi == pytest.approx(mutual_information(lv, m))
    # adjacent doubles: there is no midpoint strictly between; a < t still goes low
    lo = 1.0
    hi = np.nextafter(1.0, 2.0)
    t, mi = best_threshold(np.array([lo, lo, hi, hi]), np.array([0, 0, 1, 1]), 2)
    assert lo < t <= hi and mi == pytest.approx(1.0)
    assert levels_of(np.array([lo, hi]), [t]).tolist() == [0, 1]


def test_constant_dimension_has_no_threshold():
    t, mi = best_threshold(np.full(10, 3.0), np.arange(10) % 2, 2)
    assert t is None and mi == 0.0
    th, mi = best_thresholds(np.full(10, 3.0), np.arange(10) % 2, 2, n_levels=4)
    assert th.size == 0 and mi == 0.0


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.integers(2, 80), st.integers(1, 6), st.integers(1, 12),
       st.booleans())
def test_search_equals_brute_force(seed, T, K, n_values, runs):
    rng = np.random.default_rng(seed)
    a = rng.integers(0, n_values, T).astype(float) * rng.uniform(0.1, 3.0)
    m = slow_codes(T, K, 5, rng) if runs else rng.integers(0, K, T)
    t, mi = best_threshold(a, m, K)
    assert mi == pytest.approx(brute_best(a, m), abs=1e-10)
    if t is not None:
        assert mutual_information(levels_of(a, [t]), m) == pytest.approx(mi, abs=1e-10)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31), st.integers(3, 60), st.integers(2, 5))
def test_greedy_three_levels_equals_brute_greedy(seed, T, K):
    rng = np.random.default_rng(seed)
    a = rng.integers(0, 10, T).astype(float)
    m = rng.integers(0, K, T)
    th, mi = best_thresholds(a, m, K, n_levels=3)
    t1, mi1 = best_threshold(a, m, K)
    assert mi == pytest.approx(mutual_information(levels_of(a, th), m), abs=1e-10)
    if t1 is None:
        assert th.size == 0
        return
    assert t1 in th  # greedy: the first cut is the single optimum (or an equal one)
    # the second cut is the best given the first
    if np.unique(a).size > 2:
        assert mi == pytest.approx(brute_best(a, m, 1, [t1]), abs=1e-10)
    assert mi >= mi1 - 1e-12


def test_three_levels_on_three_clusters():
    m = np.repeat([0, 1, 2], 30)
    a = np.array([5.0, 1.0, 9.0])[m] + np.tile(np.linspace(0, 0.5, 30), 3)
    th, mi = best_thresholds(a, m, 3, n_levels=3)
    assert th.size == 2 and mi == pytest.approx(np.log2(3))
    assert 1.5 < th[0] < 5.0 < 5.5 < th[1] < 9.0


def test_search_is_fast_enough_to_use_on_big_data():
    # not a timing assert: checks the big case runs and finds the planted cut exactly
    rng = np.random.default_rng(1)
    T = 60000
    m = slow_codes(T, 100, 50, rng)
    a = rng.normal(size=T) + 5.0 * (m < 50)
    t, mi = best_threshold(a, m, 100)
    assert mi == pytest.approx(mutual_information(levels_of(a, [t]), m), abs=1e-10)
    assert mi > 0.5


# ---------------------------------------------------------------- the quantizer
def planted(T=2400, seed=0):
    """pitch_var and intensity_mean each carry one independent bit of a 4-code m."""
    rng = np.random.default_rng(seed)
    p_bit = np.repeat(rng.integers(0, 2, T // 40), 40)
    i_bit = np.repeat(rng.integers(0, 2, T // 60), 60)
    i_bit = i_bit[:T] if i_bit.size >= T else np.resize(i_bit, T)
    m = 2 * p_bit + i_bit
    X = rng.normal(size=(T, 5))
    X[:, 1] = rng.uniform(0, 1, T) + 2 * p_bit  # separable: the bit is recoverable exactly
    X[:, 2] = rng.uniform(0, 1, T) + 2 * i_bit
    X[:, 4] = np.round(rng.uniform(0, 1, T), 1)  # few distinct values
    return X, m


def test_paper_rule_takes_the_pair_when_one_dimension_is_not_enough():
    X, m = planted()
    q = MIQuantizer(margin=0.1, n_shifts=20).fit(X, m, NAMES)
    assert q.selection_ == "pitch+intensity"
    assert q.selected_names_ == ("pitch_var", "intensity_mean")
    assert q.joint_mi_ == pytest.approx(entropy(m), abs=1e-9)  # the pair determines m
    assert q.mi_[1] == pytest.approx(mutual_information(m, m // 2), abs=1e-3)
    assert q.n_combinations_ == 4
    np.testing.assert_array_equal(q.combinations_, [[0, 0], [0, 1], [1, 0], [1, 1]])
    np.testing.assert_array_equal(q.encode_features(X), m)  # the planted structure
    table = q.mi_table_
    assert table["selection"]["pair"] == [1, 2]
    for d in (1, 2):
        row = table["dimensions"][d]
        assert row["selected"] and row["above_chance"]
        assert row["mi_bits"] > 5 * row["chance_p95_bits"]
    assert not table["dimensions"][0]["selected"]


def test_paper_rule_takes_the_single_dimension_when_good_enough():
    X, m = planted()
    # single best ~ 1 bit, pair 2 bits: chosen alone when 1 >= (1 - margin) * 2
    q = MIQuantizer(margin=0.55, n_shifts=0).fit(X, m, NAMES)
    assert q.selection_ == "single" and q.selected_.size == 1
    assert q.n_combinations_ == 2
    # a dimension that determines m outright wins even at margin 0
    m2 = (m + np.arange(m.size) // 7) % 2  # a 2-code m that pitch and intensity barely know
    X2 = X.copy()
    X2[:, 4] = m2 * 3.0
    q = MIQuantizer(margin=0.0, n_shifts=0).fit(X2, m2, NAMES)
    assert q.selected_names_ == ("voiced_share",) and q.selection_ == "single"
    assert q.joint_mi_ == pytest.approx(entropy(m2), abs=1e-9)
    assert q.pair_mi_ < q.joint_mi_


def test_chance_corrected_rule_ignores_the_pairs_plug_in_bias():
    # pitch_var knows 1 bit of m; the intensity dimensions are noise. The pair's raw MI is
    # higher only through plug-in bias, which the chance correction removes.
    rng = np.random.default_rng(0)
    T = 1000
    m = np.repeat(rng.integers(0, 20, T // 10), 10)
    X = rng.normal(size=(T, 5))
    X[:, 1] = (m < 10) * 2 + rng.uniform(0, 1, T)
    raw = MIQuantizer(margin=0.01, n_shifts=100, min_shift_frames=30).fit(X, m, NAMES)
    assert raw.selection_ == "pitch+intensity" and raw.pair_mi_ > raw.mi_[1]
    cor = MIQuantizer(margin=0.01, n_shifts=100, min_shift_frames=30, chance_corrected=True)
    cor.fit(X, m, NAMES)
    assert cor.selection_ == "single" and cor.selected_names_ == ("pitch_var",)
    assert cor.pair_chance_mean_ - cor.chance_mean_[1] > cor.pair_mi_ - cor.mi_[1]
    assert cor.joint_chance_mean_ == pytest.approx(cor.chance_mean_[1])
    with pytest.raises(KinesicsError, match="n_shifts"):
        MIQuantizer(chance_corrected=True, n_shifts=0).fit(X, m, NAMES)


def test_without_pitch_and_intensity_names_the_rule_falls_back_to_single():
    X, m = planted()
    q = MIQuantizer(margin=0.0, n_shifts=0).fit(X, m)  # default names dim0..dim4
    assert q.selection_ == "single"
    assert q.pair_.tolist() == [-1, -1] and q.mi_table_["selection"]["pair"] is None


def test_greedy_selection_of_three_dimensions():
    rng = np.random.default_rng(3)
    T = 3000
    bits = rng.integers(0, 2, (T, 3))
    m = bits @ np.array([4, 2, 1])
    X = rng.normal(size=(T, 6))
    X[:, [5, 0, 3]] = rng.uniform(0, 1, (T, 3)) + 2 * bits
    q = MIQuantizer(rule="greedy", n_dims=3, n_shifts=0).fit(X, m)
    assert sorted(q.selected_.tolist()) == [0, 3, 5]
    assert q.joint_mi_ == pytest.approx(entropy(m), abs=1e-9)  # about 3 bits
    assert q.n_combinations_ == 8
    # n_dims alone implies greedy selection; rule="greedy" alone takes two
    q2 = MIQuantizer(n_dims=2, n_shifts=0).fit(X, m)
    assert q2.selection_ == "greedy" and q2.selected_.size == 2
    assert set(q2.selected_.tolist()) <= {0, 3, 5}
    assert MIQuantizer(rule="greedy", n_shifts=0).fit(X, m).selected_.tolist() == \
        q2.selected_.tolist()


def test_levels_three_and_encode_decode_roundtrip():
    X, m = planted()
    q = MIQuantizer(n_levels=3, margin=0.0, n_shifts=0).fit(X, m, NAMES)
    assert all(t.size == 2 for t in q.thresholds_)
    assert all(np.all(np.diff(t) > 0) for t in q.thresholds_)
    assert q.n_combinations_ == 9 and q.combinations_.shape == (9, 2)
    lv = q.transform(X)
    assert lv.shape == (X.shape[0], 2) and lv.min() >= 0 and lv.max() <= 2
    idx = q.encode(lv)
    np.testing.assert_array_equal(q.decode(idx), lv)
    np.testing.assert_array_equal(q.encode(q.combinations_), np.arange(9))
    with pytest.raises(KinesicsError, match="out of range"):
        q.encode(np.array([[3, 0]]))
    # one frame at a time (the live path) gives the same as the batch
    assert q.transform(X[7]).tolist() == [lv[7].tolist()]


def test_constant_dimension_is_flagged_and_never_selected():
    X, m = planted()
    X[:, 1] = 2.5  # the pitch dimension that mattered is now constant
    q = MIQuantizer(n_shifts=5).fit(X, m, NAMES)
    row = q.mi_table_["dimensions"][1]
    assert row["constant"] and row["thresholds"] == [] and row["mi_bits"] == 0.0
    assert 1 not in q.selected_
    with pytest.raises(KinesicsError, match="constant"):
        MIQuantizer().fit(np.ones((50, 2)), np.arange(50) % 3)


def test_independent_dimension_sits_at_chance():
    rng = np.random.default_rng(5)
    T = 6000
    m = slow_codes(T, 20, 30, rng)
    # a slowly varying feature unrelated to m: its raw MI is not zero, but it is chance level
    a = np.convolve(rng.normal(size=T + 99), np.ones(100) / 100, mode="valid")
    X = np.stack((a, a * 0 + rng.normal(size=T)), axis=1)
    q = MIQuantizer(n_shifts=60, min_shift_frames=200, seed=1).fit(X, m)
    for d in range(2):
        row = q.mi_table_["dimensions"][d]
        assert row["mi_bits"] > 0
        assert row["mi_bits"] < 1.5 * row["chance_p95_bits"]
        assert row["chance_mean_bits"] <= row["chance_p95_bits"]


def test_determinism_and_seed():
    X, m = planted()
    a = MIQuantizer(n_shifts=10, seed=4).fit(X, m, NAMES).mi_table_
    b = MIQuantizer(n_shifts=10, seed=4).fit(X, m, NAMES).mi_table_
    c = MIQuantizer(n_shifts=10, seed=5).fit(X, m, NAMES).mi_table_
    assert a == b
    assert a["dimensions"][0]["chance_mean_bits"] != c["dimensions"][0]["chance_mean_bits"]


def test_not_fitted_and_bad_input():
    q = MIQuantizer()
    for call in (lambda: q.transform(np.zeros((2, 5))), lambda: q.encode(np.zeros((2, 1))),
                 q.to_arrays):
        with pytest.raises(NotFittedError):
            call()
    X, m = planted()
    with pytest.raises(KinesicsError, match="names"):
        MIQuantizer().fit(X, m, NAMES[:3])
    X[3, 2] = np.nan
    with pytest.raises(KinesicsError, match="intensity_mean"):
        MIQuantizer().fit(X, m, NAMES)
    fitted = MIQuantizer(n_shifts=0).fit(planted()[0], m, NAMES)
    with pytest.raises(KinesicsError, match=r"\(T, 5\)"):
        fitted.transform(np.zeros((3, 4)))


def test_to_arrays_roundtrip_through_an_archive(tmp_path):
    X, m = planted()
    q = MIQuantizer(n_levels=3, n_shifts=8).fit(X, m, NAMES)
    arrays = q.to_arrays()
    assert all(np.asarray(v).dtype != object for v in arrays.values())
    save_archive(tmp_path / "q.kq", "quantizer-test", 1, {}, arrays)
    _, loaded, _ = load_archive(tmp_path / "q.kq", "quantizer-test", (1,))
    r = MIQuantizer.from_arrays(loaded)
    np.testing.assert_array_equal(r.transform(X), q.transform(X))
    np.testing.assert_array_equal(r.encode_features(X), q.encode_features(X))
    np.testing.assert_array_equal(r.combinations_, q.combinations_)
    assert r.mi_table_ == q.mi_table_
    assert r.get_params() == q.get_params()


# ---------------------------------------------------------------- shifts
def test_shifts_stay_inside_takes_and_away_from_zero():
    groups = np.repeat([0, 1, 2], [500, 300, 90])
    bounds = _take_bounds(groups, groups.size)
    assert bounds.tolist() == [0, 500, 800, 890]
    shifts, lengths = shift_permutations(bounds, 50, 60, seed=0)
    assert shifts.shape == (50, 3)
    m = np.minimum(60, lengths // 2)
    assert np.all(shifts >= m) and np.all(shifts <= lengths - m)
    for row in shifts[:5]:
        p = _shifted_index(bounds, row)
        np.testing.assert_array_equal(groups[p], groups)  # same take
        assert np.unique(p).size == p.size  # a permutation
        lag = (p - np.arange(p.size)) % np.repeat(lengths, lengths)
        assert np.all(np.minimum(lag, np.repeat(lengths, lengths) - lag) >= np.repeat(m, lengths))


def test_groups_argument_changes_the_baseline_not_the_fit():
    X, m = planted()
    g = np.repeat([0, 1], X.shape[0] // 2)
    a = MIQuantizer(n_shifts=10).fit(X, m, NAMES)
    b = MIQuantizer(n_shifts=10).fit(X, m, NAMES, groups=g)
    np.testing.assert_array_equal(a.mi_, b.mi_)
    assert not np.array_equal(a.chance_mean_, b.chance_mean_)


# ---------------------------------------------------------------- command line
def _state_capture(folder, seconds=40.0, fps=30.0, sr=16000):
    """A take whose arm pose follows the voice: loud high voice -> arm up, quiet low -> down."""
    from kinesics.capture import save_take
    from kinesics.motion import Motion, quat
    from tests.learn.test_codes import skeleton

    rng = np.random.default_rng(0)
    seg = np.repeat(rng.integers(0, 2, int(seconds / 2)), 2)  # a state per 2 s block
    n = int(seconds * sr)
    state_s = seg[np.minimum((np.arange(n) / sr).astype(int), seg.size - 1)]
    f0 = np.where(state_s == 1, 220.0, 110.0)
    phase = 2 * np.pi * np.cumsum(f0) / sr
    amp = np.where(state_s == 1, 0.3, 0.03)
    audio = amp * sum(np.sin(k * phase) / k for k in range(1, 6)) / 2.3
    F = int(seconds * fps)
    sk = skeleton()
    t = np.arange(F) / fps
    rv = 0.03 * np.sin(2 * np.pi * rng.uniform(0.1, 0.5, (sk.n_joints, 3))[None]
                       * t[:, None, None])
    state_f = seg[np.minimum(t.astype(int), seg.size - 1)]
    rv[:, 4, 2] += 1.3 * state_f  # the arm
    root = np.tile([0.0, 0.95, 0.0], (F, 1))
    save_take(folder, "take1", Motion.from_root(sk, root, quat.from_rotvec(rv), fps), audio, sr)


def test_quantize_command_on_a_tiny_capture(tmp_path, capsys):
    import json

    from kinesics.cli import main

    _state_capture(tmp_path)
    rc = main(["quantize", str(tmp_path), "--codes", "6", "--shifts", "30", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["takes"] == ["take1"] and out["n_frames"] == 1200
    dims = {d["name"]: d for d in out["dimensions"]}
    assert set(dims) >= {"pitch_mean", "intensity_mean"}
    for name in ("pitch_mean", "intensity_mean"):
        assert dims[name]["above_chance"], dims[name]
        assert dims[name]["mi_bits"] > 2 * dims[name]["chance_mean_bits"], dims[name]
    sel = out["selection"]
    assert sel["names"] and all(dims[n]["selected"] for n in sel["names"])
    assert sel["joint_mi_bits"] > sel["joint_chance_p95_bits"]
    # the text form names every dimension and the selection
    assert main(["quantize", str(tmp_path), "--codes", "6", "--shifts", "5",
                 "--raw-mi"]) == 0
    text = capsys.readouterr().out
    assert "selected:" in text and all(n in text for n in dims)
    assert main(["quantize", str(tmp_path / "nowhere")]) == 2
