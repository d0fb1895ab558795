"""Where the server's model is refined: in a thread of the serving process, or in a process of
its own.

The server's model work (``ListenerModel.refine`` / ``undo`` / ``save``) is mostly small numpy
operations, so it holds the GIL for most of a solve (100-250 ms with the current training
defaults at paper scale). In a thread that time is taken from the event loop that serves every
session; in a child process it runs on another core and the loop only waits on a pipe.
``kinesics serve`` uses the process (``--refine process``, the default); tests use the thread.

:class:`ProcessEngine` speaks a small binary protocol over the child's stdin/stdout: each
message is a 4-byte little-endian length and a payload; requests and replies are JSON objects,
and the value tables follow a ``tables`` reply as two raw little-endian float64 payloads. No
pickle crosses the pipe. The child loads the same model file, so both sides hold identical
models; it ignores SIGINT and SIGTERM (the server stops it through the pipe, after the last
save) and exits when the pipe closes.
"""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np

from kinesics.errors import KinesicsError

__all__ = ["LocalEngine", "ModelEngine", "ProcessEngine", "make_engine"]


class ModelEngine:
    """What the server asks of its model."""

    def refine(self, items: list, tol: float | None = None) -> int:
        """Apply feedback items, re-solving to ``tol`` (default the model's); return the
        sweeps used."""
        raise NotImplementedError

    def undo(self, n: int, tol: float | None = None) -> int:
        """Deactivate the last ``n`` active items; return the sweeps used."""
        raise NotImplementedError

    def undo_id(self, ids: list[str], tol: float | None = None) -> int:
        """Deactivate the refinements with these ids; return the sweeps used."""
        raise NotImplementedError

    #: What the latest refine did, per refinement id (:attr:`ListenerModel.reports_`).
    reports: dict = {}

    def save(self, path: str | Path) -> None:
        """Write the model (atomic)."""
        raise NotImplementedError

    def tables(self) -> tuple[np.ndarray, np.ndarray]:
        """Current ``(V*, V0)``, copies."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the engine (idempotent)."""


class LocalEngine(ModelEngine):
    """The model in this process (called from the server's model thread)."""

    def __init__(self, model):
        self.model = model
        model.prepare_refine()

    def refine(self, items, tol=None):
        sweeps = self.model.refine(items, tol=tol)
        self.reports = {r.id: self.model.reports_.get(r.id) for r in self.model.feedback_[
            len(self.model.feedback_) - len(items):]}
        return sweeps

    def undo(self, n, tol=None):
        return self.model.undo(n, tol=tol)

    def undo_id(self, ids, tol=None):
        return self.model.undo_id(ids, tol=tol)

    def save(self, path):
        self.model.save(path)

    def tables(self):
        return self.model.value_.tables()


def _write(fh, payload: bytes) -> None:
    fh.write(struct.pack("<I", len(payload)))
    fh.write(payload)
    fh.flush()


def _read(fh) -> bytes:
    head = fh.read(4)
    if len(head) < 4:
        raise EOFError
    (n,) = struct.unpack("<I", head)
    data = fh.read(n)
    if len(data) < n:
        raise EOFError
    return data


