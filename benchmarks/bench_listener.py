"""The listener bars (issue 5) on real data: scripted listeners layered on real idle motion and
driven by held-out real speech; value vs greedy vs random, and which step limits the bars.

Captures (built under ``--out``, default a temporary folder):

- motion: the shared ReActIdle clips of one person (``--person``, default 007: acted + genuine,
  4.7 min), the scripted behaviours (posture, nods, fidgets) layered on them;
- speech, one take per recording (all real, no synthetic speech):
  ``beat_1``, ``beat_2`` (BEAT speaker 2, ~60 s each), ``zeggs_speech``, ``zeggs_flirty``
  (ZEGGS, 69 s / 90 s), ``emodb_a``, ``emodb_b`` (EMO-DB speaker 03, German: clips of high
  arousal -- anger, joy, fear -- alternating with low arousal -- boredom, sadness, neutral --
  in groups of three, ~60 s each), ``ravdess`` (RAVDESS actor 01, the same alternation,
  ~60 s);
- rules: the built-in scenarios' listeners (``interest``: posture by pitch variance,
  ``exercise``: by loudness, ``anger``: by mean pitch; nods after a pitch fall + pause).
  ``NAME:slow`` is the same listener on a longer time scale (posture feature smoothed over
  3 s, every posture held at least 3 s): on real speech the built-in rules change posture
  14-37 times a minute, faster than the motion graph can follow.

Each capture is evaluated leave-one-take-out (7 folds: every take's speech -- file, speaker or
corpus -- is unseen in training), with 3 controller seeds per policy, and diagnosed
(:mod:`kinesics.evaluation.diagnose`). Usage::

    .venv/bin/python benchmarks/bench_listener.py [--scenarios interest exercise anger]
        [--out DIR] [--seeds 3] [--folds 7] [--no-diagnose] [--json FILE]

Bars: ``value`` >= 0.8 share of time in the right posture and nod F1 >= 0.5, ``random`` near
chance, naturalness of ``value`` within 20% of the real motion's. Skips (exit 0, message) when
the shared data is absent.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

HIGH_EMODB, LOW_EMODB = "WFA", "LTN"  # anger, joy, fear | boredom, sadness, neutral
HIGH_RAVDESS, LOW_RAVDESS = ("03", "05", "06", "08"), ("01", "02", "04")


def _resample(audio, rate: float = 16000.0) -> np.ndarray:
    from math import gcd

    from scipy.signal import resample_poly

    x = np.asarray(audio.samples, dtype=float)
    sr = int(round(audio.sample_rate))
    if sr == int(rate):
        return x
    g = gcd(sr, int(rate))
    return resample_poly(x, int(rate) // g, sr // g)


def _alternate(files_high, files_low, group: int = 3, pause_s: float = 0.3,
               rate: float = 16000.0, start_high: bool = True):
    """Concatenate clips, ``group`` high-arousal then ``group`` low-arousal, with pauses."""
    from kinesics.audio import Audio, read_audio

    hi, lo = list(files_high), list(files_low)
    parts, use_hi = [], start_high
    gap = np.zeros(int(pause_s * rate))
    while hi or lo:
        src = hi if (use_hi and hi) or not lo else lo
        for _ in range(group):
            if src:
                parts += [_resample(read_audio(src.pop(0)), rate), gap]
        use_hi = not use_hi
    x = np.concatenate(parts)
    x = 0.9 * x / max(np.max(np.abs(x)), 1e-9)
    return Audio(x, rate, None)


def speech_takes():
    """(name, Audio or path) of every real-speech take, or None when the data is absent."""
    from kinesics.audio import Audio, read_audio
    from tests.conftest import speech_files

    beat, zeggs = speech_files("beat"), speech_files("zeggs")
    emodb, ravdess = speech_files("emodb"), speech_files("ravdess")
    if not (beat and zeggs and emodb and ravdess):
        return None
    takes = []
    for name, f in (("beat_1", beat[0]), ("beat_2", beat[1]), ("zeggs_speech", zeggs[0]),
                    ("zeggs_flirty", zeggs[1])):
        a = read_audio(f)
        takes.append((name, Audio(_resample(a), 16000.0, None)))
    hi = [f for f in emodb if f.stem[5] in HIGH_EMODB]
    lo = [f for f in emodb if f.stem[5] in LOW_EMODB]
    takes.append(("emodb_a", _alternate(hi[0::2], lo[0::2])))
    takes.append(("emodb_b", _alternate(hi[1::2], lo[1::2], start_high=False)))
    emo = {f: f.stem.split("-")[2] for f in ravdess}
    takes.append(("ravdess", _alternate([f for f, e in emo.items() if e in HIGH_RAVDESS],
                                        [f for f, e in emo.items() if e in LOW_RAVDESS],
                                        group=2)))
    return takes


def base_motions(person: str):
    from kinesics.motion.bvh import read_bvh
    from tests.conftest import reactidle_files

    files = [f for f in reactidle_files() if f.stem.startswith(person + "_")]
    return [read_bvh(f) for f in files], [f.name for f in files]


def _rule(name: str):
    """A built-in scenario's rule and its feature settings.

    ``NAME:slow``: posture feature smoothed over 3 s, each posture held >= 3 s.
    ``NAME:long``: the posture follows the feature over a 3 s window (``ProsodyConfig``
    ``long_window_s=3``, column ``..._long``), unsmoothed, each posture held >= 2 s; the capture
    carries the 3 s-window features too, so the model can see what the listener follows.
    """
    import dataclasses

    from kinesics.audio import ProsodyConfig
    from kinesics.synth import scenario_rule

    base, _, variant = name.partition(":")
    rule = scenario_rule(base)
    config = None
    if variant == "slow":
        rule = dataclasses.replace(rule, name=f"{base}_slow", posture=dataclasses.replace(
            rule.posture, smooth_s=3.0, min_dwell_s=3.0))
    elif variant == "long":
        config = ProsodyConfig(long_window_s=3.0)
        rule = dataclasses.replace(rule, name=f"{base}_long", posture=dataclasses.replace(
            rule.posture, feature=rule.posture.feature + "_long", smooth_s=0.0,
            min_dwell_s=2.0))
    elif variant:
        raise SystemExit(f"unknown rule variant {variant!r} (known: slow, long)")
    return rule, config


def _row(rep, row, key):
    return rep["figures"][row][key]["mean"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", nargs="+", default=["interest", "exercise", "anger"])
    ap.add_argument("--out", default=None, help="folder for the captures and reports")
    ap.add_argument("--person", default="007", help="ReActIdle person id of the base motion")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--folds", type=int, default=None, help="default: leave one take out")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-diagnose", action="store_true")
    ap.add_argument("--json", default=None, help="write every figure to this file")
    args = ap.parse_args(argv)

    from kinesics.evaluation import evaluate_capture, write_report
    from kinesics.evaluation.diagnose import diagnose_capture
    from kinesics.synth import build_capture

    speech = speech_takes()
    base, base_names = base_motions(args.person)
    if speech is None or not base:
        print("skipped: shared speech or ReActIdle data not found (tests/conftest.py: "
              "KINESICS_SHARED_DATA or ../shared/data)")
        return 0
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_listener."))
    out.mkdir(parents=True, exist_ok=True)
    folds = args.folds if args.folds else len(speech)
    print(f"base motion: {', '.join(base_names)}; speech takes: "
          f"{', '.join(f'{n} ({a.duration_s:.0f} s)' for n, a in speech)}; {folds} folds; "
          f"files in {out}", flush=True)
    results = {}
    for sc in args.scenarios:
        t0 = time.perf_counter()
        rule, config = _rule(sc)
        cap = build_capture(out / sc.replace(":", "_"), speech, rule=rule, base_motion=base,
                            fps=30.0, seed=args.seed, config=config, overwrite=True)
        t_build = time.perf_counter() - t0
        t0 = time.perf_counter()
        rep = evaluate_capture(cap, folds=folds, seed=args.seed, n_seeds=args.seeds,
                               progress=lambda m: print(m, file=sys.stderr, flush=True))
        write_report(rep, out / f"{sc.replace(':', '_')}_report")
        t_eval = time.perf_counter() - t0
        diag = None
        if not args.no_diagnose:
            diag = diagnose_capture(cap, folds=folds, seed=args.seed, n_seeds=args.seeds)
        results[sc] = {"report": rep, "diagnosis": diag, "build_s": t_build, "eval_s": t_eval}
        print(f"\n== {sc}: build {t_build:.0f} s, evaluate {t_eval:.0f} s; features per fold: "
              + "; ".join(",".join(x["name"] for x in f["model"]["features"])
                          for f in rep["folds"]), flush=True)
        _print_scenario(rep, diag)
    _print_summary(results)
    if args.json:
        from kinesics.fileio import clean_json

        Path(args.json).write_text(json.dumps(clean_json(
            {sc: {"figures": r["report"]["figures"], "bars": r["report"]["bars"],
                  "folds": [{k: f[k] for k in ("test", "figures")}
                            for f in r["report"]["folds"]],
                  "diagnosis": r["diagnosis"] and r["diagnosis"]["figures"]}
             for sc, r in results.items()}), indent=1))
    return 0


def _f(x, d=2):
    return "   -" if x is None else f"{x:.{d}f}"


def _print_scenario(rep, diag) -> None:
    keys = ("posture_share", "posture_chance", "nod_f1", "lag_s", "speed_w1_rel", "speed_ratio",
            "jerk_ratio", "transition_ratio", "mi_excess_bits", "code_jsd_bits")
    print("row     " + "".join(f"{k[:14]:>15}" for k in keys))
    for r in rep["rows"]:
        cells = []
        for k in keys:
            s = rep["figures"][r][k]
            cells.append(f"{_f(s['mean'])}+-{_f(s['std'])}" if s["mean"] is not None else "-")
        print(f"{r:<8}" + "".join(f"{c:>15}" for c in cells))
    print("per held-out take, posture share value / greedy / random (real):")
    for f in rep["folds"]:
        g = f["figures"]
        print(f"  {', '.join(f['test']):<14} {_f(g['value'].get('posture_share'))} / "
              f"{_f(g['greedy'].get('posture_share'))} / {_f(g['random'].get('posture_share'))}"
              f"  ({_f(g['real'].get('posture_share'))})   nod F1 value "
              f"{_f(g['value'].get('nod_f1'))}")
    if diag:
        from kinesics.evaluation.diagnose import format_diagnosis

        print("ceilings (diagnosis, mean over folds):")
        print(format_diagnosis(diag))


def _print_summary(results) -> None:
    print("\n== summary (mean over folds)")
    print(f"{'scenario':<15}{'policy':<8}{'posture':>9}{'chance':>8}{'nod F1':>8}"
          f"{'speedW1':>9}{'speed x':>9}{'jerk x':>8}{'pop x':>7}")
    for sc, r in results.items():
        rep = r["report"]
        for p in rep["rows"]:
            print(f"{sc:<15}{p:<8}{_f(_row(rep, p, 'posture_share')):>9}"
                  f"{_f(_row(rep, p, 'posture_chance')):>8}{_f(_row(rep, p, 'nod_f1')):>8}"
                  f"{_f(_row(rep, p, 'speed_w1_rel')):>9}{_f(_row(rep, p, 'speed_ratio')):>9}"
                  f"{_f(_row(rep, p, 'jerk_ratio')):>8}"
                  f"{_f(_row(rep, p, 'transition_ratio')):>7}")
    print("bars: value posture >= 0.8, nod F1 >= 0.5, mean speed and jerk within 20% of real, "
          "speed W1 <= 1.2 x real floor, pop x <= 1.2; random near its chance")
    for sc, r in results.items():
        b = r["report"]["bars"]
        print(f"  {sc:<15} " + ", ".join(f"{k.split(' ', 1)[1]}: "
                                        f"{'pass' if v['pass'] else 'FAIL'}"
                                        for k, v in b.items()))


if __name__ == "__main__":
    sys.exit(main())
