"""Simulated raw takes for ``kinesics sync`` whose truth is known (tests and benchmarks/bench_sync).

A session as a new user records it: the actor idles (real ReActIdle motion when the shared data
is there, else the procedural sway of :mod:`tests.capture.synthetic`), freezes through each
countdown hold (the idle clip's clock stops), makes one sharp move of one joint (a nod by
default) ``reaction_s`` after each cue, comes back from it, and the idle motion resumes right at
the move. On top of everything: smooth sway of ``sway_deg`` on every joint (holds included) and
sensor jitter. The audio is the ``kinesics countdown`` stimulus heard at audio time
``offset_s + drift * motion_time``, with reverb, babble at a given SNR and a noise floor.

Flaws of the end move (``end``): ``"ok"``, ``"late"`` (``late_s`` after where it belongs),
``"missing"`` (the actor stays still ``late_s`` longer, then idles), ``"joint"`` (another joint
makes the end move), ``"short"`` (the hold before it lasts only ``short_hold_s``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy import signal
from scipy.special import betainc

from kinesics.capture.countdown import make_stimulus
from kinesics.motion import Motion, quat
from tests.capture.synthetic import _Speech, fake_speech, listener_motion
from tests.conftest import reactidle_files, speech_files

SR = 16000.0

#: Move shapes: ``(a, b)`` of the regularised incomplete beta profile ``I_u(a, b)``
#: (2, 2 smoothstep; 3, 3 minimum jerk; unequal: peak speed early or late).
SHAPES = {"smooth": (2.0, 2.0), "minjerk": (3.0, 3.0), "early": (1.6, 2.6),
          "late": (2.6, 1.6)}


@dataclass
class SimSpec:
    """One simulated session (see the module docstring)."""

    seed: int = 0
    fps: float = 30.0
    offset_s: float = 0.8
    drift_ppm: float = 0.0
    reaction_s: float = 0.15
    speech_s: float = 60.0
    idle: str = "real"  # "real" (ReActIdle when present), "procedural" or "none"
    sway_deg: float = 0.1
    jitter_deg: float = 0.02
    joint: str = "neck"
    axis: str = "x"  # local rotation axis of the move: x nod, y turn, z tilt
    angle_deg: float = 20.0
    move_s: float = 0.25
    shape: str = "smooth"
    dwell_s: float = 0.6  # time at the move's end before coming back
    return_s: float = 0.5
    hold_s: float = 3.0
    end: str = "ok"
    late_s: float = 0.8
    wrong_joint: str = "forearm.L"
    short_hold_s: float = 0.6
    snr_db: float | None = 10.0
    reverb_s: float = 0.4  # RT60; 0: none
    noise: float = 0.003
    extra: dict = field(default_factory=dict)


@dataclass
class SimTake:
    motion: Motion
    audio: np.ndarray
    sample_rate: float
    spec: SimSpec
    audio_cues_s: tuple[float, float]
    cue_motion_s: tuple[float, float]  # the cues on the motion clock (truth)
    move_onsets_s: tuple[float | None, float | None]  # where the moves really start

    def truth_audio_time(self, motion_s: np.ndarray) -> np.ndarray:
        return self.spec.offset_s + (1 + self.spec.drift_ppm * 1e-6) * np.asarray(motion_s)


@lru_cache(maxsize=4)
def _speech(seconds: float, which: int) -> np.ndarray:
    """Real speech (BEAT, then ZEGGS) at 16 kHz, ``seconds`` long (looped), or a synthetic
    voice; ``which`` picks the file."""
    files = speech_files("beat") + speech_files("zeggs")
    if not files:
        return fake_speech(seconds, SR, seed=which)
    import soundfile as sf

    x, sr = sf.read(str(files[which % len(files)]), dtype="float64", always_2d=True)
    x = x.mean(axis=1)
    if sr != SR:
        x = signal.resample_poly(x, int(SR), int(sr))
    n = int(seconds * SR)
    x = np.tile(x, n // x.size + 1)[:n]
    return 0.6 * x / np.max(np.abs(x))


@lru_cache(maxsize=4)
def _idle_clip(seed: int) -> Motion | None:
    from kinesics.motion.bvh import read_bvh

    files = reactidle_files()
    if not files:
        return None
    return read_bvh(files[seed % len(files)])


def _sample_clip(clip: Motion, tau: np.ndarray, fps: float) -> Motion:
    """The clip at clip times ``tau`` (played forward and backward as often as needed)."""
    d = (clip.n_frames - 1) / clip.fps
    ph = np.mod(tau, 2 * d)
    return clip.sample(np.where(ph <= d, ph, 2 * d - ph), fps)


def _sway(F: int, J: int, fps: float, deg: float, rng: np.random.Generator) -> np.ndarray:
    """Smooth sway rotations ``(F, J, 4)``: each joint axis a sum of three slow sines
    (0.1-0.6 Hz) whose peak sum is ``deg``."""
    t = np.arange(F) / fps
    f = rng.uniform(0.1, 0.6, size=(J, 3, 3))
    ph = rng.uniform(0, 2 * np.pi, size=(J, 3, 3))
    ang = np.sin(2 * np.pi * f[None] * t[:, None, None, None] + ph[None]).sum(axis=-1)
    return quat.from_rotvec(np.radians(deg / 3.0) * ang)


def _room(x: np.ndarray, rt60_s: float, rng: np.random.Generator) -> np.ndarray:
    if rt60_s <= 0:
        return x
    n = int(rt60_s * SR)
    t = np.arange(n) / SR
    h = rng.standard_normal(n) * np.exp(-6.9 * t / rt60_s)
    h[: int(0.003 * SR)] = 0.0  # the first reflection 3 ms after the direct sound
    h *= np.sqrt(0.5 / np.sum(h * h))  # direct-to-reverberant ratio +3 dB
    h[0] = 1.0
    return signal.oaconvolve(x, h)[: x.size]


def simulate(spec: SimSpec) -> SimTake:
    """A raw take (motion, recording) with its truth (see the module docstring)."""
    rng = np.random.default_rng(spec.seed)
    speech = _speech(spec.speech_s, spec.seed % 3)
    stim, sr, meta = make_stimulus(_Speech(speech, SR))
    lead = 1.0 + 0.5 * rng.random()
    rec = np.zeros(int((lead + stim.size / sr + 0.5) * sr))
    i0 = int(round(lead * sr))
    rec[i0:i0 + stim.size] = stim
    cues_a = (i0 / sr + meta["start_cue_s"], i0 / sr + meta["end_cue_s"])
    rec = _room(rec, spec.reverb_s, rng)
    if spec.snr_db is not None:
        babble = sum(np.roll(_speech(spec.speech_s, k + 1), int(rng.integers(0, int(SR) * 20)))
                     for k in range(4))
        babble = np.resize(babble, rec.size)
        babble = _room(babble, spec.reverb_s, rng)
        p_sig = np.mean(rec[rec != 0] ** 2)
        rec = rec + babble * np.sqrt(p_sig / np.mean(babble ** 2) / 10 ** (spec.snr_db / 10))
    rec = rec + spec.noise * rng.standard_normal(rec.size)
    rec *= 0.9 / np.max(np.abs(rec))  # the recorder's gain: peak -1 dBFS
    drift = 1 + spec.drift_ppm * 1e-6
    cue_m = tuple((c - spec.offset_s) / drift for c in cues_a)
    on0 = cue_m[0] + spec.reaction_s
    on1: float | None = cue_m[1] + spec.reaction_s
    hold1 = spec.hold_s
    move_joint1 = spec.joint
    if spec.end == "late":
        on1 = on1 + spec.late_s
        hold1 += spec.late_s
    elif spec.end == "missing":
        hold1 += spec.late_s
        freeze_end1 = on1 + spec.late_s
        on1 = None
    elif spec.end == "joint":
        move_joint1 = spec.wrong_joint
    elif spec.end == "short":
        hold1 = spec.short_hold_s
    elif spec.end != "ok":
        raise ValueError(f"unknown end flaw {spec.end!r}")
    duration = (rec.size / sr - spec.offset_s) / drift + 1.0
    fps = spec.fps
    F = int(duration * fps)
    t = np.arange(F) / fps
    # the idle clip's clock stops through each hold: tau(t) = t minus the time spent frozen
    holds = [(on0 - spec.hold_s, on0)]
    holds.append((on1 - hold1, on1) if on1 is not None else (freeze_end1 - hold1, freeze_end1))
    frozen = np.zeros(F)
    for a, b in holds:
        frozen += np.clip(t - a, 0.0, b - a)
    tau = t - frozen + rng.uniform(0, 30.0)
    clip = _idle_clip(spec.seed) if spec.idle == "real" else None
    if clip is not None:
        base = _sample_clip(clip, tau, fps)
    else:
        proc = listener_motion(float(tau.max()) + 1.0, [], fps=fps, seed=spec.seed,
                               sway_deg=0.0 if spec.idle == "none" else 4.0, noise_deg=0.0)
        base = proc.sample(tau, fps)
    sk = base.skeleton
    names = sk.names
    joint = spec.joint if spec.joint in names else names[2]
    j1name = move_joint1 if move_joint1 in names else (joint if move_joint1 == spec.joint
                                                       else names[4])
    rot = base.rotations.copy()
    a_, b_ = SHAPES[spec.shape]
    axis = np.zeros(3)
    axis["xyz".index(spec.axis)] = 1.0
    onsets: list[float | None] = [on0, on1]
    for on, jn in ((on0, joint), (on1, j1name)):
        if on is None:
            continue
        j = sk.index(jn)
        u = betainc(a_, b_, np.clip((t - on) / spec.move_s, 0, 1))
        back = betainc(2.0, 2.0, np.clip((t - on - spec.move_s - spec.dwell_s) / spec.return_s,
                                         0, 1))
        ang = np.radians(spec.angle_deg) * u * (1 - back)
        rot[:, j] = quat.mul(rot[:, j], quat.from_axis_angle(np.broadcast_to(axis, (F, 3)), ang))
    rot = quat.mul(rot, _sway(F, sk.n_joints, fps, spec.sway_deg, rng))
    rot = quat.mul(rot, quat.from_rotvec(np.radians(spec.jitter_deg)
                                         * rng.standard_normal(rot.shape[:2] + (3,))))
    motion = Motion(sk, base.translations, rot, fps)
    return SimTake(motion, rec, sr, spec, cues_a, cue_m, (onsets[0], onsets[1]))


def misalignment(take: SimTake, report) -> np.ndarray:
    """Alignment error (s) at the two cues: where the fit puts each cue's motion time in the
    audio, minus where it is heard. ``report``: a SyncReport aligned with the true reaction."""
    c = np.asarray(take.cue_motion_s)
    est = report.offset_s + (1 + report.drift_ppm * 1e-6) * c
    return est - take.truth_audio_time(c)


