"""The controller: a pure state machine that turns voice features into motion (method step 6).

No I/O and no clock: it is told the current discrete voice features (or raw feature frames,
which it quantizes) and hands out frames on request. At a node it takes the outgoing edge that
maximises ``p_t V[e, f]`` with probability ``P_max``, else the continuation edge; a transition
plays its blend and then the continuation clip of its end node before the next choice. Each
decision is O(out-degree) and each frame an array lookup.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinesics.errors import KinesicsError
from kinesics.learn.value import TRANSITION, EdgeTable

POLICIES = ("value", "greedy", "random")


@dataclass(frozen=True)
class Decision:
    """One choice the controller made."""

    frame: int  #: output frame index at which the chosen clip starts
    node: int  #: node where the choice was made
    edge: int  #: chosen edge id
    features: int  #: feature combination that was current
    probability: float  #: P_max of that choice (1 when there was no alternative)


def _choice_scalar(best: float, cont: float, power: float) -> float:
    """:func:`kinesics.learn.value.choice_probability` for two Python floats (hot path)."""
    sb, sc = max(best, 0.0), max(cont, 0.0)
    if power != 1.0:
        m = max(sb, sc)
        if m > 0:
            sb, sc = (sb / m) ** power, (sc / m) ** power
    tot = sb + sc
    if tot > 0:
        return sb / tot
    return 1.0 if best > cont else 0.0 if best < cont else 0.5


class Controller:
    """Drive a motion graph with voice features.

    Parameters
    ----------
    graph : kinesics.graph.MotionGraph
        The motion graph (provides the ``Player`` that renders clips with a continuous root).
    table : EdgeTable
        The graph's edges as the value function sees them.
    values : ndarray, shape (E, n_f)
        Values used to choose: ``V*`` for the ``value`` policy, ``V0`` for ``greedy``.
    p_t : ndarray, shape (E,)
        ``exp(-D / sigma)`` per edge (1 for continuations).
    policy : {"value", "greedy", "random"}
        ``random`` ignores the values and walks uniformly over out-edges.
    seed : int
        Seeds every random choice (same seed and input, same output).
    start_node : int or None
        Node to start at; by default one chosen with the seed.
    quantizer : object, optional
        An MI quantizer (``transform`` + ``encode``) for :meth:`push_raw`.
    choice_power : float
        Sharpness of the choice between the best edge and the continuation (1: the paper's
        rule; see :func:`kinesics.learn.value.choice_probability`).
    precompute_blends : bool
        Make every transition's blend clip now, vectorised (once per graph), so that every
        decision costs the same from the first one on (live use). ``False`` makes each on first
        use, which is cheaper for a short offline run.
    """

    def __init__(self, graph, table: EdgeTable, values: np.ndarray, p_t: np.ndarray,
                 policy: str = "value", seed: int = 0, start_node: int | None = None,
                 quantizer=None, choice_power: float = 1.0, precompute_blends: bool = True):
        from kinesics.graph import Player

        if policy not in POLICIES:
            raise KinesicsError(f"unknown policy {policy!r}: expected one of "
                                f"{', '.join(POLICIES)}")
        self.table = table
        self.values = np.asarray(values, dtype=float)
        self.p_t = np.asarray(p_t, dtype=float)
        if self.values.shape[0] != table.n_edges or self.p_t.shape != (table.n_edges,):
            raise KinesicsError(f"values {self.values.shape} / p_t {self.p_t.shape} do not match "
                                f"the {table.n_edges} edges of the graph")
        self.policy = policy
        self.quantizer = quantizer
        self.choice_power = float(choice_power)
        self.rng = np.random.default_rng(seed)
        if start_node is None:
            start_node = int(self.rng.integers(table.n_nodes))
        if not 0 <= start_node < table.n_nodes:
            raise KinesicsError(f"start node {start_node} outside 0..{table.n_nodes - 1}")
        self.graph = graph
        if precompute_blends:  # idempotent: a graph keeps its cache
            graph.precompute_blends()
        self.player = Player(graph, start_node, seed=seed)
        self.node = int(start_node)
        self.features = 0
        self.current_edge = -1
        self.current_features = 0
        self.frame_index = 0
        self._buf_t: np.ndarray | None = None
        self._buf_r: np.ndarray | None = None
        self._pos = 0
        self.decisions: list[Decision] = []
        self.n_decisions = 0
        self.keep_decisions = True
        # per-node cached out-edge arrays and their p_t
        self._out = [table.out_edges(n) for n in range(table.n_nodes)]

    # ------------------------------------------------------------------ inputs
    def set_features(self, combination: int) -> None:
        """Set the current discrete feature combination (index into the quantizer's table)."""
        n_f = self.values.shape[1]
        c = int(combination)
        if not 0 <= c < n_f:
            raise KinesicsError(f"feature combination {c} outside 0..{n_f - 1}")
        self.features = c

    def push_raw(self, frame: np.ndarray) -> int:
        """Quantize one raw feature frame ``(D,)`` and make it current; returns the combination."""
        if self.quantizer is None:
            raise KinesicsError("this controller has no quantizer: use set_features()")
        f = np.asarray(frame, dtype=float).reshape(1, -1)
        c = int(self.quantizer.encode(self.quantizer.transform(f))[0])
        self.set_features(c)
        return c

    # ------------------------------------------------------------------ choice
    def choose(self, node: int, f: int) -> tuple[int, float]:
        """The edge to take at ``node`` under feature combination ``f``, and ``P_max``."""
        out = self._out[node]
        if len(out) == 0:
            raise KinesicsError(f"node {node} has no outgoing edge (graph not pruned?)")
        if self.policy == "random":
            return int(out[self.rng.integers(len(out))]), 1.0 / len(out)
        scores = self.p_t[out] * self.values[out, f]
        best = int(out[int(np.argmax(scores))])
        cont = int(self.table.continuation[node])
        if cont < 0 or best == cont:
            return best, 1.0
        p = _choice_scalar(float(scores.max()), float(self.values[cont, f]), self.choice_power)
        return (best, p) if self.rng.random() < p else (cont, 1.0 - p)

    def _decide(self) -> None:
        f = self.features
        edge, p = self.choose(self.node, f)
        t, r = self.player.play_arrays(edge)
        nxt = int(self.table.next_node[edge])
        if self.table.kind[edge] == TRANSITION:
            dst_cont = int(self.table.continuation[self.player.node])
            if dst_cont >= 0:
                t2, r2 = self.player.play_arrays(dst_cont)
                t, r = np.concatenate((t, t2)), np.concatenate((r, r2))
        if self.player.node != nxt:
            raise KinesicsError(f"internal: edge {edge} ended at node {self.player.node}, "
                                f"expected {nxt}")
        self._buf_t, self._buf_r = t, r
        self._pos = 0
        self.n_decisions += 1
        if self.keep_decisions:
            self.decisions.append(Decision(self.frame_index, self.node, edge, f, p))
        self.node = nxt
        self.current_edge = edge
        self.current_features = f

    # ------------------------------------------------------------------ output
    def next_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """The next frame: local translations ``(J, 3)`` and rotations ``(J, 4)``."""
        if self._buf_t is None or self._pos >= len(self._buf_t):
            self._decide()
        i = self._pos
        self._pos += 1
        self.frame_index += 1
        return self._buf_t[i], self._buf_r[i]

    def run(self, combinations: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Generate one frame per entry of ``combinations`` (the features current at that frame).

        Decisions happen where clips end, with the features of that frame. Equivalent to calling
        :meth:`set_features` and :meth:`next_frame` per frame, but copies whole clips at once.

        Returns
        -------
        translations : ndarray, shape (T, J, 3)
        rotations : ndarray, shape (T, J, 4)
        edges : ndarray of int, shape (T,)
            The decision edge each frame belongs to.
        """
        combinations = np.asarray(combinations, dtype=np.int64)
        T = len(combinations)
        n_f = self.values.shape[1]
        if T and (combinations.min() < 0 or combinations.max() >= n_f):
            raise KinesicsError(f"feature combinations must be in 0..{n_f - 1}")
        ts, rs, es = [], [], []
        done = 0
        while done < T:
            if self._buf_t is None or self._pos >= len(self._buf_t):
                self.set_features(combinations[done])
                self._decide()
            take = min(len(self._buf_t) - self._pos, T - done)
            ts.append(self._buf_t[self._pos:self._pos + take])
            rs.append(self._buf_r[self._pos:self._pos + take])
            es.append(np.full(take, self.current_edge, dtype=np.int64))
            self._pos += take
            self.frame_index += take
            done += take
        J = self.graph.skeleton.n_joints
        if not ts:
            return np.zeros((0, J, 3)), np.zeros((0, J, 4)), np.zeros(0, dtype=np.int64)
        return np.concatenate(ts), np.concatenate(rs), np.concatenate(es)
