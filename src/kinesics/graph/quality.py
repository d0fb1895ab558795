"""Quality figures of walks: transition rate, pops at transitions, root speed."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from kinesics.graph.graph import TRANSITION, MotionGraph
from kinesics.motion.motion import Motion, rotation_steps


def root_speed(motion: Motion) -> np.ndarray:
    """Root speed between consecutive frames, file units per second, shape ``(F-1,)``."""
    return np.linalg.norm(np.diff(motion.root_pos, axis=0), axis=1) * motion.fps


def walk_quality(graph: MotionGraph, walk: Motion, edges: np.ndarray, starts: np.ndarray,
                 sources: Sequence[Motion] | None = None) -> dict[str, Any]:
    """Quality figures of a walk made by :func:`kinesics.graph.walk.random_walk_edges`.

    Parameters
    ----------
    graph : MotionGraph
    walk : Motion
    edges, starts : ndarray of int
        Edges played and the walk frame where each begins.
    sources : sequence of Motion, optional
        The source takes (default: the graph's takes from its frame store).

    Returns
    -------
    dict
        ``seconds``, ``transitions``, ``mean_s_between_transitions``,
        ``max_rotation_change_at_transitions_deg`` (largest per-frame change of any joint's
        rotation over a transition's blend frames and the steps into and out of it),
        ``source_rotation_change_p999_deg`` (99.9th percentile over all joints and frames of
        the sources), ``source_rotation_change_max_deg``, ``max_root_speed`` and
        ``source_max_root_speed`` (units per second).
    """
    if sources is None:
        o = graph.take_offsets
        sources = [graph.frames[int(o[t]):int(o[t + 1])] for t in range(len(o) - 1)]
    src_change = np.concatenate([rotation_steps(m).ravel() for m in sources if m.n_frames > 1])
    src_speed = max(float(root_speed(m).max()) for m in sources if m.n_frames > 1)
    change = rotation_steps(walk)  # (F-1, J): change[f] is the step from frame f to f+1
    F = walk.n_frames
    is_t = graph.edge_kind[edges] == TRANSITION
    worst = 0.0
    for s in starts[is_t]:
        lo, hi = max(int(s) - 1, 0), min(int(s) + graph.blend_frames, F - 1)
        if hi > lo:
            worst = max(worst, float(change[lo:hi].max()))
    n_t = int(is_t.sum())
    seconds = walk.duration_s
    return {
        "seconds": seconds,
        "transitions": n_t,
        "mean_s_between_transitions": seconds / n_t if n_t else float("inf"),
        "max_rotation_change_at_transitions_deg": float(np.degrees(worst)),
        "source_rotation_change_p999_deg": float(np.degrees(np.quantile(src_change, 0.999))),
        "source_rotation_change_max_deg": float(np.degrees(src_change.max())),
        "max_root_speed": float(root_speed(walk).max()) if F > 1 else 0.0,
        "source_max_root_speed": src_speed,
    }
