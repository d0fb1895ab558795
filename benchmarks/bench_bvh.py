"""Benchmark of BVH reading and writing on the shared ReActIdle clips, and against PyPI ``bvh``.

Run: ``.venv/bin/python benchmarks/bench_bvh.py [--repeat 3] [--bvh-file NAME]``

1. Reads all 20 shared clips with :func:`kinesics.motion.bvh.read_bvh` (file read + parse +
   conversion to quaternions) and prints total seconds, MB/s and frames/s; then formats them all
   back with :func:`format_bvh` (Euler conversion + text) and prints the same figures. The best of
   ``--repeat`` runs is reported (the machine is shared; timings are noisy).
2. Side by side on one clip with the PyPI package ``bvh`` (install it into the venv for this
   only: ``.venv/bin/pip install bvh``; it is not a kinesics dependency): its parse
   (``Bvh(text)``) plus extraction of every channel value of every frame as floats, against
   ``read_bvh`` of the same file, and the speed-up.

Skips with a message when the shared data is absent. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def best_of(repeat: int, fn):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per measurement (best is kept)")
    ap.add_argument("--bvh-file", default="003_genuine.bvh",
                    help="clip for the comparison with the 'bvh' package (default: the smallest)")
    args = ap.parse_args()

    from kinesics.motion.bvh import format_bvh, read_bvh
    from tests.conftest import DATA_SKIP, reactidle_files

    files = reactidle_files()
    if not files:
        print(f"skipped: {DATA_SKIP}")
        return 0
    size_mb = sum(f.stat().st_size for f in files) / 1e6

    t_read, motions = best_of(args.repeat, lambda: [read_bvh(f) for f in files])
    frames = sum(m.n_frames for m in motions)
    print(f"read_bvh: {len(files)} files, {frames} frames, {size_mb:.1f} MB in {t_read:.3f} s "
          f"= {size_mb / t_read:.1f} MB/s, {frames / t_read:,.0f} frames/s")

    t_fmt, texts = best_of(args.repeat, lambda: [format_bvh(m) for m in motions])
    out_mb = sum(len(t) for t in texts) / 1e6
    print(f"format_bvh: {frames} frames, {out_mb:.1f} MB of text in {t_fmt:.3f} s "
          f"= {out_mb / t_fmt:.1f} MB/s, {frames / t_fmt:,.0f} frames/s")

    try:
        import bvh as pypi_bvh
    except ImportError:
        print("comparison skipped: the PyPI package 'bvh' is not installed "
              "(.venv/bin/pip install bvh, for this benchmark only)")
        return 0
    path = next((f for f in files if f.name == args.bvh_file), files[0])
    mb = path.stat().st_size / 1e6

    timing = {}

    def with_pypi_bvh():
        t0 = time.perf_counter()
        b = pypi_bvh.Bvh(path.read_text())
        t1 = time.perf_counter()
        values = [b.frames_joint_channels(j, b.joint_channels(j)) for j in b.get_joints_names()]
        timing["parse"], timing["extract"] = t1 - t0, time.perf_counter() - t1
        return b.nframes, sum(len(v[0]) for v in values)

    t_ours, m = best_of(args.repeat, lambda: read_bvh(path))
    t_theirs, (nf, nch) = best_of(1, with_pypi_bvh)
    if nf != m.n_frames or nch != m.skeleton.n_channels:
        print(f"warning: bvh package saw {nf} frames x {nch} channels, kinesics "
              f"{m.n_frames} x {m.skeleton.n_channels}")
    print(f"one file {path.name} ({mb:.2f} MB, {m.n_frames} frames x {m.skeleton.n_channels} "
          f"channels):")
    print(f"  PyPI bvh: Bvh(text) {timing['parse']:.3f} s + all channel values as floats "
          f"{timing['extract']:.3f} s = {t_theirs:.3f} s")
    print(f"  kinesics read_bvh (parse + quaternions): {t_ours:.4f} s")
    print(f"  speed-up: {t_theirs / t_ours:.0f}x (Bvh(text) alone: "
          f"{timing['parse'] / t_ours:.0f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
