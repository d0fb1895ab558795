"""The WebSocket protocol in process (Starlette TestClient): start, header, frames, presses,
undo, save, and every error path; one bad session never disturbs another."""

from __future__ import annotations

import hashlib
import json
import os
import time

import numpy as np
import pytest
import soundfile as sf

from kinesics.audio import n_frames_for
from kinesics.serve.app import Limits
from kinesics.serve.protocol import FRAME_HEADER_BYTES, decode_frames, frame_dtype

BLOCK = 1600  # 100 ms at 16 kHz


@pytest.fixture(scope="module")
def speech(speech_wav):
    x, sr = sf.read(speech_wav, dtype="int16")
    assert sr == 16000
    return x


def _feed(ws, x, seconds, start=0):
    """Send ``seconds`` of audio from sample ``start`` in 100 ms blocks; return the end."""
    end = start + int(seconds * 16000)
    for a in range(start, end, BLOCK):
        ws.audio(x[a:min(a + BLOCK, end)])
    return end


def test_header_frames_and_decisions(serve_app, ws_client, speech):
    with serve_app() as (client, live), ws_client(client) as ws:
        h = ws.start(seed=3)
        rt = live.runtime
        assert h["type"] == "header" and h["protocol"] == 1 and h["mode"] == "live"
        assert h["fps"] == rt.fps and h["start_frame"] == 0
        assert h["skeleton"]["names"] == list(rt.skeleton.names)
        assert len(h["skeleton"]["parents"]) == rt.skeleton.n_joints
        assert np.allclose(h["skeleton"]["offsets"], rt.skeleton.offsets)
        assert h["features"]["raw"] == list(rt.feature_names)
        assert len(h["features"]["combinations"]) == rt.n_combinations
        assert h["frame"]["bytes"] == frame_dtype(rt.skeleton.n_joints,
                                                  len(rt.feature_names)).itemsize
        assert client.get("/healthz").json()["sessions"] == 1
        n = _feed(ws, speech, 3.0)
        T = n_frames_for(n, 16000, rt.fps)
        ws.until_frames(T)
        rec = decode_frames(ws.frames)
        assert list(rec["index"]) == list(range(T))
        assert np.allclose(rec["time_s"], np.arange(T) / rt.fps)
        assert np.all(rec["kind"] == 1) and np.all(rec["joints"] == rt.skeleton.n_joints)
        assert len(ws.frames[0]) == h["frame"]["bytes"]
        q = rec["rotations"].astype(float)
        assert np.allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-5)
        # every decision frame is announced by a decision event just before it
        dec = [e for e in ws.events if e["type"] == "decision"]
        flagged = list(rec["index"][(rec["flags"] & 1) == 1])
        assert [e["frame"] for e in dec] == flagged and flagged[0] == 0
        for e in dec:
            r = rec[e["frame"]]
            assert (e["edge"], e["node"], e["combination"]) == (r["edge"], r["node"],
                                                                r["combination"])
            assert 0 < e["probability"] <= 1 and e["values_version"] == 0
        ws.send(type="stop")
        assert ws.until_closed()["code"] == 1000
        assert ws.events[-1]["type"] == "end"
    assert live.sessions == {}


def test_frame_options_and_layout(serve_app, ws_client, speech):
    with serve_app() as (client, live), ws_client(client) as ws:
        h = ws.start(raw_features=False, joint_translations=True)
        J = live.runtime.skeleton.n_joints
        assert h["frame"] == {"bytes": FRAME_HEADER_BYTES + 28 * J, "joints": J,
                              "raw_features": 0, "joint_translations": True,
                              "messages": "each"}
        _feed(ws, speech, 1.0)
        ws.until_frames(30)
        rec = decode_frames(ws.frames)
        assert "features" not in rec.dtype.names
        assert np.all(rec["flags"] & 8) and np.allclose(rec["translations"][:, 0], rec["root"])


