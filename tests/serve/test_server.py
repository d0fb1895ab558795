"""The real server on loopback: ``kinesics serve`` as a process (uvicorn, --play, --speed,
--vmc, --no-http), real WebSocket clients, a VMC receiver (python-osc), SIGTERM and SIGINT."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request

import numpy as np
import pytest
import soundfile as sf

from kinesics.audio import n_frames_for

pytest.importorskip("uvicorn")
pytest.importorskip("pythonosc")
websockets_sync = pytest.importorskip("websockets.sync.client")

from tests.serve.osc import Receiver  # noqa: E402


def _serve(args, env_dir):
    cmd = [sys.executable, "-m", "kinesics", "serve", *map(str, args)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=env_dir, env={**os.environ, "PYTHONUNBUFFERED": "1"})


def _url(proc, timeout=60.0) -> str:
    """The URL the server prints (``serving http://127.0.0.1:PORT``)."""
    out: list[str] = []
    t = threading.Thread(target=lambda: out.append(proc.stdout.readline()), daemon=True)
    t.start()
    t.join(timeout)
    if not out or not out[0].startswith("serving http://"):
        proc.kill()
        raise AssertionError(f"server did not start: {out} {proc.stderr.read()}")
    return out[0].split()[1]


def _get(url):
    with urllib.request.urlopen(url, timeout=10) as r:
        return r.status, json.loads(r.read())


def _stop(proc, sig, timeout=20.0):
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError("the server did not stop on " + str(sig)) from None
    return proc.returncode, out, err


def test_headless_play_sends_every_bone_of_every_frame_at_the_models_fps(
        interest_model, speech_wav, tmp_path):
    from kinesics.model import ListenerModel
    from kinesics.runtime import ListenerSession
    from kinesics.serve.vmc import VmcRetarget

    _, model = interest_model
    x, sr = sf.read(speech_wav, dtype="int16")
    wav = tmp_path / "speech4.wav"
    sf.write(wav, x[:4 * sr], sr, subtype="PCM_16")
    speech_wav = wav
    rx = Receiver()
    speed = 2.0
    try:
        proc = _serve([model, "--play", speech_wav, "--speed", speed, "--no-http",
                       "--vmc", f"127.0.0.1:{rx.port}", "--save-to", tmp_path / "out.kin",
                       "--feedback-log", tmp_path / "f.jsonl", "--json"], tmp_path)
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        time.sleep(0.2)
    finally:
        rx.close()
    summary = json.loads(out)
    rt = ListenerModel.load(model).compile()
    info = sf.info(str(speech_wav))
    T = n_frames_for(info.frames, info.samplerate, rt.fps)
    assert summary["vmc_frames"] == T and summary["saved"] == str(tmp_path / "out.kin")
    times = rx.of("/VMC/Ext/T")
    assert [a[0] for _, a in times] == pytest.approx([i / rt.fps for i in range(T)])
    assert len(rx.of("/VMC/Ext/OK")) == T and len(rx.of("/VMC/Ext/Root/Pos")) == T
    bones = rx.of("/VMC/Ext/Bone/Pos")
    names = list(summary["vmc"]["bones"])
    assert len(names) == 19 and len(bones) == T * len(names)
    per = {n: [a for _, a in bones if a[0] == n] for n in names}
    assert all(len(v) == T for v in per.values())
    # paced at fps * speed: frame i goes out (i / fps) / speed after frame 0
    arrive = np.array([t for t, _ in times])
    span = arrive[-1] - arrive[0]
    assert span == pytest.approx((T - 1) / rt.fps / speed, rel=0.25)
    # (frame by frame, arrivals bunch when the machine is busy: only the span is checked)
    # and they are the offline frames, retargeted
    s = ListenerSession(rt, "value", 0, sample_rate=info.samplerate)
    blk = s.push_audio_block(sf.read(str(speech_wav), dtype="float64", always_2d=True)[0])
    _, q = VmcRetarget(rt.skeleton).unity(blk.translations, blk.rotations)
    head = np.array([a[4:8] for a in per["Head"]])
    bad = np.flatnonzero(np.abs(head - q[:, names.index("Head")]).max(axis=1) > 1e-6)
    assert len(bad) == 0, (bad, head[bad[:3]], q[bad[:3], names.index("Head")])


def _ws(url, **kw):
    return websockets_sync.connect(url.replace("http://", "ws://") + "/ws", open_timeout=10,
                                   **kw)


def _next(ws, kind, frames=None, timeout=20.0):
    end = time.monotonic() + timeout
    while True:
        m = ws.recv(timeout=max(0.01, end - time.monotonic()))
        if isinstance(m, bytes):
            if frames is not None:
                frames.append(m)
            continue
        ev = json.loads(m)
        if kind is None or ev["type"] == kind:
            return ev


def test_http_play_watch_press_and_sigterm(interest_model, speech_wav, tmp_path):
    from websockets.exceptions import ConnectionClosed

    from kinesics.model import ListenerModel

    _, model = interest_model
    out = tmp_path / "out.kin"
    log = tmp_path / "f.jsonl"
    proc = _serve([model, "--port", 0, "--play", speech_wav, "--speed", 2, "--loop",
                   "--save-to", out, "--feedback-log", log], tmp_path)
    try:
        url = _url(proc)
        assert url.startswith("http://127.0.0.1:")
        status, health = _get(url + "/healthz")
        assert status == 200 and health["model"] == model.name and health["fps"] == 30.0
        assert health["sessions"] == 1 and health["session_modes"] == {"play": 1}
        with urllib.request.urlopen(url + "/", timeout=10) as r:
            assert r.status == 200 and b"kinesics" in r.read()
        with _ws(url) as ws:
            ws.send(json.dumps({"type": "start", "protocol": 1, "mode": "watch"}))
            h = _next(ws, "header")
            assert h["mode"] == "watch" and h["session"] == "play1"
            frames: list[bytes] = []
            while len(frames) < 40:
                _next(ws, "decision", frames)
            from kinesics.serve.protocol import decode_frames

            idx = decode_frames(frames)["index"]  # frames from where the watcher joined
            assert idx[0] >= h["start_frame"] and np.all(np.diff(idx.astype(int)) == 1)
            ws.send(json.dumps({"type": "press", "label": "good", "id": 1}))
            ack = _next(ws, "ack")
            assert ack["logged"] and ack["id"] == 1
            assert f'"press":"{ack["press"]}"' in log.read_text()  # on disk before the ack
            values = _next(ws, "values")
            assert ack["press"] in values["presses"]
            ws.send(json.dumps({"type": "save"}))
            assert _next(ws, "saved")["path"] == str(out)
            assert len(ListenerModel.load(out).feedback_) == 1  # written now, not at exit
            with pytest.raises(ConnectionClosed) as closed:
                ws.send(json.dumps({"type": "press", "label": "bad"}))
                _next(ws, "ack")
                rc, _, err = _stop(proc, signal.SIGTERM)
                while True:
                    ws.recv(timeout=10)
            assert closed.value.rcvd is not None and closed.value.rcvd.code == 1001
        assert rc == 0, err
    finally:
        if proc.poll() is None:
            proc.kill()
    m = ListenerModel.load(out)
    assert len(m.feedback_) == 2
    lines = [json.loads(s) for s in log.read_text().splitlines()]
    assert [x["type"] for x in lines] == ["open", "press", "press"]


def test_a_client_that_stops_reading_is_dropped_and_others_go_on(interest_model, speech_wav,
                                                                 tmp_path):
    _, model = interest_model
    x, sr = sf.read(speech_wav, dtype="int16")
    blocks = [x[a:a + 1600].astype("<i2").tobytes() for a in range(0, len(x) - 1600, 1600)]
    proc = _serve([model, "--port", 0, "--feedback-log", tmp_path / "f.jsonl"], tmp_path)
    try:
        url = _url(proc)
        start = json.dumps({"type": "start", "protocol": 1, "sample_rate": sr})
        sock = socket.create_connection(("127.0.0.1", int(url.rsplit(":", 1)[1])))
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 65536)  # fixed: no autotuning
        slow = websockets_sync.connect(url.replace("http://", "ws://") + "/ws", sock=sock,
                                       max_queue=1, legacy=True)
        # a send blocked while the server closes the unread connection raises after 10 s
        # instead of waiting for the server's close timeout
        sock.settimeout(10.0)
        good = _ws(url, legacy=True)
        good.send(start)
        _next(good, "header")
        slow.send(start)
        dropped = False
        # audio as fast as it goes until the server gives up on the client that never reads
        # (kernel socket buffers may first absorb several minutes of frames)
        give_up = time.monotonic() + 120
        k = -1
        while time.monotonic() < give_up:
            k += 1
            try:
                slow.send(blocks[k % len(blocks)])
            except Exception:  # noqa: BLE001 - closed by the server
                dropped = True
                break
            if k % 100 == 99 and _get(url + "/healthz")[1]["sessions"] == 1:
                dropped = True
                break
        assert dropped
        deadline = time.monotonic() + 10
        while _get(url + "/healthz")[1]["sessions"] != 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _get(url + "/healthz")[1]["sessions"] == 1
        # the other session is untouched: all its frames come
        frames: list[bytes] = []
        for b in blocks[:20]:
            good.send(b)
        T = n_frames_for(20 * 1600, sr, 30.0)
        while len(frames) < T:
            m = good.recv(timeout=10)
            if isinstance(m, bytes):
                frames.append(m)
        from kinesics.serve.protocol import decode_frames

        assert list(decode_frames(frames)["index"]) == list(range(T))
        with contextlib.suppress(OSError):  # no close handshake: it waits behind unread data
            sock.shutdown(socket.SHUT_RDWR)
            sock.close()
        rc, _, err = _stop(proc, signal.SIGINT)
        assert rc == 0, err
        good.close()
    finally:
        if proc.poll() is None:
            proc.kill()
