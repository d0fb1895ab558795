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
  onset (to well under a millisecond, :data:`AUDIO_SIGMA_S`).
* Motion: the actor holds still through the countdown and at the cue turns one joint sharply
  by about 20 degrees (a head nod or turn, an arm raise: :class:`MotionEventConfig` states the
  protocol). Every hold-then-move of the take is a candidate, one per joint that turned
  (:func:`motion_event_candidates`: the fastest joint's angular speed finds it, so one joint's
  move is not averaged away); its onset is timed between frames by fitting a smooth profile over
  a baseline with a trend to the joint's rotation from the held pose along the move's
  direction, with an uncertainty that grows with the hold's and the fit's noise. A move back
  after a short dwell (a nod's return) is marked as such.
* Pairing: the same move at both cues (same joint, size and direction, holds of at least
  ``pair_hold_s``), separated like the cues (:func:`pair_events`), so a natural move
  elsewhere, a nod's return or another joint's move is never taken for a sync move; when no
  pair is consistent the refusal names the move without a partner. Hand marks
  (:func:`marked_event`) replace the pairing for takes where the actor did something else.

Fit
---
Two events fix an offset; whether they can also tell a clock drift depends on their timing
uncertainty over their distance (:func:`fit_clock`): drift is fitted only when its estimate is
beyond two standard deviations and within the largest plausible drift, and events that
disagree by more than the largest plausible drift and their uncertainty allow (an actor
reacting 150 ms later at one cue) are refused rather than fitted as a drift. The
report states the offset's and drift's uncertainty (with the share of a drift left unfitted)
and the alignment error left at each event, with its uncertainty.

The actor's reaction time becomes part of the fitted offset unless it is given
(``reaction_s``); a constant reaction does not bias the drift, a different one is what the
disagreement check catches.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy import ndimage, signal

from kinesics.audio.features import n_samples_for_frames
from kinesics.capture.countdown import CUE_F0_HZ, CUE_F1_HZ, _check_rate, cue_waveform
from kinesics.errors import CaptureError
from kinesics.motion import Motion, quat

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
    if drift == 1.0:
        # one fractional delay for every sample: a single kernel, applied by convolution
        base0 = int(np.floor(pos0))
        w = _lanczos_weights(np.array([pos0 - base0]), k, taps)[0]
        lo, hi = base0 - taps + 1, base0 + taps + n_out  # input span read, [lo, hi)
        seg = np.zeros(hi - lo)
        s0, s1 = max(lo, 0), min(hi, x.size)
        if s1 > s0:
            seg[s0 - lo:s1 - lo] = x[s0:s1]
        return np.correlate(seg, w, mode="valid")[:n_out]
    block = 1 << 15
    for b0 in range(0, n_out, block):
        n = np.arange(b0, min(b0 + block, n_out))
        p = pos0 + drift * n
        base = np.floor(p).astype(np.int64)
        w = _lanczos_weights(p - base, k, taps)
        idx = base[:, None] + k  # (B, 2 taps)
        valid = (idx >= 0) & (idx < x.size)
        vals = np.where(valid, x[np.clip(idx, 0, x.size - 1)], 0.0)
        out[b0:b0 + n.size] = np.einsum("ij,ij->i", w, vals)
    return out


def _lanczos_weights(frac: np.ndarray, k: np.ndarray, taps: int) -> np.ndarray:
    """Normalised Lanczos weights ``(B, K)`` of the input samples ``floor(p) + k`` for an
    output at ``p = floor(p) + frac``: ``sinc(d) sinc(d / taps)``, ``d = frac - k``.

    The sines come from angle sums (``sin(pi (f - k)) = (-1)^k sin(pi f)``, and the window's
    from ``sin(a - b)``), so only four per output are evaluated, not two per tap.
    """
    f = frac[:, None]
    d = f - k[None, :]
    a = np.pi * frac / taps
    bk = np.pi * k / taps
    num = ((np.where(k % 2 == 0, 1.0, -1.0)[None, :] * np.sin(np.pi * frac)[:, None])
           * (np.sin(a)[:, None] * np.cos(bk)[None, :] - np.cos(a)[:, None] * np.sin(bk)[None, :]))
    zero = np.abs(d) < 1e-12
    w = np.where(zero, 1.0, taps * num / (np.pi * np.pi * np.where(zero, 1.0, d * d)))
    return w / w.sum(axis=1, keepdims=True)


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


def joint_speed(motion: Motion, smooth_s: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Angular speed of the fastest joint, degrees per second.

    Every joint's local rotation counts (the root's too), so a move of one joint (a head nod,
    an arm raise, a turn of the body) stands out whole instead of being averaged with the
    joints that stay still.

    Parameters
    ----------
    motion : Motion
    smooth_s : float
        Each joint's per-frame angular speed is averaged over a centred window of about this
        length (s) before the maximum over joints is taken (removes capture jitter).

    Returns
    -------
    times_s : ndarray, shape (F - 1,)
        Mid-frame times ``(k + 0.5) / fps``.
    speed : ndarray, shape (F - 1,)
        ``max_j`` of joint ``j``'s smoothed angular speed, deg/s.
    """
    F = motion.n_frames
    if F < 2:
        return np.zeros(0), np.zeros(0)
    r = motion.rotations
    w = np.degrees(quat.angle_between(r[:-1], r[1:])) * motion.fps  # (F-1, J)
    n = 2 * int(round(smooth_s * motion.fps / 2)) + 1
    if n > 1:
        w = ndimage.uniform_filter1d(w, n, axis=0, mode="nearest")
    return (np.arange(F - 1) + 0.5) / motion.fps, w.max(axis=1)


@dataclass(frozen=True)
class MotionEventConfig:
    """The sync move the actor makes, and how the detector recognises it.

    The protocol (README, ``kinesics sync --help``): hold still for at least ``hold_s``
    through the countdown, then at the cue turn one joint sharply by about 20 degrees (a head
    nod or turn, an arm raise, a turn of the body) within about 0.3 s, the same move at both
    cues. Thresholds on speed are relative to the take's own motion; sizes are angles, so
    nothing depends on the file's length unit.

    Parameters
    ----------
    hold_s : float
        The protocol's hold (s): a pair whose holds are shorter (but at least ``pair_hold_s``)
        is aligned with a warning.
    pair_hold_s : float
        Least hold (s) before either move of an accepted pair: below it the hold's own noise
        cannot be told from the move's onset, and the pair is refused.
    min_hold_s : float
        Shortest hold (s) before a move counts as a candidate at all.
    hold_share : float
        Share of the hold that must be below the still level (tolerates blips).
    still_factor, still_fraction : float
        Still level = the largest of ``still_factor`` x the take's median joint speed
        (:func:`joint_speed`), ``still_factor`` x twice the median speed of its stillest second
        (the hold's sensor noise) and ``still_fraction`` x the move's peak speed.
    move_factor : float
        The move's speed must reach ``move_factor`` x the smaller of the take's median joint
        speed and twice that of its stillest second, and at least ``move_min_deg_s``.
    move_min_deg_s : float
        Least peak angular speed of the move (deg/s).
    min_angle_deg : float
        Least rotation of the moving joint(s) away from the held pose within
        ``move_window_s`` (degrees; the protocol asks for about 20).
    move_window_s : float
        Time after the hold in which the move reaches its size (s).
    rise_s : float
        The speed must go from the still level to the move level within this time (s).
    strength_fraction : float
        :func:`detect_motion_events` (without audio) considers only events at least this
        fraction as large (in degrees) as the largest one in the same half of the take.
    smooth_s : float
        Smoothing of the joint speeds (:func:`joint_speed`).
    pre_s : float
        Seconds of the hold before the move that the onset fit covers (its baseline and
        trend).
    noise_factor : float
        Onset uncertainty from the hold's noise: ``noise_factor * noise_deg / angle_deg *
        duration_s`` (s), added in quadrature to the fit's standard error. Calibrated on
        simulated holds with smooth sway and real idle motion (``benchmarks/bench_sync.py``).
    timing_floor_frames, timing_floor_s : float
        Least timing uncertainty of an onset: the larger of this many frames and seconds.
    max_onset_sigma_s : float
        A move whose onset cannot be timed to within this (s, one standard deviation: a slow
        start under idle motion) is not used as a sync move.
    same_angle_ratio, same_duration_ratio : float
        The end move must match the start move: its size (the fitted profile's) and duration
        within these factors.
    same_direction_deg : float
        ... and its direction (the rotation axis in the joint's frame) within this angle.
    return_s : float
        A move of the same joint in the opposite direction within this time after a move,
        after a dwell shorter than ``hold_s`` that began with that move, is its return (the end
        of a nod), not an event of its own.
    """

    hold_s: float = 1.5
    pair_hold_s: float = 1.0
    min_hold_s: float = 0.5
    hold_share: float = 0.9
    still_factor: float = 1.0
    still_fraction: float = 0.05
    move_factor: float = 3.0
    move_min_deg_s: float = 30.0
    min_angle_deg: float = 10.0
    move_window_s: float = 0.6
    rise_s: float = 0.3
    strength_fraction: float = 0.5
    smooth_s: float = 0.1
    pre_s: float = 0.4
    noise_factor: float = 40.0
    timing_floor_frames: float = 0.05
    timing_floor_s: float = 0.002
    max_onset_sigma_s: float = 0.06
    same_angle_ratio: float = 2.0
    same_duration_ratio: float = 3.5
    same_direction_deg: float = 45.0
    return_s: float = 4.0


@dataclass(frozen=True)
class MotionEvent:
    """A hold followed by a sharp move, found in a take's motion.

    Attributes
    ----------
    time_s : float
        Onset of the move (s from motion frame 0), between frames: the start of a smooth
        profile (:func:`_profile`) fitted, over a baseline with a trend, to the moving joint's
        rotation from the held pose along the move's direction.
    sigma_s : float
        Its timing uncertainty (s): the fit's standard error and the share of the hold's
        noise (``MotionEventConfig.noise_factor``) in quadrature, at least the config's
        floors.
    hold_s : float
        How long the figure held still before it (s).
    angle_deg : float
        How far the moving joint turned within ``move_window_s`` (degrees).
    joint : str
        The joint that turned most.
    peak_deg_s : float
        Peak angular speed of the move (deg/s).
    duration_s : float
        The fitted profile's duration (s); 0 when unknown.
    direction : tuple of float
        Unit rotation axis of the move in the joint's held frame; zeros when unknown.
    noise_deg : float
        RMS deviation (degrees) of the joint along the move's direction from a straight line
        over the hold's last second, or of the fit where larger: the noise the onset was
        timed against.
    is_return : bool
        The move takes the joint back from a move just before it (a nod's return).
    amplitude_deg : float
        Size of the fitted profile (degrees along the move's direction): the move itself,
        without the idle motion that may follow it within ``move_window_s``; 0 when unknown.
    rank : int
        0 for the joint that turned most out of this hold, 1, 2, ... for the next ones (each
        joint that turned by at least ``min_angle_deg`` is a candidate).
    """

    time_s: float
    sigma_s: float
    hold_s: float
    angle_deg: float
    joint: str
    peak_deg_s: float
    duration_s: float = 0.0
    direction: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise_deg: float = 0.0
    is_return: bool = False
    rank: int = 0
    amplitude_deg: float = 0.0

    def describe(self) -> str:
        """``"42.310 s (hold 2.3 s, neck 21 deg)"``."""
        ret = ", a return" if self.is_return else ""
        return (f"{self.time_s:.3f} s (hold {self.hold_s:.1f} s, {self.joint} "
                f"{self.angle_deg:.0f} deg{ret})")


def _profile(u: np.ndarray, p: float, q: float | None = None) -> np.ndarray:
    """The move's shape: the regularised incomplete beta function ``I_u(p, q)`` on ``[0, 1]``
    (0 before, 1 after; ``q = p`` when not given). ``p = q = 2`` is the smoothstep
    ``3u^2 - 2u^3``, ``p = q = 3`` the minimum-jerk profile ``10u^3 - 15u^4 + 6u^5`` of a human
    reaching move; ``p < q`` peaks early, ``p > q`` late."""
    from scipy.special import betainc

    return betainc(p, p if q is None else q, np.clip(u, 0.0, 1.0))


class _Onset(NamedTuple):
    t0: float
    se: float
    duration: float
    amplitude: float
    rms: float


def _fit_onset(t: np.ndarray, theta: np.ndarray, t_guess: float, t_peak: float,
               fps: float) -> _Onset:
    """Onset ``t0`` (s) and its standard error of the curve
    ``b + c (t - t_guess) + A S((t - t0) / T; p, q)`` (:func:`_profile`) fitted by least
    squares to ``theta`` (degrees) at frame times ``t`` (:func:`_fit_onsets` with one move)."""
    return _fit_onsets([(t, theta, t_guess, t_peak)], fps)[0]


def _fit_onsets(segments: list[tuple[np.ndarray, np.ndarray, float, float]],
                fps: float) -> list[_Onset]:
    """Onsets of one or more moves of the same shape, fitted together.

    Segment ``k`` is ``(t (n_k,), theta (n_k,), t_guess, t_peak)``: frame times (s), the
    joint's angle (degrees) from the held pose along the move, the hold's end and the move's
    peak. Each is modelled as ``b_k + c_k (t - t_guess_k) + A_k S((t - t0_k) / T; p, q)``
    (:func:`_profile`) with the shape ``(T, p, q)`` shared: the same move made twice has one
    shape, so the onsets' difference is timed by where the moves are, not by how a free shape
    trades off against the onset. (Measured on simulated sessions, fitting the two sync moves
    together was no more accurate than fitting each alone, which is what the detector does.)

    Variable projection: ``b_k``, ``c_k`` and ``A_k`` are solved linearly for every
    ``(t0_1..t0_K, T, p, q)``; the trend ``c_k`` takes up the hold's slow sway; the shape
    ``p, q`` is free (1.2 to 6 each), so a smoothstep, a minimum-jerk move and moves whose
    speed peaks early or late are all timed without bias. The samples are the poses themselves
    (no differentiation), so the onsets come out between frames. Standard errors come from
    the Jacobian with the residual variance, inflated for residuals that run smooth (sway,
    idle motion resuming under the move: fewer independent samples than frames) by the
    lag-1 autocorrelation's factor ``sqrt((1 + rho) / (1 - rho))``.
    """
    from scipy.optimize import least_squares

    K = len(segments)

    def designs(q: np.ndarray) -> list[np.ndarray]:
        return [np.stack([np.ones_like(t), t - tg, _profile((t - q[k]) / q[K], q[K + 1],
                                                             q[K + 2])], axis=1)
                for k, (t, _, tg, _) in enumerate(segments)]

    # the baseline and trend columns do not depend on q: project them out once, so that each
    # residual evaluation solves for the profile's amplitude alone (the same least squares)
    bases = [np.linalg.qr(np.stack([np.ones_like(t), t - tg], axis=1))[0]
             for t, _, tg, _ in segments]
    th_perp = [th - Q @ (Q.T @ th) for Q, (_, th, _, _) in zip(bases, segments, strict=True)]

    def residual(q: np.ndarray) -> np.ndarray:
        out = []
        for k, (t, _, _, _) in enumerate(segments):
            Q, y = bases[k], th_perp[k]
            s = _profile((t - q[k]) / q[K], q[K + 1], q[K + 2])
            s = s - Q @ (Q.T @ s)
            ss = float(s @ s)
            out.append((float(s @ y) / ss) * s - y if ss > 1e-24 else -y)
        return np.concatenate(out)

    T0 = max(2.0 / fps, float(np.mean([tp - tg for _, _, tg, tp in segments])))
    lo = np.array([tg - 0.5 for _, _, tg, _ in segments] + [1.0 / fps, 1.2, 1.2])
    hi = np.array([tp for _, _, _, tp in segments] + [3.0, 6.0, 6.0])
    best = None
    for p0 in (2.0, 3.0):  # two starts: the shape's likelihood surface can have two valleys
        q0 = np.clip([tg for _, _, tg, _ in segments] + [T0, p0, p0], lo + 1e-9, hi - 1e-9)
        res = least_squares(residual, q0, bounds=(lo, hi),
                            x_scale=[1.0 / fps] * K + [T0, 1.0, 1.0])
        if best is None or res.cost < best.cost:
            best = res
    n = sum(t.size for t, _, _, _ in segments)
    sigma2 = 2.0 * float(best.cost) / max(1, n - 4 * K - 3)
    try:
        cov = np.linalg.pinv(best.jac.T @ best.jac) * sigma2
        se = np.sqrt(np.maximum(np.diag(cov)[:K], 0.0))
    except np.linalg.LinAlgError:  # pragma: no cover - degenerate fit
        se = np.full(K, 1.0 / fps)
    out, i0 = [], 0
    for k, (X, (t, th, _, _)) in enumerate(zip(designs(best.x), segments, strict=True)):
        e = best.fun[i0:i0 + t.size]
        i0 += t.size
        rho = float(np.clip(np.sum(e[1:] * e[:-1]) / max(float(np.sum(e * e)), 1e-30),
                            0.0, 0.95))
        coef, *_ = np.linalg.lstsq(X, th, rcond=None)
        out.append(_Onset(float(best.x[k]), float(se[k] * np.sqrt((1 + rho) / (1 - rho))),
                          float(best.x[K]), float(coef[2]), float(np.sqrt(np.mean(e * e)))))
    return out


def _detrended_rms(y: np.ndarray) -> float:
    """RMS of ``y (n,)`` about its least-squares straight line (0 for n < 3)."""
    if y.size < 3:
        return 0.0
    x = np.arange(y.size, dtype=float)
    A = np.stack([np.ones_like(x), x], axis=1)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    return float(np.sqrt(np.mean((y - A @ coef) ** 2)))


def _joint_event(r: np.ndarray, theta: np.ndarray, frame_t: np.ndarray, t: np.ndarray, a: int,
                 o: int, b: int, main: int, n_pre: int, fps: float, cfg: MotionEventConfig
                 ) -> tuple[float, float, float, np.ndarray, float, float] | None:
    """Onset of joint ``main``'s move after the hold ending at speed sample ``o``: ``(t0,
    sigma, duration, direction, noise_deg, amplitude_deg)``, or None when there is too little
    to fit."""
    # the fit covers the joint's first pulse of motion: from the hold to where its per-frame
    # step falls below 30 % of its largest (idle motion that follows the sync move is left out)
    th = theta[:, main]
    k0 = o + 1 - a  # first frame after the hold, in theta's rows
    step = np.diff(th[k0:])
    if step.size < 2:
        return None
    top = int(np.argmax(step))
    low = np.flatnonzero(step[top:] < 0.3 * step[top])
    k_end = k0 + top + (int(low[0]) if low.size else step.size - top)
    # the joint's rotation from the held pose, signed along the move's direction: sway
    # across the move drops out, sway along it stays zero-mean (not rectified)
    held = r[a:o + 1, main]
    held = np.where((np.sum(held * held[-1], axis=-1) < 0)[..., None], -held, held)
    q_hold = quat.normalize(held.mean(axis=0))
    a_fit = max(0, o + 1 - n_pre)
    rv = quat.to_rotvec(quat.mul(quat.conj(q_hold)[None], r[a_fit:b, main]))
    u = rv[k_end + a - a_fit]
    un = float(np.linalg.norm(u))
    if un <= 0:
        return None
    u = u / un
    proj = np.degrees(rv @ u)
    t_sel = frame_t[a_fit:a + k_end + 1]
    th_sel = proj[:t_sel.size]
    if t_sel.size < 6:
        return None
    seg = (t_sel, th_sel, float(t[o]), float(frame_t[a + k_end]))
    fit = _fit_onsets([seg], fps)[0]
    rv_hold = quat.to_rotvec(quat.mul(quat.conj(q_hold)[None], r[a:o + 1, main]))
    hold_noise = _detrended_rms(np.degrees(rv_hold @ u))
    return (fit.t0, _onset_sigma(fit, hold_noise, fps, cfg), fit.duration, u,
            max(hold_noise, fit.rms), abs(fit.amplitude))


def _onset_sigma(fit: _Onset, hold_noise_deg: float, fps: float,
                 cfg: MotionEventConfig) -> float:
    """An onset's uncertainty (s): the fit's standard error and the noise share
    ``noise_factor * noise / A * T`` in quadrature (noise: the hold's or the fit's residual,
    whichever is larger); at most the move's duration (an onset the fit cannot place is still
    within the move), at least the floors."""
    noise = max(hold_noise_deg, fit.rms)
    amp = max(abs(fit.amplitude), 1e-6)
    sigma = min(float(np.hypot(fit.se, cfg.noise_factor * noise / amp * fit.duration)),
                max(fit.duration, 1.0 / fps))
    return max(sigma, cfg.timing_floor_frames / fps, cfg.timing_floor_s)


def motion_event_candidates(motion: Motion, config: MotionEventConfig | None = None
                            ) -> list[MotionEvent]:
    """Every hold-then-sharp-move event of a take (after a hold of at least ``min_hold_s``).

    Returns
    -------
    list of MotionEvent
        Ascending in time. A move that takes a joint back from its move just before (a nod's
        return) is marked ``is_return``.
    """
    cfg = config or MotionEventConfig()
    fps = motion.fps
    t, s = joint_speed(motion, cfg.smooth_s)
    if s.size < 3:
        return []
    # two scales of the take's own speed: its median (idle motion) and twice the median of its
    # stillest second (a hold's sensor noise, which at a high frame rate can be as fast as the
    # median of smooth idle motion; a take made to the protocol holds still for seconds)
    scale = float(np.median(s))
    if scale <= 0:
        scale = float(np.mean(s))
    n_sec = max(1, int(round(fps)))
    quiet = 2.0 * float(ndimage.median_filter(s, n_sec, mode="nearest").min())
    move_level = max(cfg.move_factor * min(scale, quiet) if quiet > 0 else
                     cfg.move_factor * scale, cfg.move_min_deg_s)
    high = s >= move_level
    n_rise = max(1, int(round(cfg.rise_s * fps)))
    n_min_hold = max(1, int(round(cfg.min_hold_s * fps)))
    n_window = max(2, int(round(cfg.move_window_s * fps)))
    n_max_hold = int(round(30.0 * fps))
    n_pre = max(3, int(round(cfg.pre_s * fps)))
    ups = np.flatnonzero(high[1:] & ~high[:-1]) + 1
    r = motion.rotations
    F = motion.n_frames
    frame_t = np.arange(F) / fps
    names = motion.skeleton.names
    events: list[MotionEvent] = []
    for h in ups:
        peak = float(s[h:h + n_rise + 1].max())
        still_level = max(cfg.still_factor * max(scale, quiet), cfg.still_fraction * peak)
        before = np.flatnonzero(s[max(0, h - n_rise - 1):h] <= still_level)
        if before.size == 0:
            continue  # no still moment just before the rise: not sharp out of a hold
        o = max(0, h - n_rise - 1) + int(before[-1])  # last still speed sample before the rise
        # the longest window ending at o that is still for at least hold_share of it (blips
        # above the still level allowed) and holds no move (nothing at the move level)
        back = s[max(0, o + 1 - n_max_hold):o + 1][::-1]
        moved = np.flatnonzero(back >= move_level)
        if moved.size:
            back = back[:moved[0]]
        share = np.cumsum(back <= still_level) / np.arange(1, back.size + 1)
        ok = np.flatnonzero(share >= cfg.hold_share)
        n_hold = int(ok[-1]) + 1 if ok.size else 0
        if n_hold < n_min_hold:
            continue
        # the held pose: mean rotation of each joint over the hold's last second (frames
        # o - n + 1 .. o: speed sample k lies between frames k and k + 1)
        a = max(0, o + 1 - min(n_hold, int(round(fps))))
        held = r[a:o + 1]
        ref = held[-1]
        held = np.where((np.sum(held * ref, axis=-1) < 0)[..., None], -held, held)
        q_hold = quat.normalize(held.mean(axis=0))
        b = min(F, o + 1 + n_window)
        theta = np.degrees(quat.angle_between(r[a:b], q_hold[None]))  # (n, J)
        after = theta[o + 1 - a:]
        if after.size == 0:
            continue
        peak_j = after.max(axis=0)
        # every joint that made a move of the protocol's size is a candidate of its own (idle
        # motion resuming after the hold can move an arm more than the sync nod moves the neck)
        movers = [int(j) for j in np.argsort(-peak_j) if peak_j[j] >= cfg.min_angle_deg]
        for rank, main in enumerate(movers):
            ev = _joint_event(r, theta, frame_t, t, a, o, b, main, n_pre, fps, cfg)
            if ev is None:
                continue
            t0, sigma, dur, u, noise, amp = ev
            name = names[main]
            if any(e.joint == name and abs(e.time_s - t0) < 0.5 * cfg.min_hold_s
                   for e in events[-8:]):
                continue  # the same move seen twice
            # a return: the same joint back the other way, after a dwell shorter than the
            # protocol's hold that began with the move before it (its hold is that move's end)
            t_hold = t0 - n_hold / fps
            is_return = n_hold / fps < cfg.hold_s and any(
                p.joint == name and 0 < t0 - p.time_s < cfg.return_s
                            and t_hold - p.time_s < p.duration_s + 0.5
                            and float(np.dot(p.direction, u)) < -0.5 for p in events)
            events.append(MotionEvent(t0, sigma, n_hold / fps, float(peak_j[main]), name,
                                      peak, dur, tuple(float(x) for x in u), noise,
                                      bool(is_return), rank, amp))
    events.sort(key=lambda e: e.time_s)
    return events


def find_motion_events(motion: Motion, config: MotionEventConfig | None = None) -> np.ndarray:
    """Onset times ``(K,)`` (s, ascending) of the hold-then-sharp-move events of a take whose
    hold lasts at least ``hold_s``."""
    cfg = config or MotionEventConfig()
    return np.array([e.time_s for e in motion_event_candidates(motion, cfg)
                     if e.hold_s >= cfg.hold_s and e.rank == 0])


def _protocol(cfg: MotionEventConfig) -> str:
    return (f"the actor holds still for >= {cfg.hold_s:g} s through the countdown and at the "
            f"cue turns one joint sharply by about 20 degrees (a head nod or turn, an arm "
            f"raise; at least {cfg.min_angle_deg:g} degrees within {cfg.move_window_s:g} s)")


def detect_motion_events(motion: Motion,
                         config: MotionEventConfig | None = None) -> tuple[float, float]:
    """Start and end sync events of a take's motion alone (no audio to pair them with): the
    first protocol event in the first half of the take and the last one in the second half
    (among those at least ``strength_fraction`` as large as the largest of that half).

    :func:`align_take` does better: it pairs the motion's events with the audio cues by their
    separation (:func:`pair_events`).

    Returns
    -------
    start_s, end_s : float
        Onset of the move, seconds from motion frame 0.

    Raises
    ------
    CaptureError
        None found at the start or at the end; the message names the end and the stream and
        lists what was found.
    """
    cfg = config or MotionEventConfig()
    cands = [e for e in motion_event_candidates(motion, cfg) if e.rank == 0]
    ev = [e for e in cands if e.hold_s >= cfg.hold_s]
    half = motion.duration_s / 2
    out = []
    for end in ("start", "end"):
        sel = [e for e in ev if (e.time_s < half) == (end == "start")]
        if not sel:
            raise CaptureError(
                f"no sync event found in the motion at the {end} of the take "
                f"({'first' if end == 'start' else 'second'} half of {motion.duration_s:.2f} s; "
                f"moves after a hold found at: {_list(cands)}). Expected: {_protocol(cfg)}.")
        big = max(e.angle_deg for e in sel)
        sel = [e for e in sel if e.angle_deg >= cfg.strength_fraction * big]
        out.append(sel[0].time_s if end == "start" else sel[-1].time_s)
    return out[0], out[1]


def _list(events: list[MotionEvent], limit: int = 8) -> str:
    if not events:
        return "none"
    more = f" and {len(events) - limit} more" if len(events) > limit else ""
    return ", ".join(e.describe() for e in events[:limit]) + more


# ---------------------------------------------------------------------------- fit and align


class SyncFit(NamedTuple):
    """Least-squares clock fit ``audio_time = offset_s + (1 + drift_ppm 1e-6) * motion_time``.

    ``residual_s`` is the RMS residual (s); exactly 0 with two events (two points fix a line).
    """

    offset_s: float
    drift_ppm: float
    residual_s: float


def fit_sync(audio_events: Any, motion_events: Any, *, max_drift: float = 0.01) -> SyncFit:
    """Offset and clock ratio from paired events by least squares (no identifiability check:
    :func:`fit_clock` decides whether drift can be fitted at all).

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


#: Timing uncertainty of an audio cue's onset (s): the matched filter's peak, interpolated
#: between samples, moves by well under this in noise down to 0 dB.
AUDIO_SIGMA_S = 0.0005
#: Clock drift the fit accepts at most (ppm): beyond it the two events disagree, which is a
#: different reaction at the two cues or a wrong event, not drift. Two devices' crystals differ
#: by well under 100 ppm; a larger allowance lets a reaction that differs by tens of
#: milliseconds pass as drift (66 ms over a 66 s take at 1000 ppm).
MAX_DRIFT_PPM = 300.0
#: Clock drift that is ordinary between two devices (ppm); a fitted drift beyond it is kept
#: but warned about.
USUAL_DRIFT_PPM = 200.0
#: ``drift="auto"`` fits the drift when its two-event estimate lies beyond this many of its
#: standard deviations from 0.
DRIFT_Z = 2.0


@dataclass(frozen=True)
class ClockFit:
    """The clock relation from two or more paired events, with its uncertainty.

    Attributes
    ----------
    offset_s, drift_ppm : float
        ``audio_time = offset_s + (1 + drift_ppm 1e-6) * motion_time``.
    offset_sigma_s, drift_sigma_ppm : float
        One standard deviation of each, from the events' timing uncertainties.
    drift_fitted : bool
        False when the drift was not identifiable (its estimate within two standard
        deviations of 0), with ``drift="auto"`` beyond ``max_drift_ppm`` (timing error, not
        drift), or ``drift="none"``: then ``drift_ppm`` is 0 and the offset is the weighted
        mean of the events' offsets.
    drift_estimate_ppm : float
        The two-point (least-squares) drift, fitted or not.
    disagreement_s : float
        Last event's offset minus the first one's (what a drift would have to explain).
    residuals_s : tuple of float
        Per event, audio time minus the fitted clock (the alignment error there).
    warnings : tuple of str
        What to check (a large drift, events that disagree with ``drift="none"``).
    notes : tuple of str
        What was decided and why (drift not identifiable).
    alignment_sigma_s : tuple of float
        Per event, one standard deviation of the alignment there (s).
    """

    offset_s: float
    drift_ppm: float
    offset_sigma_s: float
    drift_sigma_ppm: float
    drift_fitted: bool
    drift_estimate_ppm: float
    disagreement_s: float
    residuals_s: tuple[float, ...]
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    alignment_sigma_s: tuple[float, ...] = ()


def fit_clock(audio_events: Any, motion_events: Any, sigmas_s: Any, *, drift: str = "auto",
              max_drift_ppm: float = MAX_DRIFT_PPM, usual_drift_ppm: float = USUAL_DRIFT_PPM,
              names: tuple[str, str] = ("the start move", "the end move")) -> ClockFit:
    """Offset, and drift where the events can tell it, with uncertainties.

    Parameters
    ----------
    audio_events, motion_events : array-like, shape (K,)
        Paired event times (s), K >= 2, each in its stream's clock.
    sigmas_s : array-like, shape (K,)
        Timing uncertainty of each pair (audio and motion together, s).
    drift : {"auto", "fit", "none"}
        ``"auto"``: fit drift when it is identifiable (estimate beyond ``DRIFT_Z`` standard
        deviations) and plausible (within ``max_drift_ppm``); ``"fit"``: always (held at
        ``max_drift_ppm`` at most); ``"none"``: never (offset only).
    max_drift_ppm : float
        With ``"auto"`` and ``"fit"``, events whose disagreement needs a larger drift (beyond
        three standard deviations) are refused.
    usual_drift_ppm : float
        A fitted drift beyond this is kept with a warning.
    names : tuple of str
        How the first and the last event are named in messages.

    Uncertainty: with drift fitted, from the events' timing; without, the offset's sigma also
    holds the unfitted drift's share, ``sqrt(d_hat^2 + d_sigma^2)`` times the distance from
    the events' centroid, and ``drift_sigma_ppm`` is that root sum. ``alignment_sigma_s``
    gives the resulting uncertainty of the alignment at each event.

    Raises
    ------
    CaptureError
        The events disagree by more than ``max_drift_ppm`` and their precision explain; the
        message says by how much and what to do.
    """
    if drift not in ("auto", "fit", "none"):
        raise CaptureError(f"drift must be 'auto', 'fit' or 'none', got {drift!r}")
    a = np.asarray(audio_events, dtype=float).reshape(-1)
    m = np.asarray(motion_events, dtype=float).reshape(-1)
    sig = np.broadcast_to(np.asarray(sigmas_s, dtype=float), a.shape).copy()
    fit_sync(a, m, max_drift=1.0)  # validates the events; the ratio is judged below
    sig = np.maximum(sig, 1e-6)
    w = 1.0 / sig ** 2
    # weighted least squares of a = o + (1 + d) m
    A = np.stack([np.ones_like(m), m], axis=1)
    cov = np.linalg.inv(A.T @ (A * w[:, None]))
    coef = cov @ (A.T @ (w * a))
    d_hat = (coef[1] - 1.0) * 1e6
    d_sig = float(np.sqrt(cov[1, 1])) * 1e6
    span = float(m[-1] - m[0])
    offs = a - m
    disagreement = float(offs[-1] - offs[0])
    pair_sigma = float(np.sqrt(sig[0] ** 2 + sig[-1] ** 2))
    warnings: list[str] = []
    notes: list[str] = []
    explainable = max_drift_ppm * 1e-6 * abs(span) + 3.0 * pair_sigma
    if drift != "none" and abs(disagreement) > explainable:
        raise CaptureError(
            f"the sync events disagree: {names[1]} comes {-1000 * disagreement:+.0f} ms later "
            f"after its cue than {names[0]} after its cue ({span:.1f} s apart), which "
            f"would need a clock drift of {d_hat:+.0f} ppm; clocks drift at most "
            f"{max_drift_ppm:g} ppm "
            f"({1000 * max_drift_ppm * 1e-6 * abs(span):.0f} ms here) and the events are "
            f"timed to +-{1000 * pair_sigma:.0f} ms. Most likely the actor reacted later at "
            f"one cue than at the other (or a wrong move was taken). Record the take again; "
            f"align by the offset alone with '--drift none' (then the ends are off by up to "
            f"{500 * abs(disagreement):.0f} ms); or mark the right moves by hand with "
            f"'--start-move S --end-move S'")
    identifiable = bool(abs(d_hat) > DRIFT_Z * d_sig)
    # auto: an estimate beyond the largest drift a clock has is no measurement of the drift
    # (the events' timing errors made the excess, and most likely more): left unfitted, its
    # share goes into the uncertainty, rather than held at the limit
    plausible = bool(abs(d_hat) <= max_drift_ppm)
    fitted = bool(drift == "fit" or (drift == "auto" and identifiable and plausible))
    if fitted and abs(d_hat) <= max_drift_ppm:
        offset, d, o_sig = float(coef[0]), float(d_hat), float(np.sqrt(cov[0, 0]))
        align_var = cov[0, 0] + 2 * cov[0, 1] * m + cov[1, 1] * m * m
        if abs(d) > usual_drift_ppm:
            warnings.append(
                f"fitted clock drift {d:+.0f} +- {d_sig:.0f} ppm is larger than usual between "
                f"two devices (<= {usual_drift_ppm:g} ppm): if the clocks are good, the actor "
                f"reacted {1000 * abs(disagreement):.0f} ms "
                f"{'later' if disagreement < 0 else 'earlier'} at the end cue than at the "
                "start cue; check with '--drift none'")
    else:
        # drift held at 0 (not fitted) or at the largest accepted (the events ask for more
        # than any clock drifts: the rest is timing noise or a different reaction)
        d = float(np.clip(d_hat, -max_drift_ppm, max_drift_ppm)) if fitted else 0.0
        ratio = 1.0 + d * 1e-6
        offset = float(np.sum(w * (a - ratio * m)) / np.sum(w))
        # the unfitted drift's share: the offset refers to motion time 0, the events' mean
        # offset to their centroid; a drift left out moves the alignment by d * (t - centroid)
        m_bar = float(np.sum(w * m) / np.sum(w))
        d_share = float(np.hypot(d_hat - d, d_sig)) * 1e-6
        o_sig_c = float(1.0 / np.sqrt(np.sum(w)))
        o_sig = float(np.hypot(o_sig_c, d_share * m_bar))
        align_var = o_sig_c ** 2 + (d_share * (m - m_bar)) ** 2
        offs_d = a - ratio * m
        if fitted:
            warnings.append(
                f"the events give a clock drift of {d_hat:+.0f} +- {d_sig:.0f} ppm, beyond the "
                f"largest accepted ({max_drift_ppm:g} ppm): drift held at {d:+.0f} ppm, and the "
                f"alignment is off by "
                f"{', '.join(f'{1000 * x:+.1f}' for x in offs_d - offset)} ms at the events; "
                "check with '--drift none'")
        elif drift == "auto":
            why = ("not distinguishable from 0" if not identifiable else
                   f"more than any clock drifts ({max_drift_ppm:g} ppm), so the events' timing "
                   "errors made it")
            notes.append(
                f"clock drift not fitted: the two events give {d_hat:+.0f} +- {d_sig:.0f} ppm, "
                f"{why} (the offset is their weighted mean; at the events "
                f"the alignment is off by {', '.join(f'{1000 * x:+.1f}' for x in offs - offset)}"
                " ms)")
        elif abs(disagreement) > 3.0 * pair_sigma:
            warnings.append(
                f"drift not fitted (--drift none): the events disagree by "
                f"{1000 * disagreement:+.0f} ms, so the alignment is off by up to "
                f"{1000 * np.max(np.abs(offs - offset)):.0f} ms at the ends")
        fitted = fitted and d != 0.0
    res = a - (offset + (1 + d * 1e-6) * m)
    return ClockFit(offset, d, o_sig, d_sig, fitted, float(d_hat), disagreement,
                    tuple(float(x) for x in res), tuple(warnings), tuple(notes),
                    tuple(float(np.sqrt(v)) for v in align_var))


def _mismatch(e0: MotionEvent, e1: MotionEvent, cfg: MotionEventConfig,
              ref: str = "start") -> str | None:
    """Why ``e1`` is not the same move as ``e0`` (joint, size, direction, duration), or None;
    ``ref`` names ``e0`` in the message."""
    if e1.joint != e0.joint:
        return f"it moved {e1.joint}, the {ref} move {e0.joint}"
    s0, s1 = ((e0.amplitude_deg, e1.amplitude_deg) if e0.amplitude_deg > 0
              and e1.amplitude_deg > 0 else (e0.angle_deg, e1.angle_deg))
    r = s1 / max(s0, 1e-9)
    if not 1.0 / cfg.same_angle_ratio <= r <= cfg.same_angle_ratio:
        return f"a move of {s1:.0f} deg against {s0:.0f} deg"
    d0, d1 = np.asarray(e0.direction), np.asarray(e1.direction)
    if np.any(d0) and np.any(d1):
        ang = float(np.degrees(np.arccos(np.clip(np.dot(d0, d1), -1.0, 1.0))))
        if ang > cfg.same_direction_deg:
            return f"in another direction ({ang:.0f} deg from the {ref} move's)"
    if e0.duration_s > 0 and e1.duration_s > 0:
        r = e1.duration_s / e0.duration_s
        if not 1.0 / cfg.same_duration_ratio <= r <= cfg.same_duration_ratio:
            return f"in {e1.duration_s:.2f} s against {e0.duration_s:.2f} s"
    return None


#: What to do when no pair of sync moves is consistent (one sentence, for refusals).
REMEDY = ("Record the take again; or, if the actor did make both moves, mark them by hand with "
          "'--start-move S --end-move S' (motion seconds of each move's onset); a reaction "
          "that differs between the cues can be aligned by the offset alone with '--drift none'")


def pair_events(audio_cues_s: tuple[float, float], events: list[MotionEvent],
                config: MotionEventConfig | None = None, *,
                max_drift_ppm: float = MAX_DRIFT_PPM, tolerance_s: float = 2.0,
                motion_duration_s: float | None = None
                ) -> tuple[MotionEvent, MotionEvent, list[str]]:
    """The motion events that answer the start and the end cue.

    A pair is the same move twice (same joint, similar size, direction and duration:
    :func:`_mismatch`), neither of them the return of a move just before it (the end of a
    nod), both after a hold of at least ``pair_hold_s`` and timed to ``max_onset_sigma_s``,
    separated like the cues within ``tolerance_s``. Among those, the closest separation wins
    (then protocol holds, then the larger moves). Whether the separation is consistent with a
    clock drift is judged by :func:`fit_clock`, which refuses it otherwise, naming the pair.
    The tolerance also lets a late move be named with its real lateness. So a natural move
    elsewhere, a nod's return or another joint's move is never taken for a sync move.

    Returns
    -------
    start, end : MotionEvent
    warnings : list of str
        A hold shorter than the protocol's ``hold_s``.

    Raises
    ------
    CaptureError
        No pair fits; the message names the move that has no partner, where its partner
        should be, what was found there and why it does not match, and what to do.
    """
    cfg = config or MotionEventConfig()
    a0, a1 = audio_cues_s
    gap = a1 - a0
    drift_allow = max_drift_ppm * 1e-6 * abs(gap)
    good = [e for e in events if not e.is_return and e.hold_s >= cfg.pair_hold_s
            and e.sigma_s <= cfg.max_onset_sigma_s]
    best, key = None, None
    for i, e0 in enumerate(good):
        for e1 in good[i + 1:]:
            miss = (e1.time_s - e0.time_s) - gap
            if abs(miss) > tolerance_s or _mismatch(e0, e1, cfg) is not None:
                continue
            k = (int(max(0.0, abs(miss) - drift_allow) / 0.01),
                 -(e0.hold_s >= cfg.hold_s) - (e1.hold_s >= cfg.hold_s),
                 -min(e0.angle_deg, e1.angle_deg))
            if key is None or k < key:
                best, key = (e0, e1), k
    if best is None:
        raise CaptureError(_no_pair_message((a0, a1), events, good, cfg, tolerance_s,
                                            motion_duration_s))
    warnings = []
    for which, e in zip(("start", "end"), best, strict=True):
        if e.hold_s < cfg.hold_s:
            warnings.append(f"the {which} sync move at {e.time_s:.3f} s follows a hold of only "
                            f"{e.hold_s:.1f} s (the protocol asks for {cfg.hold_s:g} s)")
    return best[0], best[1], warnings


def _no_pair_message(cues: tuple[float, float], events: list[MotionEvent],
                     good: list[MotionEvent], cfg: MotionEventConfig, tolerance_s: float,
                     duration_s: float | None) -> str:
    a0, a1 = cues
    gap = a1 - a0
    head = (f"no pair of sync moves in the motion matches the cues: the audio cues are "
            f"{gap:.3f} s apart (at {a0:.3f} s and {a1:.3f} s)")
    # the move that has no partner: a protocol move whose partner would lie inside the take
    dur = duration_s if duration_s is not None else float("inf")
    anchors = []
    for e in good:
        for which, t in (("start", e.time_s + gap), ("end", e.time_s - gap)):
            if 0.0 <= t <= dur:
                # the start role first (the flaws of a take are mostly at its end), then the
                # best-timed move (a sync move is sharp; idle motion resuming with it is not)
                anchors.append((e.hold_s >= cfg.hold_s, which == "start", -e.sigma_s, which, e,
                                t))
    if not anchors:
        return (f"{head}, and no move after a hold of >= {cfg.pair_hold_s:g} s has room for a "
                f"partner {gap:.2f} s away. Moves after a hold found: {_list(events)}. "
                f"Expected: {_protocol(cfg)}. {REMEDY}.")
    _, _, _, which, e, t = max(anchors, key=lambda x: x[:3])
    other = "end" if which == "start" else "start"
    near = [x for x in events if x is not e and abs(x.time_s - t) <= tolerance_s]
    why = []
    for x in near:
        if x.is_return:
            r = "the return of the move before it"
        elif x.sigma_s > cfg.max_onset_sigma_s:
            r = (f"its onset cannot be timed to better than +-{1000 * x.sigma_s:.0f} ms "
                 f"(at most {1000 * cfg.max_onset_sigma_s:.0f})")
        elif x.hold_s < cfg.pair_hold_s:
            r = (f"its hold lasts only {x.hold_s:.1f} s (at least {cfg.pair_hold_s:g} s, "
                 f"the protocol {cfg.hold_s:g} s)")
        else:
            r = _mismatch(e, x, cfg, which) or ""
            r = r or "it is not the same move"
        why.append(f"{x.describe()}: {r}")
    found = ("; found there: " + "; ".join(why)) if why else "; no move after a hold there"
    return (f"{head}. The {which} move {e.describe()} has no matching {other} move: it would be "
            f"at {t:.2f} +- {tolerance_s:g} s in the motion{found}. The {other} move is missing, "
            f"more than {tolerance_s:g} s off, too short a hold, or not the same move "
            f"(same joint, size and direction). Expected: {_protocol(cfg)}. {REMEDY}.")


def marked_event(motion: Motion, time_s: float, events: list[MotionEvent],
                 window_s: float = 0.5) -> MotionEvent:
    """The event at a hand-marked motion time: the detected move whose onset is nearest
    ``time_s`` within ``window_s`` (its fitted onset and uncertainty), else the mark itself
    with an uncertainty of one frame."""
    near = [e for e in events if abs(e.time_s - time_s) <= window_s]
    if near:
        return min(near, key=lambda e: abs(e.time_s - time_s))
    if not 0.0 <= time_s <= motion.duration_s:
        raise CaptureError(f"the marked move at {time_s:.3f} s lies outside the motion "
                           f"(0-{motion.duration_s:.3f} s)")
    return MotionEvent(float(time_s), 1.0 / motion.fps, 0.0, 0.0, "marked", 0.0)


@dataclass(frozen=True)
class SyncReport:
    """What :func:`align_take` found and did.

    Times: ``*_events_s`` in each stream's own clock; ``start_frame``/``end_frame`` the kept
    motion frames ``[start_frame, end_frame)`` of the input (end exclusive); ``audio_start_s``
    the input audio time of output sample 0. ``event_sigma_s`` is each event pair's timing
    uncertainty (audio and motion), ``offset_sigma_s``/``drift_sigma_ppm`` the fit's,
    ``drift_fitted`` whether drift was fitted (:func:`fit_clock`), ``disagreement_s`` the end
    event's offset minus the start event's, ``residuals_s`` the alignment error at each event,
    ``moves`` what the actor moved (joint, degrees, hold seconds), ``warnings`` what to check,
    ``notes`` what was decided and why, ``alignment_sigma_s`` one standard deviation of the
    alignment at each event.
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
    event_sigma_s: tuple[float, ...] = ()
    offset_sigma_s: float = 0.0
    drift_sigma_ppm: float = 0.0
    drift_fitted: bool = True
    disagreement_s: float = 0.0
    residuals_s: tuple[float, ...] = ()
    moves: tuple[dict, ...] = ()
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    alignment_sigma_s: tuple[float, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict."""
        from kinesics.fileio import clean_json

        return clean_json(asdict(self))


def align_take(motion: Motion, audio: Any, sample_rate: float | None = None, *,
               trim_start_s: float = 0.0, trim_end_s: float = 0.0, reaction_s: float = 0.0,
               cue_threshold: float = 0.5, motion_config: MotionEventConfig | None = None,
               drift: str = "auto", max_drift_ppm: float = MAX_DRIFT_PPM,
               start_move_s: float | None = None, end_move_s: float | None = None
               ) -> tuple[Motion, np.ndarray, SyncReport]:
    """Find the sync events in both streams, fit the clocks, and cut one aligned take.

    The audio cues are found first (:func:`detect_audio_cues`); the motion's moves after a
    hold (:func:`motion_event_candidates`, timed between frames) are then paired with them by
    their separation (:func:`pair_events`), and the clocks fitted with uncertainties
    (:func:`fit_clock`: drift only where identifiable, refused where the events disagree).

    The aligned take keeps what lies between the two cues: motion frames from the one holding
    the start cue (frame ``k`` holds the times ``[k / fps, (k + 1) / fps)``; the cue time is
    moved later by ``trim_start_s``) to the one holding the end cue (moved earlier by
    ``trim_end_s``), both included. So the start cue's onset is inside the aligned audio's first
    frame. The kept span therefore still holds the actor's sync move after the start cue and
    the closing countdown's hold; trim them with ``trim_start_s``/``trim_end_s``: with the
    stimulus of :func:`~kinesics.capture.countdown.make_stimulus` at its defaults the speech
    starts ``settle_s`` = 2 s after the start cue and ends ``gap_s + count * interval_s`` = 4 s
    before the end cue, so ``trim_start_s=2, trim_end_s=4`` keeps exactly the speech.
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
    drift : {"auto", "fit", "none"}
        See :func:`fit_clock`.
    max_drift_ppm : float
        See :func:`fit_clock`.
    start_move_s, end_move_s : float, optional
        Hand-marked onsets of the two sync moves (motion seconds), both or neither: for takes
        where the actor did something unexpected. Each is the detected move nearest the mark
        (within 0.5 s), else the mark itself (one frame's uncertainty); the moves are not
        matched by shape, but the clock fit still refuses events that disagree.

    Returns
    -------
    motion : Motion
        The kept frames.
    samples : ndarray, shape (n_samples,)
        Audio on the motion's clock, starting with the motion.
    report : SyncReport
    """
    cfg = motion_config or MotionEventConfig()
    x, sr = samples_of(audio, sample_rate)
    a0, a1 = detect_audio_cues(audio, sample_rate, threshold=cue_threshold)
    cands = motion_event_candidates(motion, cfg)
    if (start_move_s is None) != (end_move_s is None):
        raise CaptureError("mark both sync moves by hand (start_move_s and end_move_s) or "
                           "neither")
    if start_move_s is not None:
        if not end_move_s > start_move_s:
            raise CaptureError(f"the marked end move ({end_move_s} s) must come after the "
                               f"marked start move ({start_move_s} s)")
        e0 = marked_event(motion, float(start_move_s), cands)
        e1 = marked_event(motion, float(end_move_s), cands)
        warn = [f"sync moves marked by hand: {e0.describe()} and {e1.describe()}"]
    else:
        e0, e1, warn = pair_events((a0, a1), cands, cfg, max_drift_ppm=max_drift_ppm,
                                   motion_duration_s=motion.duration_s)
    m0, m1 = e0.time_s, e1.time_s
    mev = np.array([m0, m1]) - reaction_s
    sig = np.sqrt(np.array([e0.sigma_s, e1.sigma_s]) ** 2 + AUDIO_SIGMA_S ** 2)
    clock = fit_clock([a0, a1], mev, sig, drift=drift, max_drift_ppm=max_drift_ppm,
                      names=(f"the start move {e0.describe()}", f"the end move {e1.describe()}"))
    # the cues on the motion clock, from the fit
    drift_ratio = clock_ratio(clock.drift_ppm)
    c0, c1 = ((np.array([a0, a1]) - clock.offset_s) / drift_ratio)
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
    y = resample_clock(x, sr, clock.offset_s, clock.drift_ppm, n_out, start_s=start_s)
    res = np.asarray(clock.residuals_s)
    report = SyncReport(
        offset_s=clock.offset_s, drift_ppm=clock.drift_ppm,
        residual_s=float(np.sqrt(np.mean(res * res))), audio_events_s=(a0, a1),
        motion_events_s=(m0, m1), reaction_s=float(reaction_s), start_frame=k0, end_frame=k1,
        n_frames=k1 - k0, fps=fps, sample_rate=sr, n_samples=n_out,
        audio_start_s=clock.offset_s + drift_ratio * start_s, duration_s=(k1 - k0) / fps,
        event_sigma_s=tuple(float(v) for v in sig), offset_sigma_s=clock.offset_sigma_s,
        drift_sigma_ppm=clock.drift_sigma_ppm, drift_fitted=clock.drift_fitted,
        disagreement_s=clock.disagreement_s, residuals_s=clock.residuals_s,
        moves=tuple({"joint": e.joint, "angle_deg": e.angle_deg, "hold_s": e.hold_s,
                     "peak_deg_s": e.peak_deg_s} for e in (e0, e1)),
        warnings=tuple(warn) + clock.warnings, notes=clock.notes,
        alignment_sigma_s=clock.alignment_sigma_s,
    )
    return out_motion, y, report
