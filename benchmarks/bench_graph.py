"""Motion-graph build speed/memory at ~5k, ~20k and all frames of the shared ReActIdle clips,
the graph of one person's clips (``--person``, at ``--fps``), their coverage, and the quality of
a 10-minute seeded walk of the full graph and of the person's graph.

Each graph is built in a fresh subprocess so that its peak RSS (``ru_maxrss``) is its own.

Usage::

    .venv/bin/python benchmarks/bench_graph.py [--sizes 5000 20000 0] [--walk-s 600] [--seed 0]
        [--person 007] [--fps 30]

(size 0 = all frames; ``--person ''`` skips the person's graph).

    .venv/bin/python benchmarks/bench_graph.py --scale 60000 250000 1000000
        [--search exact candidates] [--workers 2]

builds augmented corpora (:mod:`benchmarks.augment`) of those sizes instead and prints build
time, peak RSS, bytes per frame, share kept and the growth exponent per search (issue 12);
``--recall`` builds all ReActIdle frames exactly and by the candidate search and prints the
share of the exact build's transitions the search finds and both walks' quality.

Bars (issue 2): full build <= 60 s wall, peak RSS <= 4 GB; in the walk a transition at least
every 10 s on average, largest per-frame joint rotation change at transitions <= 99.9th
percentile of the source's, root speed <= the source's maximum. Coverage: every take >= 95% of
its frames playable (on a continuation edge), or the graph's ``takes_uncovered`` says why not;
clips between decisions (mean, 90th percentile) as short as the data allows.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _takes(n_frames: int, person: str | None = None, fps: float | None = None):
    from kinesics.motion.bvh import read_bvh
    from tests.conftest import reactidle_files

    files = reactidle_files()
    if not files:
        sys.exit("shared ReActIdle data not found (see tests/conftest.py)")
    if person:
        files = [f for f in files if f.stem.startswith(person + "_")]
        if not files:
            sys.exit(f"no ReActIdle clips of person {person!r}")
        motions = [read_bvh(f) for f in files]
        return [m.resample(fps) if fps else m for m in motions], [f.stem for f in files]
    motions, names, total = [], [], 0
    for f in files:
        if n_frames and total >= n_frames:
            break
        m = read_bvh(f)
        if n_frames:
            m = m[: n_frames - total]
        motions.append(m)
        names.append(f.stem)
        total += m.n_frames
    return motions, names


def run_one(n_frames: int, walk_s: float, seed: int, person: str | None = None,
            fps: float | None = None) -> dict:
    """Build (and optionally walk) in this process; returns the figures."""
    from kinesics.graph import build_graph, random_walk_edges
    from kinesics.graph.quality import walk_quality

    motions, names = _takes(n_frames, person, fps)
    t0 = time.perf_counter()
    g = build_graph(motions, names=names)
    build_s = time.perf_counter() - t0
    out = {
        "frames": g.stats["frames"], "takes": g.stats["takes"], "build_s": build_s,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "nodes": g.n_nodes, "continuation_edges": g.stats["continuation_edges"],
        "transition_edges": g.stats["transition_edges"], "share_kept": g.stats["share_kept"],
        "takes_in_graph": int(len(set(g.node_take.tolist()))),
        "local_minima": g.stats["local_minima"], "threshold": g.stats["threshold"],
        "threshold_within_take": g.stats["threshold_within_take"],
        "coverage_bound": g.stats["coverage_bound"],
        "coverage_transitions": g.stats["coverage_transitions"],
        "takes_coverage": g.stats["takes_coverage"],
        "takes_uncovered": g.stats["takes_uncovered"],
        "frames_coverage": g.stats["frames_coverage"],
        "clip_s_mean": g.stats["clip_s_mean"], "clip_s_p90": g.stats["clip_s_p90"],
        "label": f"person {person} at {fps:g} fps" if person else f"{g.stats['frames']} frames",
    }
    if walk_s > 0:
        n = int(round(walk_s * g.fps))
        t0 = time.perf_counter()
        walk, edges, starts = random_walk_edges(g, n, seed=seed)
        dt = time.perf_counter() - t0
        out["walk_us_per_frame"] = 1e6 * dt / n
        out.update(walk_quality(g, walk, edges, starts, sources=motions))
    return out


def run_scale(n_frames: int, search: str, workers: int, seed: int,
              clips_per_take: int = 4) -> dict:
    """Build an augmented corpus of ``n_frames`` frames (:mod:`benchmarks.augment`, with
    ``clips_per_take`` variants joined per take) with ``search`` ("exact" / "candidates") in
    this process or on a LocalCluster of ``workers``."""
    import os

    import numpy as np

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from augment import augmented_takes, shared_clips

    from kinesics.graph import GraphConfig, build_graph
    from kinesics.graph.engine import open_engine

    load0 = os.getloadavg()
    t0 = time.perf_counter()
    clips, persons = shared_clips()
    takes, names = augmented_takes(clips, n_frames, seed, persons=persons,
                                   clips_per_take=clips_per_take)
    augment_s = time.perf_counter() - t0
    frame_bytes = sum(m.rotations.nbytes + m.translations.nbytes for m in takes)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    t0, cpu0 = time.perf_counter(), time.process_time()
    with open_engine(workers=workers or None) as engine:
        g = build_graph(takes, names=names, config=GraphConfig(search=search), engine=engine,
                        progress=_stage_printer(t0))
    build_s = time.perf_counter() - t0
    cpu_s = time.process_time() - cpu0  # this process's threads (not a cluster's workers)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    s = g.stats
    return {"frames": s["frames"], "takes": s["takes"], "search": s["search"],
            "engine": s["engine"], "augment_s": augment_s, "build_s": build_s,
            "build_cpu_s": cpu_s,
            "peak_rss_mb": rss, "rss_before_build_mb": rss0,
            "bytes_per_frame": rss * 2**20 / s["frames"],
            "frame_data_bytes_per_frame": frame_bytes / s["frames"],
            "nodes": g.n_nodes, "transition_edges": s["transition_edges"],
            "share_kept": s["share_kept"], "frames_coverage": s["frames_coverage"],
            "threshold": s["threshold"], "threshold_floor": s["threshold_floor"],
            "takes_below_half": sum(v < 0.5 for v in s["takes_coverage"].values()),
            "copy_pairs": s["copy_pairs"],
            "stage_seconds": s["stage_seconds"], "load_before": load0,
            "load_after": os.getloadavg(),
            "graph_digest": _digest(g, np)}


def _stage_printer(t0: float):
    """Progress of a long build on stderr, with the time since ``t0`` (the stages only, not
    every task)."""
    def say(msg: str) -> None:
        if "/" not in msg.split(":")[-1]:
            print(f"  [{time.perf_counter() - t0:7.1f} s] {msg}", file=sys.stderr, flush=True)
    return say


def _digest(g, np) -> str:
    """A hash of the graph's nodes and edges (identical graphs, identical digests)."""
    import hashlib

    h = hashlib.sha256()
    for a in (g.node_frame, g.edge_src, g.edge_dst, g.edge_kind):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def _in_child(*args: str) -> dict:
    """Run this script with ``args`` in a fresh process (its own peak RSS); its last line of
    output, parsed as JSON."""
    out = subprocess.run([sys.executable, __file__, *args], check=True, stdout=subprocess.PIPE,
                         text=True).stdout  # its stderr (progress) passes through
    return json.loads(out.strip().splitlines()[-1])


