"""Building a motion graph: features, blocked minima, nodes, edges, pruning."""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from kinesics.errors import GraphError
from kinesics.graph.blend import alignment, blend_steps
from kinesics.graph.config import GraphConfig
from kinesics.graph.distance import all_minima, nearest_neighbours_by_kind
from kinesics.graph.engine import LocalEngine
from kinesics.graph.features import FrameFeatures, compute_features, exact_distance
from kinesics.graph.graph import CONTINUATION, TRANSITION, MotionGraph
from kinesics.graph.search import (
    Screen,
    candidate_minima,
    coarse_neighbours,
    copy_pairs,
    copy_tolerance,
    n_windows,
    restricted_neighbours,
)
from kinesics.motion.motion import Motion, concatenate, rotation_steps
from kinesics.motion.skeleton import Skeleton

#: The pop filter never refuses a blend that turns a joint slower than this (degrees per
#: second): a quantile of a nearly still listener's own changes is far below anything visible.
POP_FLOOR_DEG_S = 20.0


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


def check_buildable(takes: Sequence[Motion], names: Sequence[str], config: GraphConfig) -> None:
    """Refuse, before any work that grows with frames or joints, takes that cannot make a
    graph: a take without frames, a take shorter than a blend, a single take shorter than
    the exclusion window (no frame has a partner), and frame features too big for memory.

    Costs O(takes + joints): no frame data is touched.

    Raises
    ------
    GraphError
        Naming the take and what it would need.
    """
    fps = takes[0].fps
    k = config.blend_frames(fps)
    for name, m in zip(names, takes, strict=True):
        if m.n_frames == 0:
            raise GraphError(f"take {name!r} has no frames (its Frames: is 0); a motion graph "
                             "needs motion: remove the take or re-export it")
        if m.n_frames < k + 1:
            raise GraphError(
                f"take {name!r} has {m.n_frames} frame(s), fewer than the {k + 1} a transition "
                f"needs (a blend of {k} frames, blend_s {config.blend_s:g} s at {fps:g} fps, "
                "and a frame to leave from); give longer takes or a shorter blend_s")
    F = sum(m.n_frames for m in takes)
    excl = int(np.ceil(config.exclude_s * fps - 1e-9))
    if len(takes) == 1 and F <= excl:
        raise GraphError(
            f"take {names[0]!r} lasts {F} frames ({F / fps:.3g} s), not longer than the "
            f"exclusion window ({config.exclude_s:g} s = {excl} frames): no frame has a "
            "possible transition partner; give a longer take, more takes or a lower exclude_s")
    J = takes[0].n_joints
    columns = 10 * J + 3 * J + 4 + 6 * J  # rotation embedding, velocities, translations
    need = 3 * 8 * F * columns  # the embedding, its projection and the vector terms, float64
    try:
        ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        ram = 0
    if ram and need > ram // 2:
        raise GraphError(
            f"the frame features of {F} frames of a {J}-joint skeleton would need about "
            f"{need / 1e9:.1f} GB, more than half this machine's memory ({ram / 1e9:.1f} GB); "
            "use fewer frames (shorter or fewer takes) or a skeleton with fewer joints")


