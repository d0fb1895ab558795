"""Blocked frame-distance computation: screen blocks, local minima, nearest neighbours.

Nothing here ever holds an ``F x F`` matrix: a block is a pure function of the features and
two frame ranges (so blocks could run in other processes or on a cluster), and memory is
bounded by the block size. Only upper-triangle blocks are visited (the matrix is symmetric).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from kinesics.graph.features import FrameFeatures, exact_distance

# Neighbour offsets of the 3x3 neighbourhood, and whether each comes after the centre in
# row-major order (ties are broken in favour of the earlier entry).
_NEIGHBOURS = [(da, db) for da in (-1, 0, 1) for db in (-1, 0, 1) if (da, db) != (0, 0)]
_AFTER = [da > 0 or (da == 0 and db > 0) for da, db in _NEIGHBOURS]


def _check_range(s: slice, n: int) -> tuple[int, int]:
    start, stop, step = s.indices(n)
    if step != 1:
        raise ValueError("block ranges must be contiguous slices")
    return start, max(start, stop)


def distance_block(features: FrameFeatures, rows: slice, cols: slice, *,
                   exact: bool = False) -> np.ndarray:
    """Frame distances between the frames ``rows`` and the frames ``cols``.

    Parameters
    ----------
    features : FrameFeatures
    rows, cols : slice
        Contiguous frame ranges.
    exact : bool
        ``False`` (default): the screen ``S`` by one matrix product, in ``features.right.dtype``.
        ``True``: the exact geodesic distance ``D`` in float64 (slow; for checks and small sets).

    Returns
    -------
    ndarray, shape (len(rows), len(cols))
    """
    F = features.n_frames
    r0, r1 = _check_range(rows, F)
    c0, c1 = _check_range(cols, F)
    if exact:
        a, b = np.meshgrid(np.arange(r0, r1), np.arange(c0, c1), indexing="ij")
        return exact_distance(features, a, b).reshape(r1 - r0, c1 - c0)
    return features.left_rows(slice(r0, r1)) @ np.ascontiguousarray(features.right[c0:c1].T)


@dataclass(frozen=True)
class Minima:
    """Local minima of the screen below a threshold, upper triangle only (``a < b``).

    Attributes
    ----------
    a, b : ndarray of int, shape (n,)
        Frame pairs.
    screen : ndarray, shape (n,)
        Screen value at each pair.
    """

    a: np.ndarray
    b: np.ndarray
    screen: np.ndarray

    @staticmethod
    def concat(parts: list[Minima]) -> Minima:
        """Join minima of several blocks, sorted by ``(a, b)``."""
        if not parts:
            z = np.zeros(0, dtype=np.int64)
            return Minima(z, z, np.zeros(0))
        a = np.concatenate([p.a for p in parts])
        b = np.concatenate([p.b for p in parts])
        s = np.concatenate([p.screen for p in parts])
        order = np.lexsort((b, a))
        return Minima(a[order], b[order], s[order])


def minima_block(features: FrameFeatures, rows: slice, cols: slice, threshold: float,
                 threshold_same: float | None = None) -> Minima:
    """Local minima of the screen inside one block, exact across block boundaries.

    An entry ``(a, b)`` is reported when ``a < b`` (upper triangle), it is not excluded (same
    take and closer than ``features.exclude_frames``), its screen value is below the threshold
    (``threshold_same`` for two frames of one take, else ``threshold``) and it is a local
    minimum of its 3x3 neighbourhood: no neighbour is smaller, and no earlier (row-major)
    neighbour is equal. Neighbours across a take boundary (in either frame) or outside the
    matrix do not count; excluded neighbours count with their value. The block is computed with
    a 1-frame halo, so the result does not depend on how the matrix is split.

    Parameters
    ----------
    features : FrameFeatures
    rows, cols : slice
        Contiguous frame ranges of the block.
    threshold : float
        Only entries with ``S < threshold`` are candidates.
    threshold_same : float, optional
        Threshold for pairs within one take (default ``threshold``).

    Returns
    -------
    Minima
    """
    F = features.n_frames
    r0, r1 = _check_range(rows, F)
    c0, c1 = _check_range(cols, F)
    empty = Minima(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    if r1 <= r0 or c1 <= c0 or r0 >= c1 - 1:
        return empty  # no entry with a < b
    R0, R1 = max(r0 - 1, 0), min(r1 + 1, F)
    C0, C1 = max(c0 - 1, 0), min(c1 + 1, F)
    S = distance_block(features, slice(R0, R1), slice(C0, C1))
    ro, co = r0 - R0, c0 - C0
    nr, nc = r1 - r0, c1 - c0
    inner = S[ro:ro + nr, co:co + nc]
    mask = inner < np.asarray(threshold, dtype=S.dtype)
    if threshold_same is not None and threshold_same != threshold:
        offs = features.take_offsets
        for t in range(len(offs) - 1):
            a0, a1 = max(offs[t], r0), min(offs[t + 1], r1)
            b0, b1 = max(offs[t], c0), min(offs[t + 1], c1)
            if a1 > a0 and b1 > b0:
                sub = (slice(a0 - r0, a1 - r0), slice(b0 - c0, b1 - c0))
                mask[sub] &= inner[sub] < np.asarray(threshold_same, dtype=S.dtype)
    if np.count_nonzero(mask) > 0.001 * mask.size:
        _neighbour_prefilter(features, S, mask, ro, co, r0, c0)
    flat = np.flatnonzero(mask)  # much faster than a 2-D nonzero
    a = flat // nc + r0
    b = flat % nc + c0
    keep = a < b
    keep &= ~features.excluded(a, b)
    a, b = a[keep], b[keep]
    v = S[a - R0, b - C0]
    take = features.take
    is_min = np.ones(a.shape[0], dtype=bool)
    for (da, db), after in zip(_NEIGHBOURS, _AFTER, strict=True):
        na, nb = a + da, b + db
        valid = (na >= 0) & (na < F) & (nb >= 0) & (nb < F)
        na_c, nb_c = np.clip(na, 0, F - 1), np.clip(nb, 0, F - 1)
        valid &= (take[na_c] == take[a]) & (take[nb_c] == take[b])
        nv = S[np.clip(na - R0, 0, R1 - R0 - 1), np.clip(nb - C0, 0, C1 - C0 - 1)]
        ok = (v <= nv) if after else (v < nv)
        is_min &= ok | ~valid
    return Minima(a[is_min], b[is_min], v[is_min].astype(np.float64))


def _neighbour_prefilter(features: FrameFeatures, S: np.ndarray, mask: np.ndarray, ro: int,
                         co: int, r0: int, c0: int) -> None:
    """Clear ``mask`` where a left, right, upper or lower neighbour (same take) is smaller.

    Dense, for blocks with many sub-threshold entries; it removes only entries that the full
    neighbourhood test would reject too, so the result is unchanged.
    """
    nr, nc = mask.shape
    inner = S[ro:ro + nr, co:co + nc]
    starts = features.take_offsets  # a take start has no earlier neighbour in its take
    tmp = np.empty(mask.shape, dtype=bool)
    for axis, o, first, n, m in ((1, co, c0, nc, S.shape[1]), (0, ro, r0, nr, S.shape[0])):
        for step in (-1, 1):
            # inner index x compares with halo index o + x + step, which must exist
            lo = max(0, -(o + step))
            hi = min(n, m - o - step)
            if hi <= lo:
                continue
            other = (S[ro:ro + nr, o + lo + step:o + hi + step] if axis == 1
                     else S[o + lo + step:o + hi + step, co:co + nc])
            here = inner[:, lo:hi] if axis == 1 else inner[lo:hi]
            out = tmp[:, lo:hi] if axis == 1 else tmp[lo:hi]
            (np.less if step < 0 else np.less_equal)(here, other, out=out)
            # neighbours across a take boundary do not count
            if step < 0:
                cut = starts[(starts >= first) & (starts < first + n)] - first
            else:
                cut = starts[(starts > first) & (starts <= first + n)] - 1 - first
            cut = np.concatenate((cut, np.arange(0, lo), np.arange(hi, n)))
            if axis == 1:
                tmp[:, cut] = True
            else:
                tmp[cut] = True
            mask &= tmp


def upper_blocks(n_frames: int, block_size: int) -> Iterator[tuple[slice, slice]]:
    """The ``(rows, cols)`` blocks covering the upper triangle (diagonal blocks included)."""
    starts = list(range(0, n_frames, block_size))
    for i, r in enumerate(starts):
        for c in starts[i:]:
            yield slice(r, min(r + block_size, n_frames)), slice(c, min(c + block_size, n_frames))


def minima_task(features: FrameFeatures, item: tuple) -> Minima:
    """:func:`minima_block` with ``item = (rows, cols, threshold, threshold_same)`` (a task of
    :func:`all_minima`)."""
    rows, cols, threshold, threshold_same = item
    return minima_block(features, rows, cols, threshold, threshold_same)


def all_minima(features: FrameFeatures, threshold: float, block_size: int,
               progress: Callable[[str], None] | None = None,
               threshold_same: float | None = None, engine=None) -> Minima:
    """:func:`minima_block` over every upper-triangle block, joined.

    ``engine`` (:mod:`kinesics.graph.engine`; default: in this process) runs the blocks;
    ``features`` may then be a :class:`kinesics.graph.search.Screen` (what a block needs).
    """
    if engine is None:
        from kinesics.graph.engine import LocalEngine

        engine = LocalEngine(progress)
    items = [(rows, cols, threshold, threshold_same)
             for rows, cols in upper_blocks(features.n_frames, block_size)]
    return Minima.concat(engine.map(minima_task, features, items, what="distance blocks"))


def nearest_neighbours(features: FrameFeatures, frames: np.ndarray, block_size: int = 4096,
                       where: str = "any", among: np.ndarray | None = None,
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Each frame's most similar frame outside its exclusion window, by the screen.

    Parameters
    ----------
    features : FrameFeatures
    frames : ndarray of int, shape (n,)
        Query frames.
    block_size : int
        Columns per matrix product.
    where : str
        ``"any"``: anywhere outside the frame's exclusion window; ``"same"``: only in the
        frame's own take (outside the window); ``"other"``: only in other takes.
    among : ndarray of bool, shape (F,), optional
        Only frames where this is true can be neighbours (default: every frame).

    Returns
    -------
    nearest : ndarray of int, shape (n,)
        The nearest frame (screen argmin); ``-1`` when every frame is excluded.
    distance : ndarray, shape (n,)
        The exact distance ``D`` to it (``inf`` when none).
    """
    return nearest_neighbours_by_kind(features, frames, block_size, (where,), among)[where]


