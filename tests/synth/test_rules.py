"""Response rules on hand-made feature tracks give hand-computed schedules."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.errors import KinesicsError
from kinesics.synth.rules import (
    FidgetRule,
    NodRule,
    PostureRule,
    ResponseRule,
    causal_mean,
    fidget_flags,
    nod_onsets,
    posture_states,
    two_means_split,
)


# ---------------------------------------------------------------------------------- posture
def test_posture_follows_thresholds_with_delay():
    x = np.r_[np.zeros(20), np.full(30, 10.0), np.zeros(30)]
    out = posture_states(x, 10.0, low=3.0, high=7.0, hysteresis=0.1, smooth_s=0.0,
                         delay_s=0.5, min_dwell_s=0.0)
    want = np.r_[np.zeros(5), -np.ones(20), np.ones(30), -np.ones(25)].astype(np.int8)
    np.testing.assert_array_equal(out, want)
    assert out.dtype == np.int8


def test_posture_middle_is_neutral_and_states_can_be_mapped():
    x = np.r_[np.full(10, 5.0), np.full(10, 9.0)]
    out = posture_states(x, 10.0, low=3.0, high=7.0, smooth_s=0.0, delay_s=0.0,
                         min_dwell_s=0.0, high_state=-1, low_state=1)
    np.testing.assert_array_equal(out, np.r_[np.zeros(10), -np.ones(10)])


def test_posture_hysteresis():
    # band: enter high above 7.4, leave below 6.6
    x = np.array([5.0, 7.2, 6.8, 7.2, 7.5, 6.7, 6.9, 6.7, 6.5, 7.3])
    out = posture_states(x, 10.0, low=3.0, high=7.0, hysteresis=0.1, smooth_s=0.0,
                         delay_s=0.0, min_dwell_s=0.0)
    np.testing.assert_array_equal(out, [0, 0, 0, 0, 1, 1, 1, 1, 0, 0])


def test_posture_min_dwell_holds_a_state():
    x = np.r_[np.full(5, 5.0), [9.0], np.full(20, 5.0)]
    out = posture_states(x, 10.0, low=3.0, high=7.0, smooth_s=0.0, delay_s=0.0,
                         min_dwell_s=1.0)
    # enters lean-in at frame 5 and must hold it 10 frames (1 s) before going back
    np.testing.assert_array_equal(out, np.r_[np.zeros(5), np.ones(10), np.zeros(11)])
    no_dwell = posture_states(x, 10.0, low=3.0, high=7.0, smooth_s=0.0, delay_s=0.0,
                              min_dwell_s=0.0)
    np.testing.assert_array_equal(no_dwell, np.r_[np.zeros(5), [1], np.zeros(20)])


def test_posture_nan_holds_state_and_smoothing_is_causal():
    x = np.r_[np.full(5, 9.0), np.full(5, np.nan), np.full(5, 9.0)]
    out = posture_states(x, 10.0, low=3.0, high=7.0, smooth_s=0.0, delay_s=0.0,
                         min_dwell_s=0.0)
    np.testing.assert_array_equal(out, np.ones(15))
    m = causal_mean(np.array([1.0, 3.0, np.nan, 5.0, np.nan, np.nan, np.nan]), 3)
    np.testing.assert_allclose(m, [1.0, 2.0, 2.0, 4.0, 5.0, 5.0, np.nan])
    # causal: changing the future never changes the past
    a = np.r_[np.zeros(20), np.full(20, 10.0)]
    b = a.copy()
    b[30:] = 0.0
    pa = posture_states(a, 10.0, low=3, high=7, smooth_s=1.0)
    pb = posture_states(b, 10.0, low=3, high=7, smooth_s=1.0)
    np.testing.assert_array_equal(pa[:30], pb[:30])


def test_posture_bad_input():
    with pytest.raises(KinesicsError, match="low <= high, got low=5.0, high=1.0"):
        posture_states(np.zeros(5), 10.0, low=5.0, high=1.0)
    with pytest.raises(KinesicsError, match="high_state and low_state must differ"):
        posture_states(np.zeros(5), 10.0, low=1.0, high=2.0, high_state=1, low_state=1)
    with pytest.raises(KinesicsError, match="fps must be a positive number, got 0.0"):
        posture_states(np.zeros(5), 0.0, low=1.0, high=2.0)


# ---------------------------------------------------------------------------------- nods
def _stretch(n, f0=120.0, end_st=0.0, ramp=30):
    """n voiced frames at f0, the last `ramp` frames moving linearly by end_st semitones."""
    st = np.zeros(n)
    st[n - ramp:] = np.linspace(0.0, end_st, ramp)
    return f0 * 2.0 ** (st / 12.0)


def _gap(n):
    return np.full(n, np.nan)


def test_nod_after_fall_and_pause():
    fps = 100.0
    p = np.r_[_stretch(100, end_st=-4.0), _gap(30), _stretch(80), _gap(40)]
    on = nod_onsets(p, fps, fall_st=2.0, fall_window_s=0.3, min_pause_s=0.2, delay_s=0.3)
    # first stretch ends at frame 99, pause starts at frame 100 = 1.0 s; nod at 1.3 s.
    # the second stretch is flat: no nod.
    np.testing.assert_allclose(on, [1.3])


def test_no_nod_after_rise_or_small_fall_or_short_pause():
    fps = 100.0
    rise = np.r_[_stretch(100, end_st=+4.0), _gap(40)]
    assert nod_onsets(rise, fps).size == 0
    small = np.r_[_stretch(100, end_st=-1.5), _gap(40)]
    assert nod_onsets(small, fps, fall_st=2.0).size == 0
    short_pause = np.r_[_stretch(100, end_st=-4.0), _gap(10), _stretch(50), _gap(5)]
    assert nod_onsets(short_pause, fps, min_pause_s=0.2).size == 0
    # pause still running at the end of the track, shorter than min_pause: cue not complete
    unfinished = np.r_[_stretch(100, end_st=-4.0), _gap(15)]
    assert nod_onsets(unfinished, fps, min_pause_s=0.2).size == 0


def test_nod_refractory_and_bridged_gaps():
    fps = 100.0
    p = np.r_[_stretch(60, end_st=-3.0), _gap(25), _stretch(60, end_st=-3.0), _gap(25),
              _stretch(60, end_st=-3.0), _gap(30), _stretch(30)]
    on = nod_onsets(p, fps, min_pause_s=0.2, delay_s=0.25, refractory_s=1.0)
    # falls end at frames 59, 144, 229; pauses start 0.60, 1.45, 2.30 s; +0.25 s;
    # the second (1.70) is within 1 s of the first (0.85) and is dropped.
    np.testing.assert_allclose(on, [0.85, 2.55])
    # a short (fricative) gap inside the fall window does not hide the fall
    f = _stretch(100, end_st=-4.0)
    f[80:84] = np.nan
    np.testing.assert_allclose(nod_onsets(np.r_[f, _gap(40)], fps, delay_s=0.3), [1.3])


def test_nod_quiet_frames_count_as_pause_and_causality_is_enforced():
    fps = 100.0
    p = np.r_[_stretch(100, end_st=-4.0), np.full(40, 110.0)]  # "voiced" breath noise
    inten = np.r_[np.full(100, 70.0), np.full(40, 20.0)]
    assert nod_onsets(p, fps).size == 0
    np.testing.assert_allclose(nod_onsets(p, fps, intensity_db=inten, quiet_db=40.0), [1.3])
    with pytest.raises(KinesicsError, match="causal"):
        nod_onsets(p, fps, min_pause_s=0.3, delay_s=0.2)


def test_nod_at_30fps_matches_hand_count():
    fps = 30.0
    # 1 s voiced falling 5 st over its last 9 frames, 0.4 s pause, twice
    one = np.r_[_stretch(30, end_st=-5.0, ramp=9), _gap(12)]
    on = nod_onsets(np.r_[one, one], fps, fall_window_s=0.3, refractory_s=0.5)
    np.testing.assert_allclose(on, [30 / 30 + 0.3, 72 / 30 + 0.3])


# ---------------------------------------------------------------------------------- fidget
def test_fidget_after_flat_voice():
    x = np.r_[np.full(30, 0.5), np.full(30, 50.0)]
    vs = np.ones(60)
    out = fidget_flags(x, vs, 10.0, threshold=2.0, min_flat_s=2.0, hold_s=0.5, delay_s=0.5)
    want = np.zeros(60, dtype=bool)
    want[24:40] = True  # flat long enough at frame 19, held to 34, delayed 5 frames
    np.testing.assert_array_equal(out, want)
    # flat but silent (no voice) is not fidgeting
    assert not fidget_flags(x, np.zeros(60), 10.0, threshold=2.0).any()
    # NaN (no pitch) is not flat
    assert not fidget_flags(np.full(60, np.nan), vs, 10.0, threshold=2.0).any()


# ---------------------------------------------------------------------------------- rule objects
class Track:
    """A minimal FeatureTrack stand-in (names, fps, n_frames, column)."""

    def __init__(self, cols: dict[str, np.ndarray], fps: float):
        self.names = tuple(cols)
        self.values = np.stack([cols[n] for n in self.names], axis=1)
        self.fps = fps
        self.n_frames = self.values.shape[0]

    def column(self, name):
        return self.values[:, self.names.index(name)]


def test_rule_resolves_thresholds_from_quantiles_and_roundtrips():
    rng = np.random.default_rng(0)
    a = Track({"pitch_var": rng.uniform(0, 10, 200), "voiced_share": np.ones(200)}, 10.0)
    b = Track({"pitch_var": rng.uniform(10, 20, 200), "voiced_share": np.ones(200)}, 10.0)
    rule = ResponseRule("t", posture=PostureRule(smooth_s=0.0, split="quantile",
                                                 low_quantile=0.25, high_quantile=0.75),
                        nods=None, fidget=FidgetRule(split="quantile", quantile=0.5))
    assert not rule.resolved
    r = rule.resolve([a, b])
    assert r.resolved
    both = np.r_[a.column("pitch_var"), b.column("pitch_var")]
    assert r.posture.low == pytest.approx(np.quantile(both, 0.25))
    assert r.posture.high == pytest.approx(np.quantile(both, 0.75))
    assert r.fidget.threshold == pytest.approx(np.quantile(both, 0.5))
    again = ResponseRule.from_dict(r.to_dict())
    assert again == r
    with pytest.raises(KinesicsError, match="unknown parameters"):
        ResponseRule.from_dict({"name": "x", "posture": {"colour": 1}})
    with pytest.raises(KinesicsError, match="voice feature"):
        ResponseRule("t", posture=PostureRule(feature="nope", low=0, high=1), nods=None) \
            .posture.states(a)


def test_two_means_thresholds_sit_in_the_gap():
    a = Track({"pitch_var": np.r_[np.full(100, 1.0), np.full(300, 100.0)],
               "voiced_share": np.ones(400)}, 10.0)
    m1, split, m2 = two_means_split(a.column("pitch_var"))
    assert (m1, split, m2) == (1.0, 50.5, 100.0)
    r = PostureRule(smooth_s=0.0, gap_low=0.4, gap_high=0.6).resolve([a])
    assert (r.low, r.high) == pytest.approx((40.6, 60.4))  # quantiles would both be 100
    lg = PostureRule(smooth_s=0.0, log=True).resolve([a])
    assert (lg.low, lg.high) == pytest.approx((0.8, 1.2))  # log10: groups at 0 and 2
    states = lg.states(a)
    np.testing.assert_array_equal(states[5:100], -1)
    np.testing.assert_array_equal(states[120:], 1)
    # silent frames (voiced_share below the minimum) hold the posture
    b = Track({"pitch_var": np.r_[np.full(50, 100.0), np.zeros(50)],
               "voiced_share": np.r_[np.ones(50), np.zeros(50)]}, 10.0)
    np.testing.assert_array_equal(lg.states(b)[5:], 1)


@pytest.mark.parametrize("rise_prob", [0.0, 1.0])
def test_nods_on_synthetic_speech_follow_commanded_falls(rise_prob):
    """Through Praat: every phrase ending in a 6 st fall + pause gets a nod, rises get none."""
    from kinesics.synth.rules import voice_frames
    from kinesics.synth.speech import SpeechStyle, synthesize

    style = SpeechStyle(name="x", final_st=6.0, rise_prob=rise_prob, accent_prob=0.2,
                        pause_s=(0.35, 0.6))
    s = synthesize(style, 12.0, seed=4)
    feats, pitch, inten = voice_frames(s.to_audio(), 30.0)
    rule = NodRule(refractory_s=0.5)
    on = rule.onsets(pitch, 30.0, inten)
    want = s.pauses[1:, 0] + rule.delay_s  # pause starts after each phrase, + delay
    want = want[want < feats.n_frames / 30.0]
    assert want.size >= 3
    if rise_prob == 0.0:
        assert on.size == want.size
        assert np.max(np.abs(on - want)) < 0.07  # about two frames at 30 fps
    else:
        assert on.size == 0


def test_posture_quick_one_way_slow_the_other():
    """delay_up_s moves the changes towards leaning in by their own delay; delay_up_s equal
    to delay_s is the plain delay."""
    from kinesics.synth.rules import posture_states

    x = np.r_[np.zeros(60), np.ones(120), np.zeros(120), np.ones(60)]
    kw = dict(low=0.3, high=0.7, min_dwell_s=0.5)
    plain = posture_states(x, 30.0, delay_s=1.0, **kw)
    same = posture_states(x, 30.0, delay_s=1.0, delay_up_s=1.0, **kw)
    quick = posture_states(x, 30.0, delay_s=1.0, delay_up_s=0.2, **kw)
    np.testing.assert_array_equal(plain, same)
    np.testing.assert_array_equal(np.flatnonzero(np.diff(plain)) + 1, [30, 90, 210, 330])
    np.testing.assert_array_equal(np.flatnonzero(np.diff(quick)) + 1, [30, 66, 210, 306])


def test_gesture_at_loud_speech_and_kinds_are_checked():
    from kinesics.synth.rules import NodRule, loud_onsets

    fps = 30.0
    inten = np.full(300, 60.0)
    inten[100:130] = 80.0  # one loud stretch of 1 s
    pitch = np.full(300, 150.0)
    on = loud_onsets(inten, pitch, fps, quantile=0.95, min_loud_s=0.3, delay_s=0.4)
    np.testing.assert_allclose(on, [(100 + 7) / fps + 0.4])  # 7 of the last 9 frames loud
    rule = NodRule(kind="shake", cue="loud", loud_quantile=0.95, min_loud_s=0.3, delay_s=0.4)
    np.testing.assert_allclose(rule.onsets(pitch, fps, inten), on)
    with pytest.raises(KinesicsError, match="kind"):
        NodRule(kind="wave")
    with pytest.raises(KinesicsError, match="cue"):
        NodRule(cue="never")
