"""Benchmark of the prosody features: batch speed (x real time) and streaming cost per block.

Run: ``.venv/bin/python benchmarks/bench_audio.py [--repeats 3] [--hop 0.5] [--block 0.1]``

Targets (issue 3): batch >= 200x real time on the shared speech; streaming 100 ms blocks cost
<= 2 ms median and <= 10 ms at p99. Timings are wall-clock (perf_counter) and process CPU time
(less sensitive to other processes on a shared machine); the best of ``--repeats`` runs per
file is kept for the batch figures.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from kinesics.audio import (  # noqa: E402
    Audio,
    ProsodyConfig,
    StreamingExtractor,
    describe_latency,
    extract_features,
    read_audio,
)

SPEECH = Path(os.environ.get("KINESICS_SHARED_DATA", ROOT.parent / "shared" / "data")) / "speech"


def bench_batch(files: list[Path], cfg: ProsodyConfig, repeats: int, fps: float) -> None:
    print(f"batch extract_features at {fps:g} fps, best of {repeats} (x real time)")
    print(f"  {'file':42s} {'sr':>6s} {'dur_s':>7s} {'wall_x':>8s} {'cpu_x':>8s}")
    tot_dur = tot_wall = tot_cpu = 0.0
    by_folder: dict[str, list[float]] = {}
    for f in files:
        audio = read_audio(f)
        wall, cpu = [], []
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            extract_features(audio, fps, cfg)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        w, c = min(wall), min(cpu)
        tot_dur += audio.duration_s
        tot_wall += w
        tot_cpu += c
        acc = by_folder.setdefault(f.parent.name, [0.0, 0.0, 0.0])
        acc[0] += audio.duration_s
        acc[1] += w
        acc[2] += c
        if f.parent.name in ("beat", "zeggs") or len(files) < 20:
            print(f"  {f.parent.name + '/' + f.name:42s} {audio.sample_rate:6.0f} "
                  f"{audio.duration_s:7.2f} {audio.duration_s / w:8.0f} "
                  f"{audio.duration_s / max(c, 1e-9):8.0f}")
    for folder, (d, w, c) in by_folder.items():
        print(f"  {folder + '/ (all files)':42s} {'':6s} {d:7.2f} {d / w:8.0f} "
              f"{d / max(c, 1e-9):8.0f}")
    print(f"  {'OVERALL':42s} {'':6s} {tot_dur:7.2f} {tot_dur / tot_wall:8.0f} "
          f"{tot_dur / max(tot_cpu, 1e-9):8.0f}   (target >= 200)")


def bench_stream(audio: Audio, label: str, cfg: ProsodyConfig, block_s: float,
                 fps: float) -> None:
    n = max(1, int(round(block_s * audio.sample_rate)))
    ex = StreamingExtractor(audio.sample_rate, fps, cfg)
    x = audio.samples
    costs = []
    frames = 0
    for i in range(0, len(x), n):
        t0 = time.perf_counter()
        frames += ex.push(x[i:i + n]).n_frames
        costs.append(time.perf_counter() - t0)
    ms = np.array(costs) * 1e3
    lat = ex.latency_s
    print(f"  {label:34s} blocks {len(ms):5d}  median {np.median(ms):6.3f} ms  "
          f"p99 {np.percentile(ms, 99):6.3f} ms  max {ms.max():6.2f} ms  mean {ms.mean():6.3f} ms"
          f"  frames {frames}  latency {lat[0]:.3f}-{lat[1]:.3f} s")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--hop", type=float, default=None, help="ProsodyConfig.hop_s")
    ap.add_argument("--block", type=float, default=0.1, help="streaming block length (s)")
    ap.add_argument("--fps", type=float, default=30.0)
    args = ap.parse_args()
    cfg = ProsodyConfig() if args.hop is None else ProsodyConfig(hop_s=args.hop)
    files = sorted(SPEECH.glob("*/*.wav"))
    if not files:
        print(f"no shared speech under {SPEECH}; nothing to measure")
        return 1
    lat = describe_latency(16000.0, cfg)
    print(f"config: hop {cfg.hop_s} s, context {cfg.context_s} s, window {cfg.window_s} s, "
          f"time step {cfg.time_step_s} s; latency at 16 kHz {lat['latency_min_s']:.3f}-"
          f"{lat['latency_max_s']:.3f} s; load average {os.getloadavg()[0]:.2f} on "
          f"{os.cpu_count()} cores")
    bench_batch(files, cfg, args.repeats, args.fps)
    print(f"streaming push() cost per {args.block * 1e3:.0f} ms block (target median <= 2 ms, "
          "p99 <= 10 ms)")
    beat = [f for f in files if f.parent.name == "beat"] or files[:1]
    a = read_audio(beat[0])
    bench_stream(a, f"{beat[0].name} ({a.sample_rate:.0f} Hz)", cfg, args.block, args.fps)
    from scipy.signal import resample_poly

    if a.sample_rate == 16000:
        a48 = Audio(np.clip(resample_poly(a.samples, 3, 1), -1, 1), 48000.0)
        bench_stream(a48, f"{beat[0].name} resampled to 48 kHz", cfg, args.block, args.fps)
    rav = [f for f in files if f.parent.name == "ravdess"]
    if rav:
        r = read_audio(rav[0])
        long = Audio(np.concatenate([read_audio(f).samples for f in rav]), r.sample_rate)
        bench_stream(long, "ravdess/ all files joined (48 kHz)", cfg, args.block, args.fps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