def scale(sizes: list[int], searches: list[str], workers: int, seed: int,
          clips_per_take: int = 4) -> list[dict]:
    """``--scale``: every size with every search, each in a fresh subprocess; prints a row per
    build and the growth exponents (log time / log frames between consecutive sizes)."""
    import math
    import os

    rows = []
    for search in searches:
        for n in sizes:
            r = _in_child("--scale-one", str(n), "--search", search, "--workers", str(workers),
                          "--seed", str(seed), "--clips-per-take", str(clips_per_take))
            rows.append(r)
            print(f"{r['frames']:>8} frames {search:>10} on {r['engine']}: build "
                  f"{r['build_s']:7.1f} s ({r['build_cpu_s']:.0f} CPU s in the process; "
                  f"augment {r['augment_s']:.0f} s), peak RSS "
                  f"{r['peak_rss_mb']:6.0f} MB ({r['bytes_per_frame']:.0f} B/frame; frame "
                  f"data {r['frame_data_bytes_per_frame']:.0f} B/frame), {r['nodes']} nodes, "
                  f"{r['transition_edges']} transitions, {100 * r['share_kept']:.1f}% of the "
                  f"nodes kept, {100 * r['frames_coverage']:.1f}% of the frames playable, "
                  f"threshold {r['threshold']:.4g} (floor {r['threshold_floor']:.4g}), "
                  f"{r['takes_below_half']} of {r['takes']} takes below 50 % playable, "
                  f"{r['copy_pairs']} copy pairs; stages "
                  f"{r['stage_seconds']}; load {r['load_before'][0]:.2f} -> "
                  f"{r['load_after'][0]:.2f}; graph {r['graph_digest']}", flush=True)
        done = [r for r in rows if r["search"] == search]
        for a, b in zip(done, done[1:], strict=False):
            k = math.log(b["build_s"] / a["build_s"]) / math.log(b["frames"] / a["frames"])
            print(f"  growth exponent {search} {a['frames']} -> {b['frames']}: {k:.2f}",
                  flush=True)
    print(f"cores {os.cpu_count()}, load average now {os.getloadavg()}", flush=True)
    return rows


