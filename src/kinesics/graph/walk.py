"""Playing a motion graph edge by edge with a continuous root, and seeded random walks."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from kinesics.errors import GraphError
from kinesics.graph.blend import apply_transform, compose
from kinesics.graph.graph import TRANSITION, MotionGraph
from kinesics.motion.motion import Motion


class Player:
    """Plays edges of a graph one after another, keeping the root continuous across jumps.

    The player holds a rigid floor transform (heading ``yaw`` about +Y and floor ``shift``)
    that maps the current take's coordinates to the world. A continuation edge's frames are
    emitted through it; a transition's blend frames are too, and then the transform is composed
    with the edge's alignment, so the destination take continues where the blend ended.

    Parameters
    ----------
    graph : MotionGraph
    start_node : int
        Node to start at.
    seed : int or numpy Generator, optional
        Randomness for :meth:`step` (uniform choice among out edges).
    clip : callable, optional
        ``clip(edge) -> (translations, rotations)``, the raw clip of an edge; default
        ``graph.edge_clip``. A :class:`kinesics.runtime.RuntimeModel` passes its precomputed
        blends here.
    """

    def __init__(self, graph: MotionGraph, start_node: int = 0,
                 seed: int | np.random.Generator | None = 0, clip=None):
        if not 0 <= int(start_node) < graph.n_nodes:
            raise GraphError(f"start node {start_node} is not a node of the graph "
                             f"(it has {graph.n_nodes} nodes)")
        self.graph = graph
        self.clip = graph.edge_clip if clip is None else clip
        self.node = int(start_node)
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.yaw = 0.0
        self.shift = np.zeros(2)
        self.frames_played = 0

    def out_edges(self) -> np.ndarray:
        """Edges leaving the current node."""
        return self.graph.out_edges(self.node)

    def play_arrays(self, edge: int) -> tuple[np.ndarray, np.ndarray]:
        """Like :meth:`play` but returns ``(translations (n, J, 3), rotations (n, J, 4))``."""
        g = self.graph
        edge = int(edge)
        if not 0 <= edge < g.n_edges or g.edge_src[edge] != self.node:
            raise GraphError(f"edge {edge} does not leave the current node {self.node}")
        t, r = apply_transform(*self.clip(edge), self.yaw, self.shift)
        if g.edge_kind[edge] == TRANSITION:
            self.yaw, self.shift = compose(self.yaw, self.shift, float(g.edge_yaw[edge]),
                                           g.edge_shift[edge])
        self.node = int(g.edge_dst[edge])
        self.frames_played += t.shape[0]
        return t, r

    def play(self, edge: int) -> Motion:
        """Play ``edge`` (it must leave the current node): its frames, placed in the world.

        For a continuation edge, the take's frames up to the next node; for a transition, its
        blend frames. Afterwards :attr:`node` is the edge's destination.
        """
        t, r = self.play_arrays(edge)
        return Motion(self.graph.skeleton, t, r, self.graph.fps)

    def choose(self) -> int:
        """A uniformly random edge leaving the current node (seeded)."""
        out = self.graph.out_edges(self.node)
        return int(out[self.rng.integers(out.shape[0])])

    def step(self) -> Motion:
        """Play a uniformly random out edge."""
        return self.play(self.choose())


def random_walk(graph: MotionGraph, n_frames: int, seed: int | None = 0,
                start_node: int | None = None) -> Motion:
    """A seeded random walk of exactly ``n_frames`` frames with a continuous root.

    At every node one of its out edges is chosen uniformly. The start node is drawn from the
    seed unless given.
    """
    return random_walk_edges(graph, n_frames, seed, start_node)[0]


def iter_walk(graph: MotionGraph, n_frames: int, seed: int | None = 0,
              start_node: int | None = None) -> Iterator[tuple[np.ndarray, np.ndarray, int]]:
    """A seeded random walk of exactly ``n_frames`` frames, edge by edge (memory stays flat).

    Yields
    ------
    translations : ndarray, shape (n, J, 3)
    rotations : ndarray, shape (n, J, 4)
        The frames of the next edge placed in the world (the last one cut to ``n_frames``).
    edge : int
        The edge played.
    """
    n_frames = int(n_frames)
    if n_frames < 1:
        raise GraphError(f"a walk needs at least 1 frame, got {n_frames}")
    if graph.n_nodes == 0:
        raise GraphError("the graph has no nodes to walk")
    rng = np.random.default_rng(seed)
    if start_node is None:
        start_node = int(rng.integers(graph.n_nodes))
    player = Player(graph, start_node, rng)
    total = 0
    while total < n_frames:
        e = player.choose()
        t, r = player.play_arrays(e)
        if t.shape[0] == 0:
            raise GraphError(f"edge {e} plays no frames: the graph is damaged")
        keep = min(t.shape[0], n_frames - total)
        yield t[:keep], r[:keep], e
        total += keep


def random_walk_edges(graph: MotionGraph, n_frames: int, seed: int | None = 0,
                      start_node: int | None = None) -> tuple[Motion, np.ndarray, np.ndarray]:
    """:func:`random_walk`, also returning the edges played and the frame each one starts at.

    Returns
    -------
    motion : Motion
        Exactly ``n_frames`` frames.
    edges : ndarray of int, shape (n,)
        Edge ids in playing order (the last one may be cut short).
    starts : ndarray of int, shape (n,)
        Frame of ``motion`` at which each edge's clip begins.
    """
    ts, rs, edges, starts = [], [], [], []
    total = 0
    for t, r, e in iter_walk(graph, n_frames, seed, start_node):
        ts.append(t)
        rs.append(r)
        edges.append(e)
        starts.append(total)
        total += t.shape[0]
    return (Motion(graph.skeleton, np.concatenate(ts), np.concatenate(rs), graph.fps),
            np.array(edges, dtype=np.int64), np.array(starts, dtype=np.int64))
