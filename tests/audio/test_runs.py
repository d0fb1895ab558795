"""Issue 19: analysing runs of segments at once gives the old one-segment values bit for bit.

The reference is the pre-issue-19 analysis, kept verbatim in ``reference_prosody.py`` (one
Praat pitch and intensity call per segment); both are computed here on real speech.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.signal import resample_poly

from kinesics.audio import (
    Audio,
    ProsodyConfig,
    StreamingExtractor,
    features_and_frames,
    prosody,
    read_audio,
)
from kinesics.audio.prosody import _plan_for
from tests.audio.reference_prosody import use_reference


def _speech(speech_dir, folder: str, seconds: float) -> Audio:
    files = sorted((speech_dir / folder).glob("*.wav"))
    first = read_audio(files[0])
    x = np.concatenate([read_audio(f).samples for f in files])
    n = int(seconds * first.sample_rate)
    return Audio(np.tile(x, n // len(x) + 1)[:n], first.sample_rate)


def _both(audio: Audio, fps: float, cfg: ProsodyConfig, monkeypatch):
    new = features_and_frames(audio, fps, cfg)
    with monkeypatch.context() as mp:
        use_reference(mp)
        ref = features_and_frames(audio, fps, cfg)
    return new, ref


def _count_shared(monkeypatch) -> list[int]:
    """Count the runs analysed by the shared pitch path (so a test knows it ran)."""
    calls: list[int] = []
    real = prosody._shared_pitch

    def counting(plan, x, n, silence):
        out = real(plan, x, n, silence)
        if out is not None:
            calls.append(n)
        return out

    monkeypatch.setattr(prosody, "_shared_pitch", counting)
    return calls


CONFIGS = [ProsodyConfig(),
           ProsodyConfig(bank="paper", semitones=True),
           ProsodyConfig(semitones=True, long_window_s=3.0)]


@pytest.mark.parametrize("cfg", CONFIGS)
def test_runs_equal_the_one_segment_analysis_on_real_speech(speech_dir, cfg, monkeypatch):
    audio = _speech(speech_dir, "beat", 45.0)  # 16 kHz
    calls = _count_shared(monkeypatch)
    new, ref = _both(audio, 30.0, cfg, monkeypatch)
    assert sum(calls) >= 170  # the shared path analysed (nearly) every segment
    np.testing.assert_array_equal(new[0].values, ref[0].values)  # bit for bit
    np.testing.assert_array_equal(new[1], ref[1])  # raw pitch (NaN where unvoiced)
    np.testing.assert_array_equal(new[2], ref[2])
    assert np.isfinite(new[1]).mean() > 0.3  # real speech: voiced frames to get right


@pytest.mark.parametrize(("folder", "rate"), [("ravdess", None), ("emodb", None),
                                              ("zeggs", 22050.0), ("emodb", 8000.0)])
def test_runs_equal_the_one_segment_analysis_at_other_rates(speech_dir, folder, rate,
                                                            monkeypatch):
    """48 kHz (decimated to 16 kHz), German speech, and rates where the run's grid does not
    line up (22.05 kHz: one call per segment) or only the pitch one does (8 kHz)."""
    audio = _speech(speech_dir, folder, 25.0)
    if rate is not None:
        y = resample_poly(audio.samples, int(rate), int(audio.sample_rate))
        audio = Audio(np.clip(y, -1.0, 1.0), rate)
    new, ref = _both(audio, 1 / 0.041667, ProsodyConfig(), monkeypatch)
    np.testing.assert_array_equal(new[0].values, ref[0].values)
    np.testing.assert_array_equal(new[1], ref[1])
    np.testing.assert_array_equal(new[2], ref[2])


def test_stream_in_blocks_equals_the_one_segment_analysis(speech_dir, monkeypatch):
    """Live blocks (one segment per push) and long blocks (runs) agree with the reference."""
    audio = _speech(speech_dir, "zeggs", 30.0)
    cfg = ProsodyConfig()
    with monkeypatch.context() as mp:
        use_reference(mp)
        ref = features_and_frames(audio, 30.0, cfg)[0].values
    rng = np.random.default_rng(4)
    for sizes in ([1600], [int(s) for s in rng.integers(1, 120000, size=200)]):
        ex = StreamingExtractor(audio.sample_rate, 30.0, cfg)
        parts, i, j = [], 0, 0
        while i < audio.n_samples:
            n = sizes[j % len(sizes)]
            parts.append(ex.push(audio.samples[i:i + n]).values)
            i, j = i + n, j + 1
        np.testing.assert_array_equal(np.concatenate(parts), ref)


def test_silence_and_digital_zero_runs(monkeypatch, rng):
    """A run of digital silence (Praat finds no candidates), faint noise and a loud burst."""
    sr = 16000.0
    x = np.concatenate([np.zeros(int(12 * sr)), 1e-4 * rng.standard_normal(int(6 * sr)),
                        0.5 * np.sin(2 * np.pi * 180 * np.arange(int(3 * sr)) / sr),
                        np.zeros(int(4 * sr))])
    new, ref = _both(Audio(x, sr), 30.0, ProsodyConfig(), monkeypatch)
    np.testing.assert_array_equal(new[0].values, ref[0].values)
    np.testing.assert_array_equal(new[1], ref[1])


def test_a_broken_shared_path_is_caught_and_falls_back(monkeypatch):
    """The layout check compares the shared path with the one-segment analysis: a path
    finder that chose differently would disable it, and the values stay the reference's."""
    cfg = ProsodyConfig(pitch_floor_hz=76.0)  # a fresh plan (the check runs once per plan)
    plan = _plan_for(16000.0, cfg)
    assert plan.pitch_run(40) is not None
    real = prosody._path

    def wrong(*args):
        out = real(*args)
        return np.where(out > 0, out * 2.0, out)  # octave errors

    monkeypatch.setattr(prosody, "_path", wrong)
    assert not plan.shared_pitch_ok()
    monkeypatch.setattr(prosody, "_path", real)
    assert not plan.shared_pitch_ok()  # decided once, kept
    rng = np.random.default_rng(0)
    t = np.arange(int(12 * 16000)) / 16000
    x = 0.3 * np.sin(2 * np.pi * (150 + 40 * np.sin(2 * np.pi * 0.4 * t)) * t) \
        * (np.sin(2 * np.pi * 0.6 * t) > -0.2) + 0.01 * rng.standard_normal(t.size)
    new, ref = _both(Audio(x, 16000.0), 30.0, cfg, monkeypatch)
    np.testing.assert_array_equal(new[0].values, ref[0].values)


