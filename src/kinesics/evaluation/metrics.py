"""Figures that say how good a listener is: responsiveness and naturalness.

Every function here is pure (arrays in, numbers out) so that it can be checked on hand-made
cases. Posture states and nod onsets are measured from motion by
:mod:`kinesics.evaluation.measure`; these functions compare them with a known answer.

Responsiveness
    :func:`mi_with_chance` (mutual information of voice features and motion codes, with a
    circular-shift chance baseline), :func:`conditional_divergence` (frequency-weighted
    Jensen-Shannon divergence between per-feature-combination motion-code distributions),
    :func:`state_share` / :func:`state_chance` (share of time in the right posture state),
    :func:`response_lags` (time from a change of the wanted state to the behaviour reaching it).
Naturalness
    :func:`speed_distance` (per-joint Wasserstein-1 distance between angular speed
    distributions, relative to the real mean speed), :func:`transition_jump` (largest per-frame
    rotation change around transitions), :func:`jerk` (mean magnitude of the third derivative of
    joint positions).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.stats import wasserstein_distance

from kinesics.errors import KinesicsError
from kinesics.evaluation.measure import settled_mask
from kinesics.learn.mi import mutual_information
from kinesics.motion.motion import Motion, rotation_steps

__all__ = [
    "change_points",
    "conditional_divergence",
    "jerk",
    "js_divergence",
    "mi_with_chance",
    "response_lags",
    "rotation_change_p999",
    "segment_changes",
    "speed_distance",
    "state_chance",
    "state_share",
    "transition_jump",
]


# ----------------------------------------------------------------------------- distributions
def js_divergence(p: np.ndarray, q: np.ndarray) -> float:
    """Jensen-Shannon divergence of two discrete distributions, bits, in [0, 1].

    Parameters
    ----------
    p, q : ndarray, shape (K,)
        Non-negative weights (normalised here; counts are fine).

    Returns
    -------
    float
        0 for identical distributions, 1 for disjoint supports.
    """
    p = np.asarray(p, dtype=float).ravel()
    q = np.asarray(q, dtype=float).ravel()
    if p.shape != q.shape:
        raise KinesicsError(f"distributions must have the same length, got {p.shape} and "
                            f"{q.shape}")
    if np.any(p < 0) or np.any(q < 0) or not np.all(np.isfinite(p)) or not \
            np.all(np.isfinite(q)):
        raise KinesicsError("distributions must be finite and non-negative")
    sp, sq = p.sum(), q.sum()
    if sp <= 0 or sq <= 0:
        raise KinesicsError("a distribution has no mass (all zero)")
    p, q = p / sp, q / sq
    m = 0.5 * (p + q)

    def kl(a: np.ndarray) -> float:
        nz = a > 0
        return float(np.sum(a[nz] * np.log2(a[nz] / m[nz])))

    return float(min(max(0.5 * kl(p) + 0.5 * kl(q), 0.0), 1.0))


def conditional_divergence(feat_a: np.ndarray, codes_a: np.ndarray, feat_b: np.ndarray,
                           codes_b: np.ndarray, n_codes: int | None = None) -> float:
    """Frequency-weighted Jensen-Shannon divergence of ``p(code | feature)`` between a and b.

    For each feature combination ``f`` present in both sequences, the divergence between the
    motion-code histograms of the frames of ``a`` and of ``b`` with that combination, weighted
    by the share of ``b``'s frames (``b`` is the reference, the real motion) with ``f``.
    Combinations present in ``b`` but not in ``a`` count as divergence 1.

    Parameters
    ----------
    feat_a, codes_a : ndarray of int, shape (Ta,)
        Feature combination and motion code per frame of the generated motion.
    feat_b, codes_b : ndarray of int, shape (Tb,)
        The same for the reference motion.
    n_codes : int, optional
        Number of codes (default: one more than the largest code seen).

    Returns
    -------
    float
        Bits in [0, 1].
    """
    fa, ca = _ints(feat_a, "feat_a"), _ints(codes_a, "codes_a")
    fb, cb = _ints(feat_b, "feat_b"), _ints(codes_b, "codes_b")
    if fa.shape != ca.shape or fb.shape != cb.shape:
        raise KinesicsError("features and codes must have one entry per frame")
    if len(fb) == 0:
        raise KinesicsError("the reference sequence is empty")
    K = int(n_codes) if n_codes is not None else int(max(ca.max(initial=0),
                                                         cb.max(initial=0))) + 1
    n_f = int(max(fa.max(initial=0), fb.max(initial=0))) + 1
    ha = np.zeros((n_f, K))
    hb = np.zeros((n_f, K))
    np.add.at(ha, (fa, ca), 1.0)
    np.add.at(hb, (fb, cb), 1.0)
    wb = hb.sum(axis=1)
    total = 0.0
    for f in np.flatnonzero(wb):  # one per feature combination (a handful)
        d = js_divergence(ha[f], hb[f]) if ha[f].sum() > 0 else 1.0
        total += wb[f] * d
    return float(total / wb.sum())


def mi_with_chance(x: np.ndarray, y: np.ndarray, n_shifts: int = 20,
                   min_shift_frames: int = 30,
                   seed: int = 0) -> dict[str, float]:
    """Mutual information ``I(x; y)`` in bits with a circular-shift chance baseline.

    The baseline is the MI after circularly shifting ``y`` against ``x`` by random offsets of at
    least ``min_shift_frames`` frames: it keeps both marginals and their autocorrelation and breaks
    only their alignment, so it measures the plug-in estimator's bias on this sample.

    Returns
    -------
    dict
        ``mi_bits``, ``chance_mean_bits``, ``chance_p95_bits``, ``excess_bits`` (MI minus the
        chance mean). Chance entries are NaN when the sequence is too short to shift.
    """
    x, y = _ints(x, "x"), _ints(y, "y")
    if x.shape != y.shape:
        raise KinesicsError(f"x and y must have the same length, got {x.shape} and {y.shape}")
    mi = mutual_information(x, y)
    T = len(x)
    lo = int(min_shift_frames)
    if n_shifts < 1 or T <= 2 * lo:
        nan = float("nan")
        return {"mi_bits": mi, "chance_mean_bits": nan, "chance_p95_bits": nan,
                "excess_bits": nan}
    rng = np.random.default_rng(seed)
    shifts = rng.integers(lo, T - lo, size=int(n_shifts))
    ch = np.array([mutual_information(x, np.roll(y, int(s))) for s in shifts])
    return {"mi_bits": mi, "chance_mean_bits": float(ch.mean()),
            "chance_p95_bits": float(np.percentile(ch, 95)),
            "excess_bits": float(mi - ch.mean())}


# ----------------------------------------------------------------------------- states


def _pair(measured: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = np.asarray(measured)
    t = np.asarray(truth)
    if m.shape != t.shape or m.ndim != 1:
        raise KinesicsError(f"measured {m.shape} and truth {t.shape} must be equal 1-D shapes")
    return m, t


def state_share(measured: np.ndarray, truth: np.ndarray, fps: float,
                settle_s: float = 1.0) -> float:
    """Share of frames whose measured state equals the wanted one.

    Frames within ``settle_s`` seconds after a change of ``truth`` are not counted (the
    transition itself is not held against the motion), as in
    :func:`kinesics.synth.figure.posture_agreement`.

    Parameters
    ----------
    measured, truth : ndarray of int, shape (T,)
        States per frame (e.g. -1 slump, 0 neutral, +1 lean in).
    fps : float
        Frames per second.
    settle_s : float
        Seconds skipped after each change of ``truth``.
    """
    m, t = _pair(measured, truth)
    ok = settled_mask(t, fps, settle_s)
    if not np.any(ok):
        raise KinesicsError("no settled frames to compare (the take is shorter than settle_s)")
    return float(np.mean(m[ok] == t[ok]))


def state_balanced_accuracy(measured: np.ndarray, truth: np.ndarray, fps: float,
                            settle_s: float = 1.0) -> float:
    """Balanced accuracy of measured states: the mean, over the states the truth holds, of the
    share of that state's frames the measurement gets right (per-state recall).

    Unlike :func:`state_share`, a motion that holds the majority state scores ``1 / K`` (K
    states in the truth), not the majority's share of time. Frames within ``settle_s``
    seconds after a change of ``truth`` are not counted.

    Parameters
    ----------
    measured, truth : ndarray of int, shape (T,)
    fps : float
    settle_s : float
    """
    m, t = _pair(measured, truth)
    ok = settled_mask(t, fps, settle_s)
    if not np.any(ok):
        raise KinesicsError("no settled frames to compare (the take is shorter than settle_s)")
    m, t = m[ok], t[ok]
    states = np.unique(t)
    return float(np.mean([np.mean(m[t == s] == s) for s in states]))


def balanced_accuracy_pooled(pairs: Sequence[tuple[np.ndarray, np.ndarray]], fps: float,
                             settle_s: float = 1.0) -> float:
    """:func:`state_balanced_accuracy` over several takes at once: the per-state recalls are
    pooled over all settled frames of all ``(measured, truth)`` pairs, then averaged (so a
    take that holds one state does not count as a perfect score for that take)."""
    hits: dict[int, float] = {}
    totals: dict[int, float] = {}
    for measured, truth in pairs:
        m, t = _pair(measured, truth)
        ok = settled_mask(t, fps, settle_s)
        for s in np.unique(t[ok]):
            sel = ok & (t == s)
            hits[int(s)] = hits.get(int(s), 0.0) + float(np.sum(m[sel] == s))
            totals[int(s)] = totals.get(int(s), 0.0) + float(np.sum(sel))
    if not totals:
        raise KinesicsError("no settled frames to compare")
    return float(np.mean([hits[s] / totals[s] for s in totals]))


def state_chance(measured: np.ndarray, truth: np.ndarray, fps: float,
                 settle_s: float = 1.0) -> dict[str, float]:
    """Chance levels of :func:`state_share` on the same frames.

    Returns
    -------
    dict
        ``independent``: the share expected if the measured states were shuffled in time
        (``sum_s P_measured(s) P_truth(s)``, the baseline for *this* motion's marginals);
        ``constant``: the best share any constant state reaches (``max_s P_truth(s)``).
    """
    m, t = _pair(measured, truth)
    ok = settled_mask(t, fps, settle_s)
    if not np.any(ok):
        raise KinesicsError("no settled frames to compare (the take is shorter than settle_s)")
    m, t = m[ok], t[ok]
    states = np.union1d(np.unique(m), np.unique(t))
    pm = np.array([np.mean(m == s) for s in states])
    pt = np.array([np.mean(t == s) for s in states])
    return {"independent": float(np.sum(pm * pt)), "constant": float(pt.max())}


def change_points(truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames where ``truth`` changes and the state it changes to.

    Returns
    -------
    frames : ndarray of int, shape (C,)
        ``c`` with ``truth[c] != truth[c - 1]``.
    states : ndarray, shape (C,)
        ``truth[c]``.
    """
    t = np.asarray(truth).ravel()
    c = np.flatnonzero(np.diff(t) != 0) + 1
    return c, t[c]


def segment_changes(segments: Sequence[dict], truth: np.ndarray, fps: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Style changes of a speech script and the state the answer settles in after each.

    Parameters
    ----------
    segments : sequence of dict
        ``{"style", "start_s", "end_s"}`` in time order (answer ``speech.segments``).
    truth : ndarray, shape (T,)
        The answer's states per frame.
    fps : float

    Returns
    -------
    frames : ndarray of int, shape (C,)
        First frame of every segment after the first whose style differs from the previous.
    states : ndarray, shape (C,)
        The most common answer state over the second half of that segment (where the answer
        has settled after its own reaction delay).
    """
    t = np.asarray(truth).ravel()
    T = len(t)
    frames, states = [], []
    prev = None
    for seg in segments:
        style = seg.get("style")
        a = int(round(float(seg["start_s"]) * fps))
        b = min(int(round(float(seg["end_s"]) * fps)), T)
        if prev is not None and style != prev and 0 < a < T and b > a:
            half = t[(a + b) // 2:b]
            vals, counts = np.unique(half, return_counts=True)
            frames.append(a)
            states.append(vals[int(np.argmax(counts))])
        prev = style
    return np.asarray(frames, dtype=np.int64), np.asarray(states, dtype=t.dtype)


def response_lags(measured: np.ndarray, frames: np.ndarray, states: np.ndarray,
                  fps: float) -> dict[str, float]:
    """Lag from each change of the wanted state to the measured state first reaching it.

    For change ``k`` at frame ``frames[k]`` to ``states[k]``, the lag is the time from that
    frame to the first frame at or after it, and before the next change (or the end), where
    ``measured`` equals ``states[k]``. A change whose state is never reached in its window is
    a miss.

    Returns
    -------
    dict
        ``n_changes``, ``reached_share`` (share of changes reached), ``median_s``, ``mean_s``
        (over reached changes; NaN if none) and ``lags_s`` (list, NaN for misses).
    """
    m = np.asarray(measured).ravel()
    frames = np.asarray(frames, dtype=np.int64).ravel()
    states = np.asarray(states).ravel()
    if frames.shape != states.shape:
        raise KinesicsError("frames and states must have the same length")
    T = len(m)
    ends = np.append(frames[1:], T)
    lags = np.full(len(frames), np.nan)
    for k, (a, b, s) in enumerate(zip(frames, ends, states, strict=True)):  # per change
        hit = np.flatnonzero(m[a:b] == s)
        if len(hit):
            lags[k] = hit[0] / fps
    ok = np.isfinite(lags)
    nan = float("nan")
    return {"n_changes": int(len(frames)),
            "reached_share": float(ok.mean()) if len(frames) else nan,
            "median_s": float(np.median(lags[ok])) if ok.any() else nan,
            "mean_s": float(np.mean(lags[ok])) if ok.any() else nan,
            "lags_s": [float(x) for x in lags]}


# ----------------------------------------------------------------------------- naturalness
def angular_speed(motion: Motion) -> np.ndarray:
    """Per-joint angular speed ``(F, J)`` in rad/s (norm of :meth:`Motion.angular_velocity`)."""
    return np.linalg.norm(motion.angular_velocity(), axis=2)


def _speeds(m: Motion | Sequence[Motion]) -> np.ndarray:
    motions = [m] if isinstance(m, Motion) else list(m)
    if not motions:
        raise KinesicsError("no motion given")
    return np.concatenate([angular_speed(x) for x in motions], axis=0)


def speed_distance(generated: Motion | Sequence[Motion],
                   real: Motion | Sequence[Motion]) -> dict[str, float]:
    """Distance between the per-joint angular speed distributions of two motions.

    Per joint, the Wasserstein-1 distance between the generated and the real speed samples
    (rad/s), divided by the real mean speed of that joint (unit-free: 0.1 means the
    distributions are 10% of a typical speed apart); joints that never move in the real motion
    are skipped. A sequence of motions pools their frames.

    Returns
    -------
    dict
        ``relative_w1`` (mean over joints), ``relative_w1_max`` (worst joint), ``speed_ratio``
        (generated over real mean speed, all joints pooled).
    """
    a, b = _speeds(generated), _speeds(real)
    if a.shape[1] != b.shape[1]:
        raise KinesicsError(f"motions have {a.shape[1]} and {b.shape[1]} joints")
    rel = []
    for j in range(a.shape[1]):  # one 1-D distance per joint
        mb = float(b[:, j].mean())
        if mb > 1e-9:
            rel.append(wasserstein_distance(a[:, j], b[:, j]) / mb)
    if not rel:
        raise KinesicsError("the real motion does not move: no speed distribution to compare")
    rel_a = np.asarray(rel)
    return {"relative_w1": float(rel_a.mean()), "relative_w1_max": float(rel_a.max()),
            "speed_ratio": float(a.mean() / max(b.mean(), 1e-12))}


def jerk(motion: Motion | Sequence[Motion]) -> float:
    """Mean magnitude of the third time derivative of the joint positions, units/s^3.

    Global joint positions (forward kinematics), finite differences at the motion's fps,
    averaged over frames and joints (and over all frames of a sequence of motions, without
    differencing across their boundaries).
    """
    motions = [motion] if isinstance(motion, Motion) else list(motion)
    total, count = 0.0, 0
    for m in motions:
        if m.n_frames < 4:
            continue
        d3 = np.diff(m.global_positions(), n=3, axis=0) * m.fps ** 3
        mag = np.linalg.norm(d3, axis=2)
        total += float(mag.sum())
        count += mag.size
    if count == 0:
        raise KinesicsError("jerk needs a motion of at least 4 frames")
    return total / count


def rotation_change_p999(motions: Sequence[Motion]) -> float:
    """99.9th percentile, degrees, of every joint's per-frame rotation change in ``motions``."""
    steps = [rotation_steps(m).ravel() for m in motions if m.n_frames > 1]
    if not steps:
        raise KinesicsError("no motion with two frames to measure rotation changes on")
    return float(np.degrees(np.quantile(np.concatenate(steps), 0.999)))


def transition_jump(motion: Motion, starts: np.ndarray, blend_frames: int) -> float:
    """Largest per-frame rotation change of any joint around transitions, degrees.

    Parameters
    ----------
    motion : Motion
        The generated motion.
    starts : ndarray of int, shape (K,)
        Frames where a transition's blend starts.
    blend_frames : int
        Frames of a blend; the steps from ``start - 1`` to ``start + blend_frames`` count.

    Returns
    -------
    float
        Degrees; 0 when there is no transition.
    """
    steps = rotation_steps(motion).max(axis=1)  # (F-1,)
    starts = np.asarray(starts, dtype=np.int64).ravel()
    if not len(starts) or not len(steps):
        return 0.0
    k = max(int(blend_frames), 1)
    lo = np.clip(starts - 1, 0, len(steps))
    hi = np.clip(starts + k, 0, len(steps))
    mask = np.zeros(len(steps) + 1, dtype=np.int64)
    np.add.at(mask, lo, 1)
    np.add.at(mask, hi, -1)
    inside = np.cumsum(mask)[:-1] > 0
    return float(np.degrees(steps[inside].max())) if inside.any() else 0.0


def _ints(x: np.ndarray, what: str) -> np.ndarray:
    a = np.asarray(x)
    if a.ndim != 1:
        raise KinesicsError(f"{what} must be 1-D, got shape {a.shape}")
    if a.size and (not np.issubdtype(a.dtype, np.integer) or a.min() < 0):
        raise KinesicsError(f"{what} must hold non-negative integer labels")
    return a.astype(np.int64)
