"""Degenerate motion is refused cheaply, and graph files are checked field by field on load."""

from __future__ import annotations

import copy
import time

import numpy as np
import pytest

from kinesics.errors import GraphError, ModelFileError
from kinesics.fileio import load_archive, save_archive
from kinesics.graph import GraphConfig, MotionGraph, build_graph, iter_walk, random_walk
from kinesics.graph.features import _principal_coordinates
from kinesics.motion import Motion, Skeleton, quat
from tests.graph.synthetic import sine_take


def chain(n_joints: int, n_frames: int, fps: float = 24.0, seed: int = 0) -> Motion:
    rng = np.random.default_rng(seed)
    sk = Skeleton(tuple(f"j{i}" for i in range(n_joints)), np.arange(n_joints) - 1,
                  np.tile([0.0, 1.0, 0.0], (n_joints, 1)),
                  (("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation",
                    "Yrotation"),) + (("Zrotation", "Xrotation", "Yrotation"),) * (n_joints - 1))
    rot = quat.from_euler(rng.uniform(-0.1, 0.1, (n_frames, n_joints, 3)), "ZXY")
    return Motion.from_root(sk, np.zeros((n_frames, 3)), rot, fps)


def test_degenerate_takes_are_refused_first_and_fast():
    for motions, pattern in [
        ([chain(5, 0)], r"take 'take0' has no frames"),
        ([chain(3000, 5)], r"take 'take0' has 5 frame\(s\), fewer than the \d+ a transition needs"),
        ([chain(500, 5), chain(500, 40)], r"take 'take0' has 5 frame\(s\)"),
        ([chain(4, 40)], r"lasts 40 frames \(1\.67 s\), not longer than the exclusion window "
                         r"\(2 s = 48 frames\)"),
    ]:
        t0 = time.perf_counter()
        with pytest.raises(GraphError, match=pattern):
            build_graph(motions)
        assert time.perf_counter() - t0 < 1.0


def test_a_deep_skeleton_with_few_frames_costs_frames_not_joints_squared():
    """500 joints, 200 frames: the screen's projection is computed from the 200 x 200 scatter of
    the frames, not the 5000 x 5000 one of the columns (that took 25-30 s and 1.4 GB)."""
    t0 = time.perf_counter()
    g = build_graph([chain(500, 200, seed=1)], config=GraphConfig(exclude_s=0.5,
                                                                  coverage_quantile=None))
    assert time.perf_counter() - t0 < 10.0 and g.n_nodes >= 2


@pytest.mark.parametrize("shape", [(40, 300), (300, 40)])
def test_principal_coordinates_keep_every_distance(rng, shape):
    X = rng.standard_normal(shape)
    X[:, 5] = X[:, 4]  # a dependent column
    X -= X.mean(axis=0)
    Z = _principal_coordinates(X, 1e-12)
    d = lambda A: np.sum((A[:, None] - A[None]) ** 2, axis=-1)  # noqa: E731
    np.testing.assert_allclose(d(Z), d(X), rtol=1e-9, atol=1e-9)
    assert Z.shape[1] <= min(shape)


def test_streamed_walk_is_the_walk(graph):
    parts = list(iter_walk(graph, 700, seed=3))
    m = random_walk(graph, 700, seed=3)
    np.testing.assert_array_equal(np.concatenate([p[0] for p in parts]), m.translations)
    np.testing.assert_array_equal(np.concatenate([p[1] for p in parts]), m.rotations)


# ---------------------------------------------------------------------------- graph files


@pytest.fixture(scope="module")
def saved(graph, tmp_path_factory):
    path = tmp_path_factory.mktemp("g") / "g.kgraph"
    graph.save(path)
    meta, arrays, _ = load_archive(path, "graph", (1,))
    return path, meta, arrays


def _load(path, meta, arrays):
    save_archive(path, "graph", 1, meta, arrays)
    return MotionGraph.load(path)


def _with(arrays, key, fn):
    a = dict(arrays)
    a[key] = fn(np.array(a[key]))
    return a


