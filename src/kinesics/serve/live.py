"""The server's core: one model, many listener sessions, feedback and refinement (asyncio).

Worker model (measured in ``benchmarks/bench_serve.py``). One event loop in one process holds
every WebSocket, the feedback log, the VMC output and the sessions' bookkeeping. Each audio
block is processed by the coroutine that received it, in arrival order, without locks.

- Sessions compute in the loop's own process by default (``ListenerSession.push_audio_block``:
  about a millisecond per 100 ms block with the current feature bank, one Praat call per
  0.25 s of audio, about three quarters of the server's CPU per session). Praat holds the GIL,
  so threads would only add hand-offs; what one core computes bounds what one process serves
  (about 40-50 sessions in real time here). ``workers=N`` (``--workers N``) moves the sessions
  into N worker processes (:mod:`kinesics.serve.workers`) and keeps only I/O in the loop.
- Refinement (``ListenerModel.refine`` / ``undo`` / ``save``) runs on one worker thread that
  either calls the model itself (``refine="thread"``) or waits on a child process that holds
  a copy of it (``refine="process"``, what ``kinesics serve`` uses: a solve holds the GIL for
  most of its time, in a child it takes nothing from the sessions). Presses queued together
  are solved together; the new tables go to every session (:meth:`ListenerSession.swap_values
  <kinesics.runtime.ListenerSession.swap_values>`, effective at its next decision).
- The feedback log is written and fsynced on a second worker thread; a press is acknowledged
  only once its line is on disk, and it is applied even if its client has gone.

Per session, memory is bounded: the session itself (its streaming extractor drops old audio),
a per-frame record of the last ``history_s`` seconds (:class:`~kinesics.serve.feedback.
SessionLog`), a capped decision log, and a bounded outbox per client; a client whose outbox
fills (it stopped reading) is dropped.

Nothing here knows about WebSockets: :mod:`kinesics.serve.app` adapts a connection to a
:class:`Subscriber` and calls :meth:`LiveModel.press` and friends.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from kinesics.errors import KinesicsError
from kinesics.learn.value import SCOPES
from kinesics.model import Refinement, clip_refinement
from kinesics.runtime import FrameBlock, ListenerSession
from kinesics.serve.feedback import (
    DEFAULT_REACTION_S,
    AttributeRule,
    FeedbackLog,
    Press,
    SessionLog,
    attribute,
    press_record,
)
from kinesics.serve.protocol import (
    LABELS,
    PROTOCOL_VERSION,
    ProtocolError,
    Start,
    encode_block,
    encode_frames,
)

DEFAULT_REFINE_TOL = 1e-3  # value-iteration tolerance of a live re-solve (the model's: 1e-6)
ACK_WAIT_S = 1.0  # longest a press's values wait for its ack to be sent

__all__ = ["LiveModel", "LiveSession", "Outbox", "Stats", "Subscriber"]

#: Decisions a session keeps for its decision events (more than one block can hold).
KEEP_DECISIONS = 1024


class Stats:
    """Recent processing latencies (audio block received -> its last frame sent) and
    press-to-new-values times, for ``/healthz`` and the benchmark (fixed-size rings)."""

    def __init__(self, keep: int = 100_000):
        self._t = np.zeros(keep)
        self._lat = np.zeros(keep)
        self._n = 0  # latencies recorded so far
        self._press: deque[float] = deque(maxlen=10_000)
        self.blocks = 0
        self.frames = 0

    def block(self, latency_s: float) -> None:
        """One audio block's latency."""
        i = self._n % len(self._t)
        self._t[i] = time.monotonic()
        self._lat[i] = latency_s
        self._n += 1
        self.blocks += 1

    def press(self, seconds: float) -> None:
        """One press's time from receipt to new values in every session."""
        self._press.append(seconds)

    def summary(self, window_s: float = 10.0) -> dict[str, Any]:
        """Percentiles (ms) of the latencies of the last ``window_s`` seconds and of the
        last presses."""
        k = min(self._n, len(self._t))
        recent = self._t[:k] >= time.monotonic() - window_s
        lat = self._lat[:k][recent] * 1000
        press = np.array(self._press) * 1000
        out: dict[str, Any] = {"window_s": window_s, "blocks": int(lat.size),
                               "blocks_total": self.blocks, "frames_total": self.frames}
        if lat.size:
            out.update(p50_ms=round(float(np.percentile(lat, 50)), 3),
                       p99_ms=round(float(np.percentile(lat, 99)), 3),
                       max_ms=round(float(lat.max()), 3))
        out["press_to_values"] = {"presses": int(press.size)}
        if press.size:
            out["press_to_values"].update(
                p50_ms=round(float(np.percentile(press, 50)), 3),
                p99_ms=round(float(np.percentile(press, 99)), 3),
                last_ms=round(float(press[-1]), 3))
        return out


