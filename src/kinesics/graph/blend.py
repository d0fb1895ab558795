"""Root alignment (heading + floor translation) and transition blend clips."""

from __future__ import annotations

import math

import numpy as np

from kinesics.graph.features import heading, rotate_y, yaw_quat
from kinesics.motion import quat


def smoothstep(k: int) -> np.ndarray:
    """Blend weights ``(k,)`` towards the destination: ``3 s^2 - 2 s^3`` at ``s = (t+1)/(k+1)``.

    Strictly inside (0, 1) and symmetric, so neither the first nor the last blend frame repeats
    a source or destination frame.
    """
    s = np.arange(1, k + 1) / (k + 1)
    return s * s * (3.0 - 2.0 * s)


def alignment(root_pos: np.ndarray, root_rot: np.ndarray, a: np.ndarray,
              b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid floor transforms that put frame ``b``'s root onto frame ``a``'s root.

    Parameters
    ----------
    root_pos : ndarray, shape (F, 3)
    root_rot : ndarray, shape (F, 4)
    a, b : ndarray of int, shape (n,)

    Returns
    -------
    yaw : ndarray, shape (n,)
        Rotation about +Y (radians).
    shift : ndarray, shape (n, 2)
        Floor translation ``(x, z)``, applied after the rotation: a point ``p`` of ``b``'s take
        maps to ``rotate_y(p, yaw) + (shift_x, 0, shift_z)``.
    """
    yaw = heading(root_rot[a]) - heading(root_rot[b])
    yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
    moved = rotate_y(root_pos[b], yaw)
    shift = (root_pos[a] - moved)[:, [0, 2]]
    return yaw, shift


def turn_root(translations: np.ndarray, rotations: np.ndarray, yaw, shift) -> None:
    """Turn the root of frames by ``yaw`` about +Y and move it by ``shift (x, z)``, in place.

    ``translations (..., F, J, 3)`` and ``rotations (..., F, J, 4)``; ``yaw`` (shape ``(...)``
    or scalar) and ``shift`` (shape ``(..., 2)``) broadcast over the leading axes, so one call
    places one clip or many. The yaw quaternion ``(cos y/2, 0, sin y/2, 0)`` is applied in
    closed form.
    """
    if np.ndim(yaw) == 0:  # one clip (the controller's hot path): plain floats
        y = float(yaw)
        c, s, ch, sh = math.cos(y), math.sin(y), math.cos(0.5 * y), math.sin(0.5 * y)
        sx, sz = float(shift[0]), float(shift[1])
    else:
        y = np.asarray(yaw, dtype=float)[..., None]
        c, s, ch, sh = np.cos(y), np.sin(y), np.cos(0.5 * y), np.sin(0.5 * y)
        shift = np.asarray(shift, dtype=float)
        sx, sz = shift[..., 0, None], shift[..., 1, None]
    x, z = translations[..., 0, 0].copy(), translations[..., 0, 2].copy()
    translations[..., 0, 0] = c * x + s * z + sx
    translations[..., 0, 2] = -s * x + c * z + sz
    w, qx, qy, qz = (rotations[..., 0, i].copy() for i in range(4))
    rotations[..., 0, 0] = ch * w - sh * qy
    rotations[..., 0, 1] = ch * qx + sh * qz
    rotations[..., 0, 2] = ch * qy + sh * w
    rotations[..., 0, 3] = ch * qz - sh * qx


def apply_transform(translations: np.ndarray, rotations: np.ndarray, yaw: float,
                    shift: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames with the root turned by ``yaw`` about +Y and moved by ``shift (x, z)``.

    Parameters
    ----------
    translations : ndarray, shape (F, J, 3)
    rotations : ndarray, shape (F, J, 4)

    Returns
    -------
    translations, rotations : new arrays of the same shapes.
    """
    t = np.array(translations)
    r = np.array(rotations)
    if yaw != 0.0 or shift[0] != 0.0 or shift[1] != 0.0:
        turn_root(t, r, yaw, shift)
    return t, r


def compose(yaw1: float, shift1: np.ndarray, yaw2: float,
            shift2: np.ndarray) -> tuple[float, np.ndarray]:
    """The transform ``T1 o T2`` (apply ``T2`` first), each given as ``(yaw, shift (x, z))``."""
    c, s = np.cos(yaw1), np.sin(yaw1)
    sx = c * shift2[0] + s * shift2[1] + shift1[0]
    sz = -s * shift2[0] + c * shift2[1] + shift1[1]
    yaw = (yaw1 + yaw2 + np.pi) % (2 * np.pi) - np.pi
    return float(yaw), np.array([sx, sz])


def blend_clip(translations: np.ndarray, rotations: np.ndarray, src: int, dst: int, k: int,
               yaw: float, shift: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` blend frames of a transition from frame ``src`` to frame ``dst``.

    Source frames ``src .. src+k-1`` are mixed with destination frames ``dst-k .. dst-1``, the
    destination's root first moved by the edge's alignment ``(yaw, shift)``; the weight of the
    destination rises by :func:`smoothstep`. Rotations are slerped, translations (root and
    non-root translation channels) interpolated linearly. Playback continues at frame ``dst``
    (in the aligned frame).

    Parameters
    ----------
    translations : ndarray, shape (F, J, 3)
        The frame store's translations.
    rotations : ndarray, shape (F, J, 4)
        The frame store's rotations.

    Returns
    -------
    translations : ndarray, shape (k, J, 3)
    rotations : ndarray, shape (k, J, 4)
    """
    t, r = blend_clips(translations, rotations, np.array([src]), np.array([dst]), k,
                       np.array([yaw], dtype=float), np.asarray(shift, dtype=float)[None])
    return t[0], r[0]


def blend_clips(translations: np.ndarray, rotations: np.ndarray, src: np.ndarray,
                dst: np.ndarray, k: int, yaw: np.ndarray,
                shift: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`blend_clip` for ``n`` transitions at once.

    Parameters
    ----------
    src, dst : ndarray of int, shape (n,)
    yaw : ndarray, shape (n,)
    shift : ndarray, shape (n, 2)

    Returns
    -------
    translations : ndarray, shape (n, k, J, 3)
    rotations : ndarray, shape (n, k, J, 4)
    """
    steps = np.arange(k)
    i0 = np.asarray(src, dtype=np.int64)[:, None] + steps  # (n, k)
    i1 = np.asarray(dst, dtype=np.int64)[:, None] - k + steps
    t0, r0 = translations[i0], rotations[i0]
    t1, r1 = translations[i1], rotations[i1]  # fancy indexing: copies, safe to modify
    turn_root(t1, r1, yaw, shift)
    w = smoothstep(k)
    t = t0 + w[None, :, None, None] * (t1 - t0)
    r = quat.slerp(r0, r1, w[None, :, None])
    return t, r


def blend_steps(translations: np.ndarray, rotations: np.ndarray, src: np.ndarray,
                dst: np.ndarray, k: int, yaw: np.ndarray, shift: np.ndarray,
                take_start: np.ndarray, chunk: int = 1024) -> tuple[np.ndarray, np.ndarray]:
    """Largest per-frame changes a walk through each transition shows, for many at once.

    The steps checked run from the source frame before the blend (``src - 1``, or ``src`` at
    a take start), through the ``k`` blend frames, to the destination frame ``dst`` (aligned).

    Parameters
    ----------
    translations, rotations : ndarray, shapes (F, J, 3), (F, J, 4)
        The frame store.
    src, dst : ndarray of int, shape (n,)
        Transition node frames.
    k : int
        Blend frames.
    yaw, shift : ndarray, shapes (n,), (n, 2)
        Alignment of each transition's destination.
    take_start : ndarray of int, shape (n,)
        First frame of each source frame's take.

    Returns
    -------
    rot_change : ndarray, shape (n,)
        Largest per-frame rotation change of any joint, radians.
    root_step : ndarray, shape (n,)
        Largest per-frame root displacement, file units.
    rot_joint : ndarray of int, shape (n,)
        The joint that turns by ``rot_change``.
    """
    n = src.shape[0]
    rot_out = np.zeros(n)
    root_out = np.zeros(n)
    joint_out = np.zeros(n, dtype=np.int64)
    w = smoothstep(k)[None, :, None]
    ts = np.arange(k)
    for s0 in range(0, n, chunk):
        sl = slice(s0, min(s0 + chunk, n))
        i, j = src[sl], dst[sl]
        m = i.shape[0]
        c, s = np.cos(yaw[sl]), np.sin(yaw[sl])
        yq = yaw_quat(yaw[sl])

        sh = shift[sl]

        def aligned(idx: np.ndarray, c=c, s=s, yq=yq, sh=sh) -> tuple[np.ndarray, np.ndarray]:
            t = translations[idx].copy()  # (m, L, J, 3)
            r = rotations[idx].copy()
            x, z = t[:, :, 0, 0].copy(), t[:, :, 0, 2].copy()
            t[:, :, 0, 0] = c[:, None] * x + s[:, None] * z + sh[:, 0][:, None]
            t[:, :, 0, 2] = -s[:, None] * x + c[:, None] * z + sh[:, 1][:, None]
            r[:, :, 0] = quat.mul(yq[:, None], r[:, :, 0])
            return t, r

        t0 = translations[i[:, None] + ts]
        r0 = rotations[i[:, None] + ts]
        t1, r1 = aligned(j[:, None] - k + ts)
        tb = t0 + w[..., None] * (t1 - t0)
        rb = quat.slerp(r0, r1, w)
        before = np.maximum(i - 1, take_start[sl])
        te, re = aligned(j[:, None])
        tseq = np.concatenate((translations[before][:, None], tb, te), axis=1)
        rseq = np.concatenate((rotations[before][:, None], rb, re), axis=1)
        ang = quat.angle_between(rseq[:, :-1], rseq[:, 1:]).max(axis=1)  # (m, J)
        joint_out[sl] = np.argmax(ang, axis=1)
        rot_out[sl] = ang[np.arange(m), joint_out[sl]]
        step = np.linalg.norm(np.diff(tseq[:, :, 0], axis=1), axis=-1)
        root_out[sl] = step.max(axis=1)
    return rot_out, root_out, joint_out
