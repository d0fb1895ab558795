"""Brief head gestures (nods): found in the listener's own motion, learned from voice cues.

A whole-body motion code does not see a nod (a head movement of half a second), and a graph
choice made once a clip cannot time one. So nods get a path of their own, beyond the paper:

1. :func:`find_nods`: nods in a capture's motion: peaks of the head's pitch relative to the
   upper torso after a white top-hat (a brief downward excursion from a slowly varying
   baseline), above a threshold relative to the take's own head movement.
2. :class:`GestureLibrary`: the listener's recorded nods as *additive* clips: per frame and per
   neck/head joint, ``delta = ref^-1 q`` where ``ref`` runs from the joint's rotation at the
   nod's onset to the one at its end (slerp), so a clip starts and ends at the identity and
   carries the nod alone. It is played on top of any motion: ``q = q_base delta``.
3. :class:`NodTrigger`: when to nod, from the voice features the model sees (causal): a
   balanced decision tree over the feature columns predicts "a nod starts about now"; it fires
   where its probability rises to a threshold chosen on the training takes for the best nod
   F1 (within +-0.5 s; once per cue, however long the cue lasts), a learned delay later (the
   features move in 0.25 s steps, so the first frame over the threshold comes early), and
   not within a refractory time of the last nod.
   Backchannel studies find such cues in a pause after a pitch fall, the end of a voiced run
   or a loudness drop; the tree chooses among whatever columns it is given.
   :class:`GestureTriggers` fits one per gesture kind, its columns (a family of brief cues,
   all of them, or every column) and its depth chosen by how well it times that kind on
   takes it was not fitted on (the simplest within one standard error of the best): a cue as
   simple as "speech just got loud" is learned best by a shallow tree, a pause after a fall
   in quick speech by a deeper one that may need a slower column.

Everything is stored as plain arrays (no pickle): the tree as its node arrays, evaluated by
:func:`tree_predict`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kinesics.errors import KinesicsError, NotFittedError
from kinesics.motion import quat
from kinesics.motion.body import find_body_map, head_angles, head_pitch, tophat
from kinesics.motion.motion import Motion

__all__ = ["GESTURE_KINDS", "TRIGGER_DEPTHS", "GestureLibrary", "GestureTriggers", "NodTrigger",
           "chance_f1", "find_gestures", "find_nods", "gesture_signals", "held_out_f1",
           "nod_onsets_f1", "rising", "tree_predict"]

_DEG = np.pi / 180.0


#: The kinds of brief head gesture, in the order their codes are stored: a down-nod (the face
#: dips), a chin lift (the face tips up), a shake (the head turns and back), a tilt (the head
#: tips towards a shoulder). Which way is which comes from the rig's forward kinematics
#: (:func:`kinesics.motion.body.head_angles`), never from an assumed joint axis.
GESTURE_KINDS = ("nod", "lift", "shake", "tilt")


def _noise_level(sig: np.ndarray, fps: float, min_peak: float, min_separation_s: float,
                 max_length_s: float) -> float:
    """The 75th percentile of an excursion signal over the frames outside its candidate
    gestures (every peak of at least ``min_peak`` with ``max_length_s / 4`` either side).

    A listener who gestures every second spends most frames inside gestures; the take-wide
    percentile is then a gesture's height and nothing passes it. The frames between the
    candidates are the listener's own idle head movement. When the candidates cover nearly
    the whole take (under 20 % left) the take's 25th percentile stands in."""
    from scipy.signal import find_peaks  # scipy.signal costs 0.6 s to import: on use

    peaks, _ = find_peaks(sig, height=min_peak,
                          distance=max(1, int(round(min_separation_s * fps))))
    if not len(peaks):
        return float(np.percentile(sig, 75))
    half = max(1, int(round(0.25 * max_length_s * fps)))
    mark = np.zeros(len(sig) + 1, dtype=np.int64)
    np.add.at(mark, np.maximum(peaks - half, 0), 1)
    np.add.at(mark, np.minimum(peaks + half + 1, len(sig)), -1)
    free = np.cumsum(mark[:-1]) == 0
    if free.mean() < 0.2:
        return float(np.percentile(sig, 25))
    return float(np.percentile(sig[free], 75))


def _excursions(sig: np.ndarray, fps: float, *, min_peak_rad: float, noise_factor: float,
                min_separation_s: float, max_length_s: float) -> np.ndarray:
    """Brief excursions ``(K, 3)`` int frames ``(onset, peak, end)`` of a signal >= 0 (a
    top-hat): peaks of at least ``max(min_peak_rad, noise_factor * noise)``
    (:func:`_noise_level`), at least ``min_separation_s`` apart (the higher kept). The
    onset is the last frame before the peak where the signal is at most 10 % of the peak
    (searched at most ``max_length_s / 2`` back); the end the first such frame after the last
    rise above 30 % of the peak within ``max_length_s`` of the onset (a double nod, or a
    shake's swing back, is one gesture), and never past the lowest point before the next
    peak (a listener who nods every second makes one gesture a second)."""
    from scipy.signal import find_peaks  # scipy.signal costs 0.6 s to import: on use

    if sig.size < 3:
        return np.zeros((0, 3), dtype=np.int64)
    noise = _noise_level(sig, fps, float(min_peak_rad), min_separation_s, max_length_s)
    height = max(float(min_peak_rad), float(noise_factor) * noise)
    peaks, _ = find_peaks(sig, height=height,
                          distance=max(1, int(round(min_separation_s * fps))))
    half = max(2, int(round(0.5 * max_length_s * fps)))
    out: list[tuple[int, int, int]] = []
    for i, p in enumerate(peaks):  # one short search each side per gesture
        lo = max(0, p - half)
        below = np.flatnonzero(sig[lo:p + 1] <= 0.1 * sig[p])
        a = lo + (int(below[-1]) if len(below) else int(np.argmin(sig[lo:p + 1])))
        hi = min(len(sig), a + int(round(max_length_s * fps)) + 1)
        if i + 1 < len(peaks):  # never into the next one: end by the dip before it
            hi = min(hi, p + int(np.argmin(sig[p:peaks[i + 1]])) + 1)
        high = np.flatnonzero(sig[p:hi] > 0.3 * sig[p])
        last = p + (int(high[-1]) if len(high) else 0)
        after = np.flatnonzero(sig[last:hi] <= 0.1 * sig[p])
        b = last + (int(after[0]) if len(after) else int(np.argmin(sig[last:hi])))
        if b - a >= 3 and (not out or a > out[-1][2]):
            out.append((a, int(p), b))
    return np.array(out, dtype=np.int64).reshape(-1, 3)