class ProcessEngine(ModelEngine):
    """The model in a child process (see the module notes).

    Parameters
    ----------
    path : str or Path
        The model file (the same one the server compiled its runtime from).
    """

    def __init__(self, path: str | Path):
        self.path = str(path)
        self._lock = threading.Lock()
        self.proc = subprocess.Popen(
            [sys.executable, "-c", "from kinesics.serve.engine import main; main()",
             self.path], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        self._ready = False

    def _call(self, request: dict, n_extra: int = 0) -> tuple[dict, list[bytes]]:
        with self._lock:
            try:
                if not self._ready:
                    hello = json.loads(_read(self.proc.stdout))
                    if not hello.get("ok"):
                        raise KinesicsError(f"the refinement process could not load "
                                            f"{self.path}: {hello.get('error')}")
                    self._ready = True
                _write(self.proc.stdin, json.dumps(request).encode())
                reply = json.loads(_read(self.proc.stdout))
                extra = [_read(self.proc.stdout) for _ in range(n_extra if reply.get("ok")
                                                                else 0)]
            except (EOFError, BrokenPipeError, OSError, ValueError) as exc:
                raise KinesicsError(f"the refinement process stopped ({exc!r}, exit code "
                                    f"{self.proc.poll()})") from None
        if not reply.get("ok"):
            raise KinesicsError(str(reply.get("error")))
        return reply, extra

    def refine(self, items, tol=None):
        reply, _ = self._call({"op": "refine", "tol": tol,
                               "items": [_item_json(f) for f in items]})
        self.reports = dict(reply.get("reports", {}))
        return int(reply["sweeps"])

    def undo(self, n, tol=None):
        return int(self._call({"op": "undo", "n": int(n), "tol": tol})[0]["sweeps"])

    def undo_id(self, ids, tol=None):
        return int(self._call({"op": "undo_id", "ids": [str(x) for x in ids],
                               "tol": tol})[0]["sweeps"])

    def save(self, path):
        self._call({"op": "save", "path": str(path)})

    def tables(self):
        reply, (v, v0) = self._call({"op": "tables"}, n_extra=2)
        shape = tuple(reply["shape"])
        return (np.frombuffer(v, dtype="<f8").reshape(shape).copy(),
                np.frombuffer(v0, dtype="<f8").reshape(shape).copy())

    def close(self):
        if self.proc.poll() is None:
            try:
                with self._lock:
                    _write(self.proc.stdin, b'{"op": "stop"}')
                    self.proc.stdin.close()
                self.proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired, ValueError):
                self.proc.kill()
                self.proc.wait()


def _item_json(item) -> Any:
    """A refinement item for the pipe: a Refinement as its dict (with id, time, source), a
    Feedback or tuple as a list."""
    if hasattr(item, "frames"):
        return {**item.to_dict(), "id": item.id, "time": item.time, "source": item.source}
    if hasattr(item, "edge"):
        return [int(item.edge), int(item.combination), str(item.label), str(item.scope)]
    return list(item)


def _item_from_json(x) -> Any:
    from kinesics.model import Refinement

    if isinstance(x, dict):
        d = dict(x)
        extra = {k: d.pop(k) for k in ("id", "time", "source") if k in d}
        return Refinement.from_dict(d, **extra)
    return tuple(x)


def make_engine(kind: str, model, path: str | Path | None) -> ModelEngine:
    """``"thread"``: :class:`LocalEngine` on ``model``; ``"process"``: :class:`ProcessEngine`
    on the file ``path``."""
    if kind == "thread":
        return LocalEngine(model)
    if kind == "process":
        if path is None:
            raise KinesicsError("refinement in a process needs the model's file")
        return ProcessEngine(path)
    raise KinesicsError(f"refine engine must be 'thread' or 'process', got {kind!r}")


def main() -> None:  # pragma: no cover - runs in the child (tested through ProcessEngine)
    """The child: load the model, answer requests until 'stop' or the pipe closes."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # nothing else may write to the pipe
    try:
        from kinesics.model import ListenerModel

        model = ListenerModel.load(sys.argv[1])
        model.prepare_refine()
    except Exception as exc:  # noqa: BLE001 - reported to the parent
        _write(out, json.dumps({"ok": False, "error": str(exc)}).encode())
        return
    _write(out, b'{"ok": true}')
    while True:
        try:
            req = json.loads(_read(inp))
        except EOFError:
            return
        op = req.get("op")
        extra: list[bytes] = []
        try:
            reply: dict[str, Any] = {"ok": True}
            if op == "refine":
                n0 = len(model.feedback_)
                reply["sweeps"] = model.refine([_item_from_json(x) for x in req["items"]],
                                               tol=req.get("tol"))
                reply["reports"] = {r.id: model.reports_.get(r.id)
                                    for r in model.feedback_[n0:]}
            elif op == "undo":
                reply["sweeps"] = model.undo(int(req["n"]), tol=req.get("tol"))
            elif op == "undo_id":
                reply["sweeps"] = model.undo_id(list(req["ids"]), tol=req.get("tol"))
            elif op == "save":
                model.save(req["path"])
            elif op == "tables":
                v, v0 = model.value_.tables()
                reply["shape"] = list(v.shape)
                extra = [np.ascontiguousarray(v, dtype="<f8").tobytes(),
                         np.ascontiguousarray(v0, dtype="<f8").tobytes()]
            elif op == "stop":
                return
            else:
                raise KinesicsError(f"unknown request {op!r}")
        except Exception as exc:  # noqa: BLE001 - reported to the parent
            reply, extra = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}, []
        _write(out, json.dumps(reply).encode())
        for e in extra:
            _write(out, e)
        os.sched_yield()
