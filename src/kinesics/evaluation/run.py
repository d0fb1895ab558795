"""Cross-validated evaluation of a listener model on a capture (and on a separate test capture).

:func:`evaluate_capture` leaves takes out (K folds over takes), trains a
:class:`~kinesics.model.ListenerModel` on the rest, drives it with each held-out take's voice
features under every policy (several seeds) and compares the generated motion with the held-out
real motion and, when the capture has a known answer (``NAME.answer.json``, see
:func:`kinesics.synth.load_answer`), with that answer. :func:`evaluate_split` does the same for
one model trained on one capture and tested on the takes of another (e.g. new speech).

The report is a plain dict (JSON-ready): ``figures[policy][figure]`` holds the mean, std, min
and max over the folds (or over test takes for a split) of every figure in :data:`FIGURES`,
for each policy and for ``real`` (see :data:`FIGURES` for what ``real`` means per figure).
"""

from __future__ import annotations

import math
import platform
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from kinesics import __version__
from kinesics.errors import CaptureError, KinesicsError
from kinesics.evaluation import metrics as M

__all__ = ["FIGURES", "REPORT_FORMAT", "REPORT_VERSION", "evaluate_capture", "evaluate_split",
           "fold_takes"]

REPORT_FORMAT = "kinesics-evaluation"
REPORT_VERSION = 1
POLICIES = ("value", "greedy", "random")

#: Every figure of the report: (group, description). For the ``real`` row, responsiveness
#: figures are those of the held-out real motion itself (the ceiling), and distance figures
#: compare the *training* takes' real motion with the held-out real motion (the floor: how far
#: apart two real takes are).
FIGURES: dict[str, tuple[str, str]] = {
    "mi_bits": ("responsiveness", "I(voice feature combination; motion code), bits"),
    "mi_chance_bits": ("responsiveness", "its chance mean (codes circularly shifted), bits"),
    "mi_excess_bits": ("responsiveness", "MI minus its chance mean, bits"),
    "code_jsd_bits": ("responsiveness", "frequency-weighted Jensen-Shannon divergence of "
                      "p(code | features) from the held-out real motion's, bits (0 best)"),
    "posture_bacc": ("responsiveness", "balanced accuracy of the posture (mean per-state recall "
                     "over settled frames, pooled over takes); 1 / states for a motion that "
                     "ignores the voice"),
    "posture_share": ("responsiveness", "share of settled frames in the answer's posture state"),
    "posture_chance": ("responsiveness", "share expected from this motion's state frequencies "
                       "alone (states shuffled in time)"),
    "posture_constant": ("responsiveness", "share of the best constant posture"),
    "nod_precision": ("responsiveness", "detected nods within 0.5 s of an answer nod"),
    "nod_recall": ("responsiveness", "answer nods matched within 0.5 s"),
    "nod_f1": ("responsiveness", "F1 of nod timing within 0.5 s (of the answer's gesture kind: "
                                 "nods, chin lifts, shakes or tilts)"),
    "lag_up_s": ("responsiveness", "median lag of changes towards leaning in (s)"),
    "lag_down_s": ("responsiveness", "median lag of changes towards slumping (s)"),
    "nod_rate_per_min": ("responsiveness", "detected nods per minute"),
    "nod_f1_chance": ("responsiveness", "nod F1 of random timing with the same number of nods "
                      "(uniform onsets, mean of 20 draws): the random-timing baseline"),
    "lag_s": ("responsiveness", "median time from a change of the answer's posture to the "
              "motion first reaching the new state, s"),
    "lag_reached": ("responsiveness", "share of answer posture changes reached before the next"),
    "style_lag_s": ("responsiveness", "median time from a change of speaking style to the "
                    "motion first reaching the answer's state for that style, s"),
    "style_lag_reached": ("responsiveness", "share of style changes reached before the next"),
    "speed_w1_rel": ("naturalness", "per-joint Wasserstein-1 distance of angular speed "
                     "distributions from the held-out real motion's, relative to its mean "
                     "speed, mean over joints (0 best)"),
    "speed_ratio": ("naturalness", "mean angular speed over the held-out real motion's"),
    "jerk_ratio": ("naturalness", "mean |third derivative of joint positions| over the "
                   "held-out real motion's (1 best)"),
    "transition_jump_deg": ("naturalness", "largest per-frame rotation change of any joint "
                            "around transitions, degrees"),
    "transition_ratio": ("naturalness", "transition_jump_deg over the training motion's 99.9th "
                         "percentile per-frame rotation change (<= 1: no visible pop)"),
    "max_step_ratio": ("naturalness", "largest per-frame rotation change anywhere over the "
                       "training motion's 99.9th percentile"),
    "transitions_per_min": ("naturalness", "transition edges taken per minute"),
}


