"""The live wire protocol (version 1): message checks, audio decoding, the binary frame layout.

Everything here is pure (no sockets, no event loop) so that the same code checks messages in
the server, in tests and in Python clients. ``docs/protocol.md`` is the specification written
for clients in other languages; this module and that page must agree (a test checks the frame
layout against the page's table).

Client to server: one JSON ``start`` text message, then binary PCM blocks (``live`` mode) and
JSON control messages (``press``, ``undo``, ``save``, ``stop``). Server to client: one JSON
``header``, then per frame one binary message (:func:`frame_dtype`), plus JSON events
(``decision``, ``ack``, ``values``, ``undone``, ``saved``, ``error``, ``end``).
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from kinesics.errors import KinesicsError

__all__ = [
    "CLOSE_CODES",
    "FRAME_HEADER_BYTES",
    "FRAME_KIND",
    "LABELS",
    "MODES",
    "PROTOCOL_VERSION",
    "SUPPORTED_VERSIONS",
    "ProtocolError",
    "Start",
    "decode_audio",
    "decode_frames",
    "encode_block",
    "encode_frames",
    "frame_dtype",
    "parse_text",
    "split_frames",
]

#: The protocol version this server speaks; a ``start`` must name it.
PROTOCOL_VERSION = 1
SUPPORTED_VERSIONS = (1,)
#: First byte of a binary frame message.
FRAME_KIND = 1
FRAME_HEADER_BYTES = 48
#: Feedback labels a press may carry (method step 7: V0 set to 1, 0, -1).
LABELS = ("good", "bad", "very_bad")
#: Where a press's label applies: the voice context of the moment, or every context.
SCOPES = ("context", "everywhere")
#: ``live``: the client sends audio and gets its own listener; ``watch``: the client follows
#: the server's ``--play`` session (no audio from the client); ``audience``: the client sends
#: one audio stream and gets ``characters`` listeners, each a session of its own, every frame
#: tagged with its character.
MODES = ("live", "watch", "audience")
#: Most characters one audience connection may ask for.
MAX_CHARACTERS = 256
SAMPLE_FORMATS = {"int16": ("<i2", 2, 32768.0), "float32": ("<f4", 4, 1.0)}
MIN_RATE, MAX_RATE = 4000.0, 384000.0
MAX_CHANNELS = 16

#: Error code -> WebSocket close code, for errors that end the session. Codes not listed here
#: are sent as non-fatal ``error`` events and the session goes on.
CLOSE_CODES = {
    "bad_json": 1007,  # not JSON, or not UTF-8
    "bad_message": 1007,  # JSON, but a field is missing, of the wrong type or out of range
    "bad_audio": 1007,  # PCM not a whole number of sample frames, or NaN / infinite samples
    "unknown_type": 1008,  # a "type" this protocol does not have
    "unsupported_version": 1008,
    "out_of_order": 1008,  # audio before start, start twice, control before start, audio in
    # watch mode
    "no_start": 1008,  # no start message within the start timeout
    "too_slow": 1008,  # the client stopped reading its frames
    "too_big": 1009,
    "server_full": 1013,
    "no_play_session": 1008,
    "shutdown": 1001,
    "internal": 1011,
}


class ProtocolError(KinesicsError):
    """A client message breaks the protocol.

    Parameters
    ----------
    code : str
        Machine-readable error code (a key of :data:`CLOSE_CODES` when fatal).
    message : str
        What was expected and what was found.
    fatal : bool or None
        Whether the session ends; by default fatal exactly for codes in :data:`CLOSE_CODES`.
    """

    def __init__(self, code: str, message: str, fatal: bool | None = None):
        super().__init__(message)
        self.code = code
        self.message = message
        self.fatal = code in CLOSE_CODES if fatal is None else bool(fatal)

    @property
    def close_code(self) -> int:
        """The WebSocket close code of this error (1008 for an unlisted fatal code)."""
        return CLOSE_CODES.get(self.code, 1008)

    def event(self) -> dict[str, Any]:
        """The JSON ``error`` event sent to the client."""
        return {"type": "error", "code": self.code, "message": self.message,
                "fatal": self.fatal}


@dataclass(frozen=True)
class Start:
    """A checked ``start`` message (see docs/protocol.md)."""

    mode: str = "live"
    sample_rate: float = 16000.0
    channels: int = 1
    format: str = "int16"
    channel: int | None = None
    policy: str = "value"
    seed: int = 0
    raw_features: bool = True
    joint_translations: bool = False
    characters: int = 1
    frame_messages: str = "each"  # "each": one binary message per frame; "block": per audio

    @property
    def bytes_per_frame(self) -> int:
        """Bytes of one sample frame (all channels of one instant)."""
        return SAMPLE_FORMATS[self.format][1] * self.channels


_START_FIELDS = {"type", "protocol", "mode", "sample_rate", "channels", "format", "channel",
                 "policy", "seed", "raw_features", "joint_translations", "characters",
                 "frame_messages"}
#: ``frame_messages``: one binary message per frame, or one per audio message (its frames)
FRAME_MESSAGES = ("each", "block")
_CONTROL_FIELDS = {"press": {"type", "label", "frame", "id", "scope", "character"},
                   "undo": {"type", "id", "character"},
                   "save": {"type", "id"}, "stop": {"type"}}
MESSAGE_TYPES = ("start", *_CONTROL_FIELDS)


def _bad(msg: str) -> ProtocolError:
    return ProtocolError("bad_message", msg)


def _int(d: dict, key: str, lo: int, hi: int, default: int | None = None) -> int | None:
    v = d.get(key, default)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise _bad(f"'{key}' must be an integer in {lo}..{hi}, got {v!r}")
    return int(v)


def _bool(d: dict, key: str, default: bool) -> bool:
    v = d.get(key, default)
    if not isinstance(v, bool):
        raise _bad(f"'{key}' must be true or false, got {v!r}")
    return v


def _client_id(d: dict) -> str | int | None:
    v = d.get("id")
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, str | int) or (isinstance(v, str)
                                                               and len(v) > 64):
        raise _bad(f"'id' must be a string of at most 64 characters or an integer, got {v!r}")
    return v


def parse_text(text: str, policies: tuple[str, ...] = ("value", "greedy", "random")
               ) -> tuple[str, dict[str, Any]]:
    """Check one client text message.

    Parameters
    ----------
    text : str
        The message as received.
    policies : tuple of str
        Policy names a ``start`` may ask for.

    Returns
    -------
    kind : str
        ``"start"``, ``"press"``, ``"undo"``, ``"save"`` or ``"stop"``.
    fields : dict
        For ``start``: ``{"start": Start}``; for a press ``{"label", "frame" (int or None),
        "id"}``; for undo/save ``{"id"}``; for stop ``{}``.

    Raises
    ------
    ProtocolError
        ``bad_json``, ``bad_message``, ``unknown_type`` or ``unsupported_version``.
    """
    try:
        d = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise ProtocolError("bad_json", f"a text message must be one JSON object ({exc})") \
            from None
    if not isinstance(d, dict):
        raise _bad(f"a text message must be a JSON object, got {type(d).__name__}")
    kind = d.get("type")
    if kind not in MESSAGE_TYPES:
        raise ProtocolError("unknown_type", f"unknown message type {kind!r}; expected one of "
                                            f"{', '.join(MESSAGE_TYPES)}")
    allowed = _START_FIELDS if kind == "start" else _CONTROL_FIELDS[kind]
    extra = sorted(set(d) - allowed)
    if extra:
        raise _bad(f"'{kind}' message has unknown field(s) {extra}; allowed: {sorted(allowed)}")
    if kind == "start":
        return kind, {"start": _parse_start(d, policies)}
    if kind == "press":
        label = d.get("label")
        if label not in LABELS:
            raise _bad(f"press 'label' must be one of {', '.join(LABELS)}, got {label!r}")
        scope = d.get("scope", "context")
        if scope not in SCOPES:
            raise _bad(f"press 'scope' must be one of {', '.join(SCOPES)}, got {scope!r}")
        return kind, {"label": label, "frame": _int(d, "frame", 0, 2**32 - 1),
                      "id": _client_id(d), "scope": scope, **_character(d)}
    if kind == "undo":
        return kind, {"id": _client_id(d), **_character(d)}
    if kind == "save":
        return kind, {"id": _client_id(d)}
    return kind, {}


def _character(d: dict) -> dict[str, int]:
    """The optional ``character`` of a press or undo (audience mode: which character; absent:
    every character)."""
    if "character" not in d:
        return {}
    return {"character": _int(d, "character", 0, MAX_CHARACTERS - 1)}


def _parse_start(d: dict, policies: tuple[str, ...]) -> Start:
    version = d.get("protocol")
    if version not in SUPPORTED_VERSIONS or isinstance(version, bool):
        raise ProtocolError("unsupported_version",
                            f"protocol version {version!r} is not supported; this server "
                            f"speaks {', '.join(map(str, SUPPORTED_VERSIONS))}")
    mode = d.get("mode", "live")
    if mode not in MODES:
        raise _bad(f"'mode' must be one of {', '.join(MODES)}, got {mode!r}")
    policy = d.get("policy", "value")
    if policy not in policies:
        raise _bad(f"'policy' must be one of {', '.join(policies)}, got {policy!r}")
    seed = _int(d, "seed", 0, 2**63 - 1, 0)
    raw = _bool(d, "raw_features", True)
    trans = _bool(d, "joint_translations", False)
    per = d.get("frame_messages", "each")
    if per not in FRAME_MESSAGES:
        raise _bad(f"'frame_messages' must be one of {', '.join(FRAME_MESSAGES)}, got {per!r}")
    if per != "each" and mode != "live":
        raise _bad("'frame_messages' is only used in live mode (an audience's messages hold "
                   "every frame of a block already)")
    if mode == "watch":
        for k in ("sample_rate", "channels", "format", "channel", "seed", "policy",
                  "characters"):
            if k in d:
                raise _bad(f"'{k}' is not used in watch mode (the server's --play session "
                           "sets it)")
        return Start(mode=mode, raw_features=raw, joint_translations=trans)
    rate = d.get("sample_rate")
    if (isinstance(rate, bool) or not isinstance(rate, int | float) or not math.isfinite(rate)
            or not MIN_RATE <= rate <= MAX_RATE):
        raise _bad(f"'sample_rate' must be a number of Hz in {MIN_RATE:g}..{MAX_RATE:g}, got "
                   f"{rate!r}")
    channels = _int(d, "channels", 1, MAX_CHANNELS, 1)
    fmt = d.get("format", "int16")
    if fmt not in SAMPLE_FORMATS:
        raise _bad(f"'format' must be one of {', '.join(SAMPLE_FORMATS)}, got {fmt!r}")
    channel = _int(d, "channel", 0, channels - 1)
    if "characters" in d and mode != "audience":
        raise _bad("'characters' is only used in audience mode")
    characters = _int(d, "characters", 1, MAX_CHARACTERS, 1)
    return Start(mode=mode, sample_rate=float(rate), channels=channels, format=fmt,
                 channel=channel, policy=policy, seed=seed, raw_features=raw,
                 joint_translations=trans, characters=characters, frame_messages=per)


def decode_audio(data: bytes, start: Start) -> np.ndarray:
    """PCM bytes of a binary audio message -> float samples ``(n, channels)`` in [-1, 1].

    int16 is scaled by 1/32768 (what libsndfile does when it reads a 16-bit WAV as float, so
    a WAV streamed live gives the same samples as read from disk); float32 is widened.

    Raises
    ------
    ProtocolError
        ``bad_audio`` when the bytes are not a whole number of sample frames or hold NaN or
        infinite values.
    """
    dtype, size, scale = SAMPLE_FORMATS[start.format]
    step = size * start.channels
    if len(data) % step:
        raise ProtocolError("bad_audio", f"an audio message must hold whole sample frames of "
                                         f"{step} bytes ({start.channels} channel(s) of "
                                         f"{start.format}), got {len(data)} bytes")
    x = np.frombuffer(data, dtype=dtype).astype(np.float64)
    if scale != 1.0:
        x /= scale
    elif not np.all(np.isfinite(x)):
        raise ProtocolError("bad_audio", "audio holds NaN or infinite samples")
    return x.reshape(-1, start.channels)


# ---------------------------------------------------------------------- frames
FLAG_DECISION, FLAG_TRANSITION, FLAG_GESTURE, FLAG_TRANSLATIONS = 1, 2, 4, 8


def frame_dtype(n_joints: int, n_features: int = 0, translations: bool = False) -> np.dtype:
    """The numpy record of one binary frame message (the table of :func:`_frame_dtype`;
    one dtype per layout, made once)."""
    return _frame_dtype(int(n_joints), int(n_features), bool(translations))


@functools.lru_cache(maxsize=64)
def _frame_dtype(n_joints: int, n_features: int, translations: bool) -> np.dtype:
    """The numpy record of one binary frame message (little-endian, no padding).

    ===== ======== =============================================================
    byte  type     field
    ===== ======== =============================================================
    0     uint8    kind: 1 (frame)
    1     uint8    flags: 1 decision, 2 transition edge, 4 gesture, 8 translations
    2     uint16   J, number of joints
    4     uint32   frame index (time = index / fps)
    8     float64  time_s
    16    int32    edge
    20    int32    node (where the edge was chosen)
    24    int32    feature combination
    28    int32    gesture id (-1: none)
    32    uint16   D, number of raw features at the end (0: none)
    34    uint16   character (audience mode; 0 otherwise)
    36    float32  root position x, y, z
    48    float32  J x (w, x, y, z) local joint rotations
    ...   float32  J x (x, y, z) local joint translations (only with flag 8)
    ...   float32  D raw voice features
    ===== ======== =============================================================
    """
    J, D = int(n_joints), int(n_features)
    fields: list[tuple] = [("kind", "u1"), ("flags", "u1"), ("joints", "<u2"), ("index", "<u4"),
                           ("time_s", "<f8"), ("edge", "<i4"), ("node", "<i4"),
                           ("combination", "<i4"), ("gesture", "<i4"), ("n_features", "<u2"),
                           ("character", "<u2"), ("root", "<f4", (3,)),
                           ("rotations", "<f4", (J, 4))]
    if translations:
        fields.append(("translations", "<f4", (J, 3)))
    if D:
        fields.append(("features", "<f4", (D,)))
    dt = np.dtype(fields)
    if dt.itemsize != FRAME_HEADER_BYTES + 16 * J + (12 * J if translations else 0) + 4 * D:
        raise KinesicsError("internal: frame layout has padding")  # pragma: no cover
    return dt


def encode_frames(block, raw_features: bool = True, translations: bool = False,
                  character: int = 0) -> list[bytes]:
    """One binary message per frame of a :class:`~kinesics.runtime.FrameBlock` (tagged with
    ``character``, the character's number in audience mode)."""
    raw = encode_block(block, raw_features, translations, character)
    n = len(block)
    if n == 0:
        return []
    size = len(raw) // n
    return [raw[i * size:(i + 1) * size] for i in range(n)]


def encode_block(block, raw_features: bool = True, translations: bool = False,
                 character: int = 0) -> bytes:
    """Every frame of a block as consecutive frame records (:func:`encode_frames` joined:
    what an audience-mode message holds of one character)."""
    n = len(block)
    if n == 0:
        return b""
    J = block.rotations.shape[1]
    feats = block.features if raw_features else None
    D = 0 if feats is None else feats.shape[1]
    rec = np.zeros(n, dtype=frame_dtype(J, D, translations))
    rec["kind"] = FRAME_KIND
    flags = block.decision.astype(np.uint8) * FLAG_DECISION
    flags |= (np.asarray(block.kind) == 1).astype(np.uint8) * FLAG_TRANSITION
    gest = block.gesture if block.gesture is not None else np.full(n, -1)
    flags |= (gest >= 0).astype(np.uint8) * FLAG_GESTURE
    if translations:
        flags |= FLAG_TRANSLATIONS
        rec["translations"] = block.translations
    rec["flags"] = flags
    rec["joints"] = J
    idx = block.start + np.arange(n)
    rec["index"] = idx
    rec["time_s"] = idx / block.fps
    rec["edge"] = block.edge
    rec["node"] = block.node
    rec["combination"] = block.combination
    rec["gesture"] = gest
    rec["n_features"] = D
    rec["character"] = character
    rec["root"] = block.translations[:, 0]
    rec["rotations"] = block.rotations
    if D:
        rec["features"] = feats
    return rec.tobytes()


def decode_frames(messages: list[bytes] | bytes) -> np.ndarray:
    """Binary frame messages -> one record array (fields of :func:`frame_dtype`); every
    message holds whole frames of one layout (one each, or a block's with
    ``frame_messages: "block"``). For Python clients and tests."""
    msgs = [messages] if isinstance(messages, bytes | bytearray | memoryview) else messages
    if not msgs:
        return np.zeros(0, dtype=frame_dtype(0))
    head = bytes(msgs[0][:FRAME_HEADER_BYTES])
    if len(head) < FRAME_HEADER_BYTES or head[0] != FRAME_KIND:
        raise KinesicsError("not a frame message (kind byte is not 1 or too short)")
    flags = head[1]
    J = int.from_bytes(head[2:4], "little")
    D = int.from_bytes(head[32:34], "little")
    dt = frame_dtype(J, D, bool(flags & FLAG_TRANSLATIONS))
    bad = [len(m) for m in msgs if not len(m) or len(m) % dt.itemsize]
    if bad:
        raise KinesicsError(f"frame messages of unequal layout: a message of {bad[0]} bytes "
                            f"where frames are {dt.itemsize} bytes")
    return np.frombuffer(b"".join(bytes(m) for m in msgs), dtype=dt)


def split_frames(message: bytes) -> list[bytes]:
    """An audience-mode binary message (the frames of one audio block for every character,
    records back to back, each self-describing by its J, D and flags) -> one message per
    frame, for :func:`decode_frames`."""
    data = bytes(message)
    out, o = [], 0
    while o < len(data):
        head = data[o:o + FRAME_HEADER_BYTES]
        if len(head) < FRAME_HEADER_BYTES or head[0] != FRAME_KIND:
            raise KinesicsError(f"not a frame record at byte {o} of {len(data)}")
        J = int.from_bytes(head[2:4], "little")
        D = int.from_bytes(head[32:34], "little")
        size = frame_dtype(J, D, bool(head[1] & FLAG_TRANSLATIONS)).itemsize
        if o + size > len(data):
            raise KinesicsError(f"truncated frame record at byte {o} of {len(data)}")
        out.append(data[o:o + size])
        o += size
    return out
