"""The sync stimulus played to the actor: a "3, 2, 1" countdown and a sharp cue around the speech.

Layout of the stimulus (all times in seconds from its first sample)::

    lead_s silence | tone  tone  tone  CUE | settle_s | speech | gap_s | tone tone tone CUE | tail_s
                     ^lead  +1    +2    +3                              (same spacing)

The three tones are the spoken-like "3, 2, 1" (short pure tones ``interval_s`` apart, the last one
a fifth higher like a rising "one"); the cue follows the last tone after another ``interval_s``,
the "go" at which the actor moves sharply out of the held posture. The cue is a short linear
chirp (``CUE_F0_HZ`` to ``CUE_F1_HZ`` in ``CUE_DURATION_S``) with a sub-millisecond attack: it
sounds like a click, is broadband over the telephone band (so any recording at >= 8 kHz holds
all of it) and, being a chirp, has a sharp matched-filter peak that speech does not produce.
:func:`cue_waveform` gives the same waveform at any sample rate, so the detector
(:func:`kinesics.capture.sync.detect_audio_cues`) can look for it in a recording made at a rate
other than the stimulus's.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from kinesics.errors import CaptureError

CUE_F0_HZ = 500.0
CUE_F1_HZ = 3500.0
CUE_DURATION_S = 0.03
MIN_SAMPLE_RATE = 8000.0


def _check_rate(sample_rate: float) -> float:
    sr = float(sample_rate)
    if not np.isfinite(sr) or sr < MIN_SAMPLE_RATE:
        raise CaptureError(
            f"sync stimulus and cue detection need a sample rate of at least "
            f"{MIN_SAMPLE_RATE:.0f} Hz (the cue spans {CUE_F0_HZ:.0f}-{CUE_F1_HZ:.0f} Hz), "
            f"got {sample_rate!r}; resample the audio first"
        )
    return sr


def _ramp_window(n: int, n_in: int, n_out: int) -> np.ndarray:
    """Raised-cosine fade in over ``n_in`` samples and out over ``n_out`` samples, length ``n``."""
    w = np.ones(n)
    if n_in > 0:
        w[:n_in] = 0.5 - 0.5 * np.cos(np.pi * (np.arange(n_in) + 0.5) / n_in)
    if n_out > 0:
        w[n - n_out:] *= 0.5 + 0.5 * np.cos(np.pi * (np.arange(n_out) + 0.5) / n_out)
    return w


def cue_waveform(sample_rate: float, duration_s: float = CUE_DURATION_S,
                 f0_hz: float = CUE_F0_HZ, f1_hz: float = CUE_F1_HZ) -> np.ndarray:
    """The sharp sync cue: a linear chirp with a 0.5 ms attack and a 3 ms release, peak 1.

    Parameters
    ----------
    sample_rate : float
        Samples per second (>= 8000).
    duration_s, f0_hz, f1_hz : float
        Length and frequency sweep of the chirp.

    Returns
    -------
    ndarray, shape (round(duration_s * sample_rate),)
        The waveform; sample 0 is the cue's onset.
    """
    sr = _check_rate(sample_rate)
    n = max(8, int(round(duration_s * sr)))
    t = np.arange(n) / sr
    T = n / sr
    phase = 2 * np.pi * (f0_hz * t + 0.5 * (f1_hz - f0_hz) * t * t / T)
    w = _ramp_window(n, max(1, int(round(0.0005 * sr))), max(1, int(round(0.003 * sr))))
    return np.sin(phase) * w


def tone_waveform(sample_rate: float, freq_hz: float, duration_s: float) -> np.ndarray:
    """A pure tone with 5 ms raised-cosine ramps, peak 1, shape ``(round(duration_s * sr),)``."""
    sr = float(sample_rate)
    n = max(1, int(round(duration_s * sr)))
    ramp = min(int(round(0.005 * sr)), n // 2)
    return np.sin(2 * np.pi * freq_hz * np.arange(n) / sr) * _ramp_window(n, ramp, ramp)


def _countdown(out: np.ndarray, sr: float, first_tone_s: float, *, count: int,
               interval_s: float, tone_hz: float, tone_s: float,
               level: float) -> tuple[list, float]:
    """Add ``count`` tones and then the cue into ``out``; return tone times and the cue time."""
    tone_times = []
    for k in range(count):
        t = first_tone_s + k * interval_s
        # the last tone ("one") a fifth higher, like a rising final count
        f = tone_hz * (1.5 if k == count - 1 else 1.0)
        w = tone_waveform(sr, f, tone_s) * (0.6 * level)
        i = int(round(t * sr))
        out[i:i + len(w)] += w
        tone_times.append(i / sr)
    cue_i = int(round((first_tone_s + count * interval_s) * sr))
    c = cue_waveform(sr) * level
    out[cue_i:cue_i + len(c)] += c
    return tone_times, cue_i / sr


def make_stimulus(speech: Any, *, lead_s: float = 1.0, settle_s: float = 2.0,
                  gap_s: float = 1.0, tail_s: float = 2.0, count: int = 3,
                  interval_s: float = 1.0, tone_hz: float = 880.0, tone_s: float = 0.15,
                  level: float = 0.8) -> tuple[np.ndarray, float, dict[str, Any]]:
    """The audio to play to the actor: countdown + cue, the speech, countdown + cue.

    Parameters
    ----------
    speech : kinesics.audio.Audio
        The speech to respond to (anything with ``samples (N,)`` and ``sample_rate``). Its
        samples are copied unchanged; the stimulus has the speech's sample rate (>= 8 kHz).
    lead_s : float
        Silence before the first tone (s).
    settle_s : float
        Time from the start cue to the speech onset (s): the actor's sync move settles here.
    gap_s : float
        Time from the speech's end to the first tone of the closing countdown (s).
    tail_s : float
        Time after the end cue (s): the actor's final sync move is recorded here.
    count : int
        Tones in each countdown (3 for "3, 2, 1").
    interval_s : float
        Spacing of the tones and from the last tone to the cue (s).
    tone_hz, tone_s : float
        Countdown tone frequency (Hz; the last tone is 1.5 times higher) and length (s).
    level : float
        Peak of the cue in [0, 1] (tones are at 0.6 of it).

    Returns
    -------
    samples : ndarray, shape (N,)
        float64 in [-1, 1].
    sample_rate : float
    meta : dict
        JSON-serialisable: ``start_cue_s``, ``end_cue_s`` (cue onsets), ``tone_times_s``,
        ``speech_start_s``, ``speech_end_s``, ``duration_s``, ``sample_rate``, the cue's
        parameters and the layout arguments.
    """
    samples = np.asarray(getattr(speech, "samples", None), dtype=float)
    sr = _check_rate(getattr(speech, "sample_rate", 0.0))
    if samples.ndim != 1 or samples.size == 0:
        raise CaptureError(f"speech must be mono samples (N,), got shape {samples.shape}")
    if not np.all(np.isfinite(samples)):
        raise CaptureError("speech holds non-finite samples")
    if count < 1:
        raise CaptureError(f"countdown needs at least one tone, got count={count}")
    if not 0 < level <= 1:
        raise CaptureError(f"level must be in (0, 1], got {level}")
    for name, v in (("lead_s", lead_s), ("settle_s", settle_s), ("gap_s", gap_s),
                    ("tail_s", tail_s)):
        if not v >= 0:
            raise CaptureError(f"{name} must be >= 0, got {v}")
    if interval_s <= max(tone_s, CUE_DURATION_S) or tone_s <= 0:
        raise CaptureError(f"interval_s ({interval_s}) must exceed the tone length ({tone_s}) "
                           "and tone_s must be > 0")
    if settle_s < CUE_DURATION_S or tail_s < CUE_DURATION_S:
        raise CaptureError(f"settle_s and tail_s must be at least the cue length "
                           f"({CUE_DURATION_S} s)")
    cd = count * interval_s  # first tone to cue
    start_cue = lead_s + cd
    speech_start_i = int(round((start_cue + settle_s) * sr))
    speech_end_i = speech_start_i + samples.size
    first_end_tone = speech_end_i / sr + gap_s
    end_cue = first_end_tone + cd
    n_total = int(round((end_cue + tail_s) * sr)) + 1
    out = np.zeros(n_total)
    tones1, c1 = _countdown(out, sr, lead_s, count=count, interval_s=interval_s,
                            tone_hz=tone_hz, tone_s=tone_s, level=level)
    out[speech_start_i:speech_end_i] += samples
    tones2, c2 = _countdown(out, sr, first_end_tone, count=count, interval_s=interval_s,
                            tone_hz=tone_hz, tone_s=tone_s, level=level)
    np.clip(out, -1.0, 1.0, out=out)
    meta = {
        "kind": "kinesics sync stimulus",
        "sample_rate": sr,
        "duration_s": n_total / sr,
        "start_cue_s": c1,
        "end_cue_s": c2,
        "tone_times_s": tones1 + tones2,
        "speech_start_s": speech_start_i / sr,
        "speech_end_s": speech_end_i / sr,
        "cue": {"f0_hz": CUE_F0_HZ, "f1_hz": CUE_F1_HZ, "duration_s": CUE_DURATION_S},
        "layout": {"lead_s": lead_s, "settle_s": settle_s, "gap_s": gap_s, "tail_s": tail_s,
                   "count": count, "interval_s": interval_s, "tone_hz": tone_hz,
                   "tone_s": tone_s, "level": level},
    }
    return out, sr, meta