def nearest_neighbours_by_kind(features: FrameFeatures, frames: np.ndarray, block_size: int,
                               kinds: tuple[str, ...] = ("same", "other", "any"),
                               among: np.ndarray | None = None,
                               ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """:func:`nearest_neighbours` for several ``where`` kinds from one pass over the columns.

    The columns are taken in blocks of ``block_size`` frames (only the admissible ones, with
    ``among``), the query frames in chunks of at most ``block_size // 4``; within a block, each
    take's columns are reduced once for every query (the exclusion window is masked on the
    queries of that take only), so the cost is about that of the matrix products.
    """
    frames = np.asarray(frames, dtype=np.int64)
    F = features.n_frames
    n = frames.shape[0]
    for kind in kinds:
        if kind not in ("any", "same", "other"):
            raise ValueError(f"unknown neighbour kind {kind!r}")
    if among is not None:
        among = np.asarray(among, dtype=bool)
        if among.shape != (F,):
            raise ValueError(f"among must have shape ({F},), got {among.shape}")
    want_same = "same" in kinds or "any" in kinds
    want_other = "other" in kinds or "any" in kinds
    best = {kd: np.full(n, np.inf) for kd in ("same", "other")}
    arg = {kd: np.full(n, -1, dtype=np.int64) for kd in ("same", "other")}
    offs = features.take_offsets
    excl = features.exclude_frames
    row_chunk = max(1, block_size // 4)
    chunks = [(slice(r0, min(r0 + row_chunk, n)), features.left_rows(frames[r0:r0 + row_chunk]))
              for r0 in range(0, n, row_chunk)]
    qtake = features.take[frames]
    copies = getattr(features, "copies", None)
    w = int(getattr(features, "window", 0))
    copy_frames = None
    if copies is not None and copies.shape[0] and w > 0:
        # per query, the frames of the windows that are copies of its own window
        nw = -(-F // w)
        rows_of = copies // nw
        ptr = np.searchsorted(rows_of, np.arange(nw + 1))
        qw = frames // w
        cnt = ptr[qw + 1] - ptr[qw]
        which = np.repeat(np.arange(n), cnt)
        start = np.repeat(ptr[qw] - np.cumsum(cnt) + cnt, cnt) + np.arange(which.shape[0])
        part = copies[start] % nw
        copy_frames = (np.repeat(which, w), (part[:, None] * w + np.arange(w)).ravel())

    def keep_best(kd: str, rows: np.ndarray, v: np.ndarray, j: np.ndarray) -> None:
        better = v < best[kd][rows]
        best[kd][rows[better]] = v[better]
        arg[kd][rows[better]] = j[better]

    for c0 in range(0, F, block_size):
        c1 = min(c0 + block_size, F)
        if among is None:
            cols = np.arange(c0, c1)
            RT = np.ascontiguousarray(features.right[c0:c1].T)
        else:
            cols = c0 + np.flatnonzero(among[c0:c1])
            if cols.shape[0] == 0:
                continue
            RT = np.ascontiguousarray(features.right[cols].T)
        t_lo = int(np.searchsorted(offs, cols[0], side="right")) - 1
        t_hi = int(np.searchsorted(offs, cols[-1], side="right")) - 1
        segments = [(t, int(np.searchsorted(cols, offs[t])),
                     int(np.searchsorted(cols, offs[t + 1]))) for t in range(t_lo, t_hi + 1)]
        for out, L in chunks:
            S = L @ RT
            rows = np.arange(out.start, out.stop)
            if copy_frames is not None:  # copies are never neighbours
                qi, fr = copy_frames
                sel = (qi >= out.start) & (qi < out.stop) & (fr >= cols[0]) & (fr <= cols[-1])
                pos = np.searchsorted(cols, fr[sel])
                hit = cols[np.minimum(pos, cols.shape[0] - 1)] == fr[sel]
                S[qi[sel][hit] - out.start, pos[hit]] = np.inf
            for t, u0, u1 in segments:
                if u1 <= u0:
                    continue
                seg = S[:, u0:u1]
                own = qtake[out] == t
                if want_other and not own.all():
                    j = np.argmin(seg, axis=1)
                    v = seg[np.arange(seg.shape[0]), j]
                    keep_best("other", rows[~own], v[~own], cols[u0 + j[~own]])
                if want_same and own.any():
                    sub = seg[own]  # a copy: the window is masked on it only
                    sub[np.abs(frames[out][own][:, None] - cols[None, u0:u1]) < excl] = np.inf
                    j = np.argmin(sub, axis=1)
                    v = sub[np.arange(sub.shape[0]), j]
                    ok = np.isfinite(v)
                    keep_best("same", rows[own][ok], v[ok], cols[u0 + j[ok]])
    if "any" in kinds:
        use_other = best["other"] < best["same"]
        best["any"] = np.where(use_other, best["other"], best["same"])
        arg["any"] = np.where(use_other, arg["other"], arg["same"])
    result = {}
    for kd in kinds:
        dist = np.full(n, np.inf)
        ok = arg[kd] >= 0
        dist[ok] = exact_distance(features, frames[ok], arg[kd][ok])
        result[kd] = (arg[kd], dist)
    return result