def test_block_frame_messages_hold_each_audio_messages_frames_after_its_decisions(
        serve_app, ws_client, speech):
    """``frame_messages: "block"``: the same frame records as one message per frame, one
    message per audio message that completed any (none for one that completed none), each
    decision event before the message holding its frame."""
    sizes = [1600, 100, 1600, 2400, 37, 1600, 800, 4000] * 4
    got = {}
    with serve_app() as (client, live):
        fps = live.runtime.fps
        for per in ("each", "block"):
            with ws_client(client) as ws:
                h = ws.start(seed=5, frame_messages=per)
                assert h["frame"]["messages"] == per
                order, a, want = [], 0, []
                for n in sizes:
                    before = n_frames_for(a, 16000, fps)
                    ws.audio(speech[a:a + n])
                    a += n
                    new = n_frames_for(a, 16000, fps) - before
                    want.append(new)
                    # receive what this audio message completed before sending the next
                    while sum(len(m) for m in ws.frames) < n_frames_for(a, 16000, fps) \
                            * h["frame"]["bytes"]:
                        m = ws.take(ws.recv())
                        order.append(("event", m) if m is not None else
                                     ("frames", decode_frames(ws.frames[-1])))
                got[per] = (b"".join(ws.frames), order, [w for w in want if w])
    each, block = got["each"], got["block"]
    assert each[0] == block[0] and len(each[0]) > 0  # byte for byte the same frames
    sent = [len(r) for kind, r in block[1] if kind == "frames"]
    assert sent == block[2]  # one message per audio message that completed frames
    assert len([1 for kind, _ in each[1] if kind == "frames"]) == sum(block[2])
    seen: set[int] = set()
    for kind, item in block[1]:
        if kind == "event" and item["type"] == "decision":
            assert item["frame"] not in seen  # announced before its frame arrives
        elif kind == "frames":
            seen.update(int(i) for i in item["index"])
            flagged = {int(i) for i in item["index"][(item["flags"] & 1) == 1]}
            announced = {e["frame"] for k, e in block[1] if k == "event"
                         and e["type"] == "decision"}
            assert flagged <= announced


@pytest.mark.parametrize("fields", [{"frame_messages": "blocks"},
                                    {"frame_messages": True},
                                    {"frame_messages": "block", "mode": "watch"},
                                    {"frame_messages": "block", "mode": "audience"}])
def test_frame_messages_option_is_checked(fields):
    from kinesics.serve.protocol import ProtocolError, parse_text

    msg = {"type": "start", "protocol": 1, "sample_rate": 16000, **fields}
    if fields.get("mode") == "watch":
        del msg["sample_rate"]
    with pytest.raises(ProtocolError, match="frame_messages"):
        parse_text(json.dumps(msg))


def _choice_p(rt, V, node, edge, comb):
    """The probability the model's choice rule (ratio or argmax) gives ``edge`` at ``node``
    under values ``V``."""
    t = rt.table
    out = t.out_order[t.out_ptr[node]:t.out_ptr[node + 1]]
    scores = rt.p_t[out] * V[out, comb]
    if rt.rule.name == "argmax":
        top = out[scores == scores.max()]
        return 1.0 / len(top) if edge in top else 0.0
    assert rt.rule.name == "ratio"
    i = int(np.argmax(scores))
    cont = int(rt.continuation_position[node])
    if cont < 0 or i == cont:
        return 1.0
    p = float(rt.rule.p_best(np.array(scores[i]), np.array(scores[cont])))
    return p if out[i] == edge else 1.0 - p


