"""Streaming prosody: feed audio blocks of any size, get feature frames as soon as they exist."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from kinesics.audio.features import FeatureTrack, n_frames_for, samples_at_frames
from kinesics.audio.io import _check_rate, check_finite, mixdown
from kinesics.audio.prosody import (
    _RUN_SEGMENTS,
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
    columns : sequence of int or None
        Compute only these feature columns (indices into :func:`~kinesics.audio.
        feature_names` of the config) and what they are made from; every column of a group
        none of which is asked for is NaN. The columns computed hold the values they have
        when all are (a live session whose client asks for no raw features computes only what
        its model reads). None: all.
    keep_raw : bool
        Also keep the raw Praat pitch and intensity for :meth:`raw` (the values
        :func:`~kinesics.audio.prosody_frames` gives, which sit on the audio's own time axis and
        so arrive up to a hop plus the look-ahead after their frame).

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
                 channel: int | None = None, keep_raw: bool = False,
                 columns: Sequence[int] | None = None):
        self.config = config or ProsodyConfig()
        self.fps = _check_fps(fps)
        self._plan = _plan_for(_check_rate(sample_rate, None), self.config)
        self.sample_rate = self._plan.sample_rate
        self.channel = channel
        self._seg = _Segments(self._plan, keep_raw=keep_raw)
        self._keep_raw = keep_raw
        self._raw_p = np.zeros(0)  # raw pitch of analysis frames _raw_base, _raw_base + 1, ...
        self._raw_i = np.zeros(0)
        self._raw_base = 0
        self._ended = False
        self._buf = np.zeros(max(4096, 2 * self._plan.length * self._plan.q))
        self._buf_start = 0  # absolute index of _buf[0]
        self._buf_len = 0  # valid samples in _buf
        self._received = 0
        self._next_frame = 0
        self._integrator = (integrator_for(self.config, self.fps)
                            if self.config.bank == "rich" else None)
        self._n_columns = len(feature_names(self.config))
        if columns is not None:
            self._need_columns(columns)

    def _need_columns(self, columns: Sequence[int]) -> None:
        """Set up :attr:`_seg` and the integrator for the columns asked for (``columns``)."""
        D = self._n_columns
        cols = np.asarray(list(columns), dtype=np.int64).reshape(-1)
        if cols.size and (cols.min() < 0 or cols.max() >= D):
            raise AudioError(f"feature columns must lie in 0..{D - 1}, got {cols.tolist()}")
        n_int = self._integrator.n_columns if self._integrator is not None else 0
        need = np.zeros(D - n_int, dtype=bool)
        need[cols[cols < D - n_int]] = True
        if np.any(cols >= D - n_int):
            need[self._integrator.cols] = True  # what the integrated columns average
        else:
            self._integrator = None
        self._seg.need_columns(need)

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
        if self._ended:
            raise AudioError("this stream has ended (end() was called): make a new extractor")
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
        # run every segment whose audio is complete, a run of them at a time
        plan, seg = self._plan, self._seg
        while plan.need(seg.k + 1) <= self._received:
            n = 1
            while n < _RUN_SEGMENTS and plan.need(seg.k + n + 1) <= self._received:
                n += 1
            seg.analyse_run(self._slice(plan.input_range(seg.k + 1)[0],
                                        plan.input_range(seg.k + n)[1]), n)
        self._drop_old_samples()
        return self._emit()

    def end(self) -> None:
        """Declare the end of the stream: with ``keep_raw``, analyse the zero-padded segments
        past the end that the raw values of the last frames need (as the batch extractor
        does), so that :meth:`raw` can give every frame. Pushing afterwards is an error."""
        if self._ended:
            return
        self._ended = True
        if not self._keep_raw:
            return
        plan, seg = self._plan, self._seg
        k_max = max(int(plan.complete_segments(self._received)),
                    int(np.ceil(self._received / self.sample_rate / plan.hop_time + 1e-9)) + 1)
        while seg.k < k_max:
            n = min(_RUN_SEGMENTS, k_max - seg.k)
            seg.analyse_run(self._slice(plan.input_range(seg.k + 1)[0],
                                        plan.input_range(seg.k + n)[1]), n)

    def raw(self, first: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
        """Raw pitch (Hz, NaN where unvoiced) and intensity (dB) at frames ``first`` to
        ``stop - 1``, as far as the audio analysed so far has them (all of them after
        :meth:`end`): each is the analysis frame centred nearest to the frame's time, as in
        :func:`~kinesics.audio.prosody_frames`.

        Call with increasing ``first``: raw values before the last frame returned are dropped.

        Returns
        -------
        pitch_hz, intensity_db : ndarray, shape (n,)
            ``n <= stop - first``: the frames from ``first`` on whose values exist.
        """
        if not self._keep_raw:
            raise AudioError("raw values need StreamingExtractor(keep_raw=True)")
        seg, p = self._seg, self._plan
        if seg.raw_pitch:
            self._raw_p = np.concatenate([self._raw_p, *seg.raw_pitch])
            self._raw_i = np.concatenate([self._raw_i, *seg.raw_intensity])
            seg.raw_pitch.clear()
            seg.raw_intensity.clear()
        j = np.rint((np.arange(first, stop) / self.fps - p.first_centre) / p.dt).astype(np.int64)
        total = self._raw_base + self._raw_p.size
        if self._ended:
            j = np.clip(j, 0, total - 1)
            n = j.size
        else:
            j = np.maximum(j, 0)
            n = int(np.searchsorted(j, total))  # j is non-decreasing
        j = j[:n] - self._raw_base
        out = self._raw_p[j], self._raw_i[j]
        if n:
            drop = int(j[-1])
            if drop > 0:
                self._raw_p, self._raw_i = self._raw_p[drop:], self._raw_i[drop:]
                self._raw_base += drop
        return out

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
        hi = min(stop, self._buf_start + self._buf_len)  # zeros past the end of the stream
        if hi > lo:
            a = lo - self._buf_start
            out[lo - start:hi - start] = self._buf[a:a + hi - lo]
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
        elif values.shape[1] < self._n_columns:  # integrated columns not asked for
            values = np.concatenate([values, np.full((len(values), self._n_columns
                                                      - values.shape[1]), np.nan)], axis=1)
        self._next_frame = t
        self._seg.trim(int(kf[-1]))
        return FeatureTrack._made(values, feature_names(self.config), self.fps,
                                  first / self.fps)


def open_audio_stream(path, channel: int | None = None):
    """Check an audio file for streaming and return its ``soundfile`` info.

    Raises
    ------
    AudioError
        Not a readable regular file (the reason in words), not audio libsndfile can read, no
        samples, or a channel it does not have; the message names the file.
    """
    import soundfile as sf

    from kinesics.fileio import check_input_file

    name = str(check_input_file(path, AudioError, "WAV, FLAC or OGG audio file"))
    try:
        info = sf.info(name)
    except (sf.LibsndfileError, RuntimeError, TypeError, ValueError, OSError) as exc:
        raise AudioError(f"{name}: cannot read it as audio ({exc}); expected a WAV, FLAC or OGG "
                         "file that libsndfile can open") from None
    if int(info.frames) <= 0:
        raise AudioError(f"{name}: the file holds no audio samples (0 s)")
    if channel is not None and not 0 <= channel < info.channels:
        raise AudioError(f"{name}: channel {channel} does not exist; the file has "
                         f"{info.channels} channel(s) (0..{info.channels - 1})")
    return info


def stream_file_features(path, fps: float, config: ProsodyConfig | None = None,
                         channel: int | None = None, block_s: float = 10.0,
                         keep_raw: bool = False):
    """The features of an audio file, read and analysed block by block (memory flat in the
    file's length), with values identical to :func:`~kinesics.audio.features_and_frames`.

    Parameters
    ----------
    path : path
    fps : float
    config : ProsodyConfig, optional
    channel : int, optional
    block_s : float
        Seconds of audio read at a time (10 s: a run of 40 segments analysed together).
    keep_raw : bool
        Also give the raw pitch and intensity of every frame.

    Yields
    ------
    track : FeatureTrack
        The next frames (``start_s`` = time of the first).
    pitch_hz, intensity_db : ndarray, shape (n,), or None
        Their raw values (with ``keep_raw``).

    Raises
    ------
    AudioError
        See :func:`open_audio_stream`; audio shorter than the feature window; NaN or
        infinite samples (the message names the file and the time).
    """
    import soundfile as sf

    config = config or ProsodyConfig()
    info = open_audio_stream(path, channel)
    name = str(path)
    sr = float(info.samplerate)
    if info.frames / sr + 1e-9 < config.window_s:
        raise AudioError(f"{name}: the audio lasts {info.frames / sr:.3f} s, shorter than the "
                         f"{config.window_s:g} s feature window; use a longer recording or a "
                         "shorter window")
    ex = StreamingExtractor(sr, fps, config, channel, keep_raw=keep_raw)
    names = feature_names(config)
    held: list[FeatureTrack] = []  # frames waiting for their raw values
    done = 0

    def ready(final: bool):
        nonlocal held, done
        if not held:
            return
        track = FeatureTrack.concatenate(held) if len(held) > 1 else held[0]
        if not keep_raw:
            held = []
            done += track.n_frames
            yield track, None, None
            return
        p, i = ex.raw(done, done + track.n_frames)
        n = p.size
        if n:
            yield track[:n], p, i
            done += n
        held = [track[n:]] if n < track.n_frames else []
        if final and held:  # pragma: no cover - end() makes every raw value available
            raise AudioError(f"{name}: internal error: raw values missing at the end")

    try:
        for block in sf.blocks(name, blocksize=max(1, int(round(block_s * sr))),
                               dtype="float64", always_2d=True):
            try:
                track = ex.push(block)
            except AudioError as exc:  # NaN samples: name the file and the time
                first = ex.n_samples + int(np.argmax(~np.isfinite(block).all(axis=1)))
                raise AudioError(f"{name}: a non-finite sample (NaN or infinity) at "
                                 f"{first / sr:.3f} s (sample {first}); repair or re-export "
                                 f"the audio ({str(exc).split(':')[0]})") from None
            if track.n_frames:
                held.append(track)
                yield from ready(False)
    except sf.LibsndfileError as exc:
        raise AudioError(f"{name}: cannot read it as audio ({exc})") from None
    ex.end()
    held.append(FeatureTrack(np.zeros((0, len(names))), names, ex.fps, ex.n_frames / ex.fps))
    yield from ready(True)
