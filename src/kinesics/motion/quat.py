"""Vectorised unit-quaternion math.

Quaternions are arrays whose last axis holds ``(w, x, y, z)``; every function broadcasts over
the leading axes, so a whole take (frames x joints) is one call. Angles are radians.

Euler conventions follow BVH: an order such as ``"ZXY"`` means the rotation
``R = Rz(a0) @ Rx(a1) @ Ry(a2)`` (intrinsic, first channel outermost), with ``angles[..., i]``
the angle about axis ``order[i]``.
"""

from __future__ import annotations

import numpy as np

from kinesics.errors import KinesicsError

_AXIS = {"X": 0, "Y": 1, "Z": 2}
EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


def identity(shape: tuple[int, ...] = ()) -> np.ndarray:
    """Identity quaternions of the given leading shape, shape ``shape + (4,)``."""
    q = np.zeros(tuple(shape) + (4,))
    q[..., 0] = 1.0
    return q


def normalize(q: np.ndarray) -> np.ndarray:
    """Scale quaternions to unit length; a zero quaternion becomes the identity."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    out = np.divide(q, n, out=np.zeros_like(q), where=n > 0)
    zero = n[..., 0] == 0
    if np.any(zero):
        out[zero] = (1.0, 0.0, 0.0, 0.0)
    return out


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``), broadcasting."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def conj(q: np.ndarray) -> np.ndarray:
    """Conjugate ``(w, -x, -y, -z)``: the inverse of a unit quaternion."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def inv(q: np.ndarray) -> np.ndarray:
    """Multiplicative inverse (conjugate over squared norm)."""
    q = np.asarray(q, dtype=float)
    return conj(q) / np.sum(q * q, axis=-1, keepdims=True)


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)``."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def log(q: np.ndarray) -> np.ndarray:
    """Quaternion logarithm of unit quaternions: ``axis * angle / 2``, shape ``(..., 3)``."""
    q = np.asarray(q, dtype=float)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    half = np.arctan2(s, q[..., 0])
    scale = np.where(s > 1e-12, half / np.where(s > 1e-12, s, 1.0), 1.0 / np.where(
        np.abs(q[..., 0]) > 0, q[..., 0], 1.0))
    return v * scale[..., None]


def exp(v: np.ndarray) -> np.ndarray:
    """Quaternion exponential of pure-vector quaternions ``v (..., 3)``: inverse of :func:`log`."""
    v = np.asarray(v, dtype=float)
    half = np.linalg.norm(v, axis=-1)
    sinc = np.where(half > 1e-12, np.sin(half) / np.where(half > 1e-12, half, 1.0),
                    1.0 - half * half / 6.0)
    return np.concatenate((np.cos(half)[..., None], v * sinc[..., None]), axis=-1)


def to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vector ``axis * angle`` (angle in ``[0, pi]``) of unit quaternions."""
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., :1] < 0, -q, q)
    return 2.0 * log(q)


def from_rotvec(r: np.ndarray) -> np.ndarray:
    """Unit quaternions of rotation vectors ``axis * angle``."""
    return exp(0.5 * np.asarray(r, dtype=float))


def from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternions rotating by ``angle`` (radians) about unit ``axis (..., 3)``."""
    axis = np.asarray(axis, dtype=float)
    angle = np.asarray(angle, dtype=float)
    half = 0.5 * angle
    return np.concatenate((np.cos(half)[..., None], axis * np.sin(half)[..., None]), axis=-1)


def angle(q: np.ndarray) -> np.ndarray:
    """Rotation angle in ``[0, pi]`` of unit quaternions."""
    q = np.asarray(q, dtype=float)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Geodesic angle in ``[0, pi]`` between rotations ``a`` and ``b``."""
    return angle(mul(conj(a), b))


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation along the shortest arc; ``t`` broadcasts over ``(...)``."""
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    t = np.asarray(t, dtype=float)
    d = np.sum(q0 * q1, axis=-1)
    q1 = np.where((d < 0)[..., None], -q1, q1)
    d = np.abs(d)
    d = np.minimum(d, 1.0)
    theta = np.arccos(d)
    s = np.sin(theta)
    small = s < 1e-9
    safe = np.where(small, 1.0, s)
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(small, t, np.sin(t * theta) / safe)
    return normalize(w0[..., None] * q0 + w1[..., None] * q1)