def test_press_is_logged_fsynced_acked_then_new_values_apply_at_next_decision(
        serve_app, ws_client, speech, tmp_path, monkeypatch, interest_model):
    from kinesics.model import ListenerModel
    from kinesics.serve import feedback

    log = tmp_path / "feedback.jsonl"
    synced: list[int] = []
    real_fsync = os.fsync

    def fsync(fd):
        real_fsync(fd)
        synced.append(os.fstat(fd).st_size)

    monkeypatch.setattr(feedback.os, "fsync", fsync)
    with serve_app(feedback_log=log) as (client, live), ws_client(client) as ws:
        ws.start(seed=1)
        rt = live.runtime
        end = _feed(ws, speech, 3.0)
        ws.until_frames(n_frames_for(end, 16000, rt.fps))
        rec = decode_frames(ws.frames)
        ws.send(type="press", label="very_bad", frame=80, id="p-1")
        ack = ws.next_event("ack")
        # the ack names the press, its client id, and what it rated: the edge and feature
        # combination of frame 80 - 0.5 s = frame 65
        assert ack["id"] == "p-1" and ack["logged"] and ack["frame"] == 80
        target = 80 - int(round(0.5 * rt.fps))
        (att,) = ack["attributed"]
        assert {k: att[k] for k in ("edge", "combination", "label", "scope")} == {
            "edge": int(rec["edge"][target]), "combination": int(rec["combination"][target]),
            "label": "very_bad", "scope": "context"}
        # the frames on screen 0.25-0.75 s before the press: 0.5 s of them
        assert att["frames"] >= int(0.5 * rt.fps) - 1
        # the log line was on disk (fsynced) before the ack
        lines = [json.loads(s) for s in log.read_text().splitlines()]
        assert [x["type"] for x in lines] == ["open", "press"]
        line = lines[1]
        assert synced and synced[-1] == log.stat().st_size
        assert (line["session"], line["edge"], line["combination"], line["label"]) == (
            "s1", int(rec["edge"][target]), int(rec["combination"][target]), "very_bad")
        assert line["press"] == ack["press"] and line["frame"] == 80
        values = ws.next_event("values")
        assert values["version"] == 1 and values["presses"] == [ack["press"]]
        assert values["press_to_values_ms"][ack["press"]] < 2000
        # the server's model is refined; the same refinement done here gives the same V*
        from kinesics.serve.feedback import read_feedback_log

        ref = ListenerModel.load(interest_model[1])
        ref.refine(read_feedback_log(log), tol=live.refine_tol)
        new = ref.value_.tables()[0]
        assert line["refinements"][0]["frames"] == list(ref.feedback_[0].frames)
        assert np.array_equal(live.model.value_.V_, ref.value_.V_)
        assert np.array_equal(live.model.value_.tables()[0], new)
        n_before = len(ws.frames)
        swapped_at = end
        end = _feed(ws, speech, 5.0, start=0) + end
        ws.until_frames(n_frames_for(end, 16000, rt.fps))
        later = [e for e in ws.events if e["type"] == "decision" and e["frame"] >= n_before]
        assert later and all(e["values_version"] == 1 for e in later)
        for e in later:  # each decision used the new values
            p_new = _choice_p(rt, new, e["node"], e["edge"], e["combination"])
            assert e["probability"] == pytest.approx(p_new, abs=1e-9)
        # the frames are exactly those of a session given the new values at that point
        from kinesics.runtime import ListenerSession

        ref_s = ListenerSession(rt, "value", 1, sample_rate=16000)
        audio = np.concatenate([speech[:swapped_at], speech[:end - swapped_at]])
        rec = decode_frames(ws.frames)
        ref_s.push_audio_block(audio[:swapped_at].astype(float) / 32768)
        ref_s.swap_values(new)
        blk = ref_s.push_audio_block(audio[swapped_at:].astype(float) / 32768)
        assert np.array_equal(rec["edge"][n_before:], blk.edge)
        assert np.array_equal(rec["rotations"][n_before:], blk.rotations.astype(np.float32))
        health = client.get("/healthz").json()
        assert health["values_version"] == 1 and health["presses"] == 1
        assert health["latency"]["press_to_values"]["presses"] == 1