def test_the_default_layouts_use_the_shared_path():
    for sr in (16000.0, 48000.0):
        plan = _plan_for(sr, ProsodyConfig())
        assert plan.run_intensity and plan.shared_pitch_ok()
        assert all(plan.pitch_run(n) is not None for n in range(2, prosody._RUN_SEGMENTS + 1))


def test_the_layout_check_is_remembered_under_a_key_of_what_it_depends_on(monkeypatch,
                                                                          tmp_path):
    """A later process reads the check's answer from the cache instead of running Praat; an
    answer stored under another key (another source, Praat, numpy or layout) is not used."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    cfg = ProsodyConfig(intensity_floor_db=31.0)
    first = prosody._Plan(16000.0, cfg)
    assert first.shared_pitch_ok()  # checked with Praat, remembered
    stored = json.loads((tmp_path / "kinesics" / prosody._CHECKS_FILE).read_text())
    assert list(stored.values()) == [True]

    def no_praat(*args):
        raise AssertionError("the check ran again")

    monkeypatch.setattr(prosody, "_shared_pitch", no_praat)
    assert prosody._Plan(16000.0, cfg).shared_pitch_ok()  # recalled
    # another layout is another key
    with pytest.raises(AssertionError, match="ran again"):
        prosody._Plan(16000.0, ProsodyConfig(intensity_floor_db=32.0)).shared_pitch_ok()
    # the same layout under a changed analysis: the check runs again
    monkeypatch.setattr(prosody, "_source_digest", lambda: "another-source")
    with pytest.raises(AssertionError, match="ran again"):
        prosody._Plan(16000.0, cfg).shared_pitch_ok()


def test_an_unwritable_cache_costs_the_check_not_an_error(monkeypatch, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    assert prosody._Plan(16000.0, ProsodyConfig(intensity_floor_db=33.0)).shared_pitch_ok()