def gesture_signals(motion: Motion, window_s: float = 1.0) -> np.ndarray:
    """Excursion signals of the four gesture kinds (:data:`GESTURE_KINDS`), radians >= 0,
    shape ``(F, 4)``: white top-hats (:func:`kinesics.motion.body.tophat`) over ``window_s``
    of the head's pitch (down-nod), of minus the pitch (chin lift), of the yaw both ways (the
    larger sign's top-hat, closed over 0.5 s so that the swing through the middle stays one
    gesture, capped by the geometric mean of both signs' largest over 0.5 s: a shake swings
    to both sides, a glance to one) and of the roll either way (the larger sign: a tilt may
    go to either shoulder), all relative to the upper torso
    (:func:`kinesics.motion.body.head_angles`).
    A slow change (a posture, a glance held for seconds) leaves nothing."""
    from scipy.ndimage import grey_closing, maximum_filter1d

    ang = head_angles(motion)
    fps = motion.fps
    out = np.empty((len(ang), len(GESTURE_KINDS)))
    out[:, 0] = tophat(ang[:, 0], fps, window_s)
    out[:, 1] = tophat(-ang[:, 0], fps, window_s)
    # a shake swings both ways within about half a second (a glance goes one way and back)
    w = max(3, int(round(0.5 * fps)) | 1)
    left, right = (tophat(sgn * ang[:, 1], fps, window_s) for sgn in (1.0, -1.0))
    both = np.sqrt(maximum_filter1d(left, w, mode="nearest")
                   * maximum_filter1d(right, w, mode="nearest"))
    swing = grey_closing(np.maximum(left, right), size=w, mode="nearest")  # one gesture
    out[:, 2] = np.minimum(swing, both)
    out[:, 3] = np.maximum(tophat(ang[:, 2], fps, window_s), tophat(-ang[:, 2], fps, window_s))
    return out


def find_gestures(motion: Motion, *, min_peak_rad: float = 4.0 * _DEG, noise_factor: float = 4.0,
                  min_separation_s: float = 0.8, window_s: float = 1.0,
                  max_length_s: float = 1.2) -> dict[str, np.ndarray]:
    """Every brief head gesture in a motion, by kind: ``{kind: (K, 3) int frames (onset,
    peak, end)}`` for each of :data:`GESTURE_KINDS` (empty arrays for kinds not found).

    No direction is assumed: each kind's excursion signal (:func:`gesture_signals`) is
    searched alike (:func:`_excursions`, its threshold relative to that signal's own idle
    level), and where excursions of several kinds overlap in time (a nod also rolls the head
    a little) they are one gesture, of the kind whose peak stands highest above its own
    threshold.
    """
    sig = gesture_signals(motion, window_s)
    fps = motion.fps
    events = []  # (onset, peak, end, kind, score)
    for k in range(sig.shape[1]):
        s = sig[:, k]
        if s.size < 3:
            continue
        noise = _noise_level(s, fps, float(min_peak_rad), min_separation_s, max_length_s)
        height = max(float(min_peak_rad), float(noise_factor) * noise)
        for a, p, b in _excursions(s, fps, min_peak_rad=min_peak_rad,
                                   noise_factor=noise_factor,
                                   min_separation_s=min_separation_s,
                                   max_length_s=max_length_s):
            events.append((int(a), int(p), int(b), k, float(s[p]) / height))
    events.sort(key=lambda e: -e[4])  # strongest first; an overlapping weaker one is dropped
    kept: list[tuple[int, int, int, int, float]] = []
    for e in events:
        if all(e[2] < o[0] or e[0] > o[2] for o in kept):
            kept.append(e)
    out = {}
    for k, name in enumerate(GESTURE_KINDS):
        rows = sorted((a, p, b) for a, p, b, kk, _ in kept if kk == k)
        out[name] = np.array(rows, dtype=np.int64).reshape(-1, 3)
    return out


def find_nods(motion: Motion, *, min_peak_rad: float = 4.0 * _DEG, noise_factor: float = 4.0,
              min_separation_s: float = 0.8, window_s: float = 1.0,
              max_length_s: float = 1.2) -> np.ndarray:
    """Down-nods in a motion: ``(K, 3)`` int frames ``(onset, peak, end)``.

    A nod is a peak of the top-hat of the head pitch (relative to the upper torso, positive
    looking down) of at least ``max(min_peak_rad, noise_factor * noise)``, where ``noise`` is
    the 75th percentile of that signal over the frames between candidate nods
    (:func:`_noise_level`: the listener's own idle head movement, also when it nods every
    second); peaks closer than ``min_separation_s`` count as one (the higher); onset and end
    as in :func:`_excursions` (a double nod is one gesture). Other kinds of gesture:
    :func:`find_gestures`.
    """
    sig = tophat(head_pitch(motion), motion.fps, window_s)
    return _excursions(sig, motion.fps, min_peak_rad=min_peak_rad, noise_factor=noise_factor,
                       min_separation_s=min_separation_s, max_length_s=max_length_s)


#: A gesture whose frame-to-frame roughness (:func:`_roughness`) is more than this many
#: times the median of the listener's gestures is broken capture: it is not made a clip
#: (and stays in the motion the graph is built from).
ROUGH_FACTOR = 5.0


