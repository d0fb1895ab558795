"""``kinesics generate ... --html OUT.html``: the live page's viewer as one self-contained file.

The file plays a generated result with its audio, offline, in any current browser, for people
who have no Python: the figure and the strip chart of ``static/viewer.js`` (the same code as
the live page), three.js inlined, and the data embedded as base64:

- the header (skeleton, fps, features) as the protocol's ``header`` event carries it;
- every frame as one binary frame message of the protocol (docs/protocol.md, "Frames"), with
  only the raw features the chart draws (pitch and intensity: 360 bytes a frame for 19
  joints);
- the audio as 16-bit mono FLAC (mixed like the model hears it, or the chosen channel; above
  24 kHz resampled to 24 kHz or 22.05 kHz, which speech does not miss).

About 2.7 MB for a 60 s clip of 16 kHz speech at 30 fps and 19 joints: 0.68 MB of three.js,
0.86 MB of frames (648 kB before base64) and 1.17 MB of audio (876 kB of FLAC). The frames
are made again from the audio with the same policy and seed, so they are the frames of the BVH
that ``generate`` writes (a test compares the pose on screen with the BVH's).
"""

from __future__ import annotations

import base64
import html
import io
import json
import os
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from kinesics.errors import KinesicsError

__all__ = ["CHART_FEATURES", "export_header", "render_html", "write_html"]

STATIC = Path(__file__).with_name("static")
THREE_JS = STATIC / "vendor" / "three" / "three.module.min.js"
#: The raw features the viewer's strip chart draws (the others are not embedded).
CHART_FEATURES = ("pitch_mean", "intensity_mean")
MAX_AUDIO_RATE = 24000


def export_header(runtime, features: list[str], policy: str, seed: int,
                  sample_rate: float) -> dict[str, Any]:
    """The protocol ``header`` (the fields the viewer reads) of a generated result."""
    from kinesics.motion.body import facing_direction

    sk = runtime.skeleton
    q = runtime.quantizer
    J = sk.n_joints
    offsets = np.asarray(sk.offsets, dtype=float).round(9).tolist()
    return {
        "type": "header", "protocol": 1, "session": "export", "mode": "export",
        "fps": runtime.fps, "start_frame": 0, "policy": policy, "seed": seed,
        "sample_rate": sample_rate,
        "skeleton": {
            "names": list(sk.names), "parents": [int(p) for p in sk.parents],
            "offsets": offsets,
            "end_sites": {"parents": [int(p) for p in sk.end_site_parents],
                          "offsets": np.asarray(sk.end_site_offsets).round(9).tolist()},
            "rest": {"translations": offsets, "rotations": [[1.0, 0.0, 0.0, 0.0]] * J},
            "up": [0.0, 1.0, 0.0],
            "forward": [float(x) for x in facing_direction(sk)],
        },
        "features": {
            "raw": list(features), "selected": list(q.selected_names_),
            "thresholds": [[float(t) for t in th] for th in q.thresholds_],
            "combinations": np.asarray(q.combinations_).astype(int).tolist(),
        },
        "frame": {"bytes": 48 + 16 * J + 4 * len(features), "joints": J,
                  "raw_features": len(features), "joint_translations": False},
    }


def _frames(runtime, audio_path: str, policy: str, seed: int, channel: int | None,
            block_s: float = 5.0, character: int = 0
            ) -> tuple[bytes, list[str], int, np.ndarray, float]:
    """(frame messages, raw feature names kept, frame count, audio as heard, its rate)."""
    import soundfile as sf

    from kinesics.runtime import ListenerSession
    from kinesics.serve.protocol import encode_frames

    info = sf.info(audio_path)
    sr = float(info.samplerate)
    names = list(runtime.feature_names)
    keep = [names.index(n) for n in CHART_FEATURES if n in names]
    session = ListenerSession(runtime, policy, seed, sample_rate=sr, channel=channel)
    out: list[bytes] = []
    heard: list[np.ndarray] = []
    n = 0
    for block in sf.blocks(audio_path, blocksize=max(1, int(round(block_s * sr))),
                           dtype="float64", always_2d=True):
        heard.append(block[:, channel] if channel is not None else block.mean(axis=1))
        frames = session.push_audio_block(block)
        if not len(frames):
            continue
        if frames.features is not None:
            frames = replace(frames, features=np.asarray(frames.features)[:, keep])
        out.extend(encode_frames(frames, raw_features=frames.features is not None,
                                 character=character))
        n += len(frames)
    audio = np.concatenate(heard) if heard else np.zeros(0)
    return b"".join(out), [names[i] for i in keep], n, audio, sr


