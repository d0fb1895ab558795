"""The rich feature bank: names, hand-computable values, silence, causality, real speech."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, replace

import numpy as np
import pytest

from kinesics.audio import (
    FEATURE_NAMES,
    Audio,
    ProsodyConfig,
    brief_feature_names,
    describe_latency,
    extract_features,
    feature_names,
    no_pitch_value,
    read_audio,
    samples_at_frames,
)
from kinesics.audio.prosody import AFTER_PAUSE_NAMES, EVENT_NAMES, _plan_for, window_tag
from kinesics.errors import AudioError
from tests.audio.signals import glide, harmonic, sine
from tests.conftest import speech_files

SR = 16000.0
RICH = ProsodyConfig(bank="rich")


def _zeros(seconds: float) -> np.ndarray:
    return np.zeros(int(round(seconds * SR)))


def _by_boundary(x: np.ndarray, cfg: ProsodyConfig = RICH, fps: float = 30.0):
    """Features of ``x`` once per window end: ``(b, track)`` with ``b`` the window end (s) of
    each kept frame (the first frame of each window end)."""
    track = extract_features(Audio(x, SR), fps, cfg)
    plan = _plan_for(SR, cfg)
    k = plan.complete_segments(samples_at_frames(np.arange(track.n_frames), fps, SR))
    first = np.r_[True, k[1:] != k[:-1]]
    b = k * plan.hop_time
    return b[first], track.values[first], track.names


def _col(values: np.ndarray, names: tuple[str, ...], name: str) -> np.ndarray:
    return values[:, names.index(name)]


# ---------------------------------------------------------------- names and config
def test_names_of_the_rich_bank():
    assert feature_names(ProsodyConfig(bank="paper")) == FEATURE_NAMES
    assert feature_names() == feature_names(ProsodyConfig()) == feature_names(RICH)
    names = feature_names(RICH)
    assert names[:5] == FEATURE_NAMES and len(set(names)) == len(names) == 58
    assert names[5:15] == tuple(f"{n}_{t}" for t in ("2s", "4s") for n in FEATURE_NAMES)
    assert names[15:18] == ("intensity_voiced_mean", "intensity_voiced_var", "pitch_range")
    for n in ("intensity_voiced_mean_4s", "pitch_range_2s", "pitch_speech_mean_1s",
              "pitch_speech_var_4s", "intensity_speech_mean_4s", "pitch_slope_500ms",
              "pitch_slope_1s", "loudness_250ms", "loudness_500ms", "loud_rise_z050",
              "loud_rise_z100"):
        assert n in names
    n_int = 5 * len(RICH.integrate_s)
    assert names[-n_int - 7:-n_int] == EVENT_NAMES + AFTER_PAUSE_NAMES
    assert names[-n_int:] == tuple(f"{p}{n}_avg{t}" for t in ("2s", "4s", "8s") for p, n in
                                   (("", "pitch_mean"), ("log_", "pitch_var"),
                                    ("", "intensity_mean"), ("log_", "intensity_var"),
                                    ("", "voiced_share")))
    # the quantizer's pitch/intensity pairing goes by name prefix
    for n in names:
        assert n.startswith(("pitch", "intensity", "log_pitch", "log_intensity")) or n in (
            "voiced_share", "pause_s", "voiced_run_s", "pause_now_s", "since_pause_s") \
            or n.startswith(("voiced_share_", "loudness_", "loud_rise_"))
    # the existing columns stay first, also with a long window
    long = feature_names(replace(RICH, long_window_s=3.0))
    assert long[:10] == feature_names(ProsodyConfig(long_window_s=3.0, bank="paper"))
    assert long[10:] == names[5:]
    few = ProsodyConfig(bank="rich", windows_s=(), speech_windows_s=[2.5],
                        slope_windows_s=(0.25,), loud_windows_s=[0.3], rise_z=[0.25],
                        integrate_s=())
    assert feature_names(few) == (*FEATURE_NAMES, "intensity_voiced_mean",
                                  "intensity_voiced_var", "pitch_range",
                                  "pitch_speech_mean_2500ms", "pitch_speech_var_2500ms",
                                  "intensity_speech_mean_2500ms", "pitch_slope_250ms",
                                  "loudness_300ms", "loud_rise_z025", *EVENT_NAMES,
                                  *AFTER_PAUSE_NAMES)
    # the bank before the brief loudness columns (model files written before them)
    assert feature_names(replace(RICH, loud_windows_s=())) == tuple(
        n for n in names if not n.startswith("loudness_"))
    # ... and before the loudness rises
    assert feature_names(replace(RICH, rise_z=())) == tuple(
        n for n in names if not n.startswith("loud_rise_"))
    # ... and before the columns after a pause
    assert feature_names(replace(RICH, after_pause=False)) == tuple(
        n for n in names if n not in AFTER_PAUSE_NAMES)
    # the gesture triggers' columns: the brief ones, each a column of the bank
    brief = brief_feature_names(RICH)
    assert set(brief) <= set(names) and set(EVENT_NAMES + AFTER_PAUSE_NAMES) <= set(brief)
    assert {"loudness_250ms", "pitch_slope_500ms", "loud_rise_z050"} <= set(brief)
    assert not any(n.endswith(("_2s", "_4s", "_8s")) for n in brief)
    assert brief_feature_names(ProsodyConfig(bank="paper")) == ()
    assert window_tag(2.0) == "2s" and window_tag(0.5) == "500ms" and window_tag(1.25) == "1250ms"


def test_rich_config_is_validated_and_normalised():
    for bad, match in [(dict(bank="fancy"), "bank must be one of 'paper', 'rich'"),
                       (dict(bank=1), "bank must be one of"),
                       (dict(windows_s="2"), "windows_s must be a tuple"),
                       (dict(windows_s=2.0), "windows_s must be a tuple"),
                       (dict(windows_s=(2.0, 0.0)), "windows_s must hold positive"),
                       (dict(speech_windows_s=(True,)), "speech_windows_s must hold positive"),
                       (dict(slope_windows_s=(math.inf,)), "slope_windows_s must hold"),
                       (dict(windows_s=(2.0, 2.0001)), "must not repeat a window"),
                       (dict(slope_windows_s=(0.015,)), "at least two analysis frames"),
                       (dict(final_slope_s=0.01), "at least two analysis frames"),
                       (dict(final_slope_s=0.0), "final_slope_s must be a positive"),
                       (dict(run_gap_s=-1.0), "run_gap_s must be a positive"),
                       (dict(drop_recent_s=math.nan), "drop_recent_s must be a positive"),
                       (dict(drop_before_s="1"), "drop_before_s must be a positive"),
                       (dict(rise_z=0.5), "rise_z must be a tuple of numbers from 0 to 5"),
                       (dict(rise_z=(0.5, -1.0)), "rise_z must be a tuple of numbers"),
                       (dict(rise_z=(True,)), "rise_z must be a tuple of numbers"),
                       (dict(rise_z=(0.5, 0.501)), "rise_z must not repeat a margin"),
                       (dict(rise_hold_s=0.0), "rise_hold_s must be a positive"),
                       (dict(lookback_s=3.0), r"lookback_s \(3 s\) must be at least the "
                                              r"longest speech window \(4 s\)")]:
        with pytest.raises(AudioError, match=match):
            ProsodyConfig(**bad)
    # lists (from TOML or JSON) become tuples: hashable, equal, and the same plan
    listed = ProsodyConfig(bank="rich", windows_s=[2, 4.0], slope_windows_s=[0.5, 1])
    assert listed == RICH and hash(listed) == hash(RICH)
    assert isinstance(listed.windows_s, tuple) and listed.windows_s == (2.0, 4.0)
    assert ProsodyConfig(**json.loads(json.dumps(asdict(RICH)))) == RICH


def test_describe_latency_is_the_same_for_both_banks():
    paper, rich = describe_latency(SR, ProsodyConfig(bank="paper")), describe_latency(SR, RICH)
    for key in ("hop_s", "lookahead_s", "latency_min_s", "latency_max_s", "frame_step_s",
                "window_frames"):
        assert paper[key] == rich[key]
    assert paper["n_features"] == 5 and rich["n_features"] == 58
    assert paper["bank"] == "paper" and rich["bank"] == "rich"
    # a stream keeps the look-back (30 s)
    assert rich["memory_s"] == pytest.approx(30.0)
    assert paper["memory_s"] == pytest.approx(1.0, abs=0.01)


# ---------------------------------------------------------------- the paper's columns stay
@pytest.mark.parametrize("base", [ProsodyConfig(bank="paper"),
                                  ProsodyConfig(bank="paper", semitones=True),
                                  ProsodyConfig(long_window_s=3.0, window_s=0.7, bank="paper")])
def test_rich_bank_keeps_the_paper_columns_bit_for_bit(rng, base):
    x = np.concatenate([glide(140.0, 5.0, 1.7, SR), _zeros(0.6), harmonic(210.0, 1.4, SR)])
    x = x + 0.003 * rng.standard_normal(len(x))
    paper = extract_features(Audio(x, SR), 30.0, base)
    rich = extract_features(Audio(x, SR), 30.0, replace(base, bank="rich"))
    assert rich.names[:paper.n_features] == paper.names
    np.testing.assert_array_equal(rich.values[:, :paper.n_features], paper.values)
    assert np.all(np.isfinite(rich.values))


def test_extra_windows_equal_a_main_window_of_that_length(rng):
    x = np.concatenate([glide(150.0, 4.0, 2.5, SR), _zeros(1.0), harmonic(180.0, 2.0, SR)])
    x = x + 0.003 * rng.standard_normal(len(x))
    rich = extract_features(Audio(x, SR), 30.0, RICH)
    for w, tag in ((2.0, "2s"), (4.0, "4s")):
        main = extract_features(Audio(x, SR), 30.0, ProsodyConfig(bank="rich", window_s=w))
        for n in FEATURE_NAMES + ("intensity_voiced_mean", "intensity_voiced_var",
                                  "pitch_range"):
            np.testing.assert_array_equal(rich.column(f"{n}_{tag}"), main.column(n))


# ---------------------------------------------------------------- hand-computable answers
def test_slope_and_range_of_linear_glides_in_semitones():
    # F0 rises 6 st/s for 2 s (150 -> 300 Hz), then falls 8 st/s for 1.5 s, then 2 s silence
    x = np.concatenate([glide(150.0, 6.0, 2.0, SR), glide(300.0, -8.0, 1.5, SR), _zeros(2.0)])
    for cfg in (RICH, replace(RICH, semitones=True), replace(RICH, semitones=True,
                                                             pitch_reference_hz=100.0)):
        b, v, names = _by_boundary(x, cfg)
        s05, s1 = _col(v, names, "pitch_slope_500ms"), _col(v, names, "pitch_slope_1s")
        rise, fall = (b >= 0.75) & (b <= 2.0), (b >= 2.5) & (b <= 3.5)
        np.testing.assert_allclose(s05[rise], 6.0, atol=0.1)
        np.testing.assert_allclose(s05[fall], -8.0, atol=0.1)
        np.testing.assert_allclose(s1[(b >= 1.25) & (b <= 2.0)], 6.0, atol=0.1)
        np.testing.assert_allclose(s1[(b >= 3.0) & (b <= 3.5)], -8.0, atol=0.1)
        # a linear glide of g st/s over 1 s spans g st: 2 x std = g / sqrt(3)
        rng_ = _col(v, names, "pitch_range")
        np.testing.assert_allclose(rng_[(b >= 1.25) & (b <= 2.0)], 6.0 / math.sqrt(3), atol=0.05)
        np.testing.assert_allclose(_col(v, names, "pitch_range_2s")[b == 2.0],
                                   12.0 / math.sqrt(3), atol=0.05)
        # the fall before the pause is held through the pause; the window slopes go to 0
        final = _col(v, names, "pitch_final_slope")
        np.testing.assert_allclose(final[rise], 6.0, atol=0.1)
        np.testing.assert_allclose(final[b >= 2.75], -8.0, atol=0.1)
        silent = b >= 4.75
        assert silent.sum() >= 3
        np.testing.assert_array_equal(s05[silent], 0.0)
        np.testing.assert_array_equal(_col(v, names, "pitch_range")[silent], 0.0)


def test_pause_and_voiced_run_lengths_of_tone_patterns():
    # tone 1.0 s, gap 0.1 s (bridged), tone 1.0 s, gap 0.5 s, tone 0.75 s, 2 s silence
    x = np.concatenate([harmonic(200.0, 1.0, SR), _zeros(0.1), harmonic(200.0, 1.0, SR),
                        _zeros(0.5), harmonic(200.0, 0.75, SR), _zeros(2.0)])
    b, v, names = _by_boundary(x)
    pause, run = _col(v, names, "pause_s"), _col(v, names, "voiced_run_s")
    tol = 0.03  # Praat's voicing reaches a frame or two past a tone's edges
    assert pause[0] == pytest.approx(30.0) and run[0] == 0.0  # the start reads as silence
    voiced_ends = [(0.0, 2.1, 0.0), (2.6, 3.35, 2.6)]  # (start, end, run start) of each run
    for t0, t1, rs in voiced_ends:
        during = (b > t0 + 0.1) & (b <= t1)
        np.testing.assert_array_equal(pause[during], 0.0)
        np.testing.assert_allclose(run[during], b[during] - rs, atol=tol)
        after = (b > t1 + 0.05) & (b < t1 + 0.5 if t1 < 3 else b < 99)
        assert after.any()
        np.testing.assert_allclose(pause[after], b[after] - t1, atol=tol)
        np.testing.assert_allclose(run[after], t1 - rs, atol=tol)
    # the 0.1 s gap is bridged: the first run is 2.1 s long, not 1.0 s
    assert run[b == 2.25][0] == pytest.approx(2.1, abs=tol)
    # with run_gap_s below 0.1 s the gap ends the run
    b2, v2, _ = _by_boundary(x, replace(RICH, run_gap_s=0.05))
    assert _col(v2, names, "voiced_run_s")[b2 == 2.0][0] == pytest.approx(0.9, abs=tol)
    # a pause longer than lookback_s is capped there; the last run is then forgotten
    short = replace(RICH, lookback_s=5.0)
    x3 = np.concatenate([harmonic(200.0, 1.0, SR), _zeros(6.0)])
    b3, v3, _ = _by_boundary(x3, short)
    p3, r3 = _col(v3, names, "pause_s"), _col(v3, names, "voiced_run_s")
    assert np.all(np.diff(p3[(b3 > 1.2) & (b3 < 6.0)]) == pytest.approx(0.25))
    np.testing.assert_allclose(p3[b3 >= 6.25], 5.0)
    np.testing.assert_array_equal(r3[b3 >= 6.25], 0.0)
    np.testing.assert_array_equal(_col(v3, names, "pitch_final_slope")[b3 >= 6.25], 0.0)


def test_speaking_only_intensity_is_not_diluted_by_pauses():
    # a 220 Hz sine of amplitude 0.1, 0.5 s on, 0.5 s off (digital silence, 30 dB)
    level = 20 * math.log10(0.1 / math.sqrt(2) / 2e-5)  # 71.0 dB, Praat's level of that sine
    s = sine(220.0, 4.0, SR, 0.1)
    x = s * ((np.arange(len(s)) / SR % 1.0) < 0.5)
    b, v, names = _by_boundary(x)
    late = b >= 1.0
    voiced = _col(v, names, "intensity_voiced_mean")[late]
    every = _col(v, names, "intensity_mean")[late]
    share = _col(v, names, "voiced_share")[late]
    np.testing.assert_allclose(voiced, level, atol=0.5)
    assert np.all(_col(v, names, "intensity_voiced_var")[late] < 2.0)
    # all frames: about the share-weighted mean of the tone and the 30 dB floor
    np.testing.assert_allclose(every, share * level + (1 - share) * 30.0, atol=2.5)
    assert np.all(voiced - every > 15.0)
    np.testing.assert_allclose(_col(v, names, "intensity_speech_mean_1s")[late], level, atol=0.5)


def test_intensity_drop_of_a_loud_then_soft_voice():
    # amplitude 0.2 for 2 s then 0.05 (-12.04 dB): at 2.25 s the last 0.25 s is soft and the
    # second before it loud
    x = np.concatenate([sine(220.0, 2.0, SR, 0.2), sine(220.0, 2.0, SR, 0.05)])
    b, v, names = _by_boundary(x)
    drop = _col(v, names, "intensity_drop")
    assert drop[b == 2.25][0] == pytest.approx(20 * math.log10(4), abs=0.6)
    # the before window then fills with the soft voice: 3 of 4 quarters loud at 2.5 s, ...
    for t, share in ((2.5, 0.75), (2.75, 0.5), (3.0, 0.25)):
        assert drop[b == t][0] == pytest.approx(share * 20 * math.log10(4), abs=0.6)
    np.testing.assert_allclose(drop[(b >= 1.5) & (b <= 2.0)], 0.0, atol=0.15)
    np.testing.assert_allclose(drop[b >= 3.5], 0.0, atol=0.15)
    # getting louder is a negative drop
    b2, v2, _ = _by_boundary(x[::-1].copy())
    assert _col(v2, names, "intensity_drop")[b2 == 2.25][0] == pytest.approx(
        -20 * math.log10(4), abs=0.6)


def test_brief_loudness_against_the_speakers_level():
    # amplitude 0.05 for 4 s, then 0.2 (+12.04 dB) for 0.5 s, then 0.05 again
    x = np.concatenate([sine(220.0, 4.0, SR, 0.05), sine(220.0, 0.5, SR, 0.2),
                        sine(220.0, 2.0, SR, 0.05)])
    b, v, names = _by_boundary(x)
    up = 20 * math.log10(4)
    short, half = _col(v, names, "loudness_250ms"), _col(v, names, "loudness_500ms")
    # a steady voice is at its own level
    np.testing.assert_allclose(short[(b >= 1.0) & (b <= 3.75)], 0.0, atol=0.3)
    # at 4.25 s: the last 0.25 s is loud; the level (voiced frames of the last 30 s) is the
    # mean over 4 s soft and 0.25 s loud
    level = 0.25 / 4.25 * up
    assert short[b == 4.25][0] == pytest.approx(up - level, abs=0.6)
    assert half[b == 4.25][0] == pytest.approx(0.5 * up - level, abs=0.6)
    level = 0.5 / 4.5 * up
    assert half[b == 4.5][0] == pytest.approx(up - level, abs=0.6)
    # then soft again: below the level, which now holds the loud stretch
    assert short[b == 5.0][0] == pytest.approx(-0.5 / 5.0 * up, abs=0.6)
    # the same column means the same at another recording level (a relative measure)
    _, v2, _ = _by_boundary(0.25 * x)
    np.testing.assert_allclose(_col(v2, names, "loudness_250ms")[b >= 1.0], short[b >= 1.0],
                               atol=0.3)


def test_loud_rise_times_a_loud_burst_from_its_start():
    """loud_rise_* is the time since the voice became loud (most of the last 0.25 s above
    the speaker's level by z standard deviations), counted frame by frame; a burst shorter
    than that is no rise, and a steady voice never rises (its spread is taken as >= 1 dB)."""
    soft, loud = 0.05, 0.2  # +12 dB for 0.5 s after 4 s
    x = np.concatenate([sine(220.0, 4.0, SR, soft), sine(220.0, 0.5, SR, loud),
                        sine(220.0, 2.0, SR, soft)])
    track = extract_features(Audio(x, SR), 30.0, RICH)
    t = track.times_s()
    lat = describe_latency(SR, RICH)
    for name in ("loud_rise_z050", "loud_rise_z100"):
        rise = track.column(name)
        # no rise before the burst (nor at the start): the look-back value
        np.testing.assert_array_equal(rise[t < 4.0], RICH.lookback_s)
        # the burst starts at 4.0 s; it is loud for 3/4 of 0.25 s about 0.19 s later
        # (Praat's intensity window blurs its edge by a few hundredths)
        after = t > 4.2 + lat["latency_max_s"]
        onset = t[after] - rise[after]
        np.testing.assert_allclose(onset, 4.0 + 0.75 * 0.25, atol=0.05)
        assert np.ptp(onset) < 1e-9  # one rise, and the column grows a frame a frame
        # known only once the features have seen it: never ahead of the frame's time
        seen = rise < RICH.lookback_s
        assert np.all(t[seen] >= 4.0 + 0.75 * 0.25 - 0.05 + lat["latency_min_s"] - 1e-9)
    # the same burst at another recording level gives the same rise (a relative measure)
    quiet = extract_features(Audio(0.25 * x, SR), 30.0, RICH).column("loud_rise_z050")
    np.testing.assert_allclose(quiet, track.column("loud_rise_z050"), atol=0.04)
    # a 0.1 s burst is not loud for most of 0.25 s: no rise
    brief = np.concatenate([sine(220.0, 4.0, SR, soft), sine(220.0, 0.1, SR, loud),
                            sine(220.0, 2.0, SR, soft)])
    np.testing.assert_array_equal(
        extract_features(Audio(brief, SR), 30.0, RICH).column("loud_rise_z050"),
        RICH.lookback_s)
    # a rise is forgotten after lookback_s
    short = replace(RICH, lookback_s=5.0)
    late = extract_features(Audio(np.concatenate([x, sine(220.0, 4.0, SR, soft)]), SR), 30.0,
                            short)
    tl, rl = late.times_s(), late.column("loud_rise_z050")
    assert np.all(rl[(tl > 4.5) & (tl < 9.0)] < 5.0)
    np.testing.assert_array_equal(rl[tl > 9.7], 5.0)


def test_speech_windows_look_back_past_pauses():
    # 2 s at 200 Hz, 3 s of silence, 0.5 s at 300 Hz, silence
    x = np.concatenate([harmonic(200.0, 2.0, SR), _zeros(3.0), harmonic(300.0, 0.5, SR),
                        _zeros(1.0)])
    b, v, names = _by_boundary(x)
    mean1, var1 = _col(v, names, "pitch_speech_mean_1s"), _col(v, names, "pitch_speech_var_1s")
    pause = (b >= 3.25) & (b <= 5.0)
    np.testing.assert_allclose(mean1[pause], 200.0, atol=1.0)  # held through the pause
    assert np.all(var1[pause] < 2.0)
    np.testing.assert_array_equal(_col(v, names, "pitch_mean")[pause], 0.0)  # the window: none
    # after the 300 Hz tone, the last 1 s of voice is 0.5 s at 300 Hz and 0.5 s at 200 Hz
    after = (b >= 5.75) & (b <= 6.5)
    np.testing.assert_allclose(mean1[after], 250.0, atol=3.0)
    np.testing.assert_allclose(var1[after], 2500.0, rtol=0.05)
    # over the last 4 s of voice: 0.5 s at 300, 2 s at 200 (all there is): mean 220 Hz
    np.testing.assert_allclose(_col(v, names, "pitch_speech_mean_4s")[after], 220.0, atol=2.0)
    # in semitones against 200 Hz: the 2 s at 200 Hz read 0 st through the pause
    b2, v2, _ = _by_boundary(x, replace(RICH, semitones=True, pitch_reference_hz=200.0))
    held = (b2 >= 3.25) & (b2 <= 5.0)
    np.testing.assert_allclose(_col(v2, names, "pitch_speech_mean_1s")[held], 0.0, atol=0.05)
    # with a short look-back the held values are forgotten after lookback_s of silence
    b3, v3, names3 = _by_boundary(x, replace(RICH, lookback_s=2.0, speech_windows_s=(1.0,)))
    m3 = _col(v3, names3, "pitch_speech_mean_1s")
    np.testing.assert_allclose(m3[(b3 >= 3.25) & (b3 <= 3.75)], 200.0, atol=1.0)
    np.testing.assert_array_equal(m3[(b3 >= 4.25) & (b3 <= 5.0)], no_pitch_value(RICH))


def test_pause_now_grows_frame_by_frame_through_a_pause():
    """pause_now_s is pause_s plus the features' age in a pause (so it rises every frame, not
    in 0.25 s steps, and never runs ahead of the frame's own time), and 0 while voiced."""
    x = np.concatenate([harmonic(200.0, 1.5, SR), _zeros(1.5)])
    track = extract_features(Audio(x, SR), 30.0, RICH)
    t = track.times_s()
    now, pause = track.column("pause_now_s"), track.column("pause_s")
    inside = (t > 1.9) & (t < 2.9)
    assert np.all(pause[inside] > 0)
    np.testing.assert_allclose(np.diff(now[inside]), 1 / 30.0, atol=1e-9)  # one frame a frame
    # the voice ended at about 1.5 s: pause_now is the time since then, within Praat's edge
    np.testing.assert_allclose(now[inside], t[inside] - 1.5, atol=0.04)
    assert np.all(now[pause == 0] == 0)
    lat = describe_latency(SR, RICH)
    age = now[inside] - pause[inside]
    assert np.all((age >= lat["latency_min_s"] - 1e-9) & (age <= lat["latency_max_s"] + 1e-9))


def test_since_pause_follows_the_last_pause_after_the_voice_resumes():
    """since_pause_s counts from the last pause's start frame by frame, through the pause and
    on after the voice resumes, and pitch_pause_slope keeps the fall before that pause, where
    pause_now_s drops to 0 and pitch_final_slope moves to the new run; once a gap has lasted
    run_gap_s both are pause_now_s and pitch_final_slope, and a shorter gap is no pause."""
    x = np.concatenate([glide(200.0, -4.0, 1.5, SR), _zeros(0.4), harmonic(180.0, 1.6, SR)])
    track = extract_features(Audio(x, SR), 30.0, RICH)
    t = track.times_s()
    since, slope = track.column("since_pause_s"), track.column("pitch_pause_slope")
    now, final = track.column("pause_now_s"), track.column("pitch_final_slope")
    paused = track.column("pause_s") >= RICH.run_gap_s
    np.testing.assert_array_equal(since[paused & (t < 2.5)], now[paused & (t < 2.5)])
    np.testing.assert_array_equal(slope[paused], final[paused])
    after = (t > 2.4) & (t < 3.2) & ~paused  # the voice is back (from 1.9 s)
    assert after.sum() > 10
    np.testing.assert_allclose(np.diff(since[after]), 1 / 30.0, atol=1e-9)
    np.testing.assert_allclose(since[after], t[after] - 1.5, atol=0.05)
    assert np.all(now[after] == 0)
    assert np.all(slope[after] < -3.0)  # the glide fell 4 st a second
    assert np.all(np.abs(final[after]) < 2.0)  # the new run is level
    early = (t > 0.5) & (t < 1.4)  # no pause yet (the start of the audio reads as silence)
    np.testing.assert_array_equal(slope[early], 0.0)
    np.testing.assert_array_equal(since[early], RICH.lookback_s)
    # a gap shorter than run_gap_s inside a run is no pause: the columns go on as before it
    y = np.concatenate([glide(200.0, -4.0, 1.5, SR), _zeros(0.5), harmonic(180.0, 1.1, SR),
                        _zeros(0.16), harmonic(180.0, 1.0, SR)])
    short = extract_features(Audio(y, SR), 30.0, RICH)
    t2, s2 = short.times_s(), short.column("since_pause_s")
    blip = (t2 > 3.0) & (t2 < 3.6)
    gap = short.column("pause_s")[blip]
    assert gap.max() > 0.1 and gap.max() < RICH.run_gap_s  # the features saw the gap
    np.testing.assert_allclose(s2[blip], t2[blip] - 1.5, atol=0.05)
    assert np.all(short.column("pitch_pause_slope")[blip] < -3.0)


def test_silence_gives_documented_finite_values():
    cfg = RICH
    track = extract_features(Audio(_zeros(3.0), SR), 30.0, cfg)
    assert np.all(np.isfinite(track.values))
    expect = {"pause_s": 30.0, "pause_now_s": 30.0, "voiced_run_s": 0.0, "pitch_final_slope": 0.0,
              "intensity_drop": 0.0, "pitch_slope_500ms": 0.0, "pitch_slope_1s": 0.0,
              "pitch_range": 0.0, "pitch_range_4s": 0.0, "intensity_voiced_var": 0.0,
              "intensity_voiced_mean": cfg.intensity_floor_db,
              "intensity_voiced_mean_2s": cfg.intensity_floor_db,
              "intensity_speech_mean_1s": cfg.intensity_floor_db,
              "intensity_mean_4s": cfg.intensity_floor_db,
              "pitch_speech_mean_4s": no_pitch_value(cfg), "pitch_speech_var_4s": 0.0,
              "pitch_mean_2s": no_pitch_value(cfg), "voiced_share_4s": 0.0}
    for name, value in expect.items():
        np.testing.assert_allclose(track.column(name), value, err_msg=name)
    st = extract_features(Audio(_zeros(3.0), SR), 30.0, replace(cfg, semitones=True))
    np.testing.assert_array_equal(st.column("pitch_speech_mean_1s"),
                                  no_pitch_value(replace(cfg, semitones=True)))


def test_rich_bank_is_causal_and_has_the_paper_latency(rng):
    base = np.concatenate([glide(160.0, -3.0, 2.0, SR), _zeros(0.4), harmonic(190.0, 1.6, SR)])
    base = base + 0.01 * rng.standard_normal(len(base))
    a = extract_features(Audio(base, SR), 30.0, RICH)
    for cut_s in (1.37, 2.5):
        other = base.copy()
        cut = int(cut_s * SR)
        other[cut:] = 0.7 * rng.standard_normal(len(other) - cut)
        b = extract_features(Audio(other, SR), 30.0, RICH)
        past = a.times_s() <= cut / SR
        np.testing.assert_array_equal(a.values[past], b.values[past])
        assert not np.array_equal(a.values[~past], b.values[~past])
    # the end of a pause shows in pause_s within the latency bounds, like voiced_share
    x = np.concatenate([_zeros(1.5), harmonic(250.0, 2.0, SR)])
    track = extract_features(Audio(x, SR), 100.0, RICH)
    lat = describe_latency(SR, RICH)
    first = track.times_s()[np.argmax(track.column("pause_s") == 0)]
    assert 1.5 + lat["latency_min_s"] - 0.02 <= first <= 1.5 + lat["latency_max_s"] + 0.02


# ---------------------------------------------------------------- real speech
def test_rich_bank_on_real_speech():
    beat = [p for p in speech_files("beat") if p.name == "2_scott_0_1_1.wav"]
    if not beat:
        pytest.skip("shared BEAT speech not found")
    a = read_audio(beat[0])
    head = Audio(a.samples[:int(30 * a.sample_rate)], a.sample_rate)
    track = extract_features(head, 30.0, RICH)
    assert np.all(np.isfinite(track.values))
    speaking = track.column("voiced_share") > 0.2
    assert speaking.mean() > 0.5
    # loudness while talking is above the all-frame loudness that pauses dilute
    diff = (track.column("intensity_voiced_mean") - track.column("intensity_mean"))[speaking]
    assert np.median(diff) > 1.0
    # speech has pauses and runs of plausible length, and pitch moves a few st/s
    pause, run = track.column("pause_s"), track.column("voiced_run_s")
    assert 0.05 < np.mean(pause > 0.2) < 0.6
    assert 0.3 < np.median(run[run > 0]) < 8.0
    slope = track.column("pitch_slope_500ms")[speaking]
    assert 1.0 < np.median(np.abs(slope)) < 40.0
    assert 1.0 < np.median(track.column("pitch_range")[speaking]) < 12.0


def test_integrated_percepts_by_hand():
    """The moving average over the last W s of voiced feature frames, variances as logs,
    held through silence; the same in any chunking."""
    from kinesics.audio.integrate import FeatureIntegrator

    names = FEATURE_NAMES
    fps = 10.0
    T = 60
    rows = np.zeros((T, 5))
    rows[:, 0] = np.arange(T)  # pitch mean rises 1 per frame
    rows[:, 1] = 100.0  # pitch var: log10 = 2
    rows[:, 2] = 50.0
    rows[:, 3] = 10.0
    rows[:, 4] = 1.0
    rows[20:40, 4] = 0.0  # 2 s of silence
    rows[20:40, 0] = -99.0  # never enters
    integ = FeatureIntegrator(names, fps, (1.0,), 0.2, (0.0, 0.0, 30.0, 0.0, 0.0))
    out = integ.push(rows)
    # frame 15: mean of pitch over frames 6..15 = 10.5; log10(100) = 2
    assert out[15, 0] == pytest.approx(10.5) and out[15, 1] == pytest.approx(2.0)
    # frames 20..29: the window still holds voiced frames 10..19 (fewer each frame)
    assert out[25, 0] == pytest.approx(np.mean(np.arange(16, 20)))
    # frames 30..39: no voiced frame in the last 1 s: held at frame 29's value (19)
    np.testing.assert_allclose(out[30:40, 0], 19.0)
    # voiced share averages every frame, silent ones too
    assert out[25, 4] == pytest.approx(0.4)
    # the first frame: only itself
    assert out[0, 0] == 0.0 and out[0, 2] == 50.0
    # chunked pushes give the same values bit for bit
    again = FeatureIntegrator(names, fps, (1.0,), 0.2, (0.0, 0.0, 30.0, 0.0, 0.0))
    parts = [again.push(rows[a:b]) for a, b in ((0, 1), (1, 1), (1, 7), (7, 33), (33, 60))]
    np.testing.assert_array_equal(np.concatenate(parts), out)
    # before any voice: the silence values
    quiet = FeatureIntegrator(names, fps, (1.0,), 0.2, (0.0, 0.0, 30.0, 0.0, 0.0))
    z = np.zeros((3, 5))
    got = quiet.push(z)
    np.testing.assert_allclose(got[:, :4], [[0.0, -6.0, 30.0, -6.0]] * 3)
