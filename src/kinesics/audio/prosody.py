"""Prosody features: Praat pitch and intensity, summarised per motion frame over a causal window.

How the analysis is laid out (and why batch and streaming agree exactly)
-----------------------------------------------------------------------
Praat's pitch tracker (``Sound.to_pitch_ac``) chooses its path through the pitch candidates by
a Viterbi search over the *whole* sound, and judges silence relative to the sound's global peak.
A value at one time therefore depends on audio long after it, and analysing a stream block by
block would give other values than analysing the file at once. So both extractors here are
defined as the same thing: Praat run on **fixed, overlapping segments on a fixed time grid**.

* The audio is cut at boundaries ``b_k = k * hop`` (``hop = ProsodyConfig.hop_s``, rounded to
  whole samples). Segment ``k >= 1`` is the audio from ``b_(k-1) - context_s`` to
  ``b_k + lookahead`` (zeros before time 0); Praat analyses it alone, and the analysis frames
  (one every ``time_step_s``) centred in ``(b_(k-1), b_k]``, its *core*, are kept. Cores tile
  time, so the kept frames form one regular frame track.
* ``lookahead`` is half the longest Praat analysis window (intensity: ``3.2 / pitch_floor_hz``,
  42.7 ms at 75 Hz) plus one time step, plus the half-length of the anti-alias filter when the
  audio is decimated. ``context_s`` gives the path finder some history before the core.
* Feature frame ``i`` at time ``t = i / fps`` summarises the ``window_s`` of analysis frames
  ending at the latest boundary ``b`` whose segment is complete at ``t`` (its last sample lies
  before ``t``). This only uses audio before ``t`` (causal), and ``t - b`` lies in
  ``[lookahead, lookahead + hop)``: that is the latency of the features, the same offline and
  live. A streaming extractor emits a frame as soon as the audio reaches its time.
* Segments never depend on how the audio arrived, so the stream gives bit-identical values.
* Praat calls a frame silent when its peak is below 3% of the peak of the whole sound it was
  given. Here that reference is the loudest segment of the last 30 s (causal), not the
  segment's own peak, so a segment of faint noise in a pause is not taken for voice.
* Audio sampled above ``2 * analysis_rate_hz`` is low-pass filtered and decimated by an integer
  factor inside each segment (48 kHz -> 16 kHz), which makes Praat 2-3 times faster and changes
  pitch by ~0.01% (median) on speech; intensity then ignores energy above the new Nyquist
  frequency (negligible for speech). ``analysis_rate_hz=None`` analyses at the file's own rate.

Threads and processes
---------------------
parselmouth holds Python's GIL for the whole of each Praat call (measured by
``benchmarks/bench_session.py``: two threads running ``to_pitch_ac`` take longer than one, and
give bit-identical values), so Praat calls of different threads never overlap and need no lock
of their own, and no session's analysis waits on a kinesics lock. The same fact means threads
give no parallelism for this work: a server that wants more than one core of feature extraction
runs sessions in several processes.

Statistics
----------
Over the frames of the window: ``pitch_mean``, ``pitch_var`` over *voiced* frames only (Praat
gives F0 = 0 for unvoiced frames, which never enters them), ``intensity_mean``,
``intensity_var`` (Praat intensity in dB, clamped below at ``intensity_floor_db``: digital
silence gives 30 dB, not -300 dB), and ``voiced_share`` (voiced frames / frames). They come from
cumulative sums over the frame track indexed by the window bounds: O(T) for T frames.

When a window holds no voiced frame, ``pitch_mean`` is :func:`no_pitch_value` (0 Hz, or in
semitone mode 12 semitones below the lowest pitch the tracker can report) and ``pitch_var`` is 0:
a constant below every real value. It is deliberately not a held pitch: a quantizer
threshold can then never put "no voice" among real pitch values; it falls in the lowest level
with the lowest pitches, and ``voiced_share = 0`` says exactly what happened. Before the first
segment is complete (the first ``hop + lookahead`` seconds) a window holds no frame at all; it
reads as silence (intensity at the floor, no pitch).

With ``semitones=True`` pitch is ``12 * log2(F0 / reference)``; the reference is
``pitch_reference_hz`` when given (e.g. a speaker's known median), else the median voiced F0
of all audio analysed up to the window's end (a running median: causal, so it agrees live and
offline; it settles within the first seconds of speech).
"""

