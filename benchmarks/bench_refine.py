"""Refinement with a simulated watcher on captures with planted flaws.

    python benchmarks/bench_refine.py [--listener lively] [--flaws look_away raised_arm
        jerky wrong_response] [--seeds 3] [--presses 3 5 10 20] [--rules motion paper random]
        [--out DIR] [--json FILE]

Captures: the benchmark's scripted listener (``bench_listener.py``: real ReActIdle motion of
person 007, real speech, a listener rule with delay, dwell and hysteresis) on seven voices;
the model trains on the first four (BEAT and ZEGGS), the watcher presses on the seventh
(RAVDESS), and every figure is measured on the other two (EMO-DB, new voices), 2 controller
seeds each. Each flaw kind is planted
into two of the four training takes (the jerky stretches into all four):

- ``look_away``: whenever the listener leans in, the head turns 60 degrees away (neck twist,
  faded in and out over 0.3 s);
- ``raised_arm``: whenever the listener slumps, the right upper arm swings up 75 degrees;
- ``jerky``: 1.5 s in every eight, the spine, neck, head and arms shake (2.5 degrees of
  frame-to-frame noise: a broken stretch of capture; 6 degrees made the stretches so unlike
  any other motion that the graph hardly ever played them);
- ``wrong_response``: the listener leans back where the others lean in, and in where they lean
  back (the takes come from the same rule with its states swapped); the answer is the rule's.

The watcher (:func:`kinesics.evaluation.watcher.watch`) reacts 0.3-0.8 s after it sees the
flaw on screen: "very bad" with scope everywhere on an unrelated action or broken stretch
(Shift+3 on the page), "bad" in context on the wrong posture. Rules: ``motion`` (the default:
the frames on screen, every edge that shows them or alike motion), ``paper`` (the edge played
at the reaction time, the paper's, with the same labels and scopes), ``random`` (random labels
at random times, in context, the motion rule: the noise floor). For N presses, a fresh copy of
the model gets the watcher's first N.

Figures per (flaw, rule, N), mean and min-max over watcher seeds: the flaw's screen time on the
new voices (share of output frames whose picture is flawed motion) before and after, posture
balanced accuracy, nod F1, and jerk and mean angular speed relative to the model before any
press and to a model of the clean capture (the same takes without the flaw); and, per visible
flaw, the same for an *oracle* (exactly the flawed frames labelled "very bad", nothing alike):
what removing the flaw itself costs the motion. Skips (exit 0) when the shared data is
absent.
"""

from __future__ import annotations

import argparse
import copy
import json
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_listener import base_motions, listeners, speech_takes  # noqa: E402

FLAWS = ("look_away", "raised_arm", "jerky", "wrong_response")
PRESSES = (3, 5, 10, 20)
RULES = ("motion", "paper", "random")


def _fade(mask: np.ndarray, fps: float, fade_s: float = 0.3) -> np.ndarray:
    """A 0..1 weight that follows a bool mask, ramped over ``fade_s`` at each edge."""
    k = max(1, int(round(fade_s * fps)))
    w = np.convolve(mask.astype(float), np.ones(k) / k, mode="same")
    return np.clip(w, 0.0, 1.0)


def _rotate_joint(motion, joint: str, axis, angle_rad: np.ndarray):
    from kinesics.motion import quat

    j = motion.skeleton.names.index(joint)
    rot = motion.rotations.copy()
    q = quat.from_axis_angle(np.broadcast_to(np.asarray(axis, float), (len(angle_rad), 3)),
                             angle_rad)
    rot[:, j] = quat.normalize(quat.mul(rot[:, j], q))
    return replace(motion, rotations=rot)