def test_a_replaced_attribution_rule_and_values_from_the_next_decision_on(
        serve_app, ws_client, speech):
    """A rule that spreads a press over half the edges changes many choices: the
    decisions after the ``values`` event use the new values, those before it the old ones."""
    from kinesics.model import Feedback

    def spread(press, log, runtime):
        return [Feedback(e, c, press.label) for e in range(0, runtime.table.n_edges, 2)
                for c in range(runtime.n_combinations)]

    with serve_app(attribute_rule=spread) as (client, live), ws_client(client) as ws:
        ws.start(seed=2)
        rt = live.runtime
        old = np.array(rt.values["value"])
        end = _feed(ws, speech, 2.0)
        ws.until_frames(n_frames_for(end, 16000, rt.fps))
        ws.send(type="press", label="good")
        ack = ws.next_event("ack")
        assert len(ack["attributed"]) == len(range(0, rt.table.n_edges, 2)) * rt.n_combinations
        ws.next_event("values")
        n_before = len(ws.frames)
        new = np.array(live.model.value_.V_)
        end = _feed(ws, speech, 5.0, start=end - 16000 * 2)
        ws.until_frames(n_before + n_frames_for(5 * 16000, 16000, rt.fps))
        dec = [e for e in ws.events if e["type"] == "decision"]
        before = [e for e in dec if e["frame"] < n_before]
        after = [e for e in dec if e["frame"] >= n_before]
        changed = 0
        for group, V, version in ((before, old, 0), (after, new, 1)):
            for e in group:
                assert e["values_version"] == version
                p = _choice_p(rt, V, e["node"], e["edge"], e["combination"])
                assert e["probability"] == pytest.approx(p, abs=1e-9)
                if version:
                    changed += abs(p - _choice_p(rt, old, e["node"], e["edge"],
                                                 e["combination"])) > 1e-6
        assert len(after) >= 5 and changed >= 1  # (p = 1 when the best edge continues)


def test_undo_is_selective_per_session(serve_app, ws_client, speech, tmp_path,
                                       interest_model):
    from kinesics.model import ListenerModel

    log = tmp_path / "feedback.jsonl"
    with serve_app(feedback_log=log) as (client, live), \
            ws_client(client) as a, ws_client(client) as b:
        a.start(seed=1)
        b.start(seed=2)
        _feed(a, speech, 2.0)
        _feed(b, speech, 2.0)
        a.until_frames(60)
        b.until_frames(60)
        a.send(type="press", label="good", frame=40)
        ack_a = a.next_event("ack")
        a.next_event("values")
        b.send(type="press", label="very_bad", frame=50)
        ack_b = b.next_event("ack")
        b.next_event("values")
        a.send(type="undo", id=9)
        undone = a.next_event("undone")
        assert undone == {"type": "undone", "press": ack_a["press"], "id": 9}
        v = a.next_event("values")
        assert v["undone"] == [ack_a["press"]] and v["version"] == 3
        # what remains is b's press alone
        from kinesics.serve.feedback import read_feedback_log

        ref = ListenerModel.load(interest_model[1])
        (kept,) = read_feedback_log(log)
        assert kept.id == ack_b["press"]
        ref.refine([kept])
        assert np.array_equal(live.model.value_.V0_, ref.value_.V0_)
        live.model.polish()  # the live re-solves stop at refine_tol; converged, they agree
        assert np.allclose(live.model.value_.V_, ref.value_.V_, atol=1e-4)
        a.send(type="undo")
        assert a.next_event("error")["code"] == "nothing_to_undo"
        # the log replays to the same state
        assert [json.loads(s)["type"] for s in log.read_text().splitlines()] == [
            "open", "press", "press", "undo"]


def test_save_writes_a_new_model_never_the_loaded_one(serve_app, ws_client, speech, tmp_path,
                                                      interest_model):
    from kinesics.errors import KinesicsError
    from kinesics.model import ListenerModel

    path = interest_model[1]
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    out = tmp_path / "refined.kin"
    with pytest.raises(KinesicsError, match="never overwritten"):
        with serve_app(save_to=path):
            pass
    with serve_app(save_to=out) as (client, live), ws_client(client) as ws:
        ws.start()
        _feed(ws, speech, 2.0)
        ws.until_frames(60)
        ws.send(type="press", label="good")
        ws.next_event("ack")
        ws.send(type="save", id="s")
        saved = ws.next_event("saved")
        assert saved == {"type": "saved", "path": str(out), "id": "s"}
    m = ListenerModel.load(out)
    assert len(m.feedback_) == 1 and m.active_ == [True]
    assert hashlib.sha256(path.read_bytes()).hexdigest() == digest