from __future__ import annotations

import functools
import heapq
import math
from dataclasses import dataclass, replace

import numpy as np

from kinesics.audio.features import FeatureTrack, n_frames_for, samples_at_frames
from kinesics.audio.io import Audio
from kinesics.errors import AudioError

FEATURE_NAMES: tuple[str, ...] = ("pitch_mean", "pitch_var", "intensity_mean", "intensity_var",
                                  "voiced_share")
LONG_SUFFIX = "_long"


def feature_names(config: ProsodyConfig | None = None) -> tuple[str, ...]:
    """Names of the feature columns a config produces: :data:`FEATURE_NAMES`, then the same
    statistics over ``long_window_s`` (suffix ``_long``) when that is set."""
    if config is not None and config.long_window_s is not None:
        return FEATURE_NAMES + tuple(n + LONG_SUFFIX for n in FEATURE_NAMES)
    return FEATURE_NAMES

_PERIODS_PER_WINDOW = 3.0  # Praat's standard for to_pitch_ac (window = 3 / pitch floor)
_INTENSITY_WINDOW = 6.4  # Praat's intensity window is 6.4 / minimum pitch long (3.2 effective)
_INTENSITY_CENTRE_DB = 60.0  # shift for numerically safe sums of squares
_SILENCE_THRESHOLD = 0.03  # Praat's standard, relative to the loudest recent audio
_PEAK_MEMORY_S = 30.0  # how long a loud moment sets the silence level


@dataclass(frozen=True)
class ProsodyConfig:
    """Settings of the prosody features.

    Parameters
    ----------
    pitch_floor_hz, pitch_ceiling_hz : float
        Range of F0 candidates (Praat ``to_pitch_ac``); the floor also sets Praat's window
        lengths (pitch: 3 / floor; intensity: 6.4 / floor). Defaults suit most adult speech.
    time_step_s : float
        Spacing of the Praat analysis frames (adjusted so that a whole number of them fills a
        hop exactly).
    intensity_floor_db : float
        Praat intensities (dB re 2e-5, i.e. a full-scale sine is ~91 dB) are clamped below at
        this value. 30 dB is ~61 dB under full scale, below the noise floor of ordinary
        recordings, so speech is never clamped but digital silence reads as 30 dB, not -300.
    window_s : float
        Length of the causal window the statistics summarise.
    semitones : bool
        Pitch statistics in semitones relative to a reference (see ``pitch_reference_hz``)
        instead of Hz.
    pitch_reference_hz : float or None
        Reference for ``semitones``; ``None`` uses the running median voiced F0.
    hop_s : float
        Spacing of the analysis segments; the features' latency is between ``lookahead`` and
        ``lookahead + hop_s``. Smaller is fresher but slower (Praat costs ~0.4 ms per call).
    context_s : float
        Audio before each segment's core given to Praat's path finder (at least half a window).
    analysis_rate_hz : float or None
        Audio above twice this rate is decimated by an integer factor before analysis.
    long_window_s : float or None
        Beyond the paper: also give the five statistics over this longer causal window (e.g.
        3 s), as columns named ``..._long``. A listener's posture tends to follow the voice
        over several seconds, which a 1 s window cannot see; the quantizer's MI selection picks
        whichever window tells more about the motion.
    """

    pitch_floor_hz: float = 75.0
    pitch_ceiling_hz: float = 600.0
    time_step_s: float = 0.01
    intensity_floor_db: float = 30.0
    window_s: float = 1.0
    semitones: bool = False
    pitch_reference_hz: float | None = None
    hop_s: float = 0.25
    context_s: float = 0.1
    analysis_rate_hz: float | None = 16000.0
    long_window_s: float | None = None

    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                    or v <= 0:
                raise AudioError(f"ProsodyConfig.{name} must be a positive number, got {v!r}")

        for name in ("pitch_floor_hz", "pitch_ceiling_hz", "time_step_s", "window_s", "hop_s"):
            positive(name)
        if self.pitch_ceiling_hz <= self.pitch_floor_hz:
            raise AudioError(f"ProsodyConfig.pitch_ceiling_hz ({self.pitch_ceiling_hz}) must be "
                             f"above pitch_floor_hz ({self.pitch_floor_hz})")
        if not math.isfinite(self.intensity_floor_db):
            raise AudioError("ProsodyConfig.intensity_floor_db must be finite")
        if not math.isfinite(self.context_s) or self.context_s < 0:
            raise AudioError(f"ProsodyConfig.context_s must be >= 0, got {self.context_s!r}")
        if self.time_step_s > self.hop_s:
            raise AudioError(f"ProsodyConfig.time_step_s ({self.time_step_s}) must not exceed "
                             f"hop_s ({self.hop_s})")
        if self.pitch_reference_hz is not None:
            positive("pitch_reference_hz")
        if self.long_window_s is not None:
            positive("long_window_s")
        if self.analysis_rate_hz is not None:
            positive("analysis_rate_hz")
            if self.analysis_rate_hz < 2.5 * self.pitch_ceiling_hz:
                raise AudioError(f"ProsodyConfig.analysis_rate_hz ({self.analysis_rate_hz}) is "
                                 f"too low for a pitch ceiling of {self.pitch_ceiling_hz} Hz")


