"""The HTTP/WebSocket adapter (Starlette) and the server's run loop (uvicorn, --play, VMC).

Routes: ``/`` (the viewer page, ``static/index.html``), ``/static/...`` (its scripts, styles and
the vendored three.js), ``/healthz`` (JSON: model, fps, sessions, latency),
``/ws`` (one WebSocket per session, docs/protocol.md). One :class:`Connection` per WebSocket
turns messages into calls on :class:`~kinesics.serve.live.LiveModel` and sends what the
session's :class:`~kinesics.serve.live.Outbox` holds.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import signal
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kinesics.errors import KinesicsError
from kinesics.serve.audience import AudienceStream, Cast
from kinesics.serve.live import LiveModel, LiveSession, Outbox
from kinesics.serve.protocol import (
    PROTOCOL_VERSION,
    ProtocolError,
    Start,
    decode_audio,
    parse_text,
)
from kinesics.serve.security import Guard, Policy

__all__ = ["Connection", "Limits", "ServeConfig", "create_app", "run", "serve"]

STATIC = Path(__file__).with_name("static")
#: Where the page's configuration goes in static/index.html (a JSON object, filled per request).
_CONFIG_SLOT = '<script type="application/json" id="config">{}</script>'


@dataclass(frozen=True)
class Limits:
    """Per-connection limits (docs/protocol.md, "Limits")."""

    max_message_bytes: int = 1 << 20  # binary messages
    max_text_bytes: int = 64 * 1024
    max_block_s: float = 5.0  # audio per binary message
    start_timeout_s: float = 10.0
    close_timeout_s: float = 1.0


class Connection:
    """One WebSocket client: reads its messages, feeds its session, sends its outbox."""

    def __init__(self, websocket, live: LiveModel | Cast, limits: Limits):
        self.ws = websocket
        self.cast = live if isinstance(live, Cast) else Cast([live])
        self.live = self.cast.primary
        self.audience: AudienceStream | None = None
        self.limits = limits
        self.start: Start | None = None
        self.ls: LiveSession | None = None
        self.outbox: Outbox | None = None
        self._fatal: asyncio.Future | None = None
        self._tasks: set[asyncio.Task] = set()

    def fail(self, err: ProtocolError) -> None:
        """End the session with this error (from any task)."""
        if self._fatal is not None and not self._fatal.done():
            self._fatal.set_result(err)

    async def run(self) -> None:
        """Serve the connection to its end."""
        ws = self.ws
        self._fatal = asyncio.get_running_loop().create_future()
        await ws.accept()
        sender = receiver = None
        try:
            try:
                msg = await asyncio.wait_for(ws.receive(), self.limits.start_timeout_s)
            except TimeoutError:
                raise ProtocolError("no_start", f"no start message within "
                                                f"{self.limits.start_timeout_s:g} s") from None
            if msg["type"] == "websocket.disconnect":
                return
            self._begin(msg)
            sender = asyncio.create_task(self._send_loop())
            receiver = asyncio.create_task(self._receive_loop())
            done, _ = await asyncio.wait({sender, receiver, self._fatal},
                                         return_when=asyncio.FIRST_COMPLETED)
            if self._fatal.done():
                raise self._fatal.result()
            if receiver in done and receiver.result() == "stop":
                await asyncio.wait({sender, self._fatal}, return_when=asyncio.FIRST_COMPLETED)
                if self._fatal.done():
                    raise self._fatal.result()
            for t in done:
                exc = None if t is self._fatal else t.exception()
                if exc is not None and not _gone(exc):
                    raise exc
        except ProtocolError as err:
            self._stop(sender, receiver)
            self._detach()
            await self._close_with(err)
        except Exception as exc:  # noqa: BLE001 - one session's bug never takes the server
            self._stop(sender, receiver)
            self._detach()
            await self._close_with(ProtocolError("internal", f"internal error: {exc!r}"))
        finally:
            self._stop(sender, receiver, *self._tasks)
            self._detach()

    @staticmethod
    def _stop(*tasks) -> None:
        for t in tasks:
            if t is not None and not t.done():
                t.cancel()

    def _detach(self) -> None:
        """Leave the session (idempotent): no more frames are queued for this client."""
        if self.outbox is not None:
            self.outbox.closed = True
        if self.audience is not None:
            self.audience.close()
        if self.ls is not None:
            with contextlib.suppress(ValueError):
                self.ls.subscribers.remove(self.outbox)
            if self.ls.mode == "live":
                self.live.close_session(self.ls)

    async def _close_with(self, err: ProtocolError) -> None:
        """Send the error event and close with its code (bounded: a client that does not read
        is not waited for)."""
        t = self.limits.close_timeout_s
        with contextlib.suppress(Exception):
            if err.code != "too_slow":
                await asyncio.wait_for(self.ws.send_text(json.dumps(err.event())), t)
        with contextlib.suppress(Exception):
            await asyncio.wait_for(self.ws.close(err.close_code, _reason(err.message)), t)

    # ------------------------------------------------------------------ start
    def _begin(self, msg: dict) -> None:
        if msg.get("bytes") is not None:
            raise ProtocolError("out_of_order", "the first message must be a JSON start "
                                                "message; audio came first")
        text = msg.get("text") or ""
        self._check_text_size(text)
        kind, fields = parse_text(text)
        if kind != "start":
            raise ProtocolError("out_of_order", f"the first message must be 'start', got "
                                                f"{kind!r}")
        start: Start = fields["start"]
        if start.mode == "audience":
            self._begin_audience(start)
            return
        if start.mode == "watch":
            ls = self.live.play_session
            if ls is None:
                raise ProtocolError("no_play_session", "watch mode follows the server's --play "
                                                       "session, and there is none")
        else:
            ls = self.live.open_session(start)
        self.start, self.ls = start, ls
        self.outbox = Outbox(self.live.queue_frames,
                             lambda: self.fail(ProtocolError(
                                 "too_slow", "the client stopped reading its frames")),
                             self.live.stats, start.raw_features, start.joint_translations,
                             per_block=start.frame_messages == "block")
        self.outbox.event(ls.header(start))
        ls.subscribers.append(self.outbox)

    def _begin_audience(self, start: Start) -> None:
        """An audience: ``start.characters`` sessions on one stream (serve/audience.py)."""
        self.start = start
        n = start.characters
        self.outbox = Outbox(self.live.queue_frames * (n + 1) + 4 * n,
                             lambda: self.fail(ProtocolError(
                                 "too_slow", "the client stopped reading its frames")),
                             self.live.stats, start.raw_features, start.joint_translations)
        self.audience = AudienceStream(self.cast, start, self.outbox)
        for h in self.audience.headers():
            self.outbox.event(h)
        self.audience.attach()

    # ------------------------------------------------------------------ loops
    async def _send_loop(self) -> None:
        ws, box, stats = self.ws, self.outbox, self.live.stats
        while True:
            payload, t_recv = await box.queue.get()
            if payload is None:
                await ws.close(box.close_code, _reason(box.close_reason))
                return
            if isinstance(payload, bytes):
                await ws.send_bytes(payload)
            else:
                await ws.send_text(payload)
            if t_recv is not None:
                stats.block(time.perf_counter() - t_recv)

    async def _receive_loop(self) -> str:
        ws = self.ws
        while True:
            msg = await ws.receive()
            t = time.perf_counter()
            if msg["type"] == "websocket.disconnect":
                return "disconnect"
            try:
                data = msg.get("bytes")
                if data is not None:
                    await self._audio(data, t)
                    continue
                if self._text(msg.get("text") or "", t) == "stop":
                    if self._tasks:  # acks of presses still being logged go out first
                        await asyncio.gather(*self._tasks, return_exceptions=True)
                    self.outbox.end("stopped by the client")
                    return "stop"
            except ProtocolError as err:
                if err.fatal:
                    self.fail(err)
                    return "error"
                self.outbox.event(err.event())

    async def _audio(self, data: bytes, t: float) -> None:
        lim = self.limits
        if len(data) > lim.max_message_bytes:
            raise ProtocolError("too_big", f"binary message of {len(data)} bytes; the limit is "
                                           f"{lim.max_message_bytes}")
        if self.start.mode == "watch":
            raise ProtocolError("out_of_order", "audio in watch mode (the server plays its "
                                                "own file)")
        x = decode_audio(data, self.start)
        if len(x) > lim.max_block_s * self.start.sample_rate:
            raise ProtocolError("too_big", f"{len(x) / self.start.sample_rate:.2f} s of audio in "
                                           f"one message; the limit is {lim.max_block_s:g} s")
        try:
            if self.audience is not None:
                self.audience.push(x, t)
                await asyncio.sleep(0)  # a pass over every character: let others run
            else:
                await self.ls.push(x, t)
        except KinesicsError as exc:
            raise ProtocolError("bad_audio", str(exc)) from None

    def _check_text_size(self, text: str) -> None:
        if len(text) > self.limits.max_text_bytes:
            raise ProtocolError("too_big", f"text message of {len(text)} characters; the limit "
                                           f"is {self.limits.max_text_bytes}")

    def _text(self, text: str, t: float) -> str:
        self._check_text_size(text)
        kind, fields = parse_text(text)
        if kind == "start":
            raise ProtocolError("out_of_order", "the session has already started")
        if kind == "stop":
            return "stop"
        cid = fields.get("id")
        if self.audience is not None and kind in ("press", "undo"):
            coro = self._audience_text(kind, fields, t)
        elif kind == "press":
            coro = self.live.press(self.ls, fields["label"], fields["frame"], t,
                                   fields["scope"])
        elif kind == "undo":
            coro = self.live.undo(self.ls)
        else:
            coro = self._save()
        task = asyncio.create_task(self._reply(coro, cid))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return kind

    async def _audience_text(self, kind: str, fields: dict, t: float) -> dict:
        """A press or undo in audience mode: for ``character`` or, without it, for all."""
        if kind == "press":
            return await self.audience.press(fields["label"], fields["frame"], t,
                                             fields.get("character"), fields["scope"])
        return await self.audience.undo(fields.get("character"))

    async def _save(self) -> dict:
        path = await self.live.save()
        return {"type": "saved", "path": path}

    async def _reply(self, coro, cid) -> None:
        try:
            event = await coro
        except ProtocolError as err:
            event = err.event()
            if err.fatal:
                self.fail(err)
        except KinesicsError as exc:
            event = ProtocolError("failed", str(exc), fatal=False).event()
        if cid is not None:
            event = {**event, "id": cid}
        self.outbox.event(event)
        if event.get("type") == "ack":  # now its values may go out
            if self.audience is not None:
                self.audience.acked(event)
            else:
                self.live.acked(event["press"])


def _gone(exc: BaseException) -> bool:
    """Whether an exception from a send only says the client has gone."""
    return isinstance(exc, OSError) or type(exc).__name__ in ("WebSocketDisconnect",
                                                               "ClientDisconnected")


def _reason(text: str) -> str:
    """A close reason within the protocol's 123 bytes."""
    b = text.encode()[:120]
    return b.decode(errors="ignore")