def _roughness(rotations: np.ndarray) -> float:
    """Median over frames of how much the joints' rotation step changes from one frame to the
    next (radians per frame, mean over joints) of ``rotations`` ``(L, G, 4)``: near 0 for a
    smooth move however fast, large for frame-to-frame shaking; 0 below three frames."""
    q = np.asarray(rotations, dtype=float)
    if q.shape[0] < 3:
        return 0.0
    a, b = q[:-1], q[1:]
    b = np.where((np.sum(a * b, axis=-1) < 0)[..., None], -b, b)  # the nearer sign
    step = quat.to_rotvec(quat.mul(quat.conj(a), b))  # (L-1, G, 3)
    return float(np.median(np.linalg.norm(np.diff(step, axis=0), axis=-1).mean(axis=1)))


@dataclass(frozen=True, eq=False)
class GestureLibrary:
    """Recorded gestures as additive clips on a few joints.

    Attributes
    ----------
    joints : ndarray of int, shape (G,)
        The joints the clips move (neck and head).
    clips : ndarray, shape (n, L, G, 4)
        Delta rotations (identity-padded after each clip's length).
    lengths : ndarray of int, shape (n,)
        Frames of each clip.
    kinds : ndarray of int, shape (n,), optional
        Each clip's kind, an index into :data:`GESTURE_KINDS` (default: every clip a nod).
    """

    joints: np.ndarray
    clips: np.ndarray
    lengths: np.ndarray
    kinds: np.ndarray | None = None

    def __post_init__(self) -> None:
        j = np.asarray(self.joints, dtype=np.int64).reshape(-1)
        c = np.asarray(self.clips, dtype=float)
        n = np.asarray(self.lengths, dtype=np.int64).reshape(-1)
        k = (np.zeros(n.size, dtype=np.int64) if self.kinds is None
             else np.asarray(self.kinds, dtype=np.int64).reshape(-1))
        if c.ndim != 4 or c.shape[2] != j.size or c.shape[3] != 4 or c.shape[0] != n.size:
            raise KinesicsError(f"gesture clips must have shape (n, L, {j.size}, 4) for "
                                f"{n.size} lengths, got {c.shape}")
        if n.size and (n.min() < 1 or n.max() > c.shape[1]):
            raise KinesicsError("gesture clip lengths outside 1..clip frames")
        if k.size != n.size or (k.size and (k.min() < 0 or k.max() >= len(GESTURE_KINDS))):
            raise KinesicsError(f"gesture kinds must be {n.size} codes in "
                                f"0..{len(GESTURE_KINDS) - 1} ({', '.join(GESTURE_KINDS)})")
        if not np.all(np.isfinite(c)):
            raise KinesicsError("gesture clips hold NaN or infinity")
        for name, arr in (("joints", j), ("clips", c), ("lengths", n), ("kinds", k)):
            arr = arr.view()
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @property
    def n_gestures(self) -> int:
        return int(self.lengths.size)

    def of_kind(self, kind: str) -> np.ndarray:
        """Indices of the clips of one kind (a name in :data:`GESTURE_KINDS`)."""
        return np.flatnonzero(self.kinds == GESTURE_KINDS.index(kind))

    def counts(self) -> dict[str, int]:
        """Clips per kind, for the kinds present."""
        return {name: int(np.sum(self.kinds == i)) for i, name in enumerate(GESTURE_KINDS)
                if np.any(self.kinds == i)}

    @classmethod
    def from_motions(cls, motions: Sequence[Motion],
                     gestures: Sequence[np.ndarray | dict[str, np.ndarray]],
                     max_clips: int = 48, seed: int = 0
                     ) -> tuple[GestureLibrary, list[Motion]]:
        """Cut every gesture ``(onset, peak, end)`` of each motion into an additive clip on the
        neck and head joints (:func:`find_body_map`); keep at most ``max_clips`` of each kind
        (a seeded random subset).

        Parameters
        ----------
        motions : sequence of Motion
        gestures : sequence
            Per motion, either a ``(K, 3)`` array of nods or a dict ``kind -> (K, 3)`` as
            :func:`find_gestures` gives it.

        Returns
        -------
        library : GestureLibrary
        cleaned : list of Motion
            The motions with their gestures taken out (each gesture frame's neck and head
            rotations replaced by the slerp from onset to end), for the motion graph: the
            graph then carries posture and idle motion, and gestures come from the layer alone.
        """
        if not motions:
            raise KinesicsError("no motion to cut gestures from")
        bm = find_body_map(motions[0].skeleton)
        joints = np.array(tuple(bm.neck) + (bm.head,), dtype=np.int64)
        cuts: dict[int, list[np.ndarray]] = {}
        cleaned = []
        spans = [(i, GESTURE_KINDS.index(name) if name in GESTURE_KINDS else -1, name, int(a),
                  int(b))
                 for i, g in enumerate(gestures)
                 for name, rows in (g if isinstance(g, dict) else {"nod": g}).items()
                 for a, _, b in np.asarray(rows, dtype=np.int64).reshape(-1, 3)]
        unknown = sorted({name for _, k, name, _, _ in spans if k < 0})
        if unknown:
            raise KinesicsError(f"unknown gesture kind {unknown[0]!r}; known: "
                                f"{', '.join(GESTURE_KINDS)}")
        rough = [_roughness(motions[i].rotations[a:b + 1][:, joints]) for i, _, _, a, b in spans]
        # a clip that shakes from frame to frame far more than the listener's gestures do is
        # broken capture, not a gesture: played again and again it would shake the head
        # (measured: clips cut from planted jerky stretches had 5x the jerk of the others)
        usual = float(np.median(rough)) if rough else 0.0
        broken = {j for j, x in enumerate(rough) if x > ROUGH_FACTOR * usual}
        for i, m in enumerate(motions):
            r = np.array(m.rotations)
            for j, (mi, kind, _, a, b) in enumerate(spans):
                if mi != i or j in broken:
                    continue
                seg = r[a:b + 1][:, joints]  # (L, G, 4)
                s = np.linspace(0.0, 1.0, seg.shape[0])[:, None]
                ref = quat.slerp(np.broadcast_to(seg[0], seg.shape),
                                 np.broadcast_to(seg[-1], seg.shape), s)
                cuts.setdefault(kind, []).append(quat.normalize(quat.mul(quat.conj(ref), seg)))
                r[a:b + 1, joints] = ref
            cleaned.append(Motion(m.skeleton, m.translations, r, m.fps))
        if not cuts:
            return (cls(joints, np.zeros((0, 1, joints.size, 4)), np.zeros(0, dtype=np.int64),
                        np.zeros(0, dtype=np.int64)), cleaned)
        rng = np.random.default_rng(seed)
        flat, kinds = [], []
        for kind in sorted(cuts):
            c = cuts[kind]
            if len(c) > max_clips:
                keep = np.sort(rng.choice(len(c), max_clips, replace=False))
                c = [c[i] for i in keep]
            flat += c
            kinds += [kind] * len(c)
        L = max(c.shape[0] for c in flat)
        clips = np.zeros((len(flat), L, joints.size, 4))
        clips[..., 0] = 1.0
        for i, c in enumerate(flat):
            clips[i, :c.shape[0]] = c
        return (cls(joints, clips, np.array([c.shape[0] for c in flat], dtype=np.int64),
                    np.array(kinds, dtype=np.int64)), cleaned)

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"joints": np.asarray(self.joints), "clips": np.asarray(self.clips),
                "lengths": np.asarray(self.lengths), "kinds": np.asarray(self.kinds)}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> GestureLibrary:
        missing = [k for k in ("joints", "clips", "lengths") if k not in arrays]
        if missing:
            raise KinesicsError(f"gesture arrays are missing {', '.join(missing)}")
        return cls(arrays["joints"], arrays["clips"], arrays["lengths"], arrays.get("kinds"))


