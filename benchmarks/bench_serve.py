"""The live server under load: per-block latency with many sessions, press-to-new-values.

Usage::

    .venv/bin/python benchmarks/bench_serve.py [--sessions 1 10 50 200] [--seconds 15]
                                               [--presses 20] [--full]
                                               [--workers 0 1 2] [--frame-messages each block]

The server is a real ``kinesics serve`` process on loopback; the clients are asyncio WebSocket
clients (python-websockets) in this process, so client and server run on different cores.

1. **Latency**: for each count of concurrent sessions, every client streams synthetic speech in
   real time in 100 ms blocks (16 kHz int16), the clients' phases spread over the 100 ms.
   Printed per count: the server's processing latency per block (received by the handler ->
   streaming features -> session -> the block's last frame handed to the socket; from
   ``/healthz``), the latency a client sees (block sent -> its last frame received, which
   adds the client process's own delays), the server's CPU use (share of one core, from
   /proc), whether every frame arrived, and the sessions one core would hold in real time
   (sessions / CPU share). ``--frame-messages block`` has the clients ask for one message per
   audio block instead of one per frame (docs/protocol.md).
2. **Press to new values** at paper scale (3 x 60 s built-in capture) and, with ``--full``,
   on a model of all 20 ReActIdle clips (as ``bench_model.py --full`` builds it): one session
   streams in real time while 50 others stream too; a press every 0.5 s; printed: press ->
   ack (logged, fsynced), press -> new values in every session (server-side and client-seen),
   the refinement's solve time, and the block latency of the other sessions meanwhile.
3. **Audience**: one client streams one voice in real time (100 ms blocks) to N characters
   (``mode: audience``): the server's per-block latency (block received -> the one message
   holding every character's frames handed to the socket), the client's, the server's CPU and
   whether every character's every frame arrived (``--audience 1 30 100``); before it, the
   CPU time per block of an audience of N against N independent sessions, in process
   (thread time: the figure a shared machine's scheduling does not distort).
4. **Soak**: one session streams ``--soak-minutes`` of audio as fast as the server takes it;
   the server's resident memory from minute 2 to the end (bounded memory per session).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BLOCK_S = 0.1
SR = 16000


def speech(seconds: float = 60.0) -> np.ndarray:
    from kinesics.synth.speech import synthesize_script

    sp = synthesize_script([("varied", seconds / 2), ("monotonous", seconds / 2)], seed=7)
    return np.clip(np.round(np.asarray(sp.samples) * 32767), -32768, 32767).astype("<i2")


def paper_model(out: Path) -> Path:
    from kinesics.capture import load_capture
    from kinesics.model import ListenerModel
    from kinesics.synth.scripted import builtin_scenario

    cap = builtin_scenario("interest", out / "paper", seed=1, n_takes=3, seconds=60.0,
                           overwrite=True)
    path = out / "paper.kin"
    ListenerModel().fit(load_capture(cap)).save(path)
    return path


def full_model(out: Path) -> Path:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_model import build_full

    from kinesics.capture import load_capture
    from kinesics.model import ListenerModel

    t0 = time.perf_counter()
    cap = build_full(out)
    model = ListenerModel().fit(load_capture(cap).with_features())
    path = out / "full.kin"
    model.save(path)
    print(f"  (full model: {model.table_.n_edges} edges x {model.quantizer_.n_combinations_} "
          f"combinations, built in {time.perf_counter() - t0:.0f} s)")
    return path


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            return [int(x) for x in fh.read().split()]
    except OSError:
        return []


class Server:
    """``kinesics serve MODEL --port 0`` as a child process."""

    def __init__(self, model: Path, tmp: Path, refine: str = "process", workers: int = 0):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "kinesics", "serve", str(model), "--port", "0",
             "--max-sessions", "400", "--feedback-log", str(tmp / f"{model.stem}.jsonl"),
             "--refine", refine, "--workers", str(workers)],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        line = self.proc.stdout.readline()
        if not line.startswith("serving "):
            raise SystemExit(f"server did not start: {line!r}")
        self.url = line.split()[1]
        self.refine = refine
        self.workers = workers
        self.ws = self.url.replace("http://", "ws://") + "/ws"

    def health(self, window_s: float = 10.0) -> dict:
        with urllib.request.urlopen(f"{self.url}/healthz?window={window_s}", timeout=60) as r:
            return json.loads(r.read())

    def idle(self, timeout: float = 120.0) -> None:
        """Wait until the previous run's sessions are gone (a server that fell behind is
        still working through their audio)."""
        end = time.monotonic() + timeout
        while self.health()["sessions"] and time.monotonic() < end:
            time.sleep(0.2)

    def cpu_s(self) -> float:
        """CPU seconds of the server and its child processes (refinement, session workers)."""
        total = 0.0
        for pid in [self.proc.pid, *_children(self.proc.pid)]:
            try:
                with open(f"/proc/{pid}/stat") as fh:
                    f = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            total += (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
        return total

    def rss_mb(self) -> float:
        with open(f"/proc/{self.proc.pid}/status") as fh:
            kb = next(int(line.split()[1]) for line in fh if line.startswith("VmRSS:"))
        return kb / 1024

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


class Client:
    """One streaming session: sends blocks on a fixed schedule, times each block's last
    frame, keeps the events it is asked to wait for."""

    def __init__(self, url: str, audio: np.ndarray, phase_s: float, seed: int,
                 frame_messages: str = "each"):
        self.url, self.audio, self.phase, self.seed = url, audio, phase_s, seed
        self.frame_messages = frame_messages
        self.block = int(BLOCK_S * SR)
        self.sent: dict[int, float] = {}  # last frame index of a block -> send time
        self.latency: list[float] = []
        self.frames = 0
        self.expected = 0
        self.events: asyncio.Queue = asyncio.Queue()

    async def run(self, t0: float, seconds: float, stop: asyncio.Event | None = None) -> None:
        from websockets.asyncio.client import connect

        from kinesics.audio import n_frames_for

        async with connect(self.url, max_size=None, compression=None) as ws:
            await ws.send(json.dumps({"type": "start", "protocol": 1, "sample_rate": SR,
                                      "seed": self.seed, "raw_features": False,
                                      "frame_messages": self.frame_messages}))
            head = json.loads(await ws.recv())
            fps = float(head["fps"])
            self.size = int(head["frame"]["bytes"])
            self.ws = ws
            reader = asyncio.create_task(self._read(ws))
            loop = asyncio.get_running_loop()
            n_blocks = int(seconds / BLOCK_S)
            fed = 0
            for k in range(n_blocks):
                if stop is not None and stop.is_set():
                    break
                due = t0 + self.phase + k * BLOCK_S
                delay = due - loop.time()
                if delay > 0:
                    await asyncio.sleep(delay)
                a = (k * self.block) % (len(self.audio) - self.block)
                data = self.audio[a:a + self.block].tobytes()
                fed += self.block
                last = n_frames_for(fed, SR, fps) - 1
                self.sent[last] = time.perf_counter()
                await ws.send(data)
            self.expected = n_frames_for(fed, SR, fps)
            await asyncio.sleep(0.5)
            reader.cancel()

    async def _read(self, ws) -> None:
        try:
            async for m in ws:
                if isinstance(m, bytes):  # one frame, or a block's frames back to back
                    o = len(m) - self.size
                    i = int.from_bytes(m[o + 4:o + 8], "little")
                    self.frames += len(m) // self.size
                    t = self.sent.pop(i, None)
                    if t is not None:
                        self.latency.append(time.perf_counter() - t)
                elif not m.startswith('{"type":"decision"'):
                    await self.events.put((time.perf_counter(), json.loads(m)))
        except asyncio.CancelledError:
            pass


async def _level(server: Server, n: int, seconds: float, audio: np.ndarray,
                 frame_messages: str = "each") -> dict:
    loop = asyncio.get_running_loop()
    t0 = loop.time() + 1.0 + 0.01 * n
    clients = [Client(server.ws, audio, BLOCK_S * i / n, seed=i,
                      frame_messages=frame_messages) for i in range(n)]
    cpu0, wall0 = server.cpu_s(), time.perf_counter()
    tasks = [asyncio.create_task(c.run(t0, seconds)) for c in clients]
    await asyncio.sleep(t0 - loop.time() + seconds - 0.2)
    window = seconds - 3.0
    health = await asyncio.to_thread(server.health, window)
    cpu = (server.cpu_s() - cpu0) / (time.perf_counter() - wall0)
    await asyncio.gather(*tasks)
    lat = np.concatenate([c.latency[int(3 / BLOCK_S):] for c in clients] + [[]]) * 1000
    nan = float("nan")
    return {"n": n, "server": health["latency"],
            "client_p50": float(np.percentile(lat, 50)) if lat.size else nan,
            "client_p99": float(np.percentile(lat, 99)) if lat.size else nan, "cpu": cpu,
            "frames_ok": all(c.frames == c.expected for c in clients),
            "frames": sum(c.frames for c in clients),
            "expected": sum(c.expected for c in clients)}


def latency(server: Server, counts: list[int], seconds: float, audio: np.ndarray,
            frame_messages: str = "each") -> None:
    print(f"\n== per-block latency, 100 ms blocks in real time, {seconds:g} s per run "
          f"(first 3 s not counted); sessions in "
          f"{f'{server.workers} worker processes' if server.workers else 'the server process'}"
          f"; frame_messages {frame_messages!r}")
    print("sessions | server p50   p99    max (ms) | client p50   p99 (ms) | server CPU | "
          "all frames on time | real time | sessions per core")
    for n in counts:
        server.idle()
        r = asyncio.run(_level(server, n, seconds, audio, frame_messages))
        s = r["server"]
        cap = n / r["cpu"] if r["cpu"] > 0 else float("inf")
        nan = float("nan")
        # real time holds when every frame came and no block waited longer than a block
        holds = r["frames_ok"] and s.get("p99_ms", nan) < 1000 * BLOCK_S
        print(f"{n:8d} | {s.get('p50_ms', nan):10.2f} {s.get('p99_ms', nan):6.1f}"
              f" {s.get('max_ms', nan):6.1f}      | {r['client_p50']:10.2f} "
              f"{r['client_p99']:6.1f}      | {100 * r['cpu']:8.0f} % | "
              f"{'yes' if r['frames_ok'] else 'NO'} ({r['frames']}/{r['expected']}) | "
              f"{'yes' if holds else 'NO':>9} | {cap:6.0f}")


async def _audience_level(server: Server, n: int, seconds: float, audio: np.ndarray) -> dict:
    """One audience client of ``n`` characters streaming ``seconds`` in real time."""
    from websockets.asyncio.client import connect

    from kinesics.audio import n_frames_for

    block = int(BLOCK_S * SR)
    sent: dict[int, float] = {}
    lat: list[float] = []
    frames = 0
    async with connect(server.ws, max_size=None, compression=None) as ws:
        await ws.send(json.dumps({"type": "start", "protocol": 1, "mode": "audience",
                                  "characters": n, "sample_rate": SR,
                                  "raw_features": False}))
        heads = [json.loads(await ws.recv()) for _ in range(n)]
        fps = float(heads[0]["fps"])
        size = {h["character"]: h["frame"]["bytes"] for h in heads}

        async def read():
            nonlocal frames
            async for m in ws:
                if isinstance(m, bytes):
                    o, last = 0, -1
                    while o < len(m):
                        last = int.from_bytes(m[o + 4:o + 8], "little")
                        o += size[int.from_bytes(m[o + 34:o + 36], "little")]
                        frames += 1
                    t = sent.pop(last, None)
                    if t is not None:
                        lat.append(time.perf_counter() - t)

        reader = asyncio.create_task(read())
        loop = asyncio.get_running_loop()
        await asyncio.sleep(0.5)
        cpu0, wall0 = server.cpu_s(), time.perf_counter()
        t0 = loop.time()
        fed = 0
        n_blocks = int(seconds / BLOCK_S)
        for k in range(n_blocks):
            delay = t0 + k * BLOCK_S - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            a = (k * block) % (len(audio) - block)
            fed += block
            sent[n_frames_for(fed, SR, fps) - 1] = time.perf_counter()
            await ws.send(audio[a:a + block].tobytes())
        await asyncio.sleep(0.3)
        health = await asyncio.to_thread(server.health, seconds - 3.0)
        cpu = (server.cpu_s() - cpu0) / (time.perf_counter() - wall0)
        await asyncio.sleep(0.5)
        reader.cancel()
    lat_ms = np.asarray(lat[int(3 / BLOCK_S):] or [np.nan]) * 1000
    return {"n": n, "server": health["latency"], "client_p50": float(np.percentile(lat_ms, 50)),
            "client_p99": float(np.percentile(lat_ms, 99)), "cpu": cpu, "frames": frames,
            "expected": n * n_frames_for(fed, SR, fps)}


def audience(server: Server, counts: list[int], seconds: float, audio: np.ndarray) -> None:
    print(f"\n== audience: one voice in real time (100 ms blocks) to N characters, "
          f"{seconds:g} s per run (first 3 s not counted)")
    print("characters | server p50   p99    max (ms) | client p50   p99 (ms) | server CPU | "
          "all frames | real time")
    for n in counts:
        server.idle()
        r = asyncio.run(_audience_level(server, n, seconds, audio))
        s = r["server"]
        nan = float("nan")
        ok = r["frames"] == r["expected"]
        holds = ok and s.get("p99_ms", nan) < 1000 * BLOCK_S
        print(f"{n:10d} | {s.get('p50_ms', nan):10.2f} {s.get('p99_ms', nan):6.1f}"
              f" {s.get('max_ms', nan):6.1f}      | {r['client_p50']:10.2f} "
              f"{r['client_p99']:6.1f}      | {100 * r['cpu']:8.0f} % | "
              f"{'yes' if ok else 'NO'} ({r['frames']}/{r['expected']}) | "
              f"{'yes' if holds else 'NO':>9}")


def compute(model: Path, counts: list[int], seconds: float, audio: np.ndarray) -> None:
    """CPU time per 100 ms block, in this process's thread (``time.thread_time``: the
    shared machine's scheduling does not enter it): an audience of N characters (features
    once, shared inputs once per model, every character's frames encoded into one message)
    against N independent sessions (each its own features), and one session alone."""
    from kinesics.model import ListenerModel
    from kinesics.serve.audience import AudienceStream, Cast
    from kinesics.serve.live import LiveModel, Outbox
    from kinesics.serve.protocol import Start

    x = audio.astype(np.float64) / 32768.0
    block = int(BLOCK_S * SR)
    n_blocks = int(seconds / BLOCK_S)
    live = LiveModel(ListenerModel.load(model), model_path=model, max_sessions=1000)
    cast = Cast([live])

    def run(push, n_blocks=n_blocks) -> np.ndarray:
        out = []
        for k in range(n_blocks):
            a = (k * block) % (len(x) - block)
            t = time.thread_time()
            push(x[a:a + block])
            out.append(time.thread_time() - t)
        return np.asarray(out[int(2 / BLOCK_S):]) * 1000  # the first 2 s: warm-up

    print(f"\n== CPU per 100 ms block (thread time), {seconds:g} s of audio per run")
    print("characters | audience: p50   p99 (ms), per character | N sessions: p50 (ms) | "
          "audience / N sessions")
    for n in counts:
        box = Outbox(0, lambda: None)
        st = Start(mode="audience", sample_rate=SR, format="int16", raw_features=False,
                   characters=n)
        stream = AudienceStream(cast, st, box)
        stream.attach()

        def push_audience(xb, stream=stream, box=box):
            stream.push(xb)
            while not box.queue.empty():
                box.queue.get_nowait()

        aud = run(push_audience)
        stream.close()
        alone = []
        for i in range(min(n, 10)):  # N sessions: timed on up to 10, scaled to N
            ls = live.open_session(Start(sample_rate=SR, raw_features=False, seed=i),
                                   local=True)
            alone.append(ls)

        def push_sessions(xb, alone=alone):
            for ls in alone:
                ls.session.push_audio_block(xb)

        sep = run(push_sessions, min(n_blocks, int(6 / BLOCK_S))) * n / len(alone)
        for ls in alone:
            live.close_session(ls)
        print(f"{n:10d} | {np.median(aud):13.2f} {np.percentile(aud, 99):6.2f}, "
              f"{np.median(aud) / n:6.3f}       | {np.median(sep):18.2f} | "
              f"{np.median(aud) / np.median(sep):8.2f}")


async def _presses(server: Server, n_presses: int, background: int, audio: np.ndarray
                   ) -> dict:
    loop = asyncio.get_running_loop()
    seconds = 3.0 + n_presses * 10.0  # streams until the presses are done
    t0 = loop.time() + 1.0
    done = asyncio.Event()
    main = Client(server.ws, audio, 0.0, seed=99)
    others = [Client(server.ws, audio, BLOCK_S * (i + 0.5) / max(background, 1), seed=i)
              for i in range(background)]
    tasks = [asyncio.create_task(c.run(t0, seconds, done)) for c in [main, *others]]
    await asyncio.sleep(t0 - loop.time() + 3.0)
    ack_ms, values_ms, server_ms, solve_ms = [], [], [], []
    labels = ("good", "bad", "very_bad")
    for k in range(n_presses):
        sent = time.perf_counter()
        await main.ws.send(json.dumps({"type": "press", "label": labels[k % 3], "id": k}))
        got_ack = got_values = None
        pid = None
        while got_values is None:
            t, ev = await asyncio.wait_for(main.events.get(), 10)
            if ev["type"] == "ack" and ev.get("id") == k:
                got_ack, pid = t, ev["press"]
            elif ev["type"] == "values" and pid is not None and pid in ev["presses"]:
                got_values = t
                server_ms.append(ev["press_to_values_ms"][pid])
                solve_ms.append(ev["solve_ms"])
            elif ev["type"] == "error":
                raise SystemExit(f"press failed: {ev}")
        ack_ms.append((got_ack - sent) * 1000)
        values_ms.append((got_values - sent) * 1000)
        await asyncio.sleep(max(0.0, 0.5 - (time.perf_counter() - sent)))
    window = n_presses * 0.5
    health = await asyncio.to_thread(server.health, window)
    done.set()
    await asyncio.gather(*tasks)
    return {"ack": ack_ms, "values": values_ms, "server": server_ms, "solve": solve_ms,
            "blocks": health["latency"]}


def presses(server: Server, label: str, n: int, background: int, audio: np.ndarray) -> None:
    if n <= 0:  # --presses 0: no press runs
        return
    server.idle()
    r = asyncio.run(_presses(server, n, background, audio))

    def q(x):
        a = np.asarray(x)
        return f"median {np.median(a):6.1f}  p90 {np.percentile(a, 90):6.1f}  max {a.max():6.1f}"

    b = r["blocks"]
    print(f"\n== press -> new values, {label}: {n} presses, 1 every 0.5 s, "
          f"{background} other sessions streaming, refinement in a {server.refine}")
    print(f"  press -> ack (log line fsynced)          {q(r['ack'])} ms  (client)")
    print(f"  press -> values in every session         {q(r['server'])} ms  (server)")
    print(f"  press -> values event at the client      {q(r['values'])} ms  (client)")
    print(f"  refinement solve (warm start)            {q(r['solve'])} ms")
    print(f"  block latency meanwhile (all sessions)   p50 {b.get('p50_ms', float('nan')):.2f} "
          f"ms, p99 {b.get('p99_ms', float('nan')):.2f} ms, max {b.get('max_ms', float('nan')):.1f}"
          f" ms over {b['blocks']} blocks")


async def _soak(server: Server, minutes: float, audio: np.ndarray) -> dict:
    """One client streams ``minutes`` of audio as fast as the server takes it (at most 20
    blocks ahead of the frames received, so that the client's own reading keeps up)."""
    from websockets.asyncio.client import connect

    from kinesics.audio import n_frames_for

    block = int(BLOCK_S * SR)
    n_blocks = int(minutes * 60 / BLOCK_S)
    marks = []
    frames = 0
    async with connect(server.ws, max_size=None, compression=None) as ws:
        await ws.send(json.dumps({"type": "start", "protocol": 1, "sample_rate": SR}))
        fps = float(json.loads(await ws.recv())["fps"])

        async def read():
            nonlocal frames
            async for m in ws:
                if isinstance(m, bytes):
                    frames += 1

        reader = asyncio.create_task(read())
        t0 = time.perf_counter()
        for k in range(n_blocks):
            while frames < n_frames_for(max(0, k - 20) * block, SR, fps):
                await asyncio.sleep(0.001)
            a = (k * block) % (len(audio) - block)
            await ws.send(audio[a:a + block].tobytes())
            if k % int(60 / BLOCK_S) == 0:
                marks.append((k * BLOCK_S / 60, server.rss_mb()))
                await asyncio.sleep(0)
        wall = time.perf_counter() - t0
        await asyncio.sleep(1.0)
        marks.append((n_blocks * BLOCK_S / 60, server.rss_mb()))
        reader.cancel()
    return {"marks": marks, "wall": wall, "frames": frames}


def soak(server: Server, minutes: float, audio: np.ndarray) -> None:
    server.idle()
    r = asyncio.run(_soak(server, minutes, audio))
    m = r["marks"]
    first = next((mb for t, mb in m if t >= 2), m[0][1])
    print(f"\n== soak: one session, {minutes:g} min of audio as fast as it goes "
          f"({minutes * 60 / r['wall']:.0f}x real time, {r['frames']} frames)")
    print(f"  server RSS: {m[0][1]:.0f} MB at the start, {first:.0f} MB after 2 min of audio, "
          f"{m[-1][1]:.0f} MB at the end: {m[-1][1] - first:+.1f} MB from minute 2 to "
          f"{minutes:g}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, nargs="+", default=[1, 10, 50, 200])
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--presses", type=int, default=20)
    ap.add_argument("--audience", type=int, nargs="*", default=[1, 30, 100],
                    help="characters of one audience stream (each count is timed; none: skip)")
    ap.add_argument("--model", default=None, metavar="MODEL",
                    help="serve this model instead of training the paper-scale one")
    ap.add_argument("--only-audience", action="store_true",
                    help="time only the audience (no session, press or soak runs)")
    ap.add_argument("--background", type=int, default=50,
                    help="sessions streaming while the presses are timed")
    ap.add_argument("--soak-minutes", type=float, default=20.0,
                    help="minutes of audio for the memory soak (0: none)")
    ap.add_argument("--workers", type=int, nargs="+", default=[0, 1, 2],
                    help="session worker processes (each setting is timed)")
    ap.add_argument("--frame-messages", nargs="+", default=["each"], choices=("each", "block"),
                    help="the clients' frame_messages option (each setting is timed)")
    ap.add_argument("--refine", nargs="+", default=["process", "thread"],
                    choices=("process", "thread"), help="where refinement runs (each is timed)")
    ap.add_argument("--full", action="store_true", help="also the 20-clip ReActIdle model")
    ap.add_argument("--full-model", default=None, metavar="MODEL",
                    help="with --full: use this model of the 20 clips instead of building it")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="bench_serve."))
    audio = speech()
    print(f"machine: {os.cpu_count()} cores; load average {os.getloadavg()[0]:.2f}")
    model = Path(args.model) if args.model else paper_model(tmp)
    if args.audience:
        compute(model, args.audience, args.seconds, audio)
        server = Server(model, tmp, args.refine[0], 0)
        try:
            audience(server, args.audience, args.seconds, audio)
        finally:
            server.stop()
    if args.only_audience:
        return 0
    for workers in args.workers[1:]:
        server = Server(model, tmp, args.refine[0], workers)
        try:
            for per in args.frame_messages:
                latency(server, args.sessions, args.seconds, audio, per)
        finally:
            server.stop()
    server = Server(model, tmp, args.refine[0], args.workers[0])
    try:
        for per in args.frame_messages:
            latency(server, args.sessions, args.seconds, audio, per)
        presses(server, "paper scale (3 x 60 s)", args.presses, args.background, audio)
        if args.soak_minutes > 0:
            soak(server, args.soak_minutes, audio)
    finally:
        server.stop()
    for refine in args.refine[1:]:
        server = Server(model, tmp, refine)
        try:
            presses(server, "paper scale (3 x 60 s)", args.presses, args.background, audio)
        finally:
            server.stop()
    if args.full:
        reactidle = ROOT.parent / "shared" / "data" / "motion" / "reactidle"
        if not reactidle.is_dir() and args.full_model is None:
            print(f"\nskipping --full: shared data not found at {reactidle}")
            return 0
        if args.full_model is not None:
            model = Path(args.full_model)
        else:
            print("\nbuilding the full-corpus model ...")
            model = full_model(tmp)
        for refine in args.refine:
            server = Server(model, tmp, refine)
            try:
                presses(server, "all 20 ReActIdle clips", args.presses, args.background, audio)
                if refine == args.refine[0]:
                    latency(server, [50], args.seconds, audio)
            finally:
                server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
