"""Who may drive a server: the Origin check, the per-run token, and the Host check.

Browsers let any web page open a WebSocket to ``ws://127.0.0.1:PORT`` (the same-origin policy
does not cover WebSockets), so the server decides for itself, before the upgrade, whether a
connection comes from its own page or from the user's own clients (docs/protocol.md,
"Security"):

* **Origin** (``/ws``): a browser always sends one. It must be the server's own (the scheme and
  ``host:port`` the request was sent to, i.e. its page) or one listed with ``--allow-origin``.
  A client without an Origin header (a native client, :mod:`kinesics.serve.protocol`'s
  reference client) is not a browser page; it is admitted from a loopback address, and from
  anywhere else only with the token.
* **Token**: when the server listens beyond loopback (or ``--token`` is given), every page load
  (``/``) and every ``/ws`` connection must carry the per-run secret (``?token=...``, or an
  ``Authorization: Bearer ...`` header), compared in constant time. ``/healthz`` answers
  without it (status, counts and latency only) and so do the page's static files (the
  vendored three.js and the page's own scripts; nothing of the model or the user's).
* **Host** (loopback without a token): the request's Host header must name loopback
  (``localhost``, ``127.x.x.x``, ``[::1]``), so that a page whose domain is re-pointed at
  127.0.0.1 (DNS rebinding) is refused even though its Origin then matches its Host.

Everything here is a pure function of the request's scope except :class:`Guard`, the ASGI
middleware that applies it; refused HTTP requests get 403, refused WebSocket upgrades are
closed before they are accepted, which the server answers with HTTP 403.
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets
from collections.abc import Iterable
from dataclasses import dataclass, field
from urllib.parse import parse_qs, urlsplit

from kinesics.errors import KinesicsError

__all__ = ["Guard", "Policy", "is_loopback_host", "new_token", "normalize_origin"]

#: Paths that need no token: health (no paths, no presses) and the page's public assets.
OPEN_PATHS = ("/healthz",)
OPEN_PREFIXES = ("/static/",)


def new_token() -> str:
    """A fresh per-run secret (32 random bytes, URL-safe)."""
    return secrets.token_urlsafe(32)


def is_loopback_host(host: str) -> bool:
    """Whether a host name or address (as given to ``--host`` or found in a Host header,
    without the port) names this machine's loopback only."""
    h = host.strip().lower().strip("[]")
    if h == "localhost" or h.endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def normalize_origin(origin: str) -> str:
    """``scheme://host[:port]`` in lower case, with the scheme's default port left out;
    refuses anything that is not an http(s) origin."""
    text = origin.strip()
    parts = urlsplit(text)
    if parts.scheme not in ("http", "https") or not parts.hostname or parts.path not in ("", "/") \
            or parts.query or parts.fragment or parts.username or parts.password:
        raise KinesicsError(f"--allow-origin {origin!r}: expected an origin such as "
                            "http://localhost:3000 (scheme, host and optional port, no path)")
    try:
        port = parts.port
    except ValueError:
        raise KinesicsError(f"--allow-origin {origin!r}: the port is not a number") from None
    default = {"http": 80, "https": 443}[parts.scheme]
    host = parts.hostname if ":" not in parts.hostname else f"[{parts.hostname}]"
    return f"{parts.scheme}://{host}" + ("" if port in (None, default) else f":{port}")


def _split_host(value: str) -> str:
    """The host part of a Host header value (``name:port``, ``[v6]:port``)."""
    v = value.strip()
    if v.startswith("["):
        return v[1:v.find("]")] if "]" in v else v
    return v.rsplit(":", 1)[0] if v.count(":") == 1 else v