def create_app(live: LiveModel | Cast, limits: Limits | None = None,
               policy: Policy | None = None):
    """The Starlette application of a :class:`~kinesics.serve.live.LiveModel` (or of a
    :class:`~kinesics.serve.audience.Cast` of several), behind the
    :class:`~kinesics.serve.security.Guard` of ``policy`` (default: a loopback server without
    a token, which admits only its own page and loopback clients).

    The caller starts and closes ``live`` (:func:`serve` does; tests use ``with
    TestClient(create_app(live))``, which runs the lifespan that starts and closes it).
    """
    from starlette.applications import Starlette
    from starlette.responses import HTMLResponse, JSONResponse
    from starlette.routing import Mount, Route, WebSocketRoute
    from starlette.staticfiles import StaticFiles

    lim = limits or Limits()
    cast = live if isinstance(live, Cast) else Cast([live])
    live = cast.primary

    async def page(request):
        # /?audience=N: the audience page (static/audience.html), else the one-listener page
        name = "audience.html" if "audience" in request.query_params else "index.html"
        html = (STATIC / name).read_text(encoding="utf-8")
        config = {"model": Path(str(live.model_path or "model")).name, "fps": live.runtime.fps,
                  "protocol": PROTOCOL_VERSION, "play": live.play_session is not None,
                  "models": cast.names, "origin": cast.origin}
        slot = _CONFIG_SLOT.replace("{}", json.dumps(config).replace("<", "\\u003c"))
        return HTMLResponse(html.replace(_CONFIG_SLOT, slot),
                            headers={"Cache-Control": "no-cache"})

    async def healthz(request):
        try:
            window = float(request.query_params.get("window", 10.0))
        except ValueError:
            window = 10.0
        return JSONResponse(cast.health(window_s=min(max(window, 0.1), 3600.0)))

    async def ws_endpoint(websocket):
        await Connection(websocket, cast, lim).run()

    @contextlib.asynccontextmanager
    async def lifespan(app):
        await cast.start()
        yield
        if not cast.closing:
            await cast.close()

    app = Starlette(routes=[Route("/", page), Route("/healthz", healthz),
                            WebSocketRoute("/ws", ws_endpoint),
                            Mount("/static", StaticFiles(directory=STATIC), name="static")],
                    lifespan=lifespan)
    return Guard(app, policy if policy is not None else Policy())