def _nan() -> float:
    return float("nan")


def fold_takes(n_takes: int, folds: int | None = None, seed: int = 0) -> list[list[int]]:
    """Held-out take indices per fold.

    ``folds`` defaults to leave-one-take-out, at most 5 folds. With ``folds == n_takes`` fold k
    holds take k; otherwise the takes are shuffled with ``seed`` and dealt round-robin.

    Raises
    ------
    KinesicsError
        Fewer than 2 takes, or ``folds`` outside ``2..n_takes``.
    """
    if n_takes < 2:
        raise CaptureError(f"cross-validation needs at least 2 takes, the capture has {n_takes}; "
                           "record more takes or evaluate on a separate test capture "
                           "(evaluate_split)")
    K = min(n_takes, 5) if folds is None else int(folds)
    if not 2 <= K <= n_takes:
        raise KinesicsError(f"folds must be between 2 and the number of takes ({n_takes}), "
                            f"got {folds}")
    if K == n_takes:
        return [[k] for k in range(n_takes)]
    order = np.random.default_rng(seed).permutation(n_takes)
    return [sorted(int(i) for i in order[k::K]) for k in range(K)]


# ----------------------------------------------------------------------------- answers
def _answers(capture) -> dict[str, tuple[Any, dict]]:
    """Known answers of the takes that have one (``NAME.answer.json``), checked in length."""
    from kinesics.synth.scripted import answer_path, load_answer

    out = {}
    for t in capture.takes:
        if not answer_path(capture.path, t.name).is_file():
            continue
        sched, meta = load_answer(capture.path, t.name)
        if len(sched.posture) != t.motion.n_frames or abs(sched.fps - t.motion.fps) > 1e-6:
            raise CaptureError(f"{answer_path(capture.path, t.name)}: the answer has "
                               f"{len(sched.posture)} frames at {sched.fps:g} fps, the take "
                               f"{t.motion.n_frames} at {t.motion.fps:g} fps")
        out[t.name] = (sched, meta)
    return out


def _posture_thresholds(takes, answers) -> tuple[float, float] | None:
    """Posture thresholds fitted on the training takes' real motion against their answers."""
    from kinesics.evaluation.measure import fit_posture_thresholds, posture_signal

    use = [t for t in takes if t.name in answers]
    if not use:
        return None
    sig = np.concatenate([posture_signal(t.motion) for t in use])
    post = np.concatenate([answers[t.name][0].posture for t in use])
    lo, hi = fit_posture_thresholds(sig, post, fps=use[0].motion.fps)
    return float(lo), float(hi)


