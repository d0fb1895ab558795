"""An audience: one voice, many listeners (docs/protocol.md, "Audience mode").

:class:`Cast` holds the server's models, one :class:`~kinesics.serve.live.LiveModel` each
(``kinesics serve A.kin B.kin ...`` or the built-in listeners); the first one serves plain
``live`` clients and ``--play``. An ``audience`` client sends one audio stream and gets
``characters`` listeners: character ``i`` is a session of its own of model ``i mod M`` with
seed ``seed + i``, refined by its own model's presses.

Cheap per character (:class:`AudienceStream`): the stream's voice features are computed once
per group of characters whose models share feature settings (sample rate, channel, fps,
prosody), and what a block of features means to one model (its discrete combinations, where each
gesture kind may start: :func:`~kinesics.runtime.shared_inputs`) once per model; each
character then only walks its graph. The frames of one block, for every character, go out
as one binary message of frame records back to back, each tagged with its character.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from kinesics.errors import KinesicsError
from kinesics.runtime import FrameBlock, shared_inputs
from kinesics.serve.live import LiveModel, LiveSession, Outbox, Subscriber
from kinesics.serve.protocol import ProtocolError, Start, encode_block

__all__ = ["AudienceStream", "Cast", "VmcSeats"]


class Cast:
    """The server's models (see the module notes). Every model's latencies go into one
    :class:`~kinesics.serve.live.Stats` (the first model's), so ``/healthz`` reports the
    server's blocks whatever model played them.

    Parameters
    ----------
    lives : list of LiveModel
        At least one; the first serves ``live`` and ``watch`` clients.
    origin : str
        Where the models came from (reported on ``/healthz`` and the page), e.g. ``"built-in
        listeners (cache)"``.
    names : list of str, optional
        A display name per model (default: the model files' names without suffix).
    """

    def __init__(self, lives: list[LiveModel], origin: str = "",
                 names: list[str] | None = None):
        if not lives:
            raise KinesicsError("a cast needs at least one model")
        self.lives = list(lives)
        self.origin = origin
        self.names = list(names) if names is not None else [
            os.path.splitext(os.path.basename(str(lv.model_path or f"model{i}")))[0]
            for i, lv in enumerate(self.lives)]
        for lv in self.lives[1:]:
            lv.stats = self.lives[0].stats
        self.streams: list[AudienceStream] = []  # open audiences, oldest first
        self.listeners: list[Callable[[], None]] = []  # told when an audience opens or closes
        if len(self.lives) > 1:  # session ids unique over the cast
            for lv, name in zip(self.lives, self.names, strict=True):
                lv.sid_prefix = f"{name}-"

    @property
    def primary(self) -> LiveModel:
        """The model of plain ``live`` clients and of ``--play``."""
        return self.lives[0]

    @property
    def closing(self) -> bool:
        return self.primary.closing

    async def start(self) -> None:
        for lv in self.lives:
            await lv.start()

    async def close(self, reason: str = "server shutting down") -> dict[str, Any]:
        """Close every model (see :meth:`LiveModel.close`); presses summed, saves listed."""
        results = [await lv.close(reason) for lv in self.lives]
        out = dict(results[0])
        out["presses"] = sum(r["presses"] for r in results)
        errors = [r["save_error"] for r in results if r.get("save_error")]
        out["save_error"] = "; ".join(errors) if errors else None
        return out

    def health(self, window_s: float = 10.0) -> dict[str, Any]:
        """The first model's ``/healthz`` with sessions counted over every model (one per
        character of an audience), and the models by name."""
        h = self.primary.health(window_s)
        modes: dict[str, int] = {}
        for lv in self.lives:
            for ls in lv.sessions.values():
                modes[ls.mode] = modes.get(ls.mode, 0) + 1
        h["sessions"] = sum(len(lv.sessions) for lv in self.lives)
        h["session_modes"] = modes
        h["presses"] = sum(lv._n_presses for lv in self.lives)
        h["models"] = [{"name": n, "fps": lv.runtime.fps, "sessions": len(lv.sessions)}
                       for n, lv in zip(self.names, self.lives, strict=True)]
        if self.origin:
            h["origin"] = self.origin
        return h


class _Seat(Subscriber):
    """One character's subscriber: its frames are encoded with its number and collected for
    the block's one message; its events go out at once, tagged with its number."""

    def __init__(self, stream: AudienceStream, character: int):
        self.stream = stream
        self.character = character

    def deliver(self, block: FrameBlock, events: list[dict], t_recv: float | None) -> None:
        box = self.stream.box
        if box is None:  # a played file's audience: no client
            return
        for ev in events:
            box.event({**ev, "character": self.character})
        if len(block):
            self.stream.parts.append(encode_block(block, box.raw_features,
                                                  box.joint_translations, self.character))

    def event(self, event: dict) -> None:
        if self.stream.box is not None:
            self.stream.box.event({**event, "character": self.character})

    def end(self, reason: str, code: int = 1000) -> None:
        self.stream.end(reason, code)


class AudienceStream:
    """The characters of one ``audience`` connection (see the module notes).

    Parameters
    ----------
    cast : Cast
    start : Start
        The client's ``start`` (mode ``audience``).
    box : Outbox or None
        The client's outbox (sized for every character's frames); None: no client (``--play
        FILE --audience N``, to VMC receivers).
    play : bool
        The audience of the server's played file.

    Raises
    ------
    ProtocolError
        ``server_full`` or ``shutdown`` from opening a session (the ones opened are closed).
    """

    def __init__(self, cast: Cast, start: Start, box: Outbox | None, play: bool = False):
        self.cast = cast
        self.start = start
        self.box = box
        self.play = play
        self.closed = False
        self.parts: list[bytes] = []
        self.ended = False
        self.characters: list[tuple[LiveModel, LiveSession]] = []
        M = len(cast.lives)
        try:
            for i in range(start.characters):
                live = cast.lives[i % M]
                st = replace(start, seed=start.seed + i)
                ls = live.open_session(st, local=True)
                ls.mode = "audience"
                self.characters.append((live, ls))
        except ProtocolError:
            self.close()
            raise
        # groups: one extractor per feature setting, one shared_inputs per runtime
        self.groups: dict[tuple, dict[int, list[int]]] = {}
        for i, (live, _) in enumerate(self.characters):
            rt = live.runtime
            key = (float(rt.fps), rt.prosody)
            self.groups.setdefault(key, {}).setdefault(id(rt), []).append(i)
        self._extractors: dict[tuple, Any] = {}
        cast.streams.append(self)
        for cb in list(cast.listeners):
            cb()

    def headers(self) -> list[dict[str, Any]]:
        """One ``header`` event per character (its session, model, seed, skeleton...)."""
        out = []
        n = len(self.characters)
        for i, (live, ls) in enumerate(self.characters):
            h = ls.header(self.start)
            h.update(mode="audience", character=i, characters=n,
                     model=self.cast.names[self.cast.lives.index(live)])
            out.append(h)
        return out

    def attach(self) -> None:
        """Subscribe a seat per character (after the headers are queued)."""
        for i, (_, ls) in enumerate(self.characters):
            ls.subscribers.append(_Seat(self, i))

    def push(self, samples: np.ndarray, t_recv: float | None = None) -> int:
        """One block of the stream to every character; the frames go out as one message.
        Returns the frames made (over every character)."""
        from kinesics.audio import StreamingExtractor

        total = 0
        for key, by_rt in self.groups.items():
            ex = self._extractors.get(key)
            if ex is None:
                fps, prosody = key
                # the columns the group's models read, unless the client wants them all
                cols = None if self.start.raw_features else sorted(
                    {c for members in by_rt.values() for i in members
                     for c in self.characters[i][0].runtime.feature_columns})
                ex = self._extractors[key] = StreamingExtractor(
                    self.start.sample_rate, fps, prosody, channel=self.start.channel,
                    columns=cols)
            x = ex.push(samples).values
            for members in by_rt.values():
                sh = None
                for i in members:
                    live, ls = self.characters[i]
                    if ls.closed:
                        continue
                    if sh is None:
                        sh = shared_inputs(live.runtime, x)
                    total += ls.push_features(x, sh, t_recv)
        if self.parts:
            data, self.parts = b"".join(self.parts), []
            if self.box is not None:
                self.box.put(data, t_recv)
        return total

    def character(self, i: int | None) -> list[tuple[LiveModel, LiveSession]]:
        """The characters a press or undo is for (None: all)."""
        if i is None:
            return list(self.characters)
        if not 0 <= i < len(self.characters):
            raise ProtocolError("bad_message", f"'character' must be in 0.."
                                               f"{len(self.characters) - 1}, got {i}",
                                fatal=False)
        return [self.characters[i]]

    async def press(self, label: str, frame: int | None, t_recv: float,
                    character: int | None, scope: str = "context") -> dict[str, Any]:
        """A press for one character or for all; one ``ack`` per character (the first
        returned, the others queued), each tagged with its character."""
        targets = self.character(character)
        acks = await asyncio.gather(*(live.press(ls, label, frame, t_recv, scope)
                                      for live, ls in targets), return_exceptions=True)
        return self._replies(targets, acks)

    async def undo(self, character: int | None) -> dict[str, Any]:
        """Undo the latest press of one character (or of each)."""
        targets = self.character(character)
        res = await asyncio.gather(*(live.undo(ls) for live, ls in targets),
                                   return_exceptions=True)
        return self._replies(targets, res)

    def _replies(self, targets, results) -> dict[str, Any]:
        events = []
        for (_, ls), r in zip(targets, results, strict=True):
            i = next(k for k, (_, s) in enumerate(self.characters) if s is ls)
            if isinstance(r, ProtocolError):
                ev = r.event()
            elif isinstance(r, KinesicsError):
                ev = ProtocolError("failed", str(r), fatal=False).event()
            elif isinstance(r, BaseException):
                raise r
            else:
                ev = r
            events.append({**ev, "character": i})
        ok = [e for e in events if e["type"] != "error"]
        if not ok:  # every character refused: one error (the first) answers
            return events[0]
        for ev in events:
            if ev is not ok[0]:
                self.box.event(ev)
                self.acked(ev)
        return ok[0]

    def acked(self, event: dict[str, Any]) -> None:
        """An event for one character has been sent: if it is a press's ack, that
        character's values for it may follow."""
        if event.get("type") == "ack":
            self.characters[event["character"]][0].acked(event["press"])

    def end(self, reason: str, code: int = 1000) -> None:
        """The sessions ended (server shutdown): end the client's stream once."""
        if not self.ended:
            self.ended = True
            if self.box is not None:
                self.box.end(reason, code)

    def close(self) -> None:
        """Close every character's session (idempotent)."""
        for live, ls in self.characters:
            with contextlib.suppress(ValueError):
                ls.subscribers.clear()
            live.close_session(ls)
        if not self.closed:
            self.closed = True
            with contextlib.suppress(ValueError):
                self.cast.streams.remove(self)
            for cb in list(self.cast.listeners):
                cb()


class VmcSeats:
    """VMC output of an audience: sender ``k`` follows character ``k`` of the played file's
    audience, else of the oldest audience connection (``--vmc`` repeated or a port range).

    Parameters
    ----------
    cast : Cast
    senders : list of VmcSender
        One per target, each retargeting the skeleton of character ``k``'s model.
    speed, delay_s : float
        As for the one-session follower: the played file's speed; a client's jitter buffer.
    """

    def __init__(self, cast: Cast, senders: list, speed: float, delay_s: float):
        self.cast, self.senders, self.speed, self.delay_s = cast, senders, speed, delay_s
        self.current: AudienceStream | None = None
        cast.listeners.append(self.pick)
        self.pick()

    def pick(self) -> None:
        streams = [s for s in self.cast.streams if not s.closed]
        best = next((s for s in streams if s.play), streams[0] if streams else None)
        if best is self.current:
            return
        if self.current is not None:
            for k, sender in enumerate(self.senders):
                if k < len(self.current.characters):
                    with contextlib.suppress(ValueError):
                        self.current.characters[k][1].subscribers.remove(sender)
        self.current = best
        if best is None:
            return
        for k, sender in enumerate(self.senders[:len(best.characters)]):
            sender.speed = self.speed if best.play else 1.0
            sender.delay_s = 0.0 if best.play else self.delay_s
            sender.queue.clear()
            sender.end("switch")
            best.characters[k][1].subscribers.append(sender)
