"""ListenerModel: fit the whole method on a capture, save it as one file, drive it with a voice.

The model holds the motion graph (with its frame store), the motion codes, the voice quantizer
and the value function. It is saved as one versioned archive (:mod:`kinesics.fileio`: npz of
plain arrays + a JSON header, no pickle) that also records the training settings, the capture's
take names, the software version and the append-only history of refinement feedback.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from kinesics import __version__
from kinesics.audio import FeatureTrack, ProsodyConfig, brief_feature_names
from kinesics.errors import KinesicsError, ModelFileError, NotFittedError
from kinesics.fileio import (
    clean_json,
    load_archive,
    require,
    save_archive,
    settings_from_dict,
)
from kinesics.graph import GraphConfig, MotionGraph
from kinesics.graph.graph import CONTINUATION, TRANSITION
from kinesics.learn import MIQuantizer, MotionCodes
from kinesics.learn.codes import ResponseAxis
from kinesics.learn.gestures import GESTURE_KINDS, GestureLibrary, GestureTriggers, find_gestures
from kinesics.learn.quantize import DEFAULT_N_SHIFTS
from kinesics.learn.value import (
    FORBID_FADE,
    FORBID_SECONDS,
    FORBID_SHARE,
    LABELS,
    SCOPES,
    ValueFunction,
    edge_table_from_graph,
    level_given_code_pairs,
    level_given_codes,
    shown_frames,
    shown_reach,
    shown_start,
    state_match_values,
)
from kinesics.modelcheck import check_model_archive
from kinesics.runtime import ArgmaxRule, ListenerSession, RatioRule, RuntimeModel

MODEL_KIND = "model"
#: Version 2 records gesture kinds (``gest.kinds``) with a trigger per kind (``trig.KIND.*``)
#: and refinements as labelled motion (``refine.*``); version 1 files (nods only; edge
#: labels, ``feedback.*``) still load, their labels as the paper's edge rule.
MODEL_VERSION = 2

#: How a refinement label reaches the value table: ``"motion"`` (the motion that was on
#: screen, on every edge that shows it or alike motion) or ``"paper"`` (one edge's V0 entry).
REFINE_RULES = ("motion", "paper")

#: Frames count as alike motion when their frame distance to a labelled frame is below this
#: many times the graph's transition threshold.
ALIKE_FACTOR = 1.0

#: A good or bad label also moves every edge of the posture it was given on (cosine of the
#: edges' motion-code histograms with the labelled motion's) this far towards the label.
POSTURE_RATE = 0.5

#: At most this many of a label's frames are searched for alike frames (evenly spaced).
MAX_ALIKE_SEEN = 12

#: A seen frame alike to more than this share of the capture's frames spreads a label no
#: further than itself (:meth:`ListenerModel._alike_weights`).
MAX_ALIKE_SHARE = 0.1

#: Motion that shakes more than usual (:meth:`ListenerModel._unusual`: the robust z-score
#: of a joint's log RMS angular acceleration over ``DYN_WINDOW_S`` above ``UNUSUAL_Z``) is
#: also alike to motion that shakes the same joints about as much (each within
#: ``UNUSUAL_MATCH`` times its own z-score), whatever its pose: shaking frames differ from
#: each other frame by frame, so the frame distance never finds them alike. At most
#: ``MAX_UNUSUAL_SEEN`` of a label's frames (the surest) are compared.
DYN_WINDOW_S = 0.3
UNUSUAL_Z = 3.0
UNUSUAL_MATCH = 0.5
MAX_UNUSUAL_SEEN = 16
#: At most this many of a "very bad" label's frames with a joint turned unusually far are
#: compared for the same turn (:meth:`ListenerModel._alike_weights`).
MAX_POSE_SEEN = 4
#: ... and a joint's turn counts as unusually far only from this many degrees (besides its
#: robust z-score): a joint that hardly moves makes an ordinary shift of a few degrees
#: "unusual" (measured: a press on a look-away spread through a thigh turned 8 degrees to
#: 470 frames of clean motion, and the character played calmer motion, jerk 0.80 of the
#: clean model's).
UNUSUAL_MIN_DEG = 20.0


@dataclass(frozen=True)
class TrainSettings:
    """Every setting of a training run (recorded in the model file). Frozen: derive variants
    with :func:`dataclasses.replace` or ``ListenerModel(settings, **overrides)``.

    Two defaults go beyond the paper, because they measurably improve how well the character
    follows the voice (see the README's figures): ``chance_corrected=True`` selects voice
    dimensions by their mutual information minus its chance level (the plug-in MI of a pair of
    dimensions is biased upwards, so the paper's raw rule takes a noise dimension along), and
    ``choice_power=3`` sharpens the choice between the best edge and the continuation.
    :meth:`paper` gives the method exactly as printed.

    ``min_shift_s`` is the smallest circular shift of the quantizer's chance baseline, in
    seconds (turned into frames at the capture's rate). ``gestures`` (beyond the paper) learns
    the listener's nods from their own motion and when they happen from the voice, and plays
    them as a layer on the running motion (:mod:`kinesics.learn.gestures`), each kind of head
    gesture it makes at least ``min_gestures_per_min`` times a minute (and 3 times). ``dynamics_s``
    (beyond the paper; None: off) values each edge by the listener's own dynamics: the voice
    it answered given the code it moved to and the code it was in ``dynamics_s`` seconds
    before, read from the node the edge leaves (:func:`kinesics.learn.value.state_match_values`).
    ``graph`` is the
    motion graph's :class:`~kinesics.graph.GraphConfig`; ``prosody`` the voice-feature settings,
    or None for the capture's own (its capture.toml ``[prosody]`` table).
    """

    n_codes: int = 100
    code_smooth_s: float = 0.0
    code_velocity_weight: float = 1.0
    code_target: str = "response"
    response_bins: int = 8
    response_binning: str = "quantile"
    response_lag_s: float | None = None
    n_levels: int = 3
    n_dims: int | None = None
    margin: float = 0.1
    n_shifts: int = DEFAULT_N_SHIFTS
    min_shift_s: float = 2.0
    chance_corrected: bool = True
    gamma: float = 0.2
    half_life_s: float | None = 10.0
    sigma: float | None = None
    weigh_transitions: bool = False
    transition_cost: float = 0.1
    refine_rule: str = "motion"
    transition: str = "edge"
    expectation: str = "exact"
    choice: str = "argmax"
    choice_power: float = 3.0
    seed: int = 0
    gestures: bool = True
    min_gestures_per_min: float = 1.0
    dynamics_s: float | None = None
    feature_bank: str | None = None
    graph: GraphConfig = field(default_factory=GraphConfig)
    prosody: ProsodyConfig | None = None

    def __post_init__(self) -> None:
        if isinstance(self.graph, dict):  # convenience: a plain dict of GraphConfig fields
            object.__setattr__(self, "graph", GraphConfig.from_dict(self.graph))
        if isinstance(self.prosody, dict):
            object.__setattr__(self, "prosody", ProsodyConfig(**self.prosody))
        if not isinstance(self.graph, GraphConfig):
            raise KinesicsError(f"TrainSettings.graph must be a GraphConfig, got "
                                f"{type(self.graph).__name__}")
        if self.refine_rule not in REFINE_RULES:
            raise KinesicsError(f"TrainSettings.refine_rule must be one of "
                                f"{', '.join(REFINE_RULES)}, got {self.refine_rule!r}")
        if self.prosody is not None and not isinstance(self.prosody, ProsodyConfig):
            raise KinesicsError(f"TrainSettings.prosody must be a ProsodyConfig or None, got "
                                f"{type(self.prosody).__name__}")

    @classmethod
    def paper(cls, **overrides: Any) -> TrainSettings:
        """The settings of Gillies et al. (2008) as printed: raw-MI feature selection, the
        one-step feature transition, the printed ``<V*>`` and the plain ratio choice rule."""
        base = {"chance_corrected": False, "choice": "ratio", "choice_power": 1.0,
                "transition": "one_step", "expectation": "paper", "gamma": 0.2,
                "half_life_s": None, "weigh_transitions": True, "gestures": False,
                "n_levels": 2, "code_target": "kmeans", "feature_bank": "paper",
                "dynamics_s": None, "refine_rule": "paper"}
        base.update(overrides)
        return cls(**base)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (what a model file records)."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["graph"] = self.graph.to_dict()
        d["prosody"] = None if self.prosody is None else asdict(self.prosody)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainSettings:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        KinesicsError
            Unknown settings (a newer kinesics wrote them) or values of the wrong kind.
        """
        if isinstance(d, dict) and "refine_rate" in d:
            # files of kinesics before the motion rule recorded the old code-histogram
            # spreading rate, never used by their models (always None)
            d = {k: v for k, v in d.items() if k != "refine_rate"}
        return settings_from_dict(cls, d, "training settings")

    # ------------------------------------------------------------------ parts
    def motion_codes(self) -> MotionCodes:
        """The motion-code quantiser these settings train."""
        return MotionCodes(n_codes=self.n_codes, seed=self.seed, smooth_s=self.code_smooth_s,
                           velocity_weight=self.code_velocity_weight)

    def quantizer(self, fps: float) -> MIQuantizer:
        """The voice quantizer these settings train, for a capture at ``fps`` (``kinesics
        quantize`` measures with exactly this one)."""
        return MIQuantizer(n_levels=self.n_levels, margin=self.margin, n_dims=self.n_dims,
                           n_shifts=self.n_shifts,
                           min_shift_frames=int(round(self.min_shift_s * float(fps))),
                           seed=self.seed, chance_corrected=self.chance_corrected)

    def choice_rule(self):
        """The choice rule of the ``value`` and ``greedy`` policies: ``choice="ratio"`` (the
        paper's, sharpened by ``choice_power``) or ``"argmax"``."""
        if self.choice == "argmax":
            return ArgmaxRule()
        if self.choice == "ratio":
            return RatioRule(power=self.choice_power)
        raise KinesicsError(f"TrainSettings.choice must be 'ratio' or 'argmax', got "
                            f"{self.choice!r}")

    def value_function(self) -> ValueFunction:
        """The (unfitted) value function these settings solve."""
        return ValueFunction(gamma=self.gamma, sigma=self.sigma, transition=self.transition,
                             expectation=self.expectation, choice_power=self.choice_power,
                             choice=self.choice_rule(), half_life_s=self.half_life_s,
                             weigh_transitions=self.weigh_transitions,
                             transition_cost=self.transition_cost)


@dataclass(frozen=True)
class Feedback:
    """One refinement label on an edge: "the motion of that edge's clip, in that context"
    (a ``kinesics refine`` CSV row). ``scope="everywhere"`` applies it in every context."""

    edge: int
    combination: int
    label: str  # "good" | "bad" | "very_bad"
    scope: str = "context"

    def __post_init__(self) -> None:
        if self.label not in LABELS:
            raise KinesicsError(f"feedback label {self.label!r} is not one of "
                                f"{', '.join(LABELS)}")
        if self.scope not in SCOPES:
            raise KinesicsError(f"feedback scope {self.scope!r} is not one of "
                                f"{', '.join(SCOPES)}")


@dataclass(frozen=True)
class Refinement:
    """One refinement label as a model keeps it: the one representation every path (page,
    protocol, feedback log, CSV, Python API) turns into; the value-table edit is derived from
    it alone (:meth:`ListenerModel.refine`), so equal refinements give equal models.

    Attributes
    ----------
    label : str
        ``"good"`` raises, ``"bad"`` lowers, ``"very_bad"`` forbids.
    combination : int
        The voice context (feature combination) it was given in.
    scope : str
        ``"context"``: that combination only; ``"everywhere"``: every combination.
    frames : tuple of int
        Frame-store frames that were on screen (the labelled motion); empty for a label the
        paper's rule gave to ``edge`` only.
    weights : tuple of float
        Each frame's share of the picture, in (0, 1].
    edge : int
        The edge the paper's rule rates (the decision current at the reaction time); -1 when
        unknown.
    id, time, source : str, float, str
        Press id (or ``r<n>`` for labels without one), wall-clock time (s since the epoch, 0
        when unknown) and where it came from; they never change the edit.
    """

    label: str
    combination: int
    scope: str = "context"
    frames: tuple[int, ...] = ()
    weights: tuple[float, ...] = ()
    edge: int = -1
    id: str = ""
    time: float = 0.0
    source: str = "api"

    def __post_init__(self) -> None:
        if self.label not in LABELS:
            raise KinesicsError(f"refinement label {self.label!r} is not one of "
                                f"{', '.join(LABELS)}")
        if self.scope not in SCOPES:
            raise KinesicsError(f"refinement scope {self.scope!r} is not one of "
                                f"{', '.join(SCOPES)}")
        if len(self.frames) != len(self.weights):
            raise KinesicsError(f"refinement {self.id!r}: {len(self.frames)} frames but "
                                f"{len(self.weights)} weights")
        if not self.frames and self.edge < 0:
            raise KinesicsError(f"refinement {self.id!r} names neither frames nor an edge")
        if any(not (0.0 < float(w) <= 1.0) for w in self.weights):
            raise KinesicsError(f"refinement {self.id!r}: frame weights must be in (0, 1]")

    def to_dict(self) -> dict[str, Any]:
        """JSON form (a feedback-log line's ``refinement``)."""
        return {"label": self.label, "combination": int(self.combination), "scope": self.scope,
                "frames": [int(f) for f in self.frames],
                "weights": [float(w) for w in self.weights], "edge": int(self.edge)}

    @classmethod
    def from_dict(cls, d: dict[str, Any], **extra: Any) -> Refinement:
        """Inverse of :meth:`to_dict` (``extra``: id, time, source)."""
        return cls(label=str(d["label"]), combination=int(d["combination"]),
                   scope=str(d.get("scope", "context")),
                   frames=tuple(int(f) for f in d.get("frames", ())),
                   weights=tuple(float(w) for w in d.get("weights", ())),
                   edge=int(d.get("edge", -1)), **extra)


#: Lags the response lag is chosen from, seconds.
RESPONSE_LAGS_S = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0)


def response_lag(feats: np.ndarray, target: np.ndarray, names, lengths: Sequence[int],
                 fps: float, settings: TrainSettings) -> float:
    """The lag (of :data:`RESPONSE_LAGS_S`) at which some voice dimension, at its own best
    thresholds, carries the most information about the response codes (plug-in MI; its bias
    is the same at every lag)."""
    best = (-1.0, 0.0)
    for lag_s in RESPONSE_LAGS_S:
        q = replace(settings, n_shifts=0, chance_corrected=False).quantizer(fps)
        q.fit(lagged_rows(feats, int(round(lag_s * fps)), lengths), target, names)
        mi = float(np.max(q.mi_))
        if mi > best[0] + 1e-12:
            best = (mi, lag_s)
    return best[1]


def lagged_rows(x: np.ndarray, lag: int, lengths: Sequence[int]) -> np.ndarray:
    """Rows of ``x`` delayed by ``lag`` inside each take (a take's first ``lag`` rows repeat
    its first row): row ``t`` holds ``x[t - lag]``."""
    out = np.empty_like(x)
    a = 0
    for n in lengths:  # one slice per take
        k = min(max(int(lag), 0), n)
        out[a:a + k] = x[a:a + 1] if n else x[a:a]
        out[a + k:a + n] = x[a:a + n - k]
        a += n
    return out


def fit_features(capture, settings: TrainSettings):
    """The capture with the voice features these settings train on: ``settings.prosody``, or
    the capture's own feature settings when that is None, with ``settings.feature_bank`` (when
    set) as its bank."""
    config = settings.prosody if settings.prosody is not None else capture.prosody
    if settings.feature_bank is not None and config.bank != settings.feature_bank:
        config = replace(config, bank=settings.feature_bank)
    return capture.with_features(config)


class ListenerModel:
    """A trained responsive listener.

    Parameters
    ----------
    settings : TrainSettings, optional
        Training settings (never changed); keyword arguments override single fields of a copy.
    """

    _loose = False  # V* solved to a looser tolerance than the value function's own

    def __init__(self, settings: TrainSettings | None = None, **overrides: Any):
        s = settings if settings is not None else TrainSettings()
        if not isinstance(s, TrainSettings):
            raise KinesicsError(f"settings must be a TrainSettings, got {type(s).__name__}")
        names = {f.name for f in fields(TrainSettings)}
        for k in overrides:
            if k not in names:
                raise KinesicsError(f"unknown training setting {k!r}")
        self.settings = replace(s, **overrides) if overrides else s

    # ------------------------------------------------------------------ fitting
    def fit(self, capture, progress: Callable[[str], None] | None = None,
            engine=None) -> ListenerModel:
        """Fit graph, motion codes, quantizer and value function on a capture.

        Parameters
        ----------
        capture : kinesics.capture.Capture
            Takes of motion and the audio heard (features are computed here when the capture
            does not carry those of ``settings.prosody`` yet).
        progress : callable, optional
            Called with one line per stage.
        engine : optional
            Where the motion graph's distance tasks run (:mod:`kinesics.graph.engine`; default
            in this process); the model is the same wherever they run.
        """
        say = progress or (lambda msg: None)
        s = self.settings
        if not capture.takes:
            raise KinesicsError("the capture has no takes")
        t0 = time.perf_counter()
        capture = fit_features(capture, s)
        takes = list(capture.takes)
        timings: dict[str, float] = {"features_s": time.perf_counter() - t0}
        motions = [t.motion for t in takes]
        names = [t.name for t in takes]
        fps = motions[0].fps
        for t in takes:
            if abs(t.motion.fps - fps) > 1e-6 * fps:
                raise KinesicsError(f"take {t.name!r} is at {t.motion.fps:g} fps, the first take "
                                    f"at {fps:g} fps: resample the takes to one frame rate")

        self.gestures_, self.trigger_ = None, None
        self.gestures_found_: dict[str, int] | None = None
        self.gesture_kinds_found_: dict[str, int] | None = None
        if s.gestures:
            # brief head gestures of every kind: found in the listener's motion, taken out
            # of what the graph plays, and learned as a layer timed by the voice (a trigger
            # per kind)
            t0 = time.perf_counter()
            found = [find_gestures(m) for m in motions]
            # keep the kinds the listener really makes: at least min_gestures_per_min over the
            # capture (an idle person's odd chin lift or tilt, one or two a take, is idle
            # motion: left to the graph, not given a trigger fitted to a handful of events)
            minutes = sum(m.duration_s for m in motions) / 60.0
            kinds_found = {k: int(sum(len(g[k]) for g in found)) for k in GESTURE_KINDS}
            keep = [k for k, n in kinds_found.items()
                    if n >= max(3, s.min_gestures_per_min * minutes)]
            found = [{k: g[k] for k in keep} for g in found]
            # timed by the brief cues (events, slopes, brief loudness: brief_feature_names),
            # by those of loudness or the others alone (_trigger_column_sets), or by every
            # column, and by a tree as deep as the cue needs: whichever times
            # the kind best on takes left out (over every column a tree may learn which
            # recordings were nodded at rather than when; a cue such as "the pause after a
            # fall in quick speech" may need a slower column)
            names_now = list(takes[0].features.names)
            brief = [names_now.index(n) for n in brief_feature_names(capture.prosody)
                     if n in names_now]
            self.trigger_ = GestureTriggers.fit(
                [t.features.values for t in takes], found, fps, seed=s.seed,
                columns=_trigger_column_sets(names_now, brief) if brief else None)
            # a kind the voice does not time (on takes left out, no better than random
            # times) is idle motion too: left to the graph, not played as a gesture
            # (the count per take is of what was found, timed or not)
            self.gestures_found_ = {n: int(sum(len(v) for v in g.values()))
                                    for n, g in zip(names, found, strict=True)}
            found = [{k: g[k] for k in self.trigger_.firing() if k in g} for g in found]
            self.gestures_, motions = GestureLibrary.from_motions(motions, found, seed=s.seed)
            timings["gestures_s"] = time.perf_counter() - t0
            self.gesture_kinds_found_ = kinds_found
            total = sum(self.gestures_found_.values())
            trig = self.trigger_.triggers
            say(f"gestures: {total} found ("
                + ", ".join(f"{n} {k}" for n, k in self.gestures_found_.items()) + "); "
                + (", ".join(f"{k} {c}" + (f" (trigger depth {int(trig[k].tree_['depth'])} "
                                           f"over the {trig[k].columns_name_} columns: "
                                           f"F1 {trig[k].held_out_f1_:.2f} on takes left out, "
                                           f"{trig[k].train_f1_:.2f} on the training takes)"
                                           if k in trig and trig[k].fires_ else
                                           f" (timed not clearly better than at random on takes "
                                           f"left out, F1 {self.trigger_.untimed_[k]:.2f}: left to "
                                           "the graph)" if k in self.trigger_.untimed_
                                           else " (no trigger)")
                             for k, c in self.gesture_kinds_found_.items() if c)
                   or "no trigger"))

        from kinesics.graph.build import build_graph  # training only (scipy.sparse)

        t0 = time.perf_counter()
        say(f"graph: building from {len(motions)} takes, "
            f"{sum(m.n_frames for m in motions)} frames")
        graph = build_graph(motions, names=names, config=s.graph,
                            progress=lambda m: say(f"graph: {m}"), engine=engine)
        timings["graph_s"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        say(f"codes: k-means with {s.n_codes} codes")
        codes = s.motion_codes().fit(motions)
        labels = np.asarray(codes.labels_)
        timings["codes_s"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        feats = np.concatenate([t.features.values for t in takes])
        feat_names = tuple(takes[0].features.names)
        groups = np.concatenate([np.full(t.motion.n_frames, i) for i, t in enumerate(takes)])
        say("quantizer: mutual-information thresholds and chance baselines")
        quant = s.quantizer(fps)
        target = labels
        if s.code_target == "response":
            lens = [t.n_frames for t in takes]
            resp = ResponseAxis(n_bins=s.response_bins, bins=s.response_binning,
                                lag_s=s.response_lag_s if s.response_lag_s is not None
                                else 0.5).fit(codes, motions, [t.features.values for t in takes])
            target = resp.labels_
            # the listener answers the voice of a moment ago: thresholds are chosen on the
            # features that long before the motion they tell about; unless given, the lag is
            # the one at which the voice tells most about the response codes
            lag_s = s.response_lag_s
            if lag_s is None:
                lag_s = response_lag(feats, target, feat_names, lens, fps, s)
            self.response_lag_s_ = float(lag_s)
            resp.lag_s = float(lag_s)
            say(f"response axis: voice predicts {resp.r2_:.2f} of its variance; the listener "
                f"answers {lag_s:.1f} s later")
            quant.fit(lagged_rows(feats, int(round(lag_s * fps)), lens), target, feat_names,
                      groups=groups)
        else:
            quant.fit(feats, target, feat_names, groups=groups)
        levels = quant.transform(feats)
        index = quant.encode(levels)
        timings["quantize_s"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        table = edge_table_from_graph(graph)
        if int(graph.take_offsets[-1]) != len(feats):
            raise KinesicsError(f"internal: graph frame store has {graph.take_offsets[-1]} "
                                f"frames, features {len(feats)}")
        vf = s.value_function()
        v0_levels = levels
        if s.code_target == "response":
            # V0 pools, over every frame with the same response code, which voice levels it
            # was answering (lagged as the response axis), instead of the clip's own frames
            lag = int(round(resp.lag_s * fps))
            v0_levels = level_given_codes(levels, target, quant.n_levels_, lag, groups)
        # each edge's motion as a histogram of the codes its frames have (refinement spreads a
        # label to edges of alike motion; the listener's dynamics weigh edges by it)
        K = int(np.max(target)) + 1
        hist = np.zeros((table.n_edges, K))
        for k in range(K):  # one running count per code: memory O(frames)
            c = np.concatenate([[0], np.cumsum(target == k)])
            hist[:, k] = c[table.motion_stop] - c[table.motion_start]
        V0 = None
        if s.dynamics_s is not None and s.code_target == "response":
            # the listener's own dynamics: what the voice was, given the code it moves to
            # and the code it was in dynamics_s before; an edge is valued from the code of
            # the node it leaves (the character's own state when it is chosen)
            pairs = level_given_code_pairs(levels, target, quant.n_levels_, lag,
                                           int(round(s.dynamics_s * fps)), groups)
            src_code = target[graph.node_frame[table.src]]
            shares = hist / np.maximum(hist.sum(axis=1, keepdims=True), 1.0)
            V0 = state_match_values(pairs, shares, src_code, quant.combinations_)
        vf.fit(table, v0_levels, quant.combinations_, index, groups, V0=V0)
        vf.set_edge_codes(hist)
        timings["value_s"] = time.perf_counter() - t0
        say(f"value: {vf.sweeps_} sweeps over {table.n_edges} edges x "
            f"{quant.n_combinations_} feature combinations")

        self.graph_ = graph
        self.codes_ = codes
        self.quantizer_ = quant
        self.table_ = table
        self.value_ = vf
        self.take_names_ = names
        self.feature_names_ = feat_names
        self.fps_ = float(fps)
        self.prosody_ = capture.prosody  # generation must use the same feature settings
        self.feedback_: list[Refinement] = []
        self.active_: list[bool] = []
        self.reports_: dict[str, dict[str, Any]] = {}
        self.timings_ = timings
        self.train_index_ = index
        return self

    def _require(self) -> None:
        if not hasattr(self, "value_"):
            raise NotFittedError("this ListenerModel is not fitted: call fit() or load()")

    # ------------------------------------------------------------------ summary
    def summary(self) -> dict[str, Any]:
        """Figures a user wants after training (JSON-serialisable)."""
        self._require()
        g = self.graph_
        kind = np.asarray(g.edge_kind)
        q = self.quantizer_
        return {
            "version": __version__,
            "takes": list(self.take_names_),
            "fps": self.fps_,
            "frames": int(g.take_offsets[-1]),
            "nodes": int(len(g.node_frame)),
            "edges": int(len(kind)),
            "continuation_edges": int(np.sum(kind == CONTINUATION)),
            "transition_edges": int(np.sum(kind == TRANSITION)),
            "features": [
                {"name": q.selected_names_[i],
                 "thresholds": [float(x) for x in q.thresholds_[i]]}
                for i in range(len(q.selected_))
            ],
            "feature_combinations": int(q.n_combinations_),
            "mi_table": clean_json(q.mi_table_),
            "sweeps": int(self.value_.sweeps_),
            "sigma": float(self.value_.sigma_),
            "gestures": self._gesture_summary(),
            "warnings": self.warnings(),
            "feedback": len(self.feedback_),
            "feedback_active": int(sum(self.active_)),
            "refine_rule": self.refine_rule,
            "refinements": self.refinements(),
            "seconds": {k: round(v, 3) for k, v in getattr(self, "timings_", {}).items()},
            "settings": self.settings.to_dict(),
        }

    def _gesture_summary(self) -> dict[str, Any] | None:
        lib, trig = getattr(self, "gestures_", None), getattr(self, "trigger_", None)
        found = getattr(self, "gestures_found_", None)
        if lib is None and found is None:
            return None  # trained without the gesture layer
        kinds_found = getattr(self, "gesture_kinds_found_", None)
        clips = lib.counts() if lib is not None else {}
        per_kind = {}
        for k in GESTURE_KINDS:
            t = trig.triggers.get(k) if trig is not None else None
            n = (kinds_found or {}).get(k, clips.get(k, 0))
            if not n and t is None:
                continue
            per_kind[k] = {"found": int(n), "clips": int(clips.get(k, 0)),
                           "trigger_fires": bool(t is not None and t.fires_),
                           "trigger_train_f1": (None if t is None or not np.isfinite(t.train_f1_)
                                                else float(t.train_f1_)),
                           "trigger_held_out_f1": (
                               None if t is None or not np.isfinite(t.held_out_f1_)
                               else float(t.held_out_f1_)),
                           "trigger_depth": (None if t is None or not t.fires_
                                             or "depth" not in t.tree_  # older files
                                             else int(t.tree_["depth"])),
                           # where the probability rises to the threshold (else, in files
                           # from before it, on every frame over it)
                           "trigger_once_per_cue": (None if t is None or not t.fires_
                                                    else bool(getattr(t, "onsets_", False)))}
        f1 = [v["trigger_train_f1"] for v in per_kind.values()
              if v["trigger_fires"] and v["trigger_train_f1"] is not None]
        return {"found_per_take": dict(found) if found is not None else None,
                "clips": int(lib.n_gestures) if lib is not None else 0,
                "trigger_fires": bool(trig is not None and trig.fires_),
                "trigger_train_f1": max(f1) if f1 else None,
                "kinds": per_kind}

    def warnings(self) -> list[str]:
        """What a user must know about this model before trusting it, one sentence each:
        a gesture layer that will never play, voice features no better than chance."""
        self._require()
        out = []
        g = self._gesture_summary()
        if g is not None and (g["clips"] == 0 or not g["trigger_fires"]):
            found_any = any(v["found"] for v in g["kinds"].values()) or any(
                (g["found_per_take"] or {}).values())
            why = ("no voice cue times the head gestures found" if found_any else
                   "no nods found (nor any other head gesture)")
            out.append(f"{why}: the character will not nod")
        q = self.quantizer_
        chance = np.asarray(getattr(q, "chance_p95_", []), dtype=float)
        sel = [int(d) for d in q.selected_]
        if sel and chance.size and all(np.isfinite(chance[d]) for d in sel) \
                and not any(q.mi_[d] > chance[d] for d in sel):
            parts = ", ".join(f"{q.names_[d]} {q.mi_[d]:.3f} bits against a chance p95 of "
                              f"{chance[d]:.3f}" for d in sel)
            out.append(f"no selected voice feature beats chance ({parts}): the motion in this "
                       "capture may not respond to the voice, and the character's choices "
                       "would then follow noise")
        return out

    # ------------------------------------------------------------------ driving
    def compile(self) -> RuntimeModel:
        """The frozen runtime part of this model (graph, blends made now, edge table, value
        tables of the ``value`` and ``greedy`` policies, ``p_t``, quantizer, feature settings,
        choice rule), to drive :class:`kinesics.runtime.ListenerSession` objects with. It
        shares no mutable state with this model: refining the model later does not change it
        (compile again, or :meth:`~kinesics.runtime.ListenerSession.swap_values`)."""
        self._require()
        vf = self.value_
        V, V0 = vf.tables()
        return RuntimeModel.build(
            self.graph_, self.table_, {"value": V, "greedy": V0},
            vf.p_t_, self.quantizer_, self.feature_names_, self.prosody_,
            rule=self.settings.choice_rule(), gestures=getattr(self, "gestures_", None),
            trigger=getattr(self, "trigger_", None),
            meta={"software_version": __version__, "takes": list(self.take_names_),
                  "settings": self.settings.to_dict(),
                  "model": str(getattr(self, "path_", ""))})

    def feature_combinations(self, features: FeatureTrack) -> np.ndarray:
        """Discrete feature combination per frame of a feature track, shape ``(T,)``."""
        self._require()
        if tuple(features.names) != tuple(self.feature_names_):
            raise KinesicsError(f"feature names {features.names} differ from the model's "
                                f"{self.feature_names_}")
        return self.quantizer_.encode(self.quantizer_.transform(features.values))

    # ------------------------------------------------------------------ refinement
    @property
    def refine_rule(self) -> str:
        """How labels reach the value table (:data:`REFINE_RULES`; the settings' rule)."""
        return self.settings.refine_rule

    def as_refinement(self, item: Refinement | Feedback | tuple, source: str = "api"
                      ) -> Refinement:
        """The :class:`Refinement` a label means: a Refinement as it is; a :class:`Feedback` or
        ``(edge, combination, label[, scope])`` tuple is the motion of that edge's clip in
        that context (:func:`clip_refinement`)."""
        self._require()
        if isinstance(item, Refinement):
            return item
        f = item if isinstance(item, Feedback) else Feedback(int(item[0]), int(item[1]),
                                                             str(item[2]),
                                                             *(str(x) for x in item[3:4]))
        E = self.table_.n_edges
        if not 0 <= f.edge < E:
            raise KinesicsError(f"feedback edge {f.edge} outside 0..{E - 1}")
        return clip_refinement(self.graph_, self.table_, f, source)

    def refine(self, feedback: Sequence[Refinement | Feedback | tuple],
               tol: float | None = None) -> int:
        """Apply refinement labels (method step 7, see :meth:`edit`) and re-solve ``V*``
        warm-started.

        Items are :class:`Refinement` objects, :class:`Feedback` objects or ``(edge,
        combination, label[, scope])`` tuples (:meth:`as_refinement`); later items win. They
        are appended to the model's history (never removed: :meth:`undo` only deactivates
        them); what each did is in :attr:`reports_` under its id. Returns the sweeps used.

        ``tol`` (default: the value function's own, 1e-6) stops the re-solve earlier: the live
        server solves to 1e-3 so that new values reach the character sooner; :meth:`save`
        then solves again from ``V0`` to the full tolerance (:meth:`polish`), so a saved model
        depends on its labels only, not on the order of the solves that led to it.
        """
        self._require()
        items = [self.as_refinement(f) for f in feedback]
        E, n_f = self.value_.V0_.shape
        n = len(self.feedback_)
        for i, r in enumerate(items):
            if not 0 <= r.combination < n_f:
                raise KinesicsError(f"feedback feature combination {r.combination} outside "
                                    f"0..{n_f - 1}")
            if r.edge >= E:
                raise KinesicsError(f"feedback edge {r.edge} outside 0..{E - 1}")
            if r.frames and (min(r.frames) < 0 or max(r.frames) >= len(self.train_index_)):
                raise KinesicsError(f"refinement frames outside the model's "
                                    f"{len(self.train_index_)} frames")
            if not r.id:
                items[i] = replace(r, id=f"r{n + i + 1}")
        ids = {r.id for r in self.feedback_}
        for r in items:
            if r.id in ids:
                raise KinesicsError(f"refinement id {r.id!r} is already in the history")
            ids.add(r.id)
        self.feedback_ = self.feedback_ + items
        self.active_ = self.active_ + [True] * len(items)
        if not items:
            return 0
        vf = self.value_
        forbid = vf.forbid_.copy() if vf.forbid_ is not None else np.zeros(vf.V0_.shape, bool)
        before = vf.forbid_report()
        V0 = vf.V0_.copy()
        for r in items:
            self.reports_[r.id] = self._apply_one(V0, forbid, r)
        return self._resolve(V0, forbid, tol, items, before)

    def _edge_shares(self, r: Refinement) -> np.ndarray:
        """How much of each edge's shown frames is the labelled motion or alike motion,
        shape (E,) (cached per refinement)."""
        return self._edge_reach(r)[0]

    def _edge_reach(self, r: Refinement) -> tuple[np.ndarray, np.ndarray]:
        """Per edge, the share of its shown frames that is the labelled or alike motion
        and the peak share of the picture it takes as a transition's blend fades out
        (:func:`~kinesics.learn.value.shown_reach`), both shape (E,) (cached per
        refinement)."""
        cache = self.__dict__.setdefault("_share_cache", {})
        key = (r.frames, r.weights, r.label == "very_bad")
        if key in cache:
            return cache[key]
        w = self._alike_weights(r)
        g = self.graph_
        reach = shown_reach(w, g.node_frame, self.table_, int(g.blend_frames))
        if len(cache) > 4096:
            cache.clear()
        cache[key] = reach
        return reach

    def _shown_start(self) -> np.ndarray:
        """First frame-store frame each edge shows, shape (E,): a transition's blend shows
        the ``blend_frames`` before its motion as they fade in (its shown frames run to
        ``motion_stop``)."""
        return shown_start(self.table_, int(self.graph_.blend_frames))

    def _alike_weights(self, r: Refinement) -> np.ndarray:
        """Per frame-store frame, how surely it is the labelled motion or alike motion,
        shape (T,)."""
        T = len(self.train_index_)
        w = np.zeros(T)
        np.maximum.at(w, np.asarray(r.frames, dtype=np.int64), np.asarray(r.weights))
        seen = np.flatnonzero(w > 0)
        sig = self._unusual()
        hot = seen[np.abs(sig[seen]).max(axis=1) > 0]
        dev = self._unusual_pose()
        odd = seen[dev[seen].max(axis=1) > 0] if r.label == "very_bad" else seen[:0]
        feats = self._frame_features()
        radius = ALIKE_FACTOR * float(self.graph_.stats.get("threshold", 0.0))
        shaken = r.label == "very_bad" and len(hot) > 0
        probe = _evenly(odd if len(odd) else seen[:0] if shaken else seen, MAX_ALIKE_SEEN)
        if radius > 0 and len(probe):
            # alike frames of at most MAX_ALIKE_SEEN seen frames, evenly spaced (neighbouring
            # frames of one clip are alike to much the same frames); a seen frame alike to
            # more than MAX_ALIKE_SHARE of the capture is ordinary motion that says nothing of
            # what the watcher meant, and reaches no further (measured: the ordinary idle
            # frames a press on a jerky stretch also caught were alike to 40 % of the
            # capture, a look-away's to 0.2-4 %; spread from, they left no posture reachable
            # from another)
            # for "very bad" on frames with a joint turned unusually far (a look-away, a raised
            # arm), the label is about that joint: the seen frames without the turn (the
            # reaction window's start, before it) are the posture it came with, and reach
            # nothing alike (measured over 8 watcher seeds: they spread to 130-640 frames of
            # clean motion, and one seed's posture fell from 0.69 to 0.50); and for "very
            # bad" on shaking frames (a broken stretch) no seen frame spreads by the frame
            # distance, which says nothing of shaking (shaking frames differ frame by frame;
            # the shaking spreads below): measured over 8 seeds on two captures, the seen
            # frames around a stretch spread to 670-1,050 frames of clean idle motion and
            # posture fell to 0.50 on some seeds; the shaking frames alone, probing, reached
            # 490-580 at a stretch's ends, where the shaking measure ramps
            left = feats.left_rows(probe)
            near = np.empty((len(probe), T), dtype=bool)
            for a in range(0, T, 65536):  # blocks: memory bounded at any corpus size
                b = min(a + 65536, T)
                S = left @ feats.right[a:b].T  # a transposed view: BLAS reads it as is
                np.less(S, radius, out=near[:, a:b])
            ws = w[probe]
            for i in np.flatnonzero(near.sum(axis=1) <= MAX_ALIKE_SHARE * T):
                w[near[i]] = np.maximum(w[near[i]], ws[i])
        if len(odd):
            # a part of the body turned far from its usual orientation (a head turned away,
            # an arm raised) recurs with the rest of the body in other poses, where the frame
            # distance does not find it: frames whose every such joint is turned within
            # UNUSUAL_MATCH of its turn of the seen frame's orientation are alike too. For
            # "very bad" only ("never play this"): good and bad are about the posture, which
            # they reach through the motion codes (measured: "bad" on the wrong posture
            # spread so lowered the right one too, -0.07 after 20 presses)
            q = self.graph_.frames.rotations
            # the surest few, evenly spread (neighbouring frames hold much the same turn)
            odd = odd[np.argsort(-w[odd], kind="stable")][:MAX_UNUSUAL_SEEN]
            odd = _evenly(np.sort(odd), MAX_POSE_SEEN)
            by_cols: dict[tuple[int, ...], list[int]] = {}
            for x in odd:
                by_cols.setdefault(tuple(np.flatnonzero(dev[x] > 0).tolist()), []).append(int(x))
            for key, xs in by_cols.items():
                cols = np.array(key)
                qc = q[:, cols]  # (T, c, 4), once for the probes turning these joints
                for x in xs:
                    cos = np.abs(np.einsum("tcj,cj->tc", qc, q[x, cols]))
                    ok = np.all(cos >= np.cos(0.5 * np.radians(UNUSUAL_MATCH * dev[x, cols])),
                                axis=1)
                    w[ok] = np.maximum(w[ok], w[x])
        if len(hot):
            # shaking recurs elsewhere in other poses: frames that shake the same joints
            # about as much (every joint of it within UNUSUAL_MATCH) are alike too, with the
            # whole run of frames around them that shakes any of those joints more than usual (the
            # shaking measure ramps over its window at a run's ends: measured, the first
            # frames of a shaking stretch went unlabelled and blends showed them)
            hot = hot[np.argsort(-w[hot], kind="stable")][:MAX_UNUSUAL_SEEN]
            starts = np.zeros(T, dtype=bool)
            starts[np.asarray(self.graph_.take_offsets[:-1], dtype=np.int64)] = True
            for x in hot:
                cols = np.flatnonzero(sig[x] != 0)
                ref = sig[x, cols]
                tol = UNUSUAL_MATCH * np.abs(ref)
                ok = np.all(np.abs(sig[:, cols] - ref) <= tol, axis=1)
                shaking = np.any(sig[:, cols] > 0, axis=1)
                run = np.cumsum(starts | np.diff(shaking, prepend=False))  # run ids
                ok = shaking & np.isin(run, run[ok & shaking])
                w[ok] = np.maximum(w[ok], w[x])
        return w

    def prepare_refine(self) -> None:
        """Compute now what the first motion label needs (the frame store's frame-distance
        features, a second or so per 10k frames, and how much each frame shakes), so that no
        press waits for it."""
        self._require()
        if self.refine_rule == "motion":
            self._frame_features()
            self._unusual()
            self._unusual_pose()
            import scipy.sparse.csgraph  # noqa: F401  (the first "very bad" needs it)

    def _unusual(self) -> np.ndarray:
        """Per frame-store frame and joint, how much more it shakes than the capture's usual
        motion, shape (T, J): the robust z-score (median and MAD over all frames) of the log
        RMS angular acceleration over ``DYN_WINDOW_S``, where it exceeds ``UNUSUAL_Z`` (else
        0). Computed once."""
        sig = self.__dict__.get("_sig")
        if sig is not None:
            return sig
        from kinesics.motion.motion import angular_velocity

        g = self.graph_
        o = g.take_offsets
        fps = float(g.fps)
        half = max(1, int(round(0.5 * DYN_WINDOW_S * fps)))
        T, J = int(o[-1]), g.frames.rotations.shape[1]
        shake = np.zeros((T, J))
        for i in range(len(o) - 1):
            a, b = int(o[i]), int(o[i + 1])
            om = angular_velocity(g.frames.rotations[a:b], fps)
            acc = np.zeros(om.shape[:2])
            if len(om) > 2:
                acc[1:-1] = np.sum((om[2:] - om[:-2]) ** 2, axis=-1) * (0.5 * fps) ** 2
            c = np.concatenate([np.zeros((1, J)), np.cumsum(acc, axis=0)])
            n = b - a
            lo = np.clip(np.arange(n) - half, 0, n)
            hi = np.clip(np.arange(n) + half + 1, 0, n)
            shake[a:b] = 0.5 * np.log((c[hi] - c[lo]) / np.maximum(hi - lo, 1)[:, None] + 1e-6)
        med = np.median(shake, axis=0)
        z = (shake - med) / np.maximum(1.4826 * np.median(np.abs(shake - med), axis=0), 1e-6)
        sig = np.where(z > UNUSUAL_Z, z, 0.0)
        self._sig = sig
        return sig

    def _unusual_pose(self) -> np.ndarray:
        """Per frame-store frame and joint, how far the joint is turned from its usual
        orientation (degrees), where that is unusual for it, shape (T, J): the angle to the
        joint's usual orientation over the capture (the mean of its nearer half of frames),
        kept where its robust z-score (median and MAD over all frames) exceeds
        ``UNUSUAL_Z`` and it is at least ``UNUSUAL_MIN_DEG`` (else 0). Computed once."""
        dev = self.__dict__.get("_pose_sig")
        if dev is not None:
            return dev
        q = np.asarray(self.graph_.frames.rotations, dtype=float)  # (T, J, 4)
        ref = q[len(q) // 2]
        aligned = np.where((np.sum(q * ref, axis=-1) < 0)[..., None], -q, q)
        def angles(center):
            center = center / np.maximum(np.linalg.norm(center, axis=-1, keepdims=True), 1e-12)
            return np.degrees(2.0 * np.arccos(np.clip(np.abs(np.sum(aligned * center, axis=-1)),
                                                      0.0, 1.0)))

        # the usual orientation: the mean of the half of the frames nearest the plain mean
        # (a turn held often, a look-away in a fifth of the capture, pulls the plain mean
        # towards itself and hides in the spread; measured: 3 in 4 such frames were not
        # unusual by the plain mean)
        ang = angles(aligned.mean(axis=0))
        near = ang <= np.median(ang, axis=0)
        ang = angles(np.einsum("tj,tjk->jk", near.astype(float), aligned))
        med = np.median(ang, axis=0)
        z = (ang - med) / np.maximum(1.4826 * np.median(np.abs(ang - med), axis=0), 1e-6)
        dev = np.where((z > UNUSUAL_Z) & (ang >= UNUSUAL_MIN_DEG), ang, 0.0)
        self._pose_sig = dev
        return dev

    def _frame_features(self):
        """The graph's frame-distance features of the frame store (computed once)."""
        ff = self.__dict__.get("_ff")
        if ff is None:
            from kinesics.graph.features import compute_features

            g = self.graph_
            o = g.take_offsets
            takes = [g.frames[int(o[i]):int(o[i + 1])] for i in range(len(o) - 1)]
            ff = compute_features(takes, GraphConfig.from_dict(g.config))
            self._ff = ff
        return ff

    def _apply_one(self, V0: np.ndarray, forbid: np.ndarray, r: Refinement) -> dict[str, Any]:
        """Apply one refinement to ``V0`` and the forbidden mask in place (see
        :meth:`edit`); return what it touched."""
        n_f = V0.shape[1]
        cols = np.arange(n_f) if r.scope == "everywhere" else np.array([r.combination])
        target = LABELS[r.label]
        if self.refine_rule == "paper" or not r.frames:
            if r.edge < 0:
                return {"edges": 0, "forbidden_edges": 0, "frames": 0}
            V0[r.edge, cols] = target
            return {"edges": 1, "forbidden_edges": 0, "frames": len(r.frames)}
        share, fade = self._edge_reach(r)
        # the edges that are mostly the labelled motion, show much of it or fade out through
        # it: very bad forbids them, good and bad lift a ban there (the posture's other
        # edges below are no part)
        shown = self.table_.motion_stop - self._shown_start()
        strong = np.flatnonzero((share >= FORBID_SHARE) | (fade >= FORBID_FADE)
                                | (share * shown >= FORBID_SECONDS * self.fps_))
        H = getattr(self.value_, "edge_codes_", None)
        if r.label != "very_bad" and H is not None and POSTURE_RATE > 0:
            # good and bad say whether the motion suits the voice: they reach, in part,
            # every edge of that posture (cosine of the edges' motion-code histograms)
            h = share @ H
            n = float(np.linalg.norm(h))
            if n > 0:
                share = np.maximum(share, POSTURE_RATE * np.clip(H @ (h / n), 0.0, 1.0))
        share = np.clip(share, 0.0, 1.0)  # a running sum's rounding must not overshoot
        hit = np.flatnonzero(share > 0)
        sub = np.ix_(hit, cols)
        V0[sub] += share[hit][:, None] * (target - V0[sub])
        forbid[np.ix_(strong, cols)] = r.label == "very_bad"
        return {"edges": int(len(hit)), "forbidden_edges": int(len(strong))
                if r.label == "very_bad" else 0, "frames": int(len(r.frames))}

    def _resolve(self, V0: np.ndarray, forbid: np.ndarray, tol: float | None,
                 new: Sequence[Refinement] = (), before: dict | None = None) -> int:
        vf = self.value_
        vf.V0_ = V0
        vf.set_forbidden(forbid)
        vf.V_, vf.sweeps_ = vf.solve(V0, warm=vf.V_, tol=tol)
        self._loose = True  # a saved model is solved again from V0 (polish)
        if new:
            after = vf.forbid_report()
            notes = _forbid_notes(before or {}, after)
            for r in new:
                rep = self.reports_[r.id]
                rep["scope"] = r.scope
                rep["label"] = r.label
                rep["could_not"] = notes if r.label == "very_bad" else []
        return vf.sweeps_

    def polish(self) -> int:
        """Solve ``V*`` again from ``V0`` to the value function's own tolerance (after
        :meth:`refine` or :meth:`undo`): the solved values then depend on the active labels
        only. Returns the sweeps used."""
        self._require()
        vf = self.value_
        vf.V_, vf.sweeps_ = vf.solve(vf.V0_)
        self._loose = False
        return vf.sweeps_

    def undo(self, n: int = 1, tol: float | None = None) -> int:
        """Deactivate the last ``n`` active feedback items and re-solve ``V*``.

        ``V0`` is rebuilt from the training values with the remaining active items applied in
        order; the undone items stay in the history (inactive). Returns the sweeps used.
        """
        self._require()
        active = [i for i, a in enumerate(self.active_) if a]
        if not 0 <= n <= len(active):
            raise KinesicsError(f"cannot undo {n} feedback items: {len(active)} are active")
        for i in active[len(active) - n:]:
            self.active_[i] = False
        return self._rebuild(tol)

    def undo_id(self, ids: str | Sequence[str], tol: float | None = None) -> int:
        """Deactivate the active refinements with these ids (a press id, or ``r<n>``) and
        re-solve; the later ones stay applied, in their order. Returns the sweeps used."""
        self._require()
        want = [ids] if isinstance(ids, str) else list(ids)
        where = {r.id: i for i, r in enumerate(self.feedback_)}
        for x in want:
            i = where.get(x)
            if i is None or not self.active_[i]:
                known = [r.id for r, a in zip(self.feedback_, self.active_, strict=True) if a]
                raise KinesicsError(f"no active refinement {x!r}; active: "
                                    f"{', '.join(known) or 'none'}")
            self.active_[i] = False
        return self._rebuild(tol)

    def _rebuild(self, tol: float | None = None) -> int:
        vf = self.value_
        V0 = vf.V0_base_.copy()
        forbid = np.zeros(V0.shape, dtype=bool)
        for r, a in zip(self.feedback_, self.active_, strict=True):
            if a:
                self.reports_[r.id] = self._apply_one(V0, forbid, r)
        return self._resolve(V0, forbid, tol)

    def refinements(self, active_only: bool = True) -> list[dict[str, Any]]:
        """The refinement history, oldest first: id, label, scope, context, frames and edges
        affected, source, time, active (what ``kinesics info`` and ``refine --list`` show)."""
        self._require()
        out = []
        for r, a in zip(self.feedback_, self.active_, strict=True):
            if active_only and not a:
                continue
            rep = self.reports_.get(r.id, {})
            out.append({"id": r.id, "label": r.label, "scope": r.scope,
                        "combination": int(r.combination), "frames": len(r.frames),
                        "first_frame": int(min(r.frames)) if r.frames else None,
                        "edge": int(r.edge), "edges": rep.get("edges"),
                        "forbidden_edges": rep.get("forbidden_edges"), "source": r.source,
                        "time": r.time, "active": bool(a)})
        return out

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> None:
        """Write the model as one versioned file (atomic; no pickle); values refined with a
        loose tolerance are solved to the full one first (:meth:`polish`)."""
        self._require()
        if self._loose:
            self.polish()
        arrays: dict[str, np.ndarray] = {}
        gmeta, garr = self.graph_.to_arrays()
        arrays.update({f"graph.{k}": v for k, v in garr.items()})
        arrays.update({f"codes.{k}": v for k, v in self.codes_.to_arrays().items()})
        arrays.update({f"quant.{k}": v for k, v in self.quantizer_.to_arrays().items()})
        vf = self.value_
        arrays.update({f"value.{k}": v for k, v in vf.to_arrays().items()})
        arrays["value.train_index"] = np.asarray(self.train_index_, dtype=np.int32)
        arrays.update(_refinement_arrays(self.feedback_, self.active_))
        if vf.forbid_ is not None:
            arrays["value.forbid"] = np.asarray(vf.forbid_, dtype=bool)
        if getattr(self, "gestures_", None) is not None:
            arrays.update({f"gest.{k}": v for k, v in self.gestures_.to_arrays().items()})
            arrays.update({f"trig.{k}": v for k, v in self.trigger_.to_arrays().items()})
        meta = {
            "software_version": __version__,
            "settings": self.settings.to_dict(),
            "takes": list(self.take_names_),
            "feature_names": list(self.feature_names_),
            "fps": self.fps_,
            "prosody": asdict(self.prosody_),
            "graph": gmeta,
            "timings": getattr(self, "timings_", {}),
            "gestures_found": getattr(self, "gestures_found_", None),
            "gesture_kinds_found": getattr(self, "gesture_kinds_found_", None),
        }
        save_archive(path, MODEL_KIND, MODEL_VERSION, meta, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> ListenerModel:
        """Read a model file; refuses damaged, truncated, foreign or unknown-version files."""
        meta, arrays, version = load_archive(path, MODEL_KIND, (1, MODEL_VERSION))
        # every field and array, its type, shape, range and cross-references, before use
        checked = check_model_archive(path, meta, arrays, TrainSettings)
        history = (["feedback.edge", "feedback.combination", "feedback.label",
                    "feedback.active"] if version == 1 else
                   [f"refine.{k}" for k in _REFINE_ARRAYS])
        require(arrays, path, ["value.V0_base", "value.V0", "value.V", "value.P",
                               "value.sigma", "value.sweeps", "value.train_index", *history])
        try:
            settings = TrainSettings.from_dict(meta["settings"])
            if version == 1:  # its labels were edge labels: keep reading them so
                settings = replace(settings, refine_rule="paper")
            model = cls(settings)
            graph = MotionGraph.from_arrays(meta["graph"], _prefixed(arrays, "graph."), path,
                                            "graph.", checked=checked)
            codes = MotionCodes.from_arrays(_prefixed(arrays, "codes."))
            quant = MIQuantizer.from_arrays(_prefixed(arrays, "quant."))
            table = edge_table_from_graph(graph)
            vf = settings.value_function()
            vf = ValueFunction.from_arrays(table, _prefixed(arrays, "value."),
                                           **{k: getattr(vf, k) for k in
                                              ("gamma", "transition", "expectation",
                                               "choice_power", "choice", "half_life_s",
                                               "weigh_transitions", "transition_cost")})
            if vf.n_combinations_ != quant.n_combinations_:
                raise ModelFileError(f"{path}: damaged model: the value table has "
                                     f"{vf.n_combinations_} feature combinations, the "
                                     f"quantizer {quant.n_combinations_}")
            if version == 1:
                labels = list(LABELS)
                fb = [Refinement(labels[int(lab)], int(c), edge=int(e), id=f"r{i + 1}",
                                 source="model v1")
                      for i, (e, c, lab) in enumerate(zip(
                          arrays["feedback.edge"], arrays["feedback.combination"],
                          arrays["feedback.label"], strict=True))]
                active = [bool(a) for a in arrays["feedback.active"]]
            else:
                fb, active = _refinements_from_arrays(_prefixed(arrays, "refine."))
            if "value.forbid" in arrays:
                vf.set_forbidden(np.asarray(arrays["value.forbid"], dtype=bool))
            prosody = ProsodyConfig(**_prosody_of_file(meta["prosody"]))
            gestures = trigger = None
            if any(k.startswith("gest.") for k in arrays):
                gestures = GestureLibrary.from_arrays(_prefixed(arrays, "gest."))
                trigger = GestureTriggers.from_arrays(_prefixed(arrays, "trig."))
        except ModelFileError:
            raise
        except (KeyError, TypeError, ValueError, IndexError, KinesicsError) as exc:
            raise ModelFileError(f"{path}: damaged or incompatible model file ({exc})") from None
        model.graph_ = graph
        model.codes_ = codes
        model.quantizer_ = quant
        model.table_ = table
        model.value_ = vf
        model.take_names_ = list(meta["takes"])
        model.feature_names_ = tuple(meta["feature_names"])
        model.fps_ = float(meta["fps"])
        model.prosody_ = prosody
        model.gestures_, model.trigger_ = gestures, trigger
        model.feedback_ = fb
        model.active_ = active
        model.reports_ = {}
        if len(model.active_) != len(fb):
            raise ModelFileError(f"{path}: damaged model: feedback history is inconsistent")
        model.timings_ = dict(meta.get("timings", {}))
        found = meta.get("gestures_found")
        model.gestures_found_ = ({str(k): int(v) for k, v in found.items()}
                                 if isinstance(found, dict) else None)
        kf = meta.get("gesture_kinds_found")
        model.gesture_kinds_found_ = ({str(k): int(v) for k, v in kf.items()}
                                      if isinstance(kf, dict) else None)
        model.train_index_ = arrays["value.train_index"]
        model.path_ = Path(path)
        return model


def _evenly(idx: np.ndarray, n: int) -> np.ndarray:
    """At most ``n`` of the entries of ``idx``, evenly spaced (all of them when fewer)."""
    if len(idx) <= n:
        return idx
    return idx[np.unique(np.round(np.linspace(0, len(idx) - 1, n)).astype(int))]


def _trigger_column_sets(names: Sequence[str], brief: Sequence[int]
                         ) -> dict[str, list[int] | None]:
    """The candidate column sets of the gesture triggers (:meth:`GestureTriggers.fit` takes,
    per kind, the one that times it best on takes left out): the brief cues
    (:func:`~kinesics.audio.brief_feature_names`: column indices ``brief`` into ``names``),
    those of loudness alone (``loudness_*``, ``loud_rise_*``, ``intensity_drop``), the other
    brief cues alone (pitch slopes, pauses, voiced runs), and every column.

    A listener's gesture answers one kind of cue, and a tree offered both families splits on
    the other one by chance with a few dozen gestures (measured: chin lifts after a pitch fall
    and a pause were timed 0.62 with the loudness rises among the brief cues, 0.69 with
    the families apart, 0.70 before the rises were added)."""
    brief = [int(i) for i in brief]
    loud = [i for i in brief if names[i].startswith(("loudness_", "loud_rise_", "intensity_"))]
    rest = [i for i in brief if i not in loud]
    sets: dict[str, list[int] | None] = {"brief": brief}
    if loud and rest:
        sets["pitch"], sets["loudness"] = rest, loud
    sets["all"] = None
    return sets


def _prosody_of_file(table: dict[str, Any]) -> dict[str, Any]:
    """A model file's ``prosody`` table as :class:`ProsodyConfig` fields. Files written before
    the brief loudness columns (``loud_windows_s``), the loudness rises (``rise_z``) or the
    columns after a pause (``after_pause``) have none of them: they load without them, so
    their feature columns stay the ones they were trained on."""
    out = dict(table)
    out.setdefault("loud_windows_s", ())
    out.setdefault("rise_z", ())  # and before the loud_rise_* columns
    out.setdefault("after_pause", False)  # and before since_pause_s / pitch_pause_slope
    return out


def load_runtime(path: str | os.PathLike) -> RuntimeModel:
    """A :class:`~kinesics.runtime.RuntimeModel` straight from a model file (what a server or
    ``kinesics generate`` plays)."""
    return ListenerModel.load(path).compile()


_REFINE_ARRAYS = ("id", "label", "scope", "combination", "edge", "active", "time", "source",
                  "frame_ptr", "frames", "weights")


def reaction_window(time_s: float, reaction_s: float, window_s: float, fps: float
                    ) -> tuple[int, int, int]:
    """The output frames a press at ``time_s`` rates: ``(centre, first, stop)``.

    A watcher presses ``reaction_s +- window_s / 2`` seconds after the motion they object to
    appeared, so that motion began somewhere in ``[time_s - reaction_s - window_s / 2,
    time_s - reaction_s + window_s / 2]`` and, unless it was brief, is still on screen at the
    press. The frames rated are ``[first, stop)``, from the earliest possible onset through
    the pressed frame; :func:`reaction_weights` gives each the probability that it shows
    what was pressed (that the onset was before it). ``centre`` is the frame ``reaction_s``
    before the press (its voice context is the press's). ``first`` may reach before frame 0
    (the caller clamps to what it recorded)."""
    centre = int(math.floor((time_s - reaction_s) * float(fps) + 1e-9))
    first = int(math.ceil((time_s - reaction_s - 0.5 * window_s) * float(fps) - 1e-9))
    stop = int(math.floor(time_s * float(fps) + 1e-9)) + 1
    return centre, first, stop


def reaction_weights(first: int, stop: int, time_s: float, reaction_s: float, window_s: float,
                     fps: float) -> np.ndarray:
    """Per output frame ``first .. stop - 1``, the probability that the motion pressed about
    was on screen there: the chance that it had appeared by then, for a reaction time uniform
    in ``reaction_s +- window_s / 2`` (0 before the earliest onset, 1 from the latest on;
    with ``window_s = 0`` a step at ``reaction_s`` before the press). Shape ``(stop -
    first,)``."""
    lag = float(time_s) - np.arange(int(first), int(stop), dtype=float) / float(fps)
    late = float(reaction_s) + 0.5 * float(window_s)
    if window_s <= 0:
        return (lag <= late + 1e-9).astype(float)
    return np.clip((late - lag) / float(window_s), 0.0, 1.0)


def seen_refinement(graph, table, label: str, combination: int, scope: str,
                    edges: np.ndarray, offsets: np.ndarray, edge: int = -1,
                    source: str = "press", frame_weights: np.ndarray | None = None
                    ) -> Refinement:
    """The :class:`Refinement` of a press: the frame-store frames shown by output frames that
    played decision edges ``edges`` at ``offsets`` frames since each decision (the reaction
    window), in the context ``combination``; ``edge`` is what the paper's rule rates.
    ``frame_weights`` (shape like ``edges``, in [0, 1]; :func:`reaction_weights`) scales each
    output frame's picture shares (default 1)."""
    fa, wa, fb, wb = shown_frames(graph.node_frame, table, graph.blend_frames, edges, offsets)
    if frame_weights is not None:
        tw = np.asarray(frame_weights, dtype=float)
        wa, wb = wa * tw, wb * tw
    frames, weights = _frame_weights(np.concatenate([fa, fb]), np.concatenate([wa, wb]))
    return Refinement(label, int(combination), scope, frames, weights, int(edge),
                      source=source)


def clip_refinement(graph, table, feedback: Feedback, source: str = "api") -> Refinement:
    """The :class:`Refinement` of an edge label (a CSV row): the frames the edge shows from
    its choice to the next (a blend frame shows two), in its context and scope."""
    e = int(feedback.edge)
    n = int(table.duration_frames[e])
    r = seen_refinement(graph, table, feedback.label, feedback.combination, feedback.scope,
                        np.full(n, e), np.arange(n), e, source)
    return r


def _refinement_arrays(items: Sequence[Refinement], active: Sequence[bool]
                       ) -> dict[str, np.ndarray]:
    """The refinement history as the model file's ``refine.*`` arrays."""
    labels, scopes = list(LABELS), list(SCOPES)
    ptr = np.concatenate(([0], np.cumsum([len(r.frames) for r in items]))).astype(np.int64)
    return {
        "refine.id": np.array([r.id for r in items], dtype="U64").reshape(-1),
        "refine.label": np.array([labels.index(r.label) for r in items], dtype=np.int8),
        "refine.scope": np.array([scopes.index(r.scope) for r in items], dtype=np.int8),
        "refine.combination": np.array([r.combination for r in items], dtype=np.int64),
        "refine.edge": np.array([r.edge for r in items], dtype=np.int64),
        "refine.active": np.array(list(active), dtype=bool),
        "refine.time": np.array([r.time for r in items], dtype=float),
        "refine.source": np.array([r.source for r in items], dtype="U32").reshape(-1),
        "refine.frame_ptr": ptr,
        "refine.frames": np.array([f for r in items for f in r.frames], dtype=np.int64),
        "refine.weights": np.array([w for r in items for w in r.weights], dtype=float),
    }


def _refinements_from_arrays(a: dict[str, np.ndarray]) -> tuple[list[Refinement], list[bool]]:
    labels, scopes = list(LABELS), list(SCOPES)
    ptr = a["frame_ptr"]
    out = []
    for i in range(len(a["label"])):
        p0, p1 = int(ptr[i]), int(ptr[i + 1])
        out.append(Refinement(labels[int(a["label"][i])], int(a["combination"][i]),
                              scopes[int(a["scope"][i])],
                              tuple(int(f) for f in a["frames"][p0:p1]),
                              tuple(float(w) for w in a["weights"][p0:p1]),
                              int(a["edge"][i]), str(a["id"][i]), float(a["time"][i]),
                              str(a["source"][i])))
    return out, [bool(x) for x in a["active"]]


def _frame_weights(frames: np.ndarray, weights: np.ndarray
                   ) -> tuple[tuple[int, ...], tuple[float, ...]]:
    """Frames with positive weight, sorted and unique (the largest weight of each), as the
    tuples a :class:`Refinement` holds."""
    frames = np.asarray(frames, dtype=np.int64)
    weights = np.asarray(weights, dtype=float)
    keep = weights > 0
    frames, weights = frames[keep], np.minimum(weights[keep], 1.0)
    u, inv = np.unique(frames, return_inverse=True)
    w = np.zeros(len(u))
    np.maximum.at(w, inv, weights)
    return tuple(int(f) for f in u), tuple(float(x) for x in w)


def _forbid_notes(before: dict, after: dict) -> list[str]:
    """What a "very bad" label could not do, from the value function's forbid reports before
    and after it (sentences for the ack and the page)."""
    notes = []
    if after.get("empty", 0) > before.get("empty", 0):
        notes.append(f"it would forbid every edge in {after['empty']} voice context(s): there "
                     "nothing is forbidden, the motion is only lowered")
    if after.get("dead_ends", 0) > before.get("dead_ends", 0):
        notes.append(f"{after['dead_ends'] - before.get('dead_ends', 0)} (node, context) "
                     "places lead back to the rest only through this motion: there it is lowered, "
                     "not forbidden")
    if after.get("unreachable", 0) > before.get("unreachable", 0):
        notes.append(f"{after['unreachable'] - before.get('unreachable', 0)} (node, context) "
                     "places are now reached only through forbidden motion")
    return notes


def _prefixed(arrays: dict[str, np.ndarray], prefix: str) -> dict[str, np.ndarray]:
    return {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}


def _runtime(model: ListenerModel | RuntimeModel) -> RuntimeModel:
    if isinstance(model, RuntimeModel):
        return model
    if isinstance(model, ListenerModel):
        return model.compile()
    raise KinesicsError(f"expected a ListenerModel or a RuntimeModel, got "
                        f"{type(model).__name__}")


@dataclass(frozen=True, eq=False)
class Generated:
    """A generated response: the motion and, per frame, the voice features and chosen edge."""

    motion: Any  # kinesics.motion.Motion
    combinations: np.ndarray  # (T,) feature combination current at each frame
    edges: np.ndarray  # (T,) decision edge each frame belongs to
    features: FeatureTrack  # the raw windowed voice features
    decisions: np.ndarray  # (T,) bool: a newly chosen clip starts at this frame
    kinds: np.ndarray  # (T,) kind of each frame's edge (0 continuation, 1 transition)


def generate(model: ListenerModel | RuntimeModel, audio, policy="value", seed: int = 0,
             start_node: int | None = None) -> Generated:
    """Respond to a whole :class:`kinesics.audio.Audio` in memory (frame i = time i/fps).

    One :class:`~kinesics.runtime.ListenerSession` plays the features of the whole audio (the
    batch extractor's values, identical to the streaming ones)."""
    from kinesics.audio import extract_features
    from kinesics.motion import Motion

    rt = _runtime(model)
    feats = extract_features(audio, rt.fps, rt.prosody)
    session = ListenerSession(rt, policy, seed, sample_rate=float(audio.sample_rate),
                              start_node=start_node)
    block = session.push_features(feats.values)
    motion = Motion(rt.skeleton, block.translations, block.rotations, rt.fps)
    return Generated(motion, block.combination, block.edge, feats, block.decision, block.kind)


def generate_file(model: ListenerModel | RuntimeModel, audio_path: str | os.PathLike,
                  out_path: str | os.PathLike, policy="value", seed: int = 0,
                  channel: int | None = None, features_out: str | os.PathLike | None = None,
                  block_s: float = 10.0) -> dict[str, Any]:
    """Stream an audio file through a :class:`~kinesics.runtime.ListenerSession` into a BVH
    file (and optionally a features CSV).

    The audio is read in blocks of ``block_s`` seconds and pushed into the session; frames are
    written as they come, so memory does not grow with the file's length. The BVH has exactly
    ``n_frames_for(samples, rate, fps)`` frames. Both outputs are written atomically: an error
    leaves neither file behind.
    """
    import contextlib

    import soundfile as sf

    from kinesics.audio import n_frames_for
    from kinesics.errors import AudioError
    from kinesics.fileio import atomic_write
    from kinesics.motion import Motion
    from kinesics.motion.bvh import BVHWriter

    rt = _runtime(model)
    name = str(audio_path)
    if not Path(name).is_file():
        raise AudioError(f"{name}: no such file")
    try:
        info = sf.info(name)
    except (sf.LibsndfileError, RuntimeError, TypeError, ValueError, OSError) as exc:
        raise AudioError(f"{name}: cannot read it as audio ({exc}); expected a WAV, FLAC or OGG "
                         "file that libsndfile can open") from None
    sr = float(info.samplerate)
    n_samples = int(info.frames)
    if n_samples == 0:
        raise AudioError(f"{name}: the file holds no audio samples (0 s)")
    if channel is not None and not 0 <= channel < info.channels:
        raise AudioError(f"{name}: channel {channel} does not exist; the file has "
                         f"{info.channels} channel(s) (0..{info.channels - 1})")
    window = rt.prosody.window_s
    if n_samples / sr < window:
        raise AudioError(f"{name}: the audio lasts {n_samples / sr:.3f} s, shorter than the "
                         f"{window:g} s feature window")
    fps = rt.fps
    T = n_frames_for(n_samples, sr, fps)
    skeleton = rt.skeleton
    session = ListenerSession(rt, policy, seed, sample_rate=sr, channel=channel)
    blocksize = max(1, int(round(block_s * sr)))
    with contextlib.ExitStack() as stack:
        writer = stack.enter_context(BVHWriter(out_path, skeleton, T, fps))
        csv_fh = None
        if features_out is not None:
            csv_fh = stack.enter_context(atomic_write(features_out, "w", encoding="utf-8",
                                                      newline=""))
            names = rt.quantizer.selected_names_
            csv_fh.write(",".join(["frame", "time_s", "combination", *names, "edge", "node",
                                   "edge_kind"]) + "\n")
        done = 0
        try:
            blocks = sf.blocks(name, blocksize=blocksize, dtype="float64", always_2d=True)
            for block in blocks:
                frames = session.push_audio_block(block)
                if not len(frames):
                    continue
                writer.write(Motion(skeleton, frames.translations, frames.rotations, fps))
                if csv_fh is not None:
                    _write_feature_rows(csv_fh, rt, done, fps, frames.combination, frames.edge)
                done += len(frames)
        except sf.LibsndfileError as exc:
            raise AudioError(f"{name}: cannot read it as audio ({exc})") from None
        except AudioError as exc:  # e.g. NaN samples found by the extractor: name the file
            if str(exc).startswith(name):
                raise
            raise AudioError(f"{name}: {exc}") from None
        if done != T:
            raise AudioError(f"{name}: expected {T} feature frames from {n_samples} samples, "
                             f"got {done} (file changed while reading?)")
    return {"frames": T, "fps": fps, "audio_s": n_samples / sr, "sample_rate": sr,
            "decisions": session.n_decisions, "policy": session.policy_name, "seed": seed,
            "out": str(out_path)}


def _write_feature_rows(fh, rt: RuntimeModel, start: int, fps: float, combos: np.ndarray,
                        edges: np.ndarray) -> None:
    levels = rt.quantizer.combinations_[combos]
    table = rt.table
    kinds = np.where(table.kind[edges] == TRANSITION, "transition", "continuation")
    nodes = table.src[edges]
    rows = []
    for i in range(len(combos)):
        f = start + i
        lv = ",".join(str(int(x)) for x in levels[i])
        rows.append(f"{f},{f / fps:.6f},{int(combos[i])},{lv},{int(edges[i])},{int(nodes[i])},"
                    f"{kinds[i]}\n")
    fh.write("".join(rows))
