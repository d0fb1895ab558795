"""Benchmark of the prosody features: batch speed (x real time) and streaming cost per block.

Run: ``.venv/bin/python benchmarks/bench_audio.py [--repeats 3] [--hop 0.5] [--block 0.1]
[--long-min 10] [--features-min 1 60] [--features-only] [--src DIR] [--model M]``

``kinesics features`` against plain Praat (issue 19): the shared 16 kHz speech (beat, zeggs,
emodb) is joined and looped to each of ``--features-min`` minutes in a temporary WAV (16-bit,
deleted afterwards); then, alternately, ``--repeats`` times each: (a) a child process reads
it and runs one ``to_pitch_ac`` and one ``to_intensity`` on the whole file (the time of those
two calls), (b) ``python -m kinesics features F.wav --out F.csv`` in a child process (its whole
wall time, start-up and CSV included; CPU time and peak RSS from ``wait4``). The best of each
and their ratio are printed (bar: <= 3x at 60 minutes, memory flat in the length). The live
cost of one session is the streaming extractor's process CPU time per second of audio in
100 ms blocks; with ``--model M``, also with only the feature columns that model reads (a live
session whose client asks for no raw features) beside every column of its own settings.
``--src`` measures another checkout's ``src`` (e.g. the previous version).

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
import math
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SRC = Path(sys.argv[sys.argv.index("--src") + 1]).resolve() if "--src" in sys.argv[:-1] \
    else ROOT / "src"
sys.path.insert(0, str(SRC))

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


# Children report their own peak RSS: VmHWM of /proc/self/status at exit (ru_maxrss would
# include the benchmark's own memory, inherited across fork and exec).
HWM = """
import atexit, sys
def _hwm():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM"):
            sys.stderr.write("VmHWM " + line.split()[1] + "\\n")
