"""A small source-filter speech synthesiser with a known, commanded prosody.

The sound is not meant to be intelligible; it is meant to have *prosody* whose every value is
known: a pitch (F0) contour, voicing, loudness, syllable rhythm and pauses that Praat tracks as it
tracks a voice. It feeds the scripted listeners of :mod:`kinesics.synth.scripted`.

Model
-----
- **Plan.** Speech is a sequence of phrases separated by pauses; a phrase is a sequence of
  syllables; a syllable is an optional unvoiced (fricative-like) onset followed by a voiced
  vowel. Each syllable draws a vowel, a loudness and (with some probability) a pitch accent.
- **F0 contour** (on a 5 ms control grid, then interpolated to samples), in semitones above the
  style's base F0: phrase declination (a linear fall through each phrase), Gaussian accent bumps
  on accented vowels, a final fall (or, sometimes, a rise) over the last ``final_s`` of each
  phrase's last vowel, and a slow random wander.
- **Source.** Phase accumulation (``cumsum(f0 / sr)``) drives a Rosenberg glottal-flow pulse
  evaluated at the fractional phase; its first difference models lip radiation. Per-period jitter
  (F0) and shimmer (amplitude) are small and seeded. Aspiration noise is mixed in lightly.
- **Filter.** A bank of fixed vowel filters (each a cascade of four second-order formant
  resonators, ``scipy.signal.sosfilt``) is run over the whole source; the outputs are cross-faded
  by smoothed per-syllable vowel weights, so formants change from syllable to syllable without a
  per-sample loop.
- **Unvoiced onsets**: high-passed noise gated by the onset intervals.
- **Loudness**: a per-syllable level in dB with a rise-fall shape inside the syllable; the voiced
  RMS of the result is scaled to the style's ``level_dbfs``. A faint noise floor (about -70 dBFS)
  keeps pauses from being digital silence.

Everything is vectorised over samples (loops run over phrases, syllables or the six vowels only).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from kinesics.errors import KinesicsError

__all__ = [
    "STYLES",
    "SpeechSample",
    "SpeechStyle",
    "StyleSegment",
    "get_style",
    "synthesize",
    "synthesize_script",
]

FRAME_STEP_S = 0.01  # time step of the per-frame ground truth (f0_hz, voiced, level_db)
_CONTROL_RATE = 200.0  # Hz, grid on which the F0 contour and envelopes are built

# Formant frequencies (Hz) of a few vowels (adult male, after Peterson & Barney's averages).
_VOWELS = np.array([
    [730.0, 1090.0, 2440.0, 3400.0],  # a
    [270.0, 2290.0, 3010.0, 3500.0],  # i
    [300.0, 870.0, 2240.0, 3300.0],   # u
    [530.0, 1840.0, 2480.0, 3500.0],  # e
    [570.0, 840.0, 2410.0, 3300.0],   # o
    [660.0, 1720.0, 2410.0, 3400.0],  # ae
])
_BANDWIDTHS = np.array([80.0, 100.0, 140.0, 200.0])


@dataclass(frozen=True)
class SpeechStyle:
    """Parameters of one speaking style. All times in seconds, pitch in Hz or semitones (st).

    Parameters
    ----------
    name : str
        Style name (recorded in the style segments).
    f0_base_hz : float
        F0 at the start of a phrase without accent.
    accent_st : float
        Mean height of a pitch accent, semitones (each accent draws 0.6-1.4 times this).
    accent_prob : float
        Probability that a syllable carries an accent.
    accent_width_s : float
        Standard deviation of the Gaussian accent bump.
    declination_st_per_s : float
        Fall of the baseline through a phrase (positive = falling).
    final_st : float
        Size of the phrase-final movement (a fall, or a rise with ``rise_prob``).
    final_s : float
        Duration of the phrase-final movement, at the end of the last vowel.
    rise_prob : float
        Probability that a phrase ends rising (question-like) instead of falling.
    wander_st : float
        Standard deviation of the slow random F0 wander.
    f0_range_hz : tuple of float
        F0 is clipped to this range.
    syllable_rate_hz : float
        Mean syllables per second within a phrase.
    rate_jitter : float
        Relative spread of syllable durations.
    phrase_syllables : tuple of int
        Inclusive range of syllables per phrase.
    pause_s : tuple of float
        Range of pause durations between phrases.
    unvoiced_prob : float
        Probability that a syllable starts with an unvoiced (fricative) onset.
    unvoiced_share : float
        Share of such a syllable's duration taken by the onset.
    level_dbfs : float
        RMS level of the voiced parts, dB re full scale.
    level_var_db : float
        Standard deviation of the per-syllable level, dB.
    accent_level_db : float
        Extra level of accented syllables, dB.
    open_quotient : float
        Share of the glottal period during which the glottis opens (Rosenberg rise).
    closing_quotient : float
        Share of the period during which it closes; smaller = tenser, brighter voice.
    breathiness : float
        Aspiration noise relative to the voiced source (0 = none).
    jitter : float
        Relative per-period F0 perturbation (standard deviation).
    shimmer : float
        Relative per-period amplitude perturbation (standard deviation).
    """

    name: str = "neutral"
    f0_base_hz: float = 120.0
    accent_st: float = 3.0
    accent_prob: float = 0.35
    accent_width_s: float = 0.09
    declination_st_per_s: float = 1.0
    final_st: float = 3.0
    final_s: float = 0.3
    rise_prob: float = 0.1
    wander_st: float = 0.5
    f0_range_hz: tuple[float, float] = (80.0, 450.0)
    syllable_rate_hz: float = 4.0
    rate_jitter: float = 0.2
    phrase_syllables: tuple[int, int] = (4, 10)
    pause_s: tuple[float, float] = (0.3, 0.7)
    unvoiced_prob: float = 0.35
    unvoiced_share: float = 0.3
    level_dbfs: float = -23.0
    level_var_db: float = 2.0
    accent_level_db: float = 2.0
    open_quotient: float = 0.4
    closing_quotient: float = 0.16
    breathiness: float = 0.03
    jitter: float = 0.004
    shimmer: float = 0.03

    def replace(self, **changes) -> SpeechStyle:
        """A copy with some parameters changed."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """The parameters as a JSON-serialisable dict."""
        d = dataclasses.asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


_NEUTRAL = SpeechStyle()

#: The built-in styles, for the paper's three scenarios (and a neutral reference).
STYLES: dict[str, SpeechStyle] = {
    "neutral": _NEUTRAL,
    # interest scenario: lively vs boring
    "varied": _NEUTRAL.replace(
        name="varied", f0_base_hz=130.0, accent_st=7.0, accent_prob=0.65, final_st=6.0,
        declination_st_per_s=1.5, rise_prob=0.2, wander_st=2.0, syllable_rate_hz=4.3,
        level_var_db=4.0, accent_level_db=3.0, level_dbfs=-22.0),
    "monotonous": _NEUTRAL.replace(
        name="monotonous", f0_base_hz=115.0, accent_st=0.4, accent_prob=0.1, final_st=0.4,
        declination_st_per_s=0.2, rise_prob=0.0, wander_st=0.15, syllable_rate_hz=3.6,
        rate_jitter=0.1, level_var_db=0.7, accent_level_db=0.0, level_dbfs=-24.0,
        pause_s=(0.25, 0.5)),
    # exercise class: energetic vs calming
    "energetic": _NEUTRAL.replace(
        name="energetic", f0_base_hz=175.0, accent_st=5.0, accent_prob=0.5, final_st=4.0,
        declination_st_per_s=1.0, wander_st=1.0, syllable_rate_hz=5.5, phrase_syllables=(3, 8),
        pause_s=(0.22, 0.4), level_dbfs=-14.0, level_var_db=3.0, accent_level_db=3.0,
        closing_quotient=0.12),
    "calming": _NEUTRAL.replace(
        name="calming", f0_base_hz=95.0, accent_st=2.0, accent_prob=0.25, final_st=3.0,
        final_s=0.4, declination_st_per_s=0.6, wander_st=0.4, syllable_rate_hz=2.7,
        phrase_syllables=(4, 8), pause_s=(0.6, 1.1), level_dbfs=-36.0, level_var_db=1.5,
        accent_level_db=1.0, closing_quotient=0.22, breathiness=0.06),
    # anger scenario: calm vs angry
    "calm": _NEUTRAL.replace(
        name="calm", f0_base_hz=110.0, accent_st=2.5, accent_prob=0.3, final_st=3.0,
        declination_st_per_s=0.8, wander_st=0.4, syllable_rate_hz=3.5, pause_s=(0.45, 0.9),
        level_dbfs=-34.0, level_var_db=1.5, accent_level_db=1.0, closing_quotient=0.2),
    "angry": _NEUTRAL.replace(
        name="angry", f0_base_hz=185.0, accent_st=8.0, accent_prob=0.6, accent_width_s=0.07,
        final_st=5.0, declination_st_per_s=1.2, rise_prob=0.05, wander_st=1.5,
        syllable_rate_hz=5.2, phrase_syllables=(3, 9), pause_s=(0.22, 0.45), level_dbfs=-12.0,
        level_var_db=3.5, accent_level_db=4.0, open_quotient=0.35, closing_quotient=0.08,
        breathiness=0.015, unvoiced_prob=0.35),
}


def get_style(style: str | SpeechStyle) -> SpeechStyle:
    """Return a :class:`SpeechStyle` given one or the name of a built-in style."""
    if isinstance(style, SpeechStyle):
        return style
    try:
        return STYLES[style]
    except (KeyError, TypeError):
        raise KinesicsError(
            f"unknown speech style {style!r}; expected a SpeechStyle or one of "
            f"{', '.join(sorted(STYLES))}") from None


@dataclass(frozen=True)
class StyleSegment:
    """A stretch of a recording spoken in one style: ``[start_s, end_s)``."""

    style: str
    start_s: float
    end_s: float


@dataclass(frozen=True, eq=False)
class SpeechSample:
    """Synthetic speech and the prosody it was commanded to have.

    Parameters
    ----------
    samples : ndarray, shape (N,)
        Waveform in [-1, 1].
    sample_rate : float
        Samples per second.
    f0_hz : ndarray, shape (M,)
        Commanded F0 at times ``k * frame_step_s``; NaN where the speech is unvoiced.
    voiced : ndarray of bool, shape (M,)
        Whether the sound is voiced at those times.
    level_db : ndarray, shape (M,)
        Commanded loudness envelope (dB re full scale); ``-inf`` where silent.
    pauses : ndarray, shape (P, 2)
        Pauses between phrases, ``[start_s, end_s)``.
    segments : tuple of StyleSegment
        Which style was spoken when.
    frame_step_s : float
        Time step of ``f0_hz``, ``voiced`` and ``level_db`` (0.01 s).
    """

    samples: np.ndarray
    sample_rate: float
    f0_hz: np.ndarray
    voiced: np.ndarray
    level_db: np.ndarray
    pauses: np.ndarray
    segments: tuple[StyleSegment, ...]
    frame_step_s: float = FRAME_STEP_S
    meta: dict = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(self.samples.shape[0])

    @property
    def duration_s(self) -> float:
        """Duration in seconds."""
        return self.n_samples / self.sample_rate

    def times_s(self) -> np.ndarray:
        """Times (s) of the per-frame arrays ``f0_hz``, ``voiced``, ``level_db``: shape (M,)."""
        return np.arange(self.f0_hz.shape[0]) * self.frame_step_s

    def to_audio(self, path: str | os.PathLike | None = None):
        """This sound as a :class:`kinesics.audio.Audio`."""
        from kinesics.audio import Audio

        try:
            return Audio(samples=self.samples, sample_rate=float(self.sample_rate),
                         path=None if path is None else str(path))
        except TypeError:  # an Audio without a path field
            return Audio(samples=self.samples, sample_rate=float(self.sample_rate))

    def write_wav(self, path: str | os.PathLike, subtype: str = "PCM_16") -> None:
        """Write the waveform to a WAV file (atomically)."""
        write_wav(path, self.samples, self.sample_rate, subtype=subtype)

    def segments_dicts(self) -> list[dict]:
        """The style segments as JSON-serialisable dicts."""
        return [dataclasses.asdict(s) for s in self.segments]


def write_wav(path: str | os.PathLike, samples: np.ndarray, sample_rate: float,
              subtype: str = "PCM_16") -> None:
    """Write mono ``samples`` (N,) in [-1, 1] to a WAV file through an atomic write."""
    import soundfile

    from kinesics.fileio import atomic_write

    x = np.clip(np.asarray(samples, dtype=np.float64), -1.0, 1.0)
    sr = float(sample_rate)
    if sr != round(sr):
        raise KinesicsError(f"WAV files need an integer sample rate, got {sr}")
    with atomic_write(path, "wb") as fh:
        soundfile.write(fh, x, int(round(sr)), format="WAV", subtype=subtype)


# ---------------------------------------------------------------------------------- planning
@dataclass
class _Plan:
    syl_start: np.ndarray   # (S,) s
    syl_end: np.ndarray     # (S,) s
    syl_onset: np.ndarray   # (S,) s, end of the unvoiced onset (== start when none)
    syl_vowel: np.ndarray   # (S,) int
    syl_accent: np.ndarray  # (S,) st (0 = none)
    syl_level: np.ndarray   # (S,) dB relative
    syl_phrase: np.ndarray  # (S,) int
    ph_start: np.ndarray    # (P,) s
    ph_end: np.ndarray      # (P,) s (end of the last syllable)
    ph_final: np.ndarray    # (P,) st, signed final movement (negative = fall)
    pauses: np.ndarray      # (Q, 2) s


def _plan(style: SpeechStyle, seconds: float, rng: np.random.Generator) -> _Plan:
    """Draw phrases, syllables and pauses filling ``seconds`` (ends with a pause)."""
    lead = float(rng.uniform(0.1, 0.25))
    t = lead
    pauses = [(0.0, lead)]
    syl: list[tuple] = []
    phrases: list[tuple] = []
    min_tail = max(0.2, style.pause_s[0])
    mean_syl = 1.0 / style.syllable_rate_hz
    lo, hi = style.phrase_syllables
    while True:
        n = int(rng.integers(lo, hi + 1))
        durs = mean_syl * np.clip(1.0 + style.rate_jitter * rng.standard_normal(n), 0.5, 1.8)
        durs[-1] *= 1.3  # phrase-final lengthening
        budget = seconds - min_tail - t
        if budget < max(0.6, 2 * mean_syl):
            break
        keep = int(np.searchsorted(np.cumsum(durs), budget, side="right"))
        if keep < 2:
            break
        durs = durs[:keep]
        p = len(phrases)
        starts = t + np.concatenate([[0.0], np.cumsum(durs)[:-1]])
        ends = starts + durs
        unv = rng.random(keep) < style.unvoiced_prob
        unv[0] = unv[0] or rng.random() < 0.5
        onset = starts + np.where(unv, style.unvoiced_share * durs, 0.0)
        vowels = rng.integers(0, len(_VOWELS), keep)
        acc = np.where(rng.random(keep) < style.accent_prob,
                       style.accent_st * rng.uniform(0.6, 1.4, keep), 0.0)
        level = style.level_var_db * rng.standard_normal(keep) + np.where(
            acc > 0, style.accent_level_db, 0.0)
        for k in range(keep):
            syl.append((starts[k], ends[k], onset[k], vowels[k], acc[k], level[k], p))
        sign = 1.0 if rng.random() < style.rise_prob else -1.0
        final = sign * style.final_st * float(rng.uniform(0.8, 1.2))
        phrases.append((starts[0], ends[-1], final))
        t = float(ends[-1])
        pause = float(rng.uniform(*style.pause_s))
        pause = min(pause, seconds - t)
        pauses.append((t, t + pause))
        t += pause
        if seconds - t < max(0.6, 2 * mean_syl) + min_tail:
            break
    if t < seconds:  # trailing silence
        if pauses and abs(pauses[-1][1] - t) < 1e-12:
            pauses[-1] = (pauses[-1][0], seconds)
        else:
            pauses.append((t, seconds))
    if not syl:
        raise KinesicsError(f"{seconds} s is too short for one phrase of style {style.name!r}; "
                            "ask for at least about 1.5 s")
    a = np.array(syl, dtype=float)
    ph = np.array(phrases, dtype=float)
    return _Plan(a[:, 0], a[:, 1], a[:, 2], a[:, 3].astype(int), a[:, 4], a[:, 5],
                 a[:, 6].astype(int), ph[:, 0], ph[:, 1], ph[:, 2],
                 np.array(pauses, dtype=float).reshape(-1, 2))


def _interval_index(starts: np.ndarray, ends: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index of the interval ``[starts[i], ends[i])`` holding each time, -1 if none."""
    i = np.searchsorted(starts, t, side="right") - 1
    ok = (i >= 0) & (t < ends[np.clip(i, 0, None)])
    return np.where(ok, i, -1)


