"""The scripted listener's body: a built-in standing figure, idle motion, scripted behaviours.

Three things live here:

- :func:`standing_skeleton`: a plausible human figure (metres, Y up, facing +Z, 1.74 tall).
- :func:`idle_motion`: a standing listener on that figure: breathing, weight shifts with the feet
  planted (two-bone leg IK), head turns, occasional nods, lean-in / slump / neutral postures
  changing now and then, and arm fidgets.
- :class:`BehaviourSchedule` and :func:`realise`: the behaviour layer of a *scripted listener*
  (a capture whose correct response is known). A schedule says, per frame, the posture state and
  whether to fidget, and lists nod onset times; :func:`realise` turns it into motion, either on
  the procedural figure or layered on real idle motion of any skeleton. The measurement side
  (:func:`~kinesics.evaluation.measure.posture_signal`, ``detect_nods``, ...) reads posture and
  nods back from any motion without knowing how it was made; it lives in
  :mod:`kinesics.evaluation.measure`.

Every curve is built as an array over all frames (smooth noise from cubic B-splines over random
knots at fixed spacing in *seconds*, smooth steps, sums of smooth bumps), then converted with one
quaternion call per joint; nothing loops over frames. Random curves depend on the seed and the
duration, not on the frame rate, so the same seed at 30 and 60 fps gives the same movement.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from kinesics.errors import KinesicsError
from kinesics.motion import quat
from kinesics.motion.body import BodyMap, find_body_map
from kinesics.motion.motion import Motion
from kinesics.motion.skeleton import Skeleton

__all__ = [
    "STYLE_DEFAULTS",
    "BehaviourSchedule",
    "idle_motion",
    "realise",
    "standing_skeleton",
]

_DEG = np.pi / 180.0

#: Style parameters of :func:`idle_motion` and :func:`realise` and their defaults. Amplitude
#: scales are unit-free (1 = default, 0 = off); intervals are mean seconds between events
#: (0 = never); angles are degrees.
STYLE_DEFAULTS: dict[str, float] = {
    "breathing": 1.0,          # breathing amplitude scale
    "breath_hz": 0.25,         # breathing rate (Hz), jittered +-8% per seed
    "sway": 1.0,               # weight-shift amplitude scale
    "sway_interval_s": 7.0,    # mean time between weight shifts
    "head": 1.0,               # head-turn amplitude scale
    "glance_interval_s": 9.0,  # mean time between glances (larger head turns)
    "arms": 1.0,               # idle arm movement amplitude scale
    "nod_interval_s": 14.0,    # idle only: mean time between random nods (0 = none)
    "posture_interval_s": 15.0,  # idle only: mean time between random posture changes (0 = none)
    "fidget_interval_s": 18.0,   # idle only: mean time between fidget episodes (0 = none)
    "fidget": 1.0,             # fidget amplitude scale
    "transition_s": 0.75,      # posture transition time
    "lean_deg": 11.0,          # lean in: total forward pitch of the torso
    "slump_deg": 10.0,         # slump: backward pitch of the lower torso
    "nod_deg": 12.0,           # nod amplitude (head pitch down)
    "nod_s": 0.5,              # nod duration
    "double_nod_share": 0.3,   # share of nods that are double nods
    "loop_crossfade_s": 1.0,   # realise on a short base: cross-fade at the loop seam
}

_IDLE_ONLY = ("nod_interval_s", "posture_interval_s", "fidget_interval_s")

# ---------------------------------------------------------------------- the built-in skeleton

_SPINE_ORDER = ("Zrotation", "Xrotation", "Yrotation")
_ARM_ORDER = ("Yrotation", "Xrotation", "Zrotation")
_HAND_ORDER = ("Xrotation", "Yrotation", "Zrotation")
_LEFT_LEG = ("left_upleg", "left_leg", "left_foot")
_RIGHT_LEG = ("right_upleg", "right_leg", "right_foot")


def standing_skeleton() -> Skeleton:
    """The built-in standing figure.

    Metres, Y up, facing +Z, left = +X; 19 joints, 1.74 m from the soles (y = 0) to the top of
    the head, arms hanging at the sides in the rest pose. Joints: ``hips`` (root; channels
    X/Y/Z position + Z X Y rotation), ``spine``, ``chest``, ``neck``, ``head`` (Z X Y),
    ``left_/right_shoulder``, ``_arm``, ``_forearm`` (Y X Z), ``_hand`` (X Y Z),
    ``left_/right_upleg``, ``_leg``, ``_foot`` (Z X Y); End Sites on the head, hands and toes.

    Returns
    -------
    Skeleton
    """
    rows: list[tuple[str, int, tuple[float, float, float], tuple[str, ...]]] = [
        ("hips", -1, (0.0, 0.95, 0.0), ("Xposition", "Yposition", "Zposition") + _SPINE_ORDER),
        ("spine", 0, (0.0, 0.10, 0.0), _SPINE_ORDER),
        ("chest", 1, (0.0, 0.20, 0.0), _SPINE_ORDER),
        ("neck", 2, (0.0, 0.22, -0.01), _SPINE_ORDER),
        ("head", 3, (0.0, 0.10, 0.01), _SPINE_ORDER),
    ]
    ends: list[tuple[int, tuple[float, float, float]]] = [(4, (0.0, 0.17, 0.02))]
    for sign, side in ((1.0, "left"), (-1.0, "right")):
        s = len(rows)
        rows += [
            (f"{side}_shoulder", 2, (sign * 0.03, 0.17, 0.0), _ARM_ORDER),
            (f"{side}_arm", s, (sign * 0.15, 0.0, 0.0), _ARM_ORDER),
            (f"{side}_forearm", s + 1, (0.0, -0.29, 0.0), _ARM_ORDER),
            (f"{side}_hand", s + 2, (0.0, -0.26, 0.0), _HAND_ORDER),
        ]
        ends.append((s + 3, (0.0, -0.17, 0.0)))
    for sign, side in ((1.0, "left"), (-1.0, "right")):
        s = len(rows)
        rows += [
            (f"{side}_upleg", 0, (sign * 0.09, -0.05, 0.0), _SPINE_ORDER),
            (f"{side}_leg", s, (0.0, -0.42, 0.0), _SPINE_ORDER),
            (f"{side}_foot", s + 1, (0.0, -0.42, 0.0), _SPINE_ORDER),
        ]
        ends.append((s + 2, (0.0, -0.06, 0.14)))
    return Skeleton(
        names=tuple(r[0] for r in rows),
        parents=np.array([r[1] for r in rows]),
        offsets=np.array([r[2] for r in rows]),
        channels=tuple(r[3] for r in rows),
        end_site_parents=np.array([e[0] for e in ends]),
        end_site_offsets=np.array([e[1] for e in ends]),
        position_absolute=tuple([False] * len(rows)),
    )


# ---------------------------------------------------------------------- curve building blocks

def _check_seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or int(seed) < 0:
        raise KinesicsError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def _rng(seed: int, stream: int) -> np.random.Generator:
    """An independent generator per (seed, curve): adding a curve never changes the others."""
    return np.random.default_rng([seed, stream])


def _style(style: Mapping[str, Any]) -> dict[str, float]:
    unknown = sorted(set(style) - set(STYLE_DEFAULTS))
    if unknown:
        raise KinesicsError(
            f"unknown style parameter(s) {unknown}; valid ones are {sorted(STYLE_DEFAULTS)}")
    out = dict(STYLE_DEFAULTS)
    for k, v in style.items():
        try:
            fv = float(v)
        except (TypeError, ValueError):
            raise KinesicsError(f"style {k!r} must be a number, got {v!r}") from None
        if not np.isfinite(fv) or fv < 0:
            raise KinesicsError(f"style {k!r} must be a finite number >= 0, got {v!r}")
        out[k] = fv
    for k in ("breath_hz", "transition_s", "nod_s", "loop_crossfade_s"):
        if out[k] <= 0 and k != "loop_crossfade_s":
            raise KinesicsError(f"style {k!r} must be > 0, got {out[k]!r}")
    if out["double_nod_share"] > 1:
        raise KinesicsError(f"style 'double_nod_share' must be in [0, 1], got "
                            f"{out['double_nod_share']!r}")
    return out


def _noise(rng: np.random.Generator, t: np.ndarray, knot_s: float, duration: float) -> np.ndarray:
    """Smooth noise of unit standard deviation (about): a uniform cubic B-spline through
    independent normal knot values spaced ``knot_s`` seconds; C2-continuous in time."""
    n = int(np.ceil(duration / knot_s)) + 4
    c = rng.standard_normal(n)
    u = np.asarray(t) / knot_s
    i = np.clip(np.floor(u).astype(np.int64), 0, n - 4)
    f = u - i
    f2 = f * f
    f3 = f2 * f
    v = ((1 - f) ** 3 * c[i] + (3 * f3 - 6 * f2 + 4) * c[i + 1]
         + (-3 * f3 + 3 * f2 + 3 * f + 1) * c[i + 2] + f3 * c[i + 3]) / 6.0
    return v / 0.692  # sqrt of the mean of sum_k B_k(f)^2 over f (151/315)


def _events(rng: np.random.Generator, duration: float, mean_s: float, min_s: float) -> np.ndarray:
    """Event times in [0, duration): gaps min_s + exponential, mean ``mean_s``; none if 0."""
    if mean_s <= 0 or duration <= 0:
        return np.zeros(0)
    min_s = min(min_s, 0.9 * mean_s)
    n = int(duration / min_s) + 2
    first = rng.uniform(0.0, mean_s)
    gaps = min_s + rng.exponential(mean_s - min_s, n)
    times = first + np.concatenate(([0.0], np.cumsum(gaps[:-1])))
    return times[times < duration]


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _smooth_steps(x: np.ndarray, fps: float, duration_s: float) -> np.ndarray:
    """Causal smoothing of a piecewise-constant signal: each change starts where it is and is
    complete ``duration_s`` later (convolution with a normalised Hann window)."""
    x = np.asarray(x, dtype=float)
    k = int(round(duration_s * fps))
    if k <= 1 or len(x) == 0:
        return x.copy()
    w = np.hanning(k + 2)[1:-1]
    w /= w.sum()
    pad = np.concatenate((np.full(k - 1, x[0]), x))
    return np.convolve(pad, w, mode="valid")


def _bumps(t: np.ndarray, fps: float, onsets: np.ndarray, ramp_s: np.ndarray,
           hold_s: np.ndarray, amps: np.ndarray) -> np.ndarray:
    """Sum of plateau bumps: each rises over ``ramp`` (smoothstep), holds, falls over ``ramp``.

    One vectorised slice per event (events are few); no loop over frames.
    """
    out = np.zeros(len(t))
    ends = onsets + 2 * ramp_s + hold_s
    i0 = np.maximum(0, np.ceil(onsets * fps - 1e-9).astype(np.int64))
    i1 = np.minimum(len(t), np.floor(ends * fps + 1e-9).astype(np.int64) + 1)
    for a, b, o, r, h, amp in zip(i0, i1, onsets, ramp_s, hold_s, amps, strict=True):
        if a >= b:
            continue
        tt = t[a:b] - o
        out[a:b] += amp * np.minimum(_smoothstep(tt / r), _smoothstep((2 * r + h - tt) / r))
    return out


def _frames_for(seconds: float, fps: float) -> tuple[int, float]:
    try:
        seconds = float(seconds)
        fps = float(fps)
    except (TypeError, ValueError):
        raise KinesicsError(f"seconds and fps must be numbers, got {seconds!r}, {fps!r}") from None
    if not (np.isfinite(fps) and fps > 0):
        raise KinesicsError(f"fps must be a positive number, got {fps!r}")
    if not (np.isfinite(seconds) and seconds > 0):
        raise KinesicsError(f"seconds must be a positive number, got {seconds!r}")
    n = int(round(seconds * fps))
    if n < 1:
        raise KinesicsError(f"{seconds} s at {fps} fps is less than one frame; ask for more")
    return n, fps


# ---------------------------------------------------------------------- the idle figure

def _idle_curves(t: np.ndarray, fps: float, seed: int, st: dict[str, float],
                 fidget_gate: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Joint angle curves ``name -> (F, 3)`` (radians about the rest X, Y, Z axes) and the
    desired root position ``(F, 3)`` of the idle figure (posture, nods and arm fidgets excluded:
    they are layers)."""
    F = len(t)
    D = (t[-1] if F else 0.0) + 1e-6
    ang: dict[str, np.ndarray] = {}

    def a(name: str) -> np.ndarray:
        if name not in ang:
            ang[name] = np.zeros((F, 3))
        return ang[name]

    X, Y, Z = 0, 1, 2
    # Breathing.
    r = _rng(seed, 1)
    f0 = st["breath_hz"] * (1.0 + 0.08 * r.uniform(-1, 1))
    phase = 2 * np.pi * f0 * t + 0.6 * _noise(r, t, 10.0, D) + r.uniform(0, 2 * np.pi)
    b = np.sin(phase) * (1.0 + 0.2 * _noise(r, t, 6.0, D)) * st["breathing"]
    a("chest")[:, X] -= 1.2 * _DEG * b
    a("spine")[:, X] -= 0.5 * _DEG * b
    a("neck")[:, X] += 0.9 * _DEG * b
    a("head")[:, X] += 0.6 * _DEG * b
    a("left_shoulder")[:, Z] += 1.5 * _DEG * b
    a("right_shoulder")[:, Z] -= 1.5 * _DEG * b

    # Weight shifts: the root moves sideways between stances; the free side's hip drops.
    r = _rng(seed, 2)
    ev = _events(r, D, st["sway_interval_s"], 3.0)
    side = np.where(np.arange(len(ev)) % 2 == 0, 1.0, -1.0) * (1 if r.random() < 0.5 else -1)
    amp = r.uniform(0.5, 1.0, len(ev)) * np.where(r.random(len(ev)) < 0.2, 0.0, 1.0)
    states = np.concatenate(([0.0], side * amp))
    target = states[np.searchsorted(ev, t, side="right")]
    shift = 0.03 * _smooth_steps(target, fps, 1.6)
    shift += 0.004 * _noise(r, t, 2.5, D)
    shift += 0.015 * fidget_gate * _noise(r, t, 1.2, D) * st["fidget"]
    shift *= st["sway"]
    root = np.zeros((F, 3))
    root[:, 0] = shift
    root[:, 1] = 0.95 - 0.006
    root[:, 2] = 0.005 * _noise(r, t, 5.0, D) * st["sway"]
    roll = 1.2 * shift  # rad per metre: 3 cm -> 2 degrees
    a("hips")[:, Z] += roll
    a("hips")[:, Y] += (2.0 * _DEG * _noise(r, t, 5.0, D) + 0.5 * roll) * st["sway"]
    a("hips")[:, X] += 0.8 * _DEG * _noise(r, t, 4.0, D) * st["sway"]
    a("spine")[:, Z] -= 0.5 * roll
    a("chest")[:, Z] -= 0.3 * roll
    a("neck")[:, Z] -= 0.2 * roll

    # Head: slow wander plus glances (larger turns that hold, then come back).
    r = _rng(seed, 3)
    ev = _events(r, D, st["glance_interval_s"], 2.5)
    k = len(ev)
    glance = _bumps(t, fps, ev, r.uniform(0.45, 0.7, k), r.uniform(0.3, 2.0, k),
                    r.choice([-1.0, 1.0], k) * r.uniform(8, 20, k) * _DEG)
    yaw = (6.0 * _DEG * _noise(r, t, 3.0, D) + glance) * st["head"]
    a("neck")[:, Y] += 0.4 * yaw
    a("head")[:, Y] += 0.6 * yaw
    a("head")[:, X] += 2.0 * _DEG * _noise(r, t, 2.5, D) * st["head"]
    a("head")[:, Z] += 1.5 * _DEG * _noise(r, t, 3.0, D) * st["head"]

    # Arms at rest: slightly abducted, elbows a little bent, slow drift.
    r = _rng(seed, 4)
    for sign, s in ((1.0, "left"), (-1.0, "right")):
        g = st["arms"]
        a(f"{s}_arm")[:, Z] += sign * (5.0 + 1.5 * _noise(r, t, 4.0, D) * g) * _DEG
        a(f"{s}_arm")[:, X] += (-2.0 * _noise(r, t, 3.0, D) * g + 20.0 * shift * sign) * _DEG
        a(f"{s}_forearm")[:, X] += (-12.0 + 3.0 * _noise(r, t, 4.0, D) * g) * _DEG
        a(f"{s}_hand")[:, X] += 4.0 * _DEG * _noise(r, t, 3.0, D) * g
        a(f"{s}_hand")[:, Y] += 5.0 * _DEG * _noise(r, t, 3.0, D) * g
        a(f"{s}_hand")[:, Z] += sign * (3.0 + 3.0 * _noise(r, t, 3.0, D) * g) * _DEG
    return ang, root


