"""Benchmark of the prosody features: batch speed (x real time) and streaming cost per block.

Run: ``.venv/bin/python benchmarks/bench_audio.py [--repeats 3] [--hop 0.5] [--block 0.1]
[--long-min 10]``

Targets (issue 3): batch >= 200x real time on the shared speech (the paper bank), >= 150x with
the rich bank (``ProsodyConfig(bank="rich")``); streaming 100 ms blocks cost <= 2 ms median and
<= 10 ms at p99. Timings are wall-clock (perf_counter) and process CPU time (less sensitive to
other processes on a shared machine); the best of ``--repeats`` runs per file is kept for the
batch figures, the two banks measured alternately on each file so that both see the same load.
A last line streams ``--long-min`` minutes of speech through a rich extractor and reports what
it keeps (bounded by the look-back, however long the stream).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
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
    feature_names,
    read_audio,
)

SPEECH = Path(os.environ.get("KINESICS_SHARED_DATA", ROOT.parent / "shared" / "data")) / "speech"


def bench_batch(files: list[Path], cfgs: dict[str, ProsodyConfig], repeats: int,
                fps: float) -> None:
    print(f"batch extract_features at {fps:g} fps, best of {repeats} (x real time), per bank")
    head = "".join(f" {b + ' wall_x':>12s} {b + ' cpu_x':>11s}" for b in cfgs)
    print(f"  {'file':42s} {'sr':>6s} {'dur_s':>7s}{head}")
    tot_dur = 0.0
    tot = {b: [0.0, 0.0] for b in cfgs}
    by_folder: dict[str, dict[str, list[float]]] = {}
    for f in files:
        audio = read_audio(f)
        times = {b: ([], []) for b in cfgs}
        for _ in range(repeats):
            for b, cfg in cfgs.items():
                t0, c0 = time.perf_counter(), time.process_time()
                extract_features(audio, fps, cfg)
                times[b][0].append(time.perf_counter() - t0)
                times[b][1].append(time.process_time() - c0)
        tot_dur += audio.duration_s
        acc = by_folder.setdefault(f.parent.name, {"": [0.0]} | {b: [0.0, 0.0] for b in cfgs})
        acc[""][0] += audio.duration_s
        row = ""
        for b, (wall, cpu) in times.items():
            w, c = min(wall), min(cpu)
            tot[b][0] += w
            tot[b][1] += c
            acc[b][0] += w
            acc[b][1] += c
            row += f" {audio.duration_s / w:12.0f} {audio.duration_s / max(c, 1e-9):11.0f}"
        if f.parent.name in ("beat", "zeggs") or len(files) < 20:
            print(f"  {f.parent.name + '/' + f.name:42s} {audio.sample_rate:6.0f} "
                  f"{audio.duration_s:7.2f}{row}")

    def ratios(d: float, acc: dict[str, list[float]]) -> str:
        return "".join(f" {d / acc[b][0]:12.0f} {d / max(acc[b][1], 1e-9):11.0f}" for b in cfgs)

    for folder, acc in by_folder.items():
        print(f"  {folder + '/ (all files)':42s} {'':6s} {acc[''][0]:7.2f}"
              f"{ratios(acc[''][0], acc)}")
    print(f"  {'OVERALL':42s} {'':6s} {tot_dur:7.2f}{ratios(tot_dur, tot)}"
          "   (target >= 200 paper, >= 150 rich)")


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
    label = f"[{cfg.bank}] {label}"
    print(f"  {label:42s} blocks {len(ms):5d}  median {np.median(ms):6.3f} ms  "
          f"p99 {np.percentile(ms, 99):6.3f} ms  max {ms.max():6.2f} ms  mean {ms.mean():6.3f} ms"
          f"  frames {frames}  latency {lat[0]:.3f}-{lat[1]:.3f} s")


def bench_long_stream(audio: Audio, minutes: float, cfg: ProsodyConfig, block_s: float,
                      fps: float) -> None:
    """Stream ``minutes`` of ``audio`` (looped) and report what the extractor keeps."""
    n = max(1, int(round(block_s * audio.sample_rate)))
    total = int(minutes * 60 * audio.sample_rate)
    ex = StreamingExtractor(audio.sample_rate, fps, cfg)
    x = audio.samples
    kept_cols = kept_cap = kept_samples = 0
    costs = []
    done = 0
    while done < total:
        i = done % len(x)
        block = x[i:i + min(n, total - done)]
        t0 = time.perf_counter()
        ex.push(block)
        costs.append(time.perf_counter() - t0)
        done += len(block)
        seg = ex._seg  # private: memory figures only
        kept_cols = max(kept_cols, seg.sums.shape[1])
        kept_cap = max(kept_cap, seg._buf.shape[1])
        kept_samples = max(kept_samples, len(ex._buf))
    ms = np.array(costs) * 1e3
    lat = describe_latency(audio.sample_rate, cfg)
    print(f"  [{cfg.bank}] {minutes:g} min stream: kept at most {kept_cols} sum columns "
          f"(buffer {kept_cap} x {seg._buf.shape[0]} rows, "
          f"{kept_cap * seg._buf.shape[0] * 8 / 1e6:.2f} MB; statistics reach back "
          f"{lat['memory_s']:.1f} s) and {kept_samples} samples; median {np.median(ms):.3f} ms, "
          f"p99 {np.percentile(ms, 99):.3f} ms per block")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--hop", type=float, default=None, help="ProsodyConfig.hop_s")
    ap.add_argument("--block", type=float, default=0.1, help="streaming block length (s)")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--long-min", type=float, default=10.0,
                    help="minutes of the long rich stream (0: skip)")
    args = ap.parse_args()
    cfg = ProsodyConfig() if args.hop is None else ProsodyConfig(hop_s=args.hop)
    rich = replace(cfg, bank="rich")
    cfgs = {"paper": cfg, "rich": rich}
    files = sorted(SPEECH.glob("*/*.wav"))
    if not files:
        print(f"no shared speech under {SPEECH}; nothing to measure")
        return 1
    lat = describe_latency(16000.0, cfg)
    print(f"config: hop {cfg.hop_s} s, context {cfg.context_s} s, window {cfg.window_s} s, "
          f"time step {cfg.time_step_s} s; latency at 16 kHz {lat['latency_min_s']:.3f}-"
          f"{lat['latency_max_s']:.3f} s; load average {os.getloadavg()[0]:.2f} on "
          f"{os.cpu_count()} cores")
    print(f"rich bank: {len(feature_names(rich))} columns")
    bench_batch(files, cfgs, args.repeats, args.fps)
    print(f"streaming push() cost per {args.block * 1e3:.0f} ms block (target median <= 2 ms, "
          "p99 <= 10 ms)")
    beat = [f for f in files if f.parent.name == "beat"] or files[:1]
    a = read_audio(beat[0])
    from scipy.signal import resample_poly

    for c in cfgs.values():
        bench_stream(a, f"{beat[0].name} ({a.sample_rate:.0f} Hz)", c, args.block, args.fps)
        if a.sample_rate == 16000:
            a48 = Audio(np.clip(resample_poly(a.samples, 3, 1), -1, 1), 48000.0)
            bench_stream(a48, f"{beat[0].name} resampled to 48 kHz", c, args.block, args.fps)
        rav = [f for f in files if f.parent.name == "ravdess"]
        if rav:
            r = read_audio(rav[0])
            long = Audio(np.concatenate([read_audio(f).samples for f in rav]), r.sample_rate)
            bench_stream(long, "ravdess/ all files joined (48 kHz)", c, args.block, args.fps)
    if args.long_min > 0:
        bench_long_stream(a, args.long_min, rich, args.block, args.fps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
