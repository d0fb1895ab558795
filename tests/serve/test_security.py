"""Who may drive a server: the Origin check before the upgrade, the token beyond loopback, the
Host check against DNS rebinding; the rules alone and on the real server over loopback."""

from __future__ import annotations

import json
import subprocess
import urllib.error
import urllib.request

import pytest

from kinesics.errors import KinesicsError
from kinesics.serve.security import Policy, is_loopback_host, normalize_origin
from tests.serve.conftest import start_server

H = {"host": "127.0.0.1:8000"}


def _ws(policy, headers, client="127.0.0.1", query=""):
    return policy.check("websocket", "/ws", headers, query, client)


def test_foreign_origins_are_refused_and_the_own_page_and_listed_ones_admitted():
    p = Policy.make("127.0.0.1")
    assert p.token is None
    assert "not allowed" in _ws(p, {**H, "origin": "https://evil.example.com"})
    assert "not allowed" in _ws(p, {**H, "origin": "null"})
    assert "not allowed" in _ws(p, {**H, "origin": "http://127.0.0.1:9000"})  # another port
    assert _ws(p, {**H, "origin": "http://127.0.0.1:8000"}) is None
    assert _ws(p, {"host": "localhost:8000", "origin": "http://LOCALHOST:8000"}) is None
    q = Policy.make("127.0.0.1", ["http://localhost:3000/"])
    assert _ws(q, {**H, "origin": "http://localhost:3000"}) is None
    assert _ws(q, {**H, "origin": "http://localhost:3001"}) is not None


def test_a_client_without_origin_is_admitted_from_loopback_only():
    p = Policy.make("127.0.0.1")
    assert _ws(p, H) is None
    assert "loopback" in _ws(p, H, client="192.0.2.7")
    t = Policy.make("0.0.0.0", token="s" * 20)
    assert "loopback or give the token" in _ws(t, H, client="192.0.2.7")
    assert _ws(t, H, client="192.0.2.7", query="token=" + "s" * 20) is None


def test_beyond_loopback_a_token_is_made_and_needed_for_the_page_and_ws_not_healthz():
    p = Policy.make("0.0.0.0")
    assert p.token and len(p.token) >= 40
    other = Policy.make("0.0.0.0")
    assert other.token != p.token  # per run
    own = {"host": "10.1.2.3:8000", "origin": "http://10.1.2.3:8000"}
    assert "token" in p.check("http", "/", own, "", "10.9.9.9")
    assert "token" in _ws(p, own, client="10.9.9.9")
    assert "token" in _ws(p, own, client="10.9.9.9", query="token=" + p.token[:-1] + "x")
    assert _ws(p, own, client="10.9.9.9", query="token=" + p.token) is None
    assert p.check("http", "/", own, "token=" + p.token, "10.9.9.9") is None
    assert p.check("http", "/", {**own, "authorization": "Bearer " + p.token}, "",
                   "10.9.9.9") is None
    assert p.check("http", "/healthz", own, "", "10.9.9.9") is None
    assert p.check("http", "/static/app.js", own, "", "10.9.9.9") is None
    # a foreign page is refused even when it has the token
    assert "not allowed" in _ws(p, {**own, "origin": "https://evil.example.com"},
                                query="token=" + p.token)


def test_a_loopback_server_refuses_other_host_names_dns_rebinding():
    p = Policy.make("127.0.0.1")
    rebound = {"host": "evil.example.com:8000", "origin": "http://evil.example.com:8000"}
    assert "Host" in _ws(p, rebound)
    assert "Host" in p.check("http", "/", rebound, "", "127.0.0.1")
    assert p.check("http", "/", {"host": "[::1]:8000"}, "", "::1") is None


def test_option_values_are_checked():
    assert normalize_origin("HTTP://Example.com:80") == "http://example.com"
    assert normalize_origin("https://[::1]:8443") == "https://[::1]:8443"
    for bad in ("example.com", "http://a.b/path", "ftp://x", "http://a:b"):
        with pytest.raises(KinesicsError, match="--allow-origin"):
            normalize_origin(bad)
    with pytest.raises(KinesicsError, match="at least 16"):
        Policy.make("0.0.0.0", token="short")
    assert is_loopback_host("127.0.0.2") and is_loopback_host("[::1]")
    assert not is_loopback_host("0.0.0.0") and not is_loopback_host("example.com")


# ---------------------------------------------------------------------- the real server
pytest.importorskip("uvicorn")
websockets_sync = pytest.importorskip("websockets.sync.client")


def _serve(model, d, *extra):
    proc, url, _ = start_server(model, d, *extra)
    return proc, url


def _stop(proc):
    proc.terminate()
    try:
        proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise


def _connect(url, origin=None, token=None):
    base = url.split("/?")[0].replace("http://", "ws://") + "/ws"
    return websockets_sync.connect(base + (f"?token={token}" if token else ""),
                                   open_timeout=10, origin=origin)


def _press(ws):
    ws.send(json.dumps({"type": "start", "protocol": 1, "sample_rate": 16000}))
    while True:
        m = ws.recv(timeout=20)
        if isinstance(m, str) and json.loads(m)["type"] == "header":
            return


def _status(url):
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.status
    except urllib.error.HTTPError as exc:
        return exc.code


def test_the_real_server_refuses_a_foreign_origin_before_the_upgrade(interest_model, tmp_path):
    from websockets.exceptions import InvalidStatus

    proc, url = _serve(interest_model[1], tmp_path, "--allow-origin", "http://localhost:3000")
    try:
        port = url.rsplit(":", 1)[1]
        with pytest.raises(InvalidStatus) as err:
            _connect(url, origin="https://evil.example.com")
        assert err.value.response.status_code == 403
        with _connect(url, origin=f"http://127.0.0.1:{port}") as ws:  # the server's own page
            _press(ws)
        with _connect(url, origin="http://localhost:3000") as ws:  # --allow-origin
            _press(ws)
        with _connect(url) as ws:  # a native client on loopback
            _press(ws)
        log = (tmp_path / "feedback.jsonl").read_text()
        assert "evil" not in log
    finally:
        _stop(proc)


def test_beyond_loopback_the_token_is_printed_and_required(interest_model, tmp_path):
    from websockets.exceptions import InvalidStatus

    proc, url = _serve(interest_model[1], tmp_path, "--host", "0.0.0.0")
    try:
        assert "/?token=" in url
        base, token = url.split("/?token=")
        assert len(token) >= 40
        assert _status(base + "/") == 403
        assert _status(url) == 200
        assert _status(base + "/healthz") == 200
        with urllib.request.urlopen(base + "/healthz", timeout=10) as r:
            health = r.read().decode()
        assert token not in health and str(tmp_path) not in health
        for bad in (None, token[:-2] + "xy"):
            with pytest.raises(InvalidStatus) as err:
                _connect(url, token=bad)
            assert err.value.response.status_code == 403
        with _connect(url, token=token) as ws:
            _press(ws)
    finally:
        _stop(proc)
    fixed = "a-scripted-deployment-secret"
    proc, url = _serve(interest_model[1], tmp_path, "--host", "0.0.0.0", "--token", fixed)
    try:
        assert url.endswith("/?token=" + fixed)
        with _connect(url, token=fixed) as ws:
            _press(ws)
    finally:
        _stop(proc)