def _dead_end(a):
    """Drop the edges leaving node 5."""
    keep = a["edge_src"] != 5
    return {k: (v[keep] if k.startswith("edge_") else v) for k, v in a.items()}


ARRAYS = {
    "NaN translation": (lambda a: _with(a, "frames_translations",
                                        lambda x: np.where(np.arange(x.size).reshape(x.shape)
                                                           == 7, np.nan, x)),
                        r"field frames_translations: expected finite numbers"),
    "not unit": (lambda a: _with(a, "frames_rotations", lambda x: x * 1.5),
                 r"field frames_rotations: expected unit quaternions"),
    "edge kind": (lambda a: _with(a, "edge_kind", lambda x: x + 2),
                  r"field edge_kind: expected edge kinds <= 1"),
    "negative distance": (lambda a: _with(a, "edge_distance", lambda x: x - 1e3),
                          r"field edge_distance: expected frame distances >= 0"),
    "backward continuation": (lambda a: _with(a, "edge_dst", lambda x: np.where(
        a["edge_kind"] == 0, a["edge_src"], x)),
        r"field edge_dst: expected continuation edges that go forward inside their take"),
    "dead end": (_dead_end, r"field edge_src: expected an edge leaving every node|"
                            r"field edge_dst: expected a strongly connected graph|continuation"),
    "take offsets": (lambda a: _with(a, "take_offsets", lambda x: x[::-1]),
                     r"field take_offsets: expected increasing frame indices"),
    "parents": (lambda a: _with(a, "sk_parents", lambda x: x[::-1]),
                r"field sk_parents: expected -1 for joint 0"),
    "channels": (lambda a: _with(a, "sk_channels",
                                 lambda x: np.array(["Xrotation Warp"] * x.size)),
                 r"field sk_channels\[0\]: expected up to 6 distinct names"),
    "float node frames": (lambda a: _with(a, "node_frame", lambda x: x.astype(float)),
                          r"field node_frame: expected node frames of ints"),
}


@pytest.mark.parametrize("name", list(ARRAYS))
def test_damaged_graph_arrays_are_named(saved, name, tmp_path):
    path, meta, arrays = saved
    make, pattern = ARRAYS[name]
    with pytest.raises(ModelFileError, match=f"g.kgraph: damaged file: ({pattern})"):
        _load(tmp_path / "g.kgraph", meta, make(dict(arrays)))


META = {
    "negative blend_frames": ("blend_frames", -3, r"field blend_frames: expected a whole number "
                                                  r"from 2 to 100000, found -3"),
    "fps zero": ("fps", 0, r"field fps: expected a finite number from 0\.001"),
    "fps a word": ("fps", "fast", r"field fps: expected a finite number, found 'fast'"),
    "stats a list": ("stats", [1], r"field stats: expected a JSON object"),
}


@pytest.mark.parametrize("name", list(META))
def test_damaged_graph_metadata_is_named(saved, name, tmp_path):
    path, meta, arrays = saved
    key, value, pattern = META[name]
    m = copy.deepcopy(meta)
    m[key] = value
    with pytest.raises(ModelFileError, match=f"g.kgraph: damaged file: {pattern}"):
        _load(tmp_path / "g.kgraph", m, arrays)


def test_graph_settings_from_a_newer_kinesics(saved, tmp_path):
    path, meta, arrays = saved
    m = copy.deepcopy(meta)
    m["config"]["hyperspace"] = True
    m["software_version"] = "3.0"
    with pytest.raises(ModelFileError, match=r"field config: unknown setting\(s\) 'hyperspace', "
                                             r"made by a newer kinesics \(version 3\.0"):
        _load(tmp_path / "g.kgraph", m, arrays)


def test_a_sound_graph_file_loads(saved, tmp_path):
    path, meta, arrays = saved
    g = _load(tmp_path / "g.kgraph", meta, arrays)
    assert g.n_nodes > 2 and g.blend_frames == meta["blend_frames"]
    sine_take(1.0)  # the shared synthetic module stays importable
