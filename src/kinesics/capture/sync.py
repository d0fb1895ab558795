"""Sync-event detection and alignment of a take's motion and audio (DESIGN.md step 1).

Clock model
-----------
The motion's clock is the reference. An instant at motion time ``t`` (seconds from motion frame
0) is heard at audio time ``a = offset_s + drift * t`` (seconds from the audio's first sample).
So ``offset_s > 0`` means the audio recording started ``offset_s`` before the motion, and
``drift`` is the clock ratio, audio seconds per motion second (``drift_ppm = (drift - 1) * 1e6``;
a sound card running 100 ppm fast against the mocap clock has ``drift = 1.0001``).

Events
------
* Audio: the stimulus's sharp cue (:func:`kinesics.capture.countdown.cue_waveform`), found by a
  normalised matched filter, which speech and noise do not imitate; the event time is the cue's
  onset.
* Motion: the actor holds a still posture (through the countdown) and then moves sharply out of
  it. The detector works on the overall joint speed (root-relative joint positions, scaled by
  ``Skeleton.size()``, mean over joints) with thresholds relative to the take's own median speed;
  the event time is the onset of the move: its rising edge (through 20 % and 50 % of the way
  from the hold's level to the move's peak, interpolated between frames) extended back down to
  the hold's level.

The actor's reaction time becomes part of the fitted offset unless it is given
(``reaction_s``); it is the same at both ends, so it does not bias the drift.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy import ndimage, signal

from kinesics.audio.features import n_samples_for_frames
from kinesics.capture.countdown import CUE_F0_HZ, CUE_F1_HZ, _check_rate, cue_waveform
from kinesics.errors import CaptureError
from kinesics.motion import Motion

# ---------------------------------------------------------------------------- audio helpers


def samples_of(audio: Any, sample_rate: float | None = None) -> tuple[np.ndarray, float]:
    """Mono samples ``(N,)`` float64 and the sample rate of an Audio or of a plain array.

    Parameters
    ----------
    audio : kinesics.audio.Audio or ndarray, shape (N,)
        Anything with ``samples`` and ``sample_rate`` attributes, or the samples themselves.
    sample_rate : float, optional
        Needed (and only allowed) when ``audio`` is an array.
    """
    if hasattr(audio, "samples") and hasattr(audio, "sample_rate"):
        if sample_rate is not None and float(sample_rate) != float(audio.sample_rate):
            raise CaptureError(f"sample_rate={sample_rate} given for audio at "
                               f"{audio.sample_rate} Hz; leave it out")
        x, sr = audio.samples, audio.sample_rate
    else:
        if sample_rate is None:
            raise CaptureError("audio given as an array needs sample_rate")
        x, sr = audio, sample_rate
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise CaptureError(f"audio samples must be mono (N,), got shape {x.shape}")
    sr = float(sr)
    if not np.isfinite(sr) or sr <= 0:
        raise CaptureError(f"sample rate must be a positive number, got {sr!r}")
    return x, sr


def resample_clock(samples: np.ndarray, sample_rate: float, offset_s: float, drift_ppm: float,
                   n_out: int, start_s: float = 0.0, taps: int = 8) -> np.ndarray:
    """Audio put on the motion clock: output sample ``n`` is the input at audio time
    ``offset_s + drift * (start_s + n / sample_rate)``, ``drift = 1 + drift_ppm * 1e-6``.

    Parameters
    ----------
    samples : ndarray, shape (N,)
        Input audio.
    sample_rate : float
        Its (nominal) rate; the output has the same rate, now counted on the motion clock.
    offset_s, drift_ppm : float
        Clock model (module docstring).
    n_out : int
        Output length.
    start_s : float
        Motion time of output sample 0.
    taps : int
        Half-width of the Lanczos (windowed-sinc) interpolation kernel.

    Returns
    -------
    ndarray, shape (n_out,)
        Times outside the recording are digital silence (zeros). When ``drift_ppm == 0`` and the
        shift is a whole number of samples the result is an exact copy of the input samples;
        otherwise band-limited Lanczos interpolation (flat to about 0.4 of the sample rate).
    """
    x = np.asarray(samples, dtype=float)
    n_out = int(n_out)
    drift = clock_ratio(drift_ppm)
    out = np.zeros(max(n_out, 0))
    if n_out <= 0 or x.size == 0:
        return out
    pos0 = (offset_s + drift * start_s) * sample_rate  # input index of output sample 0
    if drift == 1.0 and abs(pos0 - round(pos0)) < 1e-6:
        i0 = int(round(pos0))
        src0, src1 = max(i0, 0), min(i0 + n_out, x.size)
        if src1 > src0:
            out[src0 - i0:src1 - i0] = x[src0:src1]
        return out
    k = np.arange(-taps + 1, taps + 1)
    block = 1 << 15
    for b0 in range(0, n_out, block):
        n = np.arange(b0, min(b0 + block, n_out))
        p = pos0 + drift * n
        base = np.floor(p).astype(np.int64)
        idx = base[:, None] + k  # (B, 2 taps)
        d = p[:, None] - idx
        w = np.sinc(d) * np.sinc(d / taps)
        w /= w.sum(axis=1, keepdims=True)
        valid = (idx >= 0) & (idx < x.size)
        vals = np.where(valid, x[np.clip(idx, 0, x.size - 1)], 0.0)
        out[b0:b0 + n.size] = np.einsum("ij,ij->i", w, vals)
    return out


def clock_ratio(drift_ppm: float) -> float:
    """Audio seconds per motion second of a clock drift: ``1 + drift_ppm * 1e-6``."""
    return 1.0 + float(drift_ppm) * 1e-6


# ---------------------------------------------------------------------------- audio cues


def cue_scores(audio: Any, sample_rate: float | None = None, *,
               band: bool = True) -> tuple[np.ndarray, float]:
    """Normalised matched-filter score of the sync cue at every lag.

    With ``band`` (default) the recording and the cue are first band-passed (zero phase) to
    the cue's band, 0.8 x ``CUE_F0_HZ`` to 1.1 x ``CUE_F1_HZ``.

    Returns
    -------
    score : ndarray, shape (N - L + 1,)
        ``|<x[k:k+L], cue>| / (|cue| |x[k:k+L]|)`` in [0, 1] (1: the cue alone); windows
        quieter than -80 dBFS score 0.
    sample_rate : float
    """
    x, sr = samples_of(audio, sample_rate)
    _check_rate(sr)
    cue = cue_waveform(sr)
    L = cue.size
    if x.size < L:
        return np.zeros(0), sr
    if band:
        # zero-phase band-pass to the cue's band: rumble, hum and hiss outside it no longer
        # dilute the score, and nothing is shifted in time
        sos = signal.butter(4, [0.8 * CUE_F0_HZ, min(1.1 * CUE_F1_HZ, 0.45 * sr)], "bandpass",
                            fs=sr, output="sos")
        x = signal.sosfiltfilt(sos, x)
        cue = signal.sosfiltfilt(sos, cue)
    corr = signal.oaconvolve(x, cue[::-1], mode="valid")
    c2 = np.concatenate(([0.0], np.cumsum(x * x)))
    energy = np.maximum(c2[L:] - c2[:-L], 0.0)
    quiet = energy < L * 1e-8  # rms below -80 dBFS
    denom = np.linalg.norm(cue) * np.sqrt(np.where(quiet, 1.0, energy))
    score = np.where(quiet, 0.0, np.abs(corr) / denom)
    return np.minimum(score, 1.0), sr


def find_audio_cues(audio: Any, sample_rate: float | None = None, *, threshold: float = 0.5,
                    min_separation_s: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Every sync cue in a recording.

    Parameters
    ----------
    audio : Audio or ndarray (N,)
    sample_rate : float, optional
        With an array.
    threshold : float
        Minimum matched-filter score (0-1). On the shared speech corpora (68 files) speech
        scores at most 0.39; a cue in white noise of its own RMS (0 dB) scores about 0.84,
        at -5 dB about 0.67, at -10 dB about 0.43 (missed).
    min_separation_s : float
        Peaks closer than this are one cue (the highest wins).

    Returns
    -------
    times_s : ndarray, shape (K,)
        Cue onsets in seconds from the first sample (sub-sample, parabolic peak), ascending.
    scores : ndarray, shape (K,)
    """
    score, sr = cue_scores(audio, sample_rate)
    cand = np.flatnonzero(score >= threshold)
    if cand.size == 0:
        return np.zeros(0), np.zeros(0)
    sep = max(1, int(round(min_separation_s * sr)))
    splits = np.flatnonzero(np.diff(cand) > sep) + 1
    times, scores = [], []
    for group in np.split(cand, splits):
        i = int(group[np.argmax(score[group])])
        frac = 0.0
        if 0 < i < score.size - 1:
            y0, y1, y2 = score[i - 1], score[i], score[i + 1]
            den = y0 - 2 * y1 + y2
            if den < 0:
                frac = float(np.clip(0.5 * (y0 - y2) / den, -0.5, 0.5))
        times.append((i + frac) / sr)
        scores.append(float(score[i]))
    return np.asarray(times), np.asarray(scores)