def _flac(audio: np.ndarray, sr: float) -> tuple[bytes, float]:
    """16-bit mono FLAC of the audio (resampled when above MAX_AUDIO_RATE)."""
    import soundfile as sf

    rate = int(round(sr))
    if rate > MAX_AUDIO_RATE:
        from math import gcd

        from scipy.signal import resample_poly

        target = 22050 if rate % 11025 == 0 else MAX_AUDIO_RATE
        g = gcd(target, rate)
        audio = resample_poly(audio, target // g, rate // g)
        rate = target
    buf = io.BytesIO()
    sf.write(buf, np.clip(audio, -1.0, 1.0), rate, format="FLAC", subtype="PCM_16")
    return buf.getvalue(), float(rate)


def _script_safe(text: str, what: str) -> str:
    """Text that can sit inside a <script> element (no closing tag, no comment opener)."""
    text = re.sub(r"</(script)", r"<\\/\1", text, flags=re.IGNORECASE)
    if "<!--" in text:
        raise KinesicsError(f"internal: {what} holds '<!--' and cannot be inlined")
    return text


def render_html(header: dict, frames: bytes, audio: bytes | None, *, title: str,
                model: str, audio_name: str, policy: str, seed: int) -> str:
    """The self-contained viewer page of a recorded result."""
    template = (STATIC / "export.html").read_text(encoding="utf-8")
    three = THREE_JS.read_text(encoding="utf-8")
    if re.search(r"</script|<!--", three, flags=re.IGNORECASE):
        raise KinesicsError(f"internal: {THREE_JS} cannot be inlined in a <script> element")
    rev = re.search(r'const t="(\d+)"', three)
    viewer = _script_safe((STATIC / "viewer.js").read_text(encoding="utf-8"), "viewer.js")
    css = (STATIC / "viewer.css").read_text(encoding="utf-8").replace("</", "<\\/")
    parts = {
        "TITLE": html.escape(title), "CSS": css, "MODEL": html.escape(model),
        "AUDIO": html.escape(audio_name), "POLICY": html.escape(policy), "SEED": str(seed),
        "THREE_REVISION": rev.group(1) if rev else "?",
        "HEADER": json.dumps(header, separators=(",", ":")).replace("<", "\\u003c"),
        "FRAMES": base64.b64encode(frames).decode("ascii"),
        "AUDIO_TYPE": "audio/flac" if audio else "",
        "AUDIO_DATA": base64.b64encode(audio).decode("ascii") if audio else "",
        "THREE": three, "VIEWER": viewer,
    }
    return re.sub(r"@([A-Z_]+)@", lambda m: parts[m.group(1)], template)


def write_html(runtime, audio_path: str | os.PathLike, out_path: str | os.PathLike, *,
               policy: str = "value", seed: int = 0, channel: int | None = None,
               model_name: str = "model", with_audio: bool = True, audience: int = 1,
               more: list[tuple[Any, str]] = ()) -> dict[str, Any]:
    """Generate the frames of ``audio_path`` (as ``generate`` does, same policy and seed) and
    write the self-contained viewer to ``out_path`` (atomically; inside the command's output
    group it appears with the BVH). Returns ``{"html", "bytes", "frames", "audio_bytes"}``.

    An audience (``audience`` > 1 or ``more`` models, ``(runtime, name)`` each): character
    ``i`` plays model ``i mod M`` (``runtime`` first) with seed ``seed + i``, as the server's
    audience mode does; the page seats them in one room. The header then carries
    ``audience``: one header per character, with its ``frames`` count; the frames are every
    character's in turn."""
    from kinesics.fileio import atomic_write

    name = os.fspath(audio_path)
    models = [(runtime, model_name), *more]
    n_chars = max(int(audience), len(models))
    if n_chars > 1:
        parts, heads = [], []
        for i in range(n_chars):
            rt, mname = models[i % len(models)]
            fr, feats, k, audio, sr = _frames(rt, name, policy, seed + i, channel,
                                              character=i)
            parts.append(fr)
            heads.append((rt, feats, k, mname))
        frames, n = b"".join(parts), heads[0][2]
        features = heads[0][1]
    else:
        frames, features, n, audio, sr = _frames(runtime, name, policy, seed, channel)
    flac, rate = _flac(audio, sr) if with_audio else (None, 0.0)
    header = export_header(runtime, features, policy, seed, rate or sr)
    if n_chars > 1:
        header["audience"] = [
            {**export_header(rt, feats, policy, seed + i, rate or sr), "character": i,
             "characters": n_chars, "model": mname, "frames": k}
            for i, (rt, feats, k, mname) in enumerate(heads)]
        model_name = ", ".join(m for _, m in models)
    page = render_html(header, frames, flac, title=f"{Path(name).name}: {model_name}",
                       model=model_name, audio_name=Path(name).name, policy=policy, seed=seed)
    data = page.encode("utf-8")
    with atomic_write(out_path, "wb") as fh:
        fh.write(data)
    return {"html": os.fspath(out_path), "bytes": len(data), "frames": n,
            "frame_bytes": len(frames), "audio_bytes": len(flac) if flac else 0}
