"""The speech synthesiser: Praat tracks the commanded pitch, pauses are quiet, styles differ."""

from __future__ import annotations

import numpy as np
import parselmouth
import pytest
from scipy.ndimage import binary_erosion

from kinesics.errors import KinesicsError
from kinesics.synth.speech import STYLES, SpeechStyle, synthesize, synthesize_script


def praat_pitch(s):
    snd = parselmouth.Sound(s.samples, sampling_frequency=s.sample_rate)
    p = snd.to_pitch_ac(time_step=0.01, pitch_floor=75.0, pitch_ceiling=600.0)
    f = p.selected_array["frequency"].copy()
    f[f == 0] = np.nan
    return p.xs(), f


def praat_intensity(s):
    snd = parselmouth.Sound(s.samples, sampling_frequency=s.sample_rate)
    it = snd.to_intensity(minimum_pitch=75.0, time_step=0.01)
    return it.xs(), it.values[0]


def at(s, times, arr):
    """Per-frame ground truth of ``s`` at ``times`` (nearest 10 ms frame)."""
    k = np.clip(np.round(times / s.frame_step_s).astype(int), 0, arr.shape[0] - 1)
    return arr[k]


@pytest.mark.parametrize("style", ["varied", "angry", "calming", "monotonous"])
def test_praat_tracks_commanded_f0(style):
    s = synthesize(style, 4.0, seed=7)
    t, f = praat_pitch(s)
    # voiced frames well inside voiced stretches (30 ms from any voicing edge)
    inner = binary_erosion(s.voiced, np.ones(7, dtype=bool))
    sel = at(s, t, inner)
    assert sel.sum() > 100
    cmd = np.interp(t, s.times_s(), np.nan_to_num(s.f0_hz))[sel]
    tracked = f[sel]
    assert np.mean(np.isfinite(tracked)) > 0.95, "Praat must find voicing where commanded"
    err = np.abs(tracked[np.isfinite(tracked)] / cmd[np.isfinite(tracked)] - 1.0)
    assert np.median(err) < 0.03
    assert np.percentile(err, 90) < 0.05  # no octave jumps


def test_pauses_are_unvoiced_and_quiet():
    s = synthesize("neutral", 6.0, seed=3)
    assert s.pauses.shape[0] >= 3
    t, f = praat_pitch(s)
    ti, inten = praat_intensity(s)
    in_pause = np.zeros_like(t, dtype=bool)
    in_pause_i = np.zeros_like(ti, dtype=bool)
    for a, b in s.pauses:
        if b - a > 0.1:
            in_pause |= (t > a + 0.04) & (t < b - 0.04)
            in_pause_i |= (ti > a + 0.04) & (ti < b - 0.04)
    assert in_pause.sum() > 20
    assert np.mean(np.isfinite(f[in_pause])) < 0.05
    voiced_i = at(s, ti, s.voiced)
    assert np.median(inten[voiced_i]) - np.median(inten[in_pause_i]) > 35.0
    # the commanded truth agrees: no voicing inside pauses
    assert not np.any(at(s, t[in_pause], s.voiced))


def test_voiced_level_matches_style_level():
    for name in ("calming", "angry"):
        s = synthesize(name, 3.0, seed=1)
        mask = np.repeat(s.voiced, int(s.sample_rate * s.frame_step_s))[: s.n_samples]
        rms_db = 20 * np.log10(np.sqrt(np.mean(s.samples[: mask.shape[0]][mask] ** 2)))
        assert abs(rms_db - STYLES[name].level_dbfs) < 1.5


def _st_var(s):
    _, f = praat_pitch(s)
    st = 12 * np.log2(f[np.isfinite(f)] / 100.0)
    return np.var(st), np.median(f[np.isfinite(f)])


def test_styles_differ_in_expected_features():
    v_var, _ = _st_var(synthesize("varied", 6.0, seed=2))
    m_var, _ = _st_var(synthesize("monotonous", 6.0, seed=2))
    assert v_var / m_var > 10.0

    calm = synthesize("calm", 5.0, seed=4)
    angry = synthesize("angry", 5.0, seed=4)
    _, ic = praat_intensity(calm)
    _, ia = praat_intensity(angry)
    assert np.median(ia[ia > 40]) - np.median(ic[ic > 40]) > 6.0
    a_var, a_med = _st_var(angry)
    c_var, c_med = _st_var(calm)
    assert a_var > 2 * c_var and a_med > 1.4 * c_med

    en = synthesize("energetic", 6.0, seed=5)
    ca = synthesize("calming", 6.0, seed=5)

    def n_voiced_runs(s):
        v = s.voiced.astype(int)
        return int(np.sum(np.diff(v) == 1))

    assert n_voiced_runs(en) > 1.4 * n_voiced_runs(ca)  # faster syllable rate
    _, e_med = _st_var(en)
    _, k_med = _st_var(ca)
    assert e_med > 1.5 * k_med
    _, ie = praat_intensity(en)
    _, ik = praat_intensity(ca)
    assert np.median(ie[ie > 35]) - np.median(ik[ik > 35]) > 8.0


