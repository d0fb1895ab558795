"""Which step of the method limits a listener? Ceilings per step on a capture with known answers.

For every fold (takes left out as in :func:`kinesics.evaluation.evaluate_capture`) the method
is run as usual and, beside it, with one step replaced by an oracle, so that the gap each step
leaves is measured rather than guessed:

features / quantization
    ``combo_oracle``: the best posture share *any* policy that reacts only to the current
    feature combination can reach: each combination is mapped to the posture the training
    answers hold most often under it, applied to the held-out combinations (no motion at all).
    ``rule_dim_oracle``: the same with the rule's own voice dimension cut at the quantizer's
    MI threshold for it (is the selection or the threshold the problem?).
    ``nod_cue_excess_bits``: MI between the combination and "an answer nod starts within
    0.5 s", minus its chance mean (do the features carry the nod cue at all?).
graph + value function + choice rule, with perfect features
    The known answer's posture (3 states) replaces the voice features: ``V0`` and ``V*`` are
    computed by :class:`kinesics.learn.value.ValueFunction` from the training answers, and the
    model's own graph and controller play them. ``state_value`` / ``state_greedy``: the method's
    choice rule (``P_max``); ``state_argmax``: always take the best edge; ``state_lead_*``:
    the same told the answer ``lead_s`` ahead (a posture change takes the motion about a
    second, and the voice features lead the answer by the rule's own delay, so the plain state
    oracle starts late). The gap between ``combo_oracle`` and these says what the graph and
    the choice rule cost.
choice rule with the learned features
    ``value_argmax``: the model's own ``V*`` with an always-take-the-best choice.
nods with perfect features
    ``nod_oracle_f1``: features = (answer posture, "a nod starts within the next clip"), argmax
    choice: can the graph place nods when it is told when.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from kinesics.evaluation import metrics as M
from kinesics.evaluation.run import _answers, _posture_thresholds, _spread, fold_takes

__all__ = ["diagnose_capture"]


def _majority_map(keys: np.ndarray, states: np.ndarray, n_keys: int) -> np.ndarray:
    """Most frequent state per key (states in -1..1); unseen keys get the overall majority."""
    counts = np.zeros((n_keys, 3))
    np.add.at(counts, (keys, states + 1), 1.0)
    overall = int(np.argmax(counts.sum(axis=0)))
    best = np.argmax(counts, axis=1)
    best[counts.sum(axis=1) == 0] = overall
    return best - 1


def _nod_window(nods: np.ndarray, T: int, fps: float, ahead_s: float) -> np.ndarray:
    """1 where an answer nod starts within ``[t, t + ahead_s)``."""
    due = np.zeros(T, dtype=np.int64)
    for t in np.asarray(nods, dtype=float):  # one slice per nod
        b = int(round(t * fps))
        a = max(0, b - int(round(ahead_s * fps)))
        due[a:max(a, min(b, T))] = 1
    return due


def _ahead(states: np.ndarray, n: int) -> np.ndarray:
    """``states`` shifted ``n`` frames earlier (the last state held at the end), int64."""
    s = np.asarray(states, dtype=np.int64)
    if n <= 0 or len(s) == 0:
        return s.copy()
    return np.concatenate([s[n:], np.full(min(n, len(s)), s[-1])])[:len(s)]


def state_reach_s(table, node_state: np.ndarray, fps: float) -> dict[str, float]:
    """How fast the graph can reach each posture state: shortest playing time, seconds, from
    every node in another state to the nearest node in the target state (Dijkstra over edges
    weighted by the frames they play).

    Parameters
    ----------
    table : kinesics.learn.value.EdgeTable
    node_state : ndarray of int, shape (N,)
        Posture state of each node (e.g. the training answer's majority over the node's
        continuation clip).
    fps : float

    Returns
    -------
    dict
        ``median_s``, ``mean_s``, ``p90_s`` over (node, other state) pairs and
        ``unreachable_share`` of those pairs.
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    N = table.n_nodes
    w = np.asarray(table.duration_frames, dtype=float) / fps
    # reversed graph: distances *to* the targets
    g = csr_matrix((w, (np.asarray(table.next_node), np.asarray(table.src))), shape=(N, N))
    out = []
    for st in np.unique(node_state):  # 3 states at most
        targets = np.flatnonzero(node_state == st)
        d = dijkstra(g, directed=True, indices=targets, min_only=True)
        out.append(d[node_state != st])
    d = np.concatenate(out) if out else np.zeros(0)
    ok = np.isfinite(d)
    nan = float("nan")
    return {"median_s": float(np.median(d[ok])) if ok.any() else nan,
            "mean_s": float(np.mean(d[ok])) if ok.any() else nan,
            "p90_s": float(np.percentile(d[ok], 90)) if ok.any() else nan,
            "unreachable_share": float(1 - ok.mean()) if len(d) else nan}