class Subscriber:
    """Something that takes a session's frames: a WebSocket client, the VMC sender."""

    def deliver(self, block: FrameBlock, events: list[dict], t_recv: float | None) -> None:
        """Frames just made, with their decision events (in frame order)."""
        raise NotImplementedError

    def event(self, event: dict) -> None:
        """A JSON event for this subscriber (ack, values, error, ...)."""

    def end(self, reason: str, code: int = 1000) -> None:
        """The session ended (end of the played file: 1000, server shutdown: 1001)."""


class Outbox(Subscriber):
    """A bounded queue of messages to one WebSocket client.

    Parameters
    ----------
    maxsize : int
        Messages it holds; when a put finds it full, the client is not reading: ``on_full``
        is called (once) and nothing more is queued.
    on_full : callable
        Called with no arguments when the queue overflows.
    stats : Stats, optional
        Where the sender records block latencies.
    raw_features, joint_translations : bool
        Frame layout options of this client.
    per_block : bool
        One binary message per delivered block (``frame_messages: "block"``), its decision
        events first; else one message per frame, each decision event before its frame.
    """

    def __init__(self, maxsize: int, on_full: Callable[[], None], stats: Stats | None = None,
                 raw_features: bool = True, joint_translations: bool = False,
                 per_block: bool = False):
        self.queue: asyncio.Queue = asyncio.Queue(maxsize)
        self.on_full = on_full
        self.stats = stats
        self.full = False
        self.closed = False
        self.raw_features = raw_features
        self.joint_translations = joint_translations
        self.per_block = per_block
        self.close_code, self.close_reason = 1000, ""

    def put(self, payload: str | bytes | None, t_recv: float | None = None) -> bool:
        """Queue one message (None: the end marker); False when dropped."""
        if self.closed or self.full:
            return False
        try:
            self.queue.put_nowait((payload, t_recv))
        except asyncio.QueueFull:
            self.full = True
            self.on_full()
            return False
        return True

    def event(self, event: dict) -> None:
        self.put(json.dumps(event, separators=(",", ":")))

    def deliver(self, block, events, t_recv):
        if self.per_block:
            for ev in events:
                self.event(ev)
            if len(block):
                self.put(encode_block(block, self.raw_features, self.joint_translations),
                         t_recv)
            return
        frames = encode_frames(block, self.raw_features, self.joint_translations)
        by_frame = {e["frame"]: e for e in events}
        last = len(frames) - 1
        for i, data in enumerate(frames):
            ev = by_frame.get(block.start + i)
            if ev is not None:
                self.event(ev)
            if not self.put(data, t_recv if i == last else None):
                return

    def end(self, reason: str, code: int = 1000) -> None:
        self.event({"type": "end", "reason": reason})
        self.close_code, self.close_reason = code, reason
        self.put(None)


@dataclass
class _PressEntry:
    """A logged press and what became of it."""

    id: str
    session: str
    items: list
    t_recv: float
    active: bool = True
    applied: bool = False