def build_graph(motions: Sequence[Motion], names: Sequence[str] | None = None,
                config: GraphConfig | None = None, skeleton: Skeleton | None = None,
                progress: Callable[[str], None] | None = None, engine=None) -> MotionGraph:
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
    engine : optional
        Where the distance tasks run (:mod:`kinesics.graph.engine`: in this process by
        default, or a Dask cluster); the graph is the same wherever they run.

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
       distances of ``threshold_sample`` evenly spaced frames (unit-free); the coverage bound
       is the same at ``coverage_quantile``.
    3. Candidates: local minima of the screen below the threshold over the upper-triangle blocks
       (:func:`kinesics.graph.distance.minima_block`); their exact distance must also be below
       it. A minimum ``(a, b)`` gives the transitions ``a -> b`` and ``b -> a``; the blend
       is centred on the pair: a transition from frame ``i = a - k//2`` to frame
       ``j = b + k - k//2`` mixes ``i .. i+k-1`` with ``j-k .. j-1``, and the destination's
       root is aligned (floor position and heading) at ``b`` onto ``a``.
    4. Nodes: transitions are accepted by increasing distance; each end becomes a node unless a
       different node of the same take lies closer than ``min_clip_s`` (then the end is moved
       onto that node and the distance measured again), and a node takes at most
       ``max_transitions_per_node`` outgoing transitions.
    5. Pop filter (``pop_quantile``): a transition is dropped when, anywhere from the source
       frame before its blend to the destination frame after it, a joint turns by more per
       frame than the ``pop_quantile`` of all per-frame rotation changes in the takes, or the
       root moves further per frame than it ever does in them.
    6. Edges: a continuation edge from each node to the next node of its take, and the
       transition edges. Pruned to the largest strongly connected component; continuation
       edges are then re-linked to the next kept node.
    7. Coverage pass (``coverage_quantile``). A pruned graph plays the frames between the first
       and last kept node of each take. Pruning loses a take's start (no way in), its end (no
       way out) or the whole take (far from the others: its transitions reach only itself or
       another lost take), and a take may have long stretches without a node. So nodes are
       wanted where a transition could make them count: a way in at the first frames a
       transition can arrive at (a blend after the take's start) and a way out at the last ones
       it can leave from, for every take whose kept part misses them (the first and last
       ``max_clip_s`` missed), and a decision in every stretch longer than ``max_clip_s``
       without a node. Only frames that can take a node as they are (a node, or no node closer
       than ``min_clip_s``) are wanted; each is matched with its nearest frame *inside* the
       kept part (:func:`~kinesics.graph.distance.nearest_neighbours_by_kind`, in its own take
       and in the others, again only where a node can go as it is). Pairs below the coverage
       bound become transitions through steps 4-5 like the first ones (both directions, the
       wanted one first on equal distance; the same pop filter), and the graph is pruned
       again over all transitions: a way
       into and out of the kept part joins what lies between to the component, first-pass
       transitions of a lost take included. A second round queries the whole missed part of
       the takes that still miss more than ``min_clip_s``. The cap of step 4 counts the coverage
       transitions of a node separately.
    0. Search (``config.search``): the exact build scores every pair of frames; the
       candidate search (:mod:`kinesics.graph.search`) scores the blocks of every window's
       ``candidate_windows`` nearest windows. Both first find *copies* (window pairs whose
       motion tracks for ``exclude_s`` either way, ``copy_quantile``), which count as excluded
       pairs everywhere below: thresholds, minima, coverage partners.
    8. ``stats["takes_coverage"]``: each take's share of frames on a continuation edge
       (``stats["frames_coverage"]`` over all frames); ``stats["takes_uncovered"]``: for each
       take that misses its start or end by more than a blend plus ``min_clip_s``, how much
       and why (how many places were tried, how near their partners were, whether their
       transitions pop and where); ``stats["clip_s_mean"]``, ``stats["clip_s_p90"]``: length
       of the continuation clips (the time between decisions), seconds.
    """
    t_start = time.perf_counter()
    config = config or GraphConfig()
    say = progress or (lambda msg: None)
    takes, names, sk, max_off = _prepare(motions, names, skeleton)
    check_buildable(takes, names, config)
    fps = takes[0].fps
    frames = concatenate(takes) if len(takes) > 1 else takes[0]
    F = frames.n_frames
    k = config.blend_frames(fps)
    min_clip = max(1, int(round(config.min_clip_s * fps)))
    max_clip = max(min_clip, int(round(config.max_clip_s * fps)))
    cap = config.max_transitions_per_node

    say(f"features of {F} frames in {len(takes)} takes")
    clock = {"start": time.perf_counter()}

    def lap(name: str) -> None:
        now = time.perf_counter()
        clock[name + "_s"] = now - clock.pop("last", clock["start"])
        clock["last"] = now

    feats = compute_features(takes, config)
    offsets = feats.take_offsets
    take = feats.take
    lap("features")
    mode = config.search_for(F)
    engine = engine if engine is not None else LocalEngine(say)
    window = min_clip
    feats = dataclasses.replace(feats, window=window)
    screen = Screen.of(feats)
    nbr = nval = None
    n_copies, tau = 0, float("nan")
    if mode == "candidates" or config.copy_quantile is not None:
        M = min(config.candidate_windows, max(1, n_windows(F, window) - 1))
        say(f"{'candidate search' if mode == 'candidates' else 'copies'}: the {M} nearest "
            f"windows of {window} frames of each of {n_windows(F, window)} windows")
        nbr, nval = coarse_neighbours(screen, M, "index" if mode == "candidates" else "exact",
                                      config.index_dims, engine)
        lap("windows")
    if config.copy_quantile is not None:
        tau = copy_tolerance(screen, config.copy_quantile)
        copies = copy_pairs(screen, nbr, nval, tau)
        n_copies = int(copies.shape[0] // 2)
        feats = dataclasses.replace(feats, copies=copies)
        screen = Screen.of(feats)
        say(f"copies: {n_copies} window pairs track each other closer than {tau:.4g} for "
            f"{config.exclude_s:g} s either way (near-duplicates: excluded)")
        lap("copies")

    # Thresholds from the data's own nearest-neighbour distances.
    n_sample = min(config.threshold_sample, F)
    sample = np.unique(np.linspace(0, F - 1, n_sample).round().astype(np.int64))
    per_kind = config.threshold_neighbours == "per_kind" and len(takes) > 1

    kinds = ("other", "same") if per_kind else ("any",)
    neighbours = nearest_neighbours_by_kind(feats, sample, config.block_size, kinds)

    def rule(where: str, quantile: float) -> tuple[float, np.ndarray]:
        nn = neighbours[where][1]
        nn = nn[np.isfinite(nn)]
        if nn.size == 0:
            return float("nan"), nn
        return float(config.threshold_factor * np.quantile(nn, quantile)), nn

    def limits(quantile: float) -> tuple[float, float, np.ndarray]:
        if not per_kind:
            across, nn = rule("any", quantile)
            return across, across, nn
        across, nn = rule("other", quantile)
        within, _ = rule("same", quantile)
        if not np.isfinite(within):  # takes shorter than the exclusion window
            within = 0.0
        return across, min(within, across), nn

    threshold, threshold_same, nn = limits(config.threshold_quantile)
    if not np.isfinite(threshold):
        raise GraphError("no frame has a possible transition partner: the takes are shorter "
                         f"than the exclusion window ({config.exclude_s} s); lower exclude_s")
    coverage = config.coverage_quantile is not None
    bound, bound_same = threshold, threshold_same
    if coverage:
        bound, bound_same, _ = limits(config.coverage_quantile)
        bound = max(bound, threshold)
        bound_same = min(max(bound_same, threshold_same), bound)
    say(f"thresholds {threshold:.4g} across takes, {threshold_same:.4g} within a take; "
        "finding local minima")
    lap("thresholds")

    if mode == "exact":
        mins = all_minima(screen, threshold, config.block_size, progress=say,
                          threshold_same=threshold_same, engine=engine)
    else:
        mins = candidate_minima(screen, nbr, threshold, threshold_same, engine, progress=say)
    n_minima = int(mins.a.shape[0])
    d = exact_distance(feats, mins.a, mins.b) if n_minima else np.zeros(0)
    ok = d < np.where(take[mins.a] == take[mins.b], threshold_same, threshold)
    lap("minima")

    # Pop filter limits: no blend may turn a joint or move the root faster than the data does.
    pop_limit = root_limit = float("nan")
    if config.pop_quantile is not None:
        change, steps = _source_steps(frames, offsets)
        # a floor: in nearly still takes a quantile of tiny changes would refuse every blend
        pop_limit = max(float(np.quantile(change, config.pop_quantile)),
                        np.radians(POP_FLOOR_DEG_S) / frames.fps)
        root_limit = float(steps.max())

    def transitions(a: np.ndarray, b: np.ndarray, dd: np.ndarray, lim: tuple[float, float],
                    existing: tuple[_Transitions, _Transitions] | None,
                    ) -> tuple[_Transitions, _Transitions, int]:
        return _transitions(frames, feats, a, b, dd, k, min_clip, lim, cap,
                            (pop_limit, root_limit), existing)

    a, b, d = mins.a[ok], mins.b[ok], d[ok]
    tr, placed, n_cand = transitions(np.concatenate((a, b)), np.concatenate((b, a)),
                                     np.concatenate((d, d)), (threshold, threshold_same), None)
    n_placed = placed.n
    say(f"{n_minima} local minima, {n_cand} candidate transitions, {n_placed} placed, "
        f"{tr.n} pass the pop filter (per-frame rotation <= {np.degrees(pop_limit):.3g} deg, "
        f"root step <= {root_limit:.4g})")
    if tr.n == 0:
        why = (f"all {n_placed} candidate transitions fail the pop filter (pop_quantile "
               f"{config.pop_quantile})" if n_placed else f"threshold {threshold:.4g}")
        raise GraphError(
            f"no transitions found among {F} frames ({why}); raise threshold_quantile or "
            "threshold_factor, lower min_clip_s / exclude_s, or give more motion")
    lap("transitions")
    node_frame = tr.node_frames()
    keep = tr.strong_component(node_frame, take)
    n_first = int(keep.sum())
    if n_first < 2:
        raise GraphError(f"the graph has no cycle (largest strongly connected component: "
                         f"{n_first} node); raise threshold_quantile or add more motion")

    # Coverage pass: entries, exits and decisions where the pruned graph lacks them.
    placed_c = smooth_c = _Transitions.empty()
    wanted: list[tuple[np.ndarray, ...]] = []
    nearest = _nearest_fn(feats, screen, nbr if mode == "candidates" else None,
                          config.block_size)
    for whole in ((False, True) if coverage else ()):
        node, entry = _coverage_queries(offsets, take, node_frame, keep, k, min_clip, max_clip,
                                        whole)
        if node.shape[0] == 0:
            continue
        a2, b2, d2, ratio = _coverage_pairs(feats, node_frame, keep, node, entry, k, min_clip,
                                            (bound, bound_same), per_kind, nearest)
        wanted.append((node, entry, ratio))
        # the wanted direction first (it wins ties), then the other one
        new, placed2, _ = transitions(np.concatenate((a2, b2)), np.concatenate((b2, a2)),
                                      np.concatenate((d2, d2)), (bound, bound_same),
                                      (tr, smooth_c))
        placed_c, smooth_c = placed_c.concat(placed2), smooth_c.concat(new)
        say(f"coverage pass ({'the whole missed parts' if whole else 'take ends, long gaps'}):"
            f" {node.shape[0]} wanted nodes, {a2.shape[0]} pairs below the coverage bound "
            f"({bound:.4g} across takes, {bound_same:.4g} within), {placed2.n} transitions "
            f"placed, {new.n} pass the pop filter")
        if new.n:
            tr = tr.concat(new)
            node_frame = tr.node_frames()
            keep = tr.strong_component(node_frame, take)
    n_before = int(node_frame.shape[0])
    n_kept = int(keep.sum())
    lap("coverage")

    # Prune to the largest strongly connected component.
    node_of = np.full(F, -1, dtype=np.int64)
    node_of[node_frame] = np.arange(n_before)
    t_src, t_dst = node_of[tr.src], node_of[tr.dst]
    new_id = np.cumsum(keep) - 1
    tk = keep[t_src] & keep[t_dst]
    t_src, t_dst = new_id[t_src[tk]], new_id[t_dst[tk]]
    dd, yaw, shift = tr.dd[tk], tr.yaw[tk], tr.shift[tk]
    node_frame = node_frame[keep]
    c_src, c_dst = _continuations(node_frame, take, np.ones(n_kept, dtype=bool))

    n_c, n_t = c_src.shape[0], t_src.shape[0]
    clip_s = (node_frame[c_dst] - node_frame[c_src]) / fps
    wanted_all = tuple(np.concatenate([w[i] for w in wanted]) if wanted else np.zeros(0)
                       for i in range(3))
    takes_coverage, uncovered = _take_coverage(names, offsets, node_frame, take, k, min_clip,
                                               fps, coverage, wanted_all, placed_c, smooth_c,
                                               sk.names, (pop_limit, root_limit))
    n_coverage = int(np.sum(tk[tk.shape[0] - smooth_c.n:]))  # they come last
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
        "coverage_transitions": int(n_coverage),
        "local_minima": n_minima,
        "threshold": threshold,
        "threshold_within_take": threshold_same,
        "threshold_rule": (
            f"{config.threshold_factor} x quantile {config.threshold_quantile} of the "
            f"nearest-neighbour distances of {sample.size} frames"
            + (" (in other takes for pairs across takes, in the own take for pairs within one)"
               if per_kind else "")),
        "coverage_bound": float(bound) if coverage else float("nan"),
        "coverage_bound_within_take": float(bound_same) if coverage else float("nan"),
        "nearest_neighbour_median": float(np.median(nn)) if nn.size else float("nan"),
        "transitions_placed": n_placed,
        "pop_limit_deg": float(np.degrees(pop_limit)),
        "root_step_limit": root_limit,
        "blend_frames": int(k),
        "min_clip_frames": int(min_clip),
        "max_clip_frames": int(max_clip),
        "exclude_frames": int(feats.exclude_frames),
        "max_offset_difference": float(max_off),
        "clip_s_mean": float(clip_s.mean()) if n_c else float("nan"),
        "clip_s_p90": float(np.quantile(clip_s, 0.9)) if n_c else float("nan"),
        "frames_coverage": float(sum(takes_coverage[n] * (offsets[t + 1] - offsets[t])
                                     for t, n in enumerate(names)) / F),
        "takes_coverage": takes_coverage,
        "takes_uncovered": uncovered,
        "seconds": float(time.perf_counter() - t_start),
        "search": mode,
        "window_frames": int(window),
        "copy_pairs": n_copies,
        "copy_tolerance": tau,
        "takes_copy_share": _copy_share(names, offsets, feats),
        "engine": f"{engine.name} ({engine.workers} worker{'s' if engine.workers > 1 else ''})",
        "stage_seconds": {k: round(v, 3) for k, v in clock.items()
                          if k not in ("start", "last")},
    }
    say(f"{n_kept} nodes, {n_c} continuation + {n_t} transition edges, "
        f"{100 * stats['frames_coverage']:.1f}% of the frames playable ({seconds:.1f} s)")
    for name, why in uncovered.items():
        say(f"take {name!r}: {100 * takes_coverage[name]:.1f}% playable: {why}")
    return MotionGraph(
        frames=frames, take_names=tuple(names), take_offsets=offsets, node_frame=node_frame,
        edge_src=np.concatenate((c_src, t_src)), edge_dst=np.concatenate((c_dst, t_dst)),
        edge_kind=np.concatenate((np.full(n_c, CONTINUATION), np.full(n_t, TRANSITION))),
        edge_distance=np.concatenate((np.zeros(n_c), dd)),
        edge_yaw=np.concatenate((np.zeros(n_c), yaw)),
        edge_shift=np.concatenate((np.zeros((n_c, 2)), shift)),
        blend_frames=k, stats=stats, config=config.to_dict(),
    )


@dataclass(frozen=True)
class _Transitions:
    """Transitions ``src -> dst`` (node frames, shape ``(n,)`` each) with their distance,
    alignment (``yaw (n,)``, ``shift (n, 2)``), and what the pop filter measured on the blend:
    the largest per-frame joint rotation (``turn``, radians), the joint that makes it and the
    largest root step (``step``, file units); NaN when not checked."""

    src: np.ndarray
    dst: np.ndarray
    dd: np.ndarray
    yaw: np.ndarray
    shift: np.ndarray
    turn: np.ndarray
    joint: np.ndarray
    step: np.ndarray

    @staticmethod
    def empty() -> _Transitions:
        z, e = np.zeros(0, dtype=np.int64), np.zeros(0)
        return _Transitions(z, z, e, e, np.zeros((0, 2)), e, z, e)

    @property
    def n(self) -> int:
        return int(self.src.shape[0])

    def _fields(self) -> tuple[np.ndarray, ...]:
        return (self.src, self.dst, self.dd, self.yaw, self.shift, self.turn, self.joint,
                self.step)

    def select(self, mask: np.ndarray) -> _Transitions:
        return _Transitions(*(x[mask] for x in self._fields()))

    def concat(self, other: _Transitions) -> _Transitions:
        return _Transitions(*(np.concatenate((x, y)) for x, y in zip(
            self._fields(), other._fields(), strict=True)))

    def node_frames(self) -> np.ndarray:
        """Sorted frames that are an end of a transition: the nodes."""
        return np.unique(np.concatenate((self.src, self.dst)))

    def strong_component(self, node_frame: np.ndarray, take: np.ndarray) -> np.ndarray:
        """Bool mask over ``node_frame`` (sorted, every transition end among them): the largest
        strongly connected component of these transitions and the continuations between
        consecutive nodes of a take (``take``: take of every frame)."""
        n = node_frame.shape[0]
        s = np.searchsorted(node_frame, self.src)
        d = np.searchsorted(node_frame, self.dst)
        c_src, c_dst = _continuations(node_frame, take, np.ones(n, dtype=bool))
        return largest_strong_component(n, np.concatenate((c_src, s)),
                                        np.concatenate((c_dst, d)))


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


def _transitions(frames: Motion, feats: FrameFeatures, a: np.ndarray, b: np.ndarray,
                 dd: np.ndarray, k: int, min_clip: int, lim: tuple[float, float], cap: int,
                 pop: tuple[float, float], existing: tuple[_Transitions, _Transitions] | None,
                 ) -> tuple[_Transitions, _Transitions, int]:
    """Transitions from matched frame pairs: fit, thinning, nodes, alignment, pop filter.

    Parameters
    ----------
    frames : Motion
        The frame store.
    feats : FrameFeatures
    a, b : ndarray of int, shape (n,)
        Matched frame pairs, directed: the transition leaves near ``a`` and arrives near ``b``
        (from frame ``a - k//2`` to frame ``b + k - k//2``).
    dd : ndarray, shape (n,)
        Their exact distances.
    k, min_clip, cap : int
        Blend frames, minimum node spacing (frames), transitions per node.
    lim : (float, float)
        Distance limits across takes and within one, for ends moved onto a nearby node.
    pop : (float, float)
        Largest per-frame joint rotation (radians) and root step of a blend; NaN: no filter.
    existing : (_Transitions, _Transitions) or None
        Transitions accepted before (their nodes are used, their pairs not repeated), and
        those of them that count towards ``cap`` (the coverage pass's: it may give a node up to
        ``cap`` transitions besides those of the thresholded pass).

    Returns
    -------
    smooth : _Transitions
        The new transitions that pass the pop filter.
    placed : _Transitions
        All new transitions placed (before the pop filter).
    n_candidates : int
        Candidates after fitting and thinning.
    """
    h = k // 2
    offsets, take = feats.take_offsets, feats.take
    src, dst, ma, mb = a - h, b + k - h, a, b
    start_s, end_s = offsets[take[ma]], offsets[take[ma] + 1]
    start_d, end_d = offsets[take[mb]], offsets[take[mb] + 1]
    fits = (src >= start_s) & (src + k <= end_s) & (dst - k >= start_d) & (dst < end_d)
    src, dst, ma, mb, dd = src[fits], dst[fits], ma[fits], mb[fits], dd[fits]
    order = np.argsort(dd, kind="stable")
    src, dst, ma, mb, dd = src[order], dst[order], ma[order], mb[order], dd[order]
    # Thin out: the best candidate per (source, destination) pair of min_clip-long windows, and
    # the best few per source window (node placement could not use more of them anyway).
    src, dst, ma, mb, dd = _thin(src, dst, ma, mb, dd, min_clip, 2 * cap)
    n_candidates = int(src.shape[0])
    # Greedy node placement (by increasing distance), snapping ends onto nearby nodes.
    src, dst, ma, mb, dd = _place_nodes(feats, src, dst, dd, k, h, min_clip, lim[0], lim[1],
                                        cap, existing)
    # Alignment of every transition at its matched pair.
    yaw, shift = alignment(frames.translations[:, 0], frames.rotations[:, 0], ma, mb)
    turn, step = np.full(src.shape[0], np.nan), np.full(src.shape[0], np.nan)
    joint = np.zeros(src.shape[0], dtype=np.int64)
    smooth = np.ones(src.shape[0], dtype=bool)
    if np.isfinite(pop[0]) and src.shape[0]:
        turn, step, joint = blend_steps(frames.translations, frames.rotations, src, dst, k, yaw,
                                        shift, offsets[take[src]])
        smooth = (turn <= pop[0]) & (step <= pop[1])
    placed = _Transitions(src, dst, dd, yaw, shift, turn, joint, step)
    return placed.select(smooth), placed, n_candidates


def _kept_span(node_frame: np.ndarray, take: np.ndarray, n_takes: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First and last node of each take among sorted ``node_frame`` (-1 where none), and the
    number of nodes per take, each shape ``(n_takes,)``."""
    nt = take[node_frame]
    lo = np.searchsorted(nt, np.arange(n_takes), side="left")
    hi = np.searchsorted(nt, np.arange(n_takes), side="right")
    count = hi - lo
    if node_frame.shape[0] == 0:
        none = np.full(n_takes, -1, dtype=np.int64)
        return none, none, count
    first = np.where(count > 0, node_frame[np.minimum(lo, node_frame.shape[0] - 1)], -1)
    last = np.where(count > 0, node_frame[np.maximum(hi - 1, 0)], -1)
    return first, last, count


def _ranges(lo: np.ndarray, hi: np.ndarray, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Every ``stride``-th integer of the inclusive ranges ``[lo[i], hi[i]]``, concatenated, and
    the range each came from."""
    n = np.maximum((hi - lo) // stride + 1, 0)
    which = np.repeat(np.arange(lo.shape[0]), n)
    step = np.arange(which.shape[0]) - np.repeat(np.cumsum(n) - n, n)
    return lo[which] + stride * step, which


def _placeable(node_frame: np.ndarray, take: np.ndarray, min_clip: int) -> np.ndarray:
    """Bool ``(F,)``: frames where a node can be used as is, without moving it onto another --
    a node, or a frame with no node of its take closer than ``min_clip``."""
    F = take.shape[0]
    fr = np.arange(F)
    i = np.searchsorted(node_frame, fr)  # next node at or after each frame
    nxt = node_frame[np.minimum(i, node_frame.shape[0] - 1)] if node_frame.shape[0] else fr
    prv = node_frame[np.maximum(i - 1, 0)] if node_frame.shape[0] else fr
    has_n = (i < node_frame.shape[0]) & (take[np.clip(nxt, 0, F - 1)] == take)
    has_p = (i > 0) & (take[np.clip(prv, 0, F - 1)] == take)
    at = has_n & (nxt == fr)
    near = (has_n & (nxt - fr < min_clip)) | (has_p & (fr - prv < min_clip))
    return at | ~near


def _coverage_queries(offsets: np.ndarray, take: np.ndarray, node_frame: np.ndarray,
                      keep: np.ndarray, k: int, min_clip: int, max_clip: int, whole: bool,
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Node frames the coverage pass wants, and whether each is wanted as an entry.

    Parameters
    ----------
    offsets : ndarray of int, shape (T + 1,)
    take : ndarray of int, shape (F,)
    node_frame : ndarray of int, shape (N,)
        Sorted node frames (before pruning).
    keep : ndarray of bool, shape (N,)
        The nodes of the pruned graph.
    k, min_clip, max_clip : int
        Blend, minimum and wanted maximum node spacing, frames.
    whole : bool
        ``False`` (first round): of each take whose kept part starts later than the first frame
        a transition can arrive at (``k`` after its start), the first ``max_clip`` frames from
        there on that the kept part misses; of each take whose kept part ends before the last
        frame a transition can leave from (``k`` before its end), the last ``max_clip`` ones it
        misses; and the frames at least ``min_clip`` from the nodes of every stretch longer
        than ``max_clip`` between two nodes, or a node and the take's first or last possible
        node frame. ``True`` (second round): for the takes that still miss more than
        ``min_clip`` there, every ``min_clip // 2``-th frame of the whole part they miss.

    Returns
    -------
    node : ndarray of int, shape (n,)
        Wanted node frames, only where a node can be used as is (:func:`_placeable`).
    entry : ndarray of bool, shape (n,)
        True: wanted as the destination of a transition (a way into a missed start); False:
        as a source (a way out of a missed end, or a decision in a long stretch).
    """
    T = offsets.shape[0] - 1
    starts, ends = offsets[:-1], offsets[1:]
    first, last, count = _kept_span(node_frame[keep], take, T)
    has = count > 0
    # the frames not played before the first and after the last kept node (a blend at least)
    lo_in, hi_in = starts + k, np.where(has, first - 1, ends - 1)
    lo_out, hi_out = np.where(has, last + 1, starts), ends - k
    if whole:
        stride = max(1, min_clip // 2)
        miss_in = ~has | (first - starts > k + min_clip)
        miss_out = ~has | (ends - last > k + min_clip)
        gaps = np.zeros((2, 0), dtype=np.int64)
    else:
        stride = 1
        miss_in = ~has | (first - starts > k)
        miss_out = ~has | (ends - last > k)
        hi_in = np.minimum(hi_in, lo_in + max_clip - 1)
        lo_out = np.maximum(lo_out, hi_out - max_clip + 1)
        pos = np.concatenate((node_frame, starts + k, ends - k))
        is_node = np.concatenate((np.ones(node_frame.shape[0], dtype=bool),
                                  np.zeros(2 * T, dtype=bool)))
        pt = np.concatenate((take[node_frame], np.arange(T), np.arange(T)))
        o = np.lexsort((pos, pt))
        pos, is_node, pt = pos[o], is_node[o], pt[o]
        long = (pt[:-1] == pt[1:]) & (pos[1:] - pos[:-1] > max_clip)
        gaps = np.stack(((pos[:-1] + np.where(is_node[:-1], min_clip, 0))[long],
                         (pos[1:] - np.where(is_node[1:], min_clip, 0))[long]))
    lo_in, hi_in = np.maximum(lo_in, starts)[miss_in], np.minimum(hi_in, ends - 1)[miss_in]
    lo_out, hi_out = np.maximum(lo_out, starts)[miss_out], np.minimum(hi_out, ends - 1)[miss_out]
    f_in, _ = _ranges(lo_in, hi_in, stride)
    f_out, _ = _ranges(np.concatenate((lo_out, gaps[0])), np.concatenate((hi_out, gaps[1])),
                       stride)
    ok = _placeable(node_frame, take, min_clip)
    f_in, f_out = np.unique(f_in), np.unique(f_out)
    f_in, f_out = f_in[ok[f_in]], f_out[ok[f_out]]
    return (np.concatenate((f_in, f_out)),
            np.concatenate((np.ones(f_in.shape[0], dtype=bool),
                            np.zeros(f_out.shape[0], dtype=bool))))


def _nearest_fn(feats: FrameFeatures, screen: Screen, nbr: np.ndarray | None,
                block_size: int, fallback: int = 4096) -> Callable:
    """``nearest(query, kinds, among)``: each query frame's nearest admissible frame per kind
    and its exact distance (:func:`~kinesics.graph.distance.nearest_neighbours_by_kind`).

    With window neighbour lists ``nbr`` (the candidate search) a query is answered in its
    window's neighbour windows (:func:`~kinesics.graph.search.restricted_neighbours`); the
    queries that find nothing there (at most ``fallback`` of them, the first ones) are
    answered by a full scan, the others have no partner.
    """
    if nbr is None:
        return lambda q, kinds, among: nearest_neighbours_by_kind(feats, q, block_size, kinds,
                                                                  among)

    def nearest(q: np.ndarray, kinds: tuple[str, ...], among: np.ndarray | None) -> dict:
        res = restricted_neighbours(screen, nbr, q, kinds, among)
        out = {}
        missing = np.zeros(q.shape[0], dtype=bool)
        for kd in kinds:
            missing |= res[kd][0] < 0
        miss = np.flatnonzero(missing)[:fallback]
        full = (nearest_neighbours_by_kind(feats, q[miss], block_size, kinds, among)
                if miss.shape[0] else None)
        for kd in kinds:
            arg = res[kd][0].copy()
            if full is not None:
                use = arg[miss] < 0
                arg[miss[use]] = full[kd][0][use]
            dist = np.full(q.shape[0], np.inf)
            ok = arg >= 0
            dist[ok] = exact_distance(feats, q[ok], arg[ok])
            out[kd] = (arg, dist)
        return out

    return nearest


def _copy_share(names: Sequence[str], offsets: np.ndarray, feats: FrameFeatures
                ) -> dict[str, float]:
    """Share of each take's windows that have a copy (a near-duplicate window elsewhere)."""
    w = feats.window
    copies = feats.copies
    out = {}
    nw = -(-feats.n_frames // w) if w else 0
    has = np.zeros(nw, dtype=bool)
    if copies is not None and copies.shape[0]:
        has[copies // nw] = True
    for t, name in enumerate(names):
        lo, hi = int(offsets[t]) // w, -(-int(offsets[t + 1]) // w)
        out[name] = float(has[lo:hi].mean()) if hi > lo else 0.0
    return out


def _coverage_pairs(feats: FrameFeatures, node_frame: np.ndarray, keep: np.ndarray,
                    node: np.ndarray, entry: np.ndarray, k: int, min_clip: int,
                    bounds: tuple[float, float], per_kind: bool, nearest: Callable,
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Match wanted nodes with their nearest frames in the kept part of the graph.

    Parameters
    ----------
    feats : FrameFeatures
    node_frame, keep : ndarray, shape (N,)
        Sorted node frames and the pruned graph's nodes among them.
    node, entry : ndarray, shape (n,)
        Wanted node frames and whether each is wanted as a destination
        (:func:`_coverage_queries`): its matched frame is ``node - k + k//2`` (a destination)
        or ``node + k//2`` (a source).
    k, min_clip : int
    bounds : (float, float)
        Coverage bounds across takes and within one.
    per_kind : bool
        Match in the own take and in the others separately (each with its bound), else
        anywhere with ``bounds[0]``.
    nearest : callable
        ``nearest(query, kinds, among)`` (:func:`_nearest_fn`).

    Returns
    -------
    a, b : ndarray of int, shape (m,)
        Matched pairs below the bound, directed as for :func:`_transitions`: from the kept
        part to a wanted entry, from a wanted exit (or decision) to the kept part.
    d : ndarray, shape (m,)
        Their exact distances.
    ratio : ndarray, shape (n,)
        Each wanted node's best distance over its bound (``inf`` without a partner).

    Notes
    -----
    A partner is a frame whose end of the transition -- the source ``b - k//2`` of an entry
    ``b -> a``, the destination ``b + k - k//2`` of an exit ``a -> b`` -- is a node of the kept
    part, or a placeable frame between two kept nodes of its take (a node there is in the kept
    component: a continuation reaches it and one leaves it). As the wanted nodes are placeable
    too, no end of the pair has to move onto another node, and its distance stays the one
    measured here. So each pair joins its wanted place to the component. The pairs come in the
    wanted direction; :func:`build_graph` adds the other one after them, so that on equal
    distance the wanted transition takes the node place first (at a take's start, an exit from
    its first frames would otherwise take the place of the entry it needs).
    """
    F = feats.n_frames
    take = feats.take
    T = feats.take_offsets.shape[0] - 1
    h = k // 2
    first, last, count = _kept_span(node_frame[keep], take, T)
    ok_node = _placeable(node_frame, take, min_clip)
    ok_node &= (count[take] > 0) & (np.arange(F) >= first[take]) & (np.arange(F) <= last[take])
    ratio = np.full(node.shape[0], np.inf)
    kinds = ("same", "other") if per_kind else ("any",)
    a_parts, b_parts, d_parts = [], [], []
    for is_entry in (True, False):
        # an entry b -> a leaves the kept part at the source b - h; an exit a -> b arrives at
        # the destination b + k - h
        shift = -h if is_entry else k - h
        fr = np.arange(F) + shift
        among = np.zeros(F, dtype=bool)
        inside = (fr >= 0) & (fr < F)
        among[inside] = ok_node[fr[inside]] & (take[fr[inside]] == take[inside])
        sel = np.flatnonzero(entry == is_entry)
        a = node[sel] - (k - h if is_entry else -h)
        good = (a >= 0) & (a < F)
        good[good] = take[a[good]] == take[node[sel][good]]
        sel, a = sel[good], a[good]
        if sel.shape[0] == 0 or not among.any():
            continue
        query, inverse = np.unique(a, return_inverse=True)
        nn = nearest(query, kinds, among)
        best = np.full(query.shape[0], np.inf)
        for kd in kinds:
            arg, dist = nn[kd]
            bound = bounds[1] if kd == "same" else bounds[0]
            if bound > 0:
                best = np.minimum(best, dist / bound)
            below = dist < bound
            pair = (arg[below], query[below]) if is_entry else (query[below], arg[below])
            a_parts.append(pair[0])
            b_parts.append(pair[1])
            d_parts.append(dist[below])
        ratio[sel] = best[inverse]
    if not a_parts:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros(0), ratio
    return np.concatenate(a_parts), np.concatenate(b_parts), np.concatenate(d_parts), ratio


def _take_coverage(names: Sequence[str], offsets: np.ndarray, node_frame: np.ndarray,
                   take: np.ndarray, k: int, min_clip: int, fps: float, coverage: bool,
                   wanted: tuple[np.ndarray, np.ndarray, np.ndarray],
                   placed: _Transitions, smooth: _Transitions, joints: Sequence[str],
                   pop: tuple[float, float]) -> tuple[dict[str, float], dict[str, str]]:
    """Share of each take's frames on a continuation edge, and why a take misses its start or
    end by more than a blend plus ``min_clip`` frames.

    Parameters
    ----------
    names : sequence of str
    offsets : ndarray of int, shape (T + 1,)
    node_frame : ndarray of int, shape (N,)
        The pruned graph's node frames (sorted).
    take : ndarray of int, shape (F,)
    k, min_clip : int
    fps : float
    coverage : bool
        Whether the coverage pass ran.
    wanted : (node, entry, ratio)
        Every node the coverage pass wanted, whether as a destination, and its best distance
        over the coverage bound (:func:`_coverage_pairs`).
    placed, smooth : _Transitions
        The coverage pass's transitions before and after the pop filter.
    joints : sequence of str
        Joint names.
    pop : (float, float)
        The pop filter's limits: joint rotation per frame (radians) and root step.

    Returns
    -------
    coverage : dict of str to float
        ``(last node - first node) / frames`` per take (0 without two nodes).
    uncovered : dict of str to str
        For the takes that miss their start or end: what is lost and why, in the terms of the
        coverage pass (how many places were tried, how near their partners were, what became
        of their transitions).
    """
    T = len(names)
    starts, ends = offsets[:-1], offsets[1:]
    first, last, count = _kept_span(node_frame, take, T)
    n = ends - starts
    share = np.where(count >= 2, (last - first) / np.maximum(n, 1), 0.0)
    node, entry, ratio = wanted
    shares, uncovered = {}, {}
    for t, name in enumerate(names):
        shares[name] = float(share[t])
        why = []
        for side, where in ((0, "start"), (1, "end")):
            # the part not played: before the first node, after the last one
            lo, hi = (starts[t], first[t] - 1) if side == 0 else (last[t] + 1, ends[t] - 1)
            if count[t] == 0:
                lo, hi = starts[t], ends[t] - 1
            if hi - lo + 1 <= k + min_clip:
                continue
            lost = f"{where}: {(hi - lo + 1) / fps:.1f} s not playable"
            if not coverage:
                why.append(f"{lost} (the coverage pass is off: coverage_quantile None)")
                continue
            way = "into" if side == 0 else "out of"
            # places where a node could still go: not within min_clip of a kept node
            far = (node <= first[t] - min_clip) if side == 0 else (node >= last[t] + min_clip)
            sel = (entry == (side == 0)) & (node >= lo) & (node <= hi) & (far | (count[t] == 0))
            places, inverse = np.unique(node[sel], return_inverse=True)
            best = np.full(places.shape[0], np.inf)
            np.minimum.at(best, inverse, ratio[sel])
            n_below = int(np.sum(best < 1.0))
            tried = f"{places.shape[0]} places for a transition {way} it"
            end_p = placed.dst if side == 0 else placed.src
            end_s = smooth.dst if side == 0 else smooth.src
            here = (end_p >= lo) & (end_p <= hi)
            n_placed, n_smooth = int(here.sum()), int(np.sum((end_s >= lo) & (end_s <= hi)))
            if places.shape[0] == 0:
                reason = ("no frame of it can take a new node (each is closer than min_clip_s "
                          "to a node, or the blend would not fit)")
            elif not np.isfinite(best.min()):
                reason = f"none of its {tried} has a partner in the graph"
            elif n_below == 0:
                reason = (f"none of its {tried} has a partner in the graph below the coverage "
                          f"bound (the nearest is {best.min():.2f} x the bound)")
            else:
                reason = (f"{n_below} of its {tried} have a partner below the coverage bound "
                          f"(the nearest {best.min():.2f} x the bound)")
                if n_placed == 0:
                    reason += (", but none of their transitions was placed (better ones "
                               "nearby, node spacing or the per-node cap)")
                elif n_smooth == 0:
                    over = np.maximum(placed.turn / pop[0], placed.step / pop[1])
                    i = int(np.flatnonzero(here)[np.argmin(over[here])])
                    if placed.turn[i] > pop[0]:
                        worst = (f"turns {joints[placed.joint[i]]} by "
                                 f"{np.degrees(placed.turn[i]):.1f} deg in a frame, the limit "
                                 f"is {np.degrees(pop[0]):.1f}")
                    else:
                        worst = (f"moves the root by {placed.step[i]:.3g} in a frame, the "
                                 f"takes' largest step is {pop[1]:.3g}")
                    reason += (f", and all {n_placed} transitions placed fail the pop filter "
                               f"(the smoothest {worst})")
                else:
                    reason += f"; its {n_smooth} transitions were pruned"
            why.append(f"{lost}: {reason}")
        if why:
            uncovered[name] = "; ".join(why)
    return shares, uncovered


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
                 cap: int, existing: tuple[_Transitions, _Transitions] | None = None,
                 ) -> tuple[np.ndarray, ...]:
    """Accept candidate transitions ``src -> dst`` (sorted by distance ``dd``) greedily.

    An end that is already a node is used as is; an end with no node within ``min_clip - 1``
    frames of its take becomes a node; otherwise it is snapped onto the nearest node and the
    transition's exact distance is re-measured at the shifted matched pair (kept only if still
    below ``threshold``, or ``threshold_same`` within one take). A node takes at most ``cap``
    outgoing transitions; a frame pair is used once. The ``existing`` transitions' ends are
    nodes from the start and their pairs are not repeated; ``existing[1]`` (a subset) counts
    towards the cap. Neither is returned.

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
    if existing is not None:
        before, counted = existing
        is_node[before.src] = True
        is_node[before.dst] = True
        np.add.at(n_out, counted.src, 1)
        seen.update(zip(before.src.tolist(), before.dst.tolist(), strict=True))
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
