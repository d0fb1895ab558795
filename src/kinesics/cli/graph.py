"""Commands on motion graphs: ``kinesics graph build | info | walk``."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from kinesics.cli import add_number, add_seed, check_outputs, progress

#: Longest walk ``graph walk --seconds`` writes: a day.
MAX_WALK_S = 86400.0

_SUMMARY = ("frames", "takes", "nodes", "continuation_edges", "transition_edges", "share_kept",
            "seconds", "threshold", "threshold_within_take", "max_offset_difference",
            "blend_frames", "search", "engine", "copy_pairs", "frames_coverage")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``graph`` command and its subcommands."""
    p = sub.add_parser("graph", help="build, describe and walk motion graphs",
                       description="Motion graphs (Kovar & Gleicher) with Lee et al.'s frame "
                                   "distance.")
    gsub = p.add_subparsers(dest="graph_command", metavar="SUBCOMMAND")
    p.set_defaults(func=lambda args: _usage(p))

    b = gsub.add_parser("build", help="build a graph from BVH takes")
    b.add_argument("inputs", nargs="+", metavar="IN.bvh")
    b.add_argument("--out", required=True, metavar="GRAPH", help="graph file to write")
    add_number(b, "--blend-s", lo=0.0, hi=5.0, lo_open=True, default=None,
               help="blend length in seconds (default 0.67)")
    add_number(b, "--min-clip-s", lo=0.0, hi=60.0, default=None,
               help="minimum time between nodes of a take, seconds (default 0.5)")
    add_number(b, "--exclude-s", lo=0.0, hi=600.0, default=None,
               help="no transitions within a take closer than this, seconds (default 2)")
    add_number(b, "--threshold-quantile", lo=0.0, hi=1.0, lo_open=True, default=None,
               help="quantile of nearest-neighbour distances used as threshold (default 0.75)")
    add_build_options(b)
    b.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    b.set_defaults(func=cmd_build)

    i = gsub.add_parser("info", help="describe a graph file")
    i.add_argument("graph", metavar="GRAPH")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_info)

    w = gsub.add_parser("walk", help="write a seeded random walk of a graph as BVH")
    w.add_argument("graph", metavar="GRAPH")
    add_number(w, "--seconds", lo=0.0, hi=MAX_WALK_S, lo_open=True, required=True,
               help="length of the walk in seconds (written chunk by chunk)")
    add_seed(w, "seed of the walk")
    w.add_argument("--out", required=True, metavar="OUT.bvh")
    w.add_argument("--json", action="store_true")
    w.set_defaults(func=cmd_walk)


def add_build_options(p: argparse.ArgumentParser) -> None:
    """The options of how a graph is built (``graph build`` and ``train``): ``--exact``,
    ``--workers N``, ``--scheduler ADDRESS``."""
    p.add_argument("--exact", action="store_true",
                   help="score every pair of frames (the default only below 150,000 frames, "
                        "where it is faster; above, the candidate search finds the same "
                        "transitions in O(F log F))")
    g = p.add_mutually_exclusive_group()
    add_number(g, "--workers", kind=int, lo=1, hi=1024, default=None,
               help="run the distance tasks on a local Dask cluster of this many worker "
                    "processes (needs kinesics[dask]); the graph is the same")
    g.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run the distance tasks on an existing Dask cluster, e.g. "
                        "tcp://host:8786 (needs kinesics[dask]); the graph is the same")


def engine_from_args(args: argparse.Namespace):
    """The engine context of ``--workers`` / ``--scheduler`` (in process without them)."""
    from kinesics.graph.engine import open_engine

    return open_engine(workers=args.workers, scheduler=args.scheduler, progress=progress)


def _usage(p: argparse.ArgumentParser) -> int:
    p.print_help()
    return 2


def _print(summary: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary))
        return
    for k, v in summary.items():
        if isinstance(v, float):
            v = f"{v:.6g}"
        print(f"{k}: {v}")


def cmd_build(args: argparse.Namespace) -> int:
    """``kinesics graph build``."""
    from kinesics.graph import GraphConfig, build_graph
    from kinesics.motion.bvh import read_bvh

    check_outputs(args.out)
    t0 = time.perf_counter()
    opts = {"blend_s": args.blend_s, "min_clip_s": args.min_clip_s,
            "exclude_s": args.exclude_s, "threshold_quantile": args.threshold_quantile}
    opts = {k: v for k, v in opts.items() if v is not None}
    if args.exact:
        opts["search"] = "exact"
    d = GraphConfig()
    # options that other settings must follow: keep the defaults consistent with them
    if "threshold_quantile" in opts and d.coverage_quantile is not None:
        opts["coverage_quantile"] = max(d.coverage_quantile, opts["threshold_quantile"])
    if "min_clip_s" in opts:
        opts["max_clip_s"] = max(d.max_clip_s, opts["min_clip_s"])
    config = GraphConfig(**opts)
    motions = []
    for n, path in enumerate(args.inputs, 1):
        if len(args.inputs) > 3:
            progress(f"reading {n}/{len(args.inputs)}: {path}")
        motions.append(read_bvh(path))
    names = [Path(p).stem for p in args.inputs]
    if len(set(names)) != len(names):
        names = [str(p) for p in args.inputs]
    with engine_from_args(args) as engine:
        graph = build_graph(motions, names=names, config=config, progress=progress,
                            engine=engine)
    graph.save(args.out)
    summary = {k: graph.stats[k] for k in _SUMMARY if k in graph.stats}
    summary["seconds"] = time.perf_counter() - t0
    summary["out"] = str(args.out)
    _print(summary, args.json)
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    """``kinesics graph info``."""
    from kinesics.graph import MotionGraph
    from kinesics.graph.graph import CONTINUATION, TRANSITION

    g = MotionGraph.load(args.graph)
    summary = {"file": str(args.graph), "fps": g.fps, "joints": g.skeleton.n_joints,
               "take_names": list(g.take_names)}
    summary.update(g.stats)
    summary["nodes"] = g.n_nodes
    summary["continuation_edges"] = int((g.edge_kind == CONTINUATION).sum())
    summary["transition_edges"] = int((g.edge_kind == TRANSITION).sum())
    _print(summary, args.json)
    return 0


def cmd_walk(args: argparse.Namespace) -> int:
    """``kinesics graph walk``."""
    import numpy as np

    from kinesics.graph import MotionGraph, iter_walk
    from kinesics.motion import Motion
    from kinesics.motion.bvh import BVHWriter

    check_outputs(args.out)
    g = MotionGraph.load(args.graph)
    n = max(1, int(round(args.seconds * g.fps)))
    with BVHWriter(args.out, g.skeleton, n, g.fps) as w:
        ts, rs, held = [], [], 0
        for t, r, _ in iter_walk(g, n, seed=args.seed):
            ts.append(t)
            rs.append(r)
            held += t.shape[0]
            if held >= 4096 or w.written + held == n:  # write in chunks of ~4096 frames
                w.write(Motion(g.skeleton, np.concatenate(ts), np.concatenate(rs), g.fps))
                ts, rs, held = [], [], 0
    _print({"out": str(args.out), "frames": n, "seconds": n / g.fps, "seed": args.seed},
           args.json)
    return 0
