"""Live equals offline: a WAV sent through the WebSocket in blocks gives, with the same seed,
the same frames as the offline paths (``generate_file``'s streaming session and ``generate``'s
batch features)."""

from __future__ import annotations

import numpy as np
import pytest
import soundfile as sf

from kinesics.audio import read_audio
from kinesics.serve.protocol import decode_frames


def _offline(runtime, wav, seed, channel=None):
    """The frames generate_file makes: a ListenerSession fed the file in 5 s blocks."""
    from kinesics.runtime import ListenerSession

    info = sf.info(str(wav))
    s = ListenerSession(runtime, "value", seed, sample_rate=float(info.samplerate),
                        channel=channel)
    blocks = [s.push_audio_block(b) for b in sf.blocks(str(wav), blocksize=5 * info.samplerate,
                                                       dtype="float64", always_2d=True)]
    return (np.concatenate([b.rotations for b in blocks]),
            np.concatenate([b.translations for b in blocks]),
            np.concatenate([b.edge for b in blocks]))


def _live(client, ws_client, data: np.ndarray, sr: int, fmt: str, seed: int, sizes,
          channels: int = 1):
    with ws_client(client) as ws:
        h = ws.start(sample_rate=sr, format=fmt, seed=seed, channels=channels)
        a, k = 0, 0
        while a < len(data):
            n = sizes[k % len(sizes)]
            ws.ws.send_bytes(data[a:a + n].astype("<i2" if fmt == "int16" else "<f4").tobytes())
            a += n
            k += 1
        ws.send(type="stop")
        ws.until_closed()
        assert ws.closed["code"] == 1000
        return h, decode_frames(ws.frames)


@pytest.mark.parametrize("fmt", ["int16", "float32"])
def test_websocket_frames_equal_the_offline_ones(serve_app, ws_client, speech_wav, fmt):
    from kinesics.model import generate

    x, sr = sf.read(speech_wav, dtype="int16")
    data = x if fmt == "int16" else (x.astype(np.float64) / 32768.0).astype(np.float32)
    sizes = [1600, 37, 4000, 1, 999, 2205]  # irregular blocks, some not a frame's worth
    with serve_app() as (client, live):
        h, rec = _live(client, ws_client, data, sr, fmt, 11, sizes)
        rt = live.runtime
    rot, trans, edge = _offline(rt, speech_wav, 11)
    assert len(rec) == len(rot) > 200
    assert np.array_equal(rec["rotations"], rot.astype(np.float32))
    assert np.array_equal(rec["root"], trans[:, 0].astype(np.float32))
    assert np.array_equal(rec["edge"], edge)
    g = generate(rt, read_audio(speech_wav), seed=11)  # batch features: identical values
    assert np.array_equal(rec["rotations"], g.motion.rotations.astype(np.float32))
    assert np.array_equal(rec["combination"], g.combinations)
    assert np.array_equal(rec["features"], g.features.values.astype(np.float32))


def test_stereo_at_another_rate(serve_app, ws_client, speech_wav, tmp_path):
    """Two channels at 22.05 kHz, mixed down by the server as offline."""
    from scipy.signal import resample_poly

    x, sr = sf.read(speech_wav, dtype="float64")
    y = resample_poly(x, 441, 320)
    stereo = np.stack([y, 0.5 * y[::-1]], axis=1)
    pcm = np.clip(np.round(stereo * 32767), -32768, 32767).astype(np.int16)
    wav = tmp_path / "stereo.wav"
    sf.write(wav, pcm, 22050, subtype="PCM_16")
    with serve_app() as (client, live):
        _, rec = _live(client, ws_client, pcm.reshape(-1), 22050, "int16", 3, [4410 * 2, 882],
                       channels=2)
        rt = live.runtime
    rot, _, edge = _offline(rt, wav, 3)
    assert len(rec) == len(rot)
    assert np.array_equal(rec["rotations"], rot.astype(np.float32))
    assert np.array_equal(rec["edge"], edge)
