"""The value function over graph edges and voice-feature combinations (method steps 5 and 7).

For an edge ``e`` and a feature combination ``f`` (a tuple of discrete voice levels):

``V0[e, f]``
    the share of the selected voice dimensions whose level in ``f`` equals the training level,
    averaged over the frames of the edge's motion ``M_e`` (a transition edge's motion is the
    continuation clip of its end node, since that is what the character plays after the blend).
    The paper counts matching features; we divide by the number of dimensions so that the
    refinement labels good = 1, bad = 0, very bad = -1 sit on the same scale (1 = perfect).
``V*[e, f] = V0[e, f] + gamma * sum_f' P_e[f -> f'] <V*>(n_e, f')``
    where ``n_e`` is the node where the next choice happens after ``e`` and ``P_e`` is the
    feature transition matrix over the edge's duration (``P ** k`` for ``k`` frames; the
    paper's one-step ``P`` as an option).
``<V*>(n, f)``
    the expected value of the next choice at node ``n``: the best edge by ``p_t V*`` is taken
    with probability ``P_max``, else the continuation edge. The default is the exact expectation
    ``P_max V[max] + (1 - P_max) V[cont]``; ``expectation="paper"`` uses the printed form
    ``P_max p_t V[max] + (1 - P_max) V[cont]`` (it squares ``p_t V`` in the numerator).

Choice probability rule (:func:`choice_probability`), defined for any sign:
``P_max = s_max / (s_max + s_cont)`` with ``s_max = max(p_t V[max], 0)`` and
``s_cont = max(V[cont], 0)``; when both are 0 the larger raw score wins (ties: 1/2). So
``P_max`` is always in [0, 1], nothing divides by zero, and an edge marked "very bad" (-1) is
never preferred over a non-negative alternative. A node without a continuation edge takes its
best edge (``P_max = 1``).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kinesics.errors import KinesicsError, KinesicsWarning, NotFittedError
from kinesics.graph.graph import CONTINUATION, TRANSITION, adjacency

LABELS = {"good": 1.0, "bad": 0.0, "very_bad": -1.0}

#: Where a label applies: in the voice context (feature combination) it was given in, or in
#: every context ("never play this motion" for very bad).
SCOPES = ("context", "everywhere")

#: The value ``V*`` of a forbidden (edge, combination) pair: below anything a choice compares
#: it with, so no choice and no look-ahead expectation takes it while an alternative exists
#: (the model file's value range is +-1e6).
FORBIDDEN = -1e5

#: Added to the values sessions play (:meth:`ValueFunction.tables`) of the out-edges of a dead
#: end (a place from which only forbidden motion leads back, where something must play): the
#: choice there is the same (all its out-edges move together), but the runtime can tell it
#: from allowed motion, so that no session starts in it
#: (:attr:`kinesics.runtime.RuntimeModel.start_nodes`). Between :data:`FORBIDDEN` and any
#: value a solve gives.
DEAD_END = -1e4

#: A "very bad" label forbids every edge whose shown frames are at least this share of the
#: labelled motion, or hold at least :data:`FORBID_SECONDS` of it (edges with less of it are
#: lowered in proportion).
FORBID_SHARE = 0.5

#: ... or whose shown frames hold at least this much of the labelled motion (seconds): a
#: long clip that ends or starts in the motion shows it as surely as a short one inside it.
FORBID_SECONDS = 0.3

#: ... or, for a transition, whose blend fades out of its source take through the labelled
#: motion, or into its destination through it, while that is at least this share of the
#: picture (:func:`shown_reach`): a shaking stretch at a fifth of the picture still shakes
#: (measured: the last shaking frames on screen after a jerky stretch was forbidden were such
#: fades, at 0.01-0.4 of the picture, on transitions whose share of the motion was 0.01-0.2).
FORBID_FADE = 0.1

#: The sweeps apply ``P`` as per-edge coefficients while these number at most this many
#: (``n_f^2 x E``; 32 MB), else as one matrix product per edge-length group.
MAX_EDGE_COEFFICIENTS = 4_000_000

#: The argmax sweeps take node maxima by out-edge rank up to this out-degree (else one
#: segment reduction per node).
MAX_RANKS = 64


@dataclass(frozen=True, eq=False)
class EdgeTable:
    """What the value function needs to know of a motion graph, as flat arrays.

    Parameters
    ----------
    n_nodes : int
    src : ndarray of int, shape (E,)
        Node where the edge starts (where it is chosen).
    next_node : ndarray of int, shape (E,)
        Node where the next choice happens after the edge has played (for a transition edge:
        after its blend and the continuation clip of its end node).
    kind : ndarray of int8, shape (E,)
        0 continuation, 1 transition.
    distance : ndarray, shape (E,)
        Frame distance ``D`` of a transition (0 for continuations).
    duration_frames : ndarray of int, shape (E,)
        Frames played from the choice of ``e`` to the next choice (>= 1).
    motion_start, motion_stop : ndarray of int, shape (E,)
        Frame-store range ``[start, stop)`` of the edge's motion ``M_e``.
    fps : float or None
        Frame rate of the frame store (needed for a discount per second).
    """

    n_nodes: int
    src: np.ndarray
    next_node: np.ndarray
    kind: np.ndarray
    distance: np.ndarray
    duration_frames: np.ndarray
    motion_start: np.ndarray
    motion_stop: np.ndarray
    fps: float | None = None

    def __post_init__(self) -> None:
        E = len(self.src)
        for name in ("next_node", "kind", "distance", "duration_frames", "motion_start",
                     "motion_stop"):
            if len(getattr(self, name)) != E:
                raise KinesicsError(f"edge table: {name} has {len(getattr(self, name))} rows, "
                                    f"expected {E}")
        if E and (np.any(self.duration_frames < 1)
                  or np.any(self.motion_stop <= self.motion_start)):
            raise KinesicsError("edge table: every edge needs a duration and a motion of >= 1 "
                                "frame")
        order, ptr, cont = adjacency(self.n_nodes, self.src, self.kind)
        object.__setattr__(self, "out_order", order)
        object.__setattr__(self, "out_ptr", ptr)
        object.__setattr__(self, "continuation", cont)

    @property
    def n_edges(self) -> int:
        return int(len(self.src))

    def out_edges(self, node: int) -> np.ndarray:
        """Edge ids leaving ``node``."""
        return self.out_order[self.out_ptr[node]:self.out_ptr[node + 1]]


def edge_table_from_graph(graph) -> EdgeTable:
    """Flatten a :class:`kinesics.graph.MotionGraph` into an :class:`EdgeTable`.

    A transition edge ``a -> b`` plays its blend, then the continuation clip of ``b``; its next
    choice is at the end of that clip and its motion ``M_e`` is that clip. When ``b`` has no
    continuation edge, the next choice is at ``b`` and ``M_e`` is the ``blend_frames`` of the take
    leading into ``b`` (what the blend converges to).
    """
    src = np.asarray(graph.edge_src, dtype=np.int64)
    dst = np.asarray(graph.edge_dst, dtype=np.int64)
    kind = np.asarray(graph.edge_kind, dtype=np.int8)
    frames = np.asarray(graph.edge_frames, dtype=np.int64)
    node_frame = np.asarray(graph.node_frame, dtype=np.int64)
    N = len(node_frame)
    cont = graph.continuation
    is_cont = kind == CONTINUATION
    start = node_frame[src].copy()
    stop = start + frames
    next_node = dst.copy()
    duration = frames.copy()
    tr = np.flatnonzero(~is_cont)
    c = cont[dst[tr]]
    has = c >= 0
    t_has, c_has = tr[has], c[has]
    start[t_has] = node_frame[dst[t_has]]
    stop[t_has] = start[t_has] + frames[c_has]
    next_node[t_has] = dst[c_has]
    duration[t_has] = frames[t_has] + frames[c_has]
    t_no = tr[~has]
    k = max(int(getattr(graph, "blend_frames", 1)), 1)
    stop[t_no] = node_frame[dst[t_no]]
    start[t_no] = stop[t_no] - k
    return EdgeTable(
        n_nodes=N, src=src, next_node=next_node, kind=kind,
        distance=np.asarray(graph.edge_distance, dtype=float), duration_frames=duration,
        motion_start=start, motion_stop=stop, fps=float(graph.fps),
    )


def shown_frames(node_frame: np.ndarray, table: EdgeTable, blend_frames: int,
                 edges: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                np.ndarray, np.ndarray]:
    """The frame-store frames on screen when a decision edge has played ``offsets`` frames.

    A continuation shows its own take's frames. A transition first shows its blend, frame
    ``t`` mixing the source ``node_frame[src] + t`` (weight ``1 - a``) with the destination
    ``motion_start - k + t`` (weight ``a``, the blend's smoothstep), then the continuation
    clip of its end node (``motion_start ...``).

    Parameters
    ----------
    node_frame : ndarray of int, shape (N,)
    table : EdgeTable
    blend_frames : int
        ``k``, the blend length of the graph.
    edges, offsets : ndarray of int, shape (n,)
        Decision edge of each output frame and frames played since that decision.

    Returns
    -------
    frame_a, weight_a, frame_b, weight_b : ndarrays, shape (n,)
        Two frames and their shares of the picture (``weight_b`` is 0 outside blends).
    """
    from kinesics.graph.blend import smoothstep

    edges = np.asarray(edges, dtype=np.int64)
    off = np.asarray(offsets, dtype=np.int64)
    k = max(int(blend_frames), 1)
    start = table.motion_start[edges]
    tr = table.kind[edges] == TRANSITION
    # a transition with a continuation shows k blend frames, then its motion (so k frames
    # late); one without shows the blend only, its motion being the k frames it blends into
    shift = np.where(tr & (table.duration_frames[edges] > k), k, 0)
    last = start - shift + table.duration_frames[edges] - 1
    frame_a = np.clip(start - shift + off, 0, last)
    in_blend = tr & (off < k)
    a = smoothstep(k)[np.clip(off, 0, k - 1)]
    frame_b = np.where(in_blend, node_frame[table.src[edges]] + np.clip(off, 0, k - 1), 0)
    weight_a = np.where(in_blend, a, 1.0)
    weight_b = np.where(in_blend, 1.0 - a, 0.0)
    return frame_a, weight_a, frame_b, weight_b


def clip_shares(weights: np.ndarray, start: np.ndarray, stop: np.ndarray) -> np.ndarray:
    """Mean of per-frame ``weights`` (shape (T,)) over each range ``[start, stop)``, shape
    (E,): how much of each edge's clip is the weighted motion."""
    c = np.concatenate(([0.0], np.cumsum(np.asarray(weights, dtype=float))))
    start = np.asarray(start, dtype=np.int64)
    stop = np.asarray(stop, dtype=np.int64)
    return (c[stop] - c[start]) / np.maximum(stop - start, 1)


def shown_start(table: EdgeTable, blend_frames: int) -> np.ndarray:
    """First frame-store frame each edge shows, shape (E,): a transition's blend shows the
    ``blend_frames`` before its motion as they fade in (its shown frames run to
    ``motion_stop``)."""
    k = max(int(blend_frames), 1)
    start = np.where((table.kind == TRANSITION) & (table.duration_frames > k),
                     table.motion_start - k, table.motion_start)
    return np.maximum(start, 0)


def shown_reach(weights: np.ndarray, node_frame: np.ndarray, table: EdgeTable,
                blend_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """How much of what each edge shows is the weighted motion, and how plainly its blend
    shows it as it fades: ``(shares, peaks)``, both shape (E,).

    ``shares`` (in [0, 1]): the mean of per-frame ``weights`` (shape (T,)) over the frames the
    edge shows (see :func:`shown_frames`): its motion, a transition's blend frames before it,
    and, faded out over the blend (weight ``1 - a``), the source frames the blend leaves: a
    blend out of a node just before the motion shows it as it fades. ``peaks``: the largest
    share of the picture the motion takes as the blend fades, out of the source, ``max_t
    (1 - a_t) w[node_frame[src] + t]``, or into the destination's first shown frames, ``max_t
    a_t w[start + t]`` (0 for continuations): a blend that leaves just as the source take
    enters the motion, or arrives just as the destination leaves it, shows it briefly, but
    plainly (:data:`FORBID_FADE`).
    """
    from kinesics.graph.blend import smoothstep

    w = np.asarray(weights, dtype=float)
    k = max(int(blend_frames), 1)
    start = shown_start(table, k)
    shares = clip_shares(w, start, table.motion_stop)
    peaks = np.zeros(len(table.kind))
    e = np.flatnonzero(table.kind == TRANSITION)
    if len(e) and len(w):
        out = 1.0 - smoothstep(k)  # the source's share of the picture through the blend
        f = np.asarray(node_frame, dtype=np.int64)[table.src[e]]
        # the fade-out's sum, sum over t < k of (1 - a_t) w[f + t]: one convolution
        fade = np.convolve(w, out[::-1], mode="full")[k - 1:k - 1 + len(w)]
        shown = np.maximum(table.motion_stop[e] - start[e], 1)
        shares[e] += fade[np.clip(f, 0, len(w) - 1)] / shown
        top = np.zeros(len(e))
        for t, a in enumerate(out):  # and its peak
            np.maximum(top, a * w[np.clip(f + t, 0, len(w) - 1)], out=top)
        # the same as the blend fades in: the destination's first frames, plainer each frame
        s0 = start[e]
        for t, a in enumerate(smoothstep(k)):
            np.maximum(top, a * w[np.clip(s0 + t, 0, len(w) - 1)], out=top)
        peaks[e] = top
    return np.clip(shares, 0.0, 1.0), peaks


def feature_transition_matrix(index: np.ndarray, n_combinations: int,
                              groups: np.ndarray | None = None, prior: float = 0.5) -> np.ndarray:
    """One-step transition matrix ``P[f, f']`` of a feature-combination sequence.

    Parameters
    ----------
    index : ndarray of int, shape (T,)
        Feature combination per frame.
    n_combinations : int
    groups : ndarray of int, shape (T,), optional
        Take id per frame; steps across a take boundary are not counted.
    prior : float
        Additive (Dirichlet) count on every entry, so rows of unseen combinations are defined.

    Returns
    -------
    ndarray, shape (n_f, n_f)
        Row-stochastic.
    """
    index = np.asarray(index, dtype=np.int64)
    counts = np.full((n_combinations, n_combinations), float(prior))
    if len(index) > 1:
        ok = np.ones(len(index) - 1, dtype=bool)
        if groups is not None:
            groups = np.asarray(groups)
            ok = groups[1:] == groups[:-1]
        np.add.at(counts, (index[:-1][ok], index[1:][ok]), 1.0)
    rows = counts.sum(axis=1, keepdims=True)
    rows[rows == 0] = 1.0
    if prior == 0:
        empty = counts.sum(axis=1) == 0
        counts[empty, empty] = 1.0
        rows = counts.sum(axis=1, keepdims=True)
    return counts / rows


def matrix_powers(P: np.ndarray, powers: np.ndarray) -> np.ndarray:
    """``P ** k`` for each ``k`` in ``powers`` (sorted unique ints >= 1), by repeated squaring.

    Returns
    -------
    ndarray, shape (len(powers), n, n)
    """
    powers = np.asarray(powers, dtype=np.int64)
    out = np.empty((len(powers),) + P.shape)
    for i, k in enumerate(powers):
        out[i] = np.linalg.matrix_power(P, int(k))
    return out


def match_values(levels, combinations: np.ndarray, start: np.ndarray,
                 stop: np.ndarray) -> np.ndarray:
    """``V0[e, f]``: mean over frames ``[start_e, stop_e)`` of the share of dims ``f`` matches.

    Parameters
    ----------
    levels : ndarray of int, shape (T, S), or list of S ndarrays of shape (T, L_s)
        Training levels per frame (frame store order): the paper's observed levels, or per
        dimension a probability of each level per frame (beyond the paper: the expected match
        under a model of the voice given the motion, see :func:`level_given_codes`).
    combinations : ndarray of int, shape (n_f, S)
    start, stop : ndarray of int, shape (E,)

    Returns
    -------
    ndarray, shape (E, n_f), values in [0, 1]
    """
    if isinstance(levels, list | tuple):
        probs = [np.asarray(p, dtype=float) for p in levels]
        T, S = (probs[0].shape[0] if probs else 0), len(probs)
    else:
        levels = np.asarray(levels, dtype=np.int64)
        if levels.ndim != 2:
            raise KinesicsError(f"levels must have shape (T, S), got {levels.shape}")
        T, S = levels.shape
        probs = None
    start = np.asarray(start, dtype=np.int64)
    stop = np.asarray(stop, dtype=np.int64)
    if len(start) and (start.min() < 0 or stop.max() > T):
        raise KinesicsError(f"edge motion ranges exceed the {T} training frames")
    n_f = len(combinations)
    V0 = np.zeros((len(start), n_f))
    length = (stop - start).astype(float)
    for s in range(S):
        if probs is None:
            L = int(max(levels[:, s].max(initial=0), np.max(combinations[:, s], initial=0))) + 1
            onehot = np.zeros((T + 1, L))
            onehot[np.arange(1, T + 1), levels[:, s]] = 1.0
        else:
            if probs[s].shape[0] != T or probs[s].shape[1] <= np.max(combinations[:, s],
                                                                       initial=0):
                raise KinesicsError(f"level probabilities of dimension {s} have shape "
                                    f"{probs[s].shape}, expected ({T}, >= levels)")
            onehot = np.concatenate([np.zeros((1, probs[s].shape[1])), probs[s]])
        csum = np.cumsum(onehot, axis=0)  # (T+1, L)
        share = (csum[stop] - csum[start]) / length[:, None]  # (E, L)
        V0 += share[:, combinations[:, s]]
    return V0 / max(S, 1)


def level_given_codes(levels: np.ndarray, codes: np.ndarray, n_levels: np.ndarray,
                      lag_frames: int = 0, groups: np.ndarray | None = None,
                      prior: float = 1.0) -> list[np.ndarray]:
    """Per frame and dimension, the probability of each voice level given the frame's motion
    code: ``P(level_s (lag earlier) | code)``, counted over all training frames with the
    same code (additive ``prior`` per cell), so that an edge's value pools what every similar
    motion was answering rather than the few frames it was recorded with.

    Parameters
    ----------
    levels : ndarray of int, shape (T, S)
    codes : ndarray of int, shape (T,)
    n_levels : ndarray of int, shape (S,)
    lag_frames : int
        The voice a frame answers is this many frames earlier (inside its take).
    groups : ndarray, shape (T,), optional
        Take of every frame (takes contiguous); the lag stays inside a take.

    Returns
    -------
    list of S ndarrays, shape (T, n_levels[s])
    """
    levels = np.asarray(levels, dtype=np.int64)
    codes = np.asarray(codes, dtype=np.int64)
    T, S = levels.shape
    src = np.maximum(np.arange(T) - int(lag_frames), _take_starts(groups, T))
    K = int(codes.max(initial=0)) + 1
    return [_level_table(codes, levels[src, s], K, int(n_levels[s]), prior)[codes]
            for s in range(S)]


def _take_starts(groups: np.ndarray | None, T: int) -> np.ndarray:
    """The first frame of each frame's take, shape ``(T,)`` (all 0 without ``groups``)."""
    if groups is None:
        return np.zeros(T, dtype=np.int64)
    g = np.asarray(groups)
    if not np.all(np.diff(g) >= 0):
        raise KinesicsError("groups must be contiguous and increasing")
    return np.searchsorted(g, g, side="left")


def _level_table(codes: np.ndarray, levels: np.ndarray, K: int, L: int,
                 prior: float) -> np.ndarray:
    """``P(level | code)``, shape ``(K, L)``: counts of ``(codes, levels)`` plus ``prior``
    per cell, normalised per code."""
    counts = np.full((K, L), float(prior))
    np.add.at(counts, (codes, levels), 1.0)
    return counts / counts.sum(axis=1, keepdims=True)


def level_given_code_pairs(levels: np.ndarray, codes: np.ndarray, n_levels: np.ndarray,
                           lag_frames: int, prev_frames: int, groups: np.ndarray | None = None,
                           backoff: float = 20.0, prior: float = 1.0) -> list[np.ndarray]:
    """The listener's own dynamics as a voice model: per dimension ``P(level_s (lag earlier)
    | code now, code prev_frames earlier)``, shape ``(K, K, L_s)`` indexed ``[now, before]``.

    A listener that holds its posture (dwell) or needs more voice to leave a posture than to
    stay in it (hysteresis) answers the same voice differently depending on where it is:
    while it stays in a posture, the levels it hears include those of the band it does not
    react to; when it has just moved there from another, they are the levels that move it.
    Each cell is backed off to ``P(level | code now)`` (:func:`level_given_codes`) with the
    weight of ``backoff`` frames, so a pair seen rarely reads as its code alone.

    Parameters
    ----------
    levels : ndarray of int, shape (T, S)
    codes : ndarray of int, shape (T,)
    n_levels : ndarray of int, shape (S,)
    lag_frames : int
        The voice a frame answers is this many frames earlier (inside its take).
    prev_frames : int
        How far back the code "before" is (inside its take; the take's first frame before
        that).
    groups : ndarray, shape (T,), optional
        Take of every frame (takes contiguous).

    Returns
    -------
    list of S ndarrays, shape (K, K, n_levels[s])
    """
    levels = np.asarray(levels, dtype=np.int64)
    codes = np.asarray(codes, dtype=np.int64)
    T, S = levels.shape
    first = _take_starts(groups, T)
    src = np.maximum(np.arange(T) - int(lag_frames), first)
    before = codes[np.maximum(np.arange(T) - int(prev_frames), first)]
    K = int(codes.max(initial=0)) + 1
    out = []
    for s in range(S):
        L = int(n_levels[s])
        single = _level_table(codes, levels[src, s], K, L, prior)
        counts = np.zeros((K, K, L))
        np.add.at(counts, (codes, before, levels[src, s]), 1.0)
        counts += float(backoff) * single[:, None, :]
        out.append(counts / counts.sum(axis=2, keepdims=True))
    return out


def state_match_values(tables: Sequence[np.ndarray], edge_codes: np.ndarray,
                       source_code: np.ndarray, combinations: np.ndarray) -> np.ndarray:
    """``V0[e, f]`` given the character's own state: the expected share of dimensions of
    ``f`` matched by edge ``e``'s motion when it is taken from a node whose code is
    ``source_code[e]`` (tables of :func:`level_given_code_pairs`).

    Parameters
    ----------
    tables : sequence of S ndarrays, shape (K, K, L_s)
    edge_codes : ndarray, shape (E, K)
        Share of each code among the frames of each edge's motion (rows sum to 1).
    source_code : ndarray of int, shape (E,)
        Code of the frame of each edge's source node.
    combinations : ndarray of int, shape (n_f, S)

    Returns
    -------
    ndarray, shape (E, n_f), values in [0, 1]
    """
    H = np.asarray(edge_codes, dtype=float)
    c0 = np.asarray(source_code, dtype=np.int64)
    comb = np.asarray(combinations, dtype=np.int64)
    V0 = np.zeros((H.shape[0], len(comb)))
    for s, tab in enumerate(tables):
        # P(level | code now = k, before = source code of e), per edge: (E, K, L)
        per = np.transpose(tab[:, c0, :], (1, 0, 2))
        share = np.einsum("ek,ekl->el", H, per)  # (E, L)
        V0 += share[:, comb[:, s]]
    return V0 / max(len(tables), 1)


def choice_probability(best: np.ndarray, cont: np.ndarray, power: float = 1.0) -> np.ndarray:
    """Probability ``P_max`` of taking the best edge (score ``best = p_t V[max]``) over the
    continuation (score ``cont = V[cont]``). Defined for any sign; always in [0, 1].

    ``power`` (beyond the paper, whose rule is ``power = 1``) sharpens the choice:
    ``P_max = s_max^power / (s_max^power + s_cont^power)``; large powers approach always taking
    the better of the two.
    """
    best = np.asarray(best, dtype=float)
    cont = np.asarray(cont, dtype=float)
    sb = np.maximum(best, 0.0)
    sc = np.maximum(cont, 0.0)
    if power != 1.0:
        # scale by the larger score first so that high powers cannot overflow or underflow
        m = np.maximum(sb, sc)
        safe = np.where(m > 0, m, 1.0)
        sb = (sb / safe) ** power
        sc = (sc / safe) ** power
    tot = sb + sc
    p = np.divide(sb, tot, out=np.zeros_like(tot), where=tot > 0)
    fallback = np.where(best > cont, 1.0, np.where(best < cont, 0.0, 0.5))
    return np.where(tot > 0, p, fallback)


class ValueFunction:
    """Solve ``V*`` over edges x feature combinations by Bellman iteration.

    Parameters
    ----------
    gamma : float
        Discount of the future (0.2 in the paper).
    sigma : float or None
        Scale of ``p_t = exp(-D / sigma)``. ``None``: the median transition distance of the graph
        (unit-free, whatever the distance's scale).
    transition : {"edge", "one_step", "persist"}
        ``"edge"``: feature transitions over each edge's duration (``P ** k``); ``"one_step"``:
        the paper's one-step ``P``; ``"persist"``: the features are planned for as if they
        stayed as they are (``P = I``): every decision plans toward what the current features
        call for, and plans again when they change.
    weigh_transitions : bool
        The paper's ``p_t``: a transition's score is ``p_t V``. ``False`` (beyond the paper):
        ``p_t = 1`` for every edge, the graph's thresholds and pop filter having already kept
        only transitions that look right. With a look-ahead of several seconds ``V`` grows and
        ``p_t`` (about 0.37 at the median transition) would make any transition lose against
        a continuation, so the character could hardly change posture.
    transition_cost : float
        Beyond the paper: subtracted from the immediate value of every transition edge (in
        the units of ``V0``, a share of matching features), times its frame distance over the
        median transition distance, so that the character jumps through a blend when that
        serves what the voice calls for, not for a marginally better clip of the same posture,
        and prefers close jumps (blends are less natural than recorded motion).
    half_life_s : float or None
        Beyond the paper: discount the future by time played rather than by decision: an edge
        of ``d`` frames discounts what follows it by ``2 ** (-d / (fps * half_life_s))``
        (``gamma`` is then ignored). Needs the table's ``fps``.
    expectation : {"exact", "paper"}
        Form of ``<V*>`` (see the module docstring).
    choice_power : float
        Sharpness of the stochastic choice (see :func:`choice_probability`); 1 is the paper's.
        Used when ``choice`` is None.
    choice : object, optional
        The choice rule the character will use (e.g. a :mod:`kinesics.runtime.choice` rule):
        anything with ``p_best(best_score, cont_value) -> probability`` (vectorised). The
        expectation ``<V*>`` uses it, so the look-ahead plans with the rule that plays.
    tol : float
        Stop when the largest change of a sweep is below ``tol`` (values are shares of matching
        features, summed over a look-ahead of seconds: 1e-6 is far below any difference a choice
        turns on, and with a 10 s half-life it takes a third of the sweeps 1e-9 would).
    max_sweeps : int
    """

    def __init__(self, gamma: float = 0.2, sigma: float | None = None,
                 transition: str = "edge", expectation: str = "exact",
                 choice_power: float = 1.0, choice=None, tol: float = 1e-6,
                 max_sweeps: int = 1000, prior: float = 0.5, half_life_s: float | None = None,
                 weigh_transitions: bool = True, transition_cost: float = 0.0):
        self.gamma = gamma
        self.transition_cost = transition_cost
        self.weigh_transitions = weigh_transitions
        self.half_life_s = half_life_s
        self.choice = choice
        self.sigma = sigma
        self.transition = transition
        self.expectation = expectation
        self.choice_power = choice_power
        self.tol = tol
        self.max_sweeps = max_sweeps
        self.prior = prior

    # ------------------------------------------------------------------ fitting
    def _check_params(self) -> None:
        if not 0 <= self.gamma < 1:
            raise KinesicsError(f"gamma must be in [0, 1), got {self.gamma}")
        if self.transition not in ("edge", "one_step", "persist"):
            raise KinesicsError(f"transition must be 'edge', 'one_step' or 'persist', got "
                                f"{self.transition!r}")
        if self.half_life_s is not None and not (np.isfinite(self.half_life_s)
                                                 and self.half_life_s > 0):
            raise KinesicsError(f"half_life_s must be a positive number, got "
                                f"{self.half_life_s!r}")
        if self.expectation not in ("exact", "paper"):
            raise KinesicsError(f"expectation must be 'exact' or 'paper', got "
                                f"{self.expectation!r}")
        if not self.choice_power > 0:
            raise KinesicsError(f"choice_power must be positive, got {self.choice_power}")
        if self.sigma is not None and not self.sigma > 0:
            raise KinesicsError(f"sigma must be positive, got {self.sigma}")

    def fit(self, table: EdgeTable, levels, combinations: np.ndarray,
            feature_index: np.ndarray, groups: np.ndarray | None = None,
            V0: np.ndarray | None = None) -> ValueFunction:
        """Compute ``V0``, ``P`` and solve ``V*``.

        Parameters
        ----------
        table : EdgeTable
        levels : ndarray of int, shape (T, S), or list of S arrays (T, L_s)
            Training voice levels per frame-store frame, or their probabilities per frame
            (see :func:`match_values`).
        combinations : ndarray of int, shape (n_f, S)
            The level tuple of each feature combination.
        feature_index : ndarray of int, shape (T,)
            Combination index per frame (``levels`` encoded).
        groups : ndarray of int, shape (T,), optional
            Take id per frame (no feature transition is counted across takes).
        V0 : ndarray, shape (E, n_f), optional
            ``V0`` made another way (e.g. :func:`state_match_values`); ``levels`` is then
            not read.
        """
        self._check_params()
        self.table_ = table
        combinations = np.asarray(combinations, dtype=np.int64)
        self.n_combinations_ = len(combinations)
        if V0 is None:
            V0 = match_values(levels, combinations, table.motion_start, table.motion_stop)
        elif np.shape(V0) != (table.n_edges, len(combinations)):
            raise KinesicsError(f"V0 has shape {np.shape(V0)}, expected "
                                f"({table.n_edges}, {len(combinations)})")
        self.V0_ = np.asarray(V0, dtype=float)
        self.V0_base_ = self.V0_.copy()  # before any refinement
        self.P_ = feature_transition_matrix(feature_index, self.n_combinations_, groups,
                                            self.prior)
        self._prepare(table)
        self.set_forbidden(None)
        self.V_, self.sweeps_ = self.solve(self.V0_)
        return self

    # ------------------------------------------------------------------ forbidden motion
    def set_forbidden(self, mask: np.ndarray | None) -> None:
        """Forbid (edge, combination) pairs: ``mask`` bool, shape (E, n_f), or None.

        A forbidden pair is left out of every choice and of the look-ahead's expectation
        (its ``V*`` is :data:`FORBIDDEN`) wherever its node is not a *dead end* of that
        combination: a place from which no path of allowed edges leads back to the rest of
        the graph (its largest strongly connected set of places), because every way on is
        forbidden, or leads only to such places, or only round a loop of them. Something
        must play there, so its out-edges stay choosable with their values (the labels have
        lowered them; :meth:`tables` marks them :data:`DEAD_END`), and the allowed edges
        that lead into it from the rest are forbidden too, so the look-ahead never walks in
        (that leaves every other place its way back). :meth:`forbid_report` counts the dead
        ends. Takes effect at the next solve.
        """
        table = self.table_
        if mask is None or not np.any(mask):
            self.forbid_ = None
            self._eff = None
            self._dead = None
            return
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (table.n_edges, self.n_combinations_):
            raise KinesicsError(f"forbidden mask must have shape ({table.n_edges}, "
                                f"{self.n_combinations_}), got {mask.shape}")
        self.forbid_ = mask
        dead = self._dead_places(mask)
        into = dead[table.next_node] & ~dead[table.src] & ~mask
        self._dead = dead
        self._eff = (mask | into) & ~dead[table.src]

    def _dead_places(self, mask: np.ndarray) -> np.ndarray:
        """(node, combination) pairs with out-edges from which no path of edges outside
        ``mask`` reaches the largest strongly connected set of nodes those edges join, or a
        node without out-edges (all of them, in a combination where ``mask`` leaves no
        edge)."""
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import breadth_first_order, connected_components

        table = self.table_
        N = table.n_nodes
        dead = np.zeros((N, mask.shape[1]), dtype=bool)
        groups: dict[bytes, list[int]] = {}  # combinations with the same mask: solved once
        for f in range(mask.shape[1]):
            groups.setdefault(np.packbits(mask[:, f]).tobytes(), []).append(f)
        for same in groups.values():
            ok = ~mask[:, same[0]]
            if ok.all():
                continue  # nothing forbidden: the graph as built (one strong component)
            if not ok.any():
                dead[:, same] = self._has_out[:, None]
                continue
            src, nxt = table.src[ok], table.next_node[ok]
            G = csr_matrix((np.ones(len(src), dtype=np.int8), (src, nxt)), shape=(N, N))
            _, comp = connected_components(G, directed=True, connection="strong")
            # the places that reach the main set (or a node without out-edges, where play
            # ends): a search back along the edges from a place N joined to all of those
            main = np.flatnonzero((comp == np.bincount(comp).argmax()) | ~self._has_out)
            back = csr_matrix((np.ones(len(src) + len(main), dtype=np.int8),
                               (np.r_[nxt, np.full(len(main), N)], np.r_[src, main])),
                              shape=(N + 1, N + 1))
            reach = np.zeros(N + 1, dtype=bool)
            reach[breadth_first_order(back, N, directed=True, return_predecessors=False)] = True
            dead[:, same] = (self._has_out & ~reach[:N])[:, None]
        return dead

    def forbid_report(self) -> dict[str, int]:
        """What the forbidden pairs leave: ``forbidden`` pairs in force, ``dead_ends``
        (node, combination) pairs from which only forbidden motion leads back to the rest of
        the graph (there the forbidden motion is only lowered), ``unreachable`` (node,
        combination) pairs every way into which is forbidden, ``empty`` combinations with no
        allowed edge at all."""
        if self._eff is None:
            return {"forbidden": 0, "dead_ends": 0, "unreachable": 0, "empty": 0}
        table = self.table_
        eff = self._eff
        n_f = eff.shape[1]
        into = np.zeros((table.n_nodes, n_f), dtype=np.int64)
        np.add.at(into, table.next_node, (~eff).astype(np.int64))
        had = np.bincount(table.next_node, minlength=table.n_nodes) > 0
        return {"forbidden": int(eff.sum()), "dead_ends": int(self._dead.sum()),
                "unreachable": int(np.sum(had[:, None] & (into == 0))),
                "empty": int(np.sum(self._dead[self._has_out].all(axis=0)))}

    def tables(self) -> tuple[np.ndarray, np.ndarray]:
        """The tables sessions play: ``V*`` and ``V0`` (the greedy policy's), forbidden pairs
        at :data:`FORBIDDEN` in both, the out-edges of dead ends lowered by :data:`DEAD_END`
        (copies)."""
        self._require()
        V, V0 = self.V_.copy(), self.V0_.copy()
        if getattr(self, "_eff", None) is not None:
            V0[self._eff] = FORBIDDEN
            dead = self._dead[self.table_.src]
            V[dead] += DEAD_END
            V0[dead] += DEAD_END
        return V, V0

    def _prepare(self, table: EdgeTable) -> None:
        D = np.asarray(table.distance, dtype=float)
        tr = np.asarray(table.kind) == TRANSITION
        sigma = self.sigma
        if sigma is None:
            pos = D[tr & (D > 0)]
            sigma = float(np.median(pos)) if len(pos) else 1.0
        self.sigma_ = float(sigma)
        self.p_t_ = (np.where(tr, np.exp(-D / self.sigma_), 1.0) if self.weigh_transitions
                     else np.ones(len(D)))
        self._unit_pt = bool(np.all(self.p_t_ == 1.0))
        if self.half_life_s is not None:
            if not table.fps:
                raise KinesicsError("half_life_s needs the edge table's fps")
            self._discount = 2.0 ** (-np.asarray(table.duration_frames, dtype=float)
                                     / (table.fps * self.half_life_s))
        else:
            self._discount = np.full(table.n_edges, float(self.gamma))
        # the cost grows with the transition's frame distance (1 x transition_cost at the
        # median distance): a jump between close frames costs little, a far one more
        med = _median(D[tr]) if tr.any() else 1.0
        self._cost = np.where(tr, float(self.transition_cost) * D / max(med, 1e-300),
                              0.0)[:, None]
        if self.transition == "persist":
            self._length_index = np.zeros(table.n_edges, dtype=np.int64)
            self._P_powers = np.eye(self.P_.shape[0])[None]
        elif self.transition == "edge":
            lengths, self._length_index = np.unique(table.duration_frames, return_inverse=True)
            self._P_powers = matrix_powers(self.P_, lengths)
        else:
            self._length_index = np.zeros(table.n_edges, dtype=np.int64)
            self._P_powers = self.P_[None]
        # Nodes' out-edges, sorted by node, for segment maxima.
        self._order = table.out_order
        self._ptr = table.out_ptr
        self._has_out = np.diff(self._ptr) > 0
        self._out_nodes = np.flatnonzero(self._has_out)
        self._out_starts = np.asarray(self._ptr[:-1])[self._has_out]
        # The argmax sweeps' node maxima by rank: nodes in order of falling out-degree
        # (where[n] is node n's place), edges so that slice k holds the k-th out-edge of each
        # node that has one (a prefix of that order): a node's largest value is then a few
        # element-wise maxima of contiguous slices, not one segment reduction per node.
        deg = np.diff(self._ptr)
        rank_nodes = np.argsort(-deg, kind="stable")
        top = int(deg.max(initial=0))
        ranked = None
        self._rank_counts = None
        if 0 < top <= MAX_RANKS:
            sdeg = deg[rank_nodes]
            self._rank_counts = [int(np.sum(sdeg > k)) for k in range(top)]
            starts = self._ptr[rank_nodes]
            ranked = np.concatenate([self._order[starts[:c] + k]
                                     for k, c in enumerate(self._rank_counts)])
        n_f = self.P_.shape[0]
        few = n_f * n_f * table.n_edges <= MAX_EDGE_COEFFICIENTS
        # The sweeps hold V transposed, (n_f, E), edges in one order: by rank when P is
        # applied per edge (the maxima need no gather), else by length group (each group's
        # columns one contiguous block for its power of P).
        if few and ranked is not None:
            order = ranked
        else:
            order = np.argsort(self._length_index, kind="stable")
        self._sweep_order = order
        inv = np.empty_like(order)
        inv[order] = np.arange(len(order))
        self._sweep_next = np.asarray(table.next_node)[order]
        if ranked is not None:
            self._rank_take = None if order is ranked else inv[ranked]
            where = np.empty(table.n_nodes, dtype=np.int64)
            where[rank_nodes] = np.arange(table.n_nodes)
            self._rank_next = where[self._sweep_next]
        disc = self._discount[order]
        if few:
            # discount x P_e per edge, (n_f, n_f, E): P is applied to all edges at once
            # instead of in one small product per length group
            self._coef = np.ascontiguousarray(
                (self._P_powers[self._length_index[order]] * disc[:, None, None])
                .transpose(1, 2, 0))
        else:
            self._coef = None
            self._disc_s = disc
            bounds = np.flatnonzero(np.diff(self._length_index[order])) + 1
            ends = np.r_[bounds, len(order)].astype(np.int64)
            begins = np.r_[0, bounds].astype(np.int64)
            self._group_spans = [(int(self._length_index[order[i]]), int(i), int(j))
                                 for i, j in zip(begins, ends, strict=True) if j > i]

    # ------------------------------------------------------------------ saving
    def to_arrays(self) -> dict[str, np.ndarray]:
        """The solved state as plain arrays (``V0`` before and after refinement, ``V``, ``P``,
        and ``sigma`` / ``sweeps``); the edge table is rebuilt from the graph on load."""
        self._require()
        out = {"V0_base": self.V0_base_, "V0": self.V0_, "V": self.V_, "P": self.P_,
               "sigma": np.array(self.sigma_), "sweeps": np.array(self.sweeps_)}
        if hasattr(self, "edge_codes_"):
            out["edge_codes"] = self.edge_codes_
        return out

    @classmethod
    def from_arrays(cls, table: EdgeTable, arrays: dict[str, np.ndarray],
                    **params) -> ValueFunction:
        """Rebuild a solved value function on ``table`` from :meth:`to_arrays` output.

        ``params`` are the constructor parameters (``sigma`` is taken from the arrays).

        Raises
        ------
        KinesicsError
            Missing arrays or shapes that do not fit the table.
        """
        missing = [k for k in ("V0_base", "V0", "V", "P", "sigma", "sweeps") if k not in arrays]
        if missing:
            raise KinesicsError(f"value-function arrays are missing {', '.join(missing)}")
        params["sigma"] = float(arrays["sigma"])
        self = cls(**params)
        self._check_params()
        P = np.asarray(arrays["P"], dtype=float)
        V = np.asarray(arrays["V"], dtype=float)
        n_f = P.shape[0] if P.ndim == 2 else -1
        E = table.n_edges
        if P.shape != (n_f, n_f) or any(np.shape(arrays[k]) != (E, n_f)
                                         for k in ("V0_base", "V0", "V")):
            raise KinesicsError(f"value table {V.shape} / P {P.shape} do not fit the graph's "
                                f"{E} edges")
        self.table_ = table
        self.P_ = P
        self.n_combinations_ = n_f
        self._prepare(table)
        self.V0_base_ = np.asarray(arrays["V0_base"], dtype=float)
        self.V0_ = np.array(arrays["V0"], dtype=float)
        self.V_ = V.copy()
        self.sweeps_ = int(arrays["sweeps"])
        self.set_forbidden(None)  # the model restores its refinements' mask
        if "edge_codes" in arrays:
            self.set_edge_codes(arrays["edge_codes"])
        return self

    def _require(self) -> None:
        if not hasattr(self, "V_"):
            raise NotFittedError("this ValueFunction is not fitted yet: call fit() first")

    # ------------------------------------------------------------------ Bellman
    def node_values(self, V: np.ndarray) -> np.ndarray:
        """``<V>(n, f)`` for every node and combination, shape ``(N, n_f)``."""
        table = self.table_
        N = table.n_nodes
        n_f = V.shape[1]
        if self._unit_pt and table.n_edges and getattr(self.choice, "always_best", False):
            # the common case, in every sweep: scores are the values and the choice takes
            # the best, so <V> is each node's largest out-edge value (0 without out-edges)
            return self._max_out(V[self._order], np.zeros((N, n_f)))
        scores = V if self._unit_pt else self.p_t_[:, None] * V  # (E, n_f)
        best_score = np.full((N, n_f), -np.inf)
        best_val = np.zeros((N, n_f))
        if table.n_edges:
            s_sorted = scores[self._order]
            starts = self._ptr[:-1][self._has_out]
            seg_max = np.maximum.reduceat(s_sorted, starts, axis=0)
            best_score[self._has_out] = seg_max
        if table.n_edges and self._unit_pt:
            # scores are the values themselves: the arg-max edge's value is the maximum
            best_val[self._has_out] = seg_max
        elif table.n_edges:
            # value of the arg-max edge (first maximum in each segment)
            node_of = table.src[self._order]
            is_max = s_sorted >= best_score[node_of]
            # first position per (node, f) where is_max holds
            pos = np.arange(len(self._order))[:, None] * np.ones((1, n_f), dtype=np.int64)
            pos = np.where(is_max, pos, np.iinfo(np.int64).max)
            first = np.minimum.reduceat(pos, starts, axis=0)
            arg = self._order[first]  # (n_has, n_f) edge ids
            cols = np.arange(n_f)[None, :]
            best_val[self._has_out] = V[arg, cols]
        if getattr(self.choice, "always_best", False):
            # the choice always takes the best edge (p_best 1): <V> is its value, 0 at a
            # node without out-edges (the general formula below gives the same numbers)
            if self.expectation == "paper":
                return np.where(np.isfinite(best_score), best_score, 0.0)
            return best_val
        cont = table.continuation
        has_c = cont >= 0
        v_cont = np.zeros((N, n_f))
        v_cont[has_c] = V[cont[has_c]]
        finite = np.isfinite(best_score)
        bs = np.where(finite, best_score, 0.0)
        p_best = (choice_probability(bs, v_cont, self.choice_power) if self.choice is None
                  else self.choice.p_best(bs, v_cont))
        p = np.where(has_c[:, None], p_best, 1.0)
        take_best = bs if self.expectation == "paper" else best_val
        out = p * take_best + (1.0 - p) * v_cont
        return np.where(finite, out, 0.0)

    def _max_out(self, S: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``out[n]`` = the largest row of ``S`` (rows in out-edge order, :attr:`_order`)
        among node ``n``'s out-edges, for nodes with out-edges (other rows untouched)."""
        out[self._out_nodes] = np.maximum.reduceat(S, self._out_starts, axis=0)
        return out

    def solve(self, V0: np.ndarray, warm: np.ndarray | None = None,
              tol: float | None = None) -> tuple[np.ndarray, int]:
        """Iterate ``V = V0 + gamma * P_e <V>(next)`` to the tolerance (``tol``, default
        :attr:`tol`).

        Returns
        -------
        V : ndarray, shape (E, n_f)
        sweeps : int
            Sweeps used.
        """
        table = self.table_
        tol = self.tol if tol is None else float(tol)
        V = (V0 if warm is None else warm).astype(float, copy=True)
        eff = getattr(self, "_eff", None)
        if warm is not None:  # pairs forbidden before but not now start from their V0
            V[V <= FORBIDDEN] = V0[V <= FORBIDDEN]
        if eff is not None:
            V[eff] = FORBIDDEN
        g = self._sweep_order
        cur = np.ascontiguousarray(V[g].T)  # (n_f, E), edges in the sweeps' order
        base = np.ascontiguousarray((V0 - self._cost)[g].T)
        effT = np.ascontiguousarray(eff[g].T) if eff is not None else None
        ranked = (self._unit_pt and table.n_edges > 0 and self._rank_counts is not None
                  and getattr(self.choice, "always_best", False))
        if ranked:  # <V>(n) is the largest value of n's out-edges (see node_values)
            S = cur if self._rank_take is None else np.empty_like(cur)
            U = np.zeros((cur.shape[0], table.n_nodes))  # in rank order, 0 without out-edges
            counts = self._rank_counts
        W, new, diff = np.empty_like(cur), np.empty_like(cur), np.empty_like(cur)
        V_edge = np.empty_like(V)
        delta = np.inf
        for sweep in range(1, self.max_sweeps + 1):
            # value of the next choice per next feature
            if ranked:
                if self._rank_take is not None:
                    np.take(cur, self._rank_take, axis=1, out=S)
                else:
                    S = cur
                U[:, :counts[0]] = S[:, :counts[0]]
                at = counts[0]
                for c in counts[1:]:
                    np.maximum(U[:, :c], S[:, at:at + c], out=U[:, :c])
                    at += c
                np.take(U, self._rank_next, axis=1, out=W)
            else:
                V_edge[g] = cur.T
                np.take(self.node_values(V_edge).T, self._sweep_next, axis=1, out=W)
            self._backup(W, base, new)  # V0 - cost + discount * P_e <V>(next)
            if effT is not None:
                new[effT] = FORBIDDEN
            np.subtract(new, cur, out=diff)
            delta = float(np.max(np.abs(diff, out=diff))) if V.size else 0.0
            cur, new = new, cur
            if delta < tol:
                V_edge[g] = cur.T
                return V_edge, sweep
        V_edge[g] = cur.T
        warnings.warn(KinesicsWarning(
            f"value iteration stopped after {self.max_sweeps} sweeps without converging (last "
            f"change {delta:.3g}, tolerance {tol:g}); V* is approximate"), stacklevel=2)
        return V_edge, self.max_sweeps

    def _backup(self, W: np.ndarray, base: np.ndarray, out: np.ndarray) -> None:
        """``out = base + discount_e * P_e W`` for every edge, all ``(n_f, E)`` in the sweeps'
        order."""
        if self._coef is not None:
            np.einsum("ije,je->ie", self._coef, W, out=out)
        else:
            for li, a, b in self._group_spans:
                np.matmul(self._P_powers[li], W[:, a:b], out=out[:, a:b])
            out *= self._disc_s
        out += base

    # ------------------------------------------------------------------ refinement
    def set_edge_codes(self, edge_codes: np.ndarray) -> None:
        """Describe each edge's motion by the share of its frames in each motion code, shape
        ``(E, K)`` (stored with unit rows as :attr:`edge_codes_`): the motion rule of
        :meth:`kinesics.model.ListenerModel.refine` lets good and bad reach, in part, every
        edge of the labelled motion's posture by the cosine of these."""
        h = np.asarray(edge_codes, dtype=float)
        if h.ndim != 2 or h.shape[0] != self.V0_.shape[0] or not np.all(np.isfinite(h)):
            raise KinesicsError(f"edge codes must be finite with shape ({self.V0_.shape[0]}, K),"
                                f" got {h.shape}")
        n = np.linalg.norm(h, axis=1, keepdims=True)
        self.edge_codes_ = h / np.where(n > 0, n, 1.0)

    def apply(self, V0: np.ndarray, edges: np.ndarray, combos: np.ndarray,
              labels: np.ndarray) -> np.ndarray:
        """``V0`` with feedback items applied in order (a new array): the paper's rule, each
        item sets ``V0[edge, combo] = label`` (later items win)."""
        V0 = np.array(V0, dtype=float)
        for e, f, lab in zip(np.asarray(edges), np.asarray(combos), np.asarray(labels),
                             strict=True):
            V0[e, f] = lab
        return V0

    def refine(self, edges: np.ndarray, combos: np.ndarray, labels: np.ndarray,
               tol: float | None = None) -> int:
        """Apply feedback items (labels 1, 0 or -1; see :meth:`apply`) and re-solve,
        warm-started, to ``tol`` (default :attr:`tol`).

        Returns the sweeps used.
        """
        self._require()
        edges = np.asarray(edges, dtype=np.int64)
        combos = np.asarray(combos, dtype=np.int64)
        labels = np.asarray(labels, dtype=float)
        E, n_f = self.V0_.shape
        if len(edges) and (edges.min() < 0 or edges.max() >= E):
            raise KinesicsError(f"feedback names an edge outside 0..{E - 1}")
        if len(combos) and (combos.min() < 0 or combos.max() >= n_f):
            raise KinesicsError(f"feedback names a feature combination outside 0..{n_f - 1}")
        V0 = self.apply(self.V0_, edges, combos, labels)
        self.V0_ = V0
        self.V_, sweeps = self.solve(V0, warm=self.V_, tol=tol)
        self.sweeps_ = sweeps
        return sweeps


def _median(x: np.ndarray) -> float:
    """``np.median`` of a 1-D float array, the same bits, without importing ``numpy.ma``
    (``np.median`` does, 16 ms of every process that loads a model)."""
    n = len(x)
    lo, hi = (n - 1) // 2, n // 2
    part = np.partition(x, [lo, hi])
    return float((part[lo] + part[hi]) / 2)
