"""Listener sessions in worker processes (``kinesics serve --workers N``).

Praat holds the GIL, so one process runs one session's feature extraction at a time: one
process serves as many sessions as one core computes (measured in ``benchmarks/
bench_serve.py``: the session's own work is about three quarters of the server's CPU per
session). With ``--workers N`` the event loop keeps every WebSocket, the feedback and the VMC
output, and each session's :class:`~kinesics.runtime.ListenerSession` lives in one of N child
processes (the one with the fewest sessions when it opens), each with its own copy of the
runtime model. The loop sends a block's samples to the session's worker and gets its frames
back; value swaps after a refinement go to every worker.

Pipe protocol (the child's stdin/stdout, no pickle): a message is a JSON header and then raw
little-endian payloads, each part after its 4-byte little-endian length; a reply also has its
whole length in front, so the loop reads it in one go (one read, not two per part: a tenth of
the loop's time at 100 sessions went to those small reads). A worker answers requests in
order, so the parent matches replies to requests by order alone. Requests of one session
are issued one after another (the next block only after the frames of the previous one), and
a value swap written before a block's request applies from that block's first decision on,
as :meth:`~kinesics.runtime.ListenerSession.swap_values` does in process.
"""

from __future__ import annotations

import asyncio
import json
import signal
import struct
import sys
from collections import deque

import numpy as np

from kinesics.errors import KinesicsError
from kinesics.runtime import Decision, FrameBlock

__all__ = ["RemoteSession", "WorkerPool"]

_LEN = struct.Struct("<I")
#: Block arrays sent back, in order, with their dtype (features and gestures may be absent).
_ARRAYS = (("translations", "<f8"), ("rotations", "<f8"), ("edge", "<i8"), ("node", "<i8"),
           ("kind", "i1"), ("combination", "<i8"), ("decision", "?"), ("features", "<f8"),
           ("gesture", "<i8"))


def _pack(header: dict, payloads: list[bytes] = ()) -> bytes:
    head = json.dumps(header, separators=(",", ":")).encode()
    parts = [_LEN.pack(len(head)), head]
    for p in payloads:
        parts += [_LEN.pack(len(p)), p]
    return b"".join(parts)


def _unpack(message: bytes) -> tuple[dict, list[memoryview]]:
    """Inverse of :func:`_pack` (the payloads as views of ``message``)."""
    view = memoryview(message)
    parts, i = [], 0
    while i < len(view):
        (n,) = _LEN.unpack_from(view, i)
        parts.append(view[i + 4:i + 4 + n])
        i += 4 + n
    return json.loads(bytes(parts[0])), parts[1:]


class _Worker:
    """One child process and the FIFO of its pending replies."""

    def __init__(self, index: int):
        self.index = index
        self.proc: asyncio.subprocess.Process | None = None
        self.pending: deque[tuple[asyncio.Future, int]] = deque()  # future, payloads expected
        self.sessions: set[str] = set()
        self.reader: asyncio.Task | None = None
        self.error: str | None = None
        self._tables: deque[tuple[np.ndarray, str]] = deque(maxlen=4)  # sent value tables
        self._n_tables = 0

    def table_key(self, values: np.ndarray) -> str:
        """The worker's name of a value table, sending the table the first time (once per
        worker, not once per session)."""
        for arr, key in self._tables:
            if arr is values:
                return key
        v = np.ascontiguousarray(values, dtype="<f8")
        if not np.all(np.isfinite(v)):
            raise KinesicsError("new values must be finite")
        self._n_tables += 1
        key = f"t{self._n_tables}"
        self.send({"op": "table", "key": key, "shape": list(v.shape)}, [v.tobytes()],
                   reply=False)
        self._tables.append((values, key))
        return key

    async def start(self, model_path: str) -> None:
        self.proc = await asyncio.create_subprocess_exec(
            sys.executable, "-c", "from kinesics.serve.workers import main; main()",
            str(model_path), stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
            limit=1 << 26)
        hello, _ = _unpack(await self._read())
        if not hello.get("ok"):
            raise KinesicsError(f"session worker {self.index} could not load "
                                f"{model_path}: {hello.get('error')}")
        self.reader = asyncio.create_task(self._read_loop(), name=f"kinesics-worker{self.index}")

    async def _read(self) -> bytes:
        """One reply: its header and payloads in one read (:func:`_send`)."""
        (n,) = _LEN.unpack(await self.proc.stdout.readexactly(4))
        return await self.proc.stdout.readexactly(n)

    async def _read_loop(self) -> None:
        try:
            while True:
                head, payloads = _unpack(await self._read())
                fut, _ = self.pending.popleft()
                if not fut.done():
                    fut.set_result((head, payloads))
        except (asyncio.IncompleteReadError, ConnectionError, IndexError, ValueError) as exc:
            self.error = f"session worker {self.index} stopped ({exc!r})"
            while self.pending:
                fut, _ = self.pending.popleft()
                if not fut.done():
                    fut.set_exception(KinesicsError(self.error))

    def send(self, header: dict, payloads: list[bytes] = (), reply: bool = True
             ) -> asyncio.Future | None:
        """Write a request now (in call order); the future of its reply when ``reply``."""
        if self.error is not None or self.proc is None or self.proc.stdin.is_closing():
            raise KinesicsError(self.error or f"session worker {self.index} is not running")
        header = {**header, "reply": reply}
        self.proc.stdin.write(_pack(header, payloads))
        if not reply:
            return None
        fut = asyncio.get_running_loop().create_future()
        self.pending.append((fut, 0))
        return fut

    async def stop(self) -> None:
        if self.proc is None:
            return
        if self.proc.returncode is None:
            try:
                self.proc.stdin.write(_pack({"op": "stop", "reply": False}))
                self.proc.stdin.close()
                await asyncio.wait_for(self.proc.wait(), 10)
            except (OSError, TimeoutError, ConnectionError):
                self.proc.kill()
                await self.proc.wait()
        if self.reader is not None:
            self.reader.cancel()


