"""Coverage: every take's frames playable where a transition can make them so, and why not."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kinesics.errors import GraphError
from kinesics.graph import CONTINUATION, TRANSITION, GraphConfig, MotionGraph, build_graph
from kinesics.graph.blend import blend_steps
from kinesics.graph.quality import walk_quality
from kinesics.graph.walk import random_walk_edges
from kinesics.motion.bvh import read_bvh
from tests.graph.synthetic import idle_take

NAMES = ["a", "b", "far"]

#: These synthetic takes are tens of seconds long: the mechanics are tested with the 0.33 s
#: blends they were made for (a take loses about two blends at its ends whatever is done).
SHORT = GraphConfig(blend_s=0.33)


def shares(g: MotionGraph) -> dict[str, float]:
    """Each take's share of frames between its first and last node (independent code)."""
    out = {}
    for t, name in enumerate(g.take_names):
        nf = g.node_frame[g.node_take == t]
        n = g.take_offsets[t + 1] - g.take_offsets[t]
        out[name] = float((nf[-1] - nf[0]) / n) if nf.size >= 2 else 0.0
    return out


def assert_covered_or_explained(g: MotionGraph) -> None:
    """Each take's start and end are playable up to a blend plus min_clip_s, or the stats say
    why not."""
    slack = g.blend_frames + g.stats["min_clip_frames"]
    for t, name in enumerate(g.take_names):
        nf = g.node_frame[g.node_take == t]
        lo, hi = g.take_offsets[t], g.take_offsets[t + 1]
        lost = (nf[0] - lo, hi - nf[-1]) if nf.size else (hi - lo, hi - lo)
        for where, n in zip(("start", "end"), lost, strict=True):
            if n > slack:
                assert f"{where}: " in g.stats["takes_uncovered"].get(name, ""), (name, where)


@pytest.fixture(scope="module")
def lean_takes():
    """Two idle takes in the same postures, and a shorter one leaning forward: close to itself,
    far from the others (the thresholded graph alone drops it)."""
    return [idle_take(60.0, seed=1), idle_take(60.0, seed=2), idle_take(20.0, seed=3, lean=0.2)]


@pytest.fixture(scope="module")
def lean_graph(lean_takes):
    return build_graph(lean_takes, names=NAMES, config=SHORT)


def test_far_take_is_joined_to_the_graph(lean_graph):
    g = lean_graph
    cov = g.stats["takes_coverage"]
    assert cov == pytest.approx(shares(g))
    assert min(cov.values()) >= 0.95
    assert "far" not in g.stats["takes_uncovered"]
    tr = g.edge_kind == TRANSITION
    far = g.node_take == 2
    assert np.any(tr & far[g.edge_src] & ~far[g.edge_dst])  # a way out of it
    assert np.any(tr & ~far[g.edge_src] & far[g.edge_dst])  # and a way in
    assert g.stats["coverage_transitions"] > 0
    frames = sum((g.take_offsets[t + 1] - g.take_offsets[t]) * c
                 for t, c in enumerate(cov.values()))
    assert g.stats["frames_coverage"] == pytest.approx(frames / g.frames.n_frames)
    assert_covered_or_explained(g)


def test_without_the_coverage_pass_the_far_take_is_lost(lean_takes, lean_graph):
    g = build_graph(lean_takes, names=NAMES,
                    config=GraphConfig(coverage_quantile=None, blend_s=SHORT.blend_s))
    assert g.stats["takes_coverage"]["far"] == 0.0
    assert "coverage pass is off" in g.stats["takes_uncovered"]["far"]
    assert g.stats["coverage_transitions"] == 0
    assert np.isnan(g.stats["coverage_bound"])
    # the coverage pass also shortens the clips between decisions
    assert lean_graph.stats["clip_s_p90"] < g.stats["clip_s_p90"]
    assert lean_graph.stats["clip_s_mean"] <= g.stats["clip_s_mean"]
    assert_covered_or_explained(g)


def test_coverage_transitions_keep_every_rule(lean_graph):
    g = lean_graph
    st = g.stats
    tr = np.flatnonzero(g.edge_kind == TRANSITION)
    # below the coverage bound, and none pops (the pop filter holds for them too)
    assert np.all(g.edge_distance[tr] < st["coverage_bound"])
    src, dst = g.node_frame[g.edge_src[tr]], g.node_frame[g.edge_dst[tr]]
    turn, step, _ = blend_steps(g.frames.translations, g.frames.rotations, src, dst,
                                g.blend_frames, g.edge_yaw[tr], g.edge_shift[tr],
                                g.take_offsets[g.node_take[g.edge_src[tr]]])
    assert np.all(turn <= np.radians(st["pop_limit_deg"]) * (1 + 1e-9))
    assert np.all(step <= st["root_step_limit"] * (1 + 1e-9))
    # node spacing still holds
    gaps = np.diff(g.node_frame)[np.diff(g.node_take) == 0]
    assert np.all(gaps >= st["min_clip_frames"])