class LiveSession:
    """One listener session of the server (a ``live`` client's, or the ``--play`` file's).

    Holds the :class:`~kinesics.runtime.ListenerSession`, its :class:`~kinesics.serve.
    feedback.SessionLog`, and its subscribers. Created by :meth:`LiveModel.open_session`.
    """

    def __init__(self, live: LiveModel, sid: str, start: Start, session: ListenerSession):
        self.live = live
        self.id = sid
        self.start = start
        self.mode = start.mode  # "live" (a client's audio) or "play" (the --play file)
        self.session = session
        self.log = SessionLog(live.runtime.fps, live.history_s,
                              decisions=lambda: session.decisions)
        self.subscribers: list[Subscriber] = []
        self.values_version = 0  # version of the values the latest decision used
        self.pending_version: int | None = None
        self.pending_presses = 0
        self.presses = 0
        self.opened = time.monotonic()
        self.closed = False

    @property
    def policy(self) -> str:
        """The session's policy name."""
        return self.session.policy_name

    def swap_values(self, table: np.ndarray, version: int) -> None:
        """New values from the next decision on."""
        self.session.swap_values(table)
        self.pending_version = version

    async def push(self, samples: np.ndarray, t_recv: float | None = None) -> int:
        """Feed audio; deliver the frames it completes to every subscriber; return their
        count. (A coroutine: with ``--workers`` the session computes in another process.)"""
        if self.closed:
            raise KinesicsError(f"session {self.id} is closed")
        # values swapped in before this block apply from its first decision; a swap that
        # comes while a worker computes it applies from the next block on
        carry, self.pending_version = self.pending_version, None
        block = self.session.push_audio_block(samples)
        if not isinstance(block, FrameBlock):
            block = await block
        return self._emit(block, carry, t_recv)

    def push_features(self, features: np.ndarray, shared=None,
                      t_recv: float | None = None) -> int:
        """Feed voice features computed once for many sessions (an audience: one extractor,
        one :func:`~kinesics.runtime.shared_inputs` per runtime); deliver the frames like
        :meth:`push`. Only for a session computing in this process."""
        if self.closed:
            raise KinesicsError(f"session {self.id} is closed")
        carry, self.pending_version = self.pending_version, None
        return self._emit(self.session.push_features(features, shared), carry, t_recv)

    def _emit(self, block: FrameBlock, carry: int | None, t_recv: float | None = None) -> int:
        """Record a computed block and hand it to every subscriber; return its frame count."""
        if self.closed:
            return 0
        n = len(block)
        where = np.flatnonzero(block.decision) if n else []
        if len(where) and carry is not None:
            self.values_version = carry
        elif carry is not None and self.pending_version is None:
            self.pending_version = carry
        if n == 0:
            return 0
        self.log.record(block.start, block.edge, block.combination, block.decision)
        events: list[dict] = []
        if len(where):
            log = self.session.decisions[-len(where):]
            known = {d.frame: d for d in log}
            for i in where:
                f = block.start + int(i)
                d = known.get(f)
                events.append({
                    "type": "decision", "frame": f, "time_s": f / block.fps,
                    "node": int(block.node[i]), "edge": int(block.edge[i]),
                    "kind": "transition" if block.kind[i] == 1 else "continuation",
                    "combination": int(block.combination[i]),
                    "probability": None if d is None else float(d.probability),
                    "values_version": self.values_version})
        self.live.stats.frames += n
        for sub in list(self.subscribers):
            sub.deliver(block, events, t_recv)
        return n

    def header(self, start: Start) -> dict[str, Any]:
        """The ``header`` event for a client with these options (see docs/protocol.md)."""
        return self.live.header(self, start)

    def end(self, reason: str, code: int = 1000) -> None:
        """Tell every subscriber the session ended."""
        for sub in list(self.subscribers):
            sub.end(reason, code)