def make_continuous(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip signs along ``axis`` so that consecutive quaternions have a non-negative dot product.

    ``q`` and ``-q`` are the same rotation; interpolation and finite differences need the
    sign chosen consistently over time.
    """
    q = np.moveaxis(np.asarray(q, dtype=float), axis, 0)
    if q.shape[0] < 2:
        return np.moveaxis(q.copy(), 0, axis)
    d = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.cumsum(d < 0, axis=0) % 2
    sign = np.concatenate((np.ones((1,) + flips.shape[1:]), 1.0 - 2.0 * flips), axis=0)
    return np.moveaxis(q * sign[..., None], 0, axis)


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - w * z)
    m[..., 0, 2] = 2 * (x * z + w * y)
    m[..., 1, 0] = 2 * (x * y + w * z)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - w * x)
    m[..., 2, 0] = 2 * (x * z - w * y)
    m[..., 2, 1] = 2 * (y * z + w * x)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternions (``w >= 0``) of rotation matrices ``(..., 3, 3)``.

    Uses the numerically stable branch per element (largest diagonal term).
    """
    m = np.asarray(m, dtype=float)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    cands = np.stack((tr, m00, m11, m22), axis=-1)
    k = np.argmax(cands, axis=-1)
    q = np.empty(m.shape[:-2] + (4,))
    # branch w
    s = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    qw = np.stack((0.25 * s, (m[..., 2, 1] - m[..., 1, 2]) / s, (m[..., 0, 2] - m[..., 2, 0]) / s,
                   (m[..., 1, 0] - m[..., 0, 1]) / s), axis=-1)
    s = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 1e-300)) * 2.0
    qx = np.stack(((m[..., 2, 1] - m[..., 1, 2]) / s, 0.25 * s, (m[..., 0, 1] + m[..., 1, 0]) / s,
                   (m[..., 0, 2] + m[..., 2, 0]) / s), axis=-1)
    s = np.sqrt(np.maximum(1.0 - m00 + m11 - m22, 1e-300)) * 2.0
    qy = np.stack(((m[..., 0, 2] - m[..., 2, 0]) / s, (m[..., 0, 1] + m[..., 1, 0]) / s, 0.25 * s,
                   (m[..., 1, 2] + m[..., 2, 1]) / s), axis=-1)
    s = np.sqrt(np.maximum(1.0 - m00 - m11 + m22, 1e-300)) * 2.0
    qz = np.stack(((m[..., 1, 0] - m[..., 0, 1]) / s, (m[..., 0, 2] + m[..., 2, 0]) / s,
                   (m[..., 1, 2] + m[..., 2, 1]) / s, 0.25 * s), axis=-1)
    for i, cand in enumerate((qw, qx, qy, qz)):
        sel = k == i
        q[sel] = cand[sel]
    q = np.where(q[..., :1] < 0, -q, q)
    return normalize(q)


def _check_order(order: str) -> str:
    order = order.upper()
    if order not in EULER_ORDERS:
        raise KinesicsError(
            f"unknown Euler order {order!r}: expected one of {', '.join(EULER_ORDERS)}"
        )
    return order


def axis_quat(axis: str, angle_rad: np.ndarray) -> np.ndarray:
    """Quaternions of rotations by ``angle_rad`` about the coordinate axis ``"X"|"Y"|"Z"``."""
    angle_rad = np.asarray(angle_rad, dtype=float)
    q = np.zeros(angle_rad.shape + (4,))
    q[..., 0] = np.cos(0.5 * angle_rad)
    q[..., 1 + _AXIS[axis]] = np.sin(0.5 * angle_rad)
    return q


def from_euler(angles: np.ndarray, order: str) -> np.ndarray:
    """Unit quaternions of Euler angles ``(..., 3)`` (radians) in the given order.

    ``angles[..., i]`` is the angle about axis ``order[i]``; the rotation is
    ``R(order[0]) R(order[1]) R(order[2])``, as BVH channel order prescribes.
    """
    order = _check_order(order)
    angles = np.asarray(angles, dtype=float)
    q = axis_quat(order[0], angles[..., 0])
    q = mul(q, axis_quat(order[1], angles[..., 1]))
    return mul(q, axis_quat(order[2], angles[..., 2]))