def _smooth(x: np.ndarray, width: int, axis: int = 0) -> np.ndarray:
    """Centred moving average with a Hann window of ``width`` points (edges renormalised)."""
    if width <= 1:
        return x
    w = np.hanning(width + 2)[1:-1]
    w /= w.sum()
    shape = [1] * x.ndim
    shape[axis] = width
    num = signal.fftconvolve(x, w.reshape(shape), mode="same", axes=axis)
    den = np.convolve(np.ones(x.shape[axis]), w, mode="same")
    den = den.reshape([-1 if a == axis else 1 for a in range(x.ndim)])
    return num / den


def _resonator_sos(freq: float, bw: float, sr: float) -> np.ndarray:
    """Second-order resonator with unit gain at 0 Hz, as one ``sos`` row."""
    r = np.exp(-np.pi * bw / sr)
    c = -r * r
    b = 2.0 * r * np.cos(2.0 * np.pi * freq / sr)
    a0 = 1.0 - b - c
    return np.array([a0, 0.0, 0.0, 1.0, -b, -c])


def _rosenberg(phi: np.ndarray, oq: float, cq: float) -> np.ndarray:
    """Rosenberg glottal flow at fractional phase ``phi`` in [0, 1)."""
    g = np.zeros_like(phi)
    rise = phi < oq
    g[rise] = 0.5 * (1.0 - np.cos(np.pi * phi[rise] / oq))
    fall = (~rise) & (phi < oq + cq)
    g[fall] = np.cos(0.5 * np.pi * (phi[fall] - oq) / cq)
    return g


