"""Graph files: round trip, refusal of damaged, foreign and future files."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.errors import ModelFileError
from kinesics.fileio import save_archive
from kinesics.graph import MotionGraph, random_walk


def test_round_trip(graph, tmp_path):
    path = tmp_path / "g.kgraph"
    graph.save(path)
    g = MotionGraph.load(path)
    for name in ("node_frame", "edge_src", "edge_dst", "edge_kind", "edge_distance",
                 "edge_frames", "edge_yaw", "edge_shift", "take_offsets"):
        np.testing.assert_array_equal(getattr(g, name), getattr(graph, name))
    assert g.take_names == graph.take_names and g.fps == graph.fps
    assert g.blend_frames == graph.blend_frames
    assert g.skeleton.equals(graph.skeleton)
    np.testing.assert_array_equal(g.frames.rotations, graph.frames.rotations)
    assert g.stats == graph.stats
    np.testing.assert_array_equal(random_walk(g, 300, seed=4).rotations,
                                  random_walk(graph, 300, seed=4).rotations)


def test_truncated_file_is_refused(graph, tmp_path):
    path = tmp_path / "g.kgraph"
    graph.save(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFileError, match="damaged or truncated|not a kinesics"):
        MotionGraph.load(path)


def test_random_bytes_are_refused(tmp_path, rng):
    path = tmp_path / "noise.kgraph"
    path.write_bytes(rng.integers(0, 256, 5000, dtype=np.uint8).tobytes())
    with pytest.raises(ModelFileError, match=r"noise\.kgraph: not a kinesics graph file \(it is "
                                             r"not a kinesics archive"):
        MotionGraph.load(path)


def test_model_file_is_refused(tmp_path):
    path = tmp_path / "m.kmodel"
    save_archive(path, "model", 1, {}, {"x": np.zeros(3)})
    with pytest.raises(ModelFileError, match="'model'"):
        MotionGraph.load(path)


def test_wrong_version_is_refused(tmp_path):
    path = tmp_path / "g.kgraph"
    save_archive(path, "graph", 99, {}, {"x": np.zeros(3)})
    with pytest.raises(ModelFileError, match="version 99"):
        MotionGraph.load(path)


def test_inconsistent_arrays_are_refused(graph, tmp_path):
    path = tmp_path / "g.kgraph"
    graph.save(path)
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    import json
    header = json.loads(bytes(arrays.pop("__header__")).decode())
    arrays["edge_dst"] = arrays["edge_dst"] + 10_000
    save_archive(path, "graph", 1, header["meta"], arrays)
    with pytest.raises(ModelFileError, match="damaged"):
        MotionGraph.load(path)
    del arrays["node_frame"]
    save_archive(path, "graph", 1, header["meta"], arrays)
    with pytest.raises(ModelFileError, match=r"field node_frame: .*the array is missing"):
        MotionGraph.load(path)


def test_missing_file(tmp_path):
    with pytest.raises(ModelFileError, match="no such file"):
        MotionGraph.load(tmp_path / "nope")


def test_reachable_agrees_with_scipys_strong_components(rng):
    """The numpy reachability behind the file check: a graph is strongly connected exactly
    when scipy says it has one strong component."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from kinesics.graph.graph import reachable

    for trial in range(60):
        n = int(rng.integers(1, 40))
        e = int(rng.integers(0, 3 * n + 1))
        src, dst = rng.integers(0, n, e), rng.integers(0, n, e)
        if trial % 3 == 0:  # a ring through every node, so some graphs are connected
            src = np.concatenate((src, np.arange(n)))
            dst = np.concatenate((dst, (np.arange(n) + 1) % n))
        fwd = reachable(n, src, dst)
        n_strong, _ = connected_components(coo_matrix((np.ones(len(src)), (src, dst)),
                                                      shape=(n, n)).tocsr(), directed=True,
                                           connection="strong")
        both = fwd.all() and reachable(n, dst, src).all()
        assert both == (n_strong == 1), (n, src, dst)
        # every node reached has a path: a node is reached iff some reached node points at it
        reached_by_edge = np.zeros(n, bool)
        reached_by_edge[dst[fwd[src]]] = True
        reached_by_edge[0] = True
        assert np.array_equal(fwd, reached_by_edge)