def to_euler(q: np.ndarray, order: str, reference: np.ndarray | None = None) -> np.ndarray:
    """Euler angles ``(..., 3)`` in radians of unit quaternions, inverse of :func:`from_euler`.

    Parameters
    ----------
    q : ndarray, shape (..., 4)
        Unit quaternions.
    order : str
        One of :data:`EULER_ORDERS`.
    reference : ndarray, shape (..., 3), optional
        Angles to stay close to. Every rotation has two Euler triples (plus multiples of 2 pi);
        with a reference the triple nearest to it is returned, unwrapped by whole turns, so that
        e.g. a BVH channel that runs past 180 degrees is reproduced. Without one, the middle
        angle lies in ``[-pi/2, pi/2]`` and the others in ``(-pi, pi]``.
    """
    order = _check_order(order)
    i, j, k = (_AXIS[c] for c in order)
    s = 1.0 if (j - i) % 3 == 1 else -1.0
    m = to_matrix(normalize(q))  # a slightly non-unit q (after blending) must not skew angles
    rik = m[..., i, k]
    ci = np.hypot(m[..., i, i], m[..., i, j])
    b = np.arctan2(s * rik, ci)
    lock = ci < 1e-9
    a = np.arctan2(-s * m[..., j, k], m[..., k, k])
    c = np.arctan2(-s * m[..., i, j], m[..., i, i])
    if np.any(lock):
        # Gimbal lock: only a + s*c (or a - s*c) is defined; put it all in a.
        a_lock = np.arctan2(s * m[..., k, j], m[..., j, j])
        a = np.where(lock, a_lock, a)
        c = np.where(lock, 0.0, c)
    out = np.stack((a, b, c), axis=-1)
    if reference is None:
        return out
    ref = np.asarray(reference, dtype=float)
    alt = np.stack((a + np.pi, np.pi - b, c + np.pi), axis=-1)
    best = None
    best_d = None
    for cand in (out, alt):
        cand = cand + 2.0 * np.pi * np.round((ref - cand) / (2.0 * np.pi))
        d = np.sum((cand - ref) ** 2, axis=-1)
        if best is None:
            best, best_d = cand, d
        else:
            take = d < best_d
            best = np.where(take[..., None], cand, best)
            best_d = np.where(take, d, best_d)
    return best


def to_euler_continuous(q: np.ndarray, order: str, first_reference: np.ndarray | None = None,
                        axis: int = 0) -> np.ndarray:
    """Euler angles along a time ``axis`` that stay continuous from frame to frame.

    Each frame takes the Euler triple (of the two, unwrapped by whole turns) nearest to the
    previous frame's, so the curves have no 360-degree wraps or branch flips. ``first_reference``
    steers frame 0 (for example the angles a BVH file held).
    """
    order = _check_order(order)
    q = np.moveaxis(np.asarray(q, dtype=float), axis, 0)
    base = to_euler(q, order)
    if q.shape[0] == 0:
        return np.moveaxis(base, 0, axis)
    ref0 = base[0] if first_reference is None else np.asarray(first_reference, dtype=float)
    first = to_euler(q[0], order, reference=ref0)
    # Fast path: unwrap the principal branch; valid while the middle angle stays inside
    # (-pi/2, pi/2), i.e. while the principal branch is itself continuous.
    seq = np.concatenate((first[None], base[1:]), axis=0)
    un = np.unwrap(seq, axis=0)
    steps = np.abs(np.diff(un, axis=0))
    if steps.size == 0 or np.max(steps) < 0.5 * np.pi:
        return np.moveaxis(un, 0, axis)
    # Slow path (a branch flip somewhere): choose frame by frame.
    alt_all = np.stack((base[..., 0] + np.pi, np.pi - base[..., 1], base[..., 2] + np.pi),
                       axis=-1)
    two_pi = 2.0 * np.pi
    out = np.empty_like(base)
    out[0] = ref = first
    for f in range(1, q.shape[0]):
        c0 = base[f] + two_pi * np.round((ref - base[f]) / two_pi)
        c1 = alt_all[f] + two_pi * np.round((ref - alt_all[f]) / two_pi)
        d0 = np.sum((c0 - ref) ** 2, axis=-1)
        d1 = np.sum((c1 - ref) ** 2, axis=-1)
        ref = np.where((d1 < d0)[..., None], c1, c0)
        out[f] = ref
    return np.moveaxis(out, 0, axis)