class WorkerPool:
    """N session worker processes (see the module notes)."""

    def __init__(self, model_path: str, n: int):
        if n < 1:
            raise KinesicsError(f"--workers must be at least 1, got {n}")
        self.model_path = str(model_path)
        self.workers = [_Worker(i) for i in range(n)]

    async def start(self) -> None:
        """Start every worker and wait until each has loaded the model."""
        await asyncio.gather(*(w.start(self.model_path) for w in self.workers))

    async def stop(self) -> None:
        await asyncio.gather(*(w.stop() for w in self.workers))

    def open(self, sid: str, start, keep_decisions: int) -> RemoteSession:
        """A session on the least busy worker."""
        w = min(self.workers, key=lambda w: (len(w.sessions), w.index))
        w.send({"op": "open", "sid": sid, "policy": start.policy, "seed": start.seed,
                "sample_rate": start.sample_rate, "channel": start.channel,
                "keep": keep_decisions, "features": start.raw_features}, reply=False)
        w.sessions.add(sid)
        return RemoteSession(w, sid, start.policy, keep_decisions)


class RemoteSession:
    """The parent's handle of a session living in a worker: the part of
    :class:`~kinesics.runtime.ListenerSession` the server uses, with :meth:`push_audio_block`
    a coroutine."""

    def __init__(self, worker: _Worker, sid: str, policy: str, keep: int):
        self.worker = worker
        self.sid = sid
        self.policy_name = policy
        self._decisions: deque[Decision] = deque(maxlen=max(1, keep))
        self.fps = None

    @property
    def decisions(self) -> list[Decision]:
        return list(self._decisions)

    def swap_values(self, values: np.ndarray) -> None:
        key = self.worker.table_key(values)
        self.worker.send({"op": "swap", "sid": self.sid, "table": key}, reply=False)

    async def push_audio_block(self, samples: np.ndarray) -> FrameBlock:
        x = np.ascontiguousarray(samples, dtype="<f8")
        if x.ndim == 1:
            x = x[:, None]
        fut = self.worker.send({"op": "push", "sid": self.sid, "shape": list(x.shape)},
                               [x.tobytes()])
        head, payloads = await fut
        if "error" in head:
            raise KinesicsError(head["error"])
        n, J, D = head["n"], head["joints"], head["features"]
        shapes = {"translations": (n, J, 3), "rotations": (n, J, 4), "features": (n, D)}
        arrays = {}
        it = iter(payloads)
        for name, dt in _ARRAYS:
            if name == "features" and D < 0 or name == "gesture" and not head["gesture"]:
                arrays[name] = None
                continue
            arrays[name] = np.frombuffer(next(it), dtype=dt).reshape(shapes.get(name, (n,)))
        for d in head["decisions"]:
            self._decisions.append(Decision(int(d[0]), int(d[1]), int(d[2]), int(d[3]),
                                            float(d[4])))
        return FrameBlock(head["start"], head["fps"], arrays["translations"],
                          arrays["rotations"], arrays["edge"], arrays["node"], arrays["kind"],
                          arrays["combination"], arrays["decision"], arrays["features"],
                          arrays["gesture"])

    def close(self) -> None:
        w = self.worker
        w.sessions.discard(self.sid)
        try:
            w.send({"op": "close", "sid": self.sid}, reply=False)
        except KinesicsError:
            pass


