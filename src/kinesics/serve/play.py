"""``--play FILE``: an audio file streamed into a server session as if it were live."""

from __future__ import annotations

import asyncio
from pathlib import Path

from kinesics.errors import AudioError
from kinesics.serve.live import LiveModel, LiveSession
from kinesics.serve.protocol import Start

__all__ = ["open_play_audience", "open_play_session", "play_audience", "play_file"]


def _info(path: str | Path):
    import soundfile as sf

    name = str(path)
    if not Path(name).is_file():
        raise AudioError(f"{name}: no such file")
    try:
        return sf.info(name)
    except (sf.LibsndfileError, RuntimeError, TypeError, ValueError, OSError) as exc:
        raise AudioError(f"{name}: cannot read it as audio ({exc})") from None


def open_play_session(live: LiveModel, path: str | Path, policy: str = "value",
                      seed: int = 0) -> LiveSession:
    """The server's play session for an audio file (checked: readable, not empty)."""
    info = _info(path)
    if info.frames == 0:
        raise AudioError(f"{path}: the file holds no audio samples")
    start = Start(mode="live", sample_rate=float(info.samplerate), channels=int(info.channels),
                  format="float32", policy=policy, seed=seed)
    return live.open_session(start, play=True)


async def play_file(live: LiveModel, ls: LiveSession, path: str | Path, speed: float = 1.0,
                    loop_file: bool = False) -> int:
    """Feed ``path`` into ``ls`` in real time (``speed`` times faster), one frame's worth of
    samples at a time, each at the wall-clock time its last sample would have been heard;
    the session's subscribers get the frames as they are made. Returns the samples fed.

    With ``loop_file`` the file starts again at its end (the session goes on: the audio is
    one continuous stream). Otherwise the session ends when the file does.
    """
    sr = float(ls.start.sample_rate)
    block = max(1, int(round(sr / live.runtime.fps)))
    fed, done = await _pace(path, sr, block, speed, loop_file, ls.push, lambda: ls.closed)
    if done:
        ls.end("end of the played file")
        live.close_session(ls)
    return fed


def open_play_audience(cast, path: str | Path, characters: int, policy: str = "value",
                       seed: int = 0):
    """An audience of ``characters`` listening to the file (no client: its characters go to
    VMC receivers), as :class:`~kinesics.serve.audience.AudienceStream`."""
    from kinesics.serve.audience import AudienceStream

    info = _info(path)
    if info.frames == 0:
        raise AudioError(f"{path}: the file holds no audio samples")
    start = Start(mode="audience", sample_rate=float(info.samplerate),
                  channels=int(info.channels), format="float32", policy=policy, seed=seed,
                  characters=int(characters))
    stream = AudienceStream(cast, start, None, play=True)
    stream.attach()
    return stream


async def play_audience(stream, path: str | Path, speed: float = 1.0,
                        loop_file: bool = False) -> int:
    """:func:`play_file` for an audience: the file, in real time, to every character."""
    sr = float(stream.start.sample_rate)
    block = max(1, int(round(sr / stream.cast.primary.runtime.fps)))

    async def push(x):
        stream.push(x)

    fed, done = await _pace(path, sr, block, speed, loop_file, push, lambda: stream.ended)
    if done:
        stream.end("end of the played file")
        stream.close()
    return fed


async def _pace(path, sr: float, block: int, speed: float, loop_file: bool, push,
                closed) -> tuple[int, bool]:
    """Read ``path`` in blocks and ``await push(x)`` each at the wall-clock time its last
    sample would have been heard; (samples fed, whether the file ended: not ``closed()``)."""
    import soundfile as sf

    if not speed > 0:
        raise AudioError(f"--speed must be positive, got {speed!r}")
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    fed = 0
    try:
        while True:
            with sf.SoundFile(str(path)) as fh:
                while True:
                    x = fh.read(block, dtype="float64", always_2d=True)
                    if not len(x):
                        break
                    due = t0 + (fed + len(x)) / sr / speed
                    delay = due - loop.time()
                    # always yield: a file played behind its schedule (a busy machine) must
                    # not starve the other tasks (the VMC senders, the connections)
                    if delay > 0:
                        await asyncio.sleep(delay)
                    if closed():
                        return fed, False
                    await push(x)
                    fed += len(x)
            if not loop_file:
                break
    except sf.LibsndfileError as exc:
        raise AudioError(f"{path}: cannot read it as audio ({exc})") from None
    return fed, True
