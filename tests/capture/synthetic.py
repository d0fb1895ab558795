"""Synthetic takes with a known answer for the capture tests.

A small standing skeleton sways idly, holds still before each sync cue and raises its arms
sharply at the cue (continuous-time functions sampled at the frames, so events fall between
frames); the audio is the sync stimulus around a "speech" signal, placed in a recording whose
clock runs ``drift`` times as fast as the motion's and started ``offset_s`` before it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinesics.capture.countdown import make_stimulus
from kinesics.motion import Motion, Skeleton, quat

NAMES = ("Hips", "Spine", "Head", "LShoulder", "LElbow", "RShoulder", "RElbow")
PARENTS = (-1, 0, 1, 1, 3, 1, 5)
OFFSETS = np.array([
    [0, 1.0, 0], [0, 0.3, 0], [0, 0.3, 0], [0.15, 0.2, 0], [0.3, 0, 0], [-0.15, 0.2, 0],
    [-0.3, 0, 0],
])


def skeleton(names: tuple[str, ...] = NAMES) -> Skeleton:
    rot = ("Zrotation", "Xrotation", "Yrotation")
    channels = [("Xposition", "Yposition", "Zposition") + rot] + [rot] * (len(names) - 1)
    return Skeleton(names, np.array(PARENTS[:len(names)]), OFFSETS[:len(names)],
                    tuple(channels), end_site_parents=np.array([2, 4, 6]),
                    end_site_offsets=np.array([[0, 0.15, 0], [0.25, 0, 0], [-0.25, 0, 0]]),
                    position_absolute=(False,) + (True,) * (len(names) - 1))


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3 - 2 * u)


def listener_motion(duration_s: float, events_s: list[float], fps: float = 30.0, seed: int = 0,
                    hold_s: float = 3.5, move_s: float = 0.25, sway_deg: float = 4.0,
                    noise_deg: float = 0.03, skel: Skeleton | None = None) -> Motion:
    """Idle sway, a still hold of ``hold_s`` before each event and a sharp arm raise at it."""
    rng = np.random.default_rng(seed)
    sk = skel or skeleton()
    F = int(round(duration_s * fps))
    t = np.arange(F) / fps
    J = sk.n_joints
    # envelope: 0 inside the holds, 1 elsewhere, smooth 0.5 s ramps outside the holds
    env = np.ones(F)
    for e in events_s:
        a = e - hold_s
        down = 1 - _smoothstep((t - (a - 0.5)) / 0.5)
        up = _smoothstep((t - (e + 1.5)) / 1.0)
        env = np.minimum(env, np.where(t < e, down, up))
    angles = np.zeros((F, J, 3))
    for j in range(1, J):
        for ax in range(3):
            f = rng.uniform(0.15, 0.8, size=3)
            ph = rng.uniform(0, 2 * np.pi, size=3)
            angles[:, j, ax] = np.radians(sway_deg / 3) * np.sin(
                2 * np.pi * f[:, None] * t + ph[:, None]).sum(axis=0)
    angles *= env[:, None, None]
    # sharp move: shoulders (joints 3 and 5) raise by 70 degrees in move_s, lower over 1.5 s
    raise_ = np.zeros(F)
    for e in events_s:
        raise_ = np.maximum(raise_, _smoothstep((t - e) / move_s)
                            * (1 - _smoothstep((t - e - 1.0) / 1.5)))
    if J > 5:
        angles[:, 3, 0] += np.radians(70) * raise_
        angles[:, 5, 0] -= np.radians(70) * raise_
    angles += np.radians(noise_deg) * rng.standard_normal(angles.shape)
    rot = quat.from_euler(angles, "ZXY")
    root = np.zeros((F, 3))
    root[:, 0] = 0.01 * np.sin(2 * np.pi * 0.1 * t) * env
    return Motion.from_root(sk, root, rot, fps)


def fake_speech(duration_s: float, sample_rate: float = 16000.0, seed: int = 0) -> np.ndarray:
    """A speech-like signal: a harmonic voice with wandering pitch, syllable-rate envelope and
    fricative noise bursts, peak 0.5."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * sample_rate))
    t = np.arange(n) / sample_rate
    f0 = 140 + 40 * np.sin(2 * np.pi * 0.3 * t) + 15 * np.sin(2 * np.pi * 2.1 * t)
    phase = 2 * np.pi * np.cumsum(f0) / sample_rate
    voice = sum(np.sin(k * phase) / k for k in range(1, 12))
    syll = np.clip(np.sin(2 * np.pi * 4.0 * t + rng.uniform(0, 6)), 0, None) ** 2
    pauses = (np.sin(2 * np.pi * 0.25 * t) > -0.6).astype(float)
    fric = rng.standard_normal(n) * (np.sin(2 * np.pi * 1.3 * t) > 0.8)
    x = (voice * syll + 0.3 * fric) * pauses
    return 0.5 * x / np.max(np.abs(x))


