"""A graph of a real ReActIdle clip (skipped when the shared data is absent)."""

from __future__ import annotations

import numpy as np

from kinesics.graph import build_graph, random_walk_edges
from kinesics.graph.quality import walk_quality
from kinesics.motion.bvh import read_bvh


def test_real_clip_graph_and_walk(reactidle):
    m = read_bvh(reactidle[0])[:2400]  # 100 s
    g = build_graph([m], names=[reactidle[0].stem])
    assert g.n_nodes > 10 and g.stats["transition_edges"] > 10
    w, edges, starts = random_walk_edges(g, int(120 * g.fps), seed=0)
    assert w.n_frames == int(120 * g.fps)
    q = walk_quality(g, w, edges, starts, sources=[m])
    assert q["mean_s_between_transitions"] <= 10.0
    assert q["max_rotation_change_at_transitions_deg"] <= q["source_rotation_change_p999_deg"]
    assert q["max_root_speed"] <= q["source_max_root_speed"] * (1 + 1e-9)
    assert np.isfinite(g.stats["threshold"])
