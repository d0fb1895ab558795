"""A VMC receiver for the tests: a python-osc UDP server on loopback."""

from __future__ import annotations

import socket
import threading
import time


class Receiver:
    """A VMC receiver: a python-osc UDP server on loopback recording every message."""

    def __init__(self):
        from pythonosc.dispatcher import Dispatcher
        from pythonosc.osc_server import BlockingOSCUDPServer

        self.messages: list[tuple[float, str, tuple]] = []
        self.lock = threading.Lock()
        d = Dispatcher()
        d.set_default_handler(self._got)
        self.server = BlockingOSCUDPServer(("127.0.0.1", 0), d)
        self.server.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def _got(self, address, *args):
        with self.lock:
            self.messages.append((time.monotonic(), address, args))

    def close(self):
        self.server.shutdown()
        self.server.server_close()

    def of(self, address):
        with self.lock:
            return [(t, a) for t, ad, a in self.messages if ad == address]
