"""Measure posture and nods back from any motion, without knowing how it was made.

Used to score generated motion against a known answer (a scripted listener's schedule):

- :func:`posture_signal`: forward lean of the head relative to the hips, radians, in the
  character's own facing frame (positive = head ahead of the hips).
- :func:`head_pitch` / :func:`nod_signal`: head pitch (positive = looking down) relative to
  the upper torso, and its high-passed version, the white *top-hat* (signal minus its grey
  opening over ``window_s``): the opening follows monotone changes exactly (a posture
  transition leaves nothing) and cuts off every peak narrower than the window, so a nod stands
  out at its full height even on a sloping background. (A running median does the same on
  flat ground but loses nods that ride on a posture transition.)
- :func:`classify_posture`, :func:`fit_posture_thresholds`, :func:`posture_agreement`: posture
  states from the signal and agreement with a known answer.
- :func:`detect_nods`, :func:`score_nods`: nod onset times and precision / recall / F1 within a
  margin.

Body roles and the facing direction come from :mod:`kinesics.motion.body`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy.signal import find_peaks

from kinesics.errors import KinesicsError
from kinesics.motion import quat
from kinesics.motion.body import find_body_map, head_pitch, tophat
from kinesics.motion.motion import Motion

_DEG = np.pi / 180.0

JointMap = Mapping[str, str | Sequence[str]] | None


def _facing(root_rot: np.ndarray, fwd: np.ndarray) -> np.ndarray:
    """Per-frame horizontal unit facing ``(F, 3)`` from the root's global rotation."""
    f = quat.rotate(root_rot, fwd)
    f[:, 1] = 0.0
    n = np.linalg.norm(f, axis=1, keepdims=True)
    return np.where(n > 1e-6, f / np.maximum(n, 1e-300), fwd)


def posture_signal(motion: Motion, joint_map: JointMap = None) -> np.ndarray:
    """Forward lean of the head joint relative to the root, per frame.

    Parameters
    ----------
    motion : Motion
        Any skeleton with a findable head (see :func:`find_body_map`).
    joint_map : mapping, optional
        Role overrides for :func:`find_body_map`.

    Returns
    -------
    ndarray, shape (F,)
        ``atan2(d . facing, d . up)`` in radians, ``d`` = head joint position minus root
        position, ``facing`` = the root's current horizontal facing. Positive when the head is
        ahead of the hips (leaning in), negative when behind (slumping back). The head joint
        (base of the skull) is used, not the top of the head, so a nod hardly moves it.
    """
    bm = find_body_map(motion.skeleton, joint_map)
    pos, rot = motion.forward_kinematics()
    d = pos[:, bm.head] - pos[:, 0]
    fw = _facing(rot[:, 0], bm.forward)
    return np.arctan2(np.sum(d * fw, axis=1), d @ bm.up)


def nod_signal(motion: Motion, joint_map: JointMap = None, window_s: float = 1.0) -> np.ndarray:
    """High-passed head pitch ``(F,)`` in radians, >= 0: head pitch
    (:func:`kinesics.motion.body.head_pitch`) minus its grey opening over ``window_s`` seconds
    (white top-hat, :func:`kinesics.motion.body.tophat`); peaks narrower than the window (nods,
    0.4-0.9 s) keep their height, slower changes vanish."""
    return tophat(head_pitch(motion, joint_map), motion.fps, window_s)


def detect_nods(motion: Motion, joint_map: JointMap = None, *,
                min_peak_rad: float = 6.0 * _DEG, min_separation_s: float = 0.8,
                window_s: float = 1.0, kind: str = "nod") -> np.ndarray:
    """Nod (or other head gesture) onset times ``(K,)`` in seconds.

    A nod is a peak of :func:`nod_signal` of at least ``min_peak_rad``; peaks closer than
    ``min_separation_s`` count as one (the higher; a double nod is one nod). Its onset is the
    last frame before the peak where the signal is at most 10% of the peak, searched back at
    most 0.6 s. Another ``kind`` (``"lift"``, ``"shake"``, ``"tilt"``) reads the same way
    from that kind's excursion signal (:func:`kinesics.learn.gestures.gesture_signals`).
    """
    if kind == "nod":
        sig = nod_signal(motion, joint_map, window_s)
    else:
        from kinesics.learn.gestures import GESTURE_KINDS, gesture_signals

        if kind not in GESTURE_KINDS:
            raise KinesicsError(f"unknown gesture kind {kind!r}; known: "
                                f"{', '.join(GESTURE_KINDS)}")
        if joint_map is not None:
            raise KinesicsError("joint_map is supported for nods only")
        sig = gesture_signals(motion, window_s)[:, GESTURE_KINDS.index(kind)]
    fps = motion.fps
    dist = max(1, int(round(min_separation_s * fps)))
    peaks, _ = find_peaks(sig, height=min_peak_rad, distance=dist)
    back = max(1, int(round(0.6 * fps)))
    onsets = np.empty(len(peaks))
    for k, p in enumerate(peaks):  # one short search per detected nod
        lo = max(0, p - back)
        seg = sig[lo:p + 1]
        below = np.flatnonzero(seg <= 0.1 * sig[p])
        onsets[k] = (lo + (below[-1] if len(below) else int(np.argmin(seg)))) / fps
    return onsets


