"""Fixtures of the live-server tests: a WAV of speech, a server app on a fresh copy of the test
model, and a WebSocket helper with timeouts (a broken server fails a test, never hangs it)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

LIVE_SKIP = "the live extra is not installed: pip install 'kinesics[live]'"


def start_server(model, d: Path, *extra: str):
    """Start ``kinesics serve MODEL --port 0 --feedback-log d/feedback.jsonl ...`` in ``d``
    as a process: (process, the URL it printed, the feedback log's path)."""
    import os
    import subprocess
    import sys
    import threading

    log = d / "feedback.jsonl"
    proc = subprocess.Popen([sys.executable, "-m", "kinesics", "serve", str(model), "--port",
                             "0", "--feedback-log", str(log), *extra], cwd=d, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    line: list[str] = []
    t = threading.Thread(target=lambda: line.append(proc.stdout.readline()), daemon=True)
    t.start()
    t.join(60)
    if not line or not line[0].startswith("serving http://"):
        proc.kill()
        raise AssertionError(f"the server did not start: {line} {proc.stderr.read()}")
    return proc, line[0].split()[1], log


@pytest.fixture(scope="session")
def speech_wav(interest_capture, tmp_path_factory) -> Path:
    """8 s of the test capture's speech (16-bit WAV) that the model was not trained on the
    end of: the last 8 s of take 0 as a file of its own."""
    import soundfile as sf

    x, sr = sf.read(Path(interest_capture) / "interest_00.wav", dtype="int16")
    out = tmp_path_factory.mktemp("speech") / "speech.wav"
    sf.write(out, x[-8 * sr:], sr, subtype="PCM_16")
    return out


@pytest.fixture
def make_live(interest_model, tmp_path):
    """``make_live(**kw) -> LiveModel`` on a fresh load of the test model (refinement changes
    the model in place), logging to ``tmp_path / 'feedback.jsonl'``."""
    from kinesics.model import ListenerModel
    from kinesics.serve.live import LiveModel

    _, path = interest_model

    def make(**kw):
        kw.setdefault("feedback_log", tmp_path / "feedback.jsonl")
        return LiveModel(ListenerModel.load(path), model_path=path, **kw)

    return make


@pytest.fixture
def serve_app(make_live):
    """``with serve_app(**kw) as (client, live):`` a Starlette TestClient of a server."""
    import contextlib

    pytest.importorskip("starlette", reason=LIVE_SKIP)
    from starlette.testclient import TestClient

    from kinesics.serve.app import Limits, create_app

    @contextlib.contextmanager
    def run(limits: Limits | None = None, **kw):
        live = make_live(**kw)
        # a loopback client of a loopback server, as the real server sees one
        with TestClient(create_app(live, limits), base_url="http://127.0.0.1:8000",
                        client=("127.0.0.1", 50000)) as client:
            yield client, live

    return run


class WS:
    """A TestClient WebSocket with receive timeouts and protocol helpers."""

    def __init__(self, ws):
        self.ws = ws
        self.frames: list[bytes] = []
        self.events: list[dict] = []
        self.closed: dict | None = None

    def recv(self, timeout: float = 20.0) -> dict:
        import anyio

        rx = getattr(self.ws, "_send_rx", None)
        if rx is None:  # pragma: no cover - another Starlette: no timeout then
            return self.ws.receive()

        async def get():
            with anyio.fail_after(timeout):
                return await rx.receive()

        return self.ws.portal.call(get)

    def start(self, **fields) -> dict:
        msg = {"type": "start", "protocol": 1, "sample_rate": 16000, "format": "int16"}
        msg.update(fields)
        self.ws.send_text(json.dumps(msg))
        return self.next_event()

    def send(self, **msg) -> None:
        self.ws.send_text(json.dumps(msg))

    def audio(self, samples: np.ndarray) -> None:
        self.ws.send_bytes(np.asarray(samples).astype("<i2").tobytes())

    def take(self, m: dict) -> dict | None:
        """Store one received message; the event when it is text."""
        if m["type"] == "websocket.close":
            self.closed = m
            return None
        if m.get("bytes") is not None:
            self.frames.append(m["bytes"])
            return None
        ev = json.loads(m["text"])
        self.events.append(ev)
        return ev

    def next_event(self, kind: str | None = None, timeout: float = 20.0) -> dict:
        """Receive until a text event (of ``kind``) arrives; frames are kept."""
        while True:
            m = self.recv(timeout)
            ev = self.take(m)
            if self.closed is not None:
                raise AssertionError(f"closed while waiting for {kind}: {self.closed}; "
                                     f"events {self.events[-3:]}")
            if ev is not None and (kind is None or ev["type"] == kind):
                return ev

    def until_frames(self, n: int, timeout: float = 20.0) -> None:
        """Receive until ``n`` frames in total have arrived."""
        while len(self.frames) < n:
            self.take(self.recv(timeout))
            if self.closed is not None:
                raise AssertionError(f"closed at {len(self.frames)} of {n} frames: "
                                     f"{self.closed}")

    def until_closed(self, timeout: float = 20.0) -> dict:
        """Receive everything until the server closes; return the close message."""
        while self.closed is None:
            self.take(self.recv(timeout))
        return self.closed


@pytest.fixture
def ws_client():
    """``with ws_client(client) as ws:`` a :class:`WS` on ``/ws``."""
    import contextlib

    @contextlib.contextmanager
    def connect(client):
        with client.websocket_connect("ws://127.0.0.1:8000/ws") as ws:
            yield WS(ws)

    return connect
