"""Streaming prosody: feed audio blocks of any size, get feature frames as soon as they exist."""

from __future__ import annotations

import numpy as np

from kinesics.audio.features import FeatureTrack, n_frames_for, samples_at_frames
from kinesics.audio.io import _check_rate, check_finite, mixdown
from kinesics.audio.prosody import (
    ProsodyConfig,
    _check_fps,
    _plan_for,
    _Segments,
    feature_names,
    integrator_for,
)
from kinesics.errors import AudioError


class StreamingExtractor:
    """Live counterpart of :func:`kinesics.audio.extract_features`, with identical values.

    Parameters
    ----------
    sample_rate : float
        Hz of the blocks that will be pushed.
    fps : float
        Frame rate of the features.
    config : ProsodyConfig or None
        Defaults to ``ProsodyConfig()``.
    channel : int or None
        For multi-channel blocks ``(n, C)``: ``None`` mixes down, an index picks a channel.

    Notes
    -----
    Runs the same fixed segments as the batch extractor, each as soon as its last sample has
    arrived (see :mod:`kinesics.audio.prosody`). Frame ``i`` (time ``i / fps``) is returned by
    the :meth:`push` that brings the audio past that time: it needs no future audio. Its values
    describe the audio up to ``latency_s`` before its time, ``latency_s`` in
    ``[lookahead, lookahead + hop]`` (about 0.05-0.55 s with the default config). The cost is
    one Praat call per ``hop_s`` of audio, done by the push that completes a segment.

    Memory stays bounded: old samples and sums are dropped as the stream advances. What is
    kept of the analysis frames is what the statistics reach back to (``memory_s`` of
    :func:`~kinesics.audio.describe_latency`): the longest window with the paper bank, the
    look-back (``lookback_s``, 30 s: under 1 MB) with the rich bank.
    """

    def __init__(self, sample_rate: float, fps: float, config: ProsodyConfig | None = None,
                 channel: int | None = None):
        self.config = config or ProsodyConfig()
        self.fps = _check_fps(fps)
        self._plan = _plan_for(_check_rate(sample_rate, None), self.config)
        self.sample_rate = self._plan.sample_rate
        self.channel = channel
        self._seg = _Segments(self._plan)
        self._buf = np.zeros(max(4096, 2 * self._plan.length * self._plan.q))
        self._buf_start = 0  # absolute index of _buf[0]
        self._buf_len = 0  # valid samples in _buf
        self._received = 0
        self._next_frame = 0
        self._integrator = (integrator_for(self.config, self.fps)
                            if self.config.bank == "rich" else None)

    # ---------------------------------------------------------------- properties
    @property
    def n_samples(self) -> int:
        """Samples pushed so far."""
        return self._received

    @property
    def n_frames(self) -> int:
        """Frames emitted so far."""
        return self._next_frame

    @property
    def latency_s(self) -> tuple[float, float]:
        """Range of the features' delay behind their frame time, seconds ``(min, max)``."""
        p = self._plan
        return p.lookahead_s, p.lookahead_s + p.hop_time

    # ---------------------------------------------------------------- feeding
    def push(self, block: np.ndarray) -> FeatureTrack:
        """Add samples; return the frames completed by them (possibly none).

        Parameters
        ----------
        block : array_like, shape (n,) or (n, C)
            Float samples in [-1, 1] at ``sample_rate``; any ``n >= 0``.

        Returns
        -------
        FeatureTrack
            The new frames only, ``start_s`` = time of the first of them.
        """
        x = mixdown(np.asarray(block, dtype=np.float64).reshape(-1) if np.ndim(block) == 0
                    else block, self.channel)
        check_finite(x, self.sample_rate)
        # append the block's samples to the buffer
        if self._buf_len + len(x) > len(self._buf):
            grown = np.zeros(max(2 * len(self._buf), self._buf_len + len(x)))
            grown[:self._buf_len] = self._buf[:self._buf_len]
            self._buf = grown
        self._buf[self._buf_len:self._buf_len + len(x)] = x
        self._buf_len += len(x)
        self._received += len(x)
        # run every segment whose audio is complete
        plan, seg = self._plan, self._seg
        while plan.need(seg.k + 1) <= self._received:
            start, stop = plan.input_range(seg.k + 1)
            seg.analyse(self._slice(start, stop))
        self._drop_old_samples()
        return self._emit()

    def flush(self) -> FeatureTrack:
        """Frames still pending at the end of the stream.

        Every frame is emitted by the push that reaches its time, so this is always empty; it
        exists so that callers need not know that. The extractor can still be pushed to.
        """
        return self._emit()

    # ---------------------------------------------------------------- internals
    def _slice(self, start: int, stop: int) -> np.ndarray:
        if start < self._buf_start and stop > 0 and self._buf_start > 0 \
                and start > -1:  # pragma: no cover - the buffer never drops needed samples
            raise AudioError("internal error: streaming buffer dropped needed samples")
        out = np.zeros(stop - start)
        lo = max(start, self._buf_start)
        hi = stop
        if hi > lo:
            a = lo - self._buf_start
            out[lo - start:] = self._buf[a:a + hi - lo]
        return out

    def _drop_old_samples(self) -> None:
        start, _ = self._plan.input_range(self._seg.k + 1)
        drop = start - self._buf_start
        if drop > len(self._buf) // 2:
            keep = self._buf_len - drop
            self._buf[:keep] = self._buf[drop:self._buf_len]
            self._buf_start += drop
            self._buf_len = keep

    def _emit(self) -> FeatureTrack:
        t = n_frames_for(self._received, self.sample_rate, self.fps)
        first = self._next_frame
        if t <= first:
            names = feature_names(self.config)
            return FeatureTrack(np.zeros((0, len(names))), names, self.fps, first / self.fps)
        counts = samples_at_frames(np.arange(first, t), self.fps, self.sample_rate)
        kf = self._plan.complete_segments(counts)
        values = self._seg.stats(kf, np.arange(first, t) / self.fps)
        if self._integrator is not None:
            values = np.concatenate([values, self._integrator.push(values)], axis=1)
        self._next_frame = t
        self._seg.trim(int(kf[-1]))
        return FeatureTrack(values, feature_names(self.config), self.fps, first / self.fps)
