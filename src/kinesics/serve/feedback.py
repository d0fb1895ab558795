"""Feedback while watching: which decision a press refers to, and the feedback log on disk.

- :func:`attribute` turns one press into a :class:`~kinesics.model.Refinement`. It is the one
  place that decides what a press rates, and it is passed to the server as a parameter, so that
  another rule can replace it without touching the server. A press rates the motion that was
  on screen: the frame-store frames shown from the earliest moment it can have appeared
  (``reaction_s + window_s / 2`` before the frame the viewer showed at the press; defaults 0.5
  and 0.5 s) through the press, each weighted by the chance that it had appeared by then
  (:func:`kinesics.model.reaction_weights`: 0 at 0.75 s before the press, 1 from 0.25 s), in
  the voice context (feature combination) current at its centre, with the scope pressed. It
  also names the edge played then, which the paper's rule (``refine_rule="paper"``) rates
  instead; the model's rule decides which is used (:meth:`ListenerModel.refine
  <kinesics.model.ListenerModel.refine>`).
- :class:`SessionLog` is what a rule may look at: the session's recent decisions and, per frame
  of the last ``history_s`` seconds, the edge played and the feature combination.
- :class:`FeedbackLog` appends one JSON line per press (and per undo) and fsyncs it before the
  press is acknowledged; :func:`read_feedback_log` reads it back for ``kinesics refine --log``.

This module needs no web packages (``kinesics refine --log`` works without the live extra).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kinesics import __version__
from kinesics.errors import KinesicsError
from kinesics.learn.value import SCOPES
from kinesics.model import Refinement, reaction_weights, reaction_window, seen_refinement

__all__ = ["DEFAULT_REACTION_S", "DEFAULT_WINDOW_S", "AttributeRule", "FeedbackLog", "Press",
           "SessionLog", "attribute", "press_record", "read_feedback_log", "target_frame"]

#: Default reaction allowance: a press refers to what was on screen this long before it.
DEFAULT_REACTION_S = 0.5
#: Spread of the reaction time around ``reaction_s``: with the defaults, what a press rates
#: appeared 0.25-0.75 s before it (people react 0.3-0.8 s after seeing).
DEFAULT_WINDOW_S = 0.5

LOG_KIND = "kinesics-feedback-log"
#: Version 2 lines carry the press's ``refinement`` (frames seen, context, scope); version 1
#: lines (edge items only) are still read.
LOG_VERSION = 2


@dataclass(frozen=True)
class Press:
    """One feedback press.

    Attributes
    ----------
    label : str
        ``"good"``, ``"bad"`` or ``"very_bad"``.
    frame : int
        The frame the viewer showed when the user pressed (or the session's latest frame when
        the client did not say).
    time_s : float
        That frame's time, ``frame / fps``.
    reaction_s : float
        The reaction allowance in force.
    session : str
        The session pressed in.
    scope : str
        ``"context"`` (the voice context of the moment) or ``"everywhere"``.
    window_s : float
        Width of the reaction window.
    """

    label: str
    frame: int
    time_s: float
    reaction_s: float = DEFAULT_REACTION_S
    session: str = ""
    scope: str = "context"
    window_s: float = DEFAULT_WINDOW_S

    def __post_init__(self) -> None:
        if self.scope not in SCOPES:
            raise KinesicsError(f"press scope must be one of {', '.join(SCOPES)}, got "
                                f"{self.scope!r}")


class SessionLog:
    """Recent history of one listener session, for attributing presses.

    Parameters
    ----------
    fps : float
        The session's frame rate.
    history_s : float
        How far back the per-frame record reaches (memory: 16 bytes per frame).
    decisions : callable, optional
        Returns the session's decision log (:attr:`ListenerSession.decisions
        <kinesics.runtime.ListenerSession.decisions>`, oldest first), for rules that look at
        decisions rather than frames.

    Notes
    -----
    :meth:`record` is called with every block of frames the session produces. Frames older
    than ``history_s`` are forgotten, so memory is bounded whatever the session's length.
    """

    def __init__(self, fps: float, history_s: float = 30.0,
                 decisions: Callable[[], list] | None = None):
        if not (math.isfinite(history_s) and history_s > 0):
            raise KinesicsError(f"history_s must be a positive number, got {history_s!r}")
        self.fps = float(fps)
        self.capacity = max(1, int(math.ceil(history_s * fps)))
        self._edge = np.full(self.capacity, -1, dtype=np.int64)
        self._comb = np.zeros(self.capacity, dtype=np.int64)
        self._off = np.zeros(self.capacity, dtype=np.int64)  # frames since the decision
        self._last_off = -1
        self.next_frame = 0  # frames recorded so far
        self._decisions = decisions

    @property
    def decisions(self) -> list:
        """The session's logged decisions, oldest first (empty when not given)."""
        return list(self._decisions()) if self._decisions is not None else []

    @property
    def first_frame(self) -> int:
        """Oldest frame still recorded."""
        return max(0, self.next_frame - self.capacity)

    def record(self, start: int, edge: np.ndarray, combination: np.ndarray,
               decision: np.ndarray | None = None) -> None:
        """Add the per-frame edge, combination and decision flag (a new clip starts) of
        frames ``start, start + 1, ...`` (without flags: a new clip wherever the edge
        changes)."""
        n = len(edge)
        if start != self.next_frame:
            raise KinesicsError(f"session log: frames must come in order, expected frame "
                                f"{self.next_frame}, got {start}")
        edge = np.asarray(edge, dtype=np.int64)
        if decision is None:
            prev = self.at(start - 1)[0] if start else -1
            decision = np.diff(np.concatenate(([prev], edge))) != 0
        # frames since the latest decision, carried over from the previous block
        dec = np.asarray(decision, dtype=bool)
        i = np.arange(n)
        last = np.maximum.accumulate(np.where(dec, i, -1)) if n else i
        off = np.where(last >= 0, i - last, self._last_off + 1 + i)
        if n:
            self._last_off = int(off[-1])
        if n > self.capacity:
            edge, combination, off = (edge[-self.capacity:], combination[-self.capacity:],
                                      off[-self.capacity:])
            start = start + n - self.capacity
            n = self.capacity
        idx = (start + np.arange(n)) % self.capacity
        self._edge[idx] = edge
        self._comb[idx] = combination
        self._off[idx] = off
        self.next_frame = start + n if n else self.next_frame

    def window(self, first: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
        """``(edges, offsets)`` of the recorded frames in ``[first, stop)`` (clamped to the
        recorded range; empty when nothing of it is recorded)."""
        a = max(int(first), self.first_frame)
        b = min(int(stop), self.next_frame)
        if b <= a:
            z = np.zeros(0, dtype=np.int64)
            return z, z
        idx = np.arange(a, b) % self.capacity
        return self._edge[idx].copy(), self._off[idx].copy()

    def at(self, frame: int) -> tuple[int, int]:
        """``(edge, combination)`` of a recorded frame (clamped to the recorded range);
        ``(-1, 0)`` when nothing is recorded yet."""
        if self.next_frame == 0:
            return -1, 0
        f = min(max(int(frame), self.first_frame), self.next_frame - 1) % self.capacity
        return int(self._edge[f]), int(self._comb[f])


#: The type of an attribution rule (:func:`attribute` is the default).
AttributeRule = Callable[[Press, SessionLog, Any], list[Refinement]]


def attribute(press: Press, session_log: SessionLog, runtime) -> list[Refinement]:
    """What a press rates: the motion on screen during its reaction window, in the voice
    context current at the window's centre (module notes).

    Parameters
    ----------
    press : Press
    session_log : SessionLog
        The session's recent frames and decisions.
    runtime : RuntimeModel
        The model played (its graph and edge table say which frames each edge shows).

    Returns
    -------
    list of Refinement
        One item; empty when the session has not played any frame yet. A window before the
        oldest recorded frame is clamped to it (a press in the first ``reaction_s`` seconds
        rates the first frames).
    """
    if session_log.next_frame == 0:
        return []
    fps = float(runtime.fps)
    centre, first, stop = reaction_window(press.time_s, press.reaction_s, press.window_s, fps)
    lo, hi = session_log.first_frame, session_log.next_frame
    if stop <= lo:
        first, stop = lo, lo + 1
    elif first >= hi:
        first, stop = hi - 1, hi
    first, stop = max(first, lo), min(stop, hi)
    edges, offsets = session_log.window(first, stop)
    tw = reaction_weights(first, stop, press.time_s, press.reaction_s, press.window_s, fps)
    if not np.any(tw > 0):  # clamped to frames after the motion pressed about: rate them
        tw = np.ones(len(tw))
    keep = edges >= 0
    edges, offsets, tw = edges[keep], offsets[keep], tw[keep]
    edge, comb = session_log.at(centre)
    if edge < 0 or not len(edges):
        return []
    return [seen_refinement(runtime.graph, runtime.table, press.label, comb, press.scope,
                            edges, offsets, edge, frame_weights=tw)]


def target_frame(press: Press, fps: float) -> int:
    """The frame ``reaction_s`` before the pressed one (may be negative)."""
    return int(math.floor((press.time_s - press.reaction_s) * float(fps) + 1e-9))


# ---------------------------------------------------------------------- the log on disk
class FeedbackLog:
    """Append-only JSONL feedback log; every line is fsynced before :meth:`append` returns.

    Parameters
    ----------
    path : str or Path
        Created if absent, appended to otherwise (never truncated).
    model : dict
        What the presses refer to: ``{"path", "edges", "combinations"}``; written in an
        ``open`` line so that a replay can refuse a log of another model.

    Notes
    -----
    Lines: ``{"type": "open", ...}`` once per server run; ``{"type": "press", "press": id,
    "session", "wall_time", "frame", "time_s", "edge", "combination", "label", "items":
    [...]}`` per press; ``{"type": "undo", "press": id, "session", "wall_time"}`` per undo.
    A line is written with one ``write`` of the whole line and then ``fsync``, so a crash
    leaves at most an incomplete last line, which :func:`read_feedback_log` skips (such a
    press was never acknowledged).
    """

    def __init__(self, path: str | os.PathLike, model: dict[str, Any]):
        self.path = Path(path)
        try:
            new = not self.path.exists()
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        except OSError as exc:
            raise KinesicsError(f"{self.path}: cannot open the feedback log for appending "
                                f"({exc.strerror})") from None
        if new:
            try:
                dfd = os.open(self.path.parent if str(self.path.parent) else ".",
                              os.O_RDONLY)
                try:
                    os.fsync(dfd)
                finally:
                    os.close(dfd)
            except OSError:  # pragma: no cover - directories that cannot be fsynced
                pass
        self.run = f"{int(time.time()):x}-{os.getpid():x}"
        self._n = 0
        self._lines = 0
        # a previous run may have died mid-line: start ours on a line of its own
        if not new and self.path.stat().st_size:
            with open(self.path, "rb") as fh:
                fh.seek(-1, os.SEEK_END)
                if fh.read(1) != b"\n":
                    os.write(self._fd, b"\n")
        self.write({"type": "open", "kind": LOG_KIND, "version": LOG_VERSION,
                    "run": self.run, "software_version": __version__, **model})

    def next_id(self) -> str:
        """A press id unique within this log (run id and counter)."""
        self._n += 1
        return f"{self.run}-{self._n}"

    @property
    def lines(self) -> int:
        """Lines written by this run."""
        return self._lines

    def write(self, record: dict[str, Any]) -> None:
        """Append one record as a line and fsync it (blocking: call from a worker thread in
        a server)."""
        if self._fd < 0:
            raise KinesicsError(f"{self.path}: the feedback log is closed")
        line = (json.dumps(record, separators=(",", ":"), allow_nan=False) + "\n").encode()
        try:
            os.write(self._fd, line)
            os.fsync(self._fd)
        except OSError as exc:
            raise KinesicsError(f"{self.path}: cannot write the feedback log "
                                f"({exc.strerror})") from None
        self._lines += 1

    def close(self) -> None:
        """Close the file (every line is already on disk)."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def press_record(press_id: str, press: Press, items: Sequence[Refinement]) -> dict[str, Any]:
    """The log line of a press: its session, the pressed frame and time, the reaction
    allowance and window, the label and scope, the edge and combination the paper's rule
    rates, and the ``refinement`` (frames seen, context, scope) the model applies."""
    first = items[0]
    return {"type": "press", "press": press_id, "session": press.session,
            "wall_time": round(time.time(), 6), "frame": press.frame,
            "time_s": round(press.time_s, 6), "reaction_s": press.reaction_s,
            "window_s": press.window_s, "edge": first.edge,
            "combination": first.combination, "label": press.label, "scope": press.scope,
            "items": [[f.edge, f.combination, f.label] for f in items],
            "refinements": [f.to_dict() for f in items]}


def read_feedback_log(path: str | os.PathLike, edges: int | None = None,
                      combinations: int | None = None) -> list[Refinement | tuple]:
    """The feedback items of a log, in order, without the undone presses.

    Parameters
    ----------
    path : str or Path
    edges, combinations : int, optional
        The model's table size; a log whose ``open`` line names another size is refused.

    Returns
    -------
    list of Refinement (version 2 lines) or (edge, combination, label) (version 1 lines)
        Ready for :meth:`kinesics.model.ListenerModel.refine`; a Refinement carries its press
        id (``-2``, ``-3`` ... appended when one press gave several), wall time and
        ``source="log"``.

    Raises
    ------
    KinesicsError
        Unreadable file, a damaged line (file:line named; only an incomplete *last* line is
        skipped, as a crash can leave it), or a log of another model.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise KinesicsError(f"{p}: cannot read the feedback log ({exc.strerror})") from None
    lines = data.split(b"\n")
    tail_incomplete = not data.endswith(b"\n")
    presses: dict[str, list] = {}
    order: list[str] = []
    undone: set[str] = set()
    seen_open = False
    for no, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        try:
            rec = json.loads(raw)
            if not isinstance(rec, dict):
                raise ValueError("not an object")
        except ValueError as exc:
            if tail_incomplete and no == len(lines):
                break  # a line cut by a crash: never acknowledged
            raise KinesicsError(f"{p}:{no}: not a feedback log line ({exc})") from None
        kind = rec.get("type")
        try:
            if kind == "open":
                if rec.get("kind") != LOG_KIND or rec.get("version") not in (1, LOG_VERSION):
                    raise KinesicsError(f"{p}:{no}: not a kinesics feedback log of version 1 "
                                        f"or {LOG_VERSION} (found {rec.get('kind')!r} version "
                                        f"{rec.get('version')!r})")
                for key, want in (("edges", edges), ("combinations", combinations)):
                    if want is not None and rec.get(key) != want:
                        raise KinesicsError(
                            f"{p}:{no}: the log is of a model with {rec.get(key)} {key}, this "
                            f"model has {want}: replay it on the model it was recorded with "
                            f"({rec.get('path', '?')})")
                seen_open = True
            elif kind == "press":
                pid = str(rec["press"])
                if "refinements" in rec:
                    wall = float(rec.get("wall_time", 0.0))
                    items = [Refinement.from_dict(d, id=pid if i == 0 else f"{pid}-{i + 1}",
                                                  time=wall, source="log")
                             for i, d in enumerate(rec["refinements"])]
                    for r in items:
                        _check_refinement(r, edges, combinations)
                else:
                    items = [(int(e), int(c), str(lab)) for e, c, lab in rec["items"]]
                    for _, _, lab in items:
                        if lab not in ("good", "bad", "very_bad"):
                            raise ValueError(f"label {lab!r}")
                presses[pid] = items
                order.append(pid)
            elif kind == "undo":
                undone.add(str(rec["press"]))
            else:
                raise ValueError(f"unknown line type {kind!r}")
        except KinesicsError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise KinesicsError(f"{p}:{no}: damaged feedback log line ({exc})") from None
        if kind != "open" and not seen_open:
            raise KinesicsError(f"{p}:{no}: the log does not start with an 'open' line")
    out: list = []
    for pid in order:
        if pid not in undone:
            out += presses[pid]
    return out


def _check_refinement(r: Refinement, edges: int | None, combinations: int | None) -> None:
    if combinations is not None and not 0 <= r.combination < combinations:
        raise ValueError(f"combination {r.combination} outside 0..{combinations - 1}")
    if edges is not None and r.edge >= edges:
        raise ValueError(f"edge {r.edge} outside 0..{edges - 1}")