# ----------------------------------------------------------------------------- one motion
def _motion_figures(motion, combos, codes, real_codes, n_codes, answer, th, fps,
                    starts=None, blend_frames=1, src_p999=1.0, real=None, seed=0,
                    keep=None) -> dict[str, Any]:
    """Figures of one motion (generated or real) on one held-out take."""
    from kinesics.evaluation.measure import classify_posture, detect_nods, posture_signal

    f: dict[str, Any] = {"_fps": float(fps)}
    mi = M.mi_with_chance(combos, codes, seed=seed)
    f["mi_bits"], f["mi_chance_bits"] = mi["mi_bits"], mi["chance_mean_bits"]
    f["mi_excess_bits"] = mi["excess_bits"]
    if real_codes is not None:
        f["code_jsd_bits"] = M.conditional_divergence(combos, codes, combos, real_codes, n_codes)
    minutes = motion.duration_s / 60.0
    if answer is not None and th is not None:
        sched, meta = answer
        sig = posture_signal(motion)
        states = classify_posture(sig, th)
        f["posture_share"] = M.state_share(states, sched.posture, fps)
        f["posture_bacc"] = M.state_balanced_accuracy(states, sched.posture, fps)
        f["_posture"] = (states, np.asarray(sched.posture))
        ch = M.state_chance(states, sched.posture, fps)
        f["posture_chance"], f["posture_constant"] = ch["independent"], ch["constant"]
        kind = ((meta.get("rule") or {}).get("nods") or {}).get("kind", "nod")
        nods = detect_nods(motion, kind=kind)
        f["_nods"] = (nods, np.asarray(sched.nods, dtype=float))
        f["nod_f1_chance"] = _random_timing_f1(len(nods), np.asarray(sched.nods, dtype=float),
                                               motion.duration_s, seed)
        f["nod_rate_per_min"] = len(nods) / minutes if minutes > 0 else _nan()
        fr, st = M.change_points(sched.posture)
        lag = M.response_lags(states, fr, st, fps)
        f["lag_s"], f["lag_reached"] = lag["median_s"], lag["reached_share"]
        # per direction: towards leaning in (a higher posture code) and towards slumping
        prev = np.asarray(sched.posture)[np.maximum(fr - 1, 0)]
        lags = np.asarray(lag["lags_s"], dtype=float)
        for key, sel in (("lag_up_s", st > prev), ("lag_down_s", st < prev)):
            ok = sel & np.isfinite(lags)
            f[key] = float(np.median(lags[ok])) if ok.any() else _nan()
        segs = (meta.get("speech") or {}).get("segments")
        if segs:
            fr, st = M.segment_changes(segs, sched.posture, fps)
            lag = M.response_lags(states, fr, st, fps)
            f["style_lag_s"], f["style_lag_reached"] = lag["median_s"], lag["reached_share"]
        if keep is not None:
            keep["posture_signal"] = sig
            keep["posture"] = states
            keep["nods"] = nods
    if real is not None:
        sd = M.speed_distance(motion, real)
        f["speed_w1_rel"], f["speed_ratio"] = sd["relative_w1"], sd["speed_ratio"]
        f["jerk_ratio"] = M.jerk(motion) / max(M.jerk(real), 1e-12)
        steps = M.rotation_steps(motion)
        f["max_step_ratio"] = (float(np.degrees(steps.max())) / src_p999
                               if steps.size else _nan())
    if starts is not None:
        jump = M.transition_jump(motion, starts, blend_frames)
        f["transition_jump_deg"] = jump
        f["transition_ratio"] = jump / src_p999
        f["transitions_per_min"] = len(starts) / minutes if minutes > 0 else _nan()
    return f


def _pool(items: list[dict[str, Any]]) -> dict[str, float]:
    """Mean of every figure over items (NaN-aware); nods pooled into one P/R/F1."""
    keys = sorted({k for it in items for k in it if not k.startswith("_")})
    out = {}
    for k in keys:
        vals = np.array([it.get(k, np.nan) for it in items], dtype=float)
        out[k] = float(np.nanmean(vals)) if np.any(np.isfinite(vals)) else _nan()
    posture = [it["_posture"] for it in items if "_posture" in it]
    if posture:  # per-state recalls pooled over the takes, then averaged
        out["posture_bacc"] = M.balanced_accuracy_pooled(posture, _fps_of(items))
    nods = [it["_nods"] for it in items if "_nods" in it]
    if nods:
        n_det = n_true = n_match = 0.0
        for det, truth in nods:
            s = _score_nods(det, truth)
            n_det += s["n_detected"]
            n_true += s["n_truth"]
            n_match += s["n_matched"]
        p = n_match / n_det if n_det else (1.0 if not n_true else 0.0)
        r = n_match / n_true if n_true else (1.0 if not n_det else 0.0)
        out["nod_precision"], out["nod_recall"] = p, r
        out["nod_f1"] = 2 * p * r / (p + r) if p + r > 0 else 0.0
    return out


