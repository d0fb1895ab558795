"""Audio in: WAV/FLAC/OGG files through ``soundfile``, or arrays, as one mono float64 signal."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from kinesics.errors import AudioError


def _where(path: str | None) -> str:
    return f"{path}: " if path else ""


def mixdown(samples: np.ndarray, channel: int | None = None, path: str | None = None) -> np.ndarray:
    """One channel of ``samples``: the mean of all channels, or channel ``channel``.

    Parameters
    ----------
    samples : ndarray, shape (N,) or (N, C)
        Mono samples, or ``C`` channels in columns.
    channel : int or None
        ``None`` mixes all channels down (their mean); ``0 <= channel < C`` picks one.
    path : str or None
        Named in error messages.

    Returns
    -------
    ndarray, shape (N,), float64
        A new array. The mean is computed column by column in a fixed order so that it gives
        bit-identical values however the signal is cut into blocks.
    """
    x = np.asarray(samples, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise AudioError(f"{_where(path)}expected samples of shape (N,) or (N, channels), "
                         f"got shape {x.shape}")
    n_ch = x.shape[1]
    if n_ch == 0:
        raise AudioError(f"{_where(path)}the audio has no channel")
    if channel is not None:
        if isinstance(channel, bool) or not isinstance(channel, int | np.integer):
            raise AudioError(f"{_where(path)}channel must be an integer, got {channel!r}")
        if not 0 <= int(channel) < n_ch:
            raise AudioError(f"{_where(path)}channel {channel} does not exist: the audio has "
                             f"{n_ch} channel(s), numbered 0 to {n_ch - 1}")
        return np.array(x[:, int(channel)], dtype=np.float64)
    if n_ch == 1:
        return np.array(x[:, 0], dtype=np.float64)
    out = np.array(x[:, 0], dtype=np.float64)
    for c in range(1, n_ch):
        out += x[:, c]
    out /= n_ch
    return out


def check_finite(samples: np.ndarray, sample_rate: float, path: str | None = None) -> None:
    """Raise :class:`AudioError` if ``samples`` holds NaN or infinity (says where)."""
    bad = ~np.isfinite(samples)
    if bad.any():
        first = int(np.argmax(bad))
        raise AudioError(f"{_where(path)}{int(bad.sum())} non-finite sample(s) (NaN or "
                         f"infinity), the first at {first / sample_rate:.3f} s (sample {first}); "
                         "repair or re-export the audio")


def _check_rate(sample_rate: float, path: str | None) -> float:
    try:
        sr = float(sample_rate)
    except (TypeError, ValueError):
        raise AudioError(f"{_where(path)}sample rate must be a number, got "
                         f"{sample_rate!r}") from None
    if not np.isfinite(sr) or sr <= 0:
        raise AudioError(f"{_where(path)}sample rate must be positive, got {sample_rate!r}")
    return sr


@dataclass(frozen=True, eq=False)
class Audio:
    """A mono audio signal.

    Parameters
    ----------
    samples : ndarray, shape (N,), float64
        Samples, nominally in [-1, 1] (integer files are scaled to it; float files are kept as
        stored, so they may exceed it slightly). Read-only.
    sample_rate : float
        Samples per second (Hz).
    path : str or None
        The file it was read from, if any.

    Notes
    -----
    Sample ``n`` covers the time ``[n / sample_rate, (n + 1) / sample_rate)`` seconds.
    """

    samples: np.ndarray
    sample_rate: float
    path: str | None = None

    def __post_init__(self) -> None:
        sr = _check_rate(self.sample_rate, self.path)
        x = np.array(self.samples, dtype=np.float64, copy=True)
        if x.ndim != 1:
            raise AudioError(f"{_where(self.path)}Audio samples must have shape (N,), got "
                             f"{x.shape}; use Audio.from_array to mix channels down")
        if x.size == 0:
            raise AudioError(f"{_where(self.path)}the audio is empty (0 samples)")
        check_finite(x, sr, self.path)
        x.setflags(write=False)
        object.__setattr__(self, "samples", x)
        object.__setattr__(self, "sample_rate", sr)

    @classmethod
    def from_array(cls, samples: np.ndarray, sample_rate: float, channel: int | None = None,
                   path: str | None = None) -> Audio:
        """Audio from an array of shape ``(N,)`` or ``(N, C)`` (channels mixed down or picked).

        Parameters
        ----------
        samples : array_like, shape (N,) or (N, C)
            Float samples in [-1, 1].
        sample_rate : float
            Hz.
        channel : int or None
            ``None`` mixes the channels down to their mean; an index picks one.
        path : str or None
            Recorded as the source.
        """
        _check_rate(sample_rate, path)
        return cls(mixdown(samples, channel, path), sample_rate, path)

    @property
    def n_samples(self) -> int:
        """Number of samples ``N``."""
        return int(self.samples.shape[0])

    @property
    def duration_s(self) -> float:
        """Length in seconds, ``N / sample_rate``."""
        return self.n_samples / self.sample_rate

    def __len__(self) -> int:
        return self.n_samples


def read_audio(path: str | os.PathLike, channel: int | None = None, *,
               min_duration_s: float = 0.0) -> Audio:
    """Read an audio file (WAV, FLAC, OGG, ... whatever libsndfile reads) as mono float64.

    Parameters
    ----------
    path : path
        The file. Any sample rate; 8, 16, 24, 32-bit integer or 32/64-bit float samples.
    channel : int or None
        ``None`` (default) mixes all channels down to their mean; ``N`` picks channel ``N``
        (0-based), e.g. one speaker of a two-channel conversation.
    min_duration_s : float
        Refuse files shorter than this many seconds (0: any non-empty file).

    Returns
    -------
    Audio
        ``samples (N,)`` in [-1, 1] (integers are scaled by soundfile), ``sample_rate`` in Hz.

    Raises
    ------
    AudioError
        Missing file, unreadable or unknown format, empty file, a file shorter than
        ``min_duration_s``, a channel that does not exist, NaN or infinite samples. The message
        names the file.
    """
    import soundfile as sf

    from kinesics.fileio import check_input_file

    name = str(check_input_file(path, AudioError, "WAV, FLAC or OGG audio file"))
    try:
        data, sr = sf.read(name, dtype="float64", always_2d=True)
    except (sf.LibsndfileError, RuntimeError, TypeError, ValueError, OSError) as exc:
        raise AudioError(f"{name}: cannot read it as audio ({exc}); expected a WAV, FLAC or OGG "
                         "file that libsndfile can open") from None
    if data.shape[0] == 0:
        raise AudioError(f"{name}: the file holds no audio samples (0 s)")
    audio = Audio(mixdown(data, channel, name), float(sr), name)
    if audio.duration_s < min_duration_s:
        raise AudioError(f"{name}: the audio lasts {audio.duration_s:.3f} s, shorter than the "
                         f"{min_duration_s:g} s required")
    return audio
