"""The sync stimulus: layout, cue waveform, and that the detector finds its cues."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from kinesics.capture.countdown import CUE_DURATION_S, cue_waveform, make_stimulus
from kinesics.capture.sync import cue_scores, detect_audio_cues, find_audio_cues
from kinesics.errors import CaptureError
from tests.capture.synthetic import _Speech, fake_speech


@pytest.fixture(scope="module")
def stimulus():
    sp = fake_speech(6.0, 16000.0, seed=3)
    x, sr, meta = make_stimulus(_Speech(sp, 16000.0))
    return sp, x, sr, meta


def test_layout_and_speech_copied(stimulus):
    sp, x, sr, meta = stimulus
    assert sr == 16000.0
    i0 = int(round(meta["speech_start_s"] * sr))
    assert meta["speech_start_s"] == pytest.approx(meta["start_cue_s"] + 2.0, abs=1 / sr)
    np.testing.assert_array_equal(x[i0:i0 + sp.size], sp)
    assert meta["speech_end_s"] - meta["speech_start_s"] == pytest.approx(sp.size / sr)
    tones = np.array(meta["tone_times_s"])
    assert tones.size == 6
    np.testing.assert_allclose(np.diff(tones[:3]), 1.0, atol=1 / sr)
    np.testing.assert_allclose(np.diff(tones[3:]), 1.0, atol=1 / sr)
    assert meta["start_cue_s"] == pytest.approx(tones[2] + 1.0, abs=1 / sr)
    assert meta["end_cue_s"] == pytest.approx(tones[5] + 1.0, abs=1 / sr)
    assert tones[3] == pytest.approx(meta["speech_end_s"] + 1.0, abs=1 / sr)
    assert x.size / sr == pytest.approx(meta["end_cue_s"] + 2.0, abs=2 / sr)
    assert np.max(np.abs(x)) == pytest.approx(0.8, abs=1e-3)  # the cue's level, unclipped
    # the cue itself sits at the recorded onset
    c = int(round(meta["start_cue_s"] * sr))
    np.testing.assert_allclose(x[c:c + 50], 0.8 * cue_waveform(sr)[:50], atol=1e-12)
    assert np.all(x[c - 200:c] == 0)  # silence before the cue: its onset is sharp


def test_cue_waveform_is_broadband_and_sharp():
    sr = 16000.0
    c = cue_waveform(sr)
    assert c.size == round(CUE_DURATION_S * sr)
    spec = np.abs(np.fft.rfft(c, 4096))
    f = np.fft.rfftfreq(4096, 1 / sr)
    band = (f > 600) & (f < 3400)
    assert spec[band].min() > 0.2 * spec[band].max()  # flat over the sweep
    ac = np.correlate(c, c, mode="full")
    mid = ac.size // 2
    side = np.abs(np.concatenate([ac[:mid - 8], ac[mid + 9:]]))
    assert side.max() < 0.5 * ac[mid]  # one sharp matched-filter peak
    with pytest.raises(CaptureError, match="8000 Hz"):
        cue_waveform(4000.0)


def test_detector_finds_the_stimulus_cues_exactly(stimulus):
    _, x, sr, meta = stimulus
    s, e = detect_audio_cues(x, sr)
    assert s == pytest.approx(meta["start_cue_s"], abs=0.5 / sr)
    assert e == pytest.approx(meta["end_cue_s"], abs=0.5 / sr)
    times, scores = find_audio_cues(x, sr)
    assert times.size == 2 and np.all(scores > 0.99)


def test_tones_and_speech_do_not_look_like_the_cue(stimulus):
    sp, x, sr, meta = stimulus
    score, _ = cue_scores(x, sr)
    c0 = int(round(meta["start_cue_s"] * sr))
    c1 = int(round(meta["end_cue_s"] * sr))
    far = np.ones(score.size, bool)
    for c in (c0, c1):
        far[max(0, c - 800):c + 800] = False
    assert score[far].max() < 0.4


def test_cue_found_in_a_recording_at_another_rate(stimulus):
    """Stimulus at 48 kHz, recorded at 16 kHz: the cue waveform is defined at any rate."""
    sp = fake_speech(4.0, 48000.0, seed=1)
    x, sr, meta = make_stimulus(_Speech(sp, 48000.0))
    y = signal.resample_poly(x, 1, 3)
    s, e = detect_audio_cues(y, 16000.0)
    assert s == pytest.approx(meta["start_cue_s"], abs=2e-4)
    assert e == pytest.approx(meta["end_cue_s"], abs=2e-4)


def test_bad_inputs():
    with pytest.raises(CaptureError, match="8000 Hz"):
        make_stimulus(_Speech(np.zeros(100), 4000.0))
    with pytest.raises(CaptureError, match="mono"):
        make_stimulus(_Speech(np.zeros((0,)), 16000.0))
    with pytest.raises(CaptureError, match="non-finite"):
        make_stimulus(_Speech(np.array([0.0, np.nan]), 16000.0))
    with pytest.raises(CaptureError, match="count"):
        make_stimulus(_Speech(np.zeros(100), 16000.0), count=0)
