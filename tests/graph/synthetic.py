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