#: Rows up to which :func:`tree_predict` walks the tree row by row.
_FEW_ROWS = 16

#: A trigger fires only from this probability of its (class-balanced) tree, where 0.5 means
#: frames that hold gesture onsets as often as the takes do on average (unless no leaf
#: reaches it: then at its surest leaf). A lower threshold can win the training takes' F1 by
#: entering a stretch that often begins with an onset, but such a leaf fires by chance on new
#: voices, and each firing blocks the real cue for the refractory time (measured: the demo's
#: anger listener, seed 2, fired from 0.22 and scored nod F1 0.52 on new speech, 0.60 with
#: this floor; exercise seed 1 0.79 -> 0.89). Not 0.5: a lasting cue that the tree splits on
#: a noisy column leaves a part of it just under 0.5, and the trigger then fired again inside
#: the one cue (tests/learn/test_gestures.py).
MIN_FIRE_PROBABILITY = 0.4


def tree_predict(tree: dict[str, np.ndarray], x: np.ndarray) -> np.ndarray:
    """Probability of the positive class of a fitted decision tree stored as arrays.

    Parameters
    ----------
    tree : dict
        ``left``, ``right`` (child node ids, -1 at leaves), ``feature``, ``threshold`` (split:
        go left when ``x[feature] <= threshold``), ``value`` (leaf probability of class 1).
    x : ndarray, shape (T, D)

    Returns
    -------
    ndarray, shape (T,)
    """
    x = np.asarray(x, dtype=float)
    left, right = tree["left"], tree["right"]
    feat, thr = tree["feature"], tree["threshold"]
    if len(x) <= _FEW_ROWS:  # a live block: a walk per row costs less than numpy's passes
        found = []
        for row in x.tolist():
            k = 0
            while left[k] >= 0:
                k = int(left[k] if row[feat[k]] <= thr[k] else right[k])
            found.append(k)
        return np.asarray(tree["value"])[np.asarray(found, dtype=np.int64)]
    node = np.zeros(len(x), dtype=np.int64)
    for _ in range(int(tree.get("depth", 64)) + 1):  # every sample descends one level a pass
        inner = left[node] >= 0
        if not inner.any():
            break
        n = node[inner]
        go_left = x[np.flatnonzero(inner), feat[n]] <= thr[n]
        node[inner] = np.where(go_left, left[n], right[n])
    return np.asarray(tree["value"])[node]


def nod_onsets_f1(detected: np.ndarray, truth: np.ndarray, margin_s: float = 0.5) -> float:
    """F1 of onset times matched one-to-one within ``margin_s`` (greedy, closest first)."""
    d = np.sort(np.asarray(detected, dtype=float))
    g = np.sort(np.asarray(truth, dtype=float))
    if not len(d) and not len(g):
        return 1.0
    if not len(d) or not len(g):
        return 0.0
    diff = np.abs(d[:, None] - g[None, :])
    order = np.argsort(diff, axis=None)
    used_d = np.zeros(len(d), bool)
    used_g = np.zeros(len(g), bool)
    n = 0
    for flat in order[:np.count_nonzero(diff <= margin_s)]:
        i, j = divmod(int(flat), len(g))
        if not used_d[i] and not used_g[j]:
            used_d[i] = used_g[j] = True
            n += 1
    p, r = n / len(d), n / len(g)
    return 2 * p * r / (p + r) if p + r else 0.0


def rising(mask: np.ndarray, before: bool = False) -> np.ndarray:
    """Where a bool mask ``(T,)`` turns on: ``mask[t]`` and not ``mask[t - 1]`` (``before``:
    the mask's value just before frame 0)."""
    m = np.asarray(mask, dtype=bool)
    return m & ~np.r_[bool(before), m[:-1]]


def _fire(prob: np.ndarray, threshold: float, refractory: int, last: int = -10**9,
          onsets: bool = True) -> tuple[np.ndarray, int]:
    """Frames where the trigger fires: where ``prob`` reaches ``threshold`` (with ``onsets``,
    only where it rises to it from below: a cue that lasts is one cue), at least
    ``refractory`` frames after the previous firing (``last``: the frame of the one before
    these frames, counted in the same frame numbers). Sequential by nature, O(T)."""
    out = []
    above = prob >= threshold
    cand = np.flatnonzero(rising(above) if onsets else above)
    for t in cand:  # candidates only: a handful per second at most
        if t - last >= refractory:
            out.append(int(t))
            last = int(t)
    return np.array(out, dtype=np.int64), last