def recall(walk_s: float, seed: int) -> dict:
    """``--recall``: the candidate search against the exact build on all shared ReActIdle
    frames: share of the exact build's transitions found, nodes, and a walk's quality."""
    from kinesics.graph import GraphConfig, build_graph, random_walk_edges
    from kinesics.graph.graph import TRANSITION
    from kinesics.graph.quality import walk_quality

    motions, names = _takes(0)
    out, pairs = {}, {}
    for search in ("exact", "candidates"):
        t0 = time.perf_counter()
        g = build_graph(motions, names=names, config=GraphConfig(search=search))
        t = g.edge_kind == TRANSITION
        pairs[search] = set(zip(g.node_frame[g.edge_src[t]].tolist(),
                                g.node_frame[g.edge_dst[t]].tolist(), strict=True))
        walk, edges, starts = random_walk_edges(g, int(round(walk_s * g.fps)), seed=seed)
        q = walk_quality(g, walk, edges, starts, sources=motions)
        out[search] = {"build_s": time.perf_counter() - t0, "nodes": g.n_nodes,
                       "transition_edges": g.stats["transition_edges"],
                       "frames_coverage": g.stats["frames_coverage"],
                       "copy_pairs": g.stats["copy_pairs"],
                       "stage_seconds": g.stats["stage_seconds"], **q}
    e, c = pairs["exact"], pairs["candidates"]
    out["recall"] = len(e & c) / len(e)
    out["extra"] = len(c - e) / len(e)
    for search in ("exact", "candidates"):
        r = out[search]
        print(f"{search:>10}: {r['build_s']:.1f} s, {r['nodes']} nodes, "
              f"{r['transition_edges']} transitions, "
              f"{100 * r['frames_coverage']:.1f}% of the frames playable, "
              f"{r['copy_pairs']} copy pairs; walk {r['seconds']:.0f} s: "
              f"{r['mean_s_between_transitions']:.2f} s between transitions, max rotation "
              f"change {r['max_rotation_change_at_transitions_deg']:.2f} deg (source p99.9 "
              f"{r['source_rotation_change_p999_deg']:.2f}), max root speed "
              f"{r['max_root_speed']:.3f} (source max {r['source_max_root_speed']:.3f})",
              flush=True)
    print(f"recall of the exact build's transitions {100 * out['recall']:.2f}% "
          f"(bar >= 99%), transitions not in the exact build {100 * out['extra']:.2f}%; "
          f"", flush=True)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scale", type=int, nargs="+", default=None, metavar="FRAMES",
                    help="instead: augmented corpora of these sizes (benchmarks/augment.py)")
    ap.add_argument("--search", nargs="+", default=["candidates"],
                    help="with --scale: exact and/or candidates")
    ap.add_argument("--workers", type=int, default=0,
                    help="with --scale: a LocalCluster of this many workers (0: in process)")
    ap.add_argument("--clips-per-take", type=int, default=4,
                    help="with --scale: variants joined per take (1: each its own take)")
    ap.add_argument("--scale-one", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--recall", action="store_true",
                    help="instead: candidate search vs exact build on all ReActIdle frames")
    ap.add_argument("--sizes", type=int, nargs="+", default=[5000, 20000, 0],
                    help="frame counts to build (0 = all)")
    ap.add_argument("--walk-s", type=float, default=600.0,
                    help="walk length on the full graph and on the person's")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--person", default="007",
                    help="also build this person's clips ('' to skip)")
    ap.add_argument("--fps", type=float, default=30.0, help="frame rate of the person's graph")
    ap.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--one-person", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.scale_one is not None:
        print(json.dumps(run_scale(args.scale_one, args.search[0], args.workers, args.seed,
                                   args.clips_per_take)))
        return 0
    if args.recall:
        print(json.dumps(recall(args.walk_s, args.seed)))
        return 0
    if args.scale is not None:
        print(json.dumps(scale(args.scale, args.search, args.workers, args.seed,
                               args.clips_per_take)))
        return 0
    if args.one is not None or args.one_person is not None:
        print(json.dumps(run_one(args.one or 0, args.walk_s, args.seed, args.one_person,
                                 args.fps if args.one_person else None)))
        return 0
    results = []
    runs = [(["--one", str(n)], args.walk_s if pos == len(args.sizes) - 1 else 0.0)
            for pos, n in enumerate(args.sizes)]
    if args.person:
        runs.append((["--one-person", args.person, "--fps", str(args.fps)], args.walk_s))
    for which, walk in runs:
        r = _in_child(*which, "--walk-s", str(walk), "--seed", str(args.seed))
        results.append(r)
        print(f"{r['label']:>22}, {r['takes']:>2} takes: build {r['build_s']:6.1f} s, "
              f"peak RSS {r['peak_rss_mb']:7.0f} MB, {r['nodes']} nodes "
              f"({100 * r['share_kept']:.0f}% kept, {r['takes_in_graph']} takes), "
              f"{r['continuation_edges']} continuation + {r['transition_edges']} transition "
              f"edges ({r['coverage_transitions']} from the coverage pass), "
              f"{r['local_minima']} minima", flush=True)
        cov = r["takes_coverage"]
        worst = min(cov, key=cov.get)
        print(f"  coverage: {100 * r['frames_coverage']:.1f}% of the frames playable, every "
              f"take >= {100 * cov[worst]:.1f}% ({worst}; bar >= 95%); clips between "
              f"decisions: mean {r['clip_s_mean']:.2f} s, p90 {r['clip_s_p90']:.2f} s",
              flush=True)
        if walk:
            print("  per take: " + ", ".join(f"{n} {100 * c:.1f}%" for n, c in cov.items()),
                  flush=True)
        for name, why in r["takes_uncovered"].items():
            if cov[name] < 0.95:
                print(f"  {name} below the bar: {why}", flush=True)
        if "mean_s_between_transitions" in r:
            print(f"  walk {r['seconds']:.0f} s (seed {args.seed}): "
                  f"{r['walk_us_per_frame']:.1f} us/frame; "
                  f"mean {r['mean_s_between_transitions']:.2f} s between transitions "
                  f"(bar <= 10); max rotation change at transitions "
                  f"{r['max_rotation_change_at_transitions_deg']:.2f} deg vs source p99.9 "
                  f"{r['source_rotation_change_p999_deg']:.2f} deg (bar: not larger); "
                  f"max root speed {r['max_root_speed']:.3f} vs source max "
                  f"{r['source_max_root_speed']:.3f} units/s", flush=True)
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