def test_non_fatal_errors_keep_the_session(serve_app, ws_client, speech):
    with serve_app() as (client, live), ws_client(client) as ws:
        ws.start()
        ws.send(type="press", label="good")
        assert ws.next_event("error") == {"type": "error", "code": "nothing_to_rate",
                                          "message": "no frame has been played yet",
                                          "fatal": False}
        ws.send(type="save")
        assert ws.next_event("error")["code"] == "no_save_target"
        ws.send(type="undo")
        assert ws.next_event("error")["code"] == "nothing_to_undo"
        _feed(ws, speech, 1.0)
        ws.until_frames(30)


BAD = [
    # (first messages, expected code, close code)
    (["not json"], "bad_json", 1007),
    (["[1, 2]"], "bad_message", 1007),
    ([{"type": "start", "protocol": 99, "sample_rate": 16000}], "unsupported_version", 1008),
    ([{"type": "start", "sample_rate": 16000}], "unsupported_version", 1008),
    ([{"type": "hello"}], "unknown_type", 1008),
    ([b"\x00\x00" * 100], "out_of_order", 1008),
    ([{"type": "press", "label": "good"}], "out_of_order", 1008),
    ([{"type": "start", "protocol": 1, "sample_rate": -5}], "bad_message", 1007),
    ([{"type": "start", "protocol": 1, "sample_rate": 16000, "colour": "red"}],
     "bad_message", 1007),
    ([{"type": "start", "protocol": 1, "sample_rate": 16000, "policy": "best"}],
     "bad_message", 1007),
    ([{"type": "start", "protocol": 1, "mode": "watch"}], "no_play_session", 1008),
    ("START", {"type": "start", "protocol": 1, "sample_rate": 16000}, "out_of_order"),
    ("START", b"\x00" * 3, "bad_audio"),
    ("START", b"\x00" * 8192, "too_big"),
    ("START", "x" * 70_000, "too_big"),
    ("START", {"type": "press", "label": "great"}, "bad_message"),
    ("START", {"type": "press", "label": "good", "frame": -1}, "bad_message"),
    ("FLOAT", np.array([0.0, np.nan], dtype="<f4").tobytes(), "bad_audio"),
]


def _send_raw(ws, m):
    if isinstance(m, bytes):
        ws.ws.send_bytes(m)
    elif isinstance(m, str):
        ws.ws.send_text(m)
    else:
        ws.ws.send_text(json.dumps(m))


def _case_id(i: int, c: tuple) -> str:
    return f"{i}-{c[-1] if c[0] in ('START', 'FLOAT') else c[-2]}"


@pytest.mark.parametrize("case", BAD, ids=[_case_id(i, c) for i, c in enumerate(BAD)])
def test_protocol_errors_close_the_session_with_a_reason(serve_app, ws_client, case):
    from kinesics.serve.protocol import CLOSE_CODES

    with serve_app(Limits(max_message_bytes=4096)) as (client, live), \
            ws_client(client) as ws:
        if case[0] in ("START", "FLOAT"):
            fmt = "float32" if case[0] == "FLOAT" else "int16"
            ws.start(format=fmt)
            _send_raw(ws, case[1])
            code = case[2]
            close = CLOSE_CODES[code]
        else:
            for m in case[0]:
                _send_raw(ws, m)
            code, close = case[1], case[2]
        ws.until_closed()
        err = ws.events[-1]
        assert err["type"] == "error" and err["code"] == code and err["fatal"]
        assert ws.closed["code"] == close and ws.closed["reason"]
        assert live.sessions == {}


