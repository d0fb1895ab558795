"""Building a motion graph: features, blocked minima, nodes, edges, pruning."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from kinesics.errors import GraphError
from kinesics.graph.blend import alignment, blend_steps
from kinesics.graph.config import GraphConfig
from kinesics.graph.distance import all_minima, nearest_neighbours_by_kind
from kinesics.graph.features import FrameFeatures, compute_features, exact_distance
from kinesics.graph.graph import CONTINUATION, TRANSITION, MotionGraph
from kinesics.motion.motion import Motion, concatenate, rotation_steps
from kinesics.motion.skeleton import Skeleton


def _prepare(motions: Sequence[Motion], names: Sequence[str] | None,
             skeleton: Skeleton | None) -> tuple[list[Motion], list[str], Skeleton, float]:
    if len(motions) == 0:
        raise GraphError("build_graph needs at least one motion")
    names = [f"take{i}" for i in range(len(motions))] if names is None else [str(n)
                                                                            for n in names]
    if len(names) != len(motions):
        raise GraphError(f"{len(names)} names given for {len(motions)} motions")
    sk = motions[0].skeleton if skeleton is None else skeleton
    fps = motions[0].fps
    max_off = 0.0
    takes = []
    for name, m in zip(names, motions, strict=True):
        sk.check_same_topology(m.skeleton, f"take {name!r} and the graph skeleton")
        if abs(m.fps - fps) > 1e-6 * fps:
            raise GraphError(f"take {name!r} is at {m.fps:g} fps but the first take at "
                             f"{fps:g} fps; resample the takes to one rate first")
        max_off = max(max_off, sk.max_offset_difference(m.skeleton))
        takes.append(m if m.skeleton is sk else m.with_skeleton(sk))
    return takes, names, sk, max_off


def build_graph(motions: Sequence[Motion], names: Sequence[str] | None = None,
                config: GraphConfig | None = None, skeleton: Skeleton | None = None,
                progress: Callable[[str], None] | None = None) -> MotionGraph:
    """Build the motion graph of one or more takes.

    Parameters
    ----------
    motions : sequence of Motion
        Takes sharing joint names and parents (offsets may differ) and one frame rate.
    names : sequence of str, optional
        Take names (default ``take0, take1, ...``).
    config : GraphConfig, optional
    skeleton : Skeleton, optional
        The graph's skeleton (default: the first take's). Every take is put on it with
        :meth:`Motion.with_skeleton`; the largest offset difference is in ``stats``.
    progress : callable(str), optional
        Called with progress messages on long builds.

    Returns
    -------
    MotionGraph

    Raises
    ------
    SkeletonMismatchError
        A take's joint names or parents differ (the message names the first difference).
    GraphError
        Different frame rates, or no usable transitions.

    Notes
    -----
    1. Frame distance and its screen: :mod:`kinesics.graph.features`.
    2. Threshold: ``threshold_factor`` times the ``threshold_quantile`` of the nearest-neighbour
       distances of ``threshold_sample`` evenly spaced frames (unit-free).
    3. Candidates: local minima of the screen below the threshold over the upper-triangle blocks
       (:func:`kinesics.graph.distance.minima_block`); their exact distance must also be below
       it. A minimum at ``(a, b)`` gives the transitions ``a -> b`` and ``b -> a``; the blend
       is centred on the matched pair: a transition from frame ``i = a - k//2`` to frame
       ``j = b + k - k//2`` mixes ``i .. i+k-1`` with ``j-k .. j-1``, and the destination's
       root is aligned (floor position and heading) at ``b`` onto ``a``.
    4. Nodes: transitions are accepted by increasing distance; each end becomes a node unless a
       different node of the same take lies closer than ``min_clip_s`` (then the transition is
       dropped), and a node takes at most ``max_transitions_per_node`` outgoing transitions.
    5. Pop filter (``pop_quantile``): a transition is dropped when, anywhere from the source
       frame before its blend to the destination frame after it, a joint turns by more per
       frame than the ``pop_quantile`` of all per-frame rotation changes in the takes, or the
       root moves further per frame than it ever does in them.
    6. Edges: a continuation edge from each node to the next node of its take, and the
       transition edges. Pruned to the largest strongly connected component; continuation
       edges are then re-linked to the next kept node.
    """
    t_start = time.perf_counter()
    config = config or GraphConfig()
    say = progress or (lambda msg: None)
    takes, names, sk, max_off = _prepare(motions, names, skeleton)
    fps = takes[0].fps
    frames = concatenate(takes) if len(takes) > 1 else takes[0]
    F = frames.n_frames
    k = config.blend_frames(fps)
    h = k // 2
    min_clip = max(1, int(round(config.min_clip_s * fps)))

    say(f"features of {F} frames in {len(takes)} takes")
    feats = compute_features(takes, config)
    offsets = feats.take_offsets
    take = feats.take

    # Thresholds from the data's own nearest-neighbour distances.
    n_sample = min(config.threshold_sample, F)
    sample = np.unique(np.linspace(0, F - 1, n_sample).round().astype(np.int64))
    per_kind = config.threshold_neighbours == "per_kind" and len(takes) > 1

    kinds = ("other", "same") if per_kind else ("any",)
    neighbours = nearest_neighbours_by_kind(feats, sample, config.block_size, kinds)

    def rule(where: str) -> tuple[float, np.ndarray]:
        nn = neighbours[where][1]
        nn = nn[np.isfinite(nn)]
        if nn.size == 0:
            return float("nan"), nn
        return float(config.threshold_factor * np.quantile(nn, config.threshold_quantile)), nn

    if per_kind:
        threshold, nn = rule("other")
        threshold_same, _ = rule("same")
        if not np.isfinite(threshold_same):  # takes shorter than the exclusion window
            threshold_same = 0.0
    else:
        threshold, nn = rule("any")
        threshold_same = threshold
    if not np.isfinite(threshold):
        raise GraphError("no frame has a possible transition partner: the takes are shorter "
                         f"than the exclusion window ({config.exclude_s} s); lower exclude_s")
    threshold_same = min(threshold_same, threshold)
    say(f"thresholds {threshold:.4g} across takes, {threshold_same:.4g} within a take; "
        "finding local minima")

    mins = all_minima(feats, threshold, config.block_size, progress=say,
                      threshold_same=threshold_same)
    n_minima = int(mins.a.shape[0])
    d = exact_distance(feats, mins.a, mins.b) if n_minima else np.zeros(0)
    ok = d < np.where(take[mins.a] == take[mins.b], threshold_same, threshold)
    a, b, d = mins.a[ok], mins.b[ok], d[ok]
    # Both directions of every minimum: source frame i, destination frame j.
    src = np.concatenate((a - h, b - h))
    dst = np.concatenate((b + k - h, a + k - h))
    ma = np.concatenate((a, b))
    mb = np.concatenate((b, a))
    dd = np.concatenate((d, d))
    start_s, end_s = offsets[take[ma]], offsets[take[ma] + 1]
    start_d, end_d = offsets[take[mb]], offsets[take[mb] + 1]
    fits = (src >= start_s) & (src + k <= end_s) & (dst - k >= start_d) & (dst < end_d)
    src, dst, ma, mb, dd = src[fits], dst[fits], ma[fits], mb[fits], dd[fits]
    order = np.argsort(dd, kind="stable")
    src, dst, ma, mb, dd = src[order], dst[order], ma[order], mb[order], dd[order]
    # Thin out: the best candidate per (source, destination) pair of min_clip-long windows, and
    # the best few per source window (node placement could not use more of them anyway).
    src, dst, ma, mb, dd = _thin(src, dst, ma, mb, dd, min_clip,
                                 2 * config.max_transitions_per_node)
    say(f"{n_minima} local minima, {src.shape[0]} candidate transitions")

    # Greedy node placement (by increasing distance), snapping ends onto nearby nodes.
    src, dst, ma, mb, dd = _place_nodes(feats, src, dst, dd, k, h, min_clip, threshold,
                                        threshold_same, config.max_transitions_per_node)
    n_placed = int(src.shape[0])

    # Alignment of every transition at its matched pair.
    root_pos = frames.translations[:, 0]
    root_rot = frames.rotations[:, 0]
    yaw, shift = alignment(root_pos, root_rot, ma, mb)

    # Pop filter: no blend may turn a joint or move the root faster than the data does.
    pop_limit = root_limit = float("nan")
    if config.pop_quantile is not None and src.shape[0]:
        change, steps = _source_steps(frames, offsets)
        pop_limit = float(np.quantile(change, config.pop_quantile))
        root_limit = float(steps.max())
        rc, rs = blend_steps(frames.translations, frames.rotations, src, dst, k, yaw, shift,
                             offsets[take[src]])
        smooth = (rc <= pop_limit) & (rs <= root_limit)
        src, dst, dd, yaw, shift = src[smooth], dst[smooth], dd[smooth], yaw[smooth], \
            shift[smooth]
        say(f"{n_placed} transitions placed, {int(smooth.sum())} pass the pop filter "
            f"(per-frame rotation <= {np.degrees(pop_limit):.2f} deg, root step <= "
            f"{root_limit:.4g})")
    if src.shape[0] == 0:
        why = (f"all {n_placed} candidate transitions fail the pop filter (pop_quantile "
               f"{config.pop_quantile})" if n_placed else f"threshold {threshold:.4g}")
        raise GraphError(
            f"no transitions found among {F} frames ({why}); raise threshold_quantile or "
            "threshold_factor, lower min_clip_s / exclude_s, or give more motion")
    is_node = np.zeros(F, dtype=bool)
    is_node[src] = True
    is_node[dst] = True
    node_frame = np.flatnonzero(is_node)

    node_of = np.full(F, -1, dtype=np.int64)
    node_of[node_frame] = np.arange(node_frame.shape[0])
    t_src, t_dst = node_of[src], node_of[dst]
    n_before = node_frame.shape[0]

    # Prune to the largest strongly connected component.
    c_src, c_dst = _continuations(node_frame, take, np.ones(n_before, dtype=bool))
    es = np.concatenate((c_src, t_src))
    ed = np.concatenate((c_dst, t_dst))
    keep = largest_strong_component(n_before, es, ed)
    n_kept = int(keep.sum())
    if n_kept < 2:
        raise GraphError(f"the graph has no cycle (largest strongly connected component: "
                         f"{n_kept} node); raise threshold_quantile or add more motion")
    new_id = np.cumsum(keep) - 1
    tk = keep[t_src] & keep[t_dst]
    t_src, t_dst = new_id[t_src[tk]], new_id[t_dst[tk]]
    dd, yaw, shift = dd[tk], yaw[tk], shift[tk]
    node_frame = node_frame[keep]
    c_src, c_dst = _continuations(node_frame, take, np.ones(n_kept, dtype=bool))

    n_c, n_t = c_src.shape[0], t_src.shape[0]
    seconds = time.perf_counter() - t_start
    stats = {
        "frames": int(F),
        "takes": len(takes),
        "seconds_of_motion": float(F / fps),
        "nodes": int(n_kept),
        "nodes_before_pruning": int(n_before),
        "share_kept": float(n_kept / n_before),
        "continuation_edges": int(n_c),
        "transition_edges": int(n_t),
        "local_minima": n_minima,
        "threshold": threshold,
        "threshold_within_take": threshold_same,
        "threshold_rule": (
            f"{config.threshold_factor} x quantile {config.threshold_quantile} of the "
            f"nearest-neighbour distances of {sample.size} frames"
            + (" (in other takes for pairs across takes, in the own take for pairs within one)"
               if per_kind else "")),
        "nearest_neighbour_median": float(np.median(nn)) if nn.size else float("nan"),
        "transitions_placed": n_placed,
        "pop_limit_deg": float(np.degrees(pop_limit)),
        "root_step_limit": root_limit,
        "blend_frames": int(k),
        "min_clip_frames": int(min_clip),
        "exclude_frames": int(feats.exclude_frames),
        "max_offset_difference": float(max_off),
        "seconds": float(seconds),
    }
    say(f"{n_kept} nodes, {n_c} continuation + {n_t} transition edges "
        f"({seconds:.1f} s)")
    return MotionGraph(
        frames=frames, take_names=tuple(names), take_offsets=offsets, node_frame=node_frame,
        edge_src=np.concatenate((c_src, t_src)), edge_dst=np.concatenate((c_dst, t_dst)),
        edge_kind=np.concatenate((np.full(n_c, CONTINUATION), np.full(n_t, TRANSITION))),
        edge_distance=np.concatenate((np.zeros(n_c), dd)),
        edge_yaw=np.concatenate((np.zeros(n_c), yaw)),
        edge_shift=np.concatenate((np.zeros((n_c, 2)), shift)),
        blend_frames=k, stats=stats, config=config.to_dict(),
    )


def largest_strong_component(n_nodes: int, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Bool mask ``(n_nodes,)`` of the largest strongly connected component of a digraph.

    Ties between equally large components go to the one holding the lowest node id.
    """
    adj = coo_matrix((np.ones(src.shape[0]), (src, dst)), shape=(n_nodes, n_nodes)).tocsr()
    _, labels = connected_components(adj, directed=True, connection="strong")
    counts = np.bincount(labels)
    return labels == int(np.argmax(counts))