class NodTrigger:
    """When to nod, from voice features (module notes).

    Parameters
    ----------
    tolerance_s : float
        Frames within this of a nod onset are the positive class.
    max_depth : int
        Depth of the decision tree.
    min_leaf_s : float
        Smallest leaf, seconds of frames (regularises the tree).
    seed : int
    late_s : float
        Frames up to this much after ``tolerance_s`` past an onset are positive too: the
        features describe the voice 0.05-0.30 s late
        (:func:`kinesics.audio.describe_latency`), so a cue the listener answered quickly
        may first show in them after the gesture began (measured
        on head shakes 0.4 s after loud speech, which start to show 0.2 s before that:
        held-out trigger F1 0.41 -> 0.67 on one capture with 0.2 s).

    Attributes
    ----------
    tree_ : dict of ndarray
        The tree as arrays (:func:`tree_predict`).
    threshold_ : float or None
        Probability at which it fires; ``None`` when it never fires (no nod in the training
        takes, or no threshold that finds one): a state of its own, saved as ``never_fires``.
    fires_ : bool
        Whether it can fire at all (``threshold_ is not None``).
    refractory_frames_ : int
        Least frames between two nods.
    onsets_ : bool
        Whether it fires only where the probability *rises* to the threshold (a cue that
        lasts, such as a stretch of loud speech, is answered once, not again after every
        refractory time; measured on the trigger alone over four captures each, held-out
        F1: head shakes 0.58 -> 0.60, chin lifts 0.84 -> 0.88, nods 0.74 -> 0.79 and 0.87
        -> 0.89). False in model files written before it: they fire as they were fitted.
    delay_frames_ : int
        Frames from the first frame whose probability reaches the threshold to the nod's
        start: the median lag of the training onsets behind those frames, at most
        :attr:`MAX_DELAY_S` (0 in model files written before it).
    train_f1_ : float
        Nod F1 (+-0.5 s) of the fitted trigger on its training takes.
    held_out_f1_ : float
        Nod F1 (+-0.5 s) of triggers of the same settings fitted on all training takes but
        one and fired on that one, matches pooled over the takes (set by
        :meth:`GestureTriggers.fit`; NaN when not measured).
    """

    #: Longest delay :meth:`fit` learns (seconds; also the window a fired frame is matched
    #: to an onset in when it is learned).
    MAX_DELAY_S = 0.5

    def __init__(self, tolerance_s: float = 0.1, max_depth: int = 5, min_leaf_s: float = 1.0,
                 seed: int = 0, late_s: float = 0.2):
        self.tolerance_s = tolerance_s
        self.late_s = late_s
        self.max_depth = max_depth
        self.min_leaf_s = min_leaf_s
        self.seed = seed

    def fit(self, features: Sequence[np.ndarray], onsets: Sequence[np.ndarray], fps: float,
            columns: Sequence[int] | None = None) -> NodTrigger:
        """Learn from takes: ``features[k]`` ``(T_k, D)`` and the nod onset frames found in
        take ``k``'s motion. ``columns``: the feature columns the tree may split on (default
        all); the fitted tree still indexes full rows of ``D`` columns."""
        from sklearn.tree import DecisionTreeClassifier

        if not features:
            raise KinesicsError("no takes to learn nod timing from")
        d = np.asarray(features[0]).shape[1] if np.ndim(features[0]) == 2 else 0
        cols = (np.arange(d, dtype=np.int64) if columns is None or not len(columns)
                else np.asarray(columns, dtype=np.int64).reshape(-1))
        if cols.size and (cols.min() < 0 or cols.max() >= d):
            raise KinesicsError(f"trigger columns must lie in 0..{d - 1}, got {cols.tolist()}")
        tol = max(0, int(round(self.tolerance_s * fps)))
        late = max(0, int(round(self.late_s * fps)))
        ys = []
        for x, on in zip(features, onsets, strict=True):
            y = np.zeros(len(x), dtype=np.int64)
            for o in np.asarray(on, dtype=np.int64):
                y[max(0, o - tol):o + tol + late + 1] = 1
            ys.append(y)
        X = np.concatenate(features)
        Y = np.concatenate(ys)
        all_on = [np.asarray(o) for o in onsets]
        gaps = np.concatenate([np.diff(np.sort(o)) for o in all_on if len(o) > 1] or
                              [np.zeros(0)])
        self.refractory_frames_ = int(max(round(0.8 * fps),
                                          np.percentile(gaps, 5) if len(gaps) else 0))
        self.fps_ = float(fps)
        self.delay_frames_ = 0
        self.onsets_ = True
        self.held_out_f1_, self.columns_name_ = float("nan"), "given"
        if Y.sum() == 0 or Y.sum() == len(Y):
            self.tree_ = {"left": np.array([-1]), "right": np.array([-1]),
                          "feature": np.array([0]), "threshold": np.array([0.0]),
                          "value": np.array([float(Y.mean())]), "depth": np.array(0)}
            self.threshold_ = None  # never fires
            self.train_f1_ = float("nan")
            return self
        clf = DecisionTreeClassifier(max_depth=self.max_depth, class_weight="balanced",
                                     min_samples_leaf=max(1, int(round(self.min_leaf_s * fps))),
                                     random_state=self.seed).fit(X[:, cols], Y)
        t = clf.tree_
        counts = t.value[:, 0, :]  # weighted class counts (or fractions) per node
        prob = counts[:, 1] / np.maximum(counts.sum(axis=1), 1e-300)
        self.tree_ = {"left": t.children_left.astype(np.int64),
                      "right": t.children_right.astype(np.int64),
                      "feature": cols[np.maximum(t.feature, 0)].astype(np.int64),
                      "threshold": t.threshold.astype(float), "value": prob.astype(float),
                      "depth": np.array(int(clf.get_depth()))}
        probs = [tree_predict(self.tree_, x) for x in features]
        self.train_f1_, self.threshold_ = self._choose_threshold(probs, all_on, fps)
        if self.threshold_ is not None:
            self.delay_frames_ = self._learn_delay(probs, all_on, fps)
            self.train_f1_ = self._pooled_f1(probs, all_on, self.threshold_, fps)
        return self

    def _learn_delay(self, probs, onsets, fps) -> int:
        """Frames from the first frame over the threshold to the gesture onsets it matches
        (within :attr:`MAX_DELAY_S`), their median over the training takes, clipped to
        ``0 .. MAX_DELAY_S``.

        The voice features move in steps (a 0.25 s hop, with 0.05-0.30 s of latency), so the
        tree's probability is constant over a step and its first frame over the threshold is
        systematically earlier than the onsets it learned from (measured: a head-shake trigger
        fired 0.37 s before the scripted onsets, median, and scored as out of time)."""
        cap = int(round(self.MAX_DELAY_S * fps))
        offs = []
        for p, on in zip(probs, onsets, strict=True):
            fired, _ = _fire(p, self.threshold_, self.refractory_frames_,
                             onsets=self.onsets_)
            on = np.asarray(on, dtype=np.int64)
            if not len(fired) or not len(on):
                continue
            d = on[None, :] - fired[:, None]
            near = d[np.arange(len(fired)), np.abs(d).argmin(axis=1)]
            offs.append(near[np.abs(near) <= cap])
        offs = np.concatenate(offs) if offs else np.zeros(0)
        return int(np.clip(round(float(np.median(offs))), 0, cap)) if len(offs) else 0

    def _choose_threshold(self, probs, onsets, fps) -> tuple[float, float | None]:
        """``(F1, threshold)``: the firing threshold with the best pooled F1 over the
        training takes' probabilities ``probs``, among those of at least
        :data:`MIN_FIRE_PROBABILITY` (the largest when none is); ``(nan, None)`` when no
        frame has a probability above 0."""
        cands = np.unique(np.concatenate(probs))
        cands = cands[cands > 0]
        if np.any(cands >= MIN_FIRE_PROBABILITY):
            cands = cands[cands >= MIN_FIRE_PROBABILITY]
        else:
            cands = cands[-1:]
        best: tuple[float, float | None] = (float("nan"), None)
        for c in cands:
            f1 = self._pooled_f1(probs, onsets, float(c), fps)
            if best[1] is None or f1 > best[0] + 1e-12:
                best = (f1, float(c))
        return best

    def _pooled_f1(self, probs, onsets, threshold, fps) -> float:
        tp = nd = nt = 0.0
        delay = getattr(self, "delay_frames_", 0)
        for p, on in zip(probs, onsets, strict=True):
            fired, _ = _fire(p, threshold, self.refractory_frames_, onsets=self.onsets_)
            fired = fired + delay
            fired = fired[fired < len(p)]
            d, g = fired / fps, np.asarray(on, dtype=float) / fps
            f1 = nod_onsets_f1(d, g)
            # pool by counts: F1 * (n_d + n_g) / 2 = matches
            tp += f1 * (len(d) + len(g)) / 2
            nd += len(d)
            nt += len(g)
        return 2 * tp / (nd + nt) if nd + nt else 1.0

    def _check(self) -> None:
        if not hasattr(self, "tree_"):
            raise NotFittedError("this NodTrigger is not fitted: call fit() first")

    @property
    def fires_(self) -> bool:
        """Whether the trigger can fire at all."""
        self._check()
        return self.threshold_ is not None

    def probability(self, features: np.ndarray) -> np.ndarray:
        """Per-frame probability that a nod starts about now, shape ``(T,)``."""
        self._check()
        return tree_predict(self.tree_, features)

    def columns_read(self) -> np.ndarray:
        """The feature columns :meth:`probability` reads (its tree's splits), ascending."""
        self._check()
        t = self.tree_
        return np.unique(t["feature"][t["left"] >= 0]).astype(np.int64)

    def fire(self, features: np.ndarray, last: int = -10**9) -> tuple[np.ndarray, int]:
        """Frames (0-based within ``features``) where a nod starts, and the new ``last``
        (relative to the same frame numbers)."""
        if not self.fires_:
            return np.zeros(0, dtype=np.int64), last
        p = self.probability(features)
        d = self.delay_frames_
        if d:  # the mask shifted by the delay: frame t fires on the probability at t - d
            p = np.r_[np.zeros(min(d, len(p))), p[:len(p) - d]]
        return _fire(p, self.threshold_, self.refractory_frames_, last,
                     onsets=getattr(self, "onsets_", False))

    def to_arrays(self) -> dict[str, np.ndarray]:
        self._check()
        out = {f"tree_{k}": np.asarray(v) for k, v in self.tree_.items()}
        if self.threshold_ is None:
            out["never_fires"] = np.array(True)
        else:
            out["threshold"] = np.array(self.threshold_)
        out["refractory_frames"] = np.array(self.refractory_frames_)
        out["delay_frames"] = np.array(self.delay_frames_)
        out["onsets"] = np.array(bool(getattr(self, "onsets_", False)))
        out["fps"] = np.array(self.fps_)
        out["train_f1"] = np.array(self.train_f1_)
        out["held_out_f1"] = np.array(self.held_out_f1_)
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> NodTrigger:
        never = bool(np.asarray(arrays.get("never_fires", False)))
        need = ["tree_left", "tree_right", "tree_feature", "tree_threshold", "tree_value",
                "refractory_frames", "fps"] + ([] if never else ["threshold"])
        missing = [k for k in need if k not in arrays]
        if missing:
            raise KinesicsError(f"nod trigger arrays are missing {', '.join(missing)}")
        self = cls()
        self.tree_ = {k: np.asarray(arrays[f"tree_{k}"]) for k in
                      ("left", "right", "feature", "threshold", "value", "depth")
                      if f"tree_{k}" in arrays}
        n = len(self.tree_["left"])
        if any(len(np.atleast_1d(self.tree_[k])) != n
               for k in ("right", "feature", "threshold", "value")):
            raise KinesicsError("nod trigger tree arrays have inconsistent lengths")
        lr = np.concatenate([self.tree_["left"], self.tree_["right"]])
        if np.any((lr < -1) | (lr >= n)):
            raise KinesicsError("nod trigger tree points to missing nodes")
        self.threshold_ = None if never else float(arrays["threshold"])
        self.refractory_frames_ = int(arrays["refractory_frames"])
        self.delay_frames_ = int(arrays.get("delay_frames", 0))  # absent in older model files
        self.onsets_ = bool(np.asarray(arrays.get("onsets", False)))  # and this one too
        if self.delay_frames_ < 0:
            raise KinesicsError(f"nod trigger delay must be >= 0 frames, got "
                                f"{self.delay_frames_}")
        self.fps_ = float(arrays["fps"])
        self.train_f1_ = float(arrays.get("train_f1", np.nan))
        self.held_out_f1_ = float(arrays.get("held_out_f1", np.nan))  # absent in older model files
        return self