def plant(capture_dir: Path, out: Path, kind: str, train: list[str], flipped: Path | None,
          seed: int = 0) -> tuple[Path, dict[str, np.ndarray]]:
    """Copy a capture and plant a flaw of ``kind`` into two of its training takes; return the
    folder and, per training take, the flaw weight of each frame (0..1)."""
    from kinesics.motion import quat
    from kinesics.motion.bvh import read_bvh, write_bvh
    from kinesics.synth import load_answer

    if out.exists():
        shutil.rmtree(out)
    shutil.copytree(capture_dir, out)
    rng = np.random.default_rng([seed, 7])
    # two of the four training takes, those where the flawed posture is frequent (jerky
    # stretches in all four: in two, the voice watched hardly ever showed them)
    which = {"look_away": (2, 3), "raised_arm": (1, 3), "jerky": (0, 1, 2, 3),
             "wrong_response": (0, 3)}[kind]
    flags = {}
    for i, name in enumerate(train):
        m = read_bvh(out / f"{name}.bvh")
        fps = m.fps
        w = np.zeros(m.n_frames)
        if i in which:
            sched, _ = load_answer(out, name)
            post = np.asarray(sched.posture)
            if kind == "look_away":
                w = _fade(post == 1, fps)
                m = _rotate_joint(m, "neck", (0, 1, 0), np.radians(60.0) * w)
            elif kind == "raised_arm":
                w = _fade(post == -1, fps)
                m = _rotate_joint(m, "upper_arm.R", (1, 0, 0), np.radians(75.0) * w)
            elif kind == "jerky":
                mask = np.zeros(m.n_frames, dtype=bool)
                step = int(round(8.0 * fps))
                for a in range(int(rng.integers(0, step)), m.n_frames, step):
                    mask[a:a + int(round(1.5 * fps))] = True
                w = mask.astype(float)
                rot = m.rotations.copy()
                for jn in ("spine", "spine.001", "neck", "face", "upper_arm.L", "upper_arm.R"):
                    j = m.skeleton.names.index(jn)
                    noise = rng.normal(0.0, np.radians(2.5) / np.sqrt(3), (m.n_frames, 3))
                    dq = quat.from_rotvec(noise * mask[:, None])
                    rot[:, j] = quat.normalize(quat.mul(rot[:, j], dq))
                m = replace(m, rotations=rot)
            elif kind == "wrong_response":
                m = read_bvh(flipped / f"{name}.bvh")
                wrong, _ = load_answer(flipped, name)
                w = (np.asarray(wrong.posture) != post).astype(float)
            write_bvh(m, out / f"{name}.bvh")
        flags[name] = w
    return out, flags


def _score(model, cap, test, answers, th, flags, base=None) -> dict[str, float]:
    """Flaw screen time, posture balanced accuracy, nod F1, jerk, speed on the test voices."""
    from kinesics.evaluation import metrics as M
    from kinesics.evaluation.measure import (
        classify_posture,
        detect_nods,
        posture_signal,
        score_nods,
    )
    from kinesics.evaluation.watcher import screen_share
    from kinesics.motion import Motion
    from kinesics.runtime import ListenerSession

    rt = model.compile()
    pairs, shares, motions = [], [], []
    tp = fp = fn = 0
    for k, name in enumerate(test):
        take = cap[name]
        for s in range(2):
            b = ListenerSession(rt, "value", seed=1000 + 7 * k + s).push_features(
                take.features.values)
            mo = Motion(rt.skeleton, b.translations, b.rotations, rt.fps)
            motions.append(mo)
            st = classify_posture(posture_signal(mo), th)
            sched = answers[name][0]
            pairs.append((st, np.asarray(sched.posture)))
            shares.append(screen_share(rt, b.edge, b.decision, flags))
            sc = score_nods(detect_nods(mo), np.asarray(sched.nods, dtype=float), 0.5)
            tp += sc["n_matched"]
            fp += sc["n_detected"] - sc["n_matched"]
            fn += sc["n_truth"] - sc["n_matched"]
    p = tp / max(tp + fp, 1)
    r = tp / max(tp + fn, 1)
    out = {"flaw": float(np.mean(shares)),
           "bacc": M.balanced_accuracy_pooled(pairs, cap.takes[0].fps),
           "nod_f1": 2 * p * r / (p + r) if p + r > 0 else 0.0,
           "jerk": M.jerk(motions),
           "speed": float(np.mean([M.angular_speed(mo).mean() for mo in motions]))}
    return out