def test_no_start_within_the_timeout(serve_app, ws_client):
    with serve_app(Limits(start_timeout_s=0.2)) as (client, live), ws_client(client) as ws:
        ws.until_closed()
        assert ws.events[-1]["code"] == "no_start" and ws.closed["code"] == 1008


def test_server_full(serve_app, ws_client):
    with serve_app(max_sessions=1) as (client, live), ws_client(client) as a, \
            ws_client(client) as b:
        a.start()
        b.ws.send_text(json.dumps({"type": "start", "protocol": 1, "sample_rate": 16000}))
        b.until_closed()
        assert b.events[-1]["code"] == "server_full" and b.closed["code"] == 1013


def test_a_bad_session_does_not_disturb_another(serve_app, ws_client, speech, interest_model):
    """Session B's frames are those of a session alone, while A breaks mid-stream."""
    from kinesics.runtime import ListenerSession

    with serve_app() as (client, live), ws_client(client) as a, ws_client(client) as b:
        a.start(seed=4)
        b.start(seed=5)
        end = 0
        for k in range(30):
            a.audio(speech[end:end + BLOCK])
            b.audio(speech[end:end + BLOCK])
            end += BLOCK
            if k == 12:
                a.ws.send_text("{broken")
        a.until_closed()
        assert a.events[-1]["code"] == "bad_json"
        T = n_frames_for(end, 16000, live.runtime.fps)
        b.until_frames(T)
        rec = decode_frames(b.frames)
        ref = ListenerSession(live.runtime, "value", 5, sample_rate=16000)
        blk = ref.push_audio_block(speech[:end].astype(float) / 32768.0)
        assert np.array_equal(rec["rotations"], blk.rotations.astype(np.float32))
        assert np.array_equal(rec["edge"], blk.edge)
        assert live.stats.summary()["blocks"] >= 30


def test_the_documented_frame_layout_is_the_code():
    """docs/protocol.md's frame table gives every field's byte offset and type."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text()
    table = text.split("<!-- frame-layout -->")[1].split("<!-- /frame-layout -->")[0]
    rows = [[c.strip() for c in line.strip("|").split("|")]
            for line in table.strip().splitlines()[2:]]
    J, D = 3, 2
    dt = frame_dtype(J, D, translations=True)
    sizes = {"uint8": "u1", "uint16": "<u2", "uint32": "<u4", "int32": "<i4",
             "float64": "<f8", "float32": "<f4"}

    def num(expr: str) -> int:  # "48 + 16J (+ 12J)" -> 48 + 16 J + 12 J
        total = 0
        for term in expr.replace("(", "").replace(")", "").split("+"):
            term = term.strip()
            k, unit = (term[:-1] or "1", {"J": J, "D": D}[term[-1]]) if term[-1] in "JD" \
                else (term, 1)
            total += int(k) * unit
        return total

    assert len(rows) == len(dt.names)
    for (offset, kind, _), name in zip(rows, dt.names, strict=True):
        base, _, count = kind.partition(" x ")
        field, at = dt.fields[name]
        assert at == num(offset), (name, offset)
        assert field.base.str == np.dtype(sizes[base]).str, name
        assert int(np.prod(field.shape)) == (num(count) if count else 1), name


def test_a_session_that_dies_mid_press_loses_nothing(serve_app, ws_client, speech, tmp_path):
    """The client goes away right after pressing: the press is still logged and applied."""
    log = tmp_path / "feedback.jsonl"
    with serve_app(feedback_log=log) as (client, live):
        with ws_client(client) as ws:
            ws.start()
            _feed(ws, speech, 1.0)
            ws.until_frames(30)
            ws.send(type="press", label="bad")
        deadline = time.monotonic() + 10
        while live.version == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert live.version == 1 and live.sessions == {}
        assert [f.label for f in live.model.feedback_] == ["bad"]
    assert [json.loads(s)["type"] for s in log.read_text().splitlines()] == ["open", "press"]