def classify_posture(signal: np.ndarray, thresholds: tuple[float, float]) -> np.ndarray:
    """Posture states ``(F,)`` int8 from a :func:`posture_signal`.

    ``-1`` (slump) below ``thresholds[0]``, ``+1`` (lean in) above ``thresholds[1]``, else 0.
    Thresholds are radians of the same signal; get them from :func:`fit_posture_thresholds`.
    """
    s = np.asarray(signal, dtype=float)
    try:
        lo, hi = (float(x) for x in thresholds)
    except (TypeError, ValueError):
        raise KinesicsError(f"thresholds must be two numbers (lo, hi), got {thresholds!r}") \
            from None
    if not lo <= hi:
        raise KinesicsError(f"thresholds must satisfy lo <= hi, got ({lo}, {hi})")
    out = np.zeros(s.shape, dtype=np.int8)
    out[s < lo] = -1
    out[s > hi] = 1
    return out


def settled_mask(truth: np.ndarray, fps: float, settle_s: float) -> np.ndarray:
    """Mask of frames at least ``settle_s`` after the last change of ``truth``."""
    T = len(truth)
    change = np.flatnonzero(np.diff(truth) != 0) + 1
    last = np.full(T, -np.inf)
    if len(change):
        idx = np.searchsorted(change, np.arange(T), side="right") - 1
        has = idx >= 0
        last[has] = change[idx[has]]
    return (np.arange(T) - last) >= settle_s * fps


def fit_posture_thresholds(signal: np.ndarray, posture: np.ndarray | None = None,
                           fps: float | None = None, *, settle_s: float = 1.0,
                           margin_rad: float = 5.0 * _DEG) -> tuple[float, float]:
    """Thresholds for :func:`classify_posture`, calibrated on a motion with a known answer.

    Parameters
    ----------
    signal : ndarray, shape (F,)
        :func:`posture_signal` of the calibration motion.
    posture : ndarray, shape (F,), optional
        Its known posture states. ``None``: the motion is all neutral (e.g. the base idle
        motion itself); thresholds are its median -/+ ``margin_rad``.
    fps : float, optional
        Frame rate, needed with ``posture`` to skip the ``settle_s`` after each change.

    Returns
    -------
    (lo, hi) : tuple of float
        Midpoints between the median signal of neighbouring states (a state that is absent
        is placed ``margin_rad`` from neutral).
    """
    s = np.asarray(signal, dtype=float)
    if posture is None:
        med = float(np.median(s))
        return med - margin_rad, med + margin_rad
    p = np.asarray(posture)
    if p.shape != s.shape:
        raise KinesicsError(f"posture {p.shape} and signal {s.shape} must have the same shape")
    if fps is None:
        raise KinesicsError("fps is needed with posture, to skip the transition after changes")
    ok = settled_mask(p, fps, settle_s)
    med = {c: float(np.median(s[ok & (p == c)])) for c in (-1, 0, 1) if np.any(ok & (p == c))}
    if 0 not in med:
        if -1 in med and 1 in med:
            mid = 0.5 * (med[-1] + med[1])
            return mid, mid
        raise KinesicsError("cannot calibrate posture thresholds: the calibration motion needs "
                            "settled neutral frames, or both slump and lean-in frames")
    lo = 0.5 * (med[0] + med[-1]) if -1 in med else med[0] - margin_rad
    hi = 0.5 * (med[0] + med[1]) if 1 in med else med[0] + margin_rad
    return lo, hi


def posture_agreement(measured: np.ndarray, truth: np.ndarray, fps: float,
                      settle_s: float = 1.0) -> float:
    """Share of frames where ``measured`` equals ``truth``, over frames at least ``settle_s``
    after the last change of ``truth`` (the transition is not held against the motion)."""
    m = np.asarray(measured)
    t = np.asarray(truth)
    if m.shape != t.shape or m.ndim != 1:
        raise KinesicsError(f"measured {m.shape} and truth {t.shape} must be equal 1-D shapes")
    ok = settled_mask(t, fps, settle_s)
    if not np.any(ok):
        raise KinesicsError("no settled frames to compare (the take is shorter than settle_s)")
    return float(np.mean(m[ok] == t[ok]))


def score_nods(detected: np.ndarray, truth: np.ndarray, margin_s: float = 0.5) -> dict[str, float]:
    """Match detected nod onsets to true ones one-to-one within ``margin_s`` (closest pairs
    first) and score them.

    Returns
    -------
    dict
        ``precision``, ``recall``, ``f1`` (1.0 for both empty), ``n_detected``, ``n_truth``,
        ``n_matched``, ``mean_abs_error_s`` (over matches; NaN if none).
    """
    d = np.sort(np.asarray(detected, dtype=float).reshape(-1))
    g = np.sort(np.asarray(truth, dtype=float).reshape(-1))
    used_d = np.zeros(len(d), dtype=bool)
    used_g = np.zeros(len(g), dtype=bool)
    errs = []
    if len(d) and len(g):
        diff = np.abs(d[:, None] - g[None, :])
        order = np.argsort(diff, axis=None)
        for flat in order[: np.count_nonzero(diff <= margin_s)]:
            i, j = divmod(int(flat), len(g))
            if not used_d[i] and not used_g[j]:
                used_d[i] = used_g[j] = True
                errs.append(diff[i, j])
    nm = len(errs)
    prec = nm / len(d) if len(d) else (1.0 if not len(g) else 0.0)
    rec = nm / len(g) if len(g) else (1.0 if not len(d) else 0.0)
    f1 = 2 * prec * rec / (prec + rec) if prec + rec > 0 else 0.0
    return {"precision": prec, "recall": rec, "f1": f1, "n_detected": float(len(d)),
            "n_truth": float(len(g)), "n_matched": float(nm),
            "mean_abs_error_s": float(np.mean(errs)) if errs else float("nan")}