#: :func:`held_out_f1` holds out one take at a time up to this many takes, and beyond it
#: this many folds of takes (take ``i`` in fold ``i mod MAX_HELD_OUT_FOLDS``): a trigger is
#: chosen among 16 candidates per gesture kind, each fitted once per fold (measured: with
#: one fold per take, the 20-clip ReActIdle capture spent 144 s of its 183 s of training in
#: 1,284 tree fits).
MAX_HELD_OUT_FOLDS = 5


def held_out_f1(features: Sequence[np.ndarray], onsets: Sequence[np.ndarray], fps: float,
                columns: Sequence[int] | None = None, **settings) -> tuple[float, float]:
    """Gesture F1 (+-0.5 s) of :class:`NodTrigger` (``settings``: its parameters) fitted on
    all takes but one (or, with more than :data:`MAX_HELD_OUT_FOLDS` takes, all folds of
    takes but one) and fired on the takes held out, matches pooled over the takes, and the
    :func:`chance_f1` of random times at the rate it fired at; NaNs with fewer than two
    takes, or fewer than two that have a gesture (nothing to hold out)."""
    if len(features) != len(onsets):
        raise KinesicsError(f"{len(features)} feature takes but {len(onsets)} onset lists")
    if len(features) < 2 or sum(1 for o in onsets if len(o)) < 2:
        return float("nan"), float("nan")
    tp = nd = ng = 0.0
    n = len(features)
    fold = np.arange(n) % min(n, MAX_HELD_OUT_FOLDS)
    for k in range(int(fold.max()) + 1):
        rest = np.flatnonzero(fold != k)
        trig = NodTrigger(**settings).fit([features[j] for j in rest],
                                          [onsets[j] for j in rest], fps, columns=columns)
        for i in np.flatnonzero(fold == k):
            fired, _ = trig.fire(features[i])
            d, g = fired / fps, np.asarray(onsets[i], dtype=float) / fps
            tp += nod_onsets_f1(d, g) * (len(d) + len(g)) / 2  # F1 * (n_d + n_g) / 2 = matches
            nd += len(d)
            ng += len(g)
    seconds = sum(len(x) for x in features) / float(fps)
    return (2 * tp / (nd + ng) if nd + ng else float("nan"),
            chance_f1(ng / seconds, nd / seconds))


