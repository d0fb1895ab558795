"""Benchmark of the quantization step: motion codes and MI threshold search on ~60k frames.

Run: ``.venv/bin/python benchmarks/bench_quantize.py [--frames 60000] [--shifts 100]``

Motion: the shared ReActIdle takes (``../shared/data/motion/reactidle``), concatenated up to
``--frames`` frames (synthetic smooth motion of 19 joints when the data is absent). Audio
features: five smoothed random dimensions (no paired audio exists for that motion; the search
cost does not depend on what the values mean). Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def load_motions(n_frames: int):
    from kinesics.motion import Motion, quat
    from kinesics.motion.bvh import read_bvh
    from tests.conftest import reactidle_files

    files = reactidle_files()
    motions, total = [], 0
    for f in files:
        m = read_bvh(f)
        take = m[: n_frames - total]
        motions.append(take)
        total += take.n_frames
        if total >= n_frames:
            break
    if motions:
        return motions, f"ReActIdle, {len(motions)} takes"
    from tests.learn.test_codes import skeleton, wobble  # synthetic fallback

    sk = skeleton()
    m = wobble(n_frames, seed=0, sk=sk, fps=24.0)
    _ = Motion, quat
    return [m], "synthetic (shared data absent)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60000)
    ap.add_argument("--shifts", type=int, default=100)
    ap.add_argument("--codes", type=int, default=100)
    args = ap.parse_args()

    from kinesics.learn import MIQuantizer, MotionCodes, best_threshold, motion_features
    from kinesics.learn.quantize import _SortedValues

    t0 = time.perf_counter()
    motions, what = load_motions(args.frames)
    T = sum(m.n_frames for m in motions)
    print(f"motion: {what}, {T} frames, {motions[0].n_joints} joints "
          f"(read in {time.perf_counter() - t0:.2f} s)")

    t0 = time.perf_counter()
    for m in motions:
        motion_features(m)
    print(f"features (FK + heading alignment + velocities): {time.perf_counter() - t0:.2f} s")
    for alg in ("kmeans", "minibatch"):
        t0 = time.perf_counter()
        mc = MotionCodes(n_codes=args.codes, algorithm=alg, seed=0).fit(motions)
        dt = time.perf_counter() - t0
        print(f"MotionCodes.fit ({alg}, {args.codes} codes, n_init={mc.n_init}): {dt:.2f} s, "
              f"{mc.n_components_} PCA components, {np.unique(mc.labels_).size} codes used, "
              f"velocity time constant {mc.velocity_time_s_:.3f} s")
        if alg == "kmeans":
            codes = mc.labels_
    t0 = time.perf_counter()
    mc.transform(motions[0])
    print(f"MotionCodes.transform of {motions[0].n_frames} frames: "
          f"{time.perf_counter() - t0:.3f} s")

    rng = np.random.default_rng(0)
    kernel = np.ones(24) / 24
    X = np.stack([np.convolve(rng.normal(size=T + 23), kernel, mode="valid")
                  for _ in range(5)], axis=1)
    X[:, 4] = np.round(X[:, 4] * 10) / 10  # a dimension with many ties
    names = ("pitch_mean", "pitch_var", "intensity_mean", "intensity_var", "voiced_share")

    reps = 20
    t0 = time.perf_counter()
    for _ in range(reps):
        best_threshold(X[:, 0], codes, args.codes)
    print(f"best_threshold (sort + search), T={T}, K={args.codes}: "
          f"{(time.perf_counter() - t0) / reps * 1e3:.1f} ms")
    sv = _SortedValues(X[:, 0])
    for n_cuts in (1, 2):
        t0 = time.perf_counter()
        for _ in range(reps):
            sv.search(codes, args.codes, n_cuts)
        print(f"search only (values pre-sorted, as in each chance shift), {n_cuts + 1} levels: "
              f"{(time.perf_counter() - t0) / reps * 1e3:.1f} ms")
    for levels in (2, 3):
        t0 = time.perf_counter()
        q = MIQuantizer(n_levels=levels, n_shifts=args.shifts, min_shift_frames=48, seed=0)
        q.fit(X, codes, names, n_codes=args.codes)
        print(f"MIQuantizer.fit, 5 dims, {levels} levels, {args.shifts} shifts: "
              f"{time.perf_counter() - t0:.2f} s (selected {', '.join(q.selected_names_)})")


if __name__ == "__main__":
    main()