def _play(runtime, values, p_t, combos, seed, rule):
    """Play ``combos`` on the model's graph with another value table and choice rule."""
    from kinesics.motion import Motion
    from kinesics.runtime import ListenerSession

    rt = runtime.with_values({"value": values}, p_t)
    session = ListenerSession(rt, rule, seed=seed)
    block = session.push_combinations(np.asarray(combos, dtype=np.int64))
    return Motion(rt.skeleton, block.translations, block.rotations, rt.fps), session


def diagnose_capture(capture_dir, folds: int | None = None, seed: int = 0, settings=None,
                     n_seeds: int = 3, progress: Callable[[str], None] | None = None,
                     capture=None, lead_s: float = 1.0) -> dict[str, Any]:
    """Ceilings of each step of the method on a capture with known answers (module notes).

    Returns
    -------
    dict
        ``figures[name] = {mean, std, min, max, n}`` over folds for every ceiling, ``folds``
        (per fold: the selected features, the rule's dimension, figures) and
        ``mean_decision_s`` (mean time between the controller's choices).
    """
    from kinesics.capture import load_capture
    from kinesics.evaluation.measure import classify_posture, detect_nods, posture_signal
    from kinesics.model import ListenerModel, TrainSettings, fit_features
    from kinesics.runtime import ArgmaxRule

    say = progress or (lambda m: None)
    s = settings if settings is not None else TrainSettings(seed=seed)
    cap = fit_features(capture if capture is not None else load_capture(capture_dir), s)
    answers = _answers(cap)
    if len(answers) != len(cap.takes):
        from kinesics.errors import CaptureError

        raise CaptureError(f"{cap.path}: diagnosis needs a known answer for every take "
                           f"({len(answers)} of {len(cap.takes)} have one)")
    rule = answers[cap.takes[0].name][1].get("rule") or {}
    rule_dim = (rule.get("posture") or {}).get("feature")
    units, details = [], []
    for k, test_idx in enumerate(fold_takes(len(cap.takes), folds, seed)):
        test = [cap.takes[i] for i in test_idx]
        train = [t for i, t in enumerate(cap.takes) if i not in test_idx]
        say(f"diagnose fold {k + 1}: hold out {', '.join(t.name for t in test)}")
        model = ListenerModel(s).fit(cap.subset([t.name for t in train]))
        runtime = model.compile()
        method = s.choice_rule()
        fps = model.fps_
        q = model.quantizer_
        th = _posture_thresholds(train, answers)
        tr_post = np.concatenate([answers[t.name][0].posture for t in train]).astype(np.int64)
        tr_combo = np.asarray(model.train_index_)
        groups = np.concatenate([np.full(t.motion.n_frames, i) for i, t in enumerate(train)])
        names = list(train[0].features.names)
        d_rule = names.index(rule_dim) if rule_dim in names else None
        # state-oracle value functions (perfect posture features)
        tab = model.table_
        vf = s.value_function()
        vf.fit(tab, (tr_post + 1)[:, None], np.arange(3)[:, None], tr_post + 1, groups)
        # the same told the answer lead_s ahead (the motion needs time to change posture)
        lead = int(round(lead_s * fps))
        tr_lead = np.concatenate([_ahead(answers[t.name][0].posture, lead) for t in train])
        vf_lead = s.value_function()
        vf_lead.fit(tab, (tr_lead + 1)[:, None], np.arange(3)[:, None], tr_lead + 1, groups)
        # nod oracle: (posture, nod due within the next clip) -> 6 combinations
        clip_s = float(np.median(tab.duration_frames)) / fps
        tr_due = np.concatenate([_nod_window(answers[t.name][0].nods, t.motion.n_frames, fps,
                                             clip_s) for t in train])
        nod_levels = np.stack([tr_post + 1, tr_due], axis=1)
        nod_combos = np.array([[a, b] for a in range(3) for b in range(2)])
        vf_nod = s.value_function()
        vf_nod.fit(tab, nod_levels, nod_combos, nod_levels[:, 0] * 2 + nod_levels[:, 1], groups)
        # node states: the training answer's majority over each node's continuation clip
        node_state = np.zeros(tab.n_nodes, dtype=np.int64)
        for n_ in range(tab.n_nodes):  # one short slice per node
            c = int(tab.continuation[n_])
            if c >= 0:
                seg = tr_post[tab.motion_start[c]:tab.motion_stop[c]]
                node_state[n_] = int(np.argmax(np.bincount(seg + 1, minlength=3))) - 1
        reach = state_reach_s(tab, node_state, fps)
        combo_map = _majority_map(tr_combo, tr_post, q.n_combinations_)
        if d_rule is not None:
            cuts = np.asarray(q.all_thresholds_[d_rule], dtype=float)
            tr_vals = np.concatenate([t.features.values[:, d_rule] for t in train])
            dim_map = _majority_map(np.searchsorted(cuts, tr_vals, side="right"), tr_post,
                                    len(cuts) + 1)
        rows: list[dict[str, float]] = []
        decision_s = []
        for ti, take in enumerate(test):
            sched = answers[take.name][0]
            truth = sched.posture
            combos = model.feature_combinations(take.features)
            f: dict[str, Any] = {}
            f["combo_oracle"] = M.state_share(combo_map[combos], truth, fps)
            if d_rule is not None:
                lv = np.searchsorted(cuts, take.features.values[:, d_rule], side="right")
                f["rule_dim_oracle"] = M.state_share(dim_map[lv], truth, fps)
            due = _nod_window(sched.nods, len(truth), fps, 0.5)
            f["nod_cue_excess_bits"] = M.mi_with_chance(combos, due, seed=seed)["excess_bits"]
            state = (np.asarray(truth, dtype=np.int64) + 1)
            due_clip = _nod_window(sched.nods, len(truth), fps, clip_s)
            argmax = ArgmaxRule()
            plays = {
                "value": (model.value_.V_, model.value_.p_t_, combos, method),
                "value_argmax": (model.value_.V_, model.value_.p_t_, combos, argmax),
                "state_greedy": (vf.V0_, vf.p_t_, state, method),
                "state_value": (vf.V_, vf.p_t_, state, method),
                "state_argmax": (vf.V_, vf.p_t_, state, argmax),
                "state_lead_value": (vf_lead.V_, vf_lead.p_t_, _ahead(truth, lead) + 1, method),
                "state_lead_argmax": (vf_lead.V_, vf_lead.p_t_, _ahead(truth, lead) + 1,
                                      argmax),
                "nod_oracle": (vf_nod.V0_, vf_nod.p_t_, state * 2 + due_clip, argmax),
            }
            for sd in range(int(n_seeds)):
                g: dict[str, float] = dict(f)
                for name, (vals, p_t, cmb, rule_) in plays.items():
                    motion, ctl = _play(runtime, vals, p_t, cmb, seed + 1000 * sd + ti, rule_)
                    st = classify_posture(posture_signal(motion), th)
                    g[f"{name}_share"] = M.state_share(st, truth, fps)
                    if name in ("value", "nod_oracle"):
                        g[f"{name}_f1"] = _f1(detect_nods(motion), sched.nods)
                    if name == "value":
                        decision_s.append(len(combos) / fps / max(ctl.n_decisions, 1))
                rows.append(g)
        fig = {key: float(np.nanmean([r.get(key, np.nan) for r in rows]))
               for key in sorted({k for r in rows for k in r})}
        fig["graph_reach_median_s"] = reach["median_s"]
        fig["graph_reach_p90_s"] = reach["p90_s"]
        fig["clip_s"] = clip_s
        units.append(fig)
        details.append({"fold": k, "test": [t.name for t in test],
                        "selected": list(q.selected_names_), "rule_dim": rule_dim,
                        "thresholds": [list(map(float, x)) for x in q.thresholds_],
                        "figures": fig,
                        "mean_decision_s": float(np.mean(decision_s)) if decision_s else None})
        say("  " + "  ".join(f"{k_} {v:.2f}" for k_, v in fig.items()))
    keys = sorted({k for u in units for k in u})
    return {"capture": str(cap.path), "rule_dim": rule_dim,
            "figures": {k: _spread([u.get(k, np.nan) for u in units]) for k in keys},
            "folds": details}


def _f1(detected: np.ndarray, truth: np.ndarray) -> float:
    from kinesics.evaluation.measure import score_nods

    return float(score_nods(detected, truth, 0.5)["f1"])


def format_diagnosis(diag: dict[str, Any], order: Sequence[str] | None = None) -> str:
    """One line per ceiling: mean +- std [min, max]."""
    names = list(order) if order else list(diag["figures"])
    lines = []
    for n in names:
        s = diag["figures"].get(n)
        if not s or s["mean"] is None:
            continue
        lines.append(f"  {n:<22} {s['mean']:.3f} +- {s['std']:.3f} "
                     f"[{s['min']:.3f}, {s['max']:.3f}]")
    return "\n".join(lines)
