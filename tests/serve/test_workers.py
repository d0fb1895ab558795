"""Sessions in worker processes (``--workers``) give the same frames as in process, and
refinement reaches them from their next decision on."""

from __future__ import annotations

import numpy as np
import soundfile as sf

from kinesics.audio import n_frames_for
from kinesics.serve.protocol import decode_frames
from tests.serve.test_live_offline import _offline
from tests.serve.test_protocol import _choice_p


def test_sessions_in_workers_equal_offline_and_take_new_values(serve_app, ws_client,
                                                                speech_wav):
    x, sr = sf.read(speech_wav, dtype="int16")
    with serve_app(workers=2) as (client, live):
        rt = live.runtime
        with ws_client(client) as a, ws_client(client) as b:
            a.start(seed=11)
            b.start(seed=12)
            assert {w.index: len(w.sessions) for w in live.pool.workers} == {0: 1, 1: 1}
            half = 4 * sr
            for k in range(0, half, 1600):
                a.audio(x[k:k + 1600])
                b.audio(x[k:k + 1600])
            a.until_frames(n_frames_for(half, sr, rt.fps))
            a.send(type="press", label="very_bad")
            a.next_event("ack")
            a.next_event("values")
            b.next_event("values")
            n_before = len(a.frames)
            new = np.array(live.model.value_.V_)
            for k in range(half, len(x), 1600):
                a.audio(x[k:k + 1600])
            a.send(type="stop")
            a.until_closed()
        rec = decode_frames(a.frames)
    # frames computed in a worker are the offline ones until the swap ...
    rot, _, edge = _offline(rt, speech_wav, 11)
    assert np.array_equal(rec["rotations"][:n_before], rot[:n_before].astype(np.float32))
    assert np.array_equal(rec["edge"][:n_before], edge[:n_before])
    assert len(rec) == len(rot)
    # ... and every later decision used the refined values
    later = [e for e in a.events if e["type"] == "decision" and e["frame"] >= n_before]
    assert later and all(e["values_version"] == 1 for e in later)
    for e in later:
        p = _choice_p(rt, new, e["node"], e["edge"], e["combination"])
        assert abs(e["probability"] - p) < 1e-9


def test_a_worker_session_without_raw_features_sends_none_and_the_same_poses(
        serve_app, ws_client, speech_wav):
    """A client that takes no raw features (here in block messages) gets the offline poses;
    its worker leaves the features out of what it sends back."""
    x, sr = sf.read(speech_wav, dtype="int16")
    x = x[:6 * sr]
    with serve_app(workers=1) as (client, live):
        rt = live.runtime
        with ws_client(client) as ws:
            h = ws.start(seed=4, raw_features=False, frame_messages="block")
            assert h["frame"]["raw_features"] == 0
            for k in range(0, len(x), 1600):
                ws.audio(x[k:k + 1600])
            ws.send(type="stop")
            ws.until_closed()
        rec = decode_frames(ws.frames)
    rot, _, edge = _offline(rt, speech_wav, 4)
    T = n_frames_for(len(x), sr, rt.fps)
    assert len(rec) == T and "features" not in rec.dtype.names
    assert np.array_equal(rec["rotations"], rot[:T].astype(np.float32))
    assert np.array_equal(rec["edge"], edge[:T])