def detect_audio_cues(audio: Any, sample_rate: float | None = None, *,
                      threshold: float = 0.5) -> tuple[float, float]:
    """Start and end sync cue of a take's recording.

    The start cue is the first cue in the first half of the recording, the end cue the last
    one in the second half.

    Returns
    -------
    start_cue_s, end_cue_s : float
        Seconds from the recording's first sample.

    Raises
    ------
    CaptureError
        No cue at the start or at the end; the message names the end and the stream (audio).
    """
    x, sr = samples_of(audio, sample_rate)
    times, scores = find_audio_cues(x, sr, threshold=threshold)
    half = x.size / sr / 2
    where = f" in {audio.path}" if getattr(audio, "path", None) else ""
    best = float(cue_scores(x, sr)[0].max(initial=0.0)) if times.size == 0 else None
    out = []
    for end, sel in (("start", times < half), ("end", times >= half)):
        if not np.any(sel):
            found = (f"best match score {best:.2f}" if best is not None else
                     f"cues found only at {', '.join(f'{t:.3f} s' for t in times)}")
            raise CaptureError(
                f"no sync cue found in the audio at the {end} of the take{where} "
                f"({'first' if end == 'start' else 'second'} half, 0-{half:.2f} s"
                f"{'' if end == 'start' else f' to {2 * half:.2f} s'}; score threshold "
                f"{threshold}, {found}). The recording must hold the stimulus of "
                "'kinesics countdown' (countdown and cue before and after the speech); "
                "lower the threshold for a very noisy recording."
            )
        t = times[sel]
        out.append(float(t[0] if end == "start" else t[-1]))
    return out[0], out[1]


