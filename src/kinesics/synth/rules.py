"""Response rules: the known answer of a scripted listener, computed from the voice.

A rule turns the voice features that the listener model sees (``kinesics.audio``: the windowed
:class:`~kinesics.audio.FeatureTrack` and the raw per-frame pitch of ``prosody_frames``) into a
:class:`~kinesics.synth.figure.BehaviourSchedule`: a posture state per frame, nod onset
times, and a fidget flag per frame. Every rule is **causal** (a frame's behaviour depends only on
the voice up to that frame, minus a reaction delay) so a model fed the same features live can
learn it. Thresholds that are not given are chosen from the speech itself (quantiles over all the
takes of a capture, see :meth:`ResponseRule.resolve`); they are then fixed parameters, recorded in
the answer file.

The three rules
---------------
(a) :class:`PostureRule` -- posture follows one feature (e.g. windowed pitch variance, its
    log, or mean intensity), ignoring silent frames (``voiced_share < min_voiced_share``: the
    posture is held through pauses), optionally after a causal moving average over
    ``smooth_s``. The value is compared with two thresholds ``low < high`` with a hysteresis
    band; above ``high`` the state is ``high_state`` (e.g. +1 lean in), below ``low`` it is
    ``low_state`` (e.g. -1 slump), between them 0 (neutral). Thresholds chosen from speech lie
    in the gap between the two groups of values (two-means split) or at given quantiles. A
    state is held at least ``min_dwell_s`` and the result is delayed by ``delay_s``.
(b) :class:`NodRule` -- a nod after a pitch fall followed by a pause: a voiced stretch (short
    unvoiced gaps bridged) whose F0 falls by at least ``fall_st`` semitones over its last
    ``fall_window_s`` (least-squares line through the voiced frames there), followed by at least
    ``min_pause_s`` of unvoiced (or quiet) frames; the nod starts ``delay_s`` after the pause
    starts (``delay_s >= min_pause_s``, so the cue is complete when the nod starts); nods closer
    than ``refractory_s`` to the previous one are dropped.
(c) :class:`FidgetRule` -- fidgeting while the voice is flat: the voice is present
    (``voiced_share >= min_voiced_share``) and the feature (pitch variance) is below a threshold
    for at least ``min_flat_s``; the flag is held ``hold_s`` after the condition ends and delayed
    by ``delay_s``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from kinesics.errors import KinesicsError

__all__ = [
    "FidgetRule",
    "NodRule",
    "PostureRule",
    "ResponseRule",
    "causal_mean",
    "fidget_flags",
    "nod_onsets",
    "posture_states",
    "two_means_split",
]


def _frames(seconds: float, fps: float) -> int:
    """A duration in whole frames (rounded)."""
    return int(round(float(seconds) * float(fps)))


def _check_fps(fps: float) -> float:
    fps = float(fps)
    if not math.isfinite(fps) or fps <= 0:
        raise KinesicsError(f"fps must be a positive number, got {fps!r}")
    return fps


def _delay(x: np.ndarray, d: int, fill) -> np.ndarray:
    """``y[t] = x[t - d]`` (``fill`` for ``t < d``)."""
    if d <= 0:
        return x.copy()
    y = np.empty_like(x)
    y[:d] = fill
    y[d:] = x[: x.shape[0] - d] if d < x.shape[0] else x[:0]
    return y


def causal_mean(values: np.ndarray, n: int) -> np.ndarray:
    """Mean of the finite values among the last ``n`` frames (NaN when there are none).

    Parameters
    ----------
    values : ndarray, shape (T,)
    n : int
        Window length in frames (>= 1); frame ``t`` averages ``values[t-n+1 .. t]``.

    Returns
    -------
    ndarray, shape (T,)
    """
    x = np.asarray(values, dtype=float)
    n = max(int(n), 1)
    ok = np.isfinite(x)
    cs = np.concatenate([[0.0], np.cumsum(np.where(ok, x, 0.0))])
    cn = np.concatenate([[0], np.cumsum(ok)])
    idx = np.arange(x.shape[0]) + 1
    lo = np.maximum(idx - n, 0)
    cnt = cn[idx] - cn[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, (cs[idx] - cs[lo]) / np.maximum(cnt, 1), np.nan)


def _run_length(mask: np.ndarray) -> np.ndarray:
    """Length of the run of True ending at each frame (0 where False)."""
    m = np.asarray(mask, dtype=bool)
    idx = np.arange(m.shape[0])
    last_false = np.maximum.accumulate(np.where(~m, idx, -1))
    return np.where(m, idx - last_false, 0)


# ---------------------------------------------------------------------------------- posture
def posture_states(values: np.ndarray, fps: float, *, low: float, high: float,
                   hysteresis: float = 0.1, smooth_s: float = 0.0, delay_s: float = 0.5,
                   min_dwell_s: float = 1.0, high_state: int = 1, low_state: int = -1,
                   initial: int = 0, delay_up_s: float | None = None) -> np.ndarray:
    """Posture state per frame from one feature: the state machine of :class:`PostureRule`.

    Parameters
    ----------
    values : ndarray, shape (T,)
        The feature per frame (NaN = no information: the state is held).
    fps : float
        Frames per second.
    low, high : float
        Thresholds, ``low <= high``: below ``low`` -> ``low_state``, above ``high`` ->
        ``high_state``, between -> 0.
    hysteresis : float
        Half-width of the hysteresis band around each threshold, as a share of ``high - low``:
        a level is entered when the value passes its threshold by this much and left when it
        falls back past the threshold by this much.
    smooth_s : float
        Causal moving average applied to ``values`` first (0 = none).
    delay_s : float
        Reaction delay: the output at frame t is the state reached at frame ``t - delay``.
    min_dwell_s : float
        A state is held at least this long before it may change.
    high_state, low_state : int
        Posture codes (-1 slump, 0 neutral, +1 lean in) for the high and low levels.
    initial : int
        Posture before the first change and during the delay.
    delay_up_s : float, optional
        The reaction delay of changes towards leaning in (a higher posture code); ``delay_s``
        is then that of changes towards slumping (a listener quick one way, slow the other).
        None: ``delay_s`` both ways.

    Returns
    -------
    ndarray of int8, shape (T,)
    """
    fps = _check_fps(fps)
    if not (high >= low):
        raise KinesicsError(f"posture thresholds need low <= high, got low={low}, high={high}")
    for s in (high_state, low_state, initial):
        if s not in (-1, 0, 1):
            raise KinesicsError(f"posture states are -1, 0 or +1, got {s}")
    if high_state == low_state:
        raise KinesicsError(f"high_state and low_state must differ, both are {high_state}")
    x = np.asarray(values, dtype=float)
    if x.ndim != 1:
        raise KinesicsError(f"posture feature must have shape (T,), got {x.shape}")
    if smooth_s > 0:
        x = causal_mean(x, max(_frames(smooth_s, fps), 1))
    h = float(hysteresis) * (high - low)
    dwell = _frames(min_dwell_s, fps)
    codes = {1: high_state, -1: low_state, 0: 0}
    inv = {v: k for k, v in codes.items()}
    level = inv.get(initial, 0)
    since = dwell  # may change at once
    out = np.empty(x.shape[0], dtype=np.int8)
    up_hi, dn_hi, up_lo, dn_lo = high + h, high - h, low + h, low - h
    for t in range(x.shape[0]):  # a state machine: sequential by nature, O(T)
        v = x[t]
        new = level
        if v == v:  # not NaN
            if level == 0:
                new = 1 if v > up_hi else (-1 if v < dn_lo else 0)
            elif level == 1:
                if v < dn_hi:
                    new = -1 if v < dn_lo else 0
            elif v > up_lo:
                new = 1 if v > up_hi else 0
        if new != level and since >= dwell:
            level, since = new, 0
        since += 1
        out[t] = codes[level]
    if delay_up_s is None:
        return _delay(out, _frames(delay_s, fps), np.int8(initial))
    return _delay_per_direction(out, _frames(delay_up_s, fps), _frames(delay_s, fps),
                                np.int8(initial))


def _delay_per_direction(states: np.ndarray, up: int, down: int, initial) -> np.ndarray:
    """``states`` with each change moved later by ``up`` frames when it raises the code and by
    ``down`` when it lowers it; a change overtaken by the next one's shifted time is lost."""
    prior = np.r_[np.asarray(initial, dtype=states.dtype), states]
    ch = np.flatnonzero(np.diff(prior))  # frames of states where the code changes
    new = states[ch]
    old = prior[ch]
    at = ch + np.where(new > old, up, down)
    out = np.full(states.shape, initial, dtype=states.dtype)
    keep = np.ones(len(ch), dtype=bool)
    for i in range(len(ch) - 2, -1, -1):  # changes only: a few per minute
        nxt = np.flatnonzero(keep[i + 1:])
        if len(nxt) and at[i] >= at[i + 1 + nxt[0]]:
            keep[i] = False
    prev = 0
    level = initial
    for c, v in zip(at[keep], new[keep], strict=True):
        c = min(int(c), len(states))
        out[prev:c] = level
        level, prev = v, c
    out[prev:] = level
    return out


