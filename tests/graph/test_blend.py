"""Blend clips: smoothstep weights, continuity at both ends, root alignment."""

from __future__ import annotations

import numpy as np

from kinesics.graph import TRANSITION
from kinesics.graph.blend import alignment, apply_transform, blend_clip, compose, smoothstep
from kinesics.graph.features import heading
from kinesics.motion import quat


def test_smoothstep_rises_strictly_inside_zero_one():
    w = smoothstep(8)
    assert np.all(np.diff(w) > 0) and 0 < w[0] < 0.1 and 0.9 < w[-1] < 1
    np.testing.assert_allclose(w + w[::-1], 1.0)


def test_alignment_puts_destination_root_on_source_root(rng):
    pos = rng.normal(size=(10, 3))
    rot = quat.normalize(rng.normal(size=(10, 4)))
    yaw, shift = alignment(pos, rot, np.array([2, 7]), np.array([5, 1]))
    for n, (a, b) in enumerate([(2, 5), (7, 1)]):
        t = np.zeros((1, 1, 3))
        t[0, 0] = pos[b]
        r = rot[b][None, None]
        t2, r2 = apply_transform(t, r, yaw[n], shift[n])
        np.testing.assert_allclose(t2[0, 0, [0, 2]], pos[a][[0, 2]], atol=1e-12)
        assert t2[0, 0, 1] == pos[b][1]  # height untouched
        np.testing.assert_allclose(heading(r2[0, 0]), heading(rot[a]), atol=1e-9)


def test_compose_matches_applying_twice(rng):
    t = rng.normal(size=(5, 2, 3))
    r = quat.normalize(rng.normal(size=(5, 2, 4)))
    y1, s1, y2, s2 = 0.7, np.array([1.0, -2.0]), -2.1, np.array([0.3, 0.5])
    ta, ra = apply_transform(*apply_transform(t, r, y2, s2), y1, s1)
    y, s = compose(y1, s1, y2, s2)
    tb, rb = apply_transform(t, r, y, s)
    np.testing.assert_allclose(ta, tb, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(ra * rb, axis=-1)), 1.0, atol=1e-12)


def test_blend_is_continuous_with_source_and_destination(graph):
    tr = np.flatnonzero(graph.edge_kind == TRANSITION)
    k = graph.blend_frames
    T, R = graph.frames.translations, graph.frames.rotations
    for e in tr[:20]:
        i = graph.node_frame[graph.edge_src[e]]
        j = graph.node_frame[graph.edge_dst[e]]
        t, r = blend_clip(T, R, i, j, k, graph.edge_yaw[e], graph.edge_shift[e])
        assert t.shape == (k,) + T.shape[1:] and r.shape == (k,) + R.shape[1:]
        td, rd = apply_transform(T[j - k:j + 1], R[j - k:j + 1], graph.edge_yaw[e],
                                 graph.edge_shift[e])
        src_step = quat.angle_between(R[i - 1], R[i]).max()
        dst_step = quat.angle_between(rd[-2], rd[-1]).max()
        # first blend frame is close to the source frame it replaces, last to the destination
        gap = quat.angle_between(R[i], rd[0]).max()
        assert quat.angle_between(r[0], R[i]).max() <= 0.2 * gap + 1e-9
        assert quat.angle_between(r[0], R[i - 1]).max() < 3 * src_step + 0.05
        assert quat.angle_between(r[-1], rd[-1]).max() < 3 * dst_step + 0.05
        # the root continues: no jump at either end larger than a normal step plus the blend
        gap_in = np.linalg.norm(t[0, 0] - T[i - 1, 0])
        gap_out = np.linalg.norm(td[-1, 0] - t[-1, 0])
        normal = np.linalg.norm(np.diff(T[:, 0], axis=0), axis=1).max()
        assert gap_in < 2 * normal and gap_out < 2 * normal


def test_edge_motion_of_transition_is_its_blend(graph):
    e = int(np.flatnonzero(graph.edge_kind == TRANSITION)[0])
    m = graph.edge_motion(e)
    assert m.n_frames == graph.edge_frames[e] == graph.blend_frames
    i = graph.node_frame[graph.edge_src[e]]
    j = graph.node_frame[graph.edge_dst[e]]
    t, r = blend_clip(graph.frames.translations, graph.frames.rotations, i, j,
                      graph.blend_frames, graph.edge_yaw[e], graph.edge_shift[e])
    np.testing.assert_allclose(m.translations, t)
    np.testing.assert_allclose(m.rotations, r)
    c = graph.continuation_of(graph.edge_src[e])
    if c >= 0:
        mc = graph.edge_motion(c)
        np.testing.assert_array_equal(mc.rotations, graph.frames.rotations[i:i + mc.n_frames])


def test_precomputed_blends_equal_lazy_ones(takes):
    """All blends computed in vectorised chunks equal those computed one at a time, and
    computing them leaves the graph as it was (it keeps no cache)."""
    from kinesics.graph import GraphConfig, build_graph
    from kinesics.graph.graph import TRANSITION

    graph = build_graph(takes, config=GraphConfig(blend_s=0.3))
    before = {k: v.copy() for k, v in graph.to_arrays()[1].items()}
    trans = np.flatnonzero(graph.edge_kind == TRANSITION)
    assert len(trans) > 7
    for a in range(0, len(trans), 7):  # several chunks, one partial
        bt, br = graph.transition_blends(trans[a:a + 7])
        for i, e in enumerate(trans[a:a + 7]):
            t1, r1 = graph.edge_clip(int(e))
            np.testing.assert_array_equal(t1, bt[i])
            np.testing.assert_array_equal(r1, br[i])
            assert t1.shape[0] == graph.blend_frames
    for k, v in graph.to_arrays()[1].items():
        np.testing.assert_array_equal(v, before[k])
    t, r = graph.edge_clip(int(np.flatnonzero(graph.edge_kind != TRANSITION)[0]))
    assert not t.flags.writeable and not r.flags.writeable