def _soft_limit(y: np.ndarray, knee: float = 0.6) -> np.ndarray:
    """Identity below ``knee``; above it, a tanh curve that stays below 1 (no hard clipping)."""
    a = np.abs(y)
    over = a > knee
    out = y.copy()
    room = 1.0 - knee
    out[over] = np.sign(y[over]) * (knee + room * 0.99 * np.tanh((a[over] - knee) / room))
    return out


# ---------------------------------------------------------------------------------- synthesis
def synthesize(style: str | SpeechStyle, seconds: float, sample_rate: float = 16000.0,
               seed: int = 0) -> SpeechSample:
    """Synthesise ``seconds`` of speech in one style.

    Parameters
    ----------
    style : str or SpeechStyle
        A style or the name of a built-in one (see :data:`STYLES`).
    seconds : float
        Duration; the result has ``round(seconds * sample_rate)`` samples and ends in a pause.
    sample_rate : float
        Samples per second (>= 8000).
    seed : int
        Seed of every random choice; same seed, same sound.

    Returns
    -------
    SpeechSample
    """
    st = get_style(style)
    seconds = float(seconds)
    sr = float(sample_rate)
    if not np.isfinite(seconds) or seconds <= 0:
        raise KinesicsError(f"seconds must be a positive number, got {seconds!r}")
    if not np.isfinite(sr) or sr < 8000:
        raise KinesicsError(f"sample_rate must be at least 8000 Hz, got {sample_rate!r}")
    if st.open_quotient <= 0 or st.closing_quotient <= 0 or \
            st.open_quotient + st.closing_quotient >= 1:
        raise KinesicsError("open_quotient and closing_quotient must be positive and sum to < 1, "
                            f"got {st.open_quotient} and {st.closing_quotient}")
    rng = np.random.default_rng(seed)
    plan = _plan(st, seconds, rng)
    n = int(round(seconds * sr))
    t = np.arange(n) / sr

    # --- F0 contour on the control grid
    nc = int(np.ceil(seconds * _CONTROL_RATE)) + 2
    tc = np.arange(nc) / _CONTROL_RATE
    pidx = np.searchsorted(plan.ph_start, tc, side="right") - 1
    pidx_c = np.clip(pidx, 0, None)
    semis = -st.declination_st_per_s * np.clip(tc - plan.ph_start[pidx_c], 0.0, None)
    # final movement over the last final_s of each phrase's last vowel
    last_vowel_start = np.array([plan.syl_onset[plan.syl_phrase == p][-1]
                                 for p in range(len(plan.ph_start))])
    fin_len = np.minimum(st.final_s, plan.ph_end - last_vowel_start)
    fin_start = plan.ph_end - fin_len
    ramp = np.clip((tc - fin_start[pidx_c]) / np.maximum(fin_len[pidx_c], 1e-6), 0.0, 1.0)
    semis += plan.ph_final[pidx_c] * ramp
    # accents: impulses at the centre of accented vowels, convolved with a Gaussian
    acc = plan.syl_accent > 0
    centres = 0.5 * (plan.syl_onset[acc] + plan.syl_end[acc])
    imp = np.zeros(nc)
    np.add.at(imp, np.clip(np.round(centres * _CONTROL_RATE).astype(int), 0, nc - 1),
              plan.syl_accent[acc])
    half = int(np.ceil(4 * st.accent_width_s * _CONTROL_RATE))
    k = np.arange(-half, half + 1) / _CONTROL_RATE
    semis += np.convolve(imp, np.exp(-0.5 * (k / st.accent_width_s) ** 2), mode="same")
    # slow wander: smoothed noise, scaled to wander_st
    if st.wander_st > 0:
        w = _smooth(rng.standard_normal(nc + 200), int(0.8 * _CONTROL_RATE))[100:100 + nc]
        semis += st.wander_st * w / max(float(np.std(w)), 1e-9)
    else:
        rng.standard_normal(nc + 200)  # keep the random stream aligned across styles
    f0c = np.clip(st.f0_base_hz * 2.0 ** (semis / 12.0), *st.f0_range_hz)
    f0 = np.interp(t, tc, f0c)

    # --- voicing and loudness per sample
    sidx = _interval_index(plan.syl_start, plan.syl_end, t)
    in_syl = sidx >= 0
    si = np.clip(sidx, 0, None)
    voiced_s = in_syl & (t >= plan.syl_onset[si])
    unvoiced_s = in_syl & ~voiced_s
    # rise-fall shape within each vowel (sin^0.6 over the voiced part) and per-syllable level
    pos = np.clip((t - plan.syl_onset[si]) / (plan.syl_end[si] - plan.syl_onset[si]), 0.0, 1.0)
    shape = np.sin(np.pi * (0.08 + 0.84 * pos)) ** 0.6
    amp_v = np.where(voiced_s, 10.0 ** (plan.syl_level[si] / 20.0) * shape, 0.0)
    ramp_n = max(int(0.008 * sr), 1)
    amp_v = _smooth(amp_v, ramp_n)
    amp_u = _smooth(np.where(unvoiced_s, 10.0 ** (plan.syl_level[si] / 20.0), 0.0), ramp_n)

    # --- glottal source by phase accumulation, with per-period jitter and shimmer
    phase0 = np.cumsum(f0 / sr)
    n_periods = int(phase0[-1]) + 2
    jit = 1.0 + st.jitter * rng.standard_normal(n_periods)
    shim = 1.0 + st.shimmer * rng.standard_normal(n_periods)
    phase = np.cumsum(f0 * jit[phase0.astype(int)] / sr)
    period = phase.astype(int)
    flow = _rosenberg(phase - period, st.open_quotient, st.closing_quotient)
    flow *= shim[np.minimum(period, n_periods - 1)]
    source = np.diff(flow, prepend=0.0)
    source = source / max(float(np.std(source[voiced_s])) if voiced_s.any() else 1.0, 1e-12)
    source += st.breathiness * 3.0 * rng.standard_normal(n) * (amp_v > 0)
    source *= amp_v

    # --- vowel filter bank, cross-faded per syllable
    nyq = 0.5 * sr
    outs = np.empty((len(_VOWELS), n))
    for v, formants in enumerate(_VOWELS):
        sos = np.stack([_resonator_sos(f, b, sr) for f, b in zip(formants, _BANDWIDTHS,
                                                                   strict=True) if f < 0.95 * nyq])
        y = signal.sosfilt(sos, source)
        outs[v] = y / max(float(np.sqrt(np.mean(y * y))), 1e-12)
    # one-hot vowel weights on the control grid (between syllables: the previous syllable's
    # vowel, before the first: the first's), smoothed (~40 ms transitions)
    cidx = np.clip(np.searchsorted(plan.syl_start, tc, side="right") - 1, 0, None)
    wv = np.zeros((nc, len(_VOWELS)))
    wv[np.arange(nc), plan.syl_vowel[cidx]] = 1.0
    wv = _smooth(wv, int(0.04 * _CONTROL_RATE) + 1)
    weights = np.stack([np.interp(t, tc, wv[:, v]) for v in range(len(_VOWELS))])
    voiced_sig = np.sum(weights * outs, axis=0)
    voiced_sig *= np.std(source[voiced_s]) if voiced_s.any() else 1.0

    # --- unvoiced onsets: high-passed noise
    sos_hp = signal.butter(4, [2500.0, min(7000.0, 0.9 * nyq)], btype="bandpass", fs=sr,
                           output="sos")
    noise = signal.sosfilt(sos_hp, rng.standard_normal(n))
    noise /= max(float(np.std(noise)), 1e-12)
    fric = 0.35 * noise * amp_u

    # --- level: voiced RMS to level_dbfs, unvoiced ~10 dB below, faint noise floor
    y = voiced_sig
    rms = float(np.sqrt(np.mean(y[voiced_s] ** 2))) if voiced_s.any() else 1.0
    gain = 10.0 ** (st.level_dbfs / 20.0) / max(rms, 1e-12)
    y = gain * (y + fric * rms)
    y += 10.0 ** (-72.0 / 20.0) * rng.standard_normal(n)
    y = _soft_limit(y)

    # --- per-frame ground truth
    m = int(np.floor(seconds / FRAME_STEP_S + 1e-9)) + 1
    tf = np.arange(m) * FRAME_STEP_S
    fidx = np.minimum(np.round(tf * sr).astype(int), n - 1)
    voiced_f = voiced_s[fidx]
    f0_f = np.where(voiced_f, f0[fidx], np.nan)
    env = np.abs(amp_v[fidx]) + 0.3 * amp_u[fidx]
    with np.errstate(divide="ignore"):
        level_f = np.where(env > 1e-6, st.level_dbfs + 20.0 * np.log10(np.maximum(env, 1e-12)),
                           -np.inf)
    return SpeechSample(
        samples=y, sample_rate=sr, f0_hz=f0_f, voiced=voiced_f, level_db=level_f,
        pauses=plan.pauses, segments=(StyleSegment(st.name, 0.0, n / sr),),
        meta={"styles": {st.name: st.to_dict()}, "seed": int(seed)},
    )


