"""Issue 12: the candidate search finds the exact build's transitions, near-duplicate takes keep
their frames, and a Dask cluster builds the same graph as this process."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from kinesics.errors import GraphError
from kinesics.graph import GraphConfig, build_graph, random_walk_edges
from kinesics.graph.engine import DaskEngine, LocalEngine, open_engine
from kinesics.graph.graph import TRANSITION
from kinesics.graph.quality import walk_quality
from tests.conftest import DATA_SKIP, ROOT, reactidle_files

#: takes of the shared ReActIdle clips used below (6 takes, 3 people, about 20k frames)
N_TAKES = 6


@pytest.fixture(scope="module")
def real_takes():
    from kinesics.motion.bvh import read_bvh

    files = reactidle_files()
    if not files:
        pytest.skip(DATA_SKIP)
    files = files[:N_TAKES]
    return [read_bvh(f) for f in files], [f.stem for f in files]


def transition_pairs(g) -> set[tuple[int, int]]:
    t = g.edge_kind == TRANSITION
    return set(zip(g.node_frame[g.edge_src[t]].tolist(), g.node_frame[g.edge_dst[t]].tolist(),
                   strict=True))


def same_graph(a, b) -> None:
    for name in ("node_frame", "node_take", "edge_src", "edge_dst", "edge_kind",
                 "edge_frames"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.edge_yaw, b.edge_yaw)


def test_candidate_search_finds_the_exact_transitions(real_takes):
    """On a real multi-take corpus the candidate search keeps >= 99 % of the exact build's
    transitions, the same nodes, and a walk of the same quality (no pops, no root jumps)."""
    motions, names = real_takes
    exact = build_graph(motions, names=names, config=GraphConfig(search="exact"))
    cand = build_graph(motions, names=names, config=GraphConfig(search="candidates"))
    assert exact.stats["search"] == "exact" and cand.stats["search"] == "candidates"
    # real listeners have no copies: the copy rule leaves the corpus as it was
    assert exact.stats["copy_pairs"] == 0 and cand.stats["copy_pairs"] == 0
    e, c = transition_pairs(exact), transition_pairs(cand)
    recall = len(e & c) / len(e)
    assert recall >= 0.99, recall
    assert len(c - e) <= 0.01 * len(e)
    assert abs(cand.n_nodes - exact.n_nodes) <= 0.01 * exact.n_nodes
    assert abs(cand.stats["frames_coverage"] - exact.stats["frames_coverage"]) < 0.005
    quality = []
    for g in (exact, cand):
        walk, edges, starts = random_walk_edges(g, int(300 * g.fps), seed=0)
        q = walk_quality(g, walk, edges, starts, sources=motions)
        assert q["max_rotation_change_at_transitions_deg"] <= q["source_rotation_change_p999_deg"]
        assert q["max_root_speed"] <= q["source_max_root_speed"]
        assert q["mean_s_between_transitions"] <= 10.0
        quality.append(q)
    qe, qc = quality
    assert qc["mean_s_between_transitions"] == pytest.approx(qe["mean_s_between_transitions"],
                                                             rel=0.2)


def test_search_auto_is_exact_below_the_limit():
    cfg = GraphConfig()
    assert cfg.search_for(cfg.exact_below_frames - 1) == "exact"
    assert cfg.search_for(cfg.exact_below_frames) == "candidates"
    assert GraphConfig(search="exact").search_for(10**7) == "exact"
    with pytest.raises(GraphError, match="search"):
        GraphConfig(search="fast")
    with pytest.raises(GraphError, match="copy_quantile"):
        GraphConfig(copy_quantile=0.0)


@pytest.fixture(scope="module")
def augmented():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from augment import augmented_takes, shared_clips

    if not reactidle_files():
        pytest.skip(DATA_SKIP)
    clips, persons = shared_clips()
    # one person's two clips, each used 3 times: near-duplicate takes
    sel = [i for i, p in enumerate(persons) if p == "007"]
    return augmented_takes([clips[i] for i in sel], 20000, seed=0,
                           persons=[persons[i] for i in sel])


def test_augmented_near_duplicates_keep_their_frames(augmented):
    """Variants of the same clips (mirrored, time-warped, noisy) are near-copies of each other;
    the graph still keeps >= 70 % of the frames playable and of the nodes."""
    takes, names = augmented
    assert sum(m.n_frames for m in takes) == 20000
    g = build_graph(takes, names=names)
    assert g.stats["frames_coverage"] >= 0.7
    assert g.stats["share_kept"] >= 0.7
    assert min(g.stats["takes_coverage"].values()) >= 0.7


def test_copies_of_a_moving_take_are_found(augmented):
    """A take and an exact copy of it: the moving windows of the two are copy
    pairs (never transitions); still stretches are not."""
    import dataclasses

    from kinesics.graph.features import compute_features
    from kinesics.graph.search import (
        Screen,
        coarse_neighbours,
        copy_pairs,
        copy_tolerance,
        n_windows,
    )

    takes, _ = augmented
    a = takes[0][:3000]
    config = GraphConfig()
    feats = compute_features([a, a], config)
    w = 12
    feats = dataclasses.replace(feats, window=w)
    screen = Screen.of(feats)
    nbr, val = coarse_neighbours(screen, 64, "exact", 32, LocalEngine())
    tau = copy_tolerance(screen, 0.5)
    copies = copy_pairs(screen, nbr, val, tau)
    n = n_windows(feats.n_frames, w)
    i, j = copies // n, copies % n
    assert copies.shape[0] > 0
    # every copy pairs a window of one take with the same moment of the other (or one a
    # window or two away: a copy may run up to 15 % faster or slower)
    half = n // 2
    assert n == 2 * 250 and np.all((i < half) != (j < half))
    lag = np.abs(np.abs(i - j) - half)
    assert np.all(lag <= 2) and np.mean(lag == 0) > 0.4
    assert np.unique(i).shape[0] > 0.2 * n


def test_engine_without_dask_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(GraphError, match=r"kinesics\[dask\]"):
        with open_engine(workers=2):
            pass
    with pytest.raises(GraphError, match="not both"):
        with open_engine(workers=2, scheduler="tcp://localhost:1"):
            pass
    with open_engine() as engine:
        assert isinstance(engine, LocalEngine)


def test_cli_workers_without_dask(monkeypatch, tmp_path, capsys):
    from kinesics.cli import main

    monkeypatch.setitem(sys.modules, "distributed", None)
    files = reactidle_files()
    if not files:
        pytest.skip(DATA_SKIP)
    code = main(["graph", "build", str(files[0]), "--out", str(tmp_path / "g.kgraph"),
                 "--workers", "2"])
    assert code != 0
    assert "kinesics[dask]" in capsys.readouterr().err
    assert not (tmp_path / "g.kgraph").exists()


def test_dask_local_cluster_builds_the_same_graph(real_takes):
    """The distance tasks on a LocalCluster of 2 worker processes: the same nodes and edges
    as in this process, for the exact build and the candidate search."""
    distributed = pytest.importorskip(
        "distributed", reason="Dask is not installed (pip install 'kinesics[dask]')")
    motions, names = real_takes
    motions, names = motions[:2], names[:2]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=40) as cluster, \
            distributed.Client(cluster) as client:
        engine = DaskEngine(client)
        assert engine.workers == 2
        for search in ("exact", "candidates"):
            config = GraphConfig(search=search)
            here = build_graph(motions, names=names, config=config)
            there = build_graph(motions, names=names, config=config, engine=engine)
            same_graph(here, there)
            assert there.stats["engine"] == "dask (2 workers)"


def test_threshold_does_not_shrink_with_density():
    """Near-copies (time-warped, noisy variants kept as separate takes) make every frame's
    nearest neighbour its own copy: the unit-free quantile collapses, the perceptual floor
    holds the threshold, and every take stays in the graph."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from augment import variant

    from kinesics.graph.build import perceptual_floors
    from kinesics.graph.features import joint_weights
    from tests.graph.synthetic import idle_take

    rng = np.random.default_rng(0)
    base = [idle_take(40.0, seed=1), idle_take(40.0, seed=2, lean=0.1)]
    dense = base + [variant(m, rng, mirrored=False) for m in base for _ in range(3)]
    names = [f"t{i}" for i in range(len(dense))]
    config = GraphConfig(blend_s=0.33)
    floor = perceptual_floors(joint_weights(base[0].skeleton, config), config)[0]
    assert floor == pytest.approx(np.sum(joint_weights(base[0].skeleton, config))
                                  * np.radians(config.threshold_floor_deg) ** 2)
    plain = dict(threshold_floor_deg=None, coverage_floor_deg=None)
    sparse_q = build_graph(base, names=names[:2], config=GraphConfig(blend_s=0.33, **plain))
    dense_q = build_graph(dense, names=names, config=GraphConfig(blend_s=0.33, **plain))
    # the quantile rule shrinks with density ...
    assert dense_q.stats["threshold"] < 0.5 * sparse_q.stats["threshold"]
    assert dense_q.stats["threshold"] < floor
    # ... the floor does not
    g = build_graph(dense, names=names, config=config)
    assert g.stats["threshold"] >= floor
    assert g.stats["threshold_floor"] == pytest.approx(floor)
    assert g.stats["coverage_bound"] >= g.stats["coverage_floor"] >= floor
    assert len(set(g.node_take.tolist())) == len(dense)
    assert g.stats["frames_coverage"] >= 0.9
    with pytest.raises(GraphError, match="threshold_floor_deg"):
        GraphConfig(threshold_floor_deg=-1.0)