def _source_steps(frames: Motion, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame rotation changes (all joints, radians) and root steps within the takes."""
    ch, st = [], []
    for t in range(len(offsets) - 1):
        a, b = int(offsets[t]), int(offsets[t + 1])
        if b - a < 2:
            continue
        ch.append(rotation_steps(frames[a:b]).ravel())
        st.append(np.linalg.norm(np.diff(frames.translations[a:b, 0], axis=0), axis=1))
    if not ch:
        return np.zeros(1), np.zeros(1)
    return np.concatenate(ch), np.concatenate(st)


def _thin(src: np.ndarray, dst: np.ndarray, ma: np.ndarray, mb: np.ndarray, dd: np.ndarray,
          window: int, per_window: int) -> tuple[np.ndarray, ...]:
    """Keep the first (best) candidate of each window pair and ``per_window`` per source window.

    Candidates must be sorted by distance; the result stays sorted.
    """
    if src.shape[0] == 0:
        return src, dst, ma, mb, dd
    ws, wd = src // window, dst // window
    key = ws * (int(wd.max()) + 1) + wd
    _, first = np.unique(key, return_index=True)
    sel = np.sort(first)
    ws = ws[sel]
    order = np.lexsort((np.arange(sel.shape[0]), ws))  # by window, then by distance
    grp = ws[order]
    starts = np.flatnonzero(np.r_[True, grp[1:] != grp[:-1]])
    rank = np.arange(order.shape[0]) - np.repeat(starts, np.diff(np.r_[starts, order.shape[0]]))
    keep = np.zeros(sel.shape[0], dtype=bool)
    keep[order[rank < per_window]] = True
    sel = sel[keep]
    return src[sel], dst[sel], ma[sel], mb[sel], dd[sel]


def _place_nodes(feats: FrameFeatures, src: np.ndarray, dst: np.ndarray, dd: np.ndarray,
                 k: int, h: int, min_clip: int, threshold: float, threshold_same: float,
                 cap: int) -> tuple[np.ndarray, ...]:
    """Accept candidate transitions ``src -> dst`` (sorted by distance ``dd``) greedily.

    An end that is already a node is used as is; an end with no node within ``min_clip - 1``
    frames of its take becomes a node; otherwise it is snapped onto the nearest node and the
    transition's exact distance is re-measured at the shifted matched pair (kept only if still
    below ``threshold``, or ``threshold_same`` within one take). A node takes at most ``cap``
    outgoing transitions; a frame pair is used once.

    Returns
    -------
    src, dst, ma, mb, dd : ndarray, shape (n,)
        Accepted transitions: node frames, matched pair (alignment frames) and distance.
    """
    F = feats.n_frames
    offsets, take = feats.take_offsets, feats.take
    rot, vec, w = feats.rotations, feats.vectors, feats.weights
    is_node = np.zeros(F, dtype=bool)
    n_out = np.zeros(F, dtype=np.int64)
    lo_of = offsets[take].tolist()
    hi_of = offsets[take + 1].tolist()
    seen: set[tuple[int, int]] = set()
    out: list[tuple[int, int, float]] = []
    excl = feats.exclude_frames

    def resolve(f: int) -> int:
        if is_node[f]:
            return f
        lo, hi = max(f - min_clip + 1, lo_of[f]), min(f + min_clip, hi_of[f])
        near = np.flatnonzero(is_node[lo:hi])
        if near.shape[0] == 0:
            return f
        return int(lo + near[np.argmin(np.abs(near + lo - f))])

    for i, j, d in zip(src.tolist(), dst.tolist(), dd.tolist(), strict=True):
        i2, j2 = resolve(i), resolve(j)
        if n_out[i2] >= cap or (i2, j2) in seen:
            continue
        if i2 != i or j2 != j:
            a, b = i2 + h, j2 - k + h
            if not (i2 + k <= hi_of[i] and j2 - k >= lo_of[j] and j2 < hi_of[j]):
                continue
            if take[a] == take[b] and abs(a - b) < excl:
                continue
            limit = threshold_same if take[a] == take[b] else threshold
            c = np.abs(np.sum(rot[a] * rot[b], axis=-1))
            th = 2.0 * np.arctan2(np.sqrt(np.maximum(1.0 - c * c, 0.0)), c)
            dv = vec[a] - vec[b]
            d = float(th * th @ w + dv @ dv)
            if d >= limit:
                continue
        is_node[i2] = True
        is_node[j2] = True
        n_out[i2] += 1
        seen.add((i2, j2))
        out.append((i2, j2, d))
    if not out:
        z = np.zeros(0, dtype=np.int64)
        return z, z, z, z, np.zeros(0)
    arr = np.array(out)
    s, t = arr[:, 0].astype(np.int64), arr[:, 1].astype(np.int64)
    return s, t, s + h, t - k + h, arr[:, 2]


def _continuations(node_frame: np.ndarray, take: np.ndarray,
                   keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Continuation edges (node ids) from each kept node to the next kept node of its take."""
    ids = np.flatnonzero(keep)
    if ids.shape[0] < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    same = take[node_frame[ids[:-1]]] == take[node_frame[ids[1:]]]
    return ids[:-1][same], ids[1:][same]
