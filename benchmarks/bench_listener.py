"""Responsiveness on real speech: scripted listeners layered on real idle motion, driven by
held-out real voices; value vs greedy vs random (and the paper), with the ceiling of each step.

Captures (built under ``--out``, default a temporary folder):

- motion: the shared ReActIdle clips of each person in ``--persons`` (default 007 and 002:
  acted + genuine, 4.7 and 3.3 min; a capture per person, so nothing is tuned to one body),
  the scripted behaviours (posture, head gestures, fidgets) layered on them;
- speech, one take per recording (all real, no synthetic speech):
  ``beat_1``, ``beat_2`` (BEAT speaker 2, ~60 s each), ``zeggs_speech``, ``zeggs_flirty``
  (ZEGGS, 69 s / 90 s), ``emodb_a``, ``emodb_b`` (EMO-DB speaker 03, German: clips of high
  arousal -- anger, joy, fear -- alternating with low arousal -- boredom, sadness, neutral --
  in groups of three, ~60 s each), ``ravdess`` (RAVDESS actor 01, the same alternation,
  ~60 s);
- listeners (:func:`listeners`): five realistic scripted listeners that hold a posture >= 2 s
  and react 0.3-0.6 s after the voice, each following another feature (loudness, pitch
  variability, mean pitch, talkativeness, loudness variability) on its own time scale, with
  its own thresholds and nod rule; ``fast``, a stress case that switches whenever the 1 s
  feature crosses a threshold; and five with dynamics or gestures of their own
  (:data:`DYNAMIC`): ``long_hold`` (holds a posture >= 6 s), ``sticky`` (a hysteresis band
  of 0.6 of the threshold gap), ``quick_in`` (leans in 0.3 s after the voice, slumps 1.5 s
  after), ``chin_lift`` (acknowledges with chin lifts), ``head_shake`` (shakes its head at
  loud speech).

Each capture is evaluated over ``--folds`` folds of the 7 voices (default 3, so the default
run stays bounded; 7 = leave one voice out: every take's voice -- file, speaker or corpus --
is unseen in training), with ``--seeds`` controller seeds per policy, diagnosed per fold
(:mod:`kinesics.evaluation.diagnose`: feature ceiling, retention, ...). Gesture F1 is that
of the listener's own gesture kind. Usage::

    .venv/bin/python benchmarks/bench_listener.py [--listeners loud lively ...] [--paper]
        [--persons 007 002] [--out DIR] [--seeds 2] [--capture-seeds 1] [--folds 3]
        [--variant NAME:FIELD=VALUE,...] [--json FILE]

Bars (realistic listeners, default settings): posture balanced accuracy of ``value`` >= 0.85
and >= random + 0.30, retention >= 0.9, median lag <= 1.0 s, gesture F1 >= 0.6 (the
random-timing baseline beside it). Skips (exit 0, message) when the shared data is absent.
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


def listeners():
    """The scripted listeners of the benchmark, by name: ``(rule, prosody config or None)``.

    Realistic listeners hold a posture >= 2 s and react 0.3-0.6 s after the voice; they differ
    in the feature they follow, its time scale (the rule's causal smoothing), the delay, the
    hysteresis and thresholds, the posture directions, and how they nod (fall size, pause,
    delay, refractory time). ``fast`` is a stress case that changes posture whenever the 1 s
    feature crosses a threshold (dwell 1 s, no smoothing): it measures the graph's reach time
    more than responsiveness.
    """
    import dataclasses

    from kinesics.synth.rules import NodRule, PostureRule, ResponseRule

    def posture(feature, smooth_s, delay_s, dwell_s, log=False, split="two_means",
                high_state=1, low_state=-1, hysteresis=0.1, gaps=(0.4, 0.6), q=(0.35, 0.65)):
        return PostureRule(feature=feature, log=log, smooth_s=smooth_s, delay_s=delay_s,
                           min_dwell_s=dwell_s, split=split, high_state=high_state,
                           low_state=low_state, hysteresis=hysteresis, gap_low=gaps[0],
                           gap_high=gaps[1], low_quantile=q[0], high_quantile=q[1],
                           min_voiced_share=0.2)

    return {
        "loud": ResponseRule("loud", posture("intensity_mean", 4.0, 0.4, 2.0, gaps=(0.3, 0.7),
                                             hysteresis=0.2),
                             NodRule(fall_st=2.0, min_pause_s=0.2, delay_s=0.5,
                                     refractory_s=2.0)),
        "lively": ResponseRule("lively", posture("pitch_var", 5.0, 0.5, 2.5, log=True,
                                                 split="quantile", q=(0.3, 0.7),
                                                 hysteresis=0.2),
                               NodRule(fall_st=2.5, min_pause_s=0.25, delay_s=0.6,
                                       refractory_s=2.5)),
        "high_voice": ResponseRule("high_voice", posture("pitch_mean", 4.0, 0.3, 2.0,
                                                         split="quantile", high_state=-1,
                                                         low_state=1, hysteresis=0.2),
                                   NodRule(fall_st=1.5, min_pause_s=0.2, delay_s=0.4,
                                           refractory_s=1.5)),
        "talkative": ResponseRule("talkative", posture("voiced_share", 6.0, 0.6, 2.0,
                                                       split="quantile", q=(0.3, 0.7),
                                                       hysteresis=0.2),
                                  NodRule(fall_st=3.0, min_pause_s=0.3, delay_s=0.7,
                                          refractory_s=3.0)),
        "varied_loudness": ResponseRule("varied_loudness",
                                        posture("intensity_var", 4.0, 0.45, 2.5, log=True,
                                                gaps=(0.3, 0.7), hysteresis=0.2),
                                        NodRule(fall_st=2.0, min_pause_s=0.15, delay_s=0.35,
                                                refractory_s=2.0)),
        "fast": ResponseRule("fast", posture("pitch_var", 0.0, 0.3, 1.0, log=True),
                             NodRule(fall_st=2.0, min_pause_s=0.2, delay_s=0.6,
                                     refractory_s=2.5)),
        # listeners with dynamics of their own, and other gestures
        "long_hold": ResponseRule("long_hold", posture("intensity_mean", 4.0, 0.5, 6.0,
                                                      gaps=(0.3, 0.7), hysteresis=0.2),
                                  NodRule(fall_st=2.0, min_pause_s=0.2, delay_s=0.5,
                                          refractory_s=2.0)),
        "sticky": ResponseRule("sticky", posture("pitch_var", 5.0, 0.5, 2.0, log=True,
                                                 split="quantile", q=(0.3, 0.7),
                                                 hysteresis=0.6),
                               NodRule(fall_st=2.5, min_pause_s=0.25, delay_s=0.6,
                                       refractory_s=2.5)),
        "quick_in": ResponseRule("quick_in", dataclasses.replace(
            posture("intensity_mean", 4.0, 1.5, 2.0, gaps=(0.3, 0.7), hysteresis=0.2),
            delay_up_s=0.3),
            NodRule(fall_st=2.0, min_pause_s=0.2, delay_s=0.5, refractory_s=2.0)),
        "chin_lift": ResponseRule("chin_lift", posture("pitch_mean", 4.0, 0.4, 2.0,
                                                       split="quantile", hysteresis=0.2),
                                  NodRule(fall_st=2.0, min_pause_s=0.2, delay_s=0.5,
                                          refractory_s=2.0, kind="lift")),
        "head_shake": ResponseRule("head_shake", posture("voiced_share", 6.0, 0.6, 2.0,
                                                         split="quantile", q=(0.3, 0.7),
                                                         hysteresis=0.2),
                                   NodRule(delay_s=0.4, refractory_s=2.5, kind="shake",
                                           cue="loud", loud_quantile=0.75, min_loud_s=0.2)),
    }


def rule_ceiling(capture_dir) -> float:
    """The balanced accuracy of the rule's own smoothed feature, cut at the rule's own
    thresholds and delayed by its own delay, without its hysteresis and dwell: what any fixed
    map from the current features could reach at best on this listener."""
    from kinesics.capture import load_capture
    from kinesics.evaluation.metrics import balanced_accuracy_pooled
    from kinesics.synth import load_answer
    from kinesics.synth.rules import ResponseRule

    cap = load_capture(capture_dir).with_features()
    pairs = []
    for t in cap.takes:
        sched, meta = load_answer(cap.path, t.name)
        p = ResponseRule.from_dict(meta["rule"]).posture
        v = p.smoothed_values(t.features)
        idx = np.where(np.isfinite(v), np.arange(len(v)), -1)
        np.maximum.accumulate(idx, out=idx)  # held through silence, as the rule does
        v = np.where(idx >= 0, v[np.maximum(idx, 0)], np.nan)
        d = int(round(p.delay_s * t.fps))
        v = np.r_[np.full(d, np.nan), v[:len(v) - d]] if d else v
        st = np.where(v > p.high, p.high_state, np.where(v < p.low, p.low_state, 0))
        st[~np.isfinite(v)] = p.initial
        pairs.append((st, np.asarray(sched.posture)))
    return balanced_accuracy_pooled(pairs, cap.takes[0].fps)


def answer_stats(capture_dir) -> str:
    """How the scripted answer moves: posture changes per minute, median state duration, and
    the share of states that last only the rule's dwell (a listener held by its timer rather
    than by the voice)."""
    from kinesics.synth import load_answer

    durs, n, total, dwell = [], 0, 0.0, None
    for f in sorted(Path(capture_dir).glob("*.answer.json")):
        sched, meta = load_answer(f)
        p = np.asarray(sched.posture)
        ch = np.flatnonzero(np.diff(p)) + 1
        durs += list(np.diff(np.r_[0, ch, len(p)]) / sched.fps)
        n += len(ch)
        total += len(p) / sched.fps
        dwell = (meta["rule"].get("posture") or {}).get("min_dwell_s")
    d = np.array(durs)
    at_dwell = float(np.mean(d < (dwell or 0) + 0.5)) if len(d) else float("nan")
    return (f"{n / total * 60:.1f} posture changes/min, median state {np.median(d):.1f} s, "
            f"{at_dwell:.0%} of states held only the dwell")


REALISTIC = ("loud", "lively", "high_voice", "talkative", "varied_loudness")
#: Listeners with dynamics of their own (a long hold, strong hysteresis, quick to lean in and
#: slow to slump) and other gestures (chin lifts; a head shake at loud speech).
DYNAMIC = ("long_hold", "sticky", "quick_in", "chin_lift", "head_shake")


def _mean(rep, row, key):
    v = rep["figures"].get(row, {}).get(key, {}).get("mean")
    return float("nan") if v is None else float(v)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--listeners", nargs="+", default=list(REALISTIC) + ["fast"] + list(DYNAMIC))
    ap.add_argument("--out", default=None, help="folder for the captures and reports")
    ap.add_argument("--persons", nargs="+", default=["007", "002"],
                    help="ReActIdle person ids of the base motion (a capture each)")
    ap.add_argument("--seeds", type=int, default=2, help="controller seeds per policy")
    ap.add_argument("--capture-seeds", type=int, default=1,
                    help="captures per listener and person (other base-motion cuts and "
                         "realisations)")
    ap.add_argument("--folds", type=int, default=3,
                    help="folds over the 7 voices (7: leave one voice out)")
    ap.add_argument("--paper", action="store_true", help="also evaluate the paper's settings")
    ap.add_argument("--json", default=None, help="write every figure to this file")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME:FIELD=VALUE,...",
                    help="also evaluate these TrainSettings overrides (a JSON value each, e.g. "
                         "nodyn:dynamics_s=null)")
    ap.add_argument("--summary-of", default=None, metavar="DIR",
                    help="only print the summary of the reports an earlier run left in DIR")
    args = ap.parse_args(argv)
    if args.summary_of:
        summary_from_reports(args.summary_of)
        return 0

    from kinesics.evaluation import evaluate_capture, write_report
    from kinesics.evaluation.diagnose import format_diagnosis
    from kinesics.model import TrainSettings
    from kinesics.synth import build_capture

    speech = speech_takes()
    bases = {p: base_motions(p) for p in args.persons}
    if speech is None or not all(b for b, _ in bases.values()):
        print("skipped: shared speech or ReActIdle data not found (tests/conftest.py: "
              "KINESICS_SHARED_DATA or ../shared/data)")
        return 0
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_listener."))
    out.mkdir(parents=True, exist_ok=True)
    folds = args.folds if args.folds else len(speech)
    rules = listeners()
    print(f"base motion: {'; '.join(', '.join(n) for _, n in bases.values())}; speech takes: "
          f"{', '.join(f'{n} ({a.duration_s:.0f} s)' for n, a in speech)}; {folds} folds; "
          f"{args.capture_seeds} captures per listener and person; files in {out}", flush=True)
    results: dict[str, list] = {}
    variants = [("default", None)] + ([("paper", TrainSettings.paper())] if args.paper else [])
    for v in args.variant:
        vname, _, rest = v.partition(":")
        kw = {k: json.loads(x) for k, x in (item.split("=", 1) for item in rest.split(",") if item)}
        variants.append((vname, TrainSettings(**kw)))
    for name in args.listeners:
        if name not in rules:
            raise SystemExit(f"unknown listener {name!r}; known: {', '.join(rules)}")
        for person, (base, _) in bases.items():
            for cs in range(args.capture_seeds):
                t0 = time.perf_counter()
                tag = f"{name}_{person}_{cs}"
                cap = build_capture(out / tag, speech, rule=rules[name], base_motion=base,
                                    fps=30.0, seed=cs, overwrite=True)
                print(f"{name} (person {person}, capture seed {cs}): {answer_stats(cap)}; the "
                      f"rule's own feature and thresholds reach {rule_ceiling(cap):.2f}",
                      flush=True)
                for variant, settings in variants:
                    rep = evaluate_capture(cap, folds=folds, seed=cs, n_seeds=args.seeds,
                                           settings=settings, diagnose=variant == "default",
                                           progress=lambda m: print(m, file=sys.stderr,
                                                                    flush=True))
                    write_report(rep, out / f"{tag}_{variant}_report")
                    results.setdefault(f"{name}|{variant}", []).append(rep)
                    print(f"\n== {name} (person {person}, capture seed {cs}, {variant}): "
                          f"{time.perf_counter() - t0:.0f} s; features per fold: "
                          + "; ".join(",".join(x["name"] for x in f["model"]["features"])
                                      for f in rep["folds"]), flush=True)
                    _print_listener(rep)
                    if "diagnosis" in rep:
                        print(format_diagnosis(rep["diagnosis"]))
    _print_summary(results)
    if args.json:
        from kinesics.fileio import clean_json

        Path(args.json).write_text(json.dumps(clean_json(
            {key: [{"figures": r["figures"], "bars": r["bars"],
                    "diagnosis": r.get("diagnosis", {}).get("figures")} for r in reps]
             for key, reps in results.items()}), indent=1))
    return 0


def _f(x, d=2):
    return "   -" if x is None or x != x else f"{x:.{d}f}"


def _print_listener(rep) -> None:
    keys = ("posture_bacc", "posture_share", "lag_s", "lag_up_s", "lag_down_s", "nod_f1",
            "nod_f1_chance",
            "speed_ratio", "jerk_ratio", "transition_ratio")
    print("row     " + "".join(f"{k[:14]:>15}" for k in keys))
    for r in rep["rows"]:
        cells = []
        for k in keys:
            s = rep["figures"][r][k]
            cells.append(f"{_f(s['mean'])}+-{_f(s['std'])}" if s["mean"] is not None else "-")
        print(f"{r:<8}" + "".join(f"{c:>15}" for c in cells))


def _spread(values):
    v = np.array([x for x in values if x == x], dtype=float)
    if not len(v):
        return "-"
    return f"{v.mean():.2f}+-{v.std():.2f}"


def _pooled(rep, row):
    v = rep.get("pooled", {}).get(row, {}).get("posture_bacc")
    return float("nan") if v is None else float(v)


def _kind(name: str) -> str:
    rule = listeners().get(name)
    return rule.nods.kind if rule is not None and rule.nods is not None else "-"


def _print_summary(results) -> None:
    """One row per listener and settings: mean +- std over captures. Posture balanced
    accuracy pooled over every held-out frame of every fold (each capture: 7 voices left out
    in turn, several controller seeds); lag, nod F1 and naturalness are means over folds."""
    print("\n== summary (mean +- std over captures)")
    head = (f"{'listener':<16}{'settings':<9}{'value':>11}{'greedy':>11}{'random':>11}"
            f"{'ceiling':>11}{'all feat.':>11}{'retention':>11}{'lag s':>11}{'lag up':>11}"
            f"{'lag down':>11}{'gesture F1':>11}{'gest. rnd':>11}{'jerk x':>11}{'speed x':>11}"
            "  gesture")
    print(head)
    for key, reps in results.items():
        name, variant = key.split("|")
        d = [r.get("diagnosis", {}).get("pooled", {}) for r in reps]

        def dg(k, d=d):
            return [x[k] for x in d if k in x]

        print(f"{name:<16}{variant:<9}"
              f"{_spread([_pooled(r, 'value') for r in reps]):>11}"
              f"{_spread([_pooled(r, 'greedy') for r in reps]):>11}"
              f"{_spread([_pooled(r, 'random') for r in reps]):>11}"
              f"{_spread(dg('feature_ceiling')):>11}"
              f"{_spread(dg('all_features_ceiling')):>11}"
              f"{_spread(dg('retention')):>11}"
              f"{_spread([_mean(r, 'value', 'lag_s') for r in reps]):>11}"
              f"{_spread([_mean(r, 'value', 'lag_up_s') for r in reps]):>11}"
              f"{_spread([_mean(r, 'value', 'lag_down_s') for r in reps]):>11}"
              f"{_spread([_mean(r, 'value', 'nod_f1') for r in reps]):>11}"
              f"{_spread([_mean(r, 'value', 'nod_f1_chance') for r in reps]):>11}"
              f"{_spread([_mean(r, 'value', 'jerk_ratio') for r in reps]):>11}"
              f"{_spread([_mean(r, 'value', 'speed_ratio') for r in reps]):>11}"
              f"  {_kind(name)}")
    print("\n== which voice each listener answers: share of folds (over captures, persons and "
          "folds) selecting each feature set")
    for key, reps in results.items():
        name, variant = key.split("|")
        sets = [",".join(x["name"] for x in f["model"]["features"])
                for r in reps for f in r["folds"]]
        if not sets:
            continue
        uniq, n = np.unique(sets, return_counts=True)
        order = np.argsort(-n)
        print(f"{name:<16}{variant:<9}" + "; ".join(f"{uniq[i]} {n[i] / len(sets):.0%}"
                                                    for i in order))
    print("bars (realistic listeners, default settings): value >= 0.85 and >= random + 0.30; "
          "retention >= 0.9; lag <= 1.0 s; nod F1 >= 0.6; jerk and speed within 20 %")


def summary_from_reports(folder) -> None:
    """Print the summary again from the report.json files a run left in ``folder``."""
    results: dict[str, list] = {}
    for f in sorted(Path(folder).glob("*_report/report.json")):
        stem = f.parent.name[:-len("_report")]
        name, _person, cs, variant = stem.rsplit("_", 3)
        results.setdefault(f"{name}|{variant}", []).append(json.loads(f.read_text()))
    _print_summary(results)


if __name__ == "__main__":
    sys.exit(main())