def test_clips_between_decisions(lean_graph):
    g = lean_graph
    c = g.edge_kind == CONTINUATION
    clip = g.edge_frames[c] / g.fps
    assert g.stats["clip_s_mean"] == pytest.approx(clip.mean())
    assert g.stats["clip_s_p90"] == pytest.approx(np.quantile(clip, 0.9))
    assert g.stats["clip_s_p90"] <= 1.5 * GraphConfig().max_clip_s


def test_a_take_whose_only_ways_pop_says_so():
    takes = [idle_take(60.0, seed=1), idle_take(60.0, seed=2), idle_take(20.0, seed=3, lean=1.0)]
    g = build_graph(takes, names=NAMES, config=SHORT)
    assert g.stats["takes_coverage"]["far"] == 0.0
    why = g.stats["takes_uncovered"]["far"]
    assert "start: 20.0 s not playable" in why and "end: 20.0 s not playable" in why
    assert "fail the pop filter" in why and "turns spine" in why
    assert_covered_or_explained(g)


def test_a_take_with_no_partner_below_the_bound_says_so():
    # 4 s of 124: too few of the frames to move the bound (a quantile of all frames)
    takes = [idle_take(60.0, seed=1), idle_take(60.0, seed=2), idle_take(4.0, seed=3, lean=0.3)]
    g = build_graph(takes, names=NAMES, config=SHORT)
    assert g.stats["takes_coverage"]["far"] == 0.0
    assert "has a partner in the graph below the coverage bound" in \
        g.stats["takes_uncovered"]["far"]


def test_synthetic_fixture_graph_covered_or_explained(graph):
    assert graph.stats["takes_coverage"] == pytest.approx(shares(graph))
    assert_covered_or_explained(graph)


def test_coverage_stats_survive_save_and_load(lean_graph, tmp_path):
    path = tmp_path / "g.kgraph"
    lean_graph.save(path)
    g = MotionGraph.load(path)
    assert g.stats["takes_coverage"] == lean_graph.stats["takes_coverage"]
    assert g.stats["takes_uncovered"] == lean_graph.stats["takes_uncovered"]
    json.dumps(g.stats)


def test_coverage_settings_are_checked():
    with pytest.raises(GraphError, match="coverage_quantile"):
        GraphConfig(coverage_quantile=0.5)  # below threshold_quantile
    with pytest.raises(GraphError, match="max_clip_s"):
        GraphConfig(max_clip_s=0.2)  # below min_clip_s
    with pytest.raises(GraphError, match="max_clip_s"):
        GraphConfig(max_clip_s="1")
    # settings written before the coverage pass existed still load (with its defaults)
    d = GraphConfig().to_dict()
    del d["coverage_quantile"], d["max_clip_s"]
    assert GraphConfig.from_dict(d) == GraphConfig()


# ---------------------------------------------------------------------- real data
def test_real_takes_far_from_the_others_are_kept(reactidle):
    """001_acted and 013_acted fell out of this graph before the coverage pass (every way out
    of them led to the two 010 takes, nearly one motion, or to a part lost itself)."""
    names = ["001_acted", "010_acted", "010_genuine", "013_acted"]
    files = {f.stem: f for f in reactidle}
    takes = [read_bvh(files[n]) for n in names]
    g = build_graph(takes, names=names)
    cov = g.stats["takes_coverage"]
    assert set(cov) == set(names)
    assert min(cov.values()) >= 0.95, cov
    assert_covered_or_explained(g)
    w, edges, starts = random_walk_edges(g, int(120 * g.fps), seed=0)
    q = walk_quality(g, w, edges, starts, sources=takes)
    assert q["max_rotation_change_at_transitions_deg"] <= q["source_rotation_change_p999_deg"]
    assert q["max_root_speed"] <= q["source_max_root_speed"] * (1 + 1e-9)


def test_real_one_person_graph(reactidle):
    """Person 007 at 30 fps: the base motion of the listener benchmark."""
    files = [f for f in reactidle if f.stem.startswith("007_")]
    takes = [read_bvh(f).resample(30.0) for f in files]
    g = build_graph(takes, names=[f.stem for f in files])
    assert min(g.stats["takes_coverage"].values()) >= 0.95, g.stats["takes_coverage"]
    assert g.stats["clip_s_p90"] <= GraphConfig().max_clip_s
    assert_covered_or_explained(g)