@dataclass(frozen=True)
class Policy:
    """What a server admits (see the module notes).

    Parameters
    ----------
    bind_host : str
        The address the server listens on.
    allow_origins : iterable of str
        Extra origins whose pages may open ``/ws`` (``--allow-origin``).
    token : str or None
        The per-run secret; required when not None.
    """

    bind_host: str = "127.0.0.1"
    allow_origins: frozenset[str] = field(default_factory=frozenset)
    token: str | None = None

    @classmethod
    def make(cls, bind_host: str, allow_origins: Iterable[str] = (),
             token: str | None = None) -> Policy:
        """The policy of a server bound to ``bind_host``: a token is made when it listens
        beyond loopback and none is given."""
        if token is not None and len(token) < 16:
            raise KinesicsError("--token must be at least 16 characters (it is the only thing "
                                "between the network and the model)")
        if token is None and not is_loopback_host(bind_host):
            token = new_token()
        return cls(bind_host, frozenset(normalize_origin(o) for o in allow_origins), token)

    @property
    def loopback(self) -> bool:
        return is_loopback_host(self.bind_host)

    def token_ok(self, given: str | None) -> bool:
        if self.token is None:
            return True
        return given is not None and hmac.compare_digest(given.encode("utf-8", "replace"),
                                                         self.token.encode("utf-8"))

    def check(self, kind: str, path: str, headers: dict[str, str], query: str,
              client_host: str | None, scheme: str = "http") -> str | None:
        """Why a request is refused, or None when it is admitted.

        Parameters
        ----------
        kind : {"http", "websocket"}
        path : str
        headers : dict
            Lower-case header names to values.
        query : str
            The raw query string.
        client_host : str or None
            The peer's address.
        scheme : str
            ``http`` or ``https`` (``ws``/``wss`` count as these).
        """
        public = path in OPEN_PATHS or path.startswith(OPEN_PREFIXES)
        host = headers.get("host", "")
        if self.token is None and not is_loopback_host(_split_host(host) or "localhost"):
            return (f"Host {host!r} is not this machine's loopback name (a page re-pointed at "
                    "127.0.0.1?); open the server as http://127.0.0.1:PORT or "
                    "http://localhost:PORT")
        given = parse_qs(query).get("token", [None])[-1]
        auth = headers.get("authorization", "")
        if given is None and auth.lower().startswith("bearer "):
            given = auth[7:].strip()
        has_token = self.token is not None and self.token_ok(given)
        if kind == "http":
            if public or self.token_ok(given):
                return None
            return "this server needs its token: open the URL it printed (?token=...)"
        # a WebSocket: the origin first (a foreign page is refused even with a stolen link)
        origin = headers.get("origin")
        if origin is not None:
            try:
                o = normalize_origin(origin)
            except KinesicsError:
                return f"Origin {origin!r} is not allowed"
            web = "https" if scheme in ("https", "wss") else "http"
            try:  # the page this request was sent to (a Host that is no origin: none)
                own = normalize_origin(f"{web}://{host}") if host else None
            except KinesicsError:
                own = None
            if o != own and o not in self.allow_origins:
                return (f"Origin {origin!r} is not allowed (only this server's own page, or "
                        "an origin given with --allow-origin)")
        elif not (client_host is not None and is_loopback_host(client_host)) and not has_token:
            return "a client without an Origin header must connect from loopback or give " \
                   "the token"
        if not self.token_ok(given):
            return "this server needs its token (?token=... on /ws)"
        return None


class Guard:
    """ASGI middleware: applies a :class:`Policy` before the application sees a request."""

    def __init__(self, app, policy: Policy):
        self.app = app
        self.policy = policy
        self.refused = 0

    async def __call__(self, scope, receive, send):
        kind = scope.get("type")
        if kind not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1")
                   for k, v in scope.get("headers", [])}
        client = scope.get("client")
        why = self.policy.check(kind, scope.get("path", "/"), headers,
                                scope.get("query_string", b"").decode("latin-1"),
                                client[0] if client else None, scope.get("scheme", "http"))
        if why is None:
            return await self.app(scope, receive, send)
        self.refused += 1
        if kind == "websocket":
            await receive()  # websocket.connect
            await send({"type": "websocket.close", "code": 1008, "reason": why[:120]})
            return
        body = (why + "\n").encode("utf-8")
        await send({"type": "http.response.start", "status": 403,
                    "headers": [(b"content-type", b"text/plain; charset=utf-8"),
                                (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})
