"""Synthetic test signals with a known answer."""

from __future__ import annotations

import numpy as np


def harmonic(f0: float, seconds: float, sr: float = 16000.0, peak: float = 0.5,
             n_harmonics: int = 12) -> np.ndarray:
    """A periodic signal of fundamental ``f0`` Hz: harmonics with 1/h amplitudes, peak ``peak``."""
    t = np.arange(int(round(seconds * sr))) / sr
    x = np.zeros_like(t)
    for h in range(1, n_harmonics + 1):
        if h * f0 < 0.45 * sr:
            x += np.sin(2 * np.pi * h * f0 * t + 0.3 * h) / h
    return peak * x / np.max(np.abs(x))


def pulse_train(f0: float, seconds: float, sr: float = 16000.0, peak: float = 0.5) -> np.ndarray:
    """Band-limited impulses every 1/f0 s (sum of equal-amplitude harmonics below 0.45 sr)."""
    t = np.arange(int(round(seconds * sr))) / sr
    x = np.zeros_like(t)
    h = 1
    while h * f0 < min(0.45 * sr, 4000.0):
        x += np.cos(2 * np.pi * h * f0 * t)
        h += 1
    return peak * x / np.max(np.abs(x))


def sine(freq: float, seconds: float, sr: float = 16000.0, amp: float = 0.1) -> np.ndarray:
    t = np.arange(int(round(seconds * sr))) / sr
    return amp * np.sin(2 * np.pi * freq * t)


def glide(f_start: float, st_per_s: float, seconds: float, sr: float = 16000.0,
          peak: float = 0.5, n_harmonics: int = 8) -> np.ndarray:
    """A harmonic signal whose F0 moves linearly in semitones: ``f_start * 2^(g t / 12)`` Hz at
    time ``t`` for ``g = st_per_s`` (phase-continuous), peak ``peak``."""
    t = np.arange(int(round(seconds * sr))) / sr
    f0 = f_start * 2.0 ** (st_per_s * t / 12.0)
    phase = 2 * np.pi * np.cumsum(f0) / sr
    x = np.zeros_like(t)
    for h in range(1, n_harmonics + 1):
        x += np.where(h * f0 < 0.45 * sr, np.sin(h * phase + 0.3 * h) / h, 0.0)
    return peak * x / np.max(np.abs(x))
