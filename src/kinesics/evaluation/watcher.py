"""A simulated watcher: presses good / bad / very bad while a character listens to one voice.

:func:`watch` plays a model's character on one voice, live (a
:class:`~kinesics.runtime.ListenerSession` fed 0.1 s blocks), and asks a *judge* what it thinks
of every frame it shows (``judge(frames) -> labels``, ``None`` for "nothing to say"; the judge
sees which frame-store frames were on screen, :class:`Shown`). When the judge objects to (or
likes) a frame, the watcher presses that label a human reaction time later (uniform in
``delay_s``, 0.3-0.8 s), then looks again only after ``cooldown_s``. A press is turned into a
:class:`~kinesics.model.Refinement` exactly as the live server turns a page's press into one
(the frames on screen during the reaction window, :func:`kinesics.model.seen_refinement`, in
the voice context of the window's centre), applied at once and swapped into the running
session, so later presses judge the refined character. The voice loops until ``n_presses``
presses have been made, ``patience`` passes in a row found nothing to press, or ``max_loops`` passes
are done.

``labels="random"`` presses random labels at random times (about one every ``every_s``): the
noise floor of a measurement.

Judges: :func:`flaw_judge` (very bad wherever a planted flaw is on screen) and
:func:`posture_judge` (bad where the character's posture is the wrong one for the voice).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from kinesics.errors import KinesicsError

__all__ = ["Shown", "flaw_judge", "posture_judge", "screen_share", "watch"]


@dataclass(frozen=True)
class Shown:
    """What a stretch of output frames showed.

    Attributes
    ----------
    start : int
        Output frame of the first row.
    frames : ndarray of int, shape (n,)
        The frame-store frame mostly on screen (a blend frame's larger share).
    motion : Motion
        The output frames so far (all of them, from frame 0).
    """

    start: int
    frames: np.ndarray
    motion: Any


def screen_share(model_or_runtime, edges: np.ndarray, decisions: np.ndarray,
                 flags: np.ndarray) -> float:
    """Share of output frames whose picture is flagged motion: mean over frames of the
    flagged weight of what they show (a blend frame counts each of its two frames by its
    share).

    Parameters
    ----------
    model_or_runtime : ListenerModel or RuntimeModel
    edges, decisions : ndarray, shape (T,)
        Per output frame its decision edge and whether a new clip starts there.
    flags : ndarray of float, shape (F,)
        Per frame-store frame, 1 where the motion is the flaw (0..1 allowed).
    """
    fa, wa, fb, wb = _shown(model_or_runtime, edges, decisions)
    f = np.asarray(flags, dtype=float)
    return float(np.mean(wa * f[fa] + wb * f[fb])) if len(fa) else 0.0


def _graph_table(m):
    if hasattr(m, "graph_"):
        return m.graph_, m.table_
    return m.graph, m.table


def _offsets(decisions: np.ndarray) -> np.ndarray:
    d = np.asarray(decisions, dtype=bool).copy()
    if len(d):
        d[0] = True
    i = np.arange(len(d))
    return i - np.maximum.accumulate(np.where(d, i, 0))


def _shown(m, edges, decisions):
    from kinesics.learn.value import shown_frames

    g, t = _graph_table(m)
    return shown_frames(g.node_frame, t, g.blend_frames, np.asarray(edges, dtype=np.int64),
                        _offsets(decisions))


def flaw_judge(flags: np.ndarray, label: str = "very_bad") -> Callable[[Shown], list]:
    """A judge that says ``label`` wherever the frame on screen is flagged (``flags`` per
    frame-store frame, > 0.5 = the flaw)."""
    f = np.asarray(flags, dtype=float)

    def judge(shown: Shown) -> list:
        return [label if f[x] > 0.5 else None for x in shown.frames]

    return judge


def posture_judge(truth: np.ndarray, thresholds, label: str = "bad",
                  settle_s: float = 1.0, fps: float = 30.0) -> Callable[[Shown], list]:
    """A judge that says ``label`` where the character's posture (classified as in the
    evaluation) differs from the known answer ``truth`` of the voice, except within
    ``settle_s`` of a change of the answer (a listener may take that long to follow)."""
    from kinesics.evaluation.measure import classify_posture, posture_signal

    truth = np.asarray(truth, dtype=np.int64)
    ch = np.flatnonzero(np.diff(truth)) + 1
    recent = np.zeros(len(truth), dtype=bool)
    k = int(round(settle_s * fps))
    for c in ch:
        recent[c:c + k] = True

    def judge(shown: Shown) -> list:
        m = shown.motion
        a = shown.start
        sig = posture_signal(m[max(0, a - 2):])
        st = classify_posture(sig, thresholds)[-len(shown.frames):]
        out = []
        for i, s in enumerate(st):
            t = (a + i) % len(truth)
            out.append(label if (not recent[t] and int(s) != int(truth[t])) else None)
        return out

    return judge


def watch(model, features: np.ndarray, n_presses: int, seed: int = 0, *,
          judge: Callable[[Shown], list] | None = None, labels: str = "judge",
          scope: str = "context", delay_s: tuple[float, float] = (0.3, 0.8),
          reaction_s: float = 0.5, window_s: float = 0.5, cooldown_s: float = 1.5,
          every_s: float = 4.0, max_loops: int = 6, patience: int = 3,
          tol: float | None = 1e-3) -> list:
    """Let a simulated watcher press up to ``n_presses`` times on one voice (module notes).

    Parameters
    ----------
    model : ListenerModel
        Refined in place, press by press.
    features : ndarray, shape (T, D)
        The raw voice features of the voice watched (the model's feature columns).
    judge : callable, optional
        ``judge(Shown) -> list`` of a label or None per frame (needed unless
        ``labels="random"``).
    labels : {"judge", "random"}
    scope : {"context", "everywhere"}
        Scope of every press.
    patience : int
        The watcher is content (stops) after this many passes in a row with nothing to press
        (each pass starts the character afresh, from a node drawn from its own seed).

    Returns
    -------
    list of Refinement
        The presses, in order (as applied).
    """
    from kinesics.model import reaction_weights, reaction_window, seen_refinement
    from kinesics.motion import Motion
    from kinesics.runtime import ListenerSession

    if labels not in ("judge", "random"):
        raise KinesicsError(f"labels must be 'judge' or 'random', got {labels!r}")
    if labels == "judge" and judge is None:
        raise KinesicsError("a judging watcher needs a judge")
    rng = np.random.default_rng([int(seed), 99])
    x = np.asarray(features, dtype=float)
    T = len(x)
    fps = float(model.fps_)
    block = max(1, int(round(0.1 * fps)))
    presses: list = []
    idle = 0
    names = ("good", "bad", "very_bad")
    for loop in range(max_loops):
        runtime = model.compile()
        session = ListenerSession(runtime, "value", seed=int(seed) + 31 * loop)
        ee, dd, cc, tr, rr = [], [], [], [], []
        pending: list[tuple[float, str]] = []  # (press time s, label)
        busy_until = 2.0  # the watcher settles in first
        t_random = 2.0 + rng.exponential(every_s)
        n_before = len(presses)
        for a in range(0, T, block):
            b = session.push_features(x[a:a + block])
            ee.append(b.edge)
            dd.append(b.decision)
            cc.append(b.combination)
            tr.append(b.translations)
            rr.append(b.rotations)
            n = a + len(b)
            now = n / fps
            if labels == "random":
                while t_random <= now:
                    pending.append((t_random, names[int(rng.integers(3))]))
                    t_random += rng.exponential(every_s)
            elif now > busy_until:
                fa, wa, fb, wb = _shown(runtime, np.concatenate(ee), np.concatenate(dd))
                top = np.where(wa >= wb, fa, fb)[a:n]
                motion = Motion(runtime.skeleton, np.concatenate(tr), np.concatenate(rr), fps)
                said = judge(Shown(a, top, motion))
                for i, lab in enumerate(said):
                    t_seen = (a + i) / fps
                    if lab is not None and t_seen >= busy_until:
                        pending.append((t_seen + rng.uniform(*delay_s), lab))
                        busy_until = t_seen + cooldown_s
                        break
            due = [p for p in pending if p[0] <= now]
            pending = [p for p in pending if p[0] > now]
            for t_press, lab in due:
                if len(presses) >= n_presses:
                    break
                edges = np.concatenate(ee)
                offs = _offsets(np.concatenate(dd))
                combos = np.concatenate(cc)
                centre, first, stop = reaction_window(t_press, reaction_s, window_s, fps)
                first, stop = max(first, 0), min(stop, n)
                centre = min(max(centre, 0), n - 1)
                if stop <= first:
                    continue
                tw = reaction_weights(first, stop, t_press, reaction_s, window_s, fps)
                r = seen_refinement(runtime.graph, runtime.table, lab, int(combos[centre]),
                                    scope, edges[first:stop], offs[first:stop],
                                    int(edges[centre]), source="watcher", frame_weights=tw)
                model.refine([r], tol=tol)
                presses.append(model.feedback_[-1])
                session.swap_values(model.value_.tables()[0])
            if len(presses) >= n_presses:
                return presses
        idle = idle + 1 if len(presses) == n_before else 0
        if idle >= patience and labels == "judge":
            return presses  # passes with nothing to press: the watcher is content
    return presses
