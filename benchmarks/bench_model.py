"""Listener model speed: train, value iteration, session cost, generate x real time.

Usage::

    .venv/bin/python benchmarks/bench_model.py [--full] [--out DIR] [--press-model MODEL]

* paper scale: 3 takes of 60 s at 30 fps (built-in 'interest' scenario, procedural motion);
* ``--full`` (needs ../shared/data): a scripted capture layered on all 20 ReActIdle clips
  (60,533 frames, 42 min, 24 fps; synthetic speech as long as each clip).

Prints seconds per training stage, value-iteration time (fresh and a refinement warm start),
the cost of compiling the runtime model (every blend made once), a listener session's cost per
frame and per decision, generation speed in x real time (feature extraction + session + BVH
writing, through ``generate_file``), and the cost of the live path per 100 ms audio block
(``ListenerSession.push_audio``: streaming features, quantization, frames).

``--press-model MODEL`` instead times only the presses on a saved model (a ``--full`` run
saves ``reactidle-20.kin`` in ``--out``).

``--augmented N`` instead trains on a scripted capture over N augmented frames
(:mod:`benchmarks.augment`) and prints the time per training stage and the model file's size,
save and load time (issue 12).
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REACTIDLE = ROOT.parent / "shared" / "data" / "motion" / "reactidle"


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def build_paper_scale(out: Path) -> Path:
    from kinesics.synth.scripted import builtin_scenario

    return builtin_scenario("interest", out / "paper", seed=1, n_takes=3, seconds=60.0,
                            overwrite=True)


def build_full(out: Path) -> Path:
    from kinesics.motion.bvh import read_bvh
    from kinesics.synth.scripted import build_capture, scenario_script
    from kinesics.synth.speech import synthesize_script

    files = sorted(REACTIDLE.glob("*/*.bvh"))
    rng = np.random.default_rng(0)
    speech, bases = [], []
    for i, f in enumerate(files):
        m = read_bvh(f)
        bases.append(m)
        script = scenario_script("interest", m.duration_s, rng, start=i % 2)
        speech.append((f.stem, synthesize_script(script, seed=i)))
    return build_capture(out / "full", speech, rule="interest", base_motion=bases,
                         fps=bases[0].fps, seed=0, overwrite=True)


def build_augmented(out: Path, n_frames: int) -> Path:
    """A scripted capture layered on ``n_frames`` augmented ReActIdle frames
    (:mod:`benchmarks.augment`; synthetic speech as long as each take)."""
    from kinesics.synth.scripted import build_capture, scenario_script
    from kinesics.synth.speech import synthesize_script

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from augment import augmented_takes, shared_clips

    clips, persons = shared_clips()
    takes, names = augmented_takes(clips, n_frames, 0, persons=persons)
    rng = np.random.default_rng(0)
    speech = []
    for i, (m, name) in enumerate(zip(takes, names, strict=True)):
        script = scenario_script("interest", m.duration_s, rng, start=i % 2)
        speech.append((name, synthesize_script(script, seed=i)))
    return build_capture(out / f"aug{n_frames}", speech, rule="interest", base_motion=takes,
                         fps=takes[0].fps, seed=0, overwrite=True)


def press_costs(model, rng, n: int = 5) -> None:
    """Press -> new values through the motion rule (alike frames + shares + forbidden mask or
    posture spreading + re-solve to 1e-3, as the live server asks): the frames of 0.75 s of
    one take (what a reaction window rates), ``n`` presses "very bad" everywhere and ``n``
    "bad" in context (which also reaches every edge of the posture)."""
    from kinesics.model import Refinement

    t0 = time.perf_counter()
    model.prepare_refine()  # a no-op when already done
    print(f"prepare refinement (once)       {(time.perf_counter() - t0) * 1000:7.1f} ms")
    T = len(model.train_index_)
    n_f = model.value_.V0_.shape[1]
    n_seen = int(round(0.75 * model.fps_))
    for label, scope in (("very_bad", "everywhere"), ("bad", "context")):
        press_ms, share_ms, sweeps_used = [], [], []
        for _ in range(n):
            a = int(rng.integers(0, T - n_seen))
            w = np.clip(np.arange(1, n_seen + 1) / (0.5 * model.fps_), 0.05, 1.0)
            r = Refinement(label, int(rng.integers(n_f)), scope,
                           tuple(range(a, a + n_seen)), tuple(float(x) for x in w), -1)
            t0 = time.perf_counter()
            model._edge_shares(r)
            share_ms.append((time.perf_counter() - t0) * 1000)
            model.__dict__.get("_share_cache", {}).clear()
            t0 = time.perf_counter()
            sweeps_used.append(model.refine([r], tol=1e-3))
            press_ms.append((time.perf_counter() - t0) * 1000)
        print(f"press -> new values ({label:<8}) {np.median(press_ms):7.1f} ms median "
              f"[{min(press_ms):.0f}, {max(press_ms):.0f}] of {n} (alike frames "
              f"{np.median(share_ms):.0f} ms; {int(np.median(sweeps_used))} sweeps to 1e-3)")


def bench(capture_dir: Path, label: str, out: Path, train_only: bool = False) -> None:
    from kinesics.capture import load_capture
    from kinesics.model import ListenerModel, generate_file
    from kinesics.synth.speech import synthesize_script

    t0 = time.perf_counter()
    cap = load_capture(capture_dir).with_features()
    load_s = time.perf_counter() - t0
    frames = sum(t.n_frames for t in cap.takes)
    t0 = time.perf_counter()
    model = ListenerModel().fit(cap)
    train_s = time.perf_counter() - t0
    print(f"\n== {label}: {len(cap.takes)} takes, {frames} frames at {cap.takes[0].fps:g} fps "
          f"({frames / cap.takes[0].fps / 60:.1f} min)")
    print(f"load capture (BVH + features)   {load_s:7.2f} s")
    print(f"train (fit)                     {train_s:7.2f} s   "
          + ", ".join(f"{k[:-2]} {v:.2f}" for k, v in model.timings_.items()))
    print(f"train total incl. loading       {load_s + train_s:7.2f} s")
    print(f"graph                           {model.table_.n_nodes} nodes, "
          f"{model.table_.n_edges} edges, {model.quantizer_.n_combinations_} combinations")
    if train_only:
        t0 = time.perf_counter()
        path = out / f"{label}.kin"
        model.save(path)
        save_s = time.perf_counter() - t0
        from kinesics.model import ListenerModel as _M

        t0 = time.perf_counter()
        _M.load(path)
        print(f"model file                      {path.stat().st_size / 2**20:7.1f} MB, save "
              f"{save_s:.2f} s, load {time.perf_counter() - t0:.2f} s")
        print(f"peak RSS so far                 {peak_rss_mb():7.0f} MB")
        return

    model.save(out / f"{label}.kin")  # for --press-model
    print(f"model file                      {out / f'{label}.kin'}")
    vf = model.value_
    t0 = time.perf_counter()
    V, sweeps = vf.solve(vf.V0_)
    solve_s = time.perf_counter() - t0
    print(f"value iteration (cold)          {solve_s * 1000:7.1f} ms  ({sweeps} sweeps)")
    rng = np.random.default_rng(0)
    E, n_f = vf.V0_.shape
    items = [(int(rng.integers(E)), int(rng.integers(n_f)), "good") for _ in range(5)]
    t0 = time.perf_counter()
    model.prepare_refine()  # once per model (what a server does at start)
    print(f"prepare refinement (once)       {(time.perf_counter() - t0) * 1000:7.1f} ms")
    t0 = time.perf_counter()
    sweeps = model.refine(items)
    print(f"refine 5 edge labels (CSV rows, warm start, to the solve's own tolerance) "
          f"{(time.perf_counter() - t0) * 1000:7.1f} ms  ({sweeps} sweeps)")

    press_costs(model, rng)

    # runtime: compiled once (every blend clip made, vectorised); sessions are cheap
    from kinesics.runtime import ListenerSession

    t0 = time.perf_counter()
    runtime = model.compile()
    print(f"compile runtime (makes blends)  {(time.perf_counter() - t0) * 1000:7.1f} ms")
    t0 = time.perf_counter()
    for k in range(100):
        ListenerSession(runtime, "value", seed=k)
    print(f"new session                     {(time.perf_counter() - t0) * 1e4:7.1f} us")
    n = 30_000
    combos = rng.integers(0, n_f, n // 30).repeat(30)
    s1 = ListenerSession(runtime, "value", seed=0)
    t0 = time.perf_counter()
    for i in range(n):  # one frame per call: the worst case of a live driver
        s1.push_combinations(combos[i:i + 1])
    per_frame = (time.perf_counter() - t0) / n
    print(f"session, 1 frame per push       {per_frame * 1e6:7.1f} us per frame "
          f"({n / max(s1.n_decisions, 1):.1f} frames per decision)")
    s2 = ListenerSession(runtime, "value", seed=1)
    t0 = time.perf_counter()
    s2.push_combinations(combos)
    run_s = time.perf_counter() - t0
    print(f"session, all frames in one push {run_s / n * 1e6:7.1f} us per frame, "
          f"{run_s / max(s2.n_decisions, 1) * 1e6:.1f} us per decision")

    wav = out / f"{label}-speech.wav"
    synthesize_script([("varied", 60.0), ("monotonous", 60.0)], seed=99).write_wav(wav)
    t0 = time.perf_counter()
    info = generate_file(runtime, wav, out / f"{label}-gen.bvh", seed=0)
    gen_s = time.perf_counter() - t0
    print(f"generate 120 s of speech        {gen_s:7.2f} s = {info['audio_s'] / gen_s:6.0f}x "
          "real time (features + session + BVH)")
    # live path: 100 ms audio blocks -> ListenerSession.push_audio
    import soundfile as sf

    x, sr = sf.read(wav)
    live = ListenerSession(runtime, "value", seed=0, sample_rate=sr)
    block = int(0.1 * sr)
    costs = []
    for a in range(0, len(x), block):
        t0 = time.perf_counter()
        live.push_audio(x[a:a + block])
        costs.append(time.perf_counter() - t0)
    c = np.array(costs) * 1000
    print(f"live, per 100 ms audio block    median {np.median(c):.2f} ms, p99 "
          f"{np.percentile(c, 99):.2f} ms, max {c.max():.2f} ms (features + quantize + frames)")
    print(f"peak RSS so far                 {peak_rss_mb():7.0f} MB")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="also the 20-clip ReActIdle capture")
    ap.add_argument("--out", default=None, help="folder for the captures (default: temp)")
    ap.add_argument("--press-model", default=None, metavar="MODEL",
                    help="instead: only the press -> new values figures of this model file "
                         "(e.g. reactidle-20.kin, which a --full run saves in --out)")
    ap.add_argument("--presses", type=int, default=5, help="presses per label (--press-model)")
    ap.add_argument("--augmented", type=int, default=None, metavar="FRAMES",
                    help="instead: train only (time per stage, model file) on a capture "
                         "layered on this many augmented ReActIdle frames")
    args = ap.parse_args()
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="kinesics-bench-"))
    out.mkdir(parents=True, exist_ok=True)
    if args.press_model:
        from kinesics.model import ListenerModel

        model = ListenerModel.load(args.press_model)
        print(f"{args.press_model}: {model.table_.n_edges} edges, "
              f"{len(model.train_index_)} frames")
        press_costs(model, np.random.default_rng(0), args.presses)
        return 0
    if args.augmented:
        t0 = time.perf_counter()
        cap = build_augmented(out, args.augmented)
        print(f"built the augmented capture in {time.perf_counter() - t0:.1f} s")
        bench(cap, f"augmented-{args.augmented}", out, train_only=True)
        return 0
    t0 = time.perf_counter()
    cap = build_paper_scale(out)
    print(f"built paper-scale capture in {time.perf_counter() - t0:.1f} s")
    bench(cap, "paper-scale", out)
    if args.full:
        if not REACTIDLE.is_dir():
            print(f"\nskipping --full: shared data not found at {REACTIDLE}")
            return 0
        t0 = time.perf_counter()
        cap = build_full(out)
        print(f"\nbuilt 20-clip ReActIdle capture in {time.perf_counter() - t0:.1f} s")
        bench(cap, "reactidle-20", out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