def _random_timing_f1(n: int, truth: np.ndarray, duration_s: float, seed: int,
                      draws: int = 20) -> float:
    """Mean nod F1 of ``n`` uniformly random onsets against ``truth`` over ``draws`` draws."""
    rng = np.random.default_rng([int(seed), 77])
    return float(np.mean([_score_nods(np.sort(rng.uniform(0, duration_s, n)), truth)["f1"]
                          for _ in range(draws)]))


def _fps_of(items: list[dict[str, Any]]) -> float:
    fps = {it["_fps"] for it in items if "_fps" in it}
    if len(fps) != 1:
        raise KinesicsError(f"internal: pooled figures of takes at different rates {fps}")
    return fps.pop()


def _score_nods(detected, truth):
    from kinesics.evaluation.measure import score_nods

    return score_nods(detected, truth, 0.5)


# ----------------------------------------------------------------------------- one fold
def _evaluate_fold(model, train_takes, test_takes, answers: dict, policies: Sequence[str],
                   n_seeds: int, seed: int, progress: Callable[[str], None],
                   example: dict | None = None, diagnose: bool = False) -> dict[str, Any]:
    """Figures of every policy and of the real motion on the held-out takes of one fold (and
    with ``diagnose`` the ceilings of :func:`kinesics.evaluation.diagnose.fold_diagnosis`)."""
    from kinesics.graph.graph import TRANSITION
    from kinesics.motion import Motion
    from kinesics.runtime import ListenerSession

    fps = model.fps_
    runtime = model.compile()
    th = _posture_thresholds(train_takes, answers)
    src_p999 = M.rotation_change_p999([t.motion for t in train_takes])
    n_codes = int(model.codes_.n_codes)
    train_real = [t.motion for t in train_takes]
    train_codes = np.asarray(model.codes_.labels_)
    train_combos = np.asarray(model.train_index_)
    per_policy: dict[str, list[dict[str, Any]]] = {p: [] for p in ("real", *policies)}
    per_take: dict[str, dict[str, dict[str, float]]] = {}
    for ti, take in enumerate(test_takes):
        combos = model.feature_combinations(take.features)
        real = take.motion
        real_codes = model.codes_.transform(real)
        answer = answers.get(take.name)
        keep_ex = example is not None and ti == 0
        ex_real: dict[str, Any] | None = {} if keep_ex else None
        rf = _motion_figures(real, combos, real_codes, None, n_codes, answer, th, fps,
                             seed=seed, keep=ex_real)
        # distances of the training takes' real motion from this held-out take (the floor)
        rf["code_jsd_bits"] = M.conditional_divergence(train_combos, train_codes, combos,
                                                       real_codes, n_codes)
        sd = M.speed_distance(train_real, real)
        rf["speed_w1_rel"], rf["speed_ratio"] = sd["relative_w1"], sd["speed_ratio"]
        rf["jerk_ratio"] = M.jerk(train_real) / max(M.jerk(real), 1e-12)
        steps = M.rotation_steps(real)
        rf["max_step_ratio"] = float(np.degrees(steps.max())) / src_p999
        per_policy["real"].append(rf)
        take_rows = {"real": _pool([rf])}
        ex_pol: dict[str, Any] = {}
        for pol in policies:
            runs = []
            for s in range(int(n_seeds)):
                session = ListenerSession(runtime, pol, seed=seed + 1000 * s + 17 * ti)
                block = session.push_features(take.features.values)
                gen = Motion(runtime.skeleton, block.translations, block.rotations, fps)
                starts = np.flatnonzero(block.decision & (block.kind == TRANSITION))
                keep = {} if (keep_ex and s == 0) else None
                g = _motion_figures(gen, combos, model.codes_.transform(gen), real_codes,
                                    n_codes, answer, th, fps, starts=starts,
                                    blend_frames=int(model.graph_.blend_frames),
                                    src_p999=src_p999, real=real, seed=seed, keep=keep)
                runs.append(g)
                if keep is not None:
                    ex_pol[pol] = keep
            per_policy[pol].extend(runs)
            take_rows[pol] = _pool(runs)
        per_take[take.name] = take_rows
        if keep_ex:
            example.update(_example(model, take, combos, answer, th, ex_real, ex_pol))
        progress(f"  {take.name}: " + "  ".join(
            f"{p} {take_rows[p].get('posture_share', math.nan):.2f}"
            for p in ("real", *policies)) + " (posture share)")
    figures = {p: _pool(items) for p, items in per_policy.items()}
    out = {"figures": figures, "takes": per_take,
           "posture_thresholds": list(th) if th is not None else None,
           "source_rotation_p999_deg": src_p999}
    if diagnose:
        from kinesics.evaluation.diagnose import fold_diagnosis

        missing = [t.name for t in (*train_takes, *test_takes) if t.name not in answers]
        if missing or th is None:
            raise CaptureError(f"the diagnosis needs a known answer for every take; missing "
                               f"for {', '.join(missing)}")
        vb = figures.get("value", {}).get("posture_bacc")
        keep: dict = {}
        out["diagnosis"] = fold_diagnosis(model, runtime, train_takes, test_takes, answers, th,
                                          vb, n_seeds, seed, keep=keep)
        out["_diagnosis_pairs"] = keep
    out["_posture_pairs"] = {p: [it["_posture"] for it in items if "_posture" in it]
                             for p, items in per_policy.items()}
    return out


