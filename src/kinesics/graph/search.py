"""Candidate search: where transitions can be, found without scoring every pair of frames.

The exact build (:func:`kinesics.graph.distance.all_minima`) scores all ``F^2 / 2`` pairs. Its
transitions come through a thinning (:func:`kinesics.graph.build._thin`) that keeps, for every
*window* of ``w`` source frames (``w`` = the node spacing ``min_clip``), the best candidate per
destination window and the best ``2 * max_transitions_per_node`` destination windows. So only
the few nearest destination windows of every source window matter, and those are found here:

1. **Windows.** Frames are cut into windows of ``w`` frames (``window_frames``); each is
   represented by its centre frame.
2. **Coarse neighbours** (:func:`coarse_neighbours`): for every window, the ``M`` windows whose
   centres are nearest by the screen (``candidate_windows``; the window's own exclusion zone
   left out). ``method="index"`` queries a k-d tree (:class:`sklearn.neighbors.KDTree`) over the
   centres' coordinates on the ``index_dims`` directions of largest variance (an orthogonal
   projection: it never overestimates a distance), asks for ``2 M`` and keeps the ``M`` nearest
   by the full screen; ``O(F log F)``. ``method="exact"`` multiplies all window centres
   (``(F / w)^2``, the exact build's way of finding copies).
3. **Copies** (:func:`copy_pairs`): near-duplicate material (augmented variants of one take,
   a performance repeated in a joined take) sits closer to its copy than any other motion does
   and would fill every window's neighbour list, the thresholds and the per-node caps with
   jumps to the same moment of a copy. A window pair is a *copy* when the motion around both
   tracks: at every window step ``d`` up to twice the exclusion window (``exclude_s``) before
   and after, some window near ``j + d`` is nearer to ``i + d`` than ``tau``, the distance a
   take's own motion moves in ``exclude_s`` (:func:`copy_tolerance`). Copies are
   excluded like the frames of one take closer than ``exclude_s`` ("nearly the same place").
4. **Fine blocks** (:func:`block_minima`): every window pair of the lists (not a copy) is one
   block of ``w x w`` frames; its local minima of the screen below the threshold are found
   exactly as :func:`~kinesics.graph.distance.minima_block` finds them (a 1-frame halo, the
   same neighbourhood and tie rules), batched.

The coverage pass's nearest-neighbour queries use the same lists
(:func:`restricted_neighbours`): a query frame's partners are sought in its window's ``M``
neighbour windows (with a full scan for the few queries that find none there).

Every step is a pure function of a :class:`Screen` (the features a task needs, shipped once to
each worker) and a range of windows, so an engine (:mod:`kinesics.graph.engine`) can run the
steps in other processes or on a Dask cluster with identical results.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from kinesics.graph.distance import _AFTER, _NEIGHBOURS, Minima
from kinesics.graph.features import excluded_pairs, left_of


@dataclass(frozen=True, eq=False)
class Screen:
    """What the distance tasks need: the screen's GEMM factor and the frames' takes.

    Attributes
    ----------
    right : ndarray, shape (F, r + 2)
        ``FrameFeatures.right``: ``[Z, 1, |Z|^2]`` with ``Z`` the principal coordinates
        (columns by increasing variance). ``left = [-2 Z, |Z|^2, 1]`` is derived from it
        exactly, row by row where needed (:meth:`left_rows`).
    take : ndarray of int, shape (F,)
    take_offsets : ndarray of int, shape (T + 1,)
    exclude_frames : int
    window : int
        Frames per window (0: no windows yet).
    copies : ndarray of int64, shape (n,), optional
        Sorted keys ``i * n_windows + j`` of the copy window pairs, both orders.
    """

    right: np.ndarray
    take: np.ndarray
    take_offsets: np.ndarray
    exclude_frames: int
    window: int = 0
    copies: np.ndarray | None = None

    @classmethod
    def of(cls, features) -> Screen:
        """The screen of :class:`~kinesics.graph.features.FrameFeatures` (sharing its
        arrays)."""
        return cls(right=features.right, take=features.take,
                   take_offsets=features.take_offsets,
                   exclude_frames=int(features.exclude_frames),
                   window=int(getattr(features, "window", 0)),
                   copies=getattr(features, "copies", None))

    @property
    def n_frames(self) -> int:
        return int(self.right.shape[0])

    def left_rows(self, rows: np.ndarray | slice) -> np.ndarray:
        """Rows of ``[-2 Z, |Z|^2, 1]`` (:func:`~kinesics.graph.features.left_of`)."""
        return left_of(self.right[rows])

    def excluded(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Pairs that may not be transitions: one take closer than the exclusion window, or a
        copy window pair."""
        return excluded_pairs(self.take, self.exclude_frames, self.window, self.copies, a, b)