# ---------------------------------------------------------------------------- motion events


def motion_speed(motion: Motion, smooth_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Overall joint speed of a take, unit-free.

    Parameters
    ----------
    motion : Motion
    smooth_s : float
        Average the joint velocity vectors over a centred window of about this length (s)
        before taking their norm; this removes the jitter of high-rate captures, whose
        per-frame speed is mostly noise. 0: per-frame speed.

    Returns
    -------
    times_s : ndarray, shape (F - 1,)
        Mid-frame times ``(k + 0.5) / fps``.
    speed : ndarray, shape (F - 1,)
        Mean over non-root joints of the speed of the joint's position relative to the root,
        divided by ``Skeleton.size()``: figure sizes per second.
    """
    F = motion.n_frames
    if F < 2:
        return np.zeros(0), np.zeros(0)
    pos = motion.global_positions()
    rel = pos - pos[:, :1]
    if motion.n_joints > 1:
        rel = rel[:, 1:]
    vel = np.diff(rel, axis=0) * motion.fps
    w = 2 * int(round(smooth_s * motion.fps / 2)) + 1
    if w > 1:
        vel = ndimage.uniform_filter1d(vel, w, axis=0, mode="nearest")
    speed = np.linalg.norm(vel, axis=2).mean(axis=1) / motion.skeleton.size()
    return (np.arange(F - 1) + 0.5) / motion.fps, speed


@dataclass(frozen=True)
class MotionEventConfig:
    """Thresholds of the motion sync-event detector (all relative, no units of length).

    Parameters
    ----------
    hold_s : float
        The still posture must last at least this long before the move (s).
    hold_share : float
        Share of the hold window that must be below the still level (tolerates blips).
    still_factor, still_fraction : float
        Still level = the larger of ``still_factor`` x the take's median (smoothed) speed and
        ``still_fraction`` x the move's peak speed: a hold is still compared with the take's
        typical motion or, for a very quiet actor whose hold is as still as their listening,
        compared with the sync move itself.
    move_factor : float
        The move's (smoothed) speed must reach ``move_factor`` x the median speed.
    rise_s : float
        The speed must go from the still level to the move level within this time (s).
    strength_fraction : float
        :func:`detect_motion_events` considers only events whose peak speed reaches this
        fraction of the strongest event in the same half of the take, so that a small fidget
        after a quiet moment before the countdown is not taken for the sync move.
    smooth_s : float
        Velocity smoothing for the still/move decision (:func:`motion_speed`).
    onset_smooth_s : float
        The lighter smoothing of the speed the onset is timed on (only acts from about 60 fps
        up, where per-frame jitter would otherwise move the level crossings).
    onset_levels : tuple of float
        The onset is found by extending the rising edge, through the points where the
        per-frame speed crosses these two fractions of the way from the hold's median level to
        the move's peak, back down to the hold's level (robust to jitter, unbiased for a move
        whose speed rises linearly).
    """

    hold_s: float = 1.5
    hold_share: float = 0.9
    still_factor: float = 1.0
    still_fraction: float = 0.1
    move_factor: float = 3.0
    rise_s: float = 0.3
    strength_fraction: float = 0.5
    smooth_s: float = 0.1
    onset_smooth_s: float = 0.025
    onset_levels: tuple[float, float] = (0.2, 0.5)


def _crossing(t: np.ndarray, s: np.ndarray, i: int, level: float) -> float:
    """Time where ``s`` rises through ``level`` between samples ``i`` and ``i + 1``."""
    ds = s[i + 1] - s[i]
    frac = float(np.clip((level - s[i]) / ds, 0.0, 1.0)) if ds > 0 else 0.0
    return float(t[i] + frac * (t[i + 1] - t[i]))


def motion_event_candidates(motion: Motion, config: MotionEventConfig | None = None
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Every hold-then-sharp-move event of a take, with its strength.

    Returns
    -------
    times_s : ndarray, shape (K,)
        Onset times of the moves in seconds from motion frame 0, ascending.
    peaks : ndarray, shape (K,)
        Peak smoothed speed of each move, in multiples of the take's median speed.
    """
    cfg = config or MotionEventConfig()
    lo_f, hi_f = cfg.onset_levels
    if not 0 < lo_f < hi_f < 1:
        raise CaptureError(f"onset_levels must be two fractions 0 < a < b < 1, got "
                           f"{cfg.onset_levels}")
    t, raw = motion_speed(motion, cfg.onset_smooth_s)
    _, s = motion_speed(motion, cfg.smooth_s)
    none = (np.zeros(0), np.zeros(0))
    if s.size < 3:
        return none
    scale = float(np.median(s))
    if scale <= 0:
        scale = float(np.mean(s))
    if scale <= 0:
        return none
    fps = motion.fps
    M = s.size
    high = s >= cfg.move_factor * scale
    n_hold = max(1, int(round(cfg.hold_s * fps)))
    n_rise = max(1, int(round(cfg.rise_s * fps)))
    n_smooth = int(round(cfg.smooth_s * fps / 2)) + 1
    ups = np.flatnonzero(high[1:] & ~high[:-1]) + 1
    events: dict[float, float] = {}
    for h in ups:
        peak_s = float(s[h:h + n_rise + 1].max())
        still_level = max(cfg.still_factor * scale, cfg.still_fraction * peak_s)
        before = np.flatnonzero(s[max(0, h - n_rise - 1):h] <= still_level)
        if before.size == 0:
            continue  # no still moment just before the rise: not sharp out of a hold
        o = max(0, h - n_rise - 1) + int(before[-1])  # last still sample before the rise
        lo = o + 1 - n_hold
        if lo < 0 or np.count_nonzero(s[lo:o + 1] <= still_level) < cfg.hold_share * n_hold:
            continue
        base = float(np.median(raw[lo:o + 1]))
        r0, r1 = max(lo, o - n_smooth), min(M, h + n_rise + n_smooth)
        seg = raw[r0:r1]
        peak = float(seg.max())
        l_lo = base + lo_f * (peak - base)
        l_hi = base + hi_f * (peak - base)
        i_hi = int(np.argmax(seg >= l_hi))  # first sample at or above the upper level
        if i_hi == 0:
            continue
        below = np.flatnonzero(seg[:i_hi] < l_lo)
        if below.size == 0:
            continue
        i_lo = int(below[-1])
        t_lo = _crossing(t[r0:r1], seg, i_lo, l_lo)
        t_hi = _crossing(t[r0:r1], seg, i_hi - 1, l_hi)
        onset = t_lo - (t_hi - t_lo) * lo_f / (hi_f - lo_f)
        events[onset] = max(events.get(onset, 0.0), peak_s / scale)
    times = np.array(sorted(events))
    return times, np.array([events[x] for x in times])


def find_motion_events(motion: Motion, config: MotionEventConfig | None = None) -> np.ndarray:
    """Onset times ``(K,)`` (s, ascending) of every hold-then-sharp-move event of a take."""
    return motion_event_candidates(motion, config)[0]


def detect_motion_events(motion: Motion,
                         config: MotionEventConfig | None = None) -> tuple[float, float]:
    """Start and end sync events of a take's motion: the first hold-then-sharp-move in the
    first half of the take and the last one in the second half (among the events at least
    ``strength_fraction`` as strong as the strongest one of that half).

    Returns
    -------
    start_s, end_s : float
        Onset of the move, seconds from motion frame 0.

    Raises
    ------
    CaptureError
        None found at the start or at the end; the message names the end and the stream.
    """
    cfg = config or MotionEventConfig()
    ev, peaks = motion_event_candidates(motion, cfg)
    half = motion.duration_s / 2
    _, s = motion_speed(motion, cfg.smooth_s)
    med = float(np.median(s)) if s.size else 0.0
    mx = float(s.max()) if s.size else 0.0
    out = []
    for end, sel in (("start", ev < half), ("end", ev >= half)):
        if not np.any(sel):
            raise CaptureError(
                f"no sync event found in the motion at the {end} of the take "
                f"({'first' if end == 'start' else 'second'} half of {motion.duration_s:.2f} s; "
                f"events found at: {', '.join(f'{e:.2f} s' for e in ev) or 'none'}). Expected "
                f"the actor to hold still for >= {cfg.hold_s} s and then move sharply (speed "
                f">= {cfg.move_factor} x median within {cfg.rise_s} s); the take's median speed "
                f"is {med:.4g} and its peak {mx:.4g} figure sizes/s ({mx / med if med else 0:.1f}"
                " x median). Check the take or adjust MotionEventConfig."
            )
        e, p = ev[sel], peaks[sel]
        e = e[p >= cfg.strength_fraction * p.max()]
        out.append(float(e[0] if end == "start" else e[-1]))
    return out[0], out[1]


# ---------------------------------------------------------------------------- fit and align


class SyncFit(NamedTuple):
    """Least-squares clock fit ``audio_time = offset_s + (1 + drift_ppm 1e-6) * motion_time``.

    ``residual_s`` is the RMS residual (s); exactly 0 with two events (two points fix a line).
    """

    offset_s: float
    drift_ppm: float
    residual_s: float


def fit_sync(audio_events: Any, motion_events: Any, *, max_drift: float = 0.01) -> SyncFit:
    """Offset and clock ratio from paired events.

    Parameters
    ----------
    audio_events : array-like, shape (K,)
        Event times in the audio (s), K >= 2.
    motion_events : array-like, shape (K,)
        The same events in the motion (s).
    max_drift : float
        Largest plausible ``|drift - 1|``; beyond it the events do not match each other.

    Returns
    -------
    SyncFit
        ``(offset_s, drift_ppm, residual_s)``.
    """
    a = np.asarray(audio_events, dtype=float).reshape(-1)
    m = np.asarray(motion_events, dtype=float).reshape(-1)
    if a.shape != m.shape or a.size < 2:
        raise CaptureError(f"fit_sync needs the same number (>= 2) of audio and motion events, "
                           f"got {a.size} and {m.size}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(m))):
        raise CaptureError("sync event times must be finite")
    if np.ptp(m) <= 0:
        raise CaptureError("the motion events all happen at the same time; cannot fit drift")
    A = np.stack([np.ones_like(m), m], axis=1)
    (offset, drift), *_ = np.linalg.lstsq(A, a, rcond=None)
    res = a - (offset + drift * m)
    residual = float(np.sqrt(np.mean(res * res))) if a.size > 2 else 0.0
    if not abs(drift - 1) <= max_drift:
        raise CaptureError(
            f"fitted clock ratio {drift:.6f} differs from 1 by more than {max_drift:g}: the "
            f"events do not match (audio at {', '.join(f'{x:.3f}' for x in a)} s, motion at "
            f"{', '.join(f'{x:.3f}' for x in m)} s). Check that both streams hold the same "
            "countdowns."
        )
    return SyncFit(float(offset), float((drift - 1.0) * 1e6), residual)


@dataclass(frozen=True)
class SyncReport:
    """What :func:`align_take` found and did.

    Times: ``*_events_s`` in each stream's own clock; ``start_frame``/``end_frame`` the kept
    motion frames ``[start_frame, end_frame)`` of the input (end exclusive); ``audio_start_s``
    the input audio time of output sample 0.
    """

    offset_s: float
    drift_ppm: float
    residual_s: float
    audio_events_s: tuple[float, ...]
    motion_events_s: tuple[float, ...]
    reaction_s: float
    start_frame: int
    end_frame: int
    n_frames: int
    fps: float
    sample_rate: float
    n_samples: int
    audio_start_s: float
    duration_s: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict."""
        d = asdict(self)
        d["audio_events_s"] = list(self.audio_events_s)
        d["motion_events_s"] = list(self.motion_events_s)
        return d


def align_take(motion: Motion, audio: Any, sample_rate: float | None = None, *,
               trim_start_s: float = 0.0, trim_end_s: float = 0.0, reaction_s: float = 0.0,
               cue_threshold: float = 0.5, motion_config: MotionEventConfig | None = None,
               max_drift: float = 0.01) -> tuple[Motion, np.ndarray, SyncReport]:
    """Find the sync events in both streams, fit the clocks, and cut one aligned take.

    The aligned take keeps what lies between the two cues: motion frames from the one holding
    the start cue (frame ``k`` holds the times ``[k / fps, (k + 1) / fps)``; the cue time is
    moved later by ``trim_start_s``) to the one holding the end cue (moved earlier by
    ``trim_end_s``), both included. So the start cue's onset is inside the aligned audio's first
    frame. The kept span therefore still holds the actor's sync move after the
    start cue and the closing countdown's hold; trim them with ``trim_start_s``/``trim_end_s``
    (the stimulus meta of :func:`make_stimulus` gives the speech's place relative to the cues).
    The audio is resampled onto the motion clock (drift undone) at its own nominal rate, so that
    output sample ``n`` is heard at output frame ``n * fps / sample_rate``; its length is the
    fewest samples that give exactly ``n_frames`` feature frames.

    Parameters
    ----------
    motion : Motion
    audio : Audio or ndarray (N,)
    sample_rate : float, optional
        With an array.
    trim_start_s, trim_end_s : float
        Extra seconds dropped after the start cue and before the end cue.
    reaction_s : float
        The actor's known reaction time (s): motion events are moved earlier by it, so that the
        offset refers to the sound itself.
    cue_threshold : float
        See :func:`find_audio_cues`.
    motion_config : MotionEventConfig, optional
    max_drift : float
        See :func:`fit_sync`.

    Returns
    -------
    motion : Motion
        The kept frames.
    samples : ndarray, shape (n_samples,)
        Audio on the motion's clock, starting with the motion.
    report : SyncReport
    """
    x, sr = samples_of(audio, sample_rate)
    a0, a1 = detect_audio_cues(audio, sample_rate, threshold=cue_threshold)
    m0, m1 = detect_motion_events(motion, motion_config)
    mev = np.array([m0, m1]) - reaction_s
    fit = fit_sync([a0, a1], mev, max_drift=max_drift)
    # the cues on the motion clock, from the fit (equal to mev with two events)
    drift = clock_ratio(fit.drift_ppm)
    c0, c1 = ((np.array([a0, a1]) - fit.offset_s) / drift)
    fps = motion.fps
    k0 = max(0, int(np.floor((c0 + trim_start_s) * fps + 1e-9)))
    k1 = min(motion.n_frames, int(np.floor((c1 - trim_end_s) * fps + 1e-9)) + 1)
    if k1 - k0 < 1:
        raise CaptureError(
            f"nothing left between the sync events: start cue at {c0:.3f} s + trim "
            f"{trim_start_s} s, end cue at {c1:.3f} s - trim {trim_end_s} s (motion clock)"
        )
    out_motion = motion[k0:k1]
    n_out = n_samples_for_frames(k1 - k0, fps, sr)
    start_s = k0 / fps
    y = resample_clock(x, sr, fit.offset_s, fit.drift_ppm, n_out, start_s=start_s)
    report = SyncReport(
        offset_s=fit.offset_s, drift_ppm=fit.drift_ppm,
        residual_s=fit.residual_s, audio_events_s=(a0, a1), motion_events_s=(m0, m1),
        reaction_s=float(reaction_s), start_frame=k0, end_frame=k1, n_frames=k1 - k0,
        fps=fps, sample_rate=sr, n_samples=n_out,
        audio_start_s=fit.offset_s + drift * start_s, duration_s=(k1 - k0) / fps,
    )
    return out_motion, y, report
