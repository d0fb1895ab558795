"""A simulated watcher: presses good / bad / very bad while a character listens to one voice.

For a capture with a known answer, :func:`watch` plays a model's character on one take's
voice, live (a :class:`~kinesics.runtime.ListenerSession` fed 0.1 s blocks), and presses at
random times (about one press every ``every_s`` seconds): it looks at the character's posture a
human reaction time earlier (uniform in ``delay_s``) and presses *good* when it agrees with the
answer, *very bad* when it is the opposite posture (lean in for slump, or back), else *bad*. The
press is attributed by :func:`attribute` (the paper's rule: the decision current a reaction
allowance before the press; or what was seen then, as an answer to the voice heard a response
lag before), applied at once (``ListenerModel.refine``) and swapped
into the running session, so later presses judge the refined character. The take loops until
``n_presses`` presses have been made.

:func:`refinement_curve` trains once, lets the watcher press on one voice, and measures the
balanced accuracy of the posture on *other* voices after the first N presses, for several N.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from kinesics.errors import KinesicsError
from kinesics.evaluation import metrics as M

__all__ = ["attribute", "refinement_curve", "watch"]

LABEL_OF = {1: "good", 0: "bad", -1: "very_bad"}


def attribute(edges: np.ndarray, combinations: np.ndarray, press_frame: int,
              reaction_frames: int, lag_frames: int = 0, rule: str = "seen"):
    """What a press at ``press_frame`` is about, from the per-frame history of the session
    (``edges[i]``, ``combinations[i]`` of output frame ``i``).

    ``rule="paper"``: the edge and feature combination current ``reaction_frames`` before the
    press. ``rule="seen"`` (beyond the paper): the watcher judged the motion shown a reaction
    time before the press as an answer to the voice the listener answers, ``lag_frames`` (the
    model's response lag) before that: the edge of the frame seen, with the feature
    combination of ``lag_frames`` earlier. Returns ``(edge, combination)`` or None when the
    history does not reach back that far.
    """
    seen = press_frame - reaction_frames
    if seen < 0 or seen >= len(edges):
        return None
    heard = seen - (lag_frames if rule == "seen" else 0)
    if heard < 0:
        return None
    return int(edges[seen]), int(combinations[heard])


def watch(model, take, answer, thresholds, n_presses: int, seed: int = 0, *,
          every_s: float = 5.0, delay_s: tuple[float, float] = (0.3, 0.8),
          reaction_s: float = 0.5, labels: str = "answer", max_loops: int = 20,
          rule: str = "seen") -> list[tuple[int, int, str]]:
    """Let a simulated watcher press ``n_presses`` times on ``take``'s voice (module notes).

    Parameters
    ----------
    model : ListenerModel
        Refined in place, press by press.
    take : Take
        With features; the voice watched.
    answer : BehaviourSchedule
        The take's known answer.
    thresholds : (float, float)
        Posture thresholds of :func:`kinesics.evaluation.measure.classify_posture`.
    labels : {"answer", "random"}
        ``"random"``: presses with random labels (the noise a careless watcher adds).

    Returns
    -------
    list of (edge, combination, label)
        The feedback items, in order.
    """
    from kinesics.evaluation.measure import classify_posture, posture_signal
    from kinesics.motion import Motion
    from kinesics.runtime import ListenerSession

    if labels not in ("answer", "random"):
        raise KinesicsError(f"labels must be 'answer' or 'random', got {labels!r}")
    rng = np.random.default_rng([int(seed), 99])
    fps = float(take.fps)
    x = take.features.values
    truth = np.asarray(answer.posture, dtype=np.int64)
    T = len(x)
    block = max(1, int(round(0.1 * fps)))
    items: list[tuple[int, int, str]] = []
    for loop in range(max_loops):
        runtime = model.compile()
        session = ListenerSession(runtime, "value", seed=int(seed) + 31 * loop,
                                  keep_decisions=2000)
        t_next = rng.exponential(every_s) + 2.0
        tr, rr, ee, cc = [], [], [], []
        lag = int(round(getattr(model, "response_lag_s_", 0.0) * fps))
        for a in range(0, T, block):
            b = session.push_features(x[a:a + block])
            tr.append(b.translations)
            rr.append(b.rotations)
            ee.append(b.edge)
            cc.append(b.combination)
            now = (a + len(b)) / fps
            while now >= t_next and len(items) < n_presses:
                seen = int(round((t_next - rng.uniform(*delay_s)) * fps))
                seen = min(max(seen, 0), a + len(b) - 1)
                motion = Motion(runtime.skeleton, np.concatenate(tr), np.concatenate(rr), fps)
                st = int(classify_posture(posture_signal(motion[max(0, seen - 1):seen + 1]),
                                          thresholds)[-1])
                want = int(truth[seen])
                lab = (1 if st == want else -1 if st == -want != 0 else 0)
                if labels == "random":
                    lab = int(rng.integers(-1, 2))
                hit = attribute(np.concatenate(ee), np.concatenate(cc),
                                int(round(t_next * fps)), int(round(reaction_s * fps)), lag,
                                rule)
                if hit is not None:
                    item = (int(hit[0]), int(hit[1]), LABEL_OF[lab])
                    items.append(item)
                    model.refine([item])
                    session.swap_values(model.value_.V_)
                t_next += rng.exponential(every_s)
            if len(items) >= n_presses:
                return items
    return items


def refinement_curve(capture, train: Sequence[str], watched: str, test: Sequence[str],
                     settings, presses: Sequence[int] = (5, 10, 20, 50), seeds: int = 3,
                     labels: str = "answer", seed: int = 0, rule: str = "seen"
                     ) -> dict[str, Any]:
    """Balanced accuracy on the ``test`` voices after the first N presses on ``watched``.

    Returns
    -------
    dict
        ``before`` (pooled balanced accuracy, no feedback), ``after[N]`` (per watcher seed),
        ``delta[N] = {mean, std, min, max}`` over watcher seeds.
    """
    from kinesics.evaluation.measure import classify_posture, posture_signal
    from kinesics.evaluation.run import _answers, _posture_thresholds
    from kinesics.model import ListenerModel, fit_features
    from kinesics.motion import Motion
    from kinesics.runtime import ListenerSession

    cap = fit_features(capture, settings)
    answers = _answers(cap)
    tr_takes = [cap[n] for n in train]
    th = _posture_thresholds(tr_takes, answers)

    def score(model) -> float:
        rt = model.compile()
        pairs = []
        for k, name in enumerate(test):
            take = cap[name]
            for s in range(2):
                b = ListenerSession(rt, "value", seed=1000 + 7 * k + s).push_features(
                    take.features.values)
                st = classify_posture(posture_signal(
                    Motion(rt.skeleton, b.translations, b.rotations, rt.fps)), th)
                pairs.append((st, np.asarray(answers[name][0].posture)))
        return M.balanced_accuracy_pooled(pairs, cap.takes[0].fps)

    base = ListenerModel(settings).fit(cap.subset(list(train)))
    before = score(base)
    after: dict[int, list[float]] = {int(n): [] for n in presses}
    for sd in range(int(seeds)):
        model = _copy(base)
        items = watch(model, cap[watched], answers[watched][0], th, max(presses),
                      seed=seed + sd, labels=labels, rule=rule)
        for n in presses:
            m = _copy(base)
            m.refine(items[:int(n)])
            after[int(n)].append(score(m))
    delta = {n: _spread([a - before for a in v]) for n, v in after.items()}
    return {"before": before, "after": after, "delta": delta, "watched": watched,
            "test": list(test), "labels": labels}


def _copy(model):
    """A deep copy of a fitted ListenerModel (refining it leaves the original alone)."""
    import copy

    return copy.deepcopy(model)


def _spread(v: Sequence[float]) -> dict[str, float]:
    a = np.asarray(v, dtype=float)
    return {"mean": float(a.mean()), "std": float(a.std()), "min": float(a.min()),
            "max": float(a.max()), "n": int(len(a))}
