"""Which step of the method loses what: ceilings per step on a capture with known answers.

:func:`fold_diagnosis` runs beside :func:`kinesics.evaluation.evaluate_capture` (``diagnose=
True``, ``kinesics evaluate --diagnose``) on every fold's model, so that the loss of each step
is measured rather than guessed. Posture is scored by balanced accuracy (mean per-state recall,
pooled over the held-out takes): a character that holds the majority posture gets 1 / states.

features
    ``feature_ceiling``: the best balanced accuracy any fixed map from the model's *selected,
    quantized* feature combination to a posture reaches on the held-out takes: the map
    ``combination (at time t - lag) -> posture (at t)`` that is best for balanced accuracy on
    the training takes (per combination, the posture whose frames it covers the largest share
    of), at the lag (0..``max_lag_s``) best on the training takes.
    ``all_features_ceiling``: the same for a fixed map with as many cells from *all* candidate
    feature columns (a balanced decision tree with that many leaves, fitted on the training
    takes at its own best lag): how much the selection and the thresholds leave on the table.
    ``retention``: the ``value`` policy's balanced accuracy divided by ``feature_ceiling``:
    what the graph, the value function and the choice rule keep of what the features know.
graph + value function + choice rule, with perfect features
    The known answer's posture (3 states) replaces the voice features: ``V0`` and ``V*`` are
    computed from the training answers on the model's own graph and played with the model's
    choice rule (``state_value``) and always taking the best edge (``state_argmax``).
    ``graph_reach_median_s`` / ``graph_reach_p90_s``: shortest playing time from a node in one
    posture to the nearest node in another (Dijkstra over the edges' durations).
nods
    ``nod_cue_excess_bits``: MI between the feature combination and "an answer nod starts
    within 0.5 s", minus its chance mean.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from kinesics.evaluation import metrics as M

__all__ = ["bacc_map", "fold_diagnosis", "format_diagnosis", "lagged", "state_reach_s"]

#: Figures of :func:`fold_diagnosis`, in print order.
DIAGNOSIS_FIGURES = ("value_bacc", "feature_ceiling", "retention", "all_features_ceiling",
                     "feature_lag_s", "state_value_bacc", "state_argmax_bacc",
                     "graph_reach_median_s", "graph_reach_p90_s", "clip_s",
                     "nod_cue_excess_bits")


def bacc_map(keys: np.ndarray, states: np.ndarray, n_keys: int) -> np.ndarray:
    """The map ``key -> state`` best for balanced accuracy on these frames.

    For every key, the state whose frames it covers the largest share of
    (``count(key, s) / count(s)``); a key never seen gets the most frequent state.

    Parameters
    ----------
    keys : ndarray of int, shape (T,)
        In ``0..n_keys-1``.
    states : ndarray of int, shape (T,)
        Posture states in -1..1.

    Returns
    -------
    ndarray of int, shape (n_keys,)
    """
    keys = np.asarray(keys, dtype=np.int64)
    st = np.asarray(states, dtype=np.int64) + 1
    counts = np.zeros((n_keys, 3))
    np.add.at(counts, (keys, st), 1.0)
    totals = counts.sum(axis=0)
    share = counts / np.where(totals > 0, totals, 1.0)
    share[:, totals == 0] = -1.0  # a state absent from the data is never predicted
    best = np.argmax(share, axis=1)
    best[counts.sum(axis=1) == 0] = int(np.argmax(totals))
    return best - 1


def lagged(x: np.ndarray, lag: int, lengths: Sequence[int]) -> np.ndarray:
    """``x`` delayed by ``lag`` frames inside each take (the first ``lag`` frames of a take
    repeat its first value): row ``t`` holds ``x[t - lag]``."""
    out = np.empty_like(x)
    a = 0
    for n in lengths:  # one slice per take
        seg = x[a:a + n]
        if lag <= 0 or n == 0:
            out[a:a + n] = seg
        else:
            k = min(lag, n)
            out[a:a + k] = seg[:1]
            out[a + k:a + n] = seg[:n - k]
        a += n
    return out


def _lags(fps: float, max_lag_s: float) -> list[int]:
    step = max(1, int(round(0.1 * fps)))
    return list(range(0, int(round(max_lag_s * fps)) + 1, step))


def _best_lag_map(keys, post, lengths, n_keys, lags):
    """(lag, map) with the best in-sample balanced accuracy over ``lags``."""
    best = (-1.0, 0, None)
    for L in lags:
        k = lagged(keys, L, lengths)
        mp = bacc_map(k, post, n_keys)
        score = M.balanced_accuracy_pooled([(mp[k], post)], 1.0, settle_s=0.0)
        if score > best[0] + 1e-12:
            best = (score, L, mp)
    return best[1], best[2]


def _tree_ceiling(tr_x, tr_post, tr_len, te_x, te_post, te_len, n_leaves, lags, fps, seed,
                  keep=None):
    """Balanced accuracy on the test takes of a balanced decision tree with ``n_leaves``
    leaves over all candidate features, at its best training lag."""
    from sklearn.tree import DecisionTreeClassifier

    min_leaf = max(1, int(round(1.0 * fps)))
    best = (-1.0, None, 0)
    for L in lags:
        x = lagged(tr_x, L, tr_len)
        tree = DecisionTreeClassifier(max_leaf_nodes=max(2, int(n_leaves)),
                                      class_weight="balanced", min_samples_leaf=min_leaf,
                                      random_state=seed).fit(x, tr_post)
        score = M.balanced_accuracy_pooled([(tree.predict(x), tr_post)], 1.0, settle_s=0.0)
        if score > best[0] + 1e-12:
            best = (score, tree, L)
    _, tree, L = best
    pred = tree.predict(lagged(te_x, L, te_len))
    return _pooled(pred, te_post, te_len, fps, keep, "all_features_ceiling")


def _split(pred, post, lengths):
    pairs, a = [], 0
    for n in lengths:
        pairs.append((pred[a:a + n], post[a:a + n]))
        a += n
    return pairs


def _pooled(pred, post, lengths, fps, keep=None, name=None):
    pairs = _split(pred, post, lengths)
    if keep is not None:
        keep.setdefault(name, []).extend(pairs)
    return M.balanced_accuracy_pooled(pairs, fps)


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


def _nod_window(nods: np.ndarray, T: int, fps: float, ahead_s: float) -> np.ndarray:
    """1 where an answer nod starts within ``[t, t + ahead_s)``."""
    due = np.zeros(T, dtype=np.int64)
    for t in np.asarray(nods, dtype=float):  # one slice per nod
        b = int(round(t * fps))
        a = max(0, b - int(round(ahead_s * fps)))
        due[a:max(a, min(b, T))] = 1
    return due


def fold_diagnosis(model, runtime, train_takes, test_takes, answers: dict, th,
                   value_bacc: float | None, n_seeds: int, seed: int,
                   max_lag_s: float = 1.0, keep: dict | None = None) -> dict[str, float]:
    """Ceilings of one fold (module notes).

    Parameters
    ----------
    model : ListenerModel
        The fold's model (trained on ``train_takes``).
    runtime : RuntimeModel
        ``model.compile()``.
    train_takes, test_takes : sequence of Take
        With features and known answers.
    answers : dict
        Take name -> (schedule, meta).
    th : (float, float)
        Posture thresholds of the posture signal (fitted on the training takes).
    value_bacc : float or None
        The ``value`` policy's balanced accuracy on the test takes (for ``retention``).
    n_seeds, seed : int
        Controller seeds of the oracle plays.
    max_lag_s : float
        Largest lag of the feature ceilings.
    keep : dict, optional
        Collects, per ceiling, the ``(predicted, truth)`` posture pairs of the held-out takes
        (for a balanced accuracy pooled over all folds).

    Returns
    -------
    dict of str to float
    """
    from kinesics.evaluation.measure import classify_posture, posture_signal
    from kinesics.motion import Motion
    from kinesics.runtime import ArgmaxRule, ListenerSession

    fps = model.fps_
    q = model.quantizer_
    lags = _lags(fps, max_lag_s)
    tr_len = [t.n_frames for t in train_takes]
    te_len = [t.n_frames for t in test_takes]
    tr_post = np.concatenate([answers[t.name][0].posture for t in train_takes]).astype(np.int64)
    te_post = np.concatenate([answers[t.name][0].posture for t in test_takes]).astype(np.int64)
    tr_combo = np.asarray(model.train_index_, dtype=np.int64)
    te_combo = np.concatenate([model.feature_combinations(t.features) for t in test_takes])
    f: dict[str, float] = {}
    # features: the selected combination, best fixed map at the best training lag
    L, mp = _best_lag_map(tr_combo, tr_post, tr_len, q.n_combinations_, lags)
    f["feature_lag_s"] = L / fps
    f["feature_ceiling"] = _pooled(mp[lagged(te_combo, L, te_len)], te_post, te_len, fps, keep,
                                   "feature_ceiling")
    tr_x = np.concatenate([t.features.values for t in train_takes])
    te_x = np.concatenate([t.features.values for t in test_takes])
    f["all_features_ceiling"] = _tree_ceiling(tr_x, tr_post, tr_len, te_x, te_post, te_len,
                                              max(q.n_combinations_, 2), lags, fps, seed, keep)
    if value_bacc is not None and f["feature_ceiling"] > 0:
        f["value_bacc"] = float(value_bacc)
        f["retention"] = float(value_bacc) / f["feature_ceiling"]
    # graph + choice with perfect posture features
    s = model.settings
    tab = model.table_
    groups = np.repeat(np.arange(len(tr_len)), tr_len)
    vf = s.value_function()
    vf.fit(tab, (tr_post + 1)[:, None], np.arange(3)[:, None], tr_post + 1, groups)
    oracle = runtime.with_values({"value": vf.V_}, vf.p_t_)
    for name, rule in (("state_value_bacc", s.choice_rule()),
                       ("state_argmax_bacc", ArgmaxRule())):
        scores = []
        for sd in range(int(n_seeds)):
            pairs = []
            for ti, take in enumerate(test_takes):
                truth = answers[take.name][0].posture
                sess = ListenerSession(oracle, rule, seed=seed + 1000 * sd + ti)
                b = sess.push_combinations(np.asarray(truth, dtype=np.int64) + 1)
                st = classify_posture(posture_signal(
                    Motion(runtime.skeleton, b.translations, b.rotations, fps)), th)
                pairs.append((st, np.asarray(truth)))
            scores.append(M.balanced_accuracy_pooled(pairs, fps))
            if keep is not None:
                keep.setdefault(name[:-5], []).extend(pairs)
        f[name] = float(np.mean(scores))
    node_state = np.zeros(tab.n_nodes, dtype=np.int64)
    for n_ in range(tab.n_nodes):  # one short slice per node
        c = int(tab.continuation[n_])
        if c >= 0:
            seg = tr_post[tab.motion_start[c]:tab.motion_stop[c]]
            node_state[n_] = int(np.argmax(np.bincount(seg + 1, minlength=3))) - 1
    reach = state_reach_s(tab, node_state, fps)
    f["graph_reach_median_s"] = reach["median_s"]
    f["graph_reach_p90_s"] = reach["p90_s"]
    f["clip_s"] = float(np.median(tab.duration_frames)) / fps
    nod = []
    for take in test_takes:
        sched = answers[take.name][0]
        combos = model.feature_combinations(take.features)
        due = _nod_window(sched.nods, len(combos), fps, 0.5)
        nod.append(M.mi_with_chance(combos, due, seed=seed)["excess_bits"])
    f["nod_cue_excess_bits"] = float(np.mean(nod))
    return f


def format_diagnosis(diag: dict[str, Any], order: Sequence[str] | None = None) -> str:
    """One line per ceiling: mean +- std [min, max]."""
    names = list(order) if order else [n for n in DIAGNOSIS_FIGURES if n in diag["figures"]]
    lines = []
    for n in names:
        s = diag["figures"].get(n)
        if not s or s["mean"] is None:
            continue
        lines.append(f"  {n:<22} {s['mean']:.3f} +- {s['std']:.3f} "
                     f"[{s['min']:.3f}, {s['max']:.3f}]")
    return "\n".join(lines)
