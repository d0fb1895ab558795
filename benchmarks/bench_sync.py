"""Benchmark of ``kinesics sync`` on simulated raw takes whose truth is known.

Run: ``.venv/bin/python benchmarks/bench_sync.py [--seeds 3] [--speech-s 40] [--quick]``
(the README's table: ``--seeds 6 --speech-s 60``, 66 s between the cues, about 11 minutes on
a loaded 2-core machine; the default about 2)

Each take (tests/capture/sync_sim.py): real ReActIdle idle motion (procedural sway when the
shared data is absent) frozen through each countdown hold and resuming right at the move; smooth
sway of 0-0.5 deg on every joint through everything; a 15-30 deg move of the neck (nod, turn or
tilt; four speed profiles, 0.15-0.4 s) 0.15 s after each cue, with its return; the
``kinesics countdown`` stimulus (BEAT/ZEGGS speech) heard at a random offset (-2..2 s) and
drift (-150..+150 ppm), babble at 0 or 10 dB SNR, reverb; motion at 24/30/60/120 fps; every
onset at a random sub-frame phase. ``align_take`` is given the true reaction time.

Printed per sway level: takes, refusals, misalignment at both cues (median / max |ms|), and
the coverage of the reported uncertainty: the share of cues whose misalignment lies within two
of the reported ``alignment_sigma_s``, and of takes whose offset lies within two
``offset_sigma_s``. Then the flawed end moves (late 0.15-0.8 s, missing, another joint, a
hold of 0.6 s): refused (and whether the message names the right events and amount), or
aligned (with the misalignment). Figures over ``--seeds`` seeds per row.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT))

from kinesics.capture.sync import align_take  # noqa: E402
from kinesics.errors import CaptureError  # noqa: E402
from tests.capture.sync_sim import SHAPES, SimSpec, misalignment, simulate  # noqa: E402

SWAYS = (0.0, 0.05, 0.1, 0.2, 0.3, 0.5)
VERBOSE = False
FLAWS = (("late", 0.15), ("late", 0.3), ("late", 0.6), ("late", 0.8), ("missing", 1.0),
         ("joint", 0.0), ("short", 0.0))


def random_spec(seed: int, **kw) -> SimSpec:
    """A take with random clocks, fps, move shape, axis, size, speed and audio flaws."""
    rng = np.random.default_rng(10_000 + seed)
    args = dict(seed=seed, fps=float(rng.choice([24.0, 30.0, 60.0, 120.0])),
                offset_s=float(rng.uniform(-2, 2)), drift_ppm=float(rng.uniform(-150, 150)),
                shape=str(rng.choice(sorted(SHAPES))), axis=str(rng.choice(["x", "y", "z"])),
                angle_deg=float(rng.uniform(15, 30)), move_s=float(rng.uniform(0.15, 0.4)),
                snr_db=float(rng.choice([0.0, 10.0])), reverb_s=float(rng.uniform(0.2, 0.6)),
                dwell_s=float(rng.uniform(0.3, 1.2)))
    args.update(kw)
    return SimSpec(**args)


def run(spec: SimSpec) -> tuple[object, object]:
    """(take, report or the CaptureError)."""
    tk = simulate(spec)
    try:
        _, _, rep = align_take(tk.motion, tk.audio, tk.sample_rate, reaction_s=spec.reaction_s)
    except CaptureError as e:
        return tk, e
    return tk, rep


def message_ok(spec: SimSpec, msg: str) -> bool:
    """Does a refusal name the right events (and, for a late move, the right amount)?"""
    if spec.end == "late":
        m = re.search(r"the end move .* comes ([+-]\d+) ms later after its cue than the start "
                      r"move", msg)
        return bool(m) and abs(int(m.group(1)) - 1000 * spec.late_s) <= 40
    if spec.end == "missing":
        return "has no matching end move" in msg
    if spec.end == "joint":
        return "has no matching end move" in msg and f"it moved {spec.wrong_joint}" in msg
    if spec.end == "short":
        return "hold lasts only" in msg or "has no matching end move" in msg
    return False


def holds(seeds: int, speech_s: float) -> dict:
    print(f"good takes ({seeds} per row, {speech_s:.0f} s of speech, idle resumes at the move)")
    print(f"{'sway deg':>8} {'takes':>5} {'refused':>7} {'|mis| med ms':>12} "
          f"{'|mis| max ms':>12} {'cues <= 15 ms':>13} {'cues in 2 sig':>13} "
          f"{'offset in 2 sig':>15}")
    out = {}
    for sway in SWAYS:
        mis, cov, ocov, refused = [], [], [], 0
        for s in range(seeds):
            spec = random_spec(1000 * int(sway * 100) + s, sway_deg=sway, speech_s=speech_s)
            tk, rep = run(spec)
            if isinstance(rep, CaptureError):
                refused += 1
                if VERBOSE:
                    print(f"    refused (seed {spec.seed}, {spec.fps:g} fps, {spec.shape}, "
                          f"axis {spec.axis}): {str(rep)[:400]}")
                continue
            e = misalignment(tk, rep)
            mis += list(np.abs(e))
            cov += list(np.abs(e) <= 2 * np.asarray(rep.alignment_sigma_s))
            ocov.append(abs(rep.offset_s - spec.offset_s) <= 2 * rep.offset_sigma_s)
        mis_ms = 1000 * np.asarray(mis) if mis else np.array([np.nan])
        print(f"{sway:8.2f} {seeds:5d} {refused:7d} {np.median(mis_ms):12.1f} "
              f"{np.max(mis_ms):12.1f} {100 * np.mean(mis_ms <= 15):12.0f}% "
              f"{100 * np.mean(cov) if cov else np.nan:12.0f}% "
              f"{100 * np.mean(ocov) if ocov else np.nan:14.0f}%")
        out[sway] = (mis_ms, cov, ocov, refused)
    return out


def flaws(seeds: int, speech_s: float) -> None:
    print(f"\nflawed end moves ({seeds} per row)")
    print(f"{'end move':>14} {'refused':>7} {'named right':>11} {'exit 0':>6} "
          f"{'max |mis| ms when exit 0':>25}")
    for end, late in FLAWS:
        refused, named, ok, worst = 0, 0, 0, 0.0
        for s in range(seeds):
            spec = random_spec(500 + s, end=end, late_s=late or 0.8, speech_s=speech_s)
            tk, rep = run(spec)
            if isinstance(rep, CaptureError):
                refused += 1
                named += message_ok(spec, str(rep))
                if VERBOSE and not message_ok(spec, str(rep)):
                    print(f"    not named right (seed {spec.seed}): {str(rep)[:600]}")
            else:
                ok += 1
                worst = max(worst, 1000 * float(np.max(np.abs(misalignment(tk, rep)))))
        label = f"{end} {late:g} s" if end == "late" else end
        print(f"{label:>14} {refused:7d} {named:11d} {ok:6d} "
              f"{worst if ok else float('nan'):25.1f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="takes per row (default 3)")
    ap.add_argument("--speech-s", type=float, default=40.0,
                    help="speech between the countdowns (s; default 40: 46 s between cues)")
    ap.add_argument("--quick", action="store_true", help="2 seeds, 20 s of speech")
    ap.add_argument("--verbose", action="store_true", help="print why good takes were refused")
    a = ap.parse_args()
    global VERBOSE
    VERBOSE = a.verbose
    if a.quick:
        a.seeds, a.speech_s = 2, 20.0
    t0 = time.perf_counter()
    holds(a.seeds, a.speech_s)
    flaws(max(2, a.seeds // 2), a.speech_s)
    print(f"\n{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