def n_windows(n_frames: int, window: int) -> int:
    """Number of windows of ``window`` frames covering ``n_frames`` frames."""
    return -(-int(n_frames) // int(window))


def centres(n_frames: int, window: int) -> np.ndarray:
    """Centre frame of every window, shape ``(n_windows,)``."""
    return np.minimum(np.arange(n_windows(n_frames, window)) * window + window // 2,
                      n_frames - 1)


def pair_screen(screen: Screen, a: np.ndarray, b: np.ndarray, chunk: int = 65536) -> np.ndarray:
    """The screen ``S(a[i], b[i])`` from the GEMM factors (the same products as the blocks),
    shape ``(n,)``, in the screen's dtype."""
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    out = np.empty(a.shape[0], dtype=screen.right.dtype)
    R = screen.right
    for s in range(0, a.shape[0], chunk):
        out[s:s + chunk] = np.einsum("ij,ij->i", screen.left_rows(a[s:s + chunk]),
                                     R[b[s:s + chunk]])
    return out


# ---------------------------------------------------------------------- coarse neighbours
@dataclass(frozen=True)
class CoarseIndex:
    """A k-d tree over the window centres' leading principal coordinates."""

    tree: object
    dims: int


def build_index(screen: Screen, dims: int) -> CoarseIndex:
    """The k-d tree of :func:`coarse_neighbours` (``method="index"``)."""
    from sklearn.neighbors import KDTree

    c = centres(screen.n_frames, screen.window)
    r = screen.right.shape[1] - 2
    d = max(1, min(int(dims), r))
    P = np.ascontiguousarray(screen.right[c, r - d:r], dtype=np.float64)
    return CoarseIndex(KDTree(P, leaf_size=40), d)


def coarse_task(shared: tuple[Screen, CoarseIndex | None],
                item: tuple[tuple[int, int], int]) -> tuple[np.ndarray, np.ndarray]:
    """:func:`coarse_neighbours` for the windows ``rows[0] .. rows[1] - 1`` with ``item =
    (rows, M)`` (a task)."""
    screen, index = shared
    rows, M = item
    w = screen.window
    c = centres(screen.n_frames, w)
    n = c.shape[0]
    i0, i1 = rows
    q = np.arange(i0, i1)
    take = screen.take
    excl = screen.exclude_frames
    if index is None:
        S = screen.left_rows(c[q]) @ np.ascontiguousarray(screen.right[c].T)
        cand = np.broadcast_to(np.arange(n), S.shape)
    else:
        r = screen.right.shape[1] - 2
        P = np.asarray(screen.right[c[q], r - index.dims:r], dtype=np.float64)
        K = min(n, 2 * M + 2 * (excl // max(w, 1)) + 3)
        cand = index.tree.query(P, k=K, return_distance=False, sort_results=False)
        S = pair_screen(screen, np.repeat(c[q], K), c[cand.ravel()]).reshape(cand.shape)
    bad = (take[c[q]][:, None] == take[c[cand]]) & (np.abs(c[q][:, None] - c[cand]) < excl)
    bad |= cand == q[:, None]
    S = np.where(bad, np.inf, S)
    m = min(M, S.shape[1])
    part = np.argpartition(S, m - 1, axis=1)[:, :m] if m < S.shape[1] else \
        np.broadcast_to(np.arange(S.shape[1]), (len(q), S.shape[1]))
    val = np.take_along_axis(S, part, axis=1)
    idx = np.take_along_axis(np.asarray(cand), part, axis=1)
    order = np.argsort(val, axis=1, kind="stable")
    val = np.take_along_axis(val, order, axis=1)
    idx = np.take_along_axis(idx, order, axis=1)
    idx = np.where(np.isfinite(val), idx, -1)
    # int32 and the screen's own float32: half the memory of the lists (about 4 KB per
    # window at M = 512), the same values
    return idx.astype(np.int32), val.astype(screen.right.dtype)


def coarse_neighbours(screen: Screen, M: int, method: str, dims: int, engine,
                      chunk: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """The ``M`` nearest windows of every window by the screen at their centres.

    Parameters
    ----------
    screen : Screen
        With ``window`` set.
    M : int
    method : {"index", "exact"}
    dims : int
        Coordinates of the k-d tree (``method="index"``).
    engine : kinesics.graph.engine.Engine
    chunk : int
        Windows per task.

    Returns
    -------
    neighbours : ndarray of int32, shape (n_windows, M')
        Nearest windows first; -1 where a window has fewer admissible ones (``M' <= M``).
    values : ndarray, shape (n_windows, M')
        Their screen values (inf for -1), in the screen's dtype.
    """
    n = n_windows(screen.n_frames, screen.window)
    index = build_index(screen, dims) if method == "index" else None
    items = [((i, min(i + chunk, n)), M) for i in range(0, n, chunk)]
    parts = engine.map(coarse_task, (screen, index), items, what="coarse neighbours")
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


# ---------------------------------------------------------------------- copies
def copy_tolerance(screen: Screen, quantile: float, n_sample: int = 4096) -> float:
    """``tau``: the ``quantile`` of the screen between a frame and the frame ``exclude_s``
    later in its take (the distance a take's own motion moves in the exclusion window), over
    ``n_sample`` evenly spaced frames. 0 when no take is longer than the window."""
    F, e = screen.n_frames, screen.exclude_frames
    if e <= 0:
        return 0.0
    a = np.unique(np.linspace(0, F - 1, min(n_sample, F)).round().astype(np.int64))
    b = a + e
    ok = b < F
    ok[ok] &= screen.take[b[ok]] == screen.take[a[ok]]
    if not ok.any():
        return 0.0
    return float(np.quantile(pair_screen(screen, a[ok], b[ok]).astype(np.float64), quantile))


def window_motion(screen: Screen, steps: int) -> np.ndarray:
    """How far each window's motion moves: the largest screen between its centre and the
    centres up to ``steps`` windows before and after in its take, shape ``(n_windows,)``."""
    c = centres(screen.n_frames, screen.window)
    n = c.shape[0]
    wt = screen.take[c]
    out = np.zeros(n)
    idx = np.arange(n)
    for d in range(-steps, steps + 1):
        if d == 0:
            continue
        i2 = np.clip(idx + d, 0, n - 1)
        ok = wt[i2] == wt
        out = np.maximum(out, np.where(ok, pair_screen(screen, c, c[i2]), 0.0))
    return out


def copy_pairs(screen: Screen, neighbours: np.ndarray, values: np.ndarray,
               tau: float, motion: float = 4.0) -> np.ndarray:
    """Window pairs of the neighbour lists that are copies (see the module notes).

    A pair ``(i, j)`` (``values < tau``) is a copy when, for every step ``d = +-1 .. +-E``
    (``E = 2 ceil(exclude_frames / window)``: twice the exclusion window either way, longer
    than a similar posture is held in genuinely different takes) that stays inside both
    takes, one of the windows ``j + d - r .. j + d + r`` is in the list of ``i + d`` below
    ``tau``, with ``r = max(1, ceil(0.15 |d|))`` (a copy may run up to 15 % faster or
    slower); at least ``E`` steps must be testable. And the copy must be *specific*: both
    windows' motion moves further than ``motion * tau`` within those ``E`` steps
    (:func:`window_motion`), so that two still stretches, which track any still stretch, are
    never copies (the shared ReActIdle clips, real listeners who stand still for seconds,
    have no copies by this rule). Tracking is looked up in the lists themselves.

    Returns
    -------
    ndarray of int64
        Sorted keys ``i * n_windows + j`` of the copy pairs, both orders.
    """
    n, M = neighbours.shape
    w, e = screen.window, screen.exclude_frames
    if e <= 0 or tau <= 0 or M == 0:
        return np.zeros(0, dtype=np.int64)
    E = 2 * -(-e // w)
    c = centres(screen.n_frames, w)
    wt = screen.take[c]
    close = (neighbours >= 0) & (values < np.float64(tau))  # in float64, as measured
    ii = np.repeat(np.arange(n), M)[close.ravel()]
    jj = neighbours.ravel()[close.ravel()].astype(np.int64)
    keys = np.sort(ii * n + jj)
    if keys.shape[0] == 0:
        return keys
    cand = close.any(axis=1)
    # a copy must be specific: the motion it tracks moves further than the pair is apart, or
    # any two still stretches (a listener standing in two takes) would "track" each other.
    # Tested first (the tracking test then looks up only the moving pairs: on idle motion
    # most are still), with the same result.
    moving = window_motion(screen, E) > motion * tau
    spec = moving[ii] & moving[jj]
    ii, jj = ii[spec], jj[spec]
    tested = np.zeros(ii.shape[0], dtype=np.int64)
    failed = np.zeros(ii.shape[0], dtype=bool)
    for d in [s * k for k in range(1, E + 1) for s in (-1, 1)]:
        i2 = ii + d
        ok_i = (i2 >= 0) & (i2 < n)
        ok_i[ok_i] &= wt[i2[ok_i]] == wt[ii[ok_i]]
        hit = np.zeros(ii.shape[0], dtype=bool)
        testable = np.zeros(ii.shape[0], dtype=bool)
        r = max(1, -(-15 * abs(d) // 100))
        for eps in range(-r, r + 1):
            j2 = jj + d + eps
            ok = ok_i & (j2 >= 0) & (j2 < n)
            ok[ok] &= wt[j2[ok]] == wt[jj[ok]]
            testable |= ok
            ok[ok] &= cand[i2[ok]]
            k = i2[ok] * n + j2[ok]
            pos = np.minimum(np.searchsorted(keys, k), keys.shape[0] - 1)
            hit[np.flatnonzero(ok)[keys[pos] == k]] = True
        tested += testable
        failed |= testable & ~hit
    copy = (tested >= E) & ~failed
    k = np.concatenate((ii[copy] * n + jj[copy], jj[copy] * n + ii[copy]))
    return np.unique(k)


def copy_rows(copies: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The copy keys as rows: ``ptr (n + 1,)`` and partner windows ``col``: the copies of
    window ``i`` are ``col[ptr[i]:ptr[i + 1]]``."""
    rows = copies // n
    ptr = np.searchsorted(rows, np.arange(n + 1))
    return ptr.astype(np.int64), (copies % n).astype(np.int64)


# ---------------------------------------------------------------------- fine blocks
def block_pairs(screen: Screen, neighbours: np.ndarray) -> np.ndarray:
    """The window pairs to search: every listed pair ``(i, j)`` as ``(min, max)``, without
    copies and duplicates, sorted; shape ``(n, 2)``."""
    n, M = neighbours.shape
    ok = neighbours >= 0
    ii = np.repeat(np.arange(n), M)[ok.ravel()]
    jj = neighbours.ravel()[ok.ravel()].astype(np.int64)
    lo, hi = np.minimum(ii, jj), np.maximum(ii, jj)
    key = np.unique(lo * n + hi)
    # a window with itself holds the pairs closer than one window (excluded unless the
    # exclusion window is shorter than a window)
    if screen.exclude_frames < screen.window:
        key = np.union1d(key, np.arange(n) * (n + 1))
    if screen.copies is not None and screen.copies.shape[0]:
        key = key[~np.isin(key, screen.copies, assume_unique=False)]
    return np.stack((key // n, key % n), axis=1)


def block_task(screen: Screen, item: tuple[np.ndarray, float, float]) -> Minima:
    """Local minima of the screen below the thresholds in a batch of window-pair blocks.

    Each block ``(i, j)`` is rows ``i w .. i w + w - 1`` and columns ``j w .. j w + w - 1``,
    computed with a 1-frame halo; an entry is reported exactly when
    :func:`~kinesics.graph.distance.minima_block` would report it (``a < b``, not excluded,
    below the threshold of its kind, a local minimum of its 3x3 neighbourhood with the same
    tie and take-boundary rules).
    """
    pairs, threshold, threshold_same = item
    w = screen.window
    F = screen.n_frames
    take = screen.take
    R = screen.right
    off = np.arange(-1, w + 1)
    empty = Minima(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    if pairs.shape[0] == 0:
        return empty
    ra = pairs[:, 0, None] * w + off[None, :]  # (B, w + 2) frames incl. halo
    cb = pairs[:, 1, None] * w + off[None, :]
    ra_ok = (ra >= 0) & (ra < F)
    cb_ok = (cb >= 0) & (cb < F)
    rac, cbc = np.clip(ra, 0, F - 1), np.clip(cb, 0, F - 1)
    S = _pair_blocks(screen, R, pairs[:, 0], rac, cbc)  # (B, w + 2, w + 2)
    inner = S[:, 1:-1, 1:-1]
    a = ra[:, 1:-1, None]
    b = cb[:, None, 1:-1]
    ta = take[rac[:, 1:-1]][:, :, None]
    tb = take[cbc[:, 1:-1]][:, None, :]
    same = ta == tb
    thr = np.where(same, np.asarray(threshold_same, S.dtype), np.asarray(threshold, S.dtype))
    ok = (inner < thr) & ra_ok[:, 1:-1, None] & cb_ok[:, None, 1:-1] & (a < b)
    ok &= ~(same & (np.abs(a - b) < screen.exclude_frames))
    for (da, db), after in zip(_NEIGHBOURS, _AFTER, strict=True):
        nv = S[:, 1 + da:w + 1 + da, 1 + db:w + 1 + db]
        valid = (ra_ok[:, 1 + da:w + 1 + da, None] & cb_ok[:, None, 1 + db:w + 1 + db]
                 & (take[rac[:, 1 + da:w + 1 + da]][:, :, None] == ta)
                 & (take[cbc[:, 1 + db:w + 1 + db]][:, None, :] == tb))
        better = (inner <= nv) if after else (inner < nv)
        ok &= better | ~valid
    bi, x, y = np.nonzero(ok)
    aa = ra[bi, 1 + x]
    bb = cb[bi, 1 + y]
    v = inner[bi, x, y].astype(np.float64)
    if screen.copies is not None and screen.copies.shape[0] and aa.shape[0]:
        keep = ~screen.excluded(aa, bb)
        aa, bb, v = aa[keep], bb[keep], v[keep]
    return Minima(aa, bb, v)


def _pair_blocks(screen: Screen, R: np.ndarray, rows: np.ndarray, rac: np.ndarray,
                 cbc: np.ndarray) -> np.ndarray:
    """The screen blocks ``L[rac[p]] @ R[cbc[p]].T`` of a batch of window pairs ``p``, shape
    ``(B, w + 2, w + 2)``: one matrix product per source window (``rows``, sorted) against all
    its partner windows' frames at once, which BLAS runs several times faster than a stack of
    small products (the batch's pairs are sorted by source window)."""
    B, h = rac.shape
    S = np.empty((B, h, h), dtype=R.dtype)
    cut = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1], True])
    for s, e in zip(cut[:-1].tolist(), cut[1:].tolist(), strict=True):
        cols = R[cbc[s:e].ravel()]  # ((e - s) (w + 2), K)
        S[s:e] = (screen.left_rows(rac[s]) @ cols.T).reshape(h, e - s, h).transpose(1, 0, 2)
    return S


def candidate_minima(screen: Screen, neighbours: np.ndarray, threshold: float,
                     threshold_same: float, engine, batch: int = 2048,
                     progress: Callable[[str], None] | None = None) -> Minima:
    """Local minima below the thresholds in the blocks of the neighbour lists
    (:func:`block_pairs`), in batches of ``batch`` blocks (each a task)."""
    pairs = block_pairs(screen, neighbours)
    if progress is not None:
        share = pairs.shape[0] * screen.window ** 2 / max(screen.n_frames ** 2 / 2, 1)
        progress(f"candidate search: {pairs.shape[0]} window pairs of {screen.window} x "
                 f"{screen.window} frames ({100 * share:.2g}% of the frame pairs)")
    items = [(pairs[s:s + batch], float(threshold), float(threshold_same))
             for s in range(0, pairs.shape[0], batch)]
    parts = engine.map(block_task, screen, items, what="candidate blocks")
    return Minima.concat(parts)


# ---------------------------------------------------------------------- neighbour queries
def restricted_neighbours(screen: Screen, neighbours: np.ndarray, frames: np.ndarray,
                          kinds: tuple[str, ...], among: np.ndarray | None,
                          chunk: int = 64) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each query frame's most similar admissible frame by the screen, sought in the windows
    of its own window's neighbour list (per kind: ``"same"`` take outside the exclusion
    window, ``"other"`` takes, or ``"any"``). Returns, per kind, the frame (``-1`` when none
    of those windows holds an admissible frame) and its screen value (``inf`` then)."""
    w = screen.window
    F = screen.n_frames
    take = screen.take
    frames = np.asarray(frames, dtype=np.int64)
    n = frames.shape[0]
    best = {kd: np.full(n, np.inf) for kd in ("same", "other")}
    arg = {kd: np.full(n, -1, dtype=np.int64) for kd in ("same", "other")}
    M = neighbours.shape[1]
    span = np.arange(w)
    for s in range(0, n, chunk):
        q = frames[s:s + chunk]
        nb = neighbours[q // w]  # (m, M)
        cols = nb[:, :, None] * w + span[None, None, :]
        valid = (nb[:, :, None] >= 0) & (cols < F)
        cols = np.where(valid, cols, 0).reshape(len(q), M * w)
        valid = valid.reshape(len(q), M * w)
        Sv = np.einsum("ik,ijk->ij", screen.left_rows(q), screen.right[cols])
        if among is not None:
            valid &= among[cols]
        valid &= ~screen.excluded(np.repeat(q, M * w).reshape(len(q), -1), cols)
        own = take[cols] == take[q][:, None]
        for kd, mask in (("same", own), ("other", ~own)):
            v = np.where(valid & mask, Sv, np.inf)
            j = np.argmin(v, axis=1)
            vv = v[np.arange(len(q)), j]
            found = np.isfinite(vv)
            best[kd][s:s + chunk][found] = vv[found]
            arg[kd][s:s + chunk][found] = cols[np.arange(len(q)), j][found]
    out = {}
    for kd in kinds:
        if kd == "any":
            use = best["other"] < best["same"]
            out[kd] = (np.where(use, arg["other"], arg["same"]),
                       np.where(use, best["other"], best["same"]))
        else:
            out[kd] = (arg[kd], best[kd])
    return out