def _leg_ik(root_pos: np.ndarray, root_q: np.ndarray, hip_off: np.ndarray, l1: float,
            l2: float, ankle: np.ndarray, fwd: np.ndarray) -> tuple[np.ndarray, ...]:
    """Two-bone IK for a leg whose bones point down (-Y) in the rest pose.

    Returns the global thigh and shin rotations ``(F, 4)`` that put the ankle at ``ankle`` with
    the knee bending towards the body's forward direction.
    """
    H = root_pos + quat.rotate(root_q, hip_off)
    dv = ankle - H
    d = np.linalg.norm(dv, axis=1)
    d_c = np.clip(d, abs(l1 - l2) + 1e-6, 0.9999 * (l1 + l2))
    u = dv / d[:, None]
    fw = quat.rotate(root_q, fwd)
    n = fw - np.sum(fw * u, axis=1, keepdims=True) * u
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    cos_a = np.clip((l1 * l1 + d_c * d_c - l2 * l2) / (2 * l1 * d_c), -1.0, 1.0)
    sin_a = np.sqrt(1.0 - cos_a * cos_a)
    knee = H + l1 * (cos_a[:, None] * u + sin_a[:, None] * n)
    ankle_reached = H + d_c[:, None] * u

    def frame(bone: np.ndarray) -> np.ndarray:
        y = -bone / np.linalg.norm(bone, axis=1, keepdims=True)
        z = fw - np.sum(fw * y, axis=1, keepdims=True) * y
        z /= np.linalg.norm(z, axis=1, keepdims=True)
        x = np.cross(y, z)
        return quat.from_matrix(np.stack((x, y, z), axis=-1))

    return frame(knee - H), frame(ankle_reached - knee)


