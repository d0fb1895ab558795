"""Per-frame features of the Lee et al. frame distance and its matrix-multiply screen.

The distance between frames ``a`` and ``b`` is

``D(a, b) = sum_k w_k theta_k(a, b)^2 + |u_a - u_b|^2``

where ``theta_k`` is the geodesic angle between the two local rotations of joint ``k`` (the
root's rotation with its heading about Y removed), and ``u`` stacks the velocity and translation
terms: ``tau * sqrt(w_k) * omega_k`` (joint angular velocity, rad/s, in the joint's own frame),
root height and root velocity in the heading frame, and non-root translation channels (both
divided by half the skeleton size, so the distance is unit-free). The root's floor position and
heading do not enter, so moving or turning a whole take leaves every distance unchanged.

The screen replaces ``theta^2`` by ``4 sin^2(theta / 2) = 4 (1 - <q_a, q_b>^2)``, which ranks pairs
per joint exactly like ``theta`` (it is monotonic in theta on ``[0, pi]``), is never larger than
``theta^2`` and equals it to second order. ``<q_a, q_b>^2`` is the dot product of the 10 distinct
entries of ``q q^T`` (off-diagonal entries scaled by sqrt 2), so the whole screen is a squared
Euclidean distance between embedding vectors ``e``: ``S(a, b) = |e_a - e_b|^2``, computed for a
block of pairs by one matrix product.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kinesics.errors import GraphError
from kinesics.graph.config import GraphConfig
from kinesics.motion import quat
from kinesics.motion.motion import Motion
from kinesics.motion.skeleton import Skeleton

_SQRT2 = np.sqrt(2.0)


# ---------------------------------------------------------------------- heading helpers
def heading(q: np.ndarray) -> np.ndarray:
    """Heading angle (radians, about +Y) of rotations ``q (..., 4)``: the yaw of local +Z.

    Falls back to the local +X axis when +Z points (almost) straight up or down.
    """
    f = quat.rotate(q, np.array([0.0, 0.0, 1.0]))
    g = quat.rotate(q, np.array([1.0, 0.0, 0.0]))
    deg = f[..., 0] ** 2 + f[..., 2] ** 2 < 1e-12
    psi = np.arctan2(f[..., 0], f[..., 2])
    if np.any(deg):
        psi = np.where(deg, np.arctan2(-g[..., 2], g[..., 0]), psi)
    return psi


def yaw_quat(psi: np.ndarray | float) -> np.ndarray:
    """Quaternions ``(..., 4)`` of rotations by ``psi`` radians about +Y."""
    return quat.axis_quat("Y", np.asarray(psi, dtype=float))


def rotate_y(v: np.ndarray, psi: np.ndarray | float) -> np.ndarray:
    """Rotate vectors ``v (..., 3)`` by ``psi`` radians about +Y (``psi`` broadcasts)."""
    c, s = np.cos(psi), np.sin(psi)
    out = np.empty(np.broadcast_shapes(np.shape(v), np.shape(c) + (3,)))
    out[..., 0] = c * v[..., 0] + s * v[..., 2]
    out[..., 1] = v[..., 1]
    out[..., 2] = -s * v[..., 0] + c * v[..., 2]
    return out


# ---------------------------------------------------------------------- weights
def default_joint_weights(skeleton: Skeleton) -> np.ndarray:
    """Default joint weights ``(J,)``: square root of the share of bone length below a joint.

    Turning joint ``k`` by ``theta`` moves everything below it, so a joint weighs more the more
    bone length (bones and End Site segments of its subtree) hangs below it; the root weighs 1.
    The square root keeps joints that carry a short chain, like the neck carrying the head, from
    counting for almost nothing (a head turn is very visible). Joints that move nothing weigh 0.
    """
    J = skeleton.n_joints
    own = np.zeros(J)  # length of the bones starting at each joint (to children / End Sites)
    parents = skeleton.parents
    seg = np.linalg.norm(skeleton.offsets, axis=1)
    for j in range(1, J):
        own[parents[j]] += seg[j]
    if len(skeleton.end_site_parents):
        np.add.at(own, skeleton.end_site_parents,
                  np.linalg.norm(skeleton.end_site_offsets, axis=1))
    sub = own.copy()
    for j in range(J - 1, 0, -1):
        sub[parents[j]] += sub[j]
    total = sub[0]
    if total <= 0:
        return np.ones(J)
    return np.sqrt(sub / total)


def joint_weights(skeleton: Skeleton, config: GraphConfig) -> np.ndarray:
    """Default weights with ``config.joint_weights`` overrides applied (by joint name)."""
    w = default_joint_weights(skeleton)
    for name, v in (config.joint_weights or {}).items():
        if name not in skeleton.names:
            raise GraphError(f"joint_weights names {name!r}, which is not a joint of the "
                             f"skeleton (joints: {', '.join(skeleton.names)})")
        w[skeleton.names.index(name)] = float(v)
    if not np.any(w > 0):
        raise GraphError("all joint weights are zero: the frame distance would be empty")
    return w


# ---------------------------------------------------------------------- features
@dataclass(frozen=True, eq=False)
class FrameFeatures:
    """Everything the frame distance needs, for all frames of all takes.

    Attributes
    ----------
    rotations : ndarray, shape (F, J, 4)
        Local joint rotations, the root's with its heading removed (float64).
    weights : ndarray, shape (J,)
        Joint weights of the rotation terms.
    vectors : ndarray, shape (F, M)
        Velocity and translation terms, already weighted (float64).
    right : ndarray, shape (F, K)
        GEMM factor of the screen: ``S[a, b] = left[a] @ right[b]`` (``config.dtype``), with
        ``left`` made from it row by row (:meth:`left_rows`), so it is never held whole.
    take : ndarray of int, shape (F,)
        Take index of each frame.
    take_offsets : ndarray of int, shape (T + 1,)
        Take ``t`` is frames ``[take_offsets[t], take_offsets[t + 1])``.
    exclude_frames : int
        Same-take pairs closer than this are never transitions.
    window : int
        Frames per window of the candidate search (:mod:`kinesics.graph.search`); 0 before
        the windows are made.
    copies : ndarray of int64, optional
        Sorted keys ``i * n_windows + j`` (both orders) of the window pairs that are copies of
        each other (:func:`kinesics.graph.search.copy_pairs`): never transitions either.
    """

    rotations: np.ndarray
    weights: np.ndarray
    vectors: np.ndarray
    right: np.ndarray
    take: np.ndarray
    take_offsets: np.ndarray
    exclude_frames: int
    window: int = 0
    copies: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        """Number of frames ``F``."""
        return int(self.rotations.shape[0])

    def left_rows(self, rows: np.ndarray | slice) -> np.ndarray:
        """Rows of the screen's other GEMM factor (:func:`left_of`)."""
        return left_of(self.right[rows])

    def excluded(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Bool mask: pairs that may not be transitions (same take, closer than the window, or
        in two windows that are copies)."""
        return excluded_pairs(self.take, self.exclude_frames, self.window, self.copies, a, b)


def excluded_pairs(take: np.ndarray, exclude_frames: int, window: int,
                   copies: np.ndarray | None, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Bool mask of the frame pairs ``(a, b)`` that may not be transitions: one take and closer
    than ``exclude_frames``, or in window pairs listed in ``copies`` (keys
    ``(a // window) * n_windows + b // window``, sorted)."""
    a = np.asarray(a)
    b = np.asarray(b)
    out = (take[a] == take[b]) & (np.abs(a - b) < exclude_frames)
    if copies is not None and copies.shape[0] and window > 0:
        n = -(-int(take.shape[0]) // int(window))
        key = (a // window) * n + b // window
        pos = np.minimum(np.searchsorted(copies, key), copies.shape[0] - 1)
        out |= copies[pos] == key
    return out


def left_of(right: np.ndarray) -> np.ndarray:
    """The screen's factor ``left = [-2 Z, |Z|^2, 1]`` of rows ``right = [Z, 1, |Z|^2]``
    (``(n, r + 2)``, same dtype): bit-identical to computing it from ``Z`` (a power-of-two
    scaling and a copy), so only ``right`` is stored (it halves the screen's memory)."""
    left = np.empty_like(right)
    np.multiply(right[:, :-2], -2.0, out=left[:, :-2])
    left[:, -2] = right[:, -1]
    left[:, -1] = 1.0
    return left


def quat_outer(q: np.ndarray) -> np.ndarray:
    """The 10 distinct entries of ``q q^T`` (off-diagonals times sqrt 2), shape ``(..., 10)``.

    ``quat_outer(a) @ quat_outer(b) == (a @ b) ** 2`` for quaternions ``a, b``.
    """
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack((w * w, x * x, y * y, z * z,
                     _SQRT2 * w * x, _SQRT2 * w * y, _SQRT2 * w * z,
                     _SQRT2 * x * y, _SQRT2 * x * z, _SQRT2 * y * z), axis=-1)


def _take_terms(m: Motion, w: np.ndarray, tau: float, pos_scale: float,
                pos_weight: float) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (root heading removed) and weighted vector terms of one take."""
    sk = m.skeleton
    rot = np.array(m.rotations)
    psi = heading(rot[:, 0])
    rot[:, 0] = quat.mul(yaw_quat(-psi), rot[:, 0])
    omega = m.angular_velocity()  # body frame: invariant to a global heading change
    parts = [(tau * np.sqrt(w))[None, :, None] * omega]
    root_w = np.sqrt(pos_weight * w[0])
    vel = rotate_y(m.root_velocity(), -psi)
    parts.append((root_w / pos_scale) * m.root_pos[:, 1:2][:, None, :])
    parts.append((root_w * tau / pos_scale) * vel[:, None, :])
    moving = [j for j in range(1, sk.n_joints) if sk.has_position_channels(j)]
    if moving:
        tj = m.translations[:, moving]
        sw = np.sqrt(pos_weight * w[moving])[None, :, None]
        dt = np.gradient(tj, axis=0) * m.fps if m.n_frames > 1 else np.zeros_like(tj)
        parts.append(sw / pos_scale * tj)
        parts.append(sw * tau / pos_scale * dt)
    vec = np.concatenate([p.reshape(m.n_frames, -1) for p in parts], axis=1)
    return rot, vec


def compute_features(takes: Sequence[Motion], config: GraphConfig | None = None) -> FrameFeatures:
    """Frame features of takes that share one skeleton (the first take's) and frame rate.

    Parameters
    ----------
    takes : sequence of Motion
        The takes, already on one skeleton (see :func:`kinesics.graph.build_graph`).
    config : GraphConfig, optional

    Returns
    -------
    FrameFeatures
        Features of the concatenated frames (take after take).
    """
    config = config or GraphConfig()
    if not takes:
        raise GraphError("no takes given")
    sk = takes[0].skeleton
    fps = takes[0].fps
    w = joint_weights(sk, config)
    tau = config.tau_s
    pos_scale = 0.5 * sk.size()
    rots, vecs = [], []
    for m in takes:
        r, v = _take_terms(m, w, tau, pos_scale, config.position_weight)
        rots.append(r)
        vecs.append(v)
    rot = np.concatenate(rots)
    vec = np.concatenate(vecs)
    lengths = np.array([m.n_frames for m in takes])
    offsets = np.concatenate(([0], np.cumsum(lengths))).astype(np.int64)
    take = np.repeat(np.arange(len(takes)), lengths)
    F = rot.shape[0]
    jw = np.flatnonzero(w > 0)
    dtype = np.dtype(config.dtype)
    if F <= _CHUNK:
        emb = _embedding(rot, vec, w, jw, 0, F)
        emb -= emb.mean(axis=0)
        Z = _principal_coordinates(emb, config.screen_rank_tol)
        del emb
        right = _factors(Z, dtype)
    else:
        # in chunks: the embedding (about 3 KB per frame for 19 joints) is never held whole;
        # its scatter matrix is summed chunk by chunk and each chunk projected on its axes
        K0 = 10 * jw.shape[0] + vec.shape[1]
        total = np.zeros(K0)
        for a in range(0, F, _CHUNK):
            total += _embedding(rot, vec, w, jw, a, min(a + _CHUNK, F)).sum(axis=0)
        mean = total / F
        scatter = np.zeros((K0, K0))
        for a in range(0, F, _CHUNK):
            e = _embedding(rot, vec, w, jw, a, min(a + _CHUNK, F)) - mean
            scatter += e.T @ e
        P = _axes(scatter, config.screen_rank_tol)
        right = np.empty((F, P.shape[1] + 2), dtype=dtype)
        for a in range(0, F, _CHUNK):
            b = min(a + _CHUNK, F)
            right[a:b] = _factors(
                (_embedding(rot, vec, w, jw, a, b) - mean) @ P, dtype)
    excl = int(np.ceil(config.exclude_s * fps - 1e-9))
    return FrameFeatures(rotations=rot, weights=w, vectors=vec, right=right,
                         take=take, take_offsets=offsets, exclude_frames=excl)


#: Frames per chunk when the features of many frames are computed (one chunk below that).
_CHUNK = 131072


def _embedding(rot: np.ndarray, vec: np.ndarray, w: np.ndarray, jw: np.ndarray, a: int,
               b: int) -> np.ndarray:
    """Rows ``a .. b-1`` of the screen's embedding ``(b - a, 10 J' + M)``: the weighted
    entries of ``q q^T`` of the joints ``jw`` (weight > 0), then the vector terms."""
    emb = np.empty((b - a, 10 * jw.shape[0] + vec.shape[1]))
    sw = np.sqrt(2.0 * w[jw])
    q = rot[a:b][:, jw]
    pairs = [(0, 0), (1, 1), (2, 2), (3, 3), (0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    for c, (u, v) in enumerate(pairs):
        scale = sw if u == v else sw * _SQRT2
        np.multiply(q[..., u] * q[..., v], scale, out=emb[:, c:10 * jw.shape[0]:10])
    emb[:, 10 * jw.shape[0]:] = vec[a:b]
    return emb


def _factors(Z: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """The GEMM factor ``right = [Z, 1, |Z|^2]`` (``left`` follows from it, :func:`left_of`)."""
    right = np.empty((Z.shape[0], Z.shape[1] + 2), dtype=dtype)
    right[:, :-2] = Z
    right[:, -2] = 1.0
    right[:, -1] = np.einsum("ij,ij->i", Z, Z)
    return right


def _axes(scatter: np.ndarray, rank_tol: float) -> np.ndarray:
    """Eigenvectors ``(K, r)`` of a scatter matrix whose eigenvalues exceed ``rank_tol`` of
    the largest (increasing eigenvalue), at least one."""
    ev, V = np.linalg.eigh(scatter)
    top = ev[-1] if ev.size and ev[-1] > 0 else 1.0
    P = V[:, ev > rank_tol * top]
    return V[:, -1:] if P.shape[1] == 0 else P


def _principal_coordinates(emb: np.ndarray, rank_tol: float) -> np.ndarray:
    """Coordinates ``(F, r)`` of the centred rows of ``emb (F, K)`` on the directions they
    span (singular values squared above ``rank_tol`` of the largest).

    An orthogonal projection: pairwise distances are unchanged up to that tolerance and never
    increased, and the matrix products of the screen get much cheaper. Computed from the
    smaller of the two scatter matrices, ``K x K`` or ``F x F`` (the same nonzero spectrum), so
    the cost is ``min(F, K)^2 max(F, K)``: a deep skeleton with few frames stays cheap.
    """
    F, K = emb.shape
    if F < K:
        ev, U = np.linalg.eigh(emb @ emb.T)
        top = ev[-1] if ev.size and ev[-1] > 0 else 1.0
        keep = ev > rank_tol * top
        if not keep.any():
            keep[-1] = True
        return U[:, keep] * np.sqrt(np.maximum(ev[keep], 0.0))
    return emb @ _axes(emb.T @ emb, rank_tol)


def exact_distance(features: FrameFeatures, a: np.ndarray, b: np.ndarray,
                   chunk: int = 32768) -> np.ndarray:
    """Exact Lee distance ``D(a[i], b[i])`` (geodesic angles) for index pairs, shape ``(n,)``."""
    a = np.asarray(a, dtype=np.int64).reshape(-1)
    b = np.asarray(b, dtype=np.int64).reshape(-1)
    out = np.empty(a.shape[0])
    w = features.weights
    for s in range(0, a.shape[0], chunk):
        ia, ib = a[s:s + chunk], b[s:s + chunk]
        qa, qb = features.rotations[ia], features.rotations[ib]
        d = np.abs(np.sum(qa * qb, axis=-1))
        th = 2.0 * np.arctan2(np.sqrt(np.maximum(1.0 - d * d, 0.0)), d)
        dv = features.vectors[ia] - features.vectors[ib]
        out[s:s + chunk] = th * th @ w + np.sum(dv * dv, axis=1)
    return out


def screen_distance_pairs(features: FrameFeatures, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The screen ``S(a[i], b[i])`` in float64 from its definition (for checks), shape ``(n,)``."""
    a = np.asarray(a, dtype=np.int64).reshape(-1)
    b = np.asarray(b, dtype=np.int64).reshape(-1)
    d = np.sum(features.rotations[a] * features.rotations[b], axis=-1)
    dv = features.vectors[a] - features.vectors[b]
    return 4.0 * (1.0 - d * d) @ features.weights + np.sum(dv * dv, axis=1)
