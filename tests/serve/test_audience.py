"""Audience mode: one stream, many characters (serve/audience.py, docs/protocol.md), and the
built-in listeners' cache (serve/builtin.py)."""

from __future__ import annotations

import contextlib
import json

import pytest
import soundfile as sf

from kinesics.errors import KinesicsError
from kinesics.serve.protocol import ProtocolError, decode_frames, parse_text, split_frames
from tests.serve.conftest import LIVE_SKIP


@pytest.fixture
def audience_app(interest_model, tmp_path):
    """``with audience_app(n_models) as client:`` a TestClient of a Cast of ``n_models``
    separately loaded copies of the test model (a model each, as ``serve A.kin B.kin``)."""
    pytest.importorskip("starlette", reason=LIVE_SKIP)
    from starlette.testclient import TestClient

    from kinesics.model import ListenerModel
    from kinesics.serve.app import create_app
    from kinesics.serve.audience import Cast
    from kinesics.serve.live import LiveModel

    _, path = interest_model

    @contextlib.contextmanager
    def run(n_models: int):
        lives = [LiveModel(ListenerModel.load(path), model_path=path,
                           feedback_log=tmp_path / f"log{i}.jsonl") for i in range(n_models)]
        cast = Cast(lives, names=[f"m{i}" for i in range(n_models)])
        with TestClient(create_app(cast), base_url="http://127.0.0.1:8000",
                        client=("127.0.0.1", 50000)) as client:
            yield client, cast

    return run


def test_each_character_plays_what_a_single_session_plays(audience_app, ws_client,
                                                          interest_model, speech_wav):
    """Byte for byte, every character's frames are those of a ListenerSession of its model
    and seed fed the same audio alone (the shared features and inputs change nothing)."""
    from kinesics.runtime import ListenerSession
    from kinesics.serve.protocol import encode_frames

    x, sr = sf.read(speech_wav, dtype="int16")
    x = x[: 4 * sr]
    block = 1600
    n = 5
    with audience_app(2) as (client, cast), ws_client(client) as ws:
        ws.start(mode="audience", characters=n, seed=10, raw_features=True)
        headers = [ws.events[-1]] + [ws.next_event("header") for _ in range(n - 1)]
        assert [h["character"] for h in headers] == list(range(n))
        assert [h["model"] for h in headers] == ["m0", "m1", "m0", "m1", "m0"]
        assert [h["seed"] for h in headers] == [10 + i for i in range(n)]
        assert client.get("/healthz").json()["sessions"] == n
        for k in range(0, len(x), block):
            ws.audio(x[k:k + block])
        runtimes = [lv.runtime for lv in cast.lives]
        expected: dict[int, list[bytes]] = {}
        total = 0
        for i in range(n):
            s = ListenerSession(runtimes[i % 2], "value", 10 + i, sample_rate=sr)
            out = []
            for k in range(0, len(x), block):
                b = s.push_audio_block(x[k:k + block].astype(float) / 32768.0)
                out += encode_frames(b, True, False, i)
            expected[i] = out
            total += len(out)
        got: dict[int, list[bytes]] = {i: [] for i in range(n)}
        while sum(len(v) for v in got.values()) < total:
            m = ws.recv()
            if m.get("bytes") is not None:
                for f in split_frames(m["bytes"]):
                    got[int(decode_frames(f)["character"][0])].append(f)
        assert total > 100
        for i in range(n):
            assert got[i] == expected[i], f"character {i} differs from its single session"
        # another seed gives other frames: the comparison above can fail
        assert expected[0] != expected[2]
    assert client.get("/healthz").json()["sessions"] == 0


def test_a_press_reaches_the_character_named_or_all(audience_app, ws_client, speech_wav):
    x, sr = sf.read(speech_wav, dtype="int16")
    n = 3
    with audience_app(2) as (client, cast), ws_client(client) as ws:
        ws.start(mode="audience", characters=n)
        for _ in range(n - 1):
            ws.next_event("header")
        for k in range(0, 2 * sr, 1600):
            ws.audio(x[k:k + 1600])
        ws.send(type="press", label="good", character=1, id="a")
        ack = ws.next_event("ack")
        assert ack["character"] == 1 and ack["id"] == "a"
        values = ws.next_event("values")
        assert values["character"] == 1  # character 1 plays model m1: only m1 was refined
        assert cast.lives[1].version == 1 and cast.lives[0].version == 0
        ws.send(type="press", label="bad", id="b")
        acks = [ws.next_event("ack") for _ in range(n)]
        assert sorted(a["character"] for a in acks) == list(range(n))
        ws.send(type="undo", character=2)
        assert ws.next_event("undone")["character"] == 2
        ws.send(type="press", label="bad", character=n)
        err = ws.next_event("error")
        assert err["code"] == "bad_message" and not err["fatal"]


def test_audience_start_and_controls_are_checked():
    kind, f = parse_text(json.dumps({"type": "start", "protocol": 1, "mode": "audience",
                                     "sample_rate": 16000, "characters": 12}))
    assert f["start"].characters == 12 and f["start"].mode == "audience"
    for bad in ({"characters": 0}, {"characters": 10_000}, {"characters": 2, "mode": "live"}):
        msg = {"type": "start", "protocol": 1, "mode": "audience", "sample_rate": 16000, **bad}
        with pytest.raises(ProtocolError) as e:
            parse_text(json.dumps(msg))
        assert e.value.code == "bad_message"
    assert parse_text('{"type": "press", "label": "good", "character": 3}')[1]["character"] == 3
    assert "character" not in parse_text('{"type": "press", "label": "good"}')[1]
    with pytest.raises(ProtocolError):
        parse_text('{"type": "press", "label": "good", "character": -1}')


def test_split_frames_refuses_a_truncated_message():
    with pytest.raises(KinesicsError, match="frame record"):
        split_frames(b"\x01\x00" + b"\x00" * 20)


def test_builtin_listeners_are_cached_and_keyed_by_version(builtin_cache, monkeypatch):
    from kinesics.serve import builtin

    root = builtin_cache / "kinesics"
    paths, origin = builtin.builtin_listeners(root=root)
    assert origin == "cache" and [p.stem for p in paths] == list(builtin.LISTENERS)
    monkeypatch.setenv("XDG_CACHE_HOME", str(builtin_cache))
    assert builtin.cache_root() == root
    # another version or setting names another entry: a stale one is never used
    key = builtin._key()
    monkeypatch.setattr(builtin, "SETTINGS", {**builtin.SETTINGS, "seconds": 31.0})
    assert builtin._key() != key
    monkeypatch.setattr("kinesics.__version__", "0.0.0-other")
    assert builtin._key() != key
    # no half-written entry is left: training that fails leaves the cache as it was
    before = sorted(p.name for p in root.iterdir())

    def fail(name, folder, say):
        (folder / f"{name}.kin").write_bytes(b"half")
        raise KinesicsError("stopped")

    monkeypatch.setattr(builtin, "_train", fail)
    with pytest.raises(KinesicsError, match="stopped"):
        builtin.builtin_listeners(root=root)
    assert sorted(p.name for p in root.iterdir()) == before
