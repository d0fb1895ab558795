"""Sync accuracy figures (not a test): ``.venv/bin/python -m tests.capture.sync_accuracy``.

1. Synthetic takes (tests.capture.synthetic) with random offset (-2..2 s), drift (+-1000 ppm),
   fps (24/30/60/120) and recording noise; speech = the shared BEAT clip if present, else a
   synthetic voice. Reports the offset error and the drift error accumulated over the take,
   both in motion frames.
2. Real idle motion: every shared ReActIdle clip with a hold + sharp arm raise inserted near
   both ends; reports failures and the onset error in frames, and how many hold-then-move
   candidates the unmodified clips hold.
"""

from __future__ import annotations

import time

import numpy as np

from kinesics.capture.sync import align_take, detect_motion_events, find_motion_events
from kinesics.errors import CaptureError
from kinesics.motion.bvh import read_bvh
from tests.capture.synthetic import fake_speech, insert_sync_moves, synthetic_take
from tests.conftest import reactidle_files, speech_files


def _speech() -> tuple[np.ndarray, float, str]:
    files = speech_files("beat")
    if files:
        import soundfile as sf

        x, sr = sf.read(str(files[0]), dtype="float64", always_2d=True)
        x = x.mean(axis=1)[: int(20 * sr)]
        return 0.7 * x / np.max(np.abs(x)), float(sr), files[0].name
    return fake_speech(20.0, 16000.0, seed=1), 16000.0, "synthetic voice"


def synthetic(n: int = 24, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    x, sr, what = _speech()
    off_err, drift_err, res = [], [], []
    t0 = time.perf_counter()
    for i in range(n):
        fps = float(rng.choice([24.0, 30.0, 60.0, 120.0]))
        offset = float(rng.uniform(-2, 2))
        drift = 1 + float(rng.uniform(-1000, 1000)) * 1e-6
        noise = float(rng.choice([0.005, 0.02, 0.1]))
        tk = synthetic_take(x, sr, offset_s=offset, drift=drift, fps=fps, seed=i, noise=noise)
        _, _, rep = align_take(tk.motion, tk.audio, sr)
        off_err.append((rep.offset_s - offset) * fps)
        drift_err.append((1 + rep.drift_ppm * 1e-6 - drift) * tk.motion.duration_s * fps)
        res.append(rep.residual_s)
    dt = (time.perf_counter() - t0) / n
    off_err, drift_err = np.abs(off_err), np.abs(drift_err)
    print(f"synthetic takes: {n} ({what}, ~{tk.motion.duration_s:.0f} s each, "
          f"{dt * 1000:.0f} ms per align_take)")
    print(f"  |offset error| frames: median {np.median(off_err):.3f}, max {off_err.max():.3f}")
    print(f"  |drift error| x duration, frames: median {np.median(drift_err):.3f}, "
          f"max {drift_err.max():.3f}")


def real_idle(seed: int = 0) -> None:
    files = reactidle_files()
    if not files:
        print("real idle: shared ReActIdle data not found, skipped")
        return
    rng = np.random.default_rng(seed)
    errs, fails, false = [], 0, 0
    for f in files:
        m = read_bvh(f)
        false += find_motion_events(m).size
        names = [n for n in m.skeleton.names if n.startswith("upper_arm")]
        ev = [rng.uniform(4, 8), m.duration_s - rng.uniform(3, 8)]
        mm = insert_sync_moves(m, ev, names, seed=1)
        try:
            s, e = detect_motion_events(mm)
            errs += [(s - ev[0]) * m.fps, (e - ev[1]) * m.fps]
        except CaptureError:
            fails += 1
    errs = np.abs(errs)
    print(f"real idle: {len(files)} ReActIdle clips with inserted sync moves: {fails} failed; "
          f"|onset error| frames median {np.median(errs):.3f}, max {errs.max():.3f}; "
          f"hold-then-move candidates in the unmodified clips: {false}")


if __name__ == "__main__":
    synthetic()
    real_idle()
