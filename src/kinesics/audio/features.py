"""FeatureTrack: per-frame feature vectors that carry their own time axis."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kinesics.errors import AudioError, KinesicsError

#: Rounding tolerance of every frame/sample conversion (so that e.g. 1 s at 16 kHz is exactly
#: 30 frames at 30 fps although ``16000 * 30 / 16000`` may land a hair below 30 in floats).
FRAME_EPS = 1e-9


def n_frames_for(n_samples: int, sample_rate: float, fps: float) -> int:
    """Number of feature frames for ``n_samples`` of audio: ``floor(n * fps / sr + eps)``.

    Frame ``i`` sits at time ``i / fps``; it exists once the audio reaches that time.
    """
    return int(math.floor(n_samples * float(fps) / float(sample_rate) + FRAME_EPS))


def samples_at_frames(frames: np.ndarray, fps: float, sample_rate: float) -> np.ndarray:
    """Input samples available at frame times ``i / fps``: ``floor(i * sr / fps + eps)``
    (frame ``i`` exists once this many samples have arrived)."""
    i = np.asarray(frames, dtype=np.float64)
    return np.floor(i * (float(sample_rate) / float(fps)) + FRAME_EPS).astype(np.int64)


def n_samples_for_frames(n_frames: int, fps: float, sample_rate: float) -> int:
    """Fewest samples at ``sample_rate`` whose frame count (:func:`n_frames_for`) is
    ``n_frames``."""
    n_frames = int(n_frames)
    if n_frames <= 0:
        return 0
    n = max(0, int(math.ceil((n_frames - FRAME_EPS) * float(sample_rate) / float(fps))))
    while n > 0 and n_frames_for(n - 1, sample_rate, fps) >= n_frames:
        n -= 1
    while n_frames_for(n, sample_rate, fps) < n_frames:
        n += 1
    return n


@dataclass(frozen=True, eq=False)
class FeatureTrack:
    """Feature vectors on a regular time axis.

    Parameters
    ----------
    values : ndarray, shape (T, D), float64
        One row per frame, one column per feature. Read-only.
    names : tuple of str, length D
        Column names (pitch dimensions start with ``"pitch"``, intensity ones with
        ``"intensity"``).
    fps : float
        Frames per second.
    start_s : float
        Time of frame 0 in seconds; frame ``i`` is at ``start_s + i / fps``.
    """

    values: np.ndarray
    names: tuple[str, ...]
    fps: float
    start_s: float = 0.0

    def __post_init__(self) -> None:
        v = np.array(self.values, dtype=np.float64, copy=True)
        names = tuple(str(n) for n in self.names)
        if v.ndim == 1 and v.size == 0:
            v = v.reshape(0, len(names))
        if v.ndim != 2 or v.shape[1] != len(names):
            raise KinesicsError(f"FeatureTrack values must have shape (T, {len(names)}) for "
                                f"names {names}, got {v.shape}")
        if len(set(names)) != len(names):
            raise KinesicsError(f"FeatureTrack names must be distinct, got {names}")
        fps = float(self.fps)
        if not math.isfinite(fps) or fps <= 0:
            raise KinesicsError(f"FeatureTrack fps must be positive, got {self.fps!r}")
        if not np.all(np.isfinite(v)):
            raise KinesicsError("FeatureTrack values hold NaN or infinity")
        v.setflags(write=False)
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "fps", fps)
        object.__setattr__(self, "start_s", float(self.start_s))

    @classmethod
    def _made(cls, values: np.ndarray, names: tuple[str, ...], fps: float, start_s: float
              ) -> FeatureTrack:
        """A track of values this package has just computed (float64 ``(T, D)``, finite,
        owned by no one else) and checked names: the checks of a user's track skipped (a
        live block's features are made ten times a second per session)."""
        values.setflags(write=False)
        track = object.__new__(cls)
        object.__setattr__(track, "values", values)
        object.__setattr__(track, "names", names)
        object.__setattr__(track, "fps", float(fps))
        object.__setattr__(track, "start_s", float(start_s))
        return track

    @property
    def n_frames(self) -> int:
        """Number of frames ``T``."""
        return int(self.values.shape[0])

    @property
    def n_features(self) -> int:
        """Number of features ``D``."""
        return int(self.values.shape[1])

    @property
    def duration_s(self) -> float:
        """``T / fps`` seconds."""
        return self.n_frames / self.fps

    def __len__(self) -> int:
        return self.n_frames

    def times_s(self) -> np.ndarray:
        """Time of every frame in seconds, shape ``(T,)``: ``start_s + arange(T) / fps``."""
        return self.start_s + np.arange(self.n_frames) / self.fps

    def index(self, name: str) -> int:
        """Column index of feature ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise AudioError(f"no feature named {name!r}; the track has "
                             f"{', '.join(self.names)}") from None

    def column(self, name: str) -> np.ndarray:
        """Values of feature ``name``, shape ``(T,)`` (read-only view)."""
        return self.values[:, self.index(name)]

    def select(self, names: Sequence[str]) -> FeatureTrack:
        """A track with only the given columns, in that order."""
        idx = [self.index(n) for n in names]
        return FeatureTrack(self.values[:, idx], tuple(names), self.fps, self.start_s)

    def __getitem__(self, key: slice) -> FeatureTrack:
        """Frames ``key`` (a slice with step 1 or None) as a new track with its start time."""
        if isinstance(key, int | np.integer):
            k = int(key) % max(self.n_frames, 1)
            key = slice(k, k + 1)
        if not isinstance(key, slice):
            raise KinesicsError("FeatureTrack can only be sliced with a slice or an int")
        start, stop, step = key.indices(self.n_frames)
        if step != 1:
            raise KinesicsError("FeatureTrack slices must have step 1 (the frame rate is fixed)")
        stop = max(stop, start)
        return FeatureTrack(self.values[start:stop], self.names, self.fps,
                            self.start_s + start / self.fps)

    @staticmethod
    def concatenate(tracks: Sequence[FeatureTrack]) -> FeatureTrack:
        """Consecutive tracks (same names and fps) joined; the first one's start time is kept."""
        if not tracks:
            raise KinesicsError("nothing to concatenate")
        first = tracks[0]
        for t in tracks[1:]:
            if t.names != first.names or t.fps != first.fps:
                raise KinesicsError("tracks to concatenate must share names and fps")
        return FeatureTrack(np.concatenate([t.values for t in tracks], axis=0), first.names,
                            first.fps, first.start_s)
