"""Listener sessions under load: a 2-hour soak, 50 sessions on one runtime, Praat and threads.

Usage::

    .venv/bin/python benchmarks/bench_session.py [--hours 2] [--sessions 50]

1. **Soak**: one :class:`~kinesics.runtime.ListenerSession` fed ``--hours`` of audio in 100 ms
   blocks (60 s of synthetic speech, looped, with a little noise so no two blocks are alike).
   Prints the resident memory (RSS, from /proc) every 10 minutes of audio, its growth from the
   first 10 minutes to the end (bar: < 20 MB) and the cost per block.
2. **Many sessions**: ``--sessions`` sessions sharing one compiled
   :class:`~kinesics.runtime.RuntimeModel`, each fed 60 s of audio in 100 ms blocks,
   interleaved as a server would; memory per session and cost per block.
3. **Praat and the GIL**: the same Praat pitch analyses on one thread and split over two. A
   speed-up near 2 would mean parselmouth releases the GIL; at or below 1 it does not (then
   threads do not run feature extraction in parallel, and a server spreads sessions over
   processes).

The model: the built-in 'interest' scenario (3 takes of 30 s), trained here.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np


def rss_mb() -> float:
    """Current resident set size (not the peak), MB."""
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    import os

    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def model_runtime(out: Path):
    from kinesics.capture import load_capture
    from kinesics.model import ListenerModel
    from kinesics.synth.scripted import builtin_scenario

    cap = builtin_scenario("interest", out / "cap", seed=3, n_takes=3, seconds=30.0,
                           overwrite=True)
    return ListenerModel().fit(load_capture(cap)).compile()


def speech_loop(seconds: float = 60.0):
    from kinesics.synth.speech import synthesize_script

    sp = synthesize_script([("varied", seconds / 2), ("monotonous", seconds / 2)], seed=5)
    return np.asarray(sp.samples, dtype=float), float(sp.sample_rate)


def soak(runtime, hours: float) -> None:
    from kinesics.runtime import ListenerSession

    x, sr = speech_loop()
    block = int(0.1 * sr)
    rng = np.random.default_rng(0)
    s = ListenerSession(runtime, "value", seed=0, sample_rate=sr)
    total = int(hours * 3600 * sr)
    fed, costs, marks = 0, [], []
    next_mark = 600 * sr
    t_start = time.perf_counter()
    while fed < total:
        a = fed % len(x)
        chunk = x[a:a + block]
        if len(chunk) < block:
            chunk = np.concatenate([chunk, x[:block - len(chunk)]])
        chunk = chunk + 1e-4 * rng.standard_normal(block)
        t0 = time.perf_counter()
        s.push_audio(chunk)
        costs.append(time.perf_counter() - t0)
        fed += block
        if fed >= next_mark:
            marks.append((fed / sr / 60, rss_mb()))
            next_mark += 600 * sr
    wall = time.perf_counter() - t_start
    c = np.array(costs) * 1000
    print(f"\n== soak: one session, {hours:g} h of audio in 100 ms blocks, {wall:.0f} s wall "
          f"({hours * 3600 / wall:.0f}x real time)")
    for minute, mb in marks:
        print(f"  after {minute:5.0f} min of audio: RSS {mb:7.1f} MB")
    growth = marks[-1][1] - marks[0][1]
    print(f"  RSS growth from 10 min to the end: {growth:+.1f} MB (bar < 20 MB: "
          f"{'pass' if growth < 20 else 'FAIL'})")
    print(f"  per block: median {np.median(c):.3f} ms, p99 {np.percentile(c, 99):.3f} ms, "
          f"max {c.max():.2f} ms; frames {s.current.frame} = frames_for(samples) "
          f"{s.frames_for(fed)}; decisions {s.n_decisions}")


def many(runtime, n: int) -> None:
    from kinesics.runtime import ListenerSession

    x, sr = speech_loop()
    block = int(0.1 * sr)
    before = rss_mb()
    sessions = [ListenerSession(runtime, "value", seed=k, sample_rate=sr) for k in range(n)]
    costs = []
    t0 = time.perf_counter()
    for a in range(0, len(x), block):
        for s in sessions:
            t1 = time.perf_counter()
            s.push_audio(x[a:a + block])
            costs.append(time.perf_counter() - t1)
    wall = time.perf_counter() - t0
    after = rss_mb()
    c = np.array(costs) * 1000
    audio_s = len(x) / sr
    print(f"\n== {n} sessions on one RuntimeModel, {audio_s:.0f} s of audio each, 100 ms blocks "
          "interleaved")
    print(f"  RSS {before:.0f} -> {after:.0f} MB: {(after - before) / n * 1024:.0f} kB per "
          "session")
    print(f"  per block: median {np.median(c):.3f} ms, p99 {np.percentile(c, 99):.3f} ms; all "
          f"sessions together {n * audio_s / wall:.0f}x real time on one thread "
          f"(real time holds for about {n * audio_s / wall:.0f} sessions per core)")


def praat_threads(calls: int = 400) -> None:
    import parselmouth

    rng = np.random.default_rng(0)
    sr = 16000
    t = np.arange(int(0.45 * sr)) / sr
    x = 0.3 * np.sin(2 * np.pi * 140 * t * (1 + 0.1 * np.sin(2 * np.pi * 3 * t)))
    snd = parselmouth.Sound(x + 0.01 * rng.standard_normal(t.size), sampling_frequency=sr)

    def work(k, out):
        for _ in range(k):
            p = snd.to_pitch_ac(time_step=0.01, pitch_floor=75, pitch_ceiling=600)
        out.append(np.asarray(p.selected_array["frequency"]))

    one: list = []
    t0 = time.perf_counter()
    work(calls, one)
    t_one = time.perf_counter() - t0
    two: list = []
    threads = [threading.Thread(target=work, args=(calls // 2, two)) for _ in range(2)]
    t0 = time.perf_counter()
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    t_two = time.perf_counter() - t0
    same = all(np.array_equal(one[0], r) for r in two)
    print(f"\n== Praat pitch analysis (0.45 s segments), {calls} calls")
    print(f"  one thread {t_one:.3f} s ({t_one / calls * 1000:.2f} ms per call); two threads "
          f"{t_two:.3f} s: speed-up {t_one / t_two:.2f}x; values identical: {same}")
    print("  parselmouth " + ("releases" if t_one / t_two > 1.5 else "does NOT release")
          + " the GIL during a Praat call" + ("" if t_one / t_two > 1.5 else
                                               ": threads do not parallelise feature "
                                               "extraction; use processes"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--sessions", type=int, default=50)
    args = ap.parse_args(argv)
    out = Path(tempfile.mkdtemp(prefix="bench_session."))
    praat_threads()
    runtime = model_runtime(out)
    print(f"\nmodel: {runtime.describe()['nodes']} nodes, {runtime.describe()['edges']} edges, "
          f"{runtime.n_combinations} feature combinations; RSS {rss_mb():.0f} MB")
    many(runtime, args.sessions)
    soak(runtime, args.hours)
    return 0


if __name__ == "__main__":
    sys.exit(main())