def chance_f1(rate_per_s: float, fired_per_s: float | None = None,
              margin_s: float = 0.5) -> float:
    """Expected :func:`nod_onsets_f1` of onsets fired at random times, ``fired_per_s``
    (default the gestures' own rate), against gestures at random times, ``rate_per_s``
    (Poisson): precision is the share of fired times within ``margin_s`` of a gesture,
    ``1 - exp(-2 margin rate)``, recall the same with the rates swapped."""
    rates = [rate_per_s, rate_per_s if fired_per_s is None else fired_per_s]
    if not all(np.isfinite(r) and r >= 0 for r in rates):
        raise KinesicsError(f"gesture rates must be finite non-negative numbers, got {rates}")
    p, r = (1.0 - np.exp(-2.0 * margin_s * x) for x in rates)
    return float(2 * p * r / (p + r)) if p + r > 0 else 0.0


def _share_se(p: float, n: int) -> float:
    """Standard error of a share ``p`` (an F1) measured over ``n`` gestures."""
    return float(np.sqrt(max(p * (1.0 - p), 0.0) / max(n, 1)))


def _simplest_good(ok: list[int], scores: list[float], cands: list[tuple[str, int]],
                   set_names: list[str], n: int, fallback: int) -> int:
    """The candidate :meth:`GestureTriggers.fit` takes: the shallowest tree (then the first
    column set) whose held-out F1 is within one standard error of the best one's (the
    standard error of a share over ``n`` gestures); ``fallback`` when none was measured.

    With a few dozen gestures the held-out F1 of one candidate varies by about 0.08 between
    splits of the same takes, so the best score is often a deeper tree's luck (measured on a
    head-shake listener: the best score picked trees of depth 4-5 in two folds of three that
    timed new voices at 0.59, this rule mostly depth 2 at 0.63, and the played gestures
    went from F1 0.49 to 0.56); the one-standard-error rule of CART keeps the simplest tree
    that is as good within that noise."""
    if not ok:
        return fallback
    best = max(scores[i] for i in ok)
    good = [i for i in ok if scores[i] >= best - _share_se(best, n) - 1e-12]
    return min(good, key=lambda i: (cands[i][1], set_names.index(cands[i][0]), i))


#: Tree depths :meth:`GestureTriggers.fit` chooses each kind's from.
TRIGGER_DEPTHS = (2, 3, 4, 5)