def no_pitch_value(config: ProsodyConfig) -> float:
    """``pitch_mean`` of a window without a voiced frame: 0 Hz, or in semitone mode
    ``-12 * log2(ceiling / floor) - 12`` (below any value the tracker can produce)."""
    if config.semitones:
        return -12.0 * math.log2(config.pitch_ceiling_hz / config.pitch_floor_hz) - 12.0
    return 0.0


def _design_lowpass(q: int) -> np.ndarray:
    """Symmetric FIR anti-alias filter for decimation by ``q``; its length has q's parity."""
    from scipy.signal import firwin

    n = 16 * q + (q % 2)
    return firwin(n, 0.9 / q)


class _Plan:
    """Segment layout for one sample rate and config (see the module notes); immutable."""

    def __init__(self, sample_rate: float, config: ProsodyConfig):
        self.config = config
        self.sample_rate = sr = float(sample_rate)
        if not math.isfinite(sr) or sr <= 0:
            raise AudioError(f"sample rate must be positive, got {sample_rate!r}")
        ar = config.analysis_rate_hz
        q = 1 if ar is None else max(1, int(math.floor(sr / ar + 1e-9)))
        if q == 1 and sr < 2.2 * config.pitch_ceiling_hz:
            raise AudioError(f"a sample rate of {sr:g} Hz is too low for a pitch ceiling of "
                             f"{config.pitch_ceiling_hz:g} Hz")
        self.q = q
        self.rate = sr / q  # analysis rate
        if q > 1:
            self.h = _design_lowpass(q)
            n = len(self.h)
            self.offset = (q - 1) // 2 - (n - 1) // 2  # input index of tap 0 for sample 0
        else:
            self.h = np.ones(1)
            self.offset = 0
        self.hop = max(1, int(round(config.hop_s * self.rate)))  # analysis samples
        self.hop_time = self.hop / self.rate
        self.m = max(1, int(round(self.hop_time / config.time_step_s)))  # frames per core
        self.dt = self.hop_time / self.m
        half = 0.5 * max(_PERIODS_PER_WINDOW, _INTENSITY_WINDOW) / config.pitch_floor_hz
        self.context = int(math.ceil(max(config.context_s, half + self.dt) * self.rate))
        self.window_frames = max(1, int(round(config.window_s / self.dt)))
        self.windows = (self.window_frames,) if config.long_window_s is None else (
            self.window_frames, max(1, int(round(config.long_window_s / self.dt))))
        self.max_window_frames = max(self.windows)
        self.centre_hz = math.sqrt(config.pitch_floor_hz * config.pitch_ceiling_hz)
        self.log_centre = math.log2(self.centre_hz)
        # Find a lookahead for which both Praat grids put exactly m frames in every core.
        look = int(math.ceil((half + self.dt) * self.rate))
        for _ in range(50):
            ok = self._template(look)
            if ok:
                break
            look += max(1, int(round(0.25 * self.dt * self.rate)))
        else:  # pragma: no cover - Praat grids are regular; this is a safety net
            raise AudioError("could not lay out prosody segments for this configuration")
        self.look = look
        self.length = self.context + self.hop + self.look  # analysis samples per segment
        # latency of the features: from a boundary to the time its segment is complete
        self.lookahead_s = ((self.look - 1) * q + self.offset + len(self.h)) / sr

    def _template(self, look: int) -> bool:
        length = self.context + self.hop + look
        import parselmouth

        snd = parselmouth.Sound(np.zeros(length), sampling_frequency=self.rate)
        cfg = self.config
        pt = snd.to_pitch_ac(time_step=self.dt, pitch_floor=cfg.pitch_floor_hz,
                             pitch_ceiling=cfg.pitch_ceiling_hz).xs()
        it = snd.to_intensity(minimum_pitch=cfg.pitch_floor_hz, time_step=self.dt).xs()
        lo = self.context / self.rate
        hi = (self.context + self.hop) / self.rate
        eps = 1e-6 * self.dt
        sel = []
        for xs in (np.asarray(pt), np.asarray(it)):
            idx = np.flatnonzero((xs > lo + eps) & (xs <= hi + eps))
            if len(idx) != self.m:
                return False
            sel.append(idx)
        self.pitch_idx, self.intensity_idx = sel
        # centre of the first kept pitch frame of segment 1, in absolute time
        self.first_centre = float(pt[sel[0][0]]) - self.context / self.rate
        return True

    # ---------------------------------------------------------------- segment bookkeeping
    def need(self, k: int) -> int:
        """Number of input samples (from sample 0) that segment ``k`` needs."""
        return (k * self.hop + self.look - 1) * self.q + self.offset + len(self.h)

    def complete_segments(self, n_samples: np.ndarray | int) -> np.ndarray | int:
        """Index of the last segment complete with ``n_samples`` input samples (0: none)."""
        n = np.asarray(n_samples, dtype=np.int64)
        a = (n - self.offset - len(self.h)) // self.q  # last analysis sample computable
        k = (a - self.look + 1) // self.hop
        k = np.maximum(k, 0)
        return int(k) if k.ndim == 0 else k

    def input_range(self, k: int) -> tuple[int, int]:
        """Input sample range ``[start, stop)`` segment ``k`` reads (may start below 0)."""
        a0 = (k - 1) * self.hop - self.context
        start = a0 * self.q + self.offset
        stop = (a0 + self.length - 1) * self.q + self.offset + len(self.h)
        return start, stop