# ---------------------------------------------------------------------- the server
@dataclass
class ServeConfig:
    """Everything ``kinesics serve`` takes (see ``kinesics serve --help``)."""

    model: str | list[str] | None  # one file, several (an audience's models), None: built-in
    host: str = "127.0.0.1"
    port: int = 8000
    http: bool = True
    play: str | None = None
    speed: float = 1.0
    loop_play: bool = False
    policy: str = "value"
    seed: int = 0
    vmc: tuple[str, int] | list[tuple[str, int]] | None = None  # several: one per character
    audience: int = 1  # with play: the file drives this many characters
    vmc_map: dict[str, str | None] = field(default_factory=dict)
    vmc_scale: float = 1.0
    vmc_delay_s: float = 0.15
    reaction_s: float = 0.5
    feedback_log: str | None = None
    save_to: str | None = None
    max_sessions: int = 256
    refine: str = "process"
    workers: int = 0
    limits: Limits = field(default_factory=Limits)
    log_level: str = "warning"
    allow_origins: tuple[str, ...] = ()
    token: str | None = None  # made per run when listening beyond loopback


class _VmcFollow:
    """Keeps the VMC sender on the play session, else on the oldest live session."""

    def __init__(self, live: LiveModel, sender, speed: float, delay_s: float):
        self.live, self.sender, self.speed, self.delay_s = live, sender, speed, delay_s
        self.current: LiveSession | None = None
        live.listeners.append(self.changed)
        self.pick()

    def changed(self, what: str, ls: LiveSession) -> None:
        if what == "close" and ls is self.current:
            self.current = None
            self.pick()
        elif what == "open" and (self.current is None or ls is self.live.play_session):
            self.pick()

    def pick(self) -> None:
        live = self.live
        best = live.play_session
        if best is None:
            cands = [s for s in live.sessions.values() if s.mode == "live" and not s.closed]
            best = min(cands, key=lambda s: s.opened) if cands else None
        if best is self.current:
            return
        if self.current is not None:
            with contextlib.suppress(ValueError):
                self.current.subscribers.remove(self.sender)
        self.current = best
        if best is not None:
            play = best is live.play_session
            self.sender.speed = self.speed if play else 1.0
            self.sender.delay_s = 0.0 if play else self.delay_s
            self.sender.queue.clear()
            self.sender.end("switch")
            best.subscribers.append(self.sender)


