"""ListenerSession: one listening character, audio samples in, pose frames out (Sans-I/O).

The session is the one place where the method's loop runs: audio block -> streaming voice
features -> quantizer -> at each decision point a choice among the node's out-edges -> frames.
It reads no socket, file or clock: a driver (offline ``generate``, the evaluation, a server, a
game-engine stream) pushes samples (or precomputed features) and takes the frames they make.
Frame ``i`` is the response at time ``i / fps`` of the audio; it exists as soon as the audio
has reached that time, so the output runs exactly as fast as the input.

Per-listener state only: the streaming extractor, the position in the graph, the clip being
played, the randomness, and (optionally, capped) a log of recent decisions. The
:class:`~kinesics.runtime.RuntimeModel` it plays is shared and never changed. Memory does not
grow with the session's length.
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from kinesics.audio import StreamingExtractor, n_frames_for
from kinesics.errors import KinesicsError
from kinesics.graph.graph import TRANSITION
from kinesics.graph.walk import Player
from kinesics.learn.gestures import rising
from kinesics.runtime.choice import ChoiceRule
from kinesics.runtime.model import Policy, RuntimeModel

__all__ = ["MAX_DECISION_LOG", "Decision", "Frame", "FrameBlock", "ListenerSession",
           "SessionState", "SharedInputs", "shared_inputs"]

#: Largest decision log a session keeps (``keep_decisions``).
MAX_DECISION_LOG = 100_000


@dataclass(frozen=True)
class Decision:
    """One choice: at output frame ``frame`` the clip of ``edge`` (leaving ``node``) started,
    chosen under feature combination ``combination`` with probability ``probability``."""

    frame: int
    node: int
    edge: int
    combination: int
    probability: float


@dataclass(frozen=True, eq=False)
class Frame:
    """One output frame.

    Attributes
    ----------
    index : int
        Frame number from the session's start (time ``index / fps``).
    time_s : float
    translations : ndarray, shape (J, 3)
        Every joint's local translation (the root's is its world position).
    rotations : ndarray, shape (J, 4)
        Local joint rotations, unit quaternions ``(w, x, y, z)``.
    edge, node : int
        The edge whose clip this frame belongs to and the node where it was chosen.
    kind : int
        That edge's kind (0 continuation, 1 transition).
    combination : int
        The discrete voice-feature combination current at this frame.
    decision : bool
        True at the first frame of a newly chosen clip.
    features : ndarray, shape (D,) or None
        The raw voice features of this frame, when the session computed them.
    gesture : int
        The recorded gesture layered on this frame (index into the runtime's gesture
        library), or -1.
    """

    index: int
    time_s: float
    translations: np.ndarray
    rotations: np.ndarray
    edge: int
    node: int
    kind: int
    combination: int
    decision: bool
    features: np.ndarray | None = None
    gesture: int = -1

    @property
    def root_position(self) -> np.ndarray:
        """World position of the root, shape (3,)."""
        return self.translations[0]


@dataclass(frozen=True, eq=False)
class FrameBlock:
    """Consecutive output frames as arrays (what :meth:`ListenerSession.push_audio_block`
    returns; :meth:`frames` gives them one by one)."""

    start: int
    fps: float
    translations: np.ndarray  # (n, J, 3)
    rotations: np.ndarray  # (n, J, 4)
    edge: np.ndarray  # (n,)
    node: np.ndarray  # (n,)
    kind: np.ndarray  # (n,) int8
    combination: np.ndarray  # (n,)
    decision: np.ndarray  # (n,) bool
    features: np.ndarray | None = None  # (n, D)
    gesture: np.ndarray | None = None  # (n,) gesture index, -1 none

    def __len__(self) -> int:
        return int(self.edge.shape[0])

    @property
    def times_s(self) -> np.ndarray:
        """Time of each frame, shape (n,)."""
        return (self.start + np.arange(len(self))) / self.fps

    def frames(self) -> list[Frame]:
        """The block as :class:`Frame` objects (array views, no copies)."""
        f, g = self.features, self.gesture
        return [Frame(self.start + i, (self.start + i) / self.fps, self.translations[i],
                      self.rotations[i], int(self.edge[i]), int(self.node[i]),
                      int(self.kind[i]), int(self.combination[i]), bool(self.decision[i]),
                      None if f is None else f[i], -1 if g is None else int(g[i]))
                for i in range(len(self))]

    def __iter__(self) -> Iterator[Frame]:
        return iter(self.frames())


@dataclass(frozen=True, eq=False)
class SharedInputs:
    """What a block of voice features means to one runtime model, the same for every session
    of it (:func:`shared_inputs`): the discrete combination of each frame ``(T,)`` and, per
    gesture kind whose trigger fires, where a gesture of that kind may start ``(T,)`` bool
    (None without a gesture layer)."""

    runtime: RuntimeModel
    combinations: np.ndarray
    gesture_fire: dict[str, np.ndarray] | None


def gesture_fire(runtime: RuntimeModel, x: np.ndarray) -> dict[str, np.ndarray]:
    """Per firing gesture kind, the frames of ``x`` ``(T, D)`` where its trigger's
    probability reaches its threshold."""
    return {k: t.probability(x) >= t.threshold_ for k, t in runtime.trigger.firing().items()}


def shared_inputs(runtime: RuntimeModel, features: np.ndarray) -> SharedInputs:
    """The per-runtime part of :meth:`ListenerSession.push_features` for ``features`` ``(T,
    D)``, computed once for every session of ``runtime`` that hears this block."""
    x = np.asarray(features, dtype=float)
    if not len(x):
        return SharedInputs(runtime, np.zeros(0, dtype=np.int64), None)
    combos = runtime.combinations(x)
    fire = gesture_fire(runtime, x) if runtime.trigger is not None else None
    return SharedInputs(runtime, combos, fire)


@dataclass(frozen=True)
class SessionState:
    """What the session is doing now (:attr:`ListenerSession.current`).

    ``frame`` is the next frame to be produced and ``time_s`` its time; ``edge`` the clip
    being played (-1 before the first decision); ``node`` where the next decision happens;
    ``combination`` and ``features`` the latest voice features seen.
    """

    frame: int
    time_s: float
    edge: int
    node: int
    combination: int
    features: np.ndarray | None
    decisions: int
    policy: str


class ListenerSession:
    """One character listening to one voice (module notes).

    Parameters
    ----------
    runtime : RuntimeModel
        Shared, read-only.
    policy : str, Policy or ChoiceRule
        ``"value"`` (the method), ``"greedy"``, ``"random"``, a :class:`Policy`, or a choice
        rule to use with V*.
    seed : int
        Seeds every random choice: the same seed and input give the same frames.
    sample_rate : float
        Rate of the audio that :meth:`push_audio` will get.
    channel : int or None
        Channel of multi-channel blocks; None mixes down.
    start_node : int or None
        Node to start at; by default one drawn from the seed among
        :attr:`RuntimeModel.start_nodes` (never inside forbidden motion).
    keep_decisions : int
        Keep a log of the last this many decisions (:attr:`decisions`; 0: none; at most
        :data:`MAX_DECISION_LOG`).
    raw_features : bool
        Compute every raw voice feature (the frames' ``features``). False: only those the
        model reads (:attr:`RuntimeModel.feature_columns`), the others NaN; the frames'
        poses and decisions are the same, at about half the CPU of the voice features.
    """

    def __init__(self, runtime: RuntimeModel, policy: str | Policy | ChoiceRule = "value",
                 seed: int = 0, *, sample_rate: float = 16000.0, channel: int | None = None,
                 start_node: int | None = None, keep_decisions: int = 0,
                 raw_features: bool = True):
        if not isinstance(runtime, RuntimeModel):
            raise KinesicsError(f"a ListenerSession plays a RuntimeModel (ListenerModel."
                                f"compile()), got {type(runtime).__name__}")
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise KinesicsError(f"seed must be an integer >= 0, got {seed!r}")
        keep = int(keep_decisions)
        if not 0 <= keep <= MAX_DECISION_LOG:
            raise KinesicsError(f"keep_decisions must be in 0..{MAX_DECISION_LOG}, got "
                                f"{keep_decisions!r}")
        if start_node is not None and not 0 <= int(start_node) < runtime.table.n_nodes:
            raise KinesicsError(f"start node {start_node} outside 0..{runtime.table.n_nodes - 1}")
        self.runtime = runtime
        self._values, self._rule, self.policy_name = runtime.policy(policy)
        self._args = (int(seed), float(sample_rate), channel, start_node, keep)
        self._columns = None if raw_features else runtime.feature_columns
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the state right after construction (same seed, no audio heard)."""
        seed, sr, channel, start_node, keep = self._args
        rt = self.runtime
        self._extractor: StreamingExtractor | None = None
        self._sample_rate, self._channel = sr, channel
        self._rng = np.random.default_rng(seed)
        if start_node is None:  # drawn from the seed, never inside forbidden motion
            nodes = rt.start_nodes
            node = int(nodes[self._rng.integers(len(nodes))])
        else:
            node = int(start_node)
        self._player = Player(rt.graph, node, seed=seed, clip=rt.edge_clip)
        self._node = node
        self._combination = 0
        self._features: np.ndarray | None = None
        self._edge = -1
        self._edge_node = node
        self._clip_t: np.ndarray | None = None
        self._clip_r: np.ndarray | None = None
        self._pos = 0
        self._frame = 0
        self._n_decisions = 0
        self._pending: np.ndarray | None = None
        self._decisions: deque[Decision] | None = deque(maxlen=keep) if keep else None
        self._gesture_rng = np.random.default_rng([seed, 1])  # nods never shift posture choices
        self._gesture = -1  # gesture playing, and the frame it started at
        self._gesture_start = 0
        self._last_gesture: dict[str, int] = {}  # per kind: the frame it last started at
        # per kind with a firing delay: the "may start" mask of the last delay frames heard
        self._fire_tail: dict[str, np.ndarray] = {}
        self._fire_prev: dict[str, bool] = {}  # per kind: reached the threshold last frame

    def snapshot(self) -> dict:
        """An opaque copy of the session's state; :meth:`restore` returns to it."""
        keep = ("_extractor", "_rng", "_player", "_node", "_combination", "_features", "_edge",
                "_edge_node", "_clip_t", "_clip_r", "_pos", "_frame", "_n_decisions",
                "_pending", "_decisions", "_values", "_gesture_rng", "_gesture",
                "_gesture_start", "_last_gesture", "_fire_tail", "_fire_prev")
        state = {}
        for k in keep:
            v = getattr(self, k)
            if k == "_player":  # the player shares the (immutable) runtime: copy its state only
                v = (v.node, v.yaw, v.shift.copy(), v.frames_played,
                     copy.deepcopy(v.rng.bit_generator.state))
            elif k in ("_rng", "_gesture_rng"):
                v = copy.deepcopy(v.bit_generator.state)
            elif k in ("_clip_t", "_clip_r", "_values"):
                pass  # never written in place: sharing them is a copy
            else:
                v = copy.deepcopy(v)
            state[k] = v
        return {"runtime": id(self.runtime), "state": state}

    def restore(self, snapshot: dict) -> None:
        """Return to a state taken by :meth:`snapshot` of a session on the same runtime."""
        if not isinstance(snapshot, dict) or snapshot.get("runtime") != id(self.runtime):
            raise KinesicsError("this snapshot is not of a session on this runtime model")
        for k, v in snapshot["state"].items():
            if k == "_player":
                node, yaw, shift, played, rng_state = v
                p = self._player
                p.node, p.yaw, p.shift, p.frames_played = node, yaw, shift.copy(), played
                p.rng.bit_generator.state = copy.deepcopy(rng_state)
            elif k in ("_rng", "_gesture_rng"):
                getattr(self, k).bit_generator.state = copy.deepcopy(v)
            elif k in ("_clip_t", "_clip_r", "_values"):
                setattr(self, k, v)
            else:
                setattr(self, k, copy.deepcopy(v))

    @property
    def current(self) -> SessionState:
        """The current edge, node, combination, raw features and time."""
        f = self._features
        return SessionState(self._frame, self._frame / self.runtime.fps, self._edge, self._node,
                            self._combination, None if f is None else f.copy(),
                            self._n_decisions, self.policy_name)

    @property
    def decisions(self) -> list[Decision]:
        """The logged decisions, oldest first (empty unless ``keep_decisions`` was set)."""
        return list(self._decisions) if self._decisions is not None else []

    @property
    def n_decisions(self) -> int:
        """Decisions made so far."""
        return self._n_decisions

    def frames_for(self, n_samples: int) -> int:
        """Frames that ``n_samples`` samples of audio at the session's rate give (the same
        count as the offline features: :func:`kinesics.audio.n_frames_for`)."""
        return n_frames_for(int(n_samples), self._sample_rate, self.runtime.fps)

    def swap_values(self, values: np.ndarray) -> None:
        """Play with another value table from the next decision on (never mid-clip), e.g. after
        refinement; shape ``(E, n_f)`` like the runtime's. A read-only float64 array is shared,
        not copied (a server swaps one table into every session); any other is copied."""
        v = np.asarray(values, dtype=float)
        E, n_f = self.runtime.table.n_edges, self.runtime.n_combinations
        if v.shape != (E, n_f) or not np.all(np.isfinite(v)):
            raise KinesicsError(f"new values must be finite with shape ({E}, {n_f}), got "
                                f"{v.shape}")
        if v.flags.writeable or v is not values or not v.flags.c_contiguous:
            v = v.copy()
            v.flags.writeable = False
        self._pending = v

    # ------------------------------------------------------------------ input
    def push_audio(self, samples: np.ndarray) -> list[Frame]:
        """Feed audio samples (any block size, float in [-1, 1], shape ``(n,)`` or ``(n, C)``);
        return the frames they complete."""
        return self.push_audio_block(samples).frames()

    def push_audio_block(self, samples: np.ndarray) -> FrameBlock:
        """:meth:`push_audio`, returning the frames as one :class:`FrameBlock`."""
        if self._extractor is None:
            self._extractor = StreamingExtractor(self._sample_rate, self.runtime.fps,
                                                 self.runtime.prosody, channel=self._channel,
                                                 columns=self._columns)
        track = self._extractor.push(samples)
        return self.push_features(track.values)

    def push_features(self, features: np.ndarray, shared: SharedInputs | None = None
                      ) -> FrameBlock:
        """Feed raw voice-feature frames ``(T, D)`` (columns ``runtime.feature_names``, one
        per output frame, as :func:`kinesics.audio.extract_features` gives them); return the
        ``T`` frames.

        ``shared`` (:func:`shared_inputs` of the same features and runtime) lets many sessions
        of one runtime that hear one voice (an audience) compute the discrete combinations and
        the nod trigger's probabilities once: the frames are the same as without it."""
        x = np.asarray(features, dtype=float)
        if x.ndim != 2 or x.shape[1] != len(self.runtime.feature_names):
            raise KinesicsError(f"features must have shape (T, {len(self.runtime.feature_names)})"
                                f" (columns {', '.join(self.runtime.feature_names)}), got "
                                f"{x.shape}")
        if shared is None:
            shared = shared_inputs(self.runtime, x)
        elif shared.runtime is not self.runtime or len(shared.combinations) != len(x):
            raise KinesicsError("shared inputs are of another runtime model or another block "
                                "(make them with shared_inputs(session.runtime, features))")
        block = self._advance(shared.combinations, x)
        if len(x):
            self._features = x[-1].copy()
            if self.runtime.trigger is not None:
                block = self._layer_gestures(block, x, shared.gesture_fire)
        return block

    def push_combinations(self, combinations: np.ndarray) -> FrameBlock:
        """Feed discrete feature combinations, one per output frame; return those frames."""
        c = np.asarray(combinations)
        if c.ndim != 1 or (c.size and c.dtype.kind not in "iu"):
            raise KinesicsError(f"combinations must be a 1-D integer array, got {c.dtype} "
                                f"{c.shape}")
        n_f = self.runtime.n_combinations
        if c.size and (c.min() < 0 or c.max() >= n_f):
            raise KinesicsError(f"feature combinations must be in 0..{n_f - 1}")
        return self._advance(c.astype(np.int64), None)

    # ------------------------------------------------------------------ gestures
    def _layer_gestures(self, block: FrameBlock, x: np.ndarray,
                        fire: dict[str, np.ndarray] | None = None) -> FrameBlock:
        """Start gestures where a kind's trigger fires (causal: from this block's features)
        and play every active one on top of the block's frames (``q = q_base delta``). One
        gesture plays at a time (one head); each kind keeps its own refractory time, and a
        clip of the kind that fired is chosen at random. ``fire``: each firing kind's
        per-frame "may start" mask (:func:`shared_inputs`), computed here when not given."""
        from kinesics.motion import quat

        rt = self.runtime
        lib = rt.gestures
        start, n = block.start, len(block)
        if fire is None:
            fire = gesture_fire(rt, x)
        kinds = [(k, t, lib.of_kind(k)) for k, t in rt.trigger.firing().items()]
        kinds = [(k, t, c) for k, t, c in kinds if len(c)]
        fire = [self._delayed(k, t, fire[k]) for k, t, _ in kinds]
        gid = np.full(n, -1, dtype=np.int64)
        rot = block.rotations.copy()
        i = 0
        while i < n:
            g = self._gesture
            if g >= 0:  # an active gesture: play it to its end (or the block's)
                k = start + i - self._gesture_start
                L = int(lib.lengths[g])
                m = min(L - k, n - i)
                if m > 0:
                    sl = slice(i, i + m)
                    rot[sl][:, lib.joints] = quat.mul(rot[sl][:, lib.joints],
                                                      lib.clips[g, k:k + m])
                    gid[sl] = g
                    i += m
                if k + m >= L:
                    self._gesture = -1
                continue
            first, which = n, -1  # the earliest frame from i where some kind may start
            for j, (kind, t, _) in enumerate(kinds):
                f = np.flatnonzero(fire[j][i:])
                last = self._last_gesture.get(kind, -10**9)
                f = f[start + i + f - last >= t.refractory_frames_]
                if len(f) and i + int(f[0]) < first:
                    first, which = i + int(f[0]), j
            if which < 0:
                break
            i = first
            kind, _, clips = kinds[which]
            self._gesture = int(clips[self._gesture_rng.integers(len(clips))])
            self._gesture_start = start + i
            self._last_gesture[kind] = start + i
        on = np.flatnonzero(gid >= 0)
        if len(on):
            sel = np.ix_(on, lib.joints)
            rot[sel] = quat.normalize(rot[sel])
        return FrameBlock(block.start, block.fps, block.translations, rot, block.edge,
                          block.node, block.kind, block.combination, block.decision,
                          block.features, gid)

    def _delayed(self, kind: str, trigger, mask: np.ndarray) -> np.ndarray:
        """A kind's "may start" mask of this block: where the probability reached the
        threshold (with the trigger's ``onsets_``, where it rose to it: the mask's last value
        of the previous block is kept), shifted by the trigger's delay: frame ``t`` may start
        on the probability at ``t - delay`` (the last ``delay`` frames of the previous blocks
        are kept; before any, nothing fires)."""
        if getattr(trigger, "onsets_", False):
            mask = np.asarray(mask, dtype=bool)
            before = self._fire_prev.get(kind, False)
            if len(mask):
                self._fire_prev[kind] = bool(mask[-1])
            mask = rising(mask, before)
        d = int(getattr(trigger, "delay_frames_", 0))
        if d <= 0:
            return mask
        tail = self._fire_tail.get(kind)
        if tail is None:
            tail = np.zeros(d, dtype=bool)
        both = np.concatenate([tail, np.asarray(mask, dtype=bool)])
        self._fire_tail[kind] = both[len(both) - d:]
        return both[:len(mask)]

    # ------------------------------------------------------------------ the loop
    def _choose(self, node: int, f: int) -> tuple[int, float]:
        rt = self.runtime
        t = rt.table
        out = t.out_order[t.out_ptr[node]:t.out_ptr[node + 1]]
        if len(out) == 0:
            raise KinesicsError(f"node {node} has no outgoing edge (graph not pruned?)")
        if self._values is None:
            scores = np.zeros(len(out))
        else:
            scores = rt.p_t[out] * self._values[out, f]
        i, p = self._rule.choose(scores, int(rt.continuation_position[node]), self._rng)
        return int(out[i]), p

    def _decide(self, f: int) -> None:
        if self._pending is not None:
            self._values, self._pending = self._pending, None
        t = self.runtime.table
        edge, p = self._choose(self._node, f)
        ct, cr = self._player.play_arrays(edge)
        nxt = int(t.next_node[edge])
        if t.kind[edge] == TRANSITION:
            dst_cont = int(t.continuation[self._player.node])
            if dst_cont >= 0:
                t2, r2 = self._player.play_arrays(dst_cont)
                ct, cr = np.concatenate((ct, t2)), np.concatenate((cr, r2))
        if self._player.node != nxt:  # pragma: no cover - the edge table says where it ends
            raise KinesicsError(f"internal: edge {edge} ended at node {self._player.node}, "
                                f"expected {nxt}")
        self._clip_t, self._clip_r, self._pos = ct, cr, 0
        self._n_decisions += 1
        if self._decisions is not None:
            self._decisions.append(Decision(self._frame, self._node, edge, f, p))
        self._edge_node = self._node
        self._node = nxt
        self._edge = edge

    def _advance(self, combos: np.ndarray, raw: np.ndarray | None) -> FrameBlock:
        """Frames for one feature combination each; decisions where clips end, with the
        features of that frame."""
        T = len(combos)
        J = self.runtime.skeleton.n_joints
        start = self._frame
        ts, rs, es = [], [], []
        done = 0
        kind = self.runtime.table.kind
        while done < T:
            new = self._clip_t is None or self._pos >= len(self._clip_t)
            if new:
                self._combination = int(combos[done])
                self._decide(self._combination)
            take = min(len(self._clip_t) - self._pos, T - done)
            ts.append(self._clip_t[self._pos:self._pos + take])
            rs.append(self._clip_r[self._pos:self._pos + take])
            es.append((self._edge, self._edge_node, take, new))
            self._pos += take
            self._frame += take
            done += take
        if T:
            self._combination = int(combos[-1])
        if not ts:
            z = np.zeros(0, dtype=np.int64)
            return FrameBlock(start, self.runtime.fps, np.zeros((0, J, 3)), np.zeros((0, J, 4)),
                              z, z, z.astype(np.int8), z, z.astype(bool),
                              None if raw is None else raw[:0])
        edge = np.concatenate([np.full(n, e, dtype=np.int64) for e, _, n, _ in es])
        node = np.concatenate([np.full(n, nd, dtype=np.int64) for _, nd, n, _ in es])
        dec = np.zeros(T, dtype=bool)
        pos = 0
        for _, _, n, d in es:
            dec[pos] = d
            pos += n
        return FrameBlock(start, self.runtime.fps, np.concatenate(ts), np.concatenate(rs), edge,
                          node, kind[edge].astype(np.int8), np.asarray(combos, dtype=np.int64),
                          dec, raw)