@functools.lru_cache(maxsize=64)
def _plan_for(sample_rate: float, config: ProsodyConfig) -> _Plan:
    """The (immutable, shared) segment layout of a sample rate and config."""
    return _Plan(sample_rate, config)


class _Segments:
    """Runs Praat on segments and keeps the frame track as cumulative sums (batch and stream).

    The per-frame quantities are computed segment by segment with identical code, and the
    cumulative sums are sequential (``np.cumsum`` continues the running total), so feeding the
    same segments in any grouping gives bit-identical sums.
    """

    N_SUMS = 6  # frames, voiced, pitch, pitch^2, intensity, intensity^2

    def __init__(self, plan: _Plan, keep_raw: bool = False):
        self.plan = plan
        self.k = 0  # segments analysed
        self.base = 0  # frame index of sums[:, 0]
        self.sums = np.zeros((self.N_SUMS, 1))  # cumulative sums with a leading zero column
        self.median = _RunningMedian()
        self.medians = [math.nan]  # log2 median (shifted) after segment k; index 0 = none
        self.median_base = 0  # segment index of medians[0]
        self.keep_raw = keep_raw
        self.peaks: list[float] = []  # peak amplitude of recent segments
        self.peak_memory = max(1, int(round(_PEAK_MEMORY_S / plan.hop_time)))
        self.raw_pitch: list[np.ndarray] = []
        self.raw_intensity: list[np.ndarray] = []

    def analyse(self, segment: np.ndarray) -> None:
        """Analyse the next segment from its input samples (length ``plan.input_range``)."""
        plan, cfg = self.plan, self.plan.config
        x = segment
        if plan.q > 1:
            from scipy.signal import upfirdn

            n = len(plan.h)
            pad = (-(n - 1)) % plan.q
            y = upfirdn(plan.h, np.concatenate([np.zeros(pad), x]), 1, plan.q)
            first = (n - 1 + pad) // plan.q
            x = y[first:first + plan.length]
        import parselmouth

        # Praat judges silence relative to the peak of the sound it is given; make that the
        # loudest audio of the last _PEAK_MEMORY_S seconds instead of this segment's own peak,
        # or a segment of faint noise would be "voiced" (causal, so batch and stream agree).
        peak = float(np.max(np.abs(x - np.mean(x))))
        self.peaks.append(peak)
        if len(self.peaks) > self.peak_memory:
            self.peaks.pop(0)
        loudest = max(self.peaks)
        silence = _SILENCE_THRESHOLD * (loudest / peak) if peak > 0 else _SILENCE_THRESHOLD
        snd = parselmouth.Sound(x, sampling_frequency=plan.rate)
        pitch = snd.to_pitch_ac(time_step=plan.dt, pitch_floor=cfg.pitch_floor_hz,
                                pitch_ceiling=cfg.pitch_ceiling_hz, silence_threshold=silence)
        f0 = np.asarray(pitch.selected_array["frequency"], dtype=np.float64)[plan.pitch_idx]
        inten = snd.to_intensity(minimum_pitch=cfg.pitch_floor_hz, time_step=plan.dt)
        db = np.asarray(inten.values, dtype=np.float64)[0, plan.intensity_idx]
        db = np.maximum(np.nan_to_num(db, nan=cfg.intensity_floor_db), cfg.intensity_floor_db)
        voiced = np.isfinite(f0) & (f0 > 0)
        f0 = np.where(voiced, f0, 0.0)
        if cfg.semitones:
            p = np.zeros_like(f0)
            p[voiced] = np.log2(f0[voiced]) - plan.log_centre
            for v in p[voiced]:
                self.median.push(float(v))
        else:
            p = np.where(voiced, f0 - plan.centre_hz, 0.0)
        di = db - _INTENSITY_CENTRE_DB
        per = np.stack([np.ones_like(p), voiced.astype(np.float64), p, p * p, di, di * di])
        last = self.sums[:, -1:]
        self.sums = np.concatenate([self.sums, np.cumsum(np.concatenate([last, per], axis=1),
                                                         axis=1)[:, 1:]], axis=1)
        self.k += 1
        self.medians.append(self.median.value())
        if self.keep_raw:
            self.raw_pitch.append(np.where(voiced, f0, np.nan))
            self.raw_intensity.append(db)

    def trim(self, k_min: int) -> None:
        """Forget what no window ending after ``k_min`` or more segments can reach.

        Keeps the memory of a long-running stream bounded; does not change any value.
        """
        first = max(0, k_min * self.plan.m - self.plan.max_window_frames)  # lowest frame used
        extra = first - self.base
        if extra > max(256, self.sums.shape[1] // 2):
            self.sums = self.sums[:, extra:]
            self.base += extra
        drop = k_min - self.median_base
        if drop > max(64, len(self.medians) // 2):
            self.medians = self.medians[drop:]
            self.median_base += drop

    def stats(self, k_frames: np.ndarray) -> np.ndarray:
        """Feature rows ``(T, 5)`` (``(T, 10)`` with a long window) for windows ending after
        ``k_frames[i]`` segments."""
        k = np.asarray(k_frames, dtype=np.int64)
        return np.concatenate([self._window_stats(k, w) for w in self.plan.windows], axis=1)

    def _window_stats(self, k: np.ndarray, window_frames: int) -> np.ndarray:
        """The five statistics over ``window_frames`` analysis frames."""
        plan, cfg = self.plan, self.plan.config
        j1 = k * plan.m
        n = np.minimum(j1, window_frames)
        j0 = j1 - n
        s1 = self.sums[:, j1 - self.base]
        s0 = self.sums[:, j0 - self.base]
        d = s1 - s0
        cnt, nv, sp, sp2, si, si2 = d
        out = np.empty((len(k), len(FEATURE_NAMES)))
        has = cnt > 0
        cnt_safe = np.where(has, cnt, 1.0)
        mi = si / cnt_safe
        out[:, 2] = np.where(has, _INTENSITY_CENTRE_DB + mi, cfg.intensity_floor_db)
        out[:, 3] = np.where(has, np.maximum(si2 / cnt_safe - mi * mi, 0.0), 0.0)
        out[:, 4] = np.where(has, nv / cnt_safe, 0.0)
        voiced = nv > 0
        nv_safe = np.where(voiced, nv, 1.0)
        mp = sp / nv_safe
        vp = np.maximum(sp2 / nv_safe - mp * mp, 0.0)
        if cfg.semitones:
            if cfg.pitch_reference_hz is not None:
                ref = np.full(len(k), math.log2(cfg.pitch_reference_hz) - plan.log_centre)
            else:
                ref = self._medians_at(k)
            mean = 12.0 * (mp - np.where(voiced, ref, 0.0))
            var = 144.0 * vp
        else:
            mean = plan.centre_hz + mp
            var = vp
        out[:, 0] = np.where(voiced, mean, no_pitch_value(cfg))
        out[:, 1] = np.where(voiced, var, 0.0)
        return out

    def _medians_at(self, k: np.ndarray) -> np.ndarray:
        return np.asarray(self.medians, dtype=np.float64)[k - self.median_base]


class _RunningMedian:
    """Median of a growing sequence (two heaps); the same pushes give the same value."""

    def __init__(self) -> None:
        self.low: list[float] = []  # max-heap (negated)
        self.high: list[float] = []  # min-heap

    def push(self, v: float) -> None:
        if not self.low or v <= -self.low[0]:
            heapq.heappush(self.low, -v)
        else:
            heapq.heappush(self.high, v)
        if len(self.low) > len(self.high) + 1:
            heapq.heappush(self.high, -heapq.heappop(self.low))
        elif len(self.high) > len(self.low):
            heapq.heappush(self.low, -heapq.heappop(self.high))

    def value(self) -> float:
        if not self.low:
            return math.nan
        if len(self.low) > len(self.high):
            return -self.low[0]
        return 0.5 * (-self.low[0] + self.high[0])


def _segment_input(samples: np.ndarray, start: int, stop: int) -> np.ndarray:
    """``samples[start:stop]`` with zeros where the range leaves the signal."""
    n = len(samples)
    lo, hi = max(start, 0), min(stop, n)
    if lo == start and hi == stop:
        return samples[start:stop]
    out = np.zeros(stop - start)
    if hi > lo:
        out[lo - start:hi - start] = samples[lo:hi]
    return out


def _check_fps(fps: float) -> float:
    try:
        f = float(fps)
    except (TypeError, ValueError):
        raise AudioError(f"fps must be a number, got {fps!r}") from None
    if not math.isfinite(f) or f <= 0:
        raise AudioError(f"fps must be positive, got {fps!r}")
    return f


def extract_features(audio: Audio, fps: float, config: ProsodyConfig | None = None
                     ) -> FeatureTrack:
    """Windowed prosody statistics at every motion frame.

    Parameters
    ----------
    audio : Audio
        At least ``config.window_s`` long.
    fps : float
        Frame rate of the result (any positive float, e.g. 1 / 0.041667).
    config : ProsodyConfig or None
        Defaults to ``ProsodyConfig()``.

    Returns
    -------
    FeatureTrack
        ``values (T, 5)`` with :data:`FEATURE_NAMES`, ``T = n_frames_for(N, sr, fps)``, frame
        ``i`` at ``i / fps`` summarising the causal window described in the module notes.
        Units: Hz and Hz^2 (semitones and semitones^2 with ``semitones``), dB and dB^2, share.

    Raises
    ------
    AudioError
        The audio is shorter than the window.
    """
    return _run(audio, fps, config or ProsodyConfig(), raw=False)[0]


def prosody_frames(audio: Audio, fps: float, config: ProsodyConfig | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Raw Praat pitch and intensity sampled at every motion frame (for display and export).

    The analysis frame centred nearest to each frame time ``i / fps`` is taken from the same
    segment analysis as :func:`extract_features` (the end of the file is zero-padded to complete
    the last segment). These are not windowed statistics and not causal: they sit on the
    audio's own time axis. Any length of audio is accepted.

    Returns
    -------
    pitch_hz : ndarray, shape (T,)
        F0 in Hz, NaN where unvoiced (also with ``config.semitones``).
    intensity_db : ndarray, shape (T,)
        Intensity in dB, clamped below at ``config.intensity_floor_db``.
    """
    config = replace(config or ProsodyConfig(), semitones=False)
    _, pitch, inten = _run(audio, fps, config, raw=True, check_length=False)
    return pitch, inten


def features_and_frames(audio: Audio, fps: float, config: ProsodyConfig | None = None
                        ) -> tuple[FeatureTrack, np.ndarray, np.ndarray]:
    """:func:`extract_features` and :func:`prosody_frames` from one analysis (half the cost)."""
    return _run(audio, fps, config or ProsodyConfig(), raw=True)


def _run(audio: Audio, fps: float, config: ProsodyConfig, raw: bool, check_length: bool = True
         ) -> tuple[FeatureTrack, np.ndarray | None, np.ndarray | None]:
    fps = _check_fps(fps)
    if check_length and audio.duration_s + 1e-9 < config.window_s:
        where = f"{audio.path}: " if audio.path else ""
        raise AudioError(f"{where}the audio lasts {audio.duration_s:.3f} s, shorter than the "
                         f"{config.window_s:g} s feature window; use a longer recording or a "
                         "shorter window")
    plan = _plan_for(float(audio.sample_rate), config)
    seg = _Segments(plan, keep_raw=raw)
    n = audio.n_samples
    k_stats = plan.complete_segments(n)
    k_max = k_stats
    if raw:  # zero-padded segments up to the end of the file, for the raw values only
        k_max = max(k_stats, int(math.ceil(audio.duration_s / plan.hop_time + 1e-9)) + 1)
    for k in range(1, k_max + 1):
        seg.analyse(_segment_input(audio.samples, *plan.input_range(k)))
    t = n_frames_for(n, audio.sample_rate, fps)
    kf = plan.complete_segments(samples_at_frames(np.arange(t), fps, audio.sample_rate))
    track = FeatureTrack(seg.stats(kf), feature_names(config), fps, 0.0)
    if not raw:
        return track, None, None
    pitch = np.concatenate(seg.raw_pitch)
    inten = np.concatenate(seg.raw_intensity)
    j = np.rint((np.arange(t) / fps - plan.first_centre) / plan.dt).astype(np.int64)
    j = np.clip(j, 0, len(pitch) - 1)
    return track, pitch[j], inten[j]


def describe_latency(sample_rate: float, config: ProsodyConfig | None = None) -> dict:
    """Timing of the analysis for a sample rate: hop, lookahead, latency range (seconds)."""
    plan = _plan_for(float(sample_rate), config or ProsodyConfig())
    return {"hop_s": plan.hop_time, "lookahead_s": plan.lookahead_s,
            "latency_min_s": plan.lookahead_s, "latency_max_s": plan.lookahead_s + plan.hop_time,
            "frame_step_s": plan.dt, "window_frames": plan.window_frames,
            "decimation": plan.q, "analysis_rate_hz": plan.rate}
