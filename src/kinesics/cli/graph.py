"""Commands on motion graphs: ``kinesics graph build | info | walk``."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from kinesics.cli import progress
from kinesics.errors import KinesicsError

_SUMMARY = ("frames", "takes", "nodes", "continuation_edges", "transition_edges", "share_kept",
            "seconds", "threshold", "threshold_within_take", "max_offset_difference",
            "blend_frames")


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
    b.add_argument("--blend-s", type=float, default=None, help="blend length in seconds")
    b.add_argument("--min-clip-s", type=float, default=None,
                   help="minimum time between nodes of a take")
    b.add_argument("--exclude-s", type=float, default=None,
                   help="no transitions within a take closer than this")
    b.add_argument("--threshold-quantile", type=float, default=None,
                   help="quantile of nearest-neighbour distances used as threshold")
    b.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    b.set_defaults(func=cmd_build)

    i = gsub.add_parser("info", help="describe a graph file")
    i.add_argument("graph", metavar="GRAPH")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_info)

    w = gsub.add_parser("walk", help="write a seeded random walk of a graph as BVH")
    w.add_argument("graph", metavar="GRAPH")
    w.add_argument("--seconds", type=float, required=True)
    w.add_argument("--seed", type=int, default=0)
    w.add_argument("--out", required=True, metavar="OUT.bvh")
    w.add_argument("--json", action="store_true")
    w.set_defaults(func=cmd_walk)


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

    t0 = time.perf_counter()
    opts = {"blend_s": args.blend_s, "min_clip_s": args.min_clip_s,
            "exclude_s": args.exclude_s, "threshold_quantile": args.threshold_quantile}
    config = GraphConfig(**{k: v for k, v in opts.items() if v is not None})
    motions = []
    for n, path in enumerate(args.inputs, 1):
        if len(args.inputs) > 3:
            progress(f"reading {n}/{len(args.inputs)}: {path}")
        motions.append(read_bvh(path))
    names = [Path(p).stem for p in args.inputs]
    if len(set(names)) != len(names):
        names = [str(p) for p in args.inputs]
    graph = build_graph(motions, names=names, config=config, progress=progress)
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
    from kinesics.graph import MotionGraph, random_walk
    from kinesics.motion.bvh import write_bvh

    if not args.seconds > 0:
        raise KinesicsError(f"--seconds must be positive, got {args.seconds}")
    g = MotionGraph.load(args.graph)
    n = max(1, int(round(args.seconds * g.fps)))
    m = random_walk(g, n, seed=args.seed)
    write_bvh(m, args.out)
    _print({"out": str(args.out), "frames": m.n_frames, "seconds": m.duration_s,
            "seed": args.seed}, args.json)
    return 0
