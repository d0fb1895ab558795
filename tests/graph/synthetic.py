"""Small synthetic takes for graph tests: sums of sinusoids on a few joints."""

from __future__ import annotations

import numpy as np

from kinesics.motion import Motion, Skeleton, quat

ROT = ("Zrotation", "Xrotation", "Yrotation")
POS = ("Xposition", "Yposition", "Zposition")


def small_skeleton(scale: float = 1.0, arm: float = 0.3) -> Skeleton:
    """Root, spine, neck (with translation channels), head, two arms; y up."""
    names = ("hips", "spine", "neck", "head", "arm.L", "arm.R")
    parents = np.array([-1, 0, 1, 2, 1, 1])
    offsets = scale * np.array([[0, 1.0, 0], [0, 0.2, 0], [0, 0.4, 0], [0, 0.1, 0],
                                [0.2, 0.35, 0], [-0.2, 0.35, 0]])
    channels = (POS + ROT, ROT, POS + ROT, ROT, ROT, ROT)
    return Skeleton(names, parents, offsets, channels,
                    end_site_parents=np.array([3, 4, 5]),
                    end_site_offsets=scale * np.array([[0, 0.15, 0], [arm, 0, 0], [-arm, 0, 0]]),
                    position_absolute=(False, False, True, False, False, False))


def sine_take(seconds: float = 20.0, fps: float = 24.0, seed: int = 0,
              skeleton: Skeleton | None = None, walk: float = 0.0) -> Motion:
    """Idle-like motion: per joint and axis a sum of two sinusoids with random periods.

    ``walk`` adds a floor drift (units per second) and a slow turn to the root.
    """
    sk = skeleton or small_skeleton()
    rng = np.random.default_rng(seed)
    F = int(round(seconds * fps))
    t = np.arange(F) / fps
    J = sk.n_joints
    ang = np.zeros((F, J, 3))
    for j in range(J):
        for ax in range(3):
            for _ in range(2):
                period = rng.uniform(1.5, 6.0)
                amp = rng.uniform(0.02, 0.25)
                ang[:, j, ax] += amp * np.sin(2 * np.pi * t / period + rng.uniform(0, 2 * np.pi))
    rot = quat.from_euler(ang, "ZXY")
    trans = np.broadcast_to(sk.offsets, (F, J, 3)).copy()
    trans[:, 0, 0] = 0.05 * np.sin(2 * np.pi * t / 4.3) + walk * t
    trans[:, 0, 2] = 0.04 * np.sin(2 * np.pi * t / 3.1 + 1.0)
    trans[:, 0, 1] = 1.0 + 0.01 * np.sin(2 * np.pi * t / 2.7)
    trans[:, 2, 1] = sk.offsets[2, 1] + 0.01 * np.sin(2 * np.pi * t / 3.7)
    if walk:
        turn = quat.axis_quat("Y", 0.2 * t)
        rot[:, 0] = quat.mul(turn, rot[:, 0])
    return Motion(sk, trans, rot, fps)


def transformed(m: Motion, yaw: float, shift: tuple[float, float]) -> Motion:
    """The take turned by ``yaw`` about +Y (world origin) and moved on the floor."""
    t = np.array(m.translations)
    r = np.array(m.rotations)
    q = quat.axis_quat("Y", yaw)
    t[:, 0] = quat.rotate(q, t[:, 0]) + np.array([shift[0], 0.0, shift[1]])
    r[:, 0] = quat.mul(q, r[:, 0])
    return Motion(m.skeleton, t, r, m.fps)


def idle_take(seconds: float = 60.0, fps: float = 24.0, seed: int = 0, lean: float = 0.0,
              skeleton: Skeleton | None = None, n_postures: int = 3,
              posture_seed: int = 0) -> Motion:
    """Idle-like motion: a few held postures with a slow sway, and weight shifts between them.

    Every take made with the same ``posture_seed`` uses the same ``n_postures`` postures (joint
    angles up to 0.3 rad), so such takes are close to each other; ``seed`` sets the order and
    timing of the shifts (one every 3-6 s, lasting 0.8 s) and the sway (0.01-0.03 rad, periods
    of 3-8 s). Like real idle motion the body is mostly slow and turns fastest during the
    shifts. ``lean`` (radians) adds a constant forward lean of the spine: a take with it is
    close to itself but far from the takes without.
    """
    sk = skeleton or small_skeleton()
    J = sk.n_joints
    postures = np.random.default_rng(posture_seed).uniform(-0.3, 0.3, size=(n_postures, J, 3))
    rng = np.random.default_rng(seed)
    F = int(round(seconds * fps))
    t = np.arange(F) / fps
    n_shift = int(seconds / 3.0) + 2
    when = np.cumsum(rng.uniform(3.0, 6.0, size=n_shift)) - 1.5
    order = np.cumsum(rng.integers(1, n_postures, size=n_shift + 1)) % n_postures
    i = np.searchsorted(when, t, side="right")  # shifts started by t
    s = np.clip((t - when[np.maximum(i - 1, 0)]) / 0.8, 0.0, 1.0)
    s = np.where(i > 0, s * s * (3.0 - 2.0 * s), 1.0)[:, None, None]
    prev, nxt = postures[order[np.maximum(i - 1, 0)]], postures[order[i]]
    ang = np.where(i[:, None, None] > 0, prev + s * (nxt - prev), nxt)
    amp = rng.uniform(0.01, 0.03, size=(J, 3))
    period = rng.uniform(3.0, 8.0, size=(J, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(J, 3))
    ang = ang + amp * np.sin(2 * np.pi * t[:, None, None] / period + phase)
    ang[:, 1, 1] += lean
    rot = quat.from_euler(ang, "ZXY")
    trans = np.broadcast_to(sk.offsets, (F, J, 3)).copy()
    trans[:, 0, 0] = 0.02 * np.sin(2 * np.pi * t / 7.3 + rng.uniform(0, 2 * np.pi))
    trans[:, 0, 2] = 0.02 * np.sin(2 * np.pi * t / 5.9 + rng.uniform(0, 2 * np.pi))
    trans[:, 0, 1] = 1.0
    return Motion(sk, trans, rot, fps)