# ---------------------------------------------------------------------------------- nods
def nod_onsets(pitch_hz: np.ndarray, fps: float, *, fall_st: float = 2.0,
               fall_window_s: float = 0.3, min_pause_s: float = 0.2, delay_s: float = 0.3,
               refractory_s: float = 1.5, intensity_db: np.ndarray | None = None,
               quiet_db: float | None = None) -> np.ndarray:
    """Nod onset times after a pitch fall followed by a pause: the cue of :class:`NodRule`.

    Parameters
    ----------
    pitch_hz : ndarray, shape (T,)
        Raw pitch per frame (frame i at time i / fps), NaN (or <= 0) where unvoiced.
    fps : float
        Frames per second.
    fall_st : float
        Least fall (semitones) over the end of the voiced stretch.
    fall_window_s : float
        The end window over which the fall is measured: the fitted line through the voiced
        frames in the last ``round(fall_window_s * fps)`` frames, from its first to its last frame.
    min_pause_s : float
        Least pause (unvoiced or quiet frames) after the stretch; shorter gaps are bridged.
    delay_s : float
        Nod onset after the pause start (the first unvoiced frame's time); ``>= min_pause_s``.
    refractory_s : float
        Least time between two nod onsets.
    intensity_db : ndarray, shape (T,), optional
        Intensity per frame; with ``quiet_db``, frames quieter than ``quiet_db`` count as pause.
    quiet_db : float, optional

    Returns
    -------
    ndarray, shape (K,)
        Onset times (s), increasing, all before ``T / fps``.
    """
    fps = _check_fps(fps)
    if delay_s + 1e-9 < min_pause_s:
        raise KinesicsError(f"nod delay_s ({delay_s}) must be at least min_pause_s ({min_pause_s})"
                            ": the nod would start before its cue is complete (not causal)")
    f = np.asarray(pitch_hz, dtype=float)
    if f.ndim != 1:
        raise KinesicsError(f"pitch track must have shape (T,), got {f.shape}")
    voiced = np.isfinite(f) & (f > 0)
    if intensity_db is not None and quiet_db is not None:
        inten = np.asarray(intensity_db, dtype=float)
        if inten.shape != f.shape:
            raise KinesicsError(f"intensity shape {inten.shape} != pitch shape {f.shape}")
        voiced &= inten >= quiet_db
    T = f.shape[0]
    n_pause = max(int(math.ceil(min_pause_s * fps - 1e-9)), 1)
    w = max(_frames(fall_window_s, fps), 2)
    # ends of voiced stretches: a voiced frame followed by an unvoiced one
    ends = np.nonzero(voiced[:-1] & ~voiced[1:])[0]
    if ends.size == 0:
        return np.zeros(0)
    # length of the unvoiced gap after each end (up to the next voiced frame or the track end)
    vidx = np.nonzero(voiced)[0]
    nxt = np.searchsorted(vidx, ends + 1)
    gap = np.where(nxt < vidx.size, vidx[np.minimum(nxt, vidx.size - 1)], T) - (ends + 1)
    ends = ends[gap >= n_pause]
    st = np.where(voiced, 12.0 * np.log2(np.where(voiced, f, 1.0)), np.nan)
    onsets = []
    for e in ends:  # one per pause: a handful per second at most
        lo = max(e - w + 1, 0)
        y = st[lo: e + 1]
        ok = np.isfinite(y)
        if ok.sum() < max(3, w // 2):
            continue
        k = np.arange(lo, e + 1)[ok].astype(float)
        slope = np.polyfit(k, y[ok], 1)[0]  # semitones per frame
        if -slope * (w - 1) >= fall_st:
            onsets.append((e + 1) / fps + delay_s)
    out = []
    for t in onsets:
        if t < T / fps and (not out or t - out[-1] >= refractory_s - 1e-9):
            out.append(t)
    return np.array(out, dtype=float)


# ---------------------------------------------------------------------------------- fidget
def fidget_flags(values: np.ndarray, voiced_share: np.ndarray | None, fps: float, *,
                 threshold: float, min_voiced_share: float = 0.3, min_flat_s: float = 2.0,
                 hold_s: float = 0.5, delay_s: float = 0.5) -> np.ndarray:
    """Fidget flag per frame while the voice is flat: the rule of :class:`FidgetRule`.

    Parameters
    ----------
    values : ndarray, shape (T,)
        Flatness feature (windowed pitch variance); NaN counts as not flat.
    voiced_share : ndarray, shape (T,) or None
        Share of voiced frames in the window; the voice must be present
        (``>= min_voiced_share``) to count as flat. None: not checked.
    fps : float
    threshold : float
        Flat means ``values < threshold``.
    min_voiced_share : float
    min_flat_s : float
        The flag rises once the voice has been flat this long.
    hold_s : float
        The flag stays up this long after the voice stops being flat.
    delay_s : float
        Reaction delay.

    Returns
    -------
    ndarray of bool, shape (T,)
    """
    fps = _check_fps(fps)
    x = np.asarray(values, dtype=float)
    flat = np.isfinite(x) & (x < threshold)
    if voiced_share is not None:
        vs = np.asarray(voiced_share, dtype=float)
        if vs.shape != x.shape:
            raise KinesicsError(f"voiced_share shape {vs.shape} != feature shape {x.shape}")
        flat &= vs >= min_voiced_share
    on = _run_length(flat) >= max(_frames(min_flat_s, fps), 1)
    h = _frames(hold_s, fps)
    if h > 0:  # held: any(on[t-h .. t])
        cs = np.concatenate([[0], np.cumsum(on)])
        idx = np.arange(on.shape[0]) + 1
        on = (cs[idx] - cs[np.maximum(idx - h - 1, 0)]) > 0
    return _delay(on, _frames(delay_s, fps), False)


# ---------------------------------------------------------------------------------- rule objects
def _column(features, name: str) -> np.ndarray:
    names = getattr(features, "names", None)
    if names is None or not hasattr(features, "column"):
        raise KinesicsError(f"a rule reads a FeatureTrack, got {type(features).__name__}")
    if name not in names:
        raise KinesicsError(f"the rule needs voice feature {name!r}; the feature track has "
                            f"{', '.join(features.names)}")
    return np.asarray(features.column(name), dtype=float)


def two_means_split(values: np.ndarray) -> tuple[float, float, float]:
    """Best split of 1-D values into two groups (Otsu: largest between-group variance).

    Parameters
    ----------
    values : ndarray, shape (n,)
        Finite values (n >= 2).

    Returns
    -------
    lower_mean, split, upper_mean : float
        The two groups' means and the split point (midway between the neighbouring values).
    """
    x = np.sort(np.asarray(values, dtype=float))
    n = x.shape[0]
    if n < 2 or x[0] == x[-1]:
        m = float(x.mean()) if n else 0.0
        return m, m, m
    cs = np.cumsum(x)
    k = np.arange(1, n)  # lower group = x[:k]
    m1 = cs[:-1] / k
    m2 = (cs[-1] - cs[:-1]) / (n - k)
    between = k * (n - k) * (m1 - m2) ** 2
    between[x[1:] == x[:-1]] = -1.0  # split only between distinct values
    i = int(np.argmax(between))
    return float(m1[i]), float(0.5 * (x[i] + x[i + 1])), float(m2[i])


@dataclass(frozen=True)
class PostureRule:
    """Rule (a): posture follows one voice feature. See :func:`posture_states`.

    The feature (``log10`` of it with ``log``; frames with ``voiced_share < min_voiced_share``,
    i.e. silence, count as no information: the posture is held through pauses) is causally
    smoothed over ``smooth_s`` and compared with ``low`` and ``high`` (in the transformed
    units). Unset thresholds are chosen from the smoothed values over the speech the rule is
    resolved on:

    - ``split="two_means"``: the values are split in two groups (:func:`two_means_split`) with
      means ``m1 < m2``; ``low = m1 + gap_low * (m2 - m1)``, ``high = m1 + gap_high * (m2 -
      m1)``: the neutral zone lies in the middle of the gap between the two kinds of voice;
    - ``split="quantile"``: ``low``/``high`` are the ``low_quantile``/``high_quantile``.
    """

    feature: str = "pitch_var"
    high_state: int = 1
    low_state: int = -1
    low: float | None = None
    high: float | None = None
    log: bool = False
    split: str = "two_means"
    gap_low: float = 0.4
    gap_high: float = 0.6
    low_quantile: float = 0.35
    high_quantile: float = 0.65
    hysteresis: float = 0.1
    smooth_s: float = 0.0
    delay_s: float = 0.5
    min_dwell_s: float = 1.0
    min_voiced_share: float = 0.2
    initial: int = 0
    delay_up_s: float | None = None

    def __post_init__(self) -> None:
        if self.split not in ("two_means", "quantile"):
            raise KinesicsError(f"PostureRule split must be 'two_means' or 'quantile', got "
                                f"{self.split!r}")
        if self.initial not in (-1, 0, 1):
            raise KinesicsError(f"PostureRule initial must be -1, 0 or 1, got {self.initial!r}")

    def feature_values(self, features) -> np.ndarray:
        """The rule's (transformed) feature per frame, NaN where the voice is absent.

        Returns
        -------
        ndarray, shape (T,)
            Before smoothing.
        """
        x = _column(features, self.feature).copy()
        if self.log:
            with np.errstate(divide="ignore", invalid="ignore"):
                x = np.log10(np.maximum(x, 1e-6))
        if self.min_voiced_share > 0 and "voiced_share" in features.names:
            x[_column(features, "voiced_share") < self.min_voiced_share] = np.nan
        return x

    def smoothed_values(self, features) -> np.ndarray:
        """:meth:`feature_values` after the causal moving average: what is thresholded."""
        x = self.feature_values(features)
        return causal_mean(x, max(_frames(self.smooth_s, features.fps), 1)) \
            if self.smooth_s > 0 else x

    def states(self, features) -> np.ndarray:
        """Posture per frame ``(T,) int8`` of a FeatureTrack (thresholds must be resolved)."""
        if self.low is None or self.high is None:
            raise KinesicsError("posture thresholds are not set; call ResponseRule.resolve first "
                                "or give low and high")
        return posture_states(self.feature_values(features), features.fps, low=self.low,
                              high=self.high, hysteresis=self.hysteresis, smooth_s=self.smooth_s,
                              delay_s=self.delay_s, min_dwell_s=self.min_dwell_s,
                              high_state=self.high_state, low_state=self.low_state,
                              initial=self.initial, delay_up_s=self.delay_up_s)

    def resolve(self, tracks: Sequence) -> PostureRule:
        """A copy with missing thresholds chosen from the smoothed feature of ``tracks``."""
        if self.low is not None and self.high is not None:
            return self
        vals = np.concatenate([self.smoothed_values(tr) for tr in tracks]) if tracks else \
            np.zeros(0)
        vals = vals[np.isfinite(vals)]
        if vals.size < 2:
            raise KinesicsError(f"cannot choose posture thresholds for {self.feature!r}: the "
                                "speech has (almost) no voiced frames; give low and high")
        if self.split == "two_means":
            m1, _, m2 = two_means_split(vals)
            low, high = m1 + self.gap_low * (m2 - m1), m1 + self.gap_high * (m2 - m1)
        else:
            low, high = (float(np.quantile(vals, self.low_quantile)),
                         float(np.quantile(vals, self.high_quantile)))
        low = self.low if self.low is not None else float(low)
        high = self.high if self.high is not None else float(high)
        return dataclasses.replace(self, low=low, high=max(high, low))


#: Head gestures a scripted listener can make (the kinds :mod:`kinesics.learn.gestures` finds).
NOD_KINDS = ("nod", "lift", "shake", "tilt")
#: Voice cues a scripted gesture can follow.
NOD_CUES = ("fall_pause", "loud")


def loud_onsets(intensity_db: np.ndarray, pitch_hz: np.ndarray, fps: float, *,
                quantile: float = 0.75, min_loud_s: float = 0.2, delay_s: float = 0.4,
                refractory_s: float = 2.0) -> np.ndarray:
    """Gesture onset times at loud speech: ``delay_s`` after the voiced intensity has been
    above the take's ``quantile`` of voiced intensity for 70 % of the last ``min_loud_s``.

    Returns
    -------
    ndarray, shape (K,)
        Onset times (s), increasing, all before ``T / fps``.
    """
    fps = _check_fps(fps)
    inten = np.asarray(intensity_db, dtype=float)
    f = np.asarray(pitch_hz, dtype=float)
    if inten.shape != f.shape or inten.ndim != 1:
        raise KinesicsError(f"intensity shape {inten.shape} != pitch shape {f.shape}")
    voiced = np.isfinite(f) & (f > 0) & np.isfinite(inten)
    T = inten.shape[0]
    if voiced.sum() < 2:
        return np.zeros(0)
    level = float(np.quantile(inten[voiced], quantile))
    loud = voiced & (inten >= level)
    n = max(int(math.ceil(min_loud_s * fps - 1e-9)), 1)
    # loud for most (70 %) of the last min_loud_s: a syllable's dip does not reset it
    c = np.r_[0, np.cumsum(loud)]
    share = (c[n:] - c[:-n]) / n  # window ending at frame n-1 .. T-1
    on = np.r_[np.zeros(n - 1, dtype=bool), share >= 0.7]
    out: list[float] = []
    for i in np.flatnonzero(on & ~np.r_[False, on[:-1]]):  # rising edges only
        t = (i + 1) / fps + delay_s
        if t < T / fps and (not out or t - out[-1] >= refractory_s - 1e-9):
            out.append(t)
    return np.array(out, dtype=float)


@dataclass(frozen=True)
class NodRule:
    """Rule (b): a head gesture at a voice cue; by default a down-nod after a pitch fall
    followed by a pause (:func:`nod_onsets`).

    ``kind`` is the gesture made (:data:`NOD_KINDS`: a down-nod, a chin lift, a head shake, a
    tilt); ``cue`` what it answers: ``"fall_pause"`` (:func:`nod_onsets`) or ``"loud"``
    (:func:`loud_onsets`: speech louder than the take's ``loud_quantile`` for
    ``min_loud_s``).

    For a model fed ``kinesics.audio`` features to be able to time the nod, ``delay_s`` should
    exceed the features' latency (``kinesics.audio.describe_latency``: up to about 0.55 s with
    the default 0.5 s hop); listeners' backchannels follow such cues by about 0.5-1 s anyway.
    """

    fall_st: float = 2.0
    fall_window_s: float = 0.3
    min_pause_s: float = 0.2
    delay_s: float = 0.3
    refractory_s: float = 1.5
    quiet_db: float | None = None
    kind: str = "nod"
    cue: str = "fall_pause"
    loud_quantile: float = 0.75
    min_loud_s: float = 0.2

    def __post_init__(self) -> None:
        if self.kind not in NOD_KINDS:
            raise KinesicsError(f"NodRule kind must be one of {', '.join(NOD_KINDS)}, got "
                                f"{self.kind!r}")
        if self.cue not in NOD_CUES:
            raise KinesicsError(f"NodRule cue must be one of {', '.join(NOD_CUES)}, got "
                                f"{self.cue!r}")

    def onsets(self, pitch_hz: np.ndarray, fps: float,
               intensity_db: np.ndarray | None = None) -> np.ndarray:
        """Gesture onset times (K,) in seconds from a raw per-frame pitch track (and the
        intensity track, needed for ``cue="loud"``)."""
        if self.cue == "loud":
            if intensity_db is None:
                raise KinesicsError("a gesture at loud speech needs the intensity track")
            return loud_onsets(intensity_db, pitch_hz, fps, quantile=self.loud_quantile,
                               min_loud_s=self.min_loud_s, delay_s=self.delay_s,
                               refractory_s=self.refractory_s)
        return nod_onsets(pitch_hz, fps, fall_st=self.fall_st, fall_window_s=self.fall_window_s,
                          min_pause_s=self.min_pause_s, delay_s=self.delay_s,
                          refractory_s=self.refractory_s, intensity_db=intensity_db,
                          quiet_db=self.quiet_db)


@dataclass(frozen=True)
class FidgetRule:
    """Rule (c): fidget while the voice is flat. See :func:`fidget_flags`.

    The feature (``log10`` of it with ``log``) is compared with ``threshold`` (same units).
    An unset threshold is chosen over the voiced frames (``voiced_share >= min_voiced_share``)
    of the speech the rule is resolved on: ``split="two_means"`` puts it at ``m1 + gap * (m2 -
    m1)`` between the means of the two groups of values (:func:`two_means_split`),
    ``split="quantile"`` at the ``quantile``.
    """

    feature: str = "pitch_var"
    threshold: float | None = None
    log: bool = False
    split: str = "two_means"
    gap: float = 0.5
    quantile: float = 0.3
    min_voiced_share: float = 0.3
    min_flat_s: float = 2.0
    hold_s: float = 0.5
    delay_s: float = 0.5

    def __post_init__(self) -> None:
        if self.split not in ("two_means", "quantile"):
            raise KinesicsError(f"FidgetRule split must be 'two_means' or 'quantile', got "
                                f"{self.split!r}")

    def feature_values(self, features) -> np.ndarray:
        """The (transformed) flatness feature per frame, shape (T,)."""
        x = _column(features, self.feature)
        if self.log:
            x = np.log10(np.maximum(x, 1e-6))
        return x

    def flags(self, features) -> np.ndarray:
        """Fidget flag per frame ``(T,) bool`` of a FeatureTrack."""
        if self.threshold is None:
            raise KinesicsError("fidget threshold is not set; call ResponseRule.resolve first "
                                "or give threshold")
        vs = _column(features, "voiced_share") if "voiced_share" in features.names else None
        return fidget_flags(self.feature_values(features), vs, features.fps,
                            threshold=self.threshold, min_voiced_share=self.min_voiced_share,
                            min_flat_s=self.min_flat_s, hold_s=self.hold_s, delay_s=self.delay_s)

    def resolve(self, tracks: Sequence) -> FidgetRule:
        """A copy with the threshold chosen from the voiced frames' feature of ``tracks``."""
        if self.threshold is not None:
            return self
        vals = []
        for tr in tracks:
            x = self.feature_values(tr)
            ok = np.isfinite(x)
            if "voiced_share" in tr.names:
                ok &= _column(tr, "voiced_share") >= self.min_voiced_share
            vals.append(x[ok])
        v = np.concatenate(vals) if vals else np.zeros(0)
        if v.size < 2:
            raise KinesicsError(f"cannot choose a fidget threshold for {self.feature!r}: the "
                                "speech has (almost) no voiced frames; give threshold")
        if self.split == "two_means":
            m1, _, m2 = two_means_split(v)
            thr = m1 + self.gap * (m2 - m1)
        else:
            thr = float(np.quantile(v, self.quantile))
        return dataclasses.replace(self, threshold=float(thr))


_PARTS = {"posture": PostureRule, "nods": NodRule, "fidget": FidgetRule}


@dataclass(frozen=True)
class ResponseRule:
    """A scripted listener: posture, nod and fidget rules (each optional) under one name.

    Parameters
    ----------
    name : str
        Recorded in the answer file.
    posture : PostureRule or None
        None: the posture stays neutral (0).
    nods : NodRule or None
        None: no nods.
    fidget : FidgetRule or None
        None: never fidgets.
    """

    name: str = "custom"
    posture: PostureRule | None = dataclasses.field(default_factory=PostureRule)
    nods: NodRule | None = dataclasses.field(default_factory=NodRule)
    fidget: FidgetRule | None = None

    @property
    def resolved(self) -> bool:
        """True when every threshold is set."""
        p = self.posture is None or (self.posture.low is not None and self.posture.high is not None)
        f = self.fidget is None or self.fidget.threshold is not None
        return p and f

    def resolve(self, tracks: Sequence) -> ResponseRule:
        """A copy with unset thresholds chosen from ``tracks`` (FeatureTracks, all takes)."""
        tracks = list(tracks)
        if not self.resolved and not tracks:
            raise KinesicsError("cannot choose rule thresholds from no speech")
        return dataclasses.replace(
            self,
            posture=None if self.posture is None else self.posture.resolve(tracks),
            fidget=None if self.fidget is None else self.fidget.resolve(tracks))

    def schedule(self, features, pitch_hz: np.ndarray | None = None,
                 intensity_db: np.ndarray | None = None):
        """The known answer for one take.

        Parameters
        ----------
        features : FeatureTrack
            Windowed voice features of the take (its fps is the schedule's fps).
        pitch_hz : ndarray, shape (T,), optional
            Raw per-frame pitch (NaN unvoiced) at the same frames; needed for nods.
        intensity_db : ndarray, shape (T,), optional
            Raw per-frame intensity (for the nod rule's ``quiet_db``).

        Returns
        -------
        BehaviourSchedule
        """
        from kinesics.synth.figure import BehaviourSchedule

        rule = self if self.resolved else self.resolve([features])
        T = int(features.n_frames)
        fps = float(features.fps)
        posture = (rule.posture.states(features) if rule.posture is not None
                   else np.zeros(T, dtype=np.int8))
        fidget = (rule.fidget.flags(features) if rule.fidget is not None
                  else np.zeros(T, dtype=bool))
        if rule.nods is not None:
            if pitch_hz is None:
                raise KinesicsError("the nod rule needs the raw pitch track (pitch_hz)")
            p = np.asarray(pitch_hz, dtype=float)
            if p.shape != (T,):
                raise KinesicsError(f"pitch track has shape {p.shape}, expected ({T},) "
                                    "(one value per feature frame)")
            nods = rule.nods.onsets(p, fps, intensity_db)
        else:
            nods = np.zeros(0)
        return BehaviourSchedule(fps=fps, posture=posture, nods=nods, fidget=fidget)

    def apply(self, audio, fps: float, config=None):
        """Extract the voice features of ``audio`` and return ``(schedule, rule_used)``.

        Unset thresholds are chosen from this audio alone; to share them across takes, call
        :meth:`resolve` on all the takes' features first.
        """
        features, pitch, intensity = voice_frames(audio, fps, config)
        rule = self if self.resolved else self.resolve([features])
        return rule.schedule(features, pitch, intensity), rule

    def to_dict(self) -> dict[str, Any]:
        """Name and every parameter, JSON-serialisable."""
        d: dict[str, Any] = {"name": self.name}
        for part in _PARTS:
            r = getattr(self, part)
            d[part] = None if r is None else dataclasses.asdict(r)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ResponseRule:
        """Inverse of :meth:`to_dict`."""
        if not isinstance(d, dict):
            raise KinesicsError(f"a rule must be a JSON object, got {type(d).__name__}")
        kw: dict[str, Any] = {"name": str(d.get("name", "custom"))}
        for part, typ in _PARTS.items():
            v = d.get(part)
            if v is None:
                kw[part] = None
                continue
            names = {f.name for f in dataclasses.fields(typ)}
            unknown = set(v) - names
            if unknown:
                raise KinesicsError(f"rule part {part!r} has unknown parameters "
                                    f"{sorted(unknown)}; known: {sorted(names)}")
            kw[part] = typ(**v)
        return cls(**kw)


def voice_frames(audio, fps: float, config=None):
    """Features and raw prosody of ``audio`` on the frame grid at ``fps``.

    Returns
    -------
    features : FeatureTrack
        ``kinesics.audio.extract_features(audio, fps, config)``.
    pitch_hz : ndarray, shape (T,)
        Raw pitch per frame (NaN unvoiced), from ``kinesics.audio.prosody_frames``.
    intensity_db : ndarray, shape (T,)
    """
    from kinesics import audio as ka

    both = getattr(ka, "features_and_frames", None)
    if both is not None:  # one Praat analysis for both
        features, pitch, intensity = both(audio, fps, config)
    else:
        features = ka.extract_features(audio, fps, config)
        pitch, intensity = ka.prosody_frames(audio, fps, config)
    pitch = np.asarray(pitch, dtype=float)
    intensity = np.asarray(intensity, dtype=float)
    T = features.n_frames
    if pitch.shape[0] != T:  # align to the feature frames if the raw track differs in length
        pitch = _fit_len(pitch, T, np.nan)
        intensity = _fit_len(intensity, T, float(np.nanmin(intensity)) if intensity.size else 0.0)
    return features, pitch, intensity


def _fit_len(x: np.ndarray, n: int, fill: float) -> np.ndarray:
    if x.shape[0] >= n:
        return x[:n]
    return np.concatenate([x, np.full(n - x.shape[0], fill)])