def test_deterministic_per_seed():
    a = synthesize("varied", 2.0, seed=11)
    b = synthesize("varied", 2.0, seed=11)
    c = synthesize("varied", 2.0, seed=12)
    np.testing.assert_array_equal(a.samples, b.samples)
    np.testing.assert_array_equal(a.f0_hz, b.f0_hz)
    assert not np.array_equal(a.samples, c.samples)


def test_shapes_and_bounds():
    s = synthesize("energetic", 2.5, sample_rate=22050, seed=0)
    assert s.n_samples == round(2.5 * 22050)
    assert s.f0_hz.shape == s.voiced.shape == s.level_db.shape == (251,)
    assert np.all(np.isnan(s.f0_hz[~s.voiced])) and np.all(np.isfinite(s.f0_hz[s.voiced]))
    assert np.max(np.abs(s.samples)) < 1.0
    lo, hi = STYLES["energetic"].f0_range_hz
    assert np.nanmin(s.f0_hz) >= lo and np.nanmax(s.f0_hz) <= hi
    assert np.all(s.pauses[:, 1] > s.pauses[:, 0])
    assert s.pauses[-1, 1] == pytest.approx(2.5)  # ends in a pause


def test_final_fall_commanded():
    # a style whose phrases always end falling by 6 st: the last 0.25 s of each phrase falls
    style = SpeechStyle(name="faller", accent_prob=0.0, final_st=6.0, rise_prob=0.0,
                        wander_st=0.0, declination_st_per_s=0.0)
    s = synthesize(style, 5.0, seed=1)
    t = s.times_s()
    falls = []
    for a, _ in s.pauses[1:]:
        k_end = int(np.round(a / 0.01)) - 1
        if not s.voiced[k_end] or not s.voiced[k_end - 25]:
            continue
        falls.append(12 * np.log2(s.f0_hz[k_end - 25] / s.f0_hz[k_end]))
    assert falls and min(falls) > 3.0
    assert t.shape == s.f0_hz.shape


def test_script_concatenates_and_records_segments():
    s = synthesize_script([("varied", 3.0), ("monotonous", 2.0), ("varied", 2.5)], seed=4)
    assert s.n_samples == 16000 * 7.5
    assert [seg.style for seg in s.segments] == ["varied", "monotonous", "varied"]
    assert [seg.start_s for seg in s.segments] == [0.0, 3.0, 5.0]
    assert s.segments[-1].end_s == pytest.approx(7.5)
    # each part ends in a pause, so a pause spans every style change
    for seg in s.segments[1:]:
        assert np.any((s.pauses[:, 0] < seg.start_s) & (s.pauses[:, 1] > seg.start_s))
    assert np.all(np.diff(s.pauses[:, 0]) > 0)
    f0 = s.f0_hz
    st_mono = np.nanstd(f0[300:500])
    st_var = np.nanstd(f0[:300])
    assert st_var > 5 * st_mono
    # same as synthesising the part alone with the derived seed
    again = synthesize_script([("varied", 3.0), ("monotonous", 2.0), ("varied", 2.5)], seed=4)
    np.testing.assert_array_equal(s.samples, again.samples)


def test_bad_input_raises():
    with pytest.raises(KinesicsError, match="unknown speech style"):
        synthesize("whispery", 2.0)
    with pytest.raises(KinesicsError, match="too short"):
        synthesize("neutral", 0.3)
    with pytest.raises(KinesicsError, match="positive"):
        synthesize("neutral", -1.0)
    with pytest.raises(KinesicsError, match="needs at least one"):
        synthesize_script([])


def test_write_wav_roundtrip(tmp_path):
    import soundfile

    s = synthesize("calm", 1.5, seed=0)
    p = tmp_path / "x.wav"
    s.write_wav(p)
    x, sr = soundfile.read(p)
    assert sr == 16000 and x.shape == s.samples.shape
    assert np.max(np.abs(x - s.samples)) < 1e-4


def test_styles_differ_in_the_model_features():
    """The contrasts show in kinesics.audio's windowed features (what the model sees)."""
    from kinesics.audio import extract_features

    def med(style, col):
        s = synthesize(style, 8.0, seed=9)
        f = extract_features(s.to_audio(), 30.0)
        return float(np.median(f.column(col)[45:]))  # after the first 1.5 s

    assert med("varied", "pitch_var") > 20 * med("monotonous", "pitch_var")
    assert med("angry", "pitch_var") > 10 * med("calm", "pitch_var")
    assert med("angry", "pitch_mean") > 1.5 * med("calm", "pitch_mean")
    assert med("angry", "intensity_mean") - med("calm", "intensity_mean") > 6.0
    assert med("energetic", "intensity_mean") - med("calming", "intensity_mean") > 6.0
