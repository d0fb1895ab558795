"""Prosody features: pitch and intensity accuracy, windowing rules, causality, real speech."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from kinesics.audio import (
    FEATURE_NAMES,
    Audio,
    ProsodyConfig,
    describe_latency,
    extract_features,
    n_frames_for,
    no_pitch_value,
    prosody_frames,
    read_audio,
)
from kinesics.errors import AudioError
from tests.audio.signals import harmonic, pulse_train, sine
from tests.conftest import speech_files

SR = 16000.0


def _settled(track, seconds=1.7):
    """Frames whose whole window lies in the signal (skip the start-up)."""
    return track.times_s() >= seconds


@pytest.mark.parametrize("f0", [100.0, 150.0, 220.0, 310.0, 400.0])
@pytest.mark.parametrize("kind", ["harmonic", "pulses"])
def test_pitch_of_periodic_signals_within_one_percent(f0, kind):
    make = harmonic if kind == "harmonic" else pulse_train
    audio = Audio(make(f0, 3.0, SR), SR)
    track = extract_features(audio, 30.0)
    late = _settled(track)
    pm = track.column("pitch_mean")[late]
    assert np.all(np.abs(pm - f0) / f0 < 0.01), (pm.min(), pm.max())
    assert np.all(track.column("voiced_share")[late] > 0.95)
    assert np.all(track.column("pitch_var")[late] < (0.01 * f0) ** 2)
    raw, _ = prosody_frames(audio, 30.0)
    voiced = raw[~np.isnan(raw)]
    assert len(voiced) > 0.9 * len(raw)
    assert abs(np.median(voiced) - f0) / f0 < 0.01


@pytest.mark.parametrize("sr", [8000.0, 22050.0, 44100.0, 48000.0])
def test_pitch_at_other_sample_rates(sr):
    track = extract_features(Audio(harmonic(200.0, 2.5, sr), sr), 24.0)
    pm = track.column("pitch_mean")[_settled(track)]
    assert np.all(np.abs(pm - 200.0) < 2.0)


def test_silence_gives_finite_floor_features():
    cfg = ProsodyConfig(bank="paper")
    track = extract_features(Audio(np.zeros(int(3 * SR)), SR), 30.0, cfg)
    assert track.names == FEATURE_NAMES
    assert np.all(np.isfinite(track.values))
    np.testing.assert_array_equal(track.column("voiced_share"), 0.0)
    np.testing.assert_array_equal(track.column("intensity_mean"), cfg.intensity_floor_db)
    np.testing.assert_array_equal(track.column("intensity_var"), 0.0)
    np.testing.assert_array_equal(track.column("pitch_mean"), no_pitch_value(cfg))
    np.testing.assert_array_equal(track.column("pitch_var"), 0.0)
    raw_p, raw_i = prosody_frames(Audio(np.zeros(int(3 * SR)), SR), 30.0)
    assert np.all(np.isnan(raw_p)) and np.all(raw_i == cfg.intensity_floor_db)


def test_no_pitch_value_is_below_every_real_pitch():
    assert no_pitch_value(ProsodyConfig()) == 0.0
    st = ProsodyConfig(semitones=True)
    # the lowest pitch relative to the highest possible reference
    assert no_pitch_value(st) < 12 * math.log2(st.pitch_floor_hz / st.pitch_ceiling_hz)


def test_intensity_rises_6db_per_doubling():
    means = []
    for amp in (0.02, 0.04, 0.08, 0.16):
        t = extract_features(Audio(sine(440.0, 2.5, SR, amp), SR), 30.0)
        late = t.column("intensity_mean")[_settled(t)]
        assert np.ptp(late) < 0.05
        means.append(late.mean())
    steps = np.diff(means)
    np.testing.assert_allclose(steps, 20 * np.log10(2), atol=0.05)
    # and the absolute level is Praat's: a sine of amplitude A is 20 log10(A / sqrt(2) / 2e-5)
    assert means[0] == pytest.approx(20 * np.log10(0.02 / np.sqrt(2) / 2e-5), abs=0.2)


def test_unvoiced_frames_never_enter_pitch_statistics():
    # 200 Hz tone bursts of 0.25 s with 0.25 s digital silence between them
    x = harmonic(200.0, 4.0, SR)
    gate = (np.arange(len(x)) / SR % 0.5) < 0.25
    track = extract_features(Audio(x * gate, SR), 30.0)
    late = _settled(track, 2.0)
    share = track.column("voiced_share")[late]
    assert np.all((share > 0.35) & (share < 0.65))
    # were the zeros of unvoiced frames averaged in, the mean would be near 100 Hz
    np.testing.assert_allclose(track.column("pitch_mean")[late], 200.0, rtol=0.01)
    assert np.all(track.column("pitch_var")[late] < 4.0)


def test_window_without_voice_reports_no_pitch_not_a_held_value():
    x = np.concatenate([harmonic(180.0, 2.0, SR), np.zeros(int(2.5 * SR))])
    cfg = ProsodyConfig()
    track = extract_features(Audio(x, SR), 30.0, cfg)
    t = track.times_s()
    late = t > 2.0 + 1.0 + describe_latency(SR, cfg)["latency_max_s"]
    assert late.sum() > 10
    np.testing.assert_array_equal(track.column("voiced_share")[late], 0.0)
    np.testing.assert_array_equal(track.column("pitch_mean")[late], 0.0)
    np.testing.assert_array_equal(track.column("intensity_mean")[late], cfg.intensity_floor_db)
    assert np.any(np.abs(track.column("pitch_mean") - 180.0) < 2)


def test_variance_of_a_pitch_step():
    # 150 Hz then 300 Hz: a window straddling the step has a large variance; after, none
    x = np.concatenate([harmonic(150.0, 2.0, SR), harmonic(300.0, 2.0, SR)])
    track = extract_features(Audio(x, SR), 30.0)
    var = track.column("pitch_var")
    mean = track.column("pitch_mean")
    t = track.times_s()
    mixed = (t > 2.6) & (t < 2.9)  # window holds both pitches
    assert np.all(var[mixed] > 1000) and np.all((mean[mixed] > 160) & (mean[mixed] < 290))
    assert np.all(var[t > 3.7] < 10) and np.all(np.abs(mean[t > 3.7] - 300) < 3)


def test_semitones_against_a_fixed_reference_and_running_median():
    x = np.concatenate([harmonic(200.0, 3.0, SR), harmonic(400.0, 2.0, SR)])
    fixed = extract_features(Audio(x, SR), 30.0, ProsodyConfig(semitones=True,
                                                               pitch_reference_hz=200.0))
    t = fixed.times_s()
    pm = fixed.column("pitch_mean")
    np.testing.assert_allclose(pm[(t > 1.7) & (t < 3.0)], 0.0, atol=0.15)
    np.testing.assert_allclose(pm[t > 4.7], 12.0, atol=0.15)
    # running median: after 3 s at 200 Hz the median is still 200 Hz during the first 400 Hz s
    run = extract_features(Audio(x, SR), 30.0, ProsodyConfig(semitones=True))
    rm = run.column("pitch_mean")
    np.testing.assert_allclose(rm[(t > 1.7) & (t < 3.0)], 0.0, atol=0.15)
    np.testing.assert_allclose(rm[(t > 4.7) & (t < 4.9)], 12.0, atol=0.15)
    # variance is in semitones^2: a constant pitch has none
    assert np.all(run.column("pitch_var")[(t > 1.7) & (t < 3.0)] < 0.01)
    hz = extract_features(Audio(x, SR), 30.0)
    np.testing.assert_array_equal(hz.column("intensity_mean"), run.column("intensity_mean"))


def test_causality_future_audio_does_not_change_past_frames(rng):
    base = harmonic(170.0, 4.0, SR) * (1 + 0.5 * np.sin(np.arange(int(4 * SR)) / SR * 3))
    base = base + 0.01 * rng.standard_normal(len(base))
    for cut_s in (1.37, 2.5, 3.01):
        other = base.copy()
        cut = int(cut_s * SR)
        other[cut:] = 0.7 * rng.standard_normal(len(other) - cut)
        a = extract_features(Audio(base, SR), 30.0)
        b = extract_features(Audio(other, SR), 30.0)
        past = a.times_s() <= cut / SR
        np.testing.assert_array_equal(a.values[past], b.values[past])
        assert not np.array_equal(a.values[~past], b.values[~past])
    # also a shorter file (end of file after t) gives the same frames up to t
    short = extract_features(Audio(base[:int(2.2 * SR)], SR), 30.0)
    np.testing.assert_array_equal(short.values, a.values[:short.n_frames])


@pytest.mark.parametrize("fps", [30.0, 24.0, 1 / 0.041667, 29.97, 60.0, 7.3])
def test_any_fps(fps):
    audio = Audio(harmonic(220.0, 2.3, SR), SR)
    track = extract_features(audio, fps)
    assert track.n_frames == n_frames_for(audio.n_samples, SR, fps)
    assert track.fps == fps and track.start_s == 0.0
    raw_p, raw_i = prosody_frames(audio, fps)
    assert raw_p.shape == raw_i.shape == (track.n_frames,)


def test_latency_bounds_hold():
    # the step from silence to a tone shows in the features within [lookahead, lookahead+hop]
    cfg = ProsodyConfig()
    x = np.concatenate([np.zeros(int(1.5 * SR)), harmonic(250.0, 2.0, SR)])
    track = extract_features(Audio(x, SR), 100.0, cfg)
    lat = describe_latency(SR, cfg)
    first = track.times_s()[np.argmax(track.column("voiced_share") > 0)]
    assert 1.5 + lat["latency_min_s"] - 0.02 <= first <= 1.5 + lat["latency_max_s"] + 0.02


def test_window_length_is_configurable():
    x = np.concatenate([harmonic(150.0, 2.0, SR), np.zeros(int(3 * SR))])
    short = extract_features(Audio(x, SR), 30.0, ProsodyConfig(window_s=0.5))
    long = extract_features(Audio(x, SR), 30.0, ProsodyConfig(window_s=2.0))
    # the voice leaves a 0.5 s window ~1.5 s earlier than a 2 s one
    t = short.times_s()
    gone_short = t[(t > 2) & (short.column("voiced_share") == 0)][0]
    gone_long = t[(t > 2) & (long.column("voiced_share") == 0)][0]
    assert gone_long - gone_short == pytest.approx(1.5, abs=0.1)


def test_shorter_than_window_is_a_clear_error():
    with pytest.raises(AudioError, match=r"lasts 0\.800 s, shorter than the 1 s feature window"):
        extract_features(Audio(np.zeros(int(0.8 * SR)), SR), 30.0)
    extract_features(Audio(np.zeros(int(0.8 * SR)), SR), 30.0, ProsodyConfig(window_s=0.5))


def test_bad_arguments():
    audio = Audio(np.zeros(int(2 * SR)), SR)
    with pytest.raises(AudioError, match="fps must be positive"):
        extract_features(audio, 0.0)
    for bad in (dict(pitch_floor_hz=0), dict(pitch_ceiling_hz=50.0), dict(window_s=-1),
                dict(time_step_s=1.0), dict(intensity_floor_db=math.nan),
                dict(context_s=-0.1), dict(analysis_rate_hz=500.0),
                dict(pitch_reference_hz=0.0)):
        with pytest.raises(AudioError, match="ProsodyConfig"):
            ProsodyConfig(**bad)
    with pytest.raises(AudioError, match="too low for a pitch ceiling"):
        extract_features(Audio(np.zeros(2000), 1000.0), 30.0)


def test_threads_share_praat_safely():
    audios = [Audio(harmonic(f, 1.5, SR), SR) for f in (120.0, 240.0, 330.0)]
    expected = [extract_features(a, 30.0).values for a in audios]
    results: dict[int, np.ndarray] = {}

    def work(i):
        for _ in range(3):
            results[i] = extract_features(audios[i], 30.0).values

    threads = [threading.Thread(target=work, args=(i,)) for i in range(3)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for i in range(3):
        np.testing.assert_array_equal(results[i], expected[i])


def _ravdess(emotion: str, intensity: str):
    out = []
    for p in speech_files("ravdess"):
        fields = p.name.split("_")[0].split("-")
        if fields[2] == emotion and fields[3] == intensity:
            out.append(p)
    return out


def test_ravdess_strong_anger_is_louder_and_more_varied_than_neutral():
    angry, neutral = _ravdess("05", "02"), _ravdess("01", "01")
    if not angry or not neutral:
        pytest.skip("shared RAVDESS speech not found")

    def summary(path):
        track = extract_features(read_audio(path), 30.0)
        speech = track.column("voiced_share") > 0.2
        return (np.median(track.column("intensity_mean")[speech]),
                np.median(track.column("pitch_var")[speech]),
                np.median(track.column("pitch_mean")[speech]))

    a = np.array([summary(p) for p in angry])
    n = np.array([summary(p) for p in neutral])
    assert a[:, 0].min() > n[:, 0].max() + 6.0  # dB
    assert a[:, 1].min() > 3 * n[:, 1].max()  # Hz^2
    assert a[:, 2].min() > n[:, 2].max()  # raised F0 in anger


def test_real_speech_inputs_of_every_kind(tmp_path):
    import soundfile as sf
    from scipy.signal import resample_poly

    beat = [p for p in speech_files("beat") if p.name == "2_scott_0_1_1.wav"]
    rav = speech_files("ravdess")
    if not beat or not rav:
        pytest.skip("shared speech data not found")
    a = read_audio(beat[0])  # 16 kHz 32-bit float
    head = Audio(a.samples[:int(8 * a.sample_rate)], a.sample_rate)
    t16 = extract_features(head, 30.0)
    p8 = tmp_path / "speech8k.wav"  # the same speech as an 8 kHz 16-bit file
    sf.write(str(p8), resample_poly(head.samples, 1, 2), 8000, subtype="PCM_16")
    t8 = extract_features(read_audio(p8), 30.0)
    for t in (t16, t8):
        assert np.all(np.isfinite(t.values))
        assert 0.2 < t.column("voiced_share").mean() < 0.9
    speech = (t16.column("voiced_share") > 0.3) & (t8.column("voiced_share") > 0.3)
    assert speech.sum() > 50
    assert np.median(np.abs(t16.column("pitch_mean")[speech] - t8.column("pitch_mean")[speech])
                     / t16.column("pitch_mean")[speech]) < 0.03
    st = extract_features(read_audio(rav[0]), 30.0)  # 48 kHz stereo, mixed down
    one = extract_features(read_audio(rav[0], channel=1), 30.0)
    assert st.n_frames == one.n_frames and np.all(np.isfinite(one.values))