class GestureTriggers:
    """One :class:`NodTrigger` per kind of gesture the listener makes (its own voice cue
    each: a listener may nod at a pause after a pitch fall and shake its head at loud speech).

    Parameters
    ----------
    triggers : dict
        Kind name (:data:`GESTURE_KINDS`) -> fitted trigger.
    """

    def __init__(self, triggers: dict[str, NodTrigger]):
        unknown = [k for k in triggers if k not in GESTURE_KINDS]
        if unknown:
            raise KinesicsError(f"unknown gesture kind(s) {unknown}; known: "
                                f"{', '.join(GESTURE_KINDS)}")
        self.triggers = {k: triggers[k] for k in GESTURE_KINDS if k in triggers}
        self.untimed_: dict[str, float] = {}

    @classmethod
    def fit(cls, features: Sequence[np.ndarray], gestures: Sequence[dict[str, np.ndarray]],
            fps: float, seed: int = 0,
            columns: Sequence[int] | dict[str, Sequence[int] | None] | None = None,
            depths: Sequence[int] = TRIGGER_DEPTHS) -> GestureTriggers:
        """A trigger for every kind present in ``gestures`` (per take: kind -> ``(K, 3)``
        frames as :func:`find_gestures` gives them), each learned from that kind's onsets;
        with no gesture at all, one nod trigger that never fires.

        ``columns``: the feature columns a tree may split on: one set (None: all), or
        candidate sets by name (a model gives ``{"brief": ..., "all": None}``:
        :func:`kinesics.audio.brief_feature_names`). Each kind takes the shallowest tree
        depth (of ``depths``), then the first column set, whose :func:`held_out_f1` is within
        one standard error of the best candidate's (:func:`_simplest_good`); the first set and
        the deepest when nothing can be held out (fewer than two takes with that gesture).
        The trigger's ``held_out_f1_`` says how well it did, ``columns_name_`` which set it
        took.

        A kind its trigger does not time clearly better than random times would on takes left
        out (:func:`chance_f1` at the rate it fired there, plus two standard errors of a
        share over that many gestures: the best of several candidates beats chance by luck
        alone about half the time) is not the listener's answer to the voice but its idle
        motion: it gets no trigger, and :attr:`untimed_` gives its held-out F1."""
        depths = sorted({int(d) for d in depths})
        if not depths or depths[0] < 1:
            raise KinesicsError(f"trigger depths must be positive integers, got {depths}")
        sets = dict(columns) if isinstance(columns, dict) else {"given": columns}
        if not sets:
            raise KinesicsError("no candidate trigger column sets given")
        cands = [(name, d) for name in sets for d in depths]
        kinds = [k for k in GESTURE_KINDS if any(len(g.get(k, ())) for g in gestures)]
        kinds = kinds or ["nod"]  # none found: a nod trigger that never fires says so
        out, untimed = {}, {}
        for k in kinds:
            on = [np.asarray(g.get(k, np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)[:, 0]
                  for g in gestures]
            # the held-out F1 of each candidate, and of random times at the rate it fired at
            held = [held_out_f1(features, on, fps, sets[name], max_depth=d, seed=seed)
                    for name, d in cands]
            scores = [f for f, _ in held]
            ok = [i for i, f in enumerate(scores) if np.isfinite(f)]
            n_on = max(1, sum(len(o) for o in on))
            pick = _simplest_good(ok, scores, cands, list(sets), n_on, len(depths) - 1)
            name, depth = cands[pick]
            trig = NodTrigger(max_depth=depth, seed=seed).fit(features, on, fps,
                                                              columns=sets[name])
            trig.held_out_f1_, trig.columns_name_ = float(scores[pick]), name
            chance = held[pick][1]
            if (np.isfinite(trig.held_out_f1_)
                    and trig.held_out_f1_ <= chance + 2 * _share_se(chance, n_on)):
                untimed[k] = trig.held_out_f1_
                continue
            out[k] = trig
        if not out:  # nothing the voice times: a nod trigger that never fires says so
            out["nod"] = NodTrigger(seed=seed).fit(
                features, [np.zeros(0, dtype=np.int64) for _ in features], fps)
        self = cls(out)
        self.untimed_ = untimed
        return self

    @property
    def kinds(self) -> tuple[str, ...]:
        return tuple(self.triggers)

    @property
    def fires_(self) -> bool:
        """Whether any kind's trigger can fire."""
        return any(t.fires_ for t in self.triggers.values())

    def firing(self) -> dict[str, NodTrigger]:
        """The triggers that can fire, by kind."""
        return {k: t for k, t in self.triggers.items() if t.fires_}

    def columns_read(self) -> np.ndarray:
        """The feature columns the firing triggers read, ascending."""
        return np.unique(np.concatenate([np.zeros(0, dtype=np.int64)] + [
            t.columns_read() for t in self.firing().values()])).astype(np.int64)

    @property
    def refractory_frames_(self) -> int:
        """The least refractory time over the kinds that fire (frames)."""
        f = self.firing()
        return min((t.refractory_frames_ for t in f.values()), default=0)

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {f"{kind}.{k}": v for kind, t in self.triggers.items()
                for k, v in t.to_arrays().items()}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> GestureTriggers:
        """Inverse of :meth:`to_arrays`; arrays without a kind prefix (model format 1, nods
        only) are one nod trigger."""
        if arrays and not any("." in k for k in arrays):
            return cls({"nod": NodTrigger.from_arrays(arrays)})
        parts: dict[str, dict[str, np.ndarray]] = {}
        for key, v in arrays.items():
            kind, _, rest = key.partition(".")
            if kind not in GESTURE_KINDS or not rest:
                raise KinesicsError(f"gesture trigger array {key!r}: expected KIND.NAME with a "
                                    f"kind in {', '.join(GESTURE_KINDS)}")
            parts.setdefault(kind, {})[rest] = v
        return cls({k: NodTrigger.from_arrays(a) for k, a in parts.items()})
