"""kinesics.serve: the live server (optional extra ``kinesics[live]``).

Thin asyncio adapters around :class:`kinesics.runtime.ListenerSession`:

- :mod:`~kinesics.serve.protocol`: the wire protocol (message checks, PCM decoding, the binary
  frame layout); ``docs/protocol.md`` specifies it for clients in any language.
- :mod:`~kinesics.serve.feedback`: which decision a press rates (:func:`attribute`, the one
  replaceable rule) and the fsynced JSONL feedback log (:func:`read_feedback_log` replays it).
- :mod:`~kinesics.serve.live`: the server's model and sessions, refinement in the background.
- :mod:`~kinesics.serve.vmc`: VMC (OSC over UDP) output for Unity humanoid avatars.
- :mod:`~kinesics.serve.play`: a file streamed as if live.
- :mod:`~kinesics.serve.audience`: one voice, many listeners (the server's models as a
  :class:`~kinesics.serve.audience.Cast`, an audience connection's characters, VMC per
  character).
- :mod:`~kinesics.serve.builtin`: the built-in listeners ``kinesics serve`` plays without a
  model, trained on first use and cached.
- :mod:`~kinesics.serve.app`: Starlette routes and the uvicorn run loop (``kinesics serve``).

Only ``app`` needs the web packages (Starlette, uvicorn) and ``vmc`` python-osc; this package
imports neither at import time, so ``kinesics refine --log`` works without the extra.
"""

from kinesics.serve.feedback import (
    DEFAULT_REACTION_S,
    FeedbackLog,
    Press,
    SessionLog,
    attribute,
    read_feedback_log,
)
from kinesics.serve.protocol import PROTOCOL_VERSION, ProtocolError

__all__ = [
    "DEFAULT_REACTION_S",
    "PROTOCOL_VERSION",
    "FeedbackLog",
    "Press",
    "ProtocolError",
    "SessionLog",
    "attribute",
    "read_feedback_log",
]
