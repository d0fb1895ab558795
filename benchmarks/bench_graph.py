"""Motion-graph build speed/memory at ~5k, ~20k and all frames of the shared ReActIdle clips,
the graph of one person's clips (``--person``, at ``--fps``), their coverage, and the quality of
a 10-minute seeded walk of the full graph and of the person's graph.

Each graph is built in a fresh subprocess so that its peak RSS (``ru_maxrss``) is its own.

Usage::

    .venv/bin/python benchmarks/bench_graph.py [--sizes 5000 20000 0] [--walk-s 600] [--seed 0]
        [--person 007] [--fps 30]

(size 0 = all frames; ``--person ''`` skips the person's graph). Bars (issue 2): full build
<= 60 s wall, peak RSS <= 4 GB; in the walk a transition at least every 10 s on average,
largest per-frame joint rotation change at transitions <= 99.9th percentile of the source's,
root speed <= the source's maximum. Coverage: every take >= 95% of its frames playable (on a
continuation edge), or the graph's ``takes_uncovered`` says why not; clips between decisions
(mean, 90th percentile) as short as the data allows.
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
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
        cmd = [sys.executable, __file__, *which, "--walk-s", str(walk), "--seed", str(args.seed)]
        r = json.loads(subprocess.run(cmd, check=True, capture_output=True,
                                      text=True).stdout.strip().splitlines()[-1])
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