# ---------------------------------------------------------------------- the child
def _read_exact(fh, n: int) -> bytes:
    data = fh.read(n)
    if len(data) < n:
        raise EOFError
    return data


def _recv(fh) -> bytes:
    (n,) = _LEN.unpack(_read_exact(fh, 4))
    return _read_exact(fh, n)


def _send(out, header: dict, payloads: list[bytes] = ()) -> None:
    """A reply to the parent, as one length-prefixed message (read in one go)."""
    message = _pack(header, payloads)
    out.write(_LEN.pack(len(message)))
    out.write(message)


def freeze_heap() -> None:
    """Collect, then move every object left into the collector's permanent generation.

    The start-up of a server or a session worker makes tens of thousands of objects that live
    as long as it does (the models, the web framework, Praat's bindings); without this, every
    full collection walks them all again (about 10-20 ms, a stall of every session's block
    that lands in the p99).
    """
    import gc

    gc.collect()
    gc.freeze()


def main() -> None:  # pragma: no cover - runs in the child (tested through WorkerPool)
    """A session worker: load the model, then serve open/push/swap/close requests."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr
    try:
        from kinesics.model import load_runtime
        from kinesics.runtime import ListenerSession

        rt = load_runtime(sys.argv[1])
    except Exception as exc:  # noqa: BLE001 - reported to the parent
        _send(out, {"ok": False, "error": str(exc)})
        out.flush()
        return
    freeze_heap()  # the model lives as long as the worker: later collections skip it
    _send(out, {"ok": True})
    out.flush()
    sessions: dict[str, ListenerSession] = {}
    no_features: set[str] = set()  # sessions whose client takes no raw features
    tables: dict[str, np.ndarray] = {}
    while True:
        try:
            head = json.loads(_recv(inp))
            op = head.get("op")
            if op == "stop":
                return
            body = _recv(inp) if op in ("push", "table") else b""
        except EOFError:
            return
        sid = head.get("sid")
        try:
            if op == "open":
                sessions[sid] = ListenerSession(rt, head["policy"], int(head["seed"]),
                                                sample_rate=float(head["sample_rate"]),
                                                channel=head["channel"],
                                                keep_decisions=int(head["keep"]),
                                                raw_features=bool(head.get("features", True)))
                if not head.get("features", True):
                    no_features.add(sid)
            elif op == "close":
                sessions.pop(sid, None)
                no_features.discard(sid)
            elif op == "table":
                tables[head["key"]] = np.frombuffer(body, dtype="<f8").reshape(head["shape"])
                while len(tables) > 4:
                    tables.pop(next(iter(tables)))
            elif op == "swap":
                if sid in sessions:
                    sessions[sid].swap_values(tables[head["table"]])
            elif op == "push":
                s = sessions[sid]
                x = np.frombuffer(body, dtype="<f8").reshape(head["shape"])
                before = s.n_decisions
                b = s.push_audio_block(x)
                new = s.n_decisions - before
                dec = [[d.frame, d.node, d.edge, d.combination, d.probability]
                       for d in (s.decisions[-new:] if new else [])]
                pay = [np.ascontiguousarray(b.translations, "<f8").tobytes(),
                       np.ascontiguousarray(b.rotations, "<f8").tobytes(),
                       np.ascontiguousarray(b.edge, "<i8").tobytes(),
                       np.ascontiguousarray(b.node, "<i8").tobytes(),
                       np.ascontiguousarray(b.kind, "i1").tobytes(),
                       np.ascontiguousarray(b.combination, "<i8").tobytes(),
                       np.ascontiguousarray(b.decision, "?").tobytes()]
                feats = None if sid in no_features else b.features
                D = -1 if feats is None else int(feats.shape[1])
                if feats is not None:
                    pay.append(np.ascontiguousarray(feats, "<f8").tobytes())
                if b.gesture is not None:
                    pay.append(np.ascontiguousarray(b.gesture, "<i8").tobytes())
                _send(out, {"start": b.start, "fps": b.fps, "n": len(b),
                            "joints": int(b.rotations.shape[1]) if len(b) else
                            rt.skeleton.n_joints, "features": D,
                            "gesture": b.gesture is not None, "decisions": dec}, pay)
            else:
                raise KinesicsError(f"unknown request {op!r}")
        except Exception as exc:  # noqa: BLE001 - reported to the parent
            if head.get("reply", True):
                _send(out, {"error": f"{type(exc).__name__}: {exc}"})
        out.flush()
