"""Player and random walks: exact length, determinism, continuous root."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.errors import GraphError
from kinesics.graph import TRANSITION, Player, random_walk, random_walk_edges
from kinesics.graph.quality import root_speed, walk_quality
from kinesics.motion import rotation_steps


@pytest.mark.parametrize("n", [1, 7, 500, 2401])
def test_walk_has_exact_length(graph, n):
    m = random_walk(graph, n, seed=3)
    assert m.n_frames == n
    assert m.skeleton is graph.skeleton and m.fps == graph.fps


def test_walk_is_seeded(graph):
    a = random_walk(graph, 1500, seed=11)
    b = random_walk(graph, 1500, seed=11)
    c = random_walk(graph, 1500, seed=12)
    np.testing.assert_array_equal(a.rotations, b.rotations)
    np.testing.assert_array_equal(a.translations, b.translations)
    assert not np.array_equal(a.rotations, c.rotations)


def test_walk_root_is_continuous(graph):
    m, edges, starts = random_walk_edges(graph, 24 * 120, seed=5)
    assert np.sum(graph.edge_kind[edges] == TRANSITION) > 5
    src_max = max(root_speed(graph.frames[int(a):int(b)]).max()
                  for a, b in zip(graph.take_offsets[:-1], graph.take_offsets[1:], strict=True))
    assert root_speed(m).max() <= src_max * (1 + 1e-9)
    q = walk_quality(graph, m, edges, starts)
    assert q["max_rotation_change_at_transitions_deg"] <= q["source_rotation_change_p999_deg"]
    assert q["transitions"] == int(np.sum(graph.edge_kind[edges] == TRANSITION))


def test_walking_take_keeps_moving_across_jumps(graph):
    # Root heading stays continuous: per-frame root rotation change is bounded by the source's.
    m = random_walk(graph, 24 * 60, seed=2)
    step = rotation_steps(m)[:, 0].max()
    src = max(rotation_steps(graph.frames[int(a):int(b)])[:, 0].max()
              for a, b in zip(graph.take_offsets[:-1], graph.take_offsets[1:], strict=True))
    # outside transitions steps are source steps; inside, the pop filter bounds them
    assert step <= max(src, np.radians(graph.stats["pop_limit_deg"])) + 1e-9


def test_player_plays_edges_from_its_node(graph):
    p = Player(graph, 0, seed=1)
    e = graph.out_edges(0)[0]
    m = p.play(e)
    assert m.n_frames == graph.edge_frames[e]
    assert p.node == graph.edge_dst[e]
    wrong = next(x for x in range(graph.n_edges) if graph.edge_src[x] != p.node)
    with pytest.raises(GraphError, match="does not leave"):
        p.play(wrong)
    with pytest.raises(GraphError, match=r"start node \d+ is not a node of the graph"):
        Player(graph, graph.n_nodes)


def test_player_aligns_transition_destination(graph):
    # Play a transition then the continuation after it: the root continues smoothly.
    e = int(np.flatnonzero(graph.edge_kind == TRANSITION)[0])
    p = Player(graph, int(graph.edge_src[e]), seed=0)
    p.yaw, p.shift = 0.9, np.array([3.0, -1.0])
    blend = p.play(e)
    nxt = p.play(p.out_edges()[0])
    step = np.linalg.norm(nxt.root_pos[0] - blend.root_pos[-1])
    normal = np.linalg.norm(np.diff(graph.frames.root_pos, axis=0), axis=1).max()
    assert step < 2 * normal


def test_walk_needs_a_frame(graph):
    with pytest.raises(GraphError, match="a walk needs at least 1 frame, got 0"):
        random_walk(graph, 0)
