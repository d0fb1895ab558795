"""Slow percepts: the 1 s voice statistics integrated over the last seconds of speech.

A listener's posture follows what the voice has been like over the last seconds, and a pause
does not reset that impression. The rich bank's windowed statistics pool the analysis frames
of a longer window; this stage offers the other natural reading: the *moving average* of the
paper's five 1 s statistics over the last ``W`` seconds of feature frames, taking only the
frames where the voice is present (``voiced_share >= integrate_min_voiced``) and holding the
last value through longer silences. Variances are averaged as logarithms (``log10`` of the
variance, floored at 1e-6), as a percept of a scale. ``voiced_share`` itself is averaged over
all frames (how much of the time the speaker talks).

Columns, per ``W`` in ``ProsodyConfig.integrate_s`` (2, 4 and 8 s by default; suffix
``_avg2s`` etc.; the 8 s window lifted a listener who follows how much the speaker talks from
0.65 to 0.73 balanced accuracy):
``pitch_mean_avgW``, ``log_pitch_var_avgW``, ``intensity_mean_avgW``,
``log_intensity_var_avgW``, ``voiced_share_avgW``. Before the first voiced frame they read as
the statistic of silence (pitch mean :func:`~kinesics.audio.prosody.no_pitch_value`, log
variance -6, intensity the floor).

Batch and stream agree bit for bit: both push the feature rows in order through one
:class:`FeatureIntegrator`, whose running sums continue from one push to the next exactly as one
cumulative sum over all rows would; memory is the last ``max(W)`` seconds of sums.
"""

from __future__ import annotations

import numpy as np

from kinesics.errors import AudioError

#: The statistics integrated, in order, and whether each is averaged as a log10.
INTEGRATED: tuple[tuple[str, bool], ...] = (("pitch_mean", False), ("pitch_var", True),
                                             ("intensity_mean", False),
                                             ("intensity_var", True), ("voiced_share", False))
_LOG_FLOOR = 1e-6


def integrated_names(windows_s, tag) -> tuple[str, ...]:
    """Column names for the windows ``windows_s`` (``tag(w)`` gives ``"2s"`` etc.)."""
    return tuple(f"{'log_' if lg else ''}{name}_avg{tag(w)}" for w in windows_s
                 for name, lg in INTEGRATED)


class FeatureIntegrator:
    """Moving averages of the five 1 s statistics over feature frames (module notes).

    Parameters
    ----------
    names : sequence of str
        Columns of the rows that will be pushed (must contain the five statistics).
    fps : float
        Frame rate of the rows.
    windows_s : sequence of float
        Averaging windows.
    min_voiced : float
        Least ``voiced_share`` of a frame that counts as voice present.
    silence : sequence of float, length 5
        The value of each statistic before any voice (pitch mean, pitch var, intensity mean,
        intensity var, voiced share), before the log.
    """

    def __init__(self, names, fps: float, windows_s, min_voiced: float, silence):
        names = list(names)
        try:
            self.cols = [names.index(n) for n, _ in INTEGRATED]
        except ValueError as exc:
            raise AudioError(f"internal: integration needs the five 1 s statistics ({exc})") \
                from None
        self.vs = names.index("voiced_share")
        self.log = np.array([lg for _, lg in INTEGRATED])
        self.frames = [max(1, int(round(float(w) * float(fps)))) for w in windows_s]
        self.keep = max(self.frames, default=1)
        self.min_voiced = float(min_voiced)
        sil = np.asarray(silence, dtype=float)
        self.last = np.where(self.log, np.log10(np.maximum(sil, _LOG_FLOOR)), sil)
        self.last = np.tile(self.last, (len(self.frames), 1))  # held value per window
        self._N = np.asarray(self.frames, dtype=np.int64)[:, None]  # (W, 1)
        n = len(INTEGRATED)
        # cumulative sums and counts of the rows so far, the last ``keep`` of them after a
        # leading total: row r of the buffers is the total through row base + r - 1
        self._S = np.zeros((1 + self.keep + 64, n))
        self._C = np.zeros_like(self._S)
        self._h = 1  # rows used (the first: the 0 before any row)

    @property
    def n_columns(self) -> int:
        return len(self.frames) * len(INTEGRATED)

    def push(self, rows: np.ndarray) -> np.ndarray:
        """The integrated columns ``(T, n_columns)`` of the next ``T`` feature rows."""
        x = np.asarray(rows, dtype=float)
        T = x.shape[0]
        n = len(INTEGRATED)
        if T == 0:
            return np.zeros((0, self.n_columns))
        v = x[:, self.cols]
        v = np.where(self.log, np.log10(np.maximum(v, _LOG_FLOOR)), v)
        m = np.empty((T, n))
        m[:] = (x[:, self.vs] >= self.min_voiced)[:, None]
        m[:, -1] = 1.0  # voiced share: every frame counts
        h = self._h
        if h + T > len(self._S):  # keep the last ``keep`` totals, then room for the rows
            keep = min(h, self.keep + 1)
            size = max(len(self._S), keep + T + 64)
            S, C = np.zeros((size, n)), np.zeros((size, n))
            S[:keep], C[:keep] = self._S[h - keep:h], self._C[h - keep:h]
            self._S, self._C, h = S, C, keep
        S, C = self._S, self._C
        # running totals continued from the last one (one sequential sum, as over all rows)
        np.cumsum(np.concatenate([S[h - 1:h], m * v]), axis=0, out=S[h - 1:h + T])
        np.cumsum(np.concatenate([C[h - 1:h], m]), axis=0, out=C[h - 1:h + T])
        end = h + np.arange(T)  # (T,) index of each row's total
        lo = np.maximum(end[None, :] - self._N, 0)  # (W, T) the total before its window
        d_s = S[end][None] - S[lo]  # (W, T, n)
        d_c = C[end][None] - C[lo]
        ok = d_c > 0
        mean = np.divide(d_s, d_c, out=np.zeros_like(d_s), where=ok)
        # hold the last value through windows without voice (forward fill per column)
        idx = np.where(ok, np.arange(T)[None, :, None], -1)
        np.maximum.accumulate(idx, axis=1, out=idx)
        W = len(self.frames)
        held = np.where(idx >= 0, mean[np.arange(W)[:, None, None], np.maximum(idx, 0),
                                       np.arange(n)], self.last[:, None, :])
        self.last = held[:, -1].copy()
        self._h = h + T
        return held.transpose(1, 0, 2).reshape(T, W * n)
