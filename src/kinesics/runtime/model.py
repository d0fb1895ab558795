"""RuntimeModel: what playback needs, frozen, shared by any number of listener sessions.

A :class:`RuntimeModel` is made from a trained :class:`kinesics.model.ListenerModel` by
``ListenerModel.compile()`` (or :func:`kinesics.model.load_runtime` straight from a model file).
It holds the motion graph's frame store and edges, every transition's blend clip (made once,
here), the edge table, the value tables of the policies, ``p_t``, the voice quantizer, the
feature settings and the default choice rule, and none of the training state. Every array is
read-only and nothing changes after construction, so one instance can be shared between threads
and sessions; per-listener state lives in :class:`kinesics.runtime.ListenerSession`.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from kinesics.audio import ProsodyConfig
from kinesics.errors import KinesicsError
from kinesics.graph.graph import CONTINUATION, TRANSITION, MotionGraph
from kinesics.learn.value import DEAD_END, EdgeTable
from kinesics.runtime.choice import ChoiceRule, RandomRule, RatioRule

__all__ = ["POLICIES", "Policy", "RuntimeModel"]

#: Named policies: ``value`` (V*, the model's choice rule: the method), ``greedy`` (V0, no
#: look-ahead, same rule), ``random`` (a random walk on the same graph).
POLICIES = ("value", "greedy", "random")


def _frozen(a: np.ndarray, dtype=None) -> np.ndarray:
    """A read-only view (or converted copy) of ``a``."""
    out = np.asarray(a, dtype=dtype)
    out = out.view()
    out.flags.writeable = False
    return out


class BlendCache:
    """The clips edges play: a continuation's frames straight from the graph, a transition's
    blend made on first use by :meth:`MotionGraph.transition_blends` (what makes them all at
    once, so the arrays are the same) and kept, read-only. Thread-safe: a
    lock guards the store, and a blend is a pure function of the graph, so sessions in any
    thread see the same arrays.

    Parameters
    ----------
    graph : MotionGraph
    """

    def __init__(self, graph: MotionGraph):
        self.graph = graph
        self._clips: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._lock = threading.Lock()

    def __len__(self) -> int:
        """How many blends are made so far."""
        return len(self._clips)

    def clip(self, e: int) -> tuple[np.ndarray, np.ndarray]:
        """``(translations (L, J, 3), rotations (L, J, 4))`` of edge ``e``, read-only."""
        g = self.graph
        if int(g.edge_kind[e]) != TRANSITION:
            return g.edge_clip(e)
        got = self._clips.get(e)
        if got is not None:
            return got
        t, r = g.transition_blends(np.array([e]))
        got = (_frozen(t[0]), _frozen(r[0]))
        with self._lock:
            return self._clips.setdefault(e, got)


def _value_tables(values: Mapping[str, np.ndarray], n_edges: int) -> dict[str, np.ndarray]:
    """Checked, read-only value tables ``(E, n_f)`` sharing one ``n_f``."""
    vals = {}
    for name, v in values.items():
        v = np.asarray(v, dtype=float)
        if v.ndim != 2 or v.shape[0] != n_edges or not np.all(np.isfinite(v)):
            raise KinesicsError(f"value table {name!r} must be finite with shape ({n_edges}, "
                                f"n_f), got {v.shape}")
        vals[name] = _frozen(v)
    if not vals:
        raise KinesicsError("a runtime model needs at least one value table")
    n_f = {v.shape[1] for v in vals.values()}
    if len(n_f) > 1:
        raise KinesicsError(f"value tables disagree on the number of feature combinations: "
                            f"{sorted(n_f)}")
    return vals


@dataclass(frozen=True)
class Policy:
    """How a session chooses: which value table and which :mod:`choice rule
    <kinesics.runtime.choice>`.

    Parameters
    ----------
    values : str
        Name of a value table of the runtime model (``"value"``: V*, ``"greedy"``: V0).
        Ignored by a rule that does not use values.
    rule : ChoiceRule or None
        None: the model's default rule.
    name : str
        A label for reports.
    """

    values: str = "value"
    rule: ChoiceRule | None = None
    name: str = "value"


@dataclass(frozen=True, eq=False)
class RuntimeModel:
    """The frozen, shareable part of a listener model (module notes).

    Build it with :meth:`build` (``ListenerModel.compile()`` does).

    Attributes
    ----------
    graph : MotionGraph
        The motion graph (never changed: its blends are computed here once).
    table : EdgeTable
        The edges as the value function sees them.
    values : mapping of str to ndarray, shape (E, n_f)
        Value tables by name (``"value"``: V*, ``"greedy"``: V0), read-only.
    p_t : ndarray, shape (E,)
        ``exp(-D / sigma)`` per edge (1 for continuations).
    quantizer : MIQuantizer
        Turns raw voice features into the discrete combination (used read-only).
    feature_names : tuple of str
        The raw voice feature columns the quantizer expects.
    prosody : ProsodyConfig
        The feature settings the model was trained with (live audio must use them).
    rule : ChoiceRule
        The default choice rule of the ``value`` and ``greedy`` policies.
    blends : BlendCache
        Every transition's blend clip, made the first time any session plays it (the same
        arrays as making them all up front, at a fraction of the start-up: a model of the 60k
        frame corpus holds 24,000 blends, a minute of listening plays a few dozen), then kept
        read-only and shared.
    continuation_position : ndarray of int64, shape (N,)
        Position of each node's continuation edge among its out-edges (-1: none).
    gestures : GestureLibrary or None
        The listener's recorded head gestures (nods, chin lifts, shakes, tilts) as additive
        clips (:mod:`kinesics.learn.gestures`).
    trigger : GestureTriggers or None
        When to play one of each kind, from the raw voice features.
    meta : dict
        What the model was: software version, takes, settings (for ``/healthz`` and reports).
    """

    graph: MotionGraph
    table: EdgeTable
    values: Mapping[str, np.ndarray]
    p_t: np.ndarray
    quantizer: Any
    feature_names: tuple[str, ...]
    prosody: ProsodyConfig
    rule: ChoiceRule
    blends: BlendCache
    continuation_position: np.ndarray
    gestures: Any = None
    trigger: Any = None
    meta: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ construction
    @classmethod
    def build(cls, graph: MotionGraph, table: EdgeTable, values: Mapping[str, np.ndarray],
              p_t: np.ndarray, quantizer, feature_names, prosody: ProsodyConfig,
              rule: ChoiceRule | None = None, gestures=None, trigger=None,
              meta: dict | None = None) -> RuntimeModel:
        """Check the parts, make every blend clip and freeze everything.

        Raises
        ------
        KinesicsError
            Value tables or ``p_t`` that do not fit the edges, or a table of another graph.
        """
        E = table.n_edges
        if graph.n_edges != E or graph.n_nodes != table.n_nodes:
            raise KinesicsError(f"edge table ({table.n_nodes} nodes, {E} edges) is not of this "
                                f"graph ({graph.n_nodes} nodes, {graph.n_edges} edges)")
        p = np.asarray(p_t, dtype=float)
        if p.shape != (E,) or not np.all(np.isfinite(p)):
            raise KinesicsError(f"p_t must be {E} finite numbers, got shape {p.shape}")
        vals = _value_tables(values, E)
        cont = table.continuation
        pos = np.full(table.n_nodes, -1, dtype=np.int64)
        has = cont >= 0
        # position of the continuation in its node's out-edge list
        where = np.empty(E, dtype=np.int64)
        where[table.out_order] = np.arange(E) - np.repeat(table.out_ptr[:-1],
                                                           np.diff(table.out_ptr))
        pos[has] = where[cont[has]]
        if not np.all(table.kind[cont[has]] == CONTINUATION):  # pragma: no cover - by design
            raise KinesicsError("internal: a node's continuation edge is not a continuation")
        if (gestures is None) != (trigger is None):
            raise KinesicsError("gestures and their trigger come together (both or neither)")
        if gestures is not None and (gestures.n_gestures == 0 or not trigger.fires_):
            gestures = trigger = None  # nothing to play, or a trigger that never fires
        if gestures is not None and np.any(gestures.joints >= graph.skeleton.n_joints):
            raise KinesicsError("gesture joints outside the skeleton")
        return cls(graph=graph, table=table, values=vals, p_t=_frozen(p), quantizer=quantizer,
                   feature_names=tuple(feature_names), prosody=prosody,
                   rule=rule if rule is not None else RatioRule(1.0),
                   blends=BlendCache(graph), continuation_position=_frozen(pos),
                   gestures=gestures, trigger=trigger, meta=dict(meta or {}))

    def with_values(self, values: Mapping[str, np.ndarray], p_t: np.ndarray | None = None,
                    quantizer=None, feature_names=None, rule: ChoiceRule | None = None
                    ) -> RuntimeModel:
        """The same graph and blends with other value tables (e.g. refined ones, or an
        oracle's for a diagnosis); nothing is recomputed but the checks."""
        E = self.table.n_edges
        p = self.p_t if p_t is None else np.asarray(p_t, dtype=float)
        vals = _value_tables(values, E)
        if p.shape != (E,) or not np.all(np.isfinite(p)):
            raise KinesicsError(f"p_t must be {E} finite numbers, got shape {p.shape}")
        return RuntimeModel(
            graph=self.graph, table=self.table, values=vals, p_t=_frozen(p),
            quantizer=self.quantizer if quantizer is None else quantizer,
            feature_names=self.feature_names if feature_names is None else tuple(feature_names),
            prosody=self.prosody, rule=self.rule if rule is None else rule,
            blends=self.blends, continuation_position=self.continuation_position,
            gestures=self.gestures, trigger=self.trigger, meta=self.meta)

    # ------------------------------------------------------------------ queries
    @cached_property
    def start_nodes(self) -> np.ndarray:
        """The nodes a session may start at (sorted): every node, unless refinement forbade
        motion (``V*`` at :data:`~kinesics.learn.value.FORBIDDEN`, or lowered by
        :data:`~kinesics.learn.value.DEAD_END` where a dead end of it must still play);
        then the nodes that, in every voice context, have an allowed out-edge and are
        entered by an allowed edge (or by none: a take's first node), so that no session
        starts inside forbidden motion. Every node if no node qualifies."""
        V = self.values.get("value", next(iter(self.values.values())))
        t = self.table
        N = t.n_nodes
        allowed = V > 0.5 * DEAD_END
        if allowed.all() or not t.n_edges:
            return _frozen(np.arange(N, dtype=np.int64))
        out_ok = np.zeros((N, V.shape[1]), dtype=bool)
        np.logical_or.at(out_ok, t.src, allowed)
        in_ok = np.zeros((N, V.shape[1]), dtype=bool)
        np.logical_or.at(in_ok, t.next_node, allowed)
        entered = np.bincount(t.next_node, minlength=N) > 0
        ok = out_ok.all(axis=1) & (in_ok.all(axis=1) | ~entered)
        nodes = np.flatnonzero(ok)
        return _frozen(nodes if len(nodes) else np.arange(N, dtype=np.int64))

    @property
    def fps(self) -> float:
        """Frame rate of the output."""
        return self.graph.fps

    @property
    def skeleton(self):
        """The skeleton of the output frames."""
        return self.graph.skeleton

    @property
    def n_combinations(self) -> int:
        """Number of discrete voice-feature combinations ``n_f``."""
        return int(next(iter(self.values.values())).shape[1])

    def edge_clip(self, e: int) -> tuple[np.ndarray, np.ndarray]:
        """Raw clip of edge ``e`` (read-only): a continuation's frames or a transition's blend.
        """
        return self.blends.clip(e)

    def policy(self, policy: str | Policy | ChoiceRule) -> tuple[np.ndarray | None, ChoiceRule,
                                                                 str]:
        """Resolve a policy to ``(value table or None, rule, name)``.

        ``policy`` is a name in :data:`POLICIES`, a :class:`Policy`, or a bare
        :class:`ChoiceRule` (used with V*).
        """
        if isinstance(policy, str):
            if policy not in POLICIES:
                raise KinesicsError(f"unknown policy {policy!r}: expected one of "
                                    f"{', '.join(POLICIES)}")
            policy = (Policy("value", RandomRule(), "random") if policy == "random" else
                      Policy(policy, None, policy))
        elif isinstance(policy, ChoiceRule):
            policy = Policy("value", policy, policy.name)
        if not isinstance(policy, Policy):
            raise KinesicsError(f"a policy is a name, a Policy or a ChoiceRule, got "
                                f"{type(policy).__name__}")
        rule = self.rule if policy.rule is None else policy.rule
        if not rule.uses_values:
            return None, rule, policy.name
        if policy.values not in self.values:
            raise KinesicsError(f"the model has no value table {policy.values!r}; it has "
                                f"{', '.join(self.values)}")
        return self.values[policy.values], rule, policy.name

    def combinations(self, features: np.ndarray) -> np.ndarray:
        """Discrete combination per row of raw features ``(T, D)`` (columns
        :attr:`feature_names`), shape ``(T,)``."""
        x = np.asarray(features, dtype=float)
        if x.ndim != 2 or x.shape[1] != len(self.feature_names):
            raise KinesicsError(f"raw features must have shape (T, {len(self.feature_names)}) "
                                f"for columns {', '.join(self.feature_names)}, got {x.shape}")
        q = self.quantizer
        return q.encode(q.transform(x))

    @cached_property
    def feature_columns(self) -> tuple[int, ...]:
        """The raw feature columns a session's choices and gestures read (indices into
        :attr:`feature_names`): the quantizer's selected dimensions and the firing gesture
        triggers' splits. A session computes only these when no one wants the raw features
        (``ListenerSession(raw_features=False)``); its frames are the same."""
        cols = np.asarray(self.quantizer.selected_, dtype=np.int64).reshape(-1)
        if self.trigger is not None:
            cols = np.concatenate([cols, self.trigger.columns_read()])
        return tuple(int(c) for c in np.unique(cols))

    def describe(self) -> dict[str, Any]:
        """What a driver or a health check wants to know (JSON-ready)."""
        return {"fps": self.fps, "joints": self.skeleton.n_joints, "nodes": self.table.n_nodes,
                "edges": self.table.n_edges, "feature_combinations": self.n_combinations,
                "features": list(self.quantizer.selected_names_),
                "rule": self.rule.to_dict(),
                "gestures": 0 if self.gestures is None else self.gestures.n_gestures,
                **self.meta}