atexit.register(_hwm)
"""
PLAIN_PRAAT = HWM + """
import json, sys, time
import parselmouth, soundfile as sf
x, sr = sf.read(sys.argv[1], dtype="float64")
snd = parselmouth.Sound(x, sampling_frequency=sr)
t0, c0 = time.perf_counter(), time.process_time()
snd.to_pitch_ac(time_step=0.01, pitch_floor=75.0, pitch_ceiling=600.0)
snd.to_intensity(minimum_pitch=75.0, time_step=0.01)
print(json.dumps({"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0}))
"""


KINESICS = HWM + """
import runpy, sys
sys.argv = ["kinesics", *sys.argv[1:]]
runpy.run_module("kinesics", run_name="__main__")
"""


def _child(code: str, args: list[str]) -> tuple[float, float, float, str]:
    """Run ``python -c code *args``; its wall time, CPU time (user + system, all threads),
    peak RSS (MB) and standard output."""
    import subprocess
    import tempfile

    env = dict(os.environ, PYTHONPATH=str(SRC))
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE,
                                stderr=err, env=env)
        out = proc.stdout.read().decode()
        _, status, ru = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        err.seek(0)
        log = err.read().decode(errors="replace")
    code_ = os.waitstatus_to_exitcode(status)
    if code_ != 0:
        raise SystemExit(f"{args[:3]} failed with exit code {code_}: {log[-500:]}")
    hwm = [float(line.split()[1]) for line in log.splitlines() if line.startswith("VmHWM ")]
    return wall, ru.ru_utime + ru.ru_stime, (hwm[-1] / 1024.0 if hwm else math.nan), out


def speech_wav(minutes: float, folder: Path) -> Path:
    """The shared 16 kHz speech joined and looped to ``minutes``, as a 16-bit WAV."""
    import soundfile as sf

    parts = []
    for name in ("beat", "zeggs", "emodb"):
        for f in sorted((SPEECH / name).glob("*.wav")):
            x, sr = sf.read(str(f), dtype="float64", always_2d=True)
            if sr == 16000:
                parts.append(x.mean(axis=1))
    one = np.concatenate(parts)
    n = int(round(minutes * 60 * 16000))
    path = folder / f"speech_{minutes:g}min.wav"
    with sf.SoundFile(str(path), "w", 16000, 1, subtype="PCM_16") as fh:  # in blocks
        for a in range(0, n, len(one)):
            fh.write(one[:min(len(one), n - a)])
    return path


def bench_features(minutes_list: list[float], repeats: int) -> None:
    import json
    import shutil
    import tempfile

    print(f"kinesics features vs plain Praat (one to_pitch_ac + one to_intensity on the whole "
          f"file), best of {repeats}, alternating; src {SRC}")
    print(f"  {'audio':>8s} {'plain wall':>11s} {'cpu':>7s} {'features wall':>14s} "
          f"{'cpu':>7s} {'(command)':>10s} {'peak RSS':>9s} {'ratio wall':>11s} {'cpu':>6s}")
    tmp = Path(tempfile.mkdtemp(prefix="kinesics-bench-audio-"))
    try:
        for minutes in minutes_list:
            wav = speech_wav(minutes, tmp)
            plain, feat = [], []
            for _ in range(repeats):
                w, c, _, out = _child(PLAIN_PRAAT, [str(wav)])
                inner = json.loads(out)
                plain.append((inner["wall"], inner["cpu"]))
                w, c, rss, out = _child(KINESICS, ["features", str(wav), "--out",
                                                   str(tmp / "f.csv"), "--json"])
                feat.append((w, c, rss, json.loads(out.strip().splitlines()[-1])["seconds"]))
            pw, pc = min(p[0] for p in plain), min(p[1] for p in plain)
            fw, fc = min(f[0] for f in feat), min(f[1] for f in feat)
            rss, cmd = max(f[2] for f in feat), min(f[3] for f in feat)
            if minutes == minutes_list[0]:
                sw, _, srss, _ = _child(KINESICS, ["--help"])
                print(f"  (start-up alone, python -m kinesics --help: {sw:.2f} s, peak RSS "
                      f"{srss:.0f} MB)")
            print(f"  {minutes:6g} m {pw:10.2f}s {pc:6.2f}s {fw:13.2f}s {fc:6.2f}s "
                  f"{cmd:9.2f}s {rss:7.0f} MB {fw / pw:10.2f}x {fc / pc:5.2f}x"
                  + ("   (bar <= 3x)" if minutes >= 60 else ""))
            wav.unlink()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def bench_live_cost(audio: Audio, label: str, cfg: ProsodyConfig, block_s: float, fps: float,
                    repeats: int, columns=None) -> None:
    """CPU time of one streaming session per second of audio (all threads; best of
    ``repeats``); ``columns``: only those feature columns (a session whose client asks for no
    raw features)."""
    n = max(1, int(round(block_s * audio.sample_rate)))
    best = math.inf
    for _ in range(repeats):
        ex = StreamingExtractor(audio.sample_rate, fps, cfg, columns=columns)
        c0 = time.process_time()
        for i in range(0, audio.n_samples, n):
            ex.push(audio.samples[i:i + n])
        best = min(best, time.process_time() - c0)
    what = "" if columns is None else f", {len(columns)} columns"
    tag = f"[{cfg.bank}{what}]"
    print(f"  {tag:18s} {label:36s} {1e3 * best / audio.duration_s:6.2f} ms CPU per s of "
          f"audio ({block_s * 1e3:.0f} ms blocks)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--hop", type=float, default=None, help="ProsodyConfig.hop_s")
    ap.add_argument("--block", type=float, default=0.1, help="streaming block length (s)")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--long-min", type=float, default=10.0,
                    help="minutes of the long rich stream (0: skip)")
    ap.add_argument("--features-min", type=float, nargs="*", default=[1.0, 60.0],
                    help="minutes of speech for kinesics features vs plain Praat (none: skip)")
    ap.add_argument("--features-only", action="store_true",
                    help="only the features-vs-Praat lines and the live cost per session")
    ap.add_argument("--src", default=None, help="the src folder to measure (default: this one)")
    ap.add_argument("--model", default=None, metavar="MODEL",
                    help="also the live cost with only the feature columns this model reads")
    args = ap.parse_args()
    cfg = ProsodyConfig(bank="paper")
    cfg = cfg if args.hop is None else replace(cfg, hop_s=args.hop)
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
    if args.features_min:
        bench_features(args.features_min, args.repeats)
    beat = [f for f in files if f.parent.name == "beat"] or files[:1]
    a = read_audio(beat[0])
    print("live cost of one session (streaming extractor)")
    for c in cfgs.values():
        bench_live_cost(a, f"{beat[0].name} ({a.sample_rate:.0f} Hz)", c, args.block, args.fps,
                        args.repeats)
    if args.model:
        from kinesics.model import load_runtime

        rt = load_runtime(args.model)
        bench_live_cost(a, f"{beat[0].name} ({a.sample_rate:.0f} Hz)", rt.prosody, args.block,
                        rt.fps, args.repeats, columns=rt.feature_columns)
        bench_live_cost(a, f"{beat[0].name} ({a.sample_rate:.0f} Hz)", rt.prosody, args.block,
                        rt.fps, args.repeats)
    if args.features_only:
        return 0
    bench_batch(files, cfgs, args.repeats, args.fps)
    print(f"streaming push() cost per {args.block * 1e3:.0f} ms block (target median <= 2 ms, "
          "p99 <= 10 ms)")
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
