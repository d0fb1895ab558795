"""The per-segment analysis of kinesics <= issue 19, kept verbatim as a reference.

Until issue 19, :class:`kinesics.audio.prosody._Segments` ran Praat's pitch *and* intensity and
the per-frame bookkeeping once per 0.25 s segment. The library now analyses a run of segments
at once (one intensity call, vectorised bookkeeping); :class:`ReferenceSegments` keeps the old
code path, one segment at a time, so that tests can prove the values did not change by a bit.
"""

from __future__ import annotations

import numpy as np

from kinesics.audio import prosody
from kinesics.audio.prosody import _INTENSITY_CENTRE_DB, _SILENCE_THRESHOLD, _Segments


class ReferenceSegments(_Segments):
    """:class:`_Segments` with the pre-issue-19 analysis of one segment per Praat call."""

    def analyse_run(self, x: np.ndarray, n: int) -> None:
        plan = self.plan
        for i in range(n):
            a = i * plan.hop * plan.q
            start, stop = plan.input_range(1)
            self.analyse_one(x[a:a + stop - start])

    def analyse_one(self, segment: np.ndarray) -> None:  # verbatim from the old analyse()
        plan, cfg = self.plan, self.plan.config
        x = segment
        if plan.q > 1:
            from scipy.signal import upfirdn

            n = len(plan.h)
            pad = (-(n - 1)) % plan.q
            y = upfirdn(plan.h, np.concatenate([np.zeros(pad), x]), 1, plan.q)
            first = (n - 1 + pad) // plan.q
            x = y[first:first + plan.length]
        import parselmouth

        peak = float(np.max(np.abs(x - np.mean(x))))
        self.peaks.append(peak)
        if len(self.peaks) > self.peak_memory:
            self.peaks.pop(0)
        loudest = max(self.peaks)
        silence = _SILENCE_THRESHOLD * (loudest / peak) if peak > 0 else _SILENCE_THRESHOLD
        snd = parselmouth.Sound(x, sampling_frequency=plan.rate)
        pitch = snd.to_pitch_ac(time_step=plan.dt, pitch_floor=cfg.pitch_floor_hz,
                                pitch_ceiling=cfg.pitch_ceiling_hz, silence_threshold=silence)
        f0 = np.asarray(pitch.selected_array["frequency"], dtype=np.float64)[plan.pitch_idx]
        inten = snd.to_intensity(minimum_pitch=cfg.pitch_floor_hz, time_step=plan.dt)
        db = np.asarray(inten.values, dtype=np.float64)[0, plan.intensity_idx]
        db = np.maximum(np.nan_to_num(db, nan=cfg.intensity_floor_db), cfg.intensity_floor_db)
        voiced = np.isfinite(f0) & (f0 > 0)
        f0 = np.where(voiced, f0, 0.0)
        if cfg.semitones or plan.rich:
            logp = np.zeros_like(f0)  # log2 F0 - log2 centre on voiced frames, else 0
            logp[voiced] = np.log2(f0[voiced]) - plan.log_centre
        if cfg.semitones:
            p = logp
            for v in p[voiced]:
                self.median.push(float(v))
        else:
            p = np.where(voiced, f0 - plan.centre_hz, 0.0)
        di = db - _INTENSITY_CENTRE_DB
        vf = voiced.astype(np.float64)
        rows = [np.ones_like(p), vf, p, p * p, di, di * di]
        if plan.rich:
            j = self.k * plan.m + np.arange(plan.m)  # absolute frame indices of the core
            tau = (j % plan.epoch).astype(np.float64)
            vt = vf * tau
            rows += [vf * di, vf * di * di, logp, logp * logp, vt, vt * tau, logp * tau]
        per = np.stack(rows)
        r, m, n = len(rows), plan.m, self._n
        self._reserve(m)
        buf = self._buf
        buf[:r, n:n + m] = np.cumsum(np.concatenate([buf[:r, n - 1:n], per], axis=1),
                                     axis=1)[:, 1:]
        if plan.rich:
            back = np.maximum(j + 1 - plan.gap_frames, 0) - self.base
            ends = (buf[self.VOICED, n:n + m] == buf[self.VOICED, back]).astype(np.float64)
            g = self.GAP_ENDS
            buf[g, n:n + m] = np.cumsum(np.concatenate([buf[g, n - 1:n], ends]))[1:]
            if plan.rise_z:  # rows derived from the sums above (added after issue 19)
                self._rises(j, n, m)
        self._n += m
        self.k += 1
        self.medians.append(self.median.value())
        if self.keep_raw:
            self.raw_pitch.append(np.where(voiced, f0, np.nan))
            self.raw_intensity.append(db)


def use_reference(monkeypatch) -> None:
    """Make the batch and streaming extractors use :class:`ReferenceSegments`."""
    from kinesics.audio import stream

    monkeypatch.setattr(prosody, "_Segments", ReferenceSegments)
    monkeypatch.setattr(stream, "_Segments", ReferenceSegments)
