"""Motion-graph build speed/memory at ~5k, ~20k and all frames of the shared ReActIdle clips,
and the quality of a 10-minute seeded walk of the full graph.

Each size is built in a fresh subprocess so that its peak RSS (``ru_maxrss``) is its own.

Usage::

    .venv/bin/python benchmarks/bench_graph.py [--sizes 5000 20000 0] [--walk-s 600] [--seed 0]

(size 0 = all frames). Bars (issue 2): full build <= 60 s wall, peak RSS <= 4 GB; in the walk a
transition at least every 10 s on average, largest per-frame joint rotation change at
transitions <= 99.9th percentile of the source's, root speed <= the source's maximum.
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


def _takes(n_frames: int):
    from kinesics.motion.bvh import read_bvh
    from tests.conftest import reactidle_files

    files = reactidle_files()
    if not files:
        sys.exit("shared ReActIdle data not found (see tests/conftest.py)")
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


def run_one(n_frames: int, walk_s: float, seed: int) -> dict:
    """Build (and optionally walk) in this process; returns the figures."""
    from kinesics.graph import build_graph, random_walk_edges
    from kinesics.graph.quality import walk_quality

    motions, names = _takes(n_frames)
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
    }
    if walk_s > 0:
        n = int(round(walk_s * g.fps))
        t0 = time.perf_counter()
        walk, edges, starts = random_walk_edges(g, n, seed=seed)
        dt = time.perf_counter() - t0
        out["walk_us_per_frame"] = 1e6 * dt / n
        out.update(walk_quality(g, walk, edges, starts, sources=motions))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[5000, 20000, 0],
                    help="frame counts to build (0 = all)")
    ap.add_argument("--walk-s", type=float, default=600.0, help="walk length on the full graph")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one is not None:
        print(json.dumps(run_one(args.one, args.walk_s, args.seed)))
        return 0
    results = []
    for pos, n in enumerate(args.sizes):
        walk = args.walk_s if pos == len(args.sizes) - 1 else 0.0
        cmd = [sys.executable, __file__, "--one", str(n), "--walk-s", str(walk),
               "--seed", str(args.seed)]
        r = json.loads(subprocess.run(cmd, check=True, capture_output=True,
                                      text=True).stdout.strip().splitlines()[-1])
        results.append(r)
        print(f"{r['frames']:>6} frames {r['takes']:>2} takes: build {r['build_s']:6.1f} s, "
              f"peak RSS {r['peak_rss_mb']:7.0f} MB, {r['nodes']} nodes "
              f"({100 * r['share_kept']:.0f}% kept, {r['takes_in_graph']} takes), "
              f"{r['continuation_edges']} continuation + {r['transition_edges']} transition "
              f"edges, {r['local_minima']} minima", flush=True)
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
