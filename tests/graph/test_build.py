"""Graph construction: invariants, pruning, many takes, skeleton checks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from kinesics.errors import GraphError, SkeletonMismatchError
from kinesics.graph import CONTINUATION, TRANSITION, GraphConfig, build_graph
from kinesics.graph.build import largest_strong_component
from kinesics.graph.features import compute_features, exact_distance
from kinesics.motion import Motion, Skeleton
from tests.graph.synthetic import sine_take, small_skeleton


def test_graph_has_nodes_and_both_edge_kinds(graph):
    assert graph.n_nodes > 10
    kinds = set(graph.edge_kind.tolist())
    assert kinds == {CONTINUATION, TRANSITION}
    st = graph.stats
    assert st["nodes"] == graph.n_nodes
    assert st["transition_edges"] == int((graph.edge_kind == TRANSITION).sum())
    assert st["continuation_edges"] == int((graph.edge_kind == CONTINUATION).sum())
    assert st["seconds_of_motion"] == pytest.approx(st["frames"] / graph.fps)
    assert st["frames"] == graph.frames.n_frames


def test_every_node_reaches_every_other(graph):
    N = graph.n_nodes
    adj = coo_matrix((np.ones(graph.n_edges), (graph.edge_src, graph.edge_dst)), shape=(N, N))
    n_comp, _ = connected_components(adj, directed=True, connection="strong")
    assert n_comp == 1


def test_every_node_continues_or_is_the_end_of_its_take(graph):
    out_deg = np.bincount(graph.edge_src, minlength=graph.n_nodes)
    in_deg = np.bincount(graph.edge_dst, minlength=graph.n_nodes)
    assert np.all(out_deg > 0) and np.all(in_deg > 0)
    for n in range(graph.n_nodes):
        c = graph.continuation_of(n)
        later = graph.node_take[n + 1:] == graph.node_take[n] if n + 1 < graph.n_nodes else []
        if c < 0:
            assert not np.any(later), "only the last node of a take may lack a continuation"
            assert np.any(graph.edge_kind[graph.out_edges(n)] == TRANSITION)
        else:
            assert graph.edge_dst[c] == n + 1 and graph.node_take[n + 1] == graph.node_take[n]


def test_edges_and_clip_lengths_are_consistent(graph):
    cfg = GraphConfig()
    k = graph.blend_frames
    assert k == cfg.blend_frames(graph.fps)
    min_clip = round(cfg.min_clip_s * graph.fps)
    offs = graph.take_offsets
    for e in range(graph.n_edges):
        s, d = graph.edge_src[e], graph.edge_dst[e]
        fs, fd = graph.node_frame[s], graph.node_frame[d]
        assert graph.out_edges(s).tolist().count(e) == 1
        if graph.edge_kind[e] == CONTINUATION:
            assert graph.edge_distance[e] == 0
            assert graph.edge_frames[e] == fd - fs >= min_clip
        else:
            ts, td = graph.node_take[s], graph.node_take[d]
            assert graph.edge_frames[e] == k
            assert fs + k <= offs[ts + 1] and fd - k >= offs[td]
            if ts == td:  # never to nearly the same place of the same take
                assert abs((fd - k + k // 2) - (fs + k // 2)) >= round(cfg.exclude_s * graph.fps)
    gaps = np.diff(graph.node_frame)[np.diff(graph.node_take) == 0]
    assert np.all(gaps >= min_clip)


def test_transition_distance_is_the_exact_distance_below_threshold(graph, takes):
    feats = compute_features([m.with_skeleton(takes[0].skeleton) for m in takes], GraphConfig())
    k = graph.blend_frames
    tr = np.flatnonzero(graph.edge_kind == TRANSITION)
    a = graph.node_frame[graph.edge_src[tr]] + k // 2
    b = graph.node_frame[graph.edge_dst[tr]] - k + k // 2
    np.testing.assert_allclose(graph.edge_distance[tr], exact_distance(feats, a, b), rtol=1e-9)
    # below the threshold, but for the coverage pass's transitions: below the coverage bound
    st = graph.stats
    assert st["coverage_bound"] >= st["threshold"]
    assert np.all(graph.edge_distance[tr] < st["coverage_bound"])
    assert np.sum(graph.edge_distance[tr] >= st["threshold"]) <= st["coverage_transitions"]
    # the cap holds for each pass: thresholded transitions, and coverage transitions
    assert np.all(np.bincount(graph.edge_src[tr]) <= 2 * GraphConfig().max_transitions_per_node)


def test_largest_strong_component_of_a_hand_made_graph():
    # 0 <-> 1 -> 2 <-> 3 <-> 4, 5 -> 0 : components {0,1}, {2,3,4}, {5}
    src = np.array([0, 1, 1, 2, 3, 3, 4, 5])
    dst = np.array([1, 0, 2, 3, 2, 4, 3, 0])
    keep = largest_strong_component(6, src, dst)
    assert keep.tolist() == [False, False, True, True, True, False]


def test_pruning_drops_what_cannot_return(graph):
    assert graph.stats["nodes_before_pruning"] >= graph.n_nodes
    assert graph.stats["share_kept"] == pytest.approx(
        graph.n_nodes / graph.stats["nodes_before_pruning"])


def test_many_takes_with_different_offsets_keep_one_skeleton(takes):
    other_sk = small_skeleton(scale=1.1)
    b = Motion(other_sk, takes[1].translations, takes[1].rotations, takes[1].fps)
    g = build_graph([takes[0], b], names=["a", "b"])
    assert g.skeleton is takes[0].skeleton
    expect = takes[0].skeleton.max_offset_difference(other_sk)
    assert g.stats["max_offset_difference"] == pytest.approx(expect)
    assert expect > 0
    g2 = build_graph([takes[0], b], skeleton=other_sk)
    assert g2.skeleton is other_sk
    assert g2.frames.skeleton is other_sk


def test_mismatched_skeleton_names_first_difference(takes):
    sk = takes[0].skeleton
    names = list(sk.names)
    names[3] = "skull"
    bad_sk = Skeleton(tuple(names), sk.parents, sk.offsets, sk.channels, sk.end_site_parents,
                      sk.end_site_offsets, sk.position_absolute)
    bad = Motion(bad_sk, takes[1].translations, takes[1].rotations, takes[1].fps)
    with pytest.raises(SkeletonMismatchError, match="'head' vs 'skull'"):
        build_graph([takes[0], bad], names=["a", "b"])
    parents = sk.parents.copy()
    parents[5] = 0
    bad_sk = Skeleton(sk.names, parents, sk.offsets, sk.channels, sk.end_site_parents,
                      sk.end_site_offsets, sk.position_absolute)
    bad = Motion(bad_sk, takes[1].translations, takes[1].rotations, takes[1].fps)
    with pytest.raises(SkeletonMismatchError, match="parent of 'arm.R'"):
        build_graph([takes[0], bad])


def test_different_fps_and_bad_input_are_refused(takes):
    slow = takes[1].resample(12.0)
    with pytest.raises(GraphError, match="fps"):
        build_graph([takes[0], slow])
    with pytest.raises(GraphError, match="needs at least one motion"):
        build_graph([])
    with pytest.raises(GraphError, match="names"):
        build_graph(takes, names=["x"])
    short = sine_take(1.0, seed=0)
    with pytest.raises(GraphError, match=r"lasts 24 frames \(1 s\), not longer than the exclusion"):
        build_graph([short])


def test_build_is_deterministic(takes):
    g1 = build_graph(takes[:2])
    g2 = build_graph(takes[:2])
    assert np.array_equal(g1.node_frame, g2.node_frame)
    assert np.array_equal(g1.edge_dst, g2.edge_dst)


def test_progress_messages(takes):
    msgs = []
    build_graph(takes, progress=msgs.append)
    assert any("threshold" in m for m in msgs)