def synthesize_script(script: Sequence[tuple[str | SpeechStyle, float]],
                      sample_rate: float = 16000.0, seed: int = 0) -> SpeechSample:
    """Synthesise several styles one after the other, as one recording.

    Parameters
    ----------
    script : sequence of (style, seconds)
        Styles (names or :class:`SpeechStyle`) and how long each is spoken. Each part ends in a
        pause, so a style changes at a phrase boundary.
    sample_rate : float
        Samples per second.
    seed : int
        Seed; part ``i`` uses the seed sequence ``(seed, i)``.

    Returns
    -------
    SpeechSample
        With one :class:`StyleSegment` per part (times in the whole recording).
    """
    if len(script) == 0:
        raise KinesicsError("synthesize_script needs at least one (style, seconds) part")
    parts: list[SpeechSample] = []
    for i, item in enumerate(script):
        try:
            style, secs = item
        except (TypeError, ValueError):
            raise KinesicsError(f"script part {i} must be (style, seconds), got {item!r}") \
                from None
        sub = int(np.random.SeedSequence([int(seed), i]).generate_state(1)[0])
        parts.append(synthesize(style, secs, sample_rate=sample_rate, seed=sub))
    sr = float(sample_rate)
    samples = np.concatenate([p.samples for p in parts])
    segs, pauses, f0s, vs, ls = [], [], [], [], []
    offset_n = 0
    for p in parts:
        t0 = offset_n / sr
        segs.append(StyleSegment(p.segments[0].style, t0, t0 + p.n_samples / sr))
        pauses.append(p.pauses + t0)
        offset_n += p.n_samples
    # per-frame truth, resampled onto the global 10 ms grid by nearest earlier part frame
    m = int(np.floor(samples.shape[0] / sr / FRAME_STEP_S + 1e-9)) + 1
    tf = np.arange(m) * FRAME_STEP_S
    which = np.clip(np.searchsorted([s.start_s for s in segs], tf + 1e-9, side="right") - 1,
                    0, len(parts) - 1)
    f0 = np.full(m, np.nan)
    voiced = np.zeros(m, dtype=bool)
    level = np.full(m, -np.inf)
    for i, p in enumerate(parts):
        sel = which == i
        k = np.clip(np.round((tf[sel] - segs[i].start_s) / FRAME_STEP_S).astype(int), 0,
                    p.f0_hz.shape[0] - 1)
        f0[sel], voiced[sel], level[sel] = p.f0_hz[k], p.voiced[k], p.level_db[k]
        f0s.append(p.f0_hz)
        vs.append(p.voiced)
        ls.append(p.level_db)
    allp = np.concatenate(pauses, axis=0)
    # merge a part's trailing pause with the next part's leading pause
    merged: list[list[float]] = []
    for a, b in allp:
        if merged and a <= merged[-1][1] + 1e-9:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    styles = {}
    for p in parts:
        styles.update(p.meta.get("styles", {}))
    return SpeechSample(samples=samples, sample_rate=sr, f0_hz=f0, voiced=voiced, level_db=level,
                        pauses=np.array(merged, dtype=float).reshape(-1, 2),
                        segments=tuple(segs), meta={"styles": styles, "seed": int(seed)})