@dataclass
class SyntheticTake:
    motion: Motion
    audio: np.ndarray
    sample_rate: float
    offset_s: float
    drift: float
    motion_events_s: tuple[float, float]
    audio_cues_s: tuple[float, float]
    meta: dict


class _Speech:
    def __init__(self, samples: np.ndarray, sample_rate: float):
        self.samples = samples
        self.sample_rate = sample_rate


def synthetic_take(speech: np.ndarray, sample_rate: float, *, offset_s: float = 0.8,
                   drift: float = 1.0 + 150e-6, fps: float = 30.0, lead_in_s: float = 1.5,
                   noise: float = 0.01, seed: int = 0, motion_extra_s: float = 1.0,
                   sway_deg: float = 4.0) -> SyntheticTake:
    """A take whose true clock relation is ``audio_time = offset_s + drift * motion_time``.

    The stimulus starts ``lead_in_s`` into the recording; the motion runs from motion time 0 to
    ``motion_extra_s`` after the recording's end.
    """
    rng = np.random.default_rng(seed + 1)
    stim, sr, meta = make_stimulus(_Speech(speech, sample_rate))
    lead = int(round(lead_in_s * sr))
    rec = np.zeros(lead + stim.size + int(round(0.5 * sr)))
    rec[lead:lead + stim.size] = stim
    rec += noise * rng.standard_normal(rec.size)
    cues_a = (lead / sr + meta["start_cue_s"], lead / sr + meta["end_cue_s"])
    m_ev = tuple((c - offset_s) / drift for c in cues_a)
    duration = (rec.size / sr - offset_s) / drift + motion_extra_s
    motion = listener_motion(duration, list(m_ev), fps=fps, seed=seed, sway_deg=sway_deg)
    return SyntheticTake(motion, rec, sr, offset_s, drift, m_ev, cues_a, meta)


def insert_sync_moves(motion: Motion, events_s: list[float], joints: list[str],
                      hold_s: float = 3.5, move_s: float = 0.25, angle_deg: float = 60.0,
                      seed: int = 0) -> Motion:
    """Real or procedural idle motion with a held posture before each event and a sharp raise
    of ``joints`` at it: the figure settles into the pose of the event's frame over 0.6 s,
    holds it for ``hold_s`` (with a little jitter), then raises the joints with a smooth step
    of ``move_s`` and lowers them over 1.5 s."""
    rng = np.random.default_rng(seed)
    F, fps = motion.n_frames, motion.fps
    t = np.arange(F) / fps
    tr = motion.translations.copy()
    rot = motion.rotations.copy()
    raise_ = np.zeros(F)
    for e in events_s:
        k = min(F - 1, int(np.ceil(e * fps)))
        # settle into the held pose over 0.6 s, hold it, then the sharp move at e
        w = 1 - _smoothstep((t - (e - hold_s - 0.6)) / 0.6)  # 1 before settling, 0 in the hold
        sel = (t >= e - hold_s - 0.6) & (t < e)
        a = w[sel][:, None]
        tr[sel] = a[..., None] * tr[sel] + (1 - a[..., None]) * tr[k]
        rot[sel] = quat.slerp(np.broadcast_to(rot[k], rot[sel].shape), rot[sel], a)
        raise_ = np.maximum(raise_, _smoothstep((t - e) / move_s)
                            * (1 - _smoothstep((t - e - 1.0) / 1.5)))
    sk = motion.skeleton
    for name in joints:
        j = sk.index(name)
        # swing the bone: rotate about an axis across it (not about the bone itself)
        bone = sk.offsets[sk.children(j)[0]] if sk.children(j) else np.array([0.0, -1.0, 0.0])
        axis = np.cross(bone, [0.0, 0.0, 1.0])
        if np.linalg.norm(axis) < 1e-6 * np.linalg.norm(bone):
            axis = np.cross(bone, [1.0, 0.0, 0.0])
        axis = axis / np.linalg.norm(axis)
        swing = quat.from_axis_angle(np.broadcast_to(axis, (F, 3)),
                                     np.radians(angle_deg) * raise_)
        rot[:, j] = quat.mul(rot[:, j], swing)
    jitter = quat.from_rotvec(np.radians(0.03) * rng.standard_normal(rot.shape[:2] + (3,)))
    rot = quat.mul(rot, jitter)
    return Motion(motion.skeleton, tr, rot, fps)