def _softmin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Smooth minimum, never above ``min(a, b)``."""
    m = np.minimum(a, b)
    return m - k * np.log1p(np.exp(-np.abs(a - b) / k))


def _assemble(sk: Skeleton, fps: float, ang: dict[str, np.ndarray],
              root_desired: np.ndarray) -> Motion:
    """Euler curves -> quaternions (one call per joint), root height limited so the legs can
    reach, leg IK keeping the feet where they are in the rest pose."""
    F = root_desired.shape[0]
    J = sk.n_joints
    rot = quat.identity((F, J))
    axis = {"X": 0, "Y": 1, "Z": 2}
    for j, name in enumerate(sk.names):
        if name in ang:
            order = sk.rotation_order(j)
            rot[:, j] = quat.from_euler(ang[name][:, [axis[c] for c in order]], order)
    rest = sk.rest_positions()
    root_q = rot[:, 0]
    fwd = np.array([0.0, 0.0, 1.0])
    root = root_desired.copy()
    legs = []
    for leg in (_LEFT_LEG, _RIGHT_LEG):
        jt, jk, jf = (sk.index(n) for n in leg)
        l1 = float(np.linalg.norm(sk.offsets[jk]))
        l2 = float(np.linalg.norm(sk.offsets[jf]))
        ankle = rest[jf]
        hip_rel = quat.rotate(root_q, sk.offsets[jt])
        horiz = root[:, [0, 2]] + hip_rel[:, [0, 2]] - ankle[[0, 2]]
        reach = 0.997 * (l1 + l2)
        lim = ankle[1] + np.sqrt(np.maximum(reach ** 2 - np.sum(horiz ** 2, axis=1), 0.0)) \
            - hip_rel[:, 1]
        root[:, 1] = _softmin(root[:, 1], lim, 0.002)
        legs.append((jt, jk, jf, l1, l2, ankle))
    for jt, jk, jf, l1, l2, ankle in legs:
        q_thigh, q_shin = _leg_ik(root, root_q, sk.offsets[jt], l1, l2, ankle, fwd)
        rot[:, jt] = quat.mul(quat.conj(root_q), q_thigh)
        rot[:, jk] = quat.mul(quat.conj(q_thigh), q_shin)
        rot[:, jf] = quat.conj(q_shin)  # foot flat, pointing where it points at rest
    return Motion.from_root(sk, root, rot, fps)


# ---------------------------------------------------------------------- behaviour layers

def _layer_rotvecs(bm: BodyMap, n_joints: int, t: np.ndarray, fps: float,
                   posture: np.ndarray, nods: np.ndarray, fidget: np.ndarray, seed: int,
                   st: dict[str, float], gesture: str = "nod") -> np.ndarray:
    """Extra local rotations ``(F, J, 3)`` (rotation vectors, rest-pose axes) realising the
    posture states, nods and fidgets on the body roles of ``bm``."""
    F = len(t)
    D = (t[-1] if F else 0.0) + 1e-6
    rv = np.zeros((F, n_joints, 3))
    L, U, Fw = bm.left, bm.up, bm.forward

    # Posture: lean in (forward pitch of the torso, neck, head) / slump (lower torso back,
    # upper back rounded, head down, shoulders dropped and rolled forward).
    w_in = _smooth_steps(posture == 1, fps, st["transition_s"])
    w_sl = _smooth_steps(posture == -1, fps, st["transition_s"])
    li = st["lean_deg"] / 11.0 * _DEG
    sl = st["slump_deg"] / 10.0 * _DEG
    torso = bm.torso
    n_low = (len(torso) + 1) // 2
    lower, upper = torso[:n_low], torso[n_low:] or torso[:n_low]
    for j in lower:
        rv[:, j] += np.outer((6.0 * li * w_in - 10.0 * sl * w_sl) / len(lower), L)
    for j in upper:
        rv[:, j] += np.outer((5.0 * li * w_in + 1.0 * sl * w_sl) / len(upper), L)
    neck_pitch = 3.0 * li * w_in + 3.0 * sl * w_sl
    head_pitch_ = 2.0 * li * w_in + 4.0 * sl * w_sl
    if bm.neck:
        for j in bm.neck:
            rv[:, j] += np.outer(neck_pitch / len(bm.neck), L)
    else:
        head_pitch_ = head_pitch_ + neck_pitch
    rv[:, bm.head] += np.outer(head_pitch_, L)
    for s in ("l", "r"):
        j = bm.side.get(f"shoulder_{s}")
        if j is None:
            continue
        b = bm.bone_dir[j]
        raise_ax = np.cross(b, U)
        prot_ax = np.cross(b, Fw)
        if np.linalg.norm(raise_ax) > 0.3:
            rv[:, j] += np.outer(-6.0 * sl * w_sl, raise_ax / np.linalg.norm(raise_ax))
        if np.linalg.norm(prot_ax) > 0.3:
            rv[:, j] += np.outer(4.0 * sl * w_sl, prot_ax / np.linalg.norm(prot_ax))

    # Head gestures (80% head, 20% neck), of the listener's kind: a down-nod is a head pitch
    # bump (some are double nods), a chin lift the same upwards (a little smaller), a shake a
    # yaw swing to one side and back through the other, a tilt a roll bump to either shoulder.
    r = _rng(seed, 20)
    k = len(nods)
    d1 = st["nod_s"] * r.uniform(0.85, 1.1, k)
    amp = st["nod_deg"] * _DEG * r.uniform(0.85, 1.15, k)
    double = r.random(k) < st["double_nod_share"]
    axis = L
    if gesture in ("nod", "lift"):
        curve = _bumps(t, fps, nods, d1 / 2, np.zeros(k), amp)
        on2 = nods[double] + 0.8 * d1[double]
        curve += _bumps(t, fps, on2, 0.4 * d1[double], np.zeros(len(on2)), 0.6 * amp[double])
        if gesture == "lift":
            curve = -0.8 * curve  # the rest pose's left axis: positive pitches the face down
    elif gesture == "shake":
        axis = U
        side = np.where(r.random(k) < 0.5, 1.0, -1.0)
        curve = (_bumps(t, fps, nods, d1 / 3, np.zeros(k), side * amp)
                 + _bumps(t, fps, nods + 2 * d1 / 3, d1 / 3, np.zeros(k), -side * amp))
    elif gesture == "tilt":
        axis = Fw
        side = np.where(r.random(k) < 0.5, 1.0, -1.0)
        curve = _bumps(t, fps, nods, d1 / 2, np.zeros(k), side * amp)
    else:
        raise KinesicsError(f"unknown gesture {gesture!r}; known: nod, lift, shake, tilt")
    if bm.neck:
        rv[:, bm.head] += np.outer(0.8 * curve, axis)
        for j in bm.neck:
            rv[:, j] += np.outer(0.2 * curve / len(bm.neck), axis)
    else:
        rv[:, bm.head] += np.outer(curve, axis)

    # Fidgets: hand / forearm / upper-arm activity and a restless torso while the flag is on.
    g = _smooth_steps(fidget.astype(float), fps, 0.5) * st["fidget"]
    if np.any(g > 0):
        r = _rng(seed, 21)
        per_torso = 1.0 / len(torso)
        roll = 1.5 * _DEG * _noise(r, t, 1.5, D) * g
        yaw = 2.0 * _DEG * _noise(r, t, 2.0, D) * g
        for j in torso:
            rv[:, j] += per_torso * (np.outer(roll, Fw) + np.outer(yaw, U))
        for s in ("l", "r"):
            rs = _rng(seed, 22 if s == "l" else 23)
            ev = _events(rs, D, 2.0, 1.0)
            fr = np.minimum(np.round(ev * fps).astype(np.int64), F - 1)
            ev = ev[fidget[fr]] if len(ev) else ev
            kk = len(ev)
            ramp = rs.uniform(0.35, 0.6, kk)
            hold = rs.uniform(0.2, 1.5, kk)
            # Gestures of one arm do not overlap: each ends before the next starts.
            gap = np.diff(ev, append=np.inf)  # >= 1 s, so ramps stay >= 0.35 s
            ramp = np.minimum(ramp, gap / 2)
            hold = np.clip(np.minimum(hold, gap - 2 * ramp), 0.0, None)
            lift = _bumps(t, fps, ev, ramp, hold, rs.uniform(12, 28, kk) * _DEG)
            swing = _bumps(t, fps, ev, ramp, hold, rs.uniform(2, 10, kk) * _DEG)
            twist = _bumps(t, fps, ev, ramp, hold, rs.uniform(-18, 18, kk) * _DEG)
            twist = twist + 6.0 * _DEG * _noise(rs, t, 0.6, D)
            flex = 6.0 * _DEG * _noise(rs, t, 0.6, D) + 5.0 * _DEG * _noise(rs, t, 0.8, D)
            parts = (("upper_arm", swing, "flex"), ("forearm", lift + 0.5 * flex, "flex"),
                     ("hand", 0.5 * flex, "flex"), ("hand", twist, "twist"))
            have_hand = f"hand_{s}" in bm.side
            for role, curve, kind in parts:
                j = bm.side.get(f"{role}_{s}")
                if j is None and role == "hand" and kind == "twist":
                    j = bm.side.get(f"forearm_{s}")
                if j is None or (role == "hand" and not have_hand and kind == "flex"):
                    continue
                b = bm.bone_dir[j]
                ax = b if kind == "twist" else np.cross(b, Fw)
                nrm = np.linalg.norm(ax)
                if nrm < 0.3:
                    ax, nrm = L, 1.0
                rv[:, j] += np.outer(curve * g, ax / nrm)
    return rv


def _apply_rotvecs(m: Motion, rv: np.ndarray) -> Motion:
    used = np.flatnonzero(np.any(rv != 0.0, axis=(0, 2)))
    rot = m.rotations.copy()
    if len(used):
        rot[:, used] = quat.mul(rot[:, used], quat.from_rotvec(rv[:, used]))
    return Motion(m.skeleton, m.translations, rot, m.fps)


def _random_posture(t: np.ndarray, seed: int, mean_s: float) -> np.ndarray:
    r = _rng(seed, 10)
    D = (t[-1] if len(t) else 0.0) + 1e-6
    ev = _events(r, D, mean_s, 4.0)
    steps = r.integers(1, 3, len(ev))  # each change moves to one of the two other states
    idx = np.concatenate(([0], np.cumsum(steps) % 3))  # start neutral
    states = np.array([0, 1, -1], dtype=np.int8)[idx]
    return states[np.searchsorted(ev, t, side="right")]


def _random_fidget(t: np.ndarray, seed: int, mean_s: float) -> np.ndarray:
    r = _rng(seed, 11)
    D = (t[-1] if len(t) else 0.0) + 1e-6
    ev = _events(r, D, mean_s, 6.0)
    dur = r.uniform(2.0, 6.0, len(ev))
    flag = np.zeros(len(t), dtype=bool)
    if len(ev):
        starts = np.searchsorted(t, ev)
        stops = np.searchsorted(t, ev + dur)
        delta = np.zeros(len(t) + 1, dtype=np.int64)
        np.add.at(delta, starts, 1)
        np.add.at(delta, stops, -1)
        flag = np.cumsum(delta[:-1]) > 0
    return flag


def idle_motion(seconds: float, fps: float = 30.0, seed: int = 0, **style: float) -> Motion:
    """A standing listener on :func:`standing_skeleton`.

    Breathing (chest, shoulders, ~0.25 Hz), weight shifts every several seconds (root sideways
    by up to 3 cm with hip roll and a counter-rolling spine; feet planted by leg IK), head
    wander and glances, occasional nods, lean-in / slump / neutral postures changing now and
    then (0.75 s transitions), idle arm drift and fidget episodes.

    Parameters
    ----------
    seconds : float
        Duration; the result has exactly ``round(seconds * fps)`` frames.
    fps : float
        Frame rate (any positive float, e.g. 29.97).
    seed : int
        Non-negative; the same seed gives the same motion (and, at another fps, the same
        movement sampled at other times).
    **style : float
        Overrides of :data:`STYLE_DEFAULTS` (amplitude scales, mean intervals in seconds,
        angles in degrees); e.g. ``nod_interval_s=0`` for no nods.

    Returns
    -------
    Motion
        ``(F, 19)`` joints at ``fps``; frame ``i`` is time ``i / fps``.
    """
    n, fps = _frames_for(seconds, fps)
    seed = _check_seed(seed)
    st = _style(style)
    t = np.arange(n) / fps
    D = t[-1] + 1e-6
    posture = (_random_posture(t, seed, st["posture_interval_s"])
               if st["posture_interval_s"] > 0 else np.zeros(n, dtype=np.int8))
    nods = _events(_rng(seed, 12), D, st["nod_interval_s"], 2.5)
    fidget = (_random_fidget(t, seed, st["fidget_interval_s"])
              if st["fidget_interval_s"] > 0 else np.zeros(n, dtype=bool))
    return _procedural(t, fps, seed, st, posture, nods, fidget)


def _procedural(t: np.ndarray, fps: float, seed: int, st: dict[str, float],
                posture: np.ndarray, nods: np.ndarray, fidget: np.ndarray,
                gesture: str = "nod") -> Motion:
    sk = standing_skeleton()
    gate = _smooth_steps(fidget.astype(float), fps, 0.5)
    ang, root = _idle_curves(t, fps, seed, st, gate)
    m = _assemble(sk, fps, ang, root)
    bm = find_body_map(sk)
    rv = _layer_rotvecs(bm, sk.n_joints, t, fps, posture, nods, fidget, seed, st, gesture)
    return _apply_rotvecs(m, rv)


# ---------------------------------------------------------------------- scripted behaviours

@dataclass(frozen=True, eq=False)
class BehaviourSchedule:
    """What a scripted listener does, frame by frame.

    Parameters
    ----------
    fps : float
        Frame rate of ``posture`` and ``fidget`` (and of the realised motion).
    posture : ndarray of int8, shape (T,)
        Posture state per frame: ``-1`` slump, ``0`` neutral, ``+1`` lean in.
    nods : ndarray of float, shape (K,)
        Nod onset times in seconds, in ``[0, T / fps)``; stored sorted.
    fidget : ndarray of bool, shape (T,)
        Whether to fidget at each frame.

    Raises
    ------
    KinesicsError
        On a non-positive fps, wrong shapes or lengths, posture values outside {-1, 0, 1},
        non-boolean fidget values, or nod times that are not finite or fall outside the take.
    """

    fps: float
    posture: np.ndarray
    nods: np.ndarray
    fidget: np.ndarray

    def __post_init__(self) -> None:
        try:
            fps = float(self.fps)
        except (TypeError, ValueError):
            raise KinesicsError(f"schedule fps must be a number, got {self.fps!r}") from None
        if not (np.isfinite(fps) and fps > 0):
            raise KinesicsError(f"schedule fps must be a positive number, got {self.fps!r}")
        p = np.asarray(self.posture)
        if p.ndim != 1 or p.shape[0] == 0:
            raise KinesicsError(f"posture must be a non-empty 1-D array (T,), got shape {p.shape}")
        if p.dtype == bool or not (np.issubdtype(p.dtype, np.integer)
                                   or np.issubdtype(p.dtype, np.floating)):
            raise KinesicsError(f"posture must hold integers -1, 0, 1; got dtype {p.dtype}")
        bad = ~np.isin(p, (-1, 0, 1))
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise KinesicsError(f"posture values must be -1 (slump), 0 (neutral) or +1 (lean in);"
                                f" frame {i} holds {p[i]!r}")
        T = p.shape[0]
        f = np.asarray(self.fidget)
        if f.shape != (T,):
            raise KinesicsError(f"fidget must have shape ({T},) like posture, got {f.shape}")
        if f.dtype != bool:
            if not np.all(np.isin(f, (0, 1))):
                raise KinesicsError("fidget must be booleans (or 0/1) per frame")
            f = f.astype(bool)
        nd = np.asarray(self.nods, dtype=float) if np.size(self.nods) else np.zeros(0)
        if nd.ndim != 1:
            raise KinesicsError(f"nods must be a 1-D array of onset times (K,), got {nd.shape}")
        dur = T / fps
        if not np.all(np.isfinite(nd)) or np.any((nd < 0) | (nd >= dur)):
            raise KinesicsError(f"nod onset times must be finite and in [0, {dur:g}) s (the "
                                f"schedule's {T} frames at {fps:g} fps); got {nd[:5]}...")
        for name, arr in (("posture", p.astype(np.int8)), ("nods", np.sort(nd)), ("fidget", f)):
            arr = np.array(arr, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "fps", fps)

    @property
    def n_frames(self) -> int:
        """Number of frames ``T``."""
        return int(self.posture.shape[0])

    @property
    def duration_s(self) -> float:
        """``T / fps`` seconds."""
        return self.n_frames / self.fps

    def times_s(self) -> np.ndarray:
        """Frame times ``(T,)`` in seconds, ``i / fps``."""
        return np.arange(self.n_frames) / self.fps

    @classmethod
    def neutral(cls, n_frames: int, fps: float) -> BehaviourSchedule:
        """A schedule of ``n_frames`` neutral frames with no nods and no fidgeting."""
        return cls(fps, np.zeros(int(n_frames), dtype=np.int8), np.zeros(0),
                   np.zeros(int(n_frames), dtype=bool))


def _fit_length(m: Motion, n: int, crossfade_s: float, start: int) -> Motion:
    """Trim or loop ``m`` to ``n`` frames from frame ``start``; loop seams are cross-faded
    (slerp for rotations, linear for translations, root included: no accumulated drift)."""
    L = m.n_frames
    start = int(start) % L
    if start + n <= L:
        return m[start:start + n]
    C = min(int(round(crossfade_s * m.fps)), L // 3)
    P = L - C
    i = np.arange(n) + start % P
    k, j = i // P, i % P
    rot = m.rotations[j].copy()
    tr = m.translations[j].copy()
    blend = (k >= 1) & (j < C)
    if np.any(blend):
        jb = j[blend]
        w = _smoothstep((jb + 1.0) / (C + 1.0))
        rot[blend] = quat.slerp(m.rotations[P + jb], m.rotations[jb], w[:, None])
        tr[blend] = (m.translations[P + jb] * (1 - w)[:, None, None]
                     + m.translations[jb] * w[:, None, None])
    return Motion(m.skeleton, tr, rot, m.fps)


def realise(schedule: BehaviourSchedule, base: Motion | None = None, seed: int = 0, *,
            joint_map: Mapping[str, str | Sequence[str]] | None = None, start_s: float = 0.0,
            gesture: str = "nod", **style: float) -> Motion:
    """Realise a behaviour schedule as motion.

    Parameters
    ----------
    schedule : BehaviourSchedule
        Posture states, nod onsets and fidget flags.
    base : Motion, optional
        Real idle motion of any skeleton (e.g. a ReActIdle take). It is resampled to
        ``schedule.fps``, trimmed or looped to length (loop seams cross-faded over
        ``loop_crossfade_s``), and the behaviours are added as extra local rotations on the
        torso, neck, head, shoulder and arm joints found by :func:`find_body_map`. ``None``:
        the procedural figure of :func:`idle_motion`, without its own random postures, nods and
        fidget episodes (the schedule alone decides those); its weight shifts quicken while
        fidgeting.
    seed : int
        Non-negative; chooses nod shapes, fidget gestures and (for ``base=None``) the idle
        movement.
    joint_map : mapping, optional
        Role -> joint name(s) overrides for :func:`find_body_map`.
    start_s : float
        Where in ``base`` to start (seconds).
    gesture : str
        The head gesture made at each of the schedule's nod times: ``"nod"`` (the face dips),
        ``"lift"`` (a chin lift), ``"shake"`` (a head shake), ``"tilt"`` (towards a shoulder).
    **style : float
        Overrides of :data:`STYLE_DEFAULTS` (the idle-only intervals are ignored).

    Returns
    -------
    Motion
        Exactly ``schedule.n_frames`` frames at ``schedule.fps``.

    Notes
    -----
    Posture changes start at the frame where the schedule changes and are complete
    ``transition_s`` later. A nod's head pitch starts rising at its onset time. "Forward" is
    the rest pose's facing direction (see :mod:`kinesics.motion.body`); the extra
    rotations are applied in each joint's own frame, so they follow the body whatever its
    heading.
    """
    if not isinstance(schedule, BehaviourSchedule):
        raise KinesicsError(f"schedule must be a BehaviourSchedule, got {type(schedule).__name__}")
    seed = _check_seed(seed)
    st = _style(style)
    n, fps = schedule.n_frames, schedule.fps
    t = schedule.times_s()
    if base is None:
        if joint_map is not None:
            raise KinesicsError("joint_map applies to a base motion; the built-in figure's "
                                "joints are known")
        return _procedural(t, fps, seed, st, schedule.posture, schedule.nods, schedule.fidget,
                           gesture)
    if not isinstance(base, Motion):
        raise KinesicsError(f"base must be a Motion or None, got {type(base).__name__}")
    if base.n_frames == 0:
        raise KinesicsError("base motion has no frames")
    bm = find_body_map(base.skeleton, joint_map)
    if abs(base.fps - fps) > 1e-9 * fps:
        base = base.resample(fps)
    try:
        start_s = float(start_s)
    except (TypeError, ValueError):
        raise KinesicsError(f"start_s must be a number of seconds, got {start_s!r}") from None
    if not (np.isfinite(start_s) and start_s >= 0):
        raise KinesicsError(f"start_s must be a finite number >= 0, got {start_s!r}")
    m = _fit_length(base, n, st["loop_crossfade_s"], int(round(start_s * fps)))
    rv = _layer_rotvecs(bm, m.n_joints, t, fps, schedule.posture, schedule.nods,
                        schedule.fidget, seed, st, gesture)
    return _apply_rotvecs(m, rv)