class LiveModel:
    """The server's model and sessions (see the module notes).

    Parameters
    ----------
    model : ListenerModel
        Fitted; refined in place by feedback (the file it was loaded from is never written).
    model_path : str or Path, optional
        Where it was loaded from (reported; refused as ``save_to``).
    feedback_log : str or Path, optional
        JSONL file every press and undo is appended to (fsynced before the ack). None: presses
        are still applied but not logged (tests).
    save_to : str or Path, optional
        Where :meth:`save` (a ``save`` message, or the server's exit) writes the refined model.
    reaction_s : float
        Reaction allowance of presses.
    attribute_rule : callable
        ``(press, session_log, runtime) -> list[Feedback]`` (default :func:`~kinesics.serve.
        feedback.attribute`).
    history_s : float
        How far back a press may reach (per-frame record kept per session).
    max_sessions : int
    queue_s : float
        Seconds of frames a client's outbox holds before the client counts as not reading.
    max_pending_presses : int
        Presses of one session in flight (logging / solving) before more are refused.
    refine : str
        ``"thread"``: refine ``model`` itself on a worker thread; ``"process"``: refine a copy
        loaded from ``model_path`` in a child process (:mod:`kinesics.serve.engine`), which
        keeps the GIL free for the sessions (``model`` then stays as loaded).
    workers : int
        0: sessions compute in this process; N: in N worker processes
        (:mod:`kinesics.serve.workers`; needs ``model_path``).
    refine_tol : float or None
        Tolerance of the re-solve after a press (default 1e-3, against the model's own 1e-6):
        at full-corpus scale it takes a third of the sweeps, and the choices the values make
        differ from the converged ones on about 0.01 % of (node, combination) pairs. A saved
        model is solved to the full tolerance first. None: the model's own.
    """

    def __init__(self, model, *, model_path: str | Path | None = None,
                 feedback_log: str | Path | None = None, save_to: str | Path | None = None,
                 reaction_s: float = DEFAULT_REACTION_S,
                 attribute_rule: AttributeRule = attribute, history_s: float = 30.0,
                 max_sessions: int = 256, queue_s: float = 4.0, max_pending_presses: int = 8,
                 refine: str = "thread", workers: int = 0,
                 refine_tol: float | None = DEFAULT_REFINE_TOL):
        if not (math.isfinite(reaction_s) and 0 <= reaction_s < history_s):
            raise KinesicsError(f"reaction_s must be in [0, history_s={history_s:g}), got "
                                f"{reaction_s!r}")
        self.model = model
        self.model_path = None if model_path is None else Path(model_path)
        if save_to is not None and self.model_path is not None and \
                Path(save_to).resolve() == self.model_path.resolve():
            raise KinesicsError(f"--save-to {save_to} is the model file being served: the loaded "
                                f"model is never overwritten; give another file name")
        self.save_to = None if save_to is None else Path(save_to)
        self.runtime = model.compile()
        self.reaction_s = float(reaction_s)
        self.attribute_rule = attribute_rule
        self.history_s = float(history_s)
        self.max_sessions = int(max_sessions)
        self.queue_frames = max(8, int(math.ceil(queue_s * self.runtime.fps)) * 2)
        self.max_pending_presses = int(max_pending_presses)
        self.refine_tol = None if refine_tol is None else float(refine_tol)
        self.version = 0
        self.tables = {"value": self.runtime.values["value"],
                       "greedy": self.runtime.values["greedy"]}
        self.sessions: dict[str, LiveSession] = {}
        self.play_session: LiveSession | None = None
        self.stats = Stats()
        self.listeners: list[Callable[[str, LiveSession], None]] = []
        E, n_f = self.runtime.table.n_edges, self.runtime.n_combinations
        self.log = None if feedback_log is None else FeedbackLog(
            feedback_log, {"path": str(self.model_path or ""), "edges": E,
                           "combinations": n_f})
        from kinesics.serve.engine import make_engine

        self.engine = make_engine(refine, model, self.model_path)
        self.pool = None
        if workers:
            from kinesics.serve.workers import WorkerPool

            if self.model_path is None:
                raise KinesicsError("session workers need the model's file (model_path)")
            self.pool = WorkerPool(str(self.model_path), int(workers))
        self._n_sessions = 0
        self.sid_prefix = ""  # a cast of several models names sessions MODEL-sN
        self._n_presses = 0
        self._presses: list[_PressEntry] = []
        self._applied: list[_PressEntry] = []  # active in the model, in the model's order
        self._log_pool = ThreadPoolExecutor(1, thread_name_prefix="kinesics-log")
        self._model_pool = ThreadPoolExecutor(1, thread_name_prefix="kinesics-model")
        self._ops: asyncio.Queue | None = None
        self._worker: asyncio.Task | None = None
        self._inflight: set[asyncio.Task] = set()
        self._unacked: dict[str, asyncio.Event] = {}
        self.closing = False
        self.started = time.monotonic()

    # ------------------------------------------------------------------ lifecycle
    async def start(self) -> None:
        """Start the refinement worker (call from the serving event loop)."""
        if self.pool is not None and self._worker is None:
            await self.pool.start()
        if self._worker is None:
            self._ops = asyncio.Queue()
            self._worker = asyncio.create_task(self._work(), name="kinesics-refine")

    async def close(self, reason: str = "server shutting down") -> dict[str, Any]:
        """End every session, finish the presses in flight, apply them, save the model to
        ``save_to`` (when given) and close the log. Returns what was done."""
        self.closing = True
        for ls in list(self.sessions.values()):
            ls.end(reason, 1001)
            self.close_session(ls)
        if self._inflight:
            await asyncio.gather(*self._inflight, return_exceptions=True)
        saved = error = None
        if self._worker is not None:
            if self.save_to is not None:
                try:
                    saved = await self._submit("save", None)
                except Exception as exc:  # noqa: BLE001 - reported; shutting down goes on
                    error = f"could not save {self.save_to}: {exc}"
            await self._submit("stop", None)
            await self._worker
            self._worker = None
        elif self.save_to is not None:  # pragma: no cover - close() before start()
            saved = str(self.save_to)
            self.engine.save(self.save_to)
        if self.log is not None:
            self.log.close()
        self._log_pool.shutdown(wait=True)
        self._model_pool.shutdown(wait=True)
        self.engine.close()
        if self.pool is not None:
            await self.pool.stop()
        return {"saved": saved, "save_error": error, "presses": self._n_presses}

    # ------------------------------------------------------------------ sessions
    def open_session(self, start: Start, play: bool = False, local: bool = False
                     ) -> LiveSession:
        """A new session with the client's (or the played file's) audio settings (``local``:
        computing in this process even with session workers, as an audience's characters do:
        they share one stream's features).

        Raises
        ------
        ProtocolError
            ``server_full`` at ``max_sessions``, ``shutdown`` while closing.
        """
        if self.closing:
            raise ProtocolError("shutdown", "the server is shutting down")
        if len(self.sessions) >= self.max_sessions:
            raise ProtocolError("server_full", f"the server holds its maximum of "
                                               f"{self.max_sessions} sessions; try again later")
        self._n_sessions += 1
        sid = f"{self.sid_prefix}{'play' if play else 's'}{self._n_sessions}"
        if self.pool is not None and not local:
            s = self.pool.open(sid, start, KEEP_DECISIONS)
        else:
            # the play session's watchers may ask for the raw features at any time
            s = ListenerSession(self.runtime, start.policy, start.seed,
                                sample_rate=start.sample_rate, channel=start.channel,
                                keep_decisions=KEEP_DECISIONS,
                                raw_features=start.raw_features or play)
        ls = LiveSession(self, sid, start, s)
        if play:
            ls.mode = "play"
        table = self.tables.get(s.policy_name)
        if self.version and table is not None and s.policy_name in ("value", "greedy"):
            ls.swap_values(table, self.version)
        self.sessions[ls.id] = ls
        if play:
            self.play_session = ls
        for cb in list(self.listeners):
            cb("open", ls)
        return ls

    def close_session(self, ls: LiveSession) -> None:
        """Forget a session (its logged presses stay applied)."""
        if ls.closed:
            return
        ls.closed = True
        self.sessions.pop(ls.id, None)
        if self.pool is not None and not isinstance(ls.session, ListenerSession):
            ls.session.close()
        if self.play_session is ls:
            self.play_session = None
        ls.subscribers.clear()
        for cb in list(self.listeners):
            cb("close", ls)

    def header(self, ls: LiveSession, start: Start) -> dict[str, Any]:
        """The header event of a session for a client's frame options."""
        from kinesics.motion.body import facing_direction

        rt = self.runtime
        sk = rt.skeleton
        q = rt.quantizer
        J = sk.n_joints
        D = len(rt.feature_names) if start.raw_features else 0
        size = 48 + 16 * J + (12 * J if start.joint_translations else 0) + 4 * D
        return {
            "type": "header", "protocol": PROTOCOL_VERSION, "session": ls.id, "mode": start.mode,
            "fps": rt.fps, "start_frame": ls.log.next_frame,
            "policy": ls.policy, "seed": ls.start.seed, "sample_rate": ls.start.sample_rate,
            "skeleton": {
                "names": list(sk.names), "parents": [int(p) for p in sk.parents],
                "offsets": np.asarray(sk.offsets, dtype=float).round(9).tolist(),
                "end_sites": {"parents": [int(p) for p in sk.end_site_parents],
                              "offsets": np.asarray(sk.end_site_offsets).round(9).tolist()},
                "rest": {"translations": np.asarray(sk.offsets).round(9).tolist(),
                         "rotations": [[1.0, 0.0, 0.0, 0.0]] * J},
                "up": [0.0, 1.0, 0.0],
                "forward": [float(x) for x in facing_direction(sk)],
            },
            "features": {
                "raw": list(rt.feature_names), "selected": list(q.selected_names_),
                "thresholds": [[float(t) for t in th] for th in q.thresholds_],
                "combinations": np.asarray(q.combinations_).astype(int).tolist(),
            },
            "frame": {"bytes": size, "joints": J, "raw_features": D,
                      "joint_translations": start.joint_translations,
                      "messages": start.frame_messages},
            "feedback": {"labels": list(LABELS), "reaction_s": self.reaction_s,
                         "history_s": self.history_s, "save": self.save_to is not None},
            "values_version": self.version,
            "limits": {"queue_messages": self.queue_frames},
        }

    # ------------------------------------------------------------------ feedback
    async def press(self, ls: LiveSession, label: str, frame: int | None,
                    t_recv: float | None = None, scope: str = "context") -> dict[str, Any]:
        """Attribute a press, log it (fsynced), queue its refinement; return the ``ack``.

        The attribution happens now (synchronously, on the session's history as it is at the
        press); the ack is returned once the log line is on disk. New values follow in a
        ``values`` event to every session.

        Raises
        ------
        ProtocolError
            Non-fatal: ``nothing_to_rate`` (no frame played yet), ``busy`` (too many presses
            of this session in flight), ``shutdown``.
        """
        t0 = time.perf_counter() if t_recv is None else t_recv
        if self.closing:
            raise ProtocolError("shutdown", "the server is shutting down", fatal=False)
        if label not in LABELS:
            raise ProtocolError("bad_message", f"label must be one of {', '.join(LABELS)}")
        if ls.pending_presses >= self.max_pending_presses:
            raise ProtocolError("busy", f"{ls.pending_presses} presses of this session are "
                                        f"still being logged; press again shortly", fatal=False)
        latest = ls.log.next_frame - 1
        if latest < 0:
            raise ProtocolError("nothing_to_rate", "no frame has been played yet",
                                fatal=False)
        f = latest if frame is None else min(int(frame), latest)
        if f < ls.log.first_frame:
            raise ProtocolError("nothing_to_rate", f"frame {frame} is older than the "
                                                   f"{self.history_s:g} s the server keeps",
                                fatal=False)
        if scope not in SCOPES:
            raise ProtocolError("bad_message", f"scope must be one of {', '.join(SCOPES)}")
        press = Press(label, f, f / self.runtime.fps, self.reaction_s, ls.id, scope)
        items = [it if isinstance(it, Refinement) else
                 clip_refinement(self.runtime.graph, self.runtime.table, it, "press")
                 for it in self.attribute_rule(press, ls.log, self.runtime)]
        if not items:
            raise ProtocolError("nothing_to_rate", "the press refers to no decision",
                                fatal=False)
        E, n_f = self.runtime.table.n_edges, self.runtime.n_combinations
        for it in items:
            if not (it.edge < E and 0 <= it.combination < n_f):
                raise ProtocolError("internal", f"the attribution rule gave edge {it.edge}, "
                                                f"combination {it.combination} outside the "
                                                "model")
        self._n_presses += 1
        pid = self.log.next_id() if self.log is not None else f"p{self._n_presses}"
        wall = round(time.time(), 6)
        items = [replace(it, id=pid if i == 0 else f"{pid}-{i + 1}", time=wall)
                 for i, it in enumerate(items)]
        ls.pending_presses += 1
        ls.presses += 1
        # its new values go out after its ack (acked(), called once the ack is sent)
        self._unacked[pid] = asyncio.Event()

        async def commit() -> None:
            try:
                if self.log is not None:
                    await self._write(press_record(pid, press, items))
                entry = _PressEntry(pid, ls.id, items, t0)
                self._presses.append(entry)
                self._ops.put_nowait(("press", entry))
            finally:
                ls.pending_presses -= 1

        await self._protected(commit())
        return {"type": "ack", "press": pid, "label": label, "scope": scope, "frame": f,
                "time_s": press.time_s, "logged": self.log is not None,
                "attributed": [{"edge": it.edge, "combination": it.combination,
                                "label": it.label, "scope": it.scope,
                                "frames": len(it.frames),
                                "first_frame": min(it.frames) if it.frames else None,
                                "last_frame": max(it.frames) if it.frames else None}
                               for it in items]}

    async def undo(self, ls: LiveSession) -> dict[str, Any]:
        """Undo the latest active press made in this session (logged, fsynced); return the
        ``undone`` event. New values follow in a ``values`` event.

        Raises
        ------
        ProtocolError
            Non-fatal ``nothing_to_undo``.
        """
        if self.closing:
            raise ProtocolError("shutdown", "the server is shutting down", fatal=False)
        entry = next((e for e in reversed(self._presses) if e.session == ls.id and e.active),
                     None)
        if entry is None:
            raise ProtocolError("nothing_to_undo", "this session has no active press to undo",
                                fatal=False)
        entry.active = False

        async def commit() -> None:
            if self.log is not None:
                await self._write({"type": "undo", "press": entry.id, "session": ls.id,
                                   "wall_time": round(time.time(), 6)})
            self._ops.put_nowait(("undo", entry))

        await self._protected(commit())
        return {"type": "undone", "press": entry.id}

    async def _write(self, record: dict) -> None:
        """One log line, written and fsynced on the log thread."""
        await asyncio.get_running_loop().run_in_executor(self._log_pool, self.log.write, record)

    def acked(self, press_id: str) -> None:
        """The ``ack`` of a press has been sent: its ``values`` may follow (the protocol's
        order, however fast the solve)."""
        ev = self._unacked.pop(press_id, None)
        if ev is not None:
            ev.set()

    async def _after_acks(self, run: list[tuple]) -> None:
        """Wait (at most ACK_WAIT_S) until the acks of the presses in ``run`` are sent."""
        waits = [self._unacked[op[1].id] for op in run
                 if op[0] == "press" and op[1].id in self._unacked]
        if waits:
            with contextlib.suppress(TimeoutError, asyncio.TimeoutError):
                await asyncio.wait_for(asyncio.gather(*(e.wait() for e in waits)), ACK_WAIT_S)
        for op in run:
            if op[0] == "press":
                self._unacked.pop(op[1].id, None)

    async def _protected(self, coro) -> None:
        """Run a log-and-queue step to its end even if the caller is cancelled (its client
        went away): a logged press is always applied, and :meth:`close` waits for it."""
        task = asyncio.ensure_future(coro)
        self._inflight.add(task)
        task.add_done_callback(self._inflight.discard)
        await asyncio.shield(task)

    async def save(self) -> str:
        """Write the refined model (with every press acknowledged so far) to ``save_to``.

        Raises
        ------
        ProtocolError
            Non-fatal ``no_save_target`` when the server has no ``save_to``.
        """
        if self.save_to is None:
            raise ProtocolError("no_save_target", "the server was started without --save-to",
                                fatal=False)
        return await self._submit("save", None)

    async def _submit(self, kind: str, arg) -> Any:
        fut = asyncio.get_running_loop().create_future()
        await self._ops.put((kind, (arg, fut)))
        return await fut

    # ------------------------------------------------------------------ the worker
    async def _work(self) -> None:
        """Apply queued presses, undos and saves in order; presses queued together are
        solved together."""
        loop = asyncio.get_running_loop()
        while True:
            batch = [await self._ops.get()]
            while not self._ops.empty():
                batch.append(self._ops.get_nowait())
            stop = False
            run: list[tuple] = []
            for op in batch:
                if op[0] == "stop":
                    stop = True
                    op[1][1].set_result(None)
                    continue
                run.append(op)
            if run:
                try:
                    result = await loop.run_in_executor(self._model_pool, self._apply, run)
                except Exception as exc:  # noqa: BLE001 - reported to the clients, serving goes on
                    for op in run:
                        if op[0] == "save" and not op[1][1].done():
                            op[1][1].set_exception(exc)
                    self._broadcast({"type": "error", "code": "refine_failed",
                                     "message": f"refinement failed: {exc}", "fatal": False})
                    result = None
                if result is not None:
                    await self._after_acks(run)
                    await self._publish(result, run)
            if stop:
                return

    def _apply(self, ops: list[tuple]) -> dict[str, Any]:
        """Model work (worker thread): refine, selective undo, save. Returns new tables."""
        model = self.engine
        changed = False
        t0 = time.perf_counter()
        sweeps = 0
        pending: list[_PressEntry] = []
        saves: list[tuple[Any, str | Exception]] = []

        def flush():
            nonlocal sweeps, changed
            todo = [e for e in pending if e.active]
            pending.clear()
            if todo:
                sweeps += model.refine([it for e in todo for it in e.items],
                                       tol=self.refine_tol)
                for e in todo:
                    e.applied = True
                self._applied.extend(todo)
                changed = True

        for kind, arg in ops:
            if kind == "press":
                pending.append(arg)
            elif kind == "undo":
                flush()
                entry = arg
                if entry in self._applied:
                    sweeps += model.undo_id([it.id for it in entry.items], tol=self.refine_tol)
                    self._applied.remove(entry)
                    changed = True
            elif kind == "save":
                flush()
                _, fut = arg
                try:
                    model.save(self.save_to)
                    saves.append((fut, str(self.save_to)))
                except Exception as exc:  # noqa: BLE001 - the future carries it
                    saves.append((fut, exc))
        flush()
        out: dict[str, Any] = {"changed": changed, "saves": saves, "sweeps": sweeps,
                               "solve_s": time.perf_counter() - t0,
                               "reports": dict(model.reports)}
        if changed:
            v, v0 = model.tables()
            out["tables"] = {"value": v, "greedy": v0}
        return out

    async def _publish(self, result: dict[str, Any], ops: list[tuple]) -> None:
        for fut, res in result["saves"]:
            if fut.done():
                continue
            if isinstance(res, Exception):
                fut.set_exception(res)
            else:
                fut.set_result(res)
        if not result["changed"]:
            return
        self.version += 1
        for t in result["tables"].values():
            t.flags.writeable = False
        self.tables = result["tables"]
        sessions = list(self.sessions.values())
        for i, ls in enumerate(sessions):
            table = self.tables.get(ls.policy)
            if table is not None and not ls.closed:
                ls.swap_values(table, self.version)
            if i % 16 == 15:
                await asyncio.sleep(0)  # many sessions: let the others run between copies
        now = time.perf_counter()
        presses = [op[1] for op in ops if op[0] == "press"]
        times = {}
        for e in presses:
            self.stats.press(now - e.t_recv)
            times[e.id] = round((now - e.t_recv) * 1000, 3)
        reports = {e.id: result["reports"].get(e.items[0].id) for e in presses
                   if e.items and result["reports"].get(e.items[0].id) is not None}
        self._broadcast({"type": "values", "version": self.version,
                         "presses": [e.id for e in presses], "reports": reports,
                         "undone": [op[1].id for op in ops if op[0] == "undo"],
                         "sweeps": result["sweeps"],
                         "solve_ms": round(result["solve_s"] * 1000, 3),
                         "press_to_values_ms": times, "applies": "next_decision"})

    def _broadcast(self, event: dict) -> None:
        for ls in list(self.sessions.values()):
            for sub in list(ls.subscribers):
                sub.event(event)

    # ------------------------------------------------------------------ health
    def health(self, window_s: float = 10.0) -> dict[str, Any]:
        """What ``/healthz`` reports (latencies over the last ``window_s`` seconds): status,
        counts and latencies only. It answers without the server's token, so it names no
        file path (the model by its file name) and no press."""
        rt = self.runtime
        modes: dict[str, int] = {}
        for ls in self.sessions.values():
            modes[ls.mode] = modes.get(ls.mode, 0) + 1
        return {"status": "closing" if self.closing else "ok",
                "model": os.path.basename(str(self.model_path or "")), "fps": rt.fps,
                "protocol": PROTOCOL_VERSION, "sessions": len(self.sessions),
                "session_modes": modes,
                "watchers": (len(self.play_session.subscribers)
                             if self.play_session is not None else 0),
                "values_version": self.version, "presses": self._n_presses,
                "uptime_s": round(time.monotonic() - self.started, 3),
                "latency": self.stats.summary(window_s)}