def _example(model, take, combos, answer, th, ex_real, ex_pol) -> dict[str, Any]:
    """Time series of one held-out take for the report's timeline plot."""
    q = model.quantizer_
    sel = [int(d) for d in q.selected_]
    names = list(take.features.names)
    ex: dict[str, Any] = {
        "take": take.name, "fps": float(take.motion.fps),
        "feature_names": [names[d] for d in sel],
        "features": [take.features.values[:, d].tolist() for d in sel],
        "thresholds": [[float(x) for x in th_] for th_ in q.thresholds_],
        "combinations": np.asarray(combos).tolist(),
        "posture_thresholds": list(th) if th is not None else None,
    }
    if answer is not None:
        ex["answer_posture"] = np.asarray(answer[0].posture).astype(int).tolist()
        ex["answer_nods"] = [float(x) for x in answer[0].nods]
    if ex_real:
        ex["real_posture"] = np.asarray(ex_real["posture"]).astype(int).tolist()
        ex["real_nods"] = [float(x) for x in ex_real["nods"]]
    ex["policies"] = {p: {"posture": np.asarray(v["posture"]).astype(int).tolist(),
                          "nods": [float(x) for x in v["nods"]]}
                      for p, v in ex_pol.items() if "posture" in v}
    return ex


# ----------------------------------------------------------------------------- aggregation
def _spread(values: Sequence[float]) -> dict[str, Any]:
    v = np.asarray([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    if not len(v):
        return {"mean": None, "std": None, "min": None, "max": None, "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std()), "min": float(v.min()),
            "max": float(v.max()), "n": int(len(v))}


def _aggregate(units: list[dict[str, dict[str, float]]], rows: Sequence[str]) -> dict:
    return {p: {k: _spread([u[p].get(k, math.nan) for u in units if p in u]) for k in FIGURES}
            for p in rows}


def _bars(figures: dict) -> dict[str, Any]:
    """The bars of responsiveness and naturalness, checked on the mean over folds.

    Responsiveness: posture balanced accuracy of ``value`` >= 0.85 and >= ``random`` + 0.30,
    median posture lag <= 1.0 s, nod F1 >= 0.6 (the random-timing baseline is the ``random``
    row's nod F1).

    Naturalness "within 20% of the real motion's": the mean angular speed and the jerk within
    20% of the held-out real motion's, the speed-distribution distance at most 1.2 times the
    distance between two real takes (the ``real`` row's floor; 0.2-0.3 on ReActIdle, so an
    absolute 0.2 would fail the real motion itself), and transition pops at most 1.2 times the
    source's 99.9th percentile per-frame rotation change.
    """
    def m(p, k):
        return (figures.get(p, {}).get(k) or {}).get("mean")

    out: dict[str, Any] = {}
    floor = m("real", "speed_w1_rel")
    w1 = m("value", "speed_w1_rel")
    vb, rb = m("value", "posture_bacc"), m("random", "posture_bacc")
    checks = [
        ("value posture_bacc >= 0.85", vb, lambda x: x >= 0.85),
        ("value posture_bacc >= random + 0.30", None if vb is None or rb is None else vb - rb,
         lambda x: x >= 0.30),
        ("value lag_s <= 1.0", m("value", "lag_s"), lambda x: x <= 1.0),
        ("value nod_f1 >= 0.6", m("value", "nod_f1"), lambda x: x >= 0.6),
        ("value speed_ratio within 20% of 1", m("value", "speed_ratio"),
         lambda x: abs(x - 1) <= 0.2),
        ("value jerk_ratio within 20% of 1", m("value", "jerk_ratio"),
         lambda x: abs(x - 1) <= 0.2),
        ("value speed_w1_rel <= 1.2 x real floor",
         None if w1 is None or not floor else w1 / floor, lambda x: x <= 1.2),
        ("value transition_ratio <= 1.2", m("value", "transition_ratio"), lambda x: x <= 1.2),
    ]
    for name, val, ok in checks:
        out[name] = {"value": val, "pass": None if val is None else bool(ok(val))}
    return out


def _versions() -> dict[str, str]:
    import scipy

    v = {"kinesics": __version__, "python": platform.python_version(), "numpy": np.__version__,
         "scipy": scipy.__version__}
    try:
        import parselmouth

        v["praat-parselmouth"] = parselmouth.__version__
    except (ImportError, AttributeError):  # pragma: no cover
        pass
    return v


def _model_info(model) -> dict[str, Any]:
    s = model.summary()
    keep = ("takes", "frames", "nodes", "edges", "transition_edges", "features",
            "feature_combinations", "mi_table", "sweeps", "sigma", "seconds")
    return {k: s[k] for k in keep if k in s}


def _settings(settings, seed: int):
    from kinesics.model import TrainSettings

    return settings if settings is not None else TrainSettings(seed=seed)


def _check_policies(policies: Sequence[str]) -> tuple[str, ...]:
    pols = tuple(policies)
    bad = [p for p in pols if p not in POLICIES]
    if bad or not pols:
        raise KinesicsError(f"unknown policy {bad[0] if bad else None!r}: expected some of "
                            f"{', '.join(POLICIES)}")
    return pols


# ----------------------------------------------------------------------------- public
def evaluate_capture(capture_dir, folds: int | None = None, seed: int = 0,
                     policies: Sequence[str] = POLICIES, settings=None,
                     progress: Callable[[str], None] | None = None, n_seeds: int = 3,
                     capture=None, diagnose: bool = False) -> dict[str, Any]:
    """Cross-validate a listener model on a capture: leave takes out, train, generate, compare.

    Parameters
    ----------
    capture_dir : path
        A capture folder (:func:`kinesics.capture.load_capture`); known answers
        ``NAME.answer.json`` beside the takes are used when present.
    folds : int, optional
        Number of folds over takes, ``2..n_takes``; default leave-one-take-out, at most 5.
    seed : int
        Seeds the fold split, the controllers and the chance baselines (the model's own seed is
        ``settings.seed``; default ``seed``).
    policies : sequence of str
        Some of ``value``, ``greedy``, ``random``.
    settings : kinesics.model.TrainSettings, optional
        Training settings of every fold's model.
    progress : callable, optional
        Called with one line per step.
    n_seeds : int
        Controller seeds per policy and held-out take.
    capture : kinesics.capture.Capture, optional
        The capture already loaded from ``capture_dir`` (skips loading it again).
    diagnose : bool
        Also measure each step's ceiling per fold (:mod:`kinesics.evaluation.diagnose`;
        needs known answers): ``report["diagnosis"]``.

    Returns
    -------
    dict
        The report: ``figures[row][figure] = {mean, std, min, max, n}`` over folds for rows
        ``real`` and each policy (figures in :data:`FIGURES`), ``folds`` (per fold: train and
        test takes, the model summary, figures per row and per held-out take), ``bars``,
        ``example`` (time series of one held-out take), ``settings``, ``versions``, timings.
    """
    from kinesics.capture import load_capture
    from kinesics.model import ListenerModel, fit_features

    say = progress or (lambda m: None)
    pols = _check_policies(policies)
    t_start = time.perf_counter()
    s = _settings(settings, seed)
    cap = capture if capture is not None else load_capture(capture_dir)
    cap = fit_features(cap, s)
    answers = _answers(cap)
    splits = fold_takes(len(cap.takes), folds, seed)
    units, details = [], []
    example: dict[str, Any] = {}
    for k, test_idx in enumerate(splits):
        test = [cap.takes[i] for i in test_idx]
        train = [t for i, t in enumerate(cap.takes) if i not in test_idx]
        say(f"fold {k + 1}/{len(splits)}: train on {len(train)} takes, hold out "
            f"{', '.join(t.name for t in test)}")
        t0 = time.perf_counter()
        model = ListenerModel(s).fit(cap.subset([t.name for t in train]))
        fit_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = _evaluate_fold(model, train, test, answers, pols, n_seeds, seed + k, say,
                             example if k == 0 else None, diagnose=diagnose)
        if diagnose:
            say("  ceilings: " + "  ".join(f"{n} {v:.2f}" for n, v in res["diagnosis"].items()))
        units.append(res["figures"])
        details.append({"fold": k, "train": [t.name for t in train],
                        "test": [t.name for t in test], "model": _model_info(model),
                        "fit_s": fit_s, "evaluate_s": time.perf_counter() - t0, **res})
    figures = _aggregate(units, ("real", *pols))
    rep = _report(str(cap.path), [t.name for t in cap.takes], bool(answers), pols, s, seed,
                  n_seeds, figures, details, example, "folds", time.perf_counter() - t_start,
                  n_folds=len(splits))
    # balanced accuracy pooled over every held-out frame of every fold (and seed): per-state
    # recalls over all held-out voices together, steadier than a mean of per-fold values
    fps_all = float(cap.takes[0].fps)
    rep["pooled"] = pooled = _pool_folds(details, ("real", *pols), fps_all)
    if diagnose:
        diags = [d["diagnosis"] for d in details]
        names = sorted({n for d in diags for n in d})
        pd: dict[str, float] = {}
        for n in ("feature_ceiling", "all_features_ceiling", "state_value", "state_argmax"):
            pairs = [pr for d in details for pr in d["_diagnosis_pairs"].get(n, [])]
            if pairs:
                pd[n] = M.balanced_accuracy_pooled(pairs, fps_all)
        if "value" in pooled and pd.get("feature_ceiling"):
            pd["value"] = pooled["value"]["posture_bacc"]
            pd["retention"] = pd["value"] / pd["feature_ceiling"]
        for d in details:
            d.pop("_diagnosis_pairs", None)
        rep["diagnosis"] = {"figures": {n: _spread([d.get(n, math.nan) for d in diags])
                                        for n in names},
                            "pooled": pd,
                            "folds": [{"test": d["test"], "figures": d["diagnosis"]}
                                      for d in details]}
    return rep


def evaluate_split(train_dir, test_dir, seed: int = 0, policies: Sequence[str] = POLICIES,
                   settings=None, progress: Callable[[str], None] | None = None,
                   n_seeds: int = 3, model=None) -> dict[str, Any]:
    """Train on one capture (or use ``model``) and evaluate on every take of another.

    Same figures as :func:`evaluate_capture`; the spread is over the test takes. Posture
    thresholds are fitted on the training capture's real motion against its answers.

    Parameters
    ----------
    train_dir, test_dir : path
        Capture folders (the test takes' known answers, when present, must follow the same
        rule as the training takes', e.g. built with the training capture's resolved rule).
    model : ListenerModel, optional
        A model already trained on ``train_dir`` (skips training).
    """
    from kinesics.capture import load_capture
    from kinesics.model import ListenerModel, fit_features

    say = progress or (lambda m: None)
    pols = _check_policies(policies)
    t_start = time.perf_counter()
    s = model.settings if model is not None else _settings(settings, seed)
    train_cap = fit_features(load_capture(train_dir), s)
    prosody = model.prosody_ if model is not None else train_cap.prosody
    test_cap = load_capture(test_dir).with_features(prosody)
    answers = {**_answers(train_cap), **_answers(test_cap)}
    clash = set(train_cap.names) & set(test_cap.names)
    if clash:
        raise CaptureError(f"train and test captures share take names {sorted(clash)}; "
                           "give the test takes other names")
    t0 = time.perf_counter()
    if model is None:
        say(f"train on {len(train_cap.takes)} takes of {train_cap.path}")
        model = ListenerModel(s).fit(train_cap)
    fit_s = time.perf_counter() - t0
    units, details = [], []
    example: dict[str, Any] = {}
    for k, take in enumerate(test_cap.takes):
        t0 = time.perf_counter()
        res = _evaluate_fold(model, list(train_cap.takes), [take], answers, pols, n_seeds,
                             seed + k, say, example if k == 0 else None)
        units.append(res["figures"])
        details.append({"fold": k, "train": list(train_cap.names), "test": [take.name],
                        "model": _model_info(model) if k == 0 else None,
                        "fit_s": fit_s if k == 0 else 0.0,
                        "evaluate_s": time.perf_counter() - t0, **res})
    figures = _aggregate(units, ("real", *pols))
    rep = _report(str(test_cap.path), list(test_cap.names), bool(_answers(test_cap)), pols,
                  model.settings, seed, n_seeds, figures, details, example, "test takes",
                  time.perf_counter() - t_start, n_folds=len(units))
    rep["train_capture"] = str(train_cap.path)
    rep["pooled"] = _pool_folds(details, ("real", *pols), model.fps_)
    return rep


def _pool_folds(details: list[dict], rows, fps: float) -> dict[str, dict[str, float]]:
    """Balanced accuracy pooled over every held-out frame of every fold and seed (per-state
    recalls over all held-out voices together: steadier than a mean of per-fold values, whose
    minority states may last seconds). Takes the folds' posture pairs out of ``details``."""
    pooled: dict[str, dict[str, float]] = {}
    for row in rows:
        pairs = [pr for d in details for pr in d.get("_posture_pairs", {}).get(row, [])]
        if pairs:
            pooled[row] = {"posture_bacc": M.balanced_accuracy_pooled(pairs, fps)}
    for d in details:
        d.pop("_posture_pairs", None)
    return pooled


def _report(path, takes, has_answer, pols, settings, seed, n_seeds, figures, details,
            example, spread_over, seconds, n_folds) -> dict[str, Any]:
    return {
        "format": REPORT_FORMAT, "version": REPORT_VERSION,
        "capture": path, "takes": takes, "has_answer": has_answer,
        "policies": list(pols), "rows": ["real", *pols], "seed": int(seed),
        "n_seeds": int(n_seeds), "n_folds": int(n_folds), "spread_over": spread_over,
        "settings": settings.to_dict(),
        "versions": _versions(),
        "figure_descriptions": {k: {"group": g, "description": d}
                                for k, (g, d) in FIGURES.items()},
        "figures": figures,
        "bars": _bars(figures),
        "folds": details,
        "example": example,
        "seconds": seconds,
        "capture_path": str(Path(path)),
    }