def _oracle(base_model, store: np.ndarray):
    """The flaw labelled perfectly: one "very bad", everywhere, on exactly the frames flagged
    (> 0.5), spread to nothing alike. What removing the flaw itself costs the motion, the
    yardstick for the rules' naturalness (a capture whose flaw hid half of a posture has
    calmer motion left, however well it is labelled)."""
    import kinesics.model as km
    from kinesics.model import Refinement

    m = copy.deepcopy(base_model)
    frames = np.flatnonzero(store > 0.5)
    shape = (len(store), m.graph_.frames.rotations.shape[1])
    m._sig = np.zeros(shape)  # nothing shakes, nothing is turned far: no spreading
    m._pose_sig = np.zeros(shape)
    saved, km.ALIKE_FACTOR = km.ALIKE_FACTOR, 0.0
    try:
        m.refine([Refinement("very_bad", 0, "everywhere", tuple(int(x) for x in frames),
                             tuple(float(store[x]) for x in frames), -1)])
    finally:
        km.ALIKE_FACTOR = saved
    return m


def _stats(v) -> str:
    a = np.asarray(v, dtype=float)
    return f"{a.mean():.3f} [{a.min():.3f},{a.max():.3f}]"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--listener", default="lively")
    ap.add_argument("--flaws", nargs="+", default=list(FLAWS), choices=FLAWS)
    ap.add_argument("--rules", nargs="+", default=list(RULES), choices=RULES)
    ap.add_argument("--presses", nargs="+", type=int, default=list(PRESSES))
    ap.add_argument("--seeds", type=int, default=3, help="watcher seeds")
    ap.add_argument("--capture-seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="folder for the captures")
    ap.add_argument("--json", default=None, help="write every figure to this file")
    ap.add_argument("--alike", type=float, default=None,
                    help="alike-motion radius in graph thresholds (default: the library's, "
                         "kinesics.model.ALIKE_FACTOR)")
    args = ap.parse_args(argv)
    if args.alike is not None:
        import kinesics.model

        kinesics.model.ALIKE_FACTOR = float(args.alike)

    from kinesics.capture import load_capture
    from kinesics.evaluation.run import _answers, _posture_thresholds
    from kinesics.evaluation.watcher import flaw_judge, posture_judge, watch
    from kinesics.model import ListenerModel, TrainSettings, fit_features
    from kinesics.synth import build_capture

    speech = speech_takes()
    base, _ = base_motions("007")
    if speech is None or not base:
        print("skipped: shared speech or ReActIdle data not found")
        return 0
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_refine."))
    out.mkdir(parents=True, exist_ok=True)
    rule = listeners()[args.listener]
    clean = build_capture(out / f"{args.listener}_{args.capture_seed}", speech, rule=rule,
                          base_motion=base, fps=30.0, seed=args.capture_seed, overwrite=True)
    flipped = None
    if "wrong_response" in args.flaws:
        p = rule.posture
        swapped = replace(rule, posture=replace(p, high_state=p.low_state,
                                                low_state=p.high_state))
        flipped = build_capture(out / f"{args.listener}_{args.capture_seed}_flipped", speech,
                                rule=swapped, base_motion=base, fps=30.0,
                                seed=args.capture_seed, overwrite=True)
    names = [n for n, _ in speech]
    train, watched, test = names[:4], names[6], names[4:6]
    settings = TrainSettings()
    print(f"listener {args.listener}; train on {', '.join(train)}; watch {watched}; "
          f"test on {', '.join(test)}; {args.seeds} watcher seeds")
    # posture thresholds from the clean training takes (a flaw must not move the yardstick)
    clean_cap = fit_features(load_capture(clean), settings)
    th = _posture_thresholds([clean_cap[n] for n in train], _answers(clean_cap))
    # naturalness is also compared with a model of the clean capture (removing a flaw that
    # is itself fast motion, a head turn or shaking, lowers jerk and speed below "before")
    ref = _score(ListenerModel(settings).fit(clean_cap.subset(train)), clean_cap, test,
                 _answers(clean_cap), th, np.zeros(sum(clean_cap[n].n_frames for n in train)))
    print(f"clean capture: bacc {ref['bacc']:.3f}, nod F1 {ref['nod_f1']:.3f}, jerk "
          f"{ref['jerk']:.3g}, speed {ref['speed']:.3g}")
    results: dict = {"clean": ref}
    for kind in args.flaws:
        t0 = time.perf_counter()
        folder, flags = plant(clean, out / f"flaw_{kind}", kind, train, flipped,
                              args.capture_seed)
        cap = fit_features(load_capture(folder), settings)
        answers = _answers(cap)
        base_model = ListenerModel(settings).fit(cap.subset(train))
        store = np.concatenate([flags[n] for n in train])
        before = _score(base_model, cap, test, answers, th, store)
        print(f"\n{kind}: trained in {time.perf_counter() - t0:.0f} s; before: flaw "
              f"{before['flaw']:.3f}, bacc {before['bacc']:.3f}, nod F1 "
              f"{before['nod_f1']:.3f}", flush=True)
        if kind == "wrong_response":
            wtruth = np.asarray(answers[watched][0].posture)
            judge, scope = posture_judge(wtruth, th, "bad", fps=cap[watched].fps), "context"
        else:
            judge, scope = flaw_judge(store, "very_bad"), "everywhere"
        results[kind] = {"before": before, "rules": {}}
        if kind != "wrong_response":
            o = _score(_oracle(base_model, store), cap, test, answers, th, store)
            results[kind]["oracle"] = o
            print(f"oracle (the flawed frames labelled exactly): flaw {o['flaw']:.3f}, bacc "
                  f"{o['bacc']:.3f}, jerk/clean {o['jerk'] / ref['jerk']:.3f}, speed/clean "
                  f"{o['speed'] / ref['speed']:.3f}", flush=True)
        print(f"{'rule':7} {'N':>3} {'presses':>7} {'flaw':>22} {'bacc':>22} {'nod F1':>22} "
              f"{'jerk/before':>22} {'speed/before':>22} {'jerk/clean':>22} "
              f"{'speed/clean':>22}")
        for rname in args.rules:
            t1 = time.perf_counter()
            rows: dict[int, list[dict]] = {n: [] for n in args.presses}
            for sd in range(args.seeds):
                m = copy.deepcopy(base_model)
                if rname == "paper":
                    m.settings = replace(m.settings, refine_rule="paper")
                # random presses: random labels at random times, in context (a careless
                # watcher, the noise floor)
                items = watch(m, cap[watched].features.values, max(args.presses), seed=sd,
                              judge=judge, scope="context" if rname == "random" else scope,
                              labels="random" if rname == "random" else "judge")
                for n in args.presses:
                    mm = copy.deepcopy(base_model)
                    mm.settings = m.settings
                    mm.refine([replace(r, id="") for r in items[:n]])
                    f = _score(mm, cap, test, answers, th, store)
                    f["presses"] = min(n, len(items))
                    rows[n].append(f)
            res = {}
            for n in args.presses:
                rs = rows[n]
                res[n] = rs
                print(f"{rname:7} {n:3d} {_stats([r['presses'] for r in rs]):>7} "
                      f"{_stats([r['flaw'] for r in rs]):>22} "
                      f"{_stats([r['bacc'] for r in rs]):>22} "
                      f"{_stats([r['nod_f1'] for r in rs]):>22} "
                      f"{_stats([r['jerk'] / before['jerk'] for r in rs]):>22} "
                      f"{_stats([r['speed'] / before['speed'] for r in rs]):>22} "
                      f"{_stats([r['jerk'] / ref['jerk'] for r in rs]):>22} "
                      f"{_stats([r['speed'] / ref['speed'] for r in rs]):>22}", flush=True)
            results[kind]["rules"][rname] = res
            print(f"        ({time.perf_counter() - t1:.0f} s)", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