def _bind(host: str, port: int) -> socket.socket:
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except OSError as exc:
        raise KinesicsError(f"cannot resolve --host {host!r} ({exc})") from None
    family, kind, proto, _, addr = infos[0]
    sock = socket.socket(family, kind, proto)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(addr)
    except OSError as exc:
        sock.close()
        raise KinesicsError(f"cannot listen on {host}:{port} ({exc.strerror}); is another "
                            f"server running there? (--port 0 picks a free port)") from None
    sock.listen(512)
    sock.setblocking(False)
    return sock


async def serve(cfg: ServeConfig, ready: Callable[[dict], None] | None = None,
                stop: asyncio.Event | None = None,
                progress: Callable[[str], None] | None = None,
                freeze_heap: bool = False) -> dict[str, Any]:
    """Run the server until SIGINT/SIGTERM (or ``stop``), or, without HTTP, until the played
    file ends; then close every session (1001), apply and log what was pressed, save the
    model to ``save_to``, and return a summary.

    ``ready`` is called once everything listens, with ``{"url": ..., "port": ...,
    "vmc": ..., "play": ...}``. ``freeze_heap`` (the command line's process, which serves
    nothing else): once started, what start-up made is left out of every later garbage
    collection (:func:`kinesics.serve.workers.freeze_heap`).
    """
    from kinesics.model import ListenerModel

    if not cfg.http and not cfg.play:
        raise KinesicsError("--no-http needs --play FILE (there would be nothing to serve)")
    policy = Policy.make(cfg.host, cfg.allow_origins, cfg.token)  # bad options: before work
    paths, origin = _model_paths(cfg, progress)
    if cfg.save_to is not None and len(paths) > 1:
        raise KinesicsError(f"--save-to writes one refined model; {len(paths)} models are "
                            "served (serve one model to save it)")
    lives = []
    for i, path in enumerate(paths):
        log_path = cfg.feedback_log
        if log_path is None:
            log_path = str(Path(path).with_suffix("").name + ".feedback.jsonl")
        elif len(paths) > 1:  # one log per model: NAME.I-MODEL.jsonl
            lp = Path(log_path)
            log_path = str(lp.with_name(f"{lp.stem}.{i}-{Path(path).stem}{lp.suffix}"))
        lives.append(LiveModel(ListenerModel.load(path), model_path=path,
                               feedback_log=log_path, save_to=cfg.save_to,
                               reaction_s=cfg.reaction_s, max_sessions=cfg.max_sessions,
                               refine=cfg.refine, workers=cfg.workers))
    cast = Cast(lives, origin)
    live = cast.primary
    loop = asyncio.get_running_loop()
    stop = stop or asyncio.Event()
    installed = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
            loop.add_signal_handler(sig, stop.set)
            installed.append(sig)
    await cast.start()
    follow = play_task = server = server_task = stream = None
    senders: list = []
    info: dict[str, Any] = {"play": cfg.play, "vmc": None, "url": None, "port": None,
                            "feedback_log": str(live.log.path) if live.log else None,
                            "models": [str(p) for p in paths], "origin": origin}
    try:
        targets = [] if cfg.vmc is None else \
            [cfg.vmc] if isinstance(cfg.vmc, tuple) else list(cfg.vmc)
        seats = len(targets) > 1 or cfg.audience > 1  # VMC per character of an audience
        if cfg.play:
            from kinesics.serve.play import open_play_audience, open_play_session, play_file

            if cfg.audience > 1:
                stream = open_play_audience(cast, cfg.play, cfg.audience, cfg.policy, cfg.seed)
            else:
                ls = open_play_session(live, cfg.play, cfg.policy, cfg.seed)
        if targets:
            from kinesics.serve.vmc import VmcRetarget, VmcSender

            M = len(cast.lives)
            for k, (host, port) in enumerate(targets):
                lv = cast.lives[k % M] if seats else live
                rt = VmcRetarget(lv.runtime.skeleton, cfg.vmc_map, cfg.vmc_scale)
                s = VmcSender(rt, host, port, lv.runtime.fps)
                s.start()
                senders.append(s)
            if seats:
                from kinesics.serve.audience import VmcSeats

                follow = VmcSeats(cast, senders, cfg.speed, cfg.vmc_delay_s)
            else:
                follow = _VmcFollow(live, senders[0], cfg.speed, cfg.vmc_delay_s)
            info["vmc"] = {"target": ", ".join(f"{h}:{p}" for h, p in targets),
                           "bones": {b: live.runtime.skeleton.names[j]
                                     for b, j in senders[0].retarget.map.items()},
                           "per_character": seats}
        if cfg.http:
            import uvicorn

            sock = _bind(cfg.host, cfg.port)
            port = sock.getsockname()[1]
            app = create_app(cast, cfg.limits, policy)
            config = uvicorn.Config(app, lifespan="off", log_level=cfg.log_level,
                                    access_log=False, ws="websockets-sansio",
                                    ws_max_size=cfg.limits.max_message_bytes + 4096,
                                    timeout_graceful_shutdown=5)
            server = _uvicorn_server(config)
            server_task = asyncio.create_task(server.serve(sockets=[sock]))
            while not server.started and not server_task.done():
                await asyncio.sleep(0.01)
            if server_task.done():
                server_task.result()
                raise KinesicsError("the HTTP server stopped while starting")
            host = cfg.host if ":" not in cfg.host else f"[{cfg.host}]"
            if host in ("0.0.0.0", "[::]"):  # every interface: this machine's own address
                host = "127.0.0.1"
            url = f"http://{host}:{port}"
            info.update(url=url + (f"/?token={policy.token}" if policy.token else ""),
                        port=port, token=policy.token is not None)
        if cfg.play and stream is not None:
            from kinesics.serve.play import play_audience

            play_task = asyncio.create_task(play_audience(stream, cfg.play, cfg.speed,
                                                          cfg.loop_play))
        elif cfg.play:
            play_task = asyncio.create_task(play_file(live, ls, cfg.play, cfg.speed,
                                                      cfg.loop_play))
        if freeze_heap:
            from kinesics.serve.workers import freeze_heap as freeze

            freeze()
        if ready is not None:
            ready(info)
        waits = {asyncio.create_task(stop.wait())}
        if server_task is not None:
            waits.add(server_task)
        elif play_task is not None:
            waits.add(play_task)
        done, _ = await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
        if play_task is not None and play_task in done:
            play_task.result()  # a read error surfaces here
            while any(s.queue for s in senders):  # headless: let VMC send the last frames
                await asyncio.sleep(0.01)
    finally:
        if play_task is not None and not play_task.done():
            play_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await play_task
        result = await cast.close()
        if server is not None:
            await asyncio.sleep(0.05)  # let the connections send their end events
            server.should_exit = True
            with contextlib.suppress(asyncio.CancelledError, SystemExit, Exception):
                await server_task
        for s in senders:
            await s.stop()
        for sig in installed:
            loop.remove_signal_handler(sig)
    result.update(info)
    if senders:
        result["vmc_frames"] = senders[0].sent if len(senders) == 1 else \
            [s.sent for s in senders]
    del follow
    return result


def _model_paths(cfg: ServeConfig, progress: Callable[[str], None] | None
                 ) -> tuple[list[str], str]:
    """The model files to serve and where they came from (the built-in listeners when no
    model is given: trained on first use, then from the cache)."""
    if cfg.model:
        paths = [cfg.model] if isinstance(cfg.model, str) else list(cfg.model)
        return paths, "given"
    from kinesics.serve.builtin import builtin_listeners

    found, how = builtin_listeners(progress)
    return [str(p) for p in found], f"built-in listeners ({how}: {found[0].parent})"


def _uvicorn_server(config):
    """uvicorn's Server without its own signal handling (the caller shuts it down cleanly:
    sessions first, then the listener)."""
    import uvicorn

    class Server(uvicorn.Server):
        @contextlib.contextmanager
        def capture_signals(self):
            yield

    return Server(config)


def run(cfg: ServeConfig, ready: Callable[[dict], None] | None = None,
        progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """:func:`serve` on a new event loop (what the command line calls)."""
    try:
        return asyncio.run(serve(cfg, ready, progress=progress, freeze_heap=True))
    except KeyboardInterrupt:  # pragma: no cover - a second Ctrl-C
        print("kinesics: interrupted", file=sys.stderr)
        raise
