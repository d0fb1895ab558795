"""Benchmark of ``kinesics sync`` on simulated raw takes whose truth is known.

Run: ``.venv/bin/python benchmarks/bench_sync.py [--seeds 3] [--speech-s 40] [--first-seed 0]
[--quick] [--worst 6]`` (the README's table: ``--seeds 6 --speech-s 60``, 66 s between the cues,
about 1 minute on a loaded 2-core machine; the default about 30 s; ``--first-seed`` draws other
takes, for the spread between runs)

Each take (tests/capture/sync_sim.py): real ReActIdle idle motion (procedural sway when the
shared data is absent) frozen through each countdown hold and resuming right at the move; smooth
sway of 0-0.5 deg on every joint through everything; a 15-30 deg move of the neck (nod, turn or
tilt; four speed profiles, 0.15-0.4 s) 0.15 s after each cue, with its return; the
``kinesics countdown`` stimulus (BEAT/ZEGGS speech) heard at a random offset (-2..2 s) and
drift (-150..+150 ppm), babble at 0 or 10 dB SNR, reverb; motion at 24/30/60/120 fps and the
four move shapes in turn (so every row holds each); every onset at a random sub-frame phase.
``align_take`` is given the true reaction time.

Printed per sway level: takes, refusals, misalignment at both cues (median / max |ms|), and
the coverage of the reported uncertainty: the share of cues whose misalignment lies within two
of the reported ``alignment_sigma_s``, and of takes whose offset lies within two
``offset_sigma_s``; how often a drift was fitted (``--drift auto``) and its worst error. Then,
over the takes with at most 0.3 deg of sway (the README's bar), the
same by frame rate, move shape, SNR and sub-frame phase of the onsets, and the worst cues with
what made them (``--worst``: onset errors of both moves against their truth, their reported
sigma, the fitted drift). Then the flawed end moves (late 0.15-0.8 s, missing, another joint, a
hold of 0.6 s): refused (and whether the message names the right events and amount), or
aligned (with the misalignment). Figures over ``--seeds`` seeds per row. Last, the CPU time of
``align_take`` per take (median and max; by frame rate).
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
FPS = (24.0, 30.0, 60.0, 120.0)
VERBOSE = False
FLAWS = (("late", 0.15), ("late", 0.3), ("late", 0.6), ("late", 0.8), ("missing", 1.0),
         ("joint", 0.0), ("short", 0.0))


def random_spec(seed: int, turn: int | None = None, **kw) -> SimSpec:
    """A take with random clocks, axis, size, speed and audio flaws; its frame rate and move
    shape are the ``turn``-th of :data:`FPS` and of the shapes (random when None)."""
    rng = np.random.default_rng(10_000 + seed)
    shapes = sorted(SHAPES)
    fps = float(rng.choice(FPS))
    shape = str(rng.choice(shapes))
    if turn is not None:  # every frame rate and shape in turn, in all their pairings
        fps, shape = FPS[turn % len(FPS)], shapes[(turn // len(FPS) + turn) % len(shapes)]
    args = dict(seed=seed, fps=fps,
                offset_s=float(rng.uniform(-2, 2)), drift_ppm=float(rng.uniform(-150, 150)),
                shape=shape, axis=str(rng.choice(["x", "y", "z"])),
                angle_deg=float(rng.uniform(15, 30)), move_s=float(rng.uniform(0.15, 0.4)),
                snr_db=float(rng.choice([0.0, 10.0])), reverb_s=float(rng.uniform(0.2, 0.6)),
                dwell_s=float(rng.uniform(0.3, 1.2)))
    args.update(kw)
    return SimSpec(**args)


#: CPU seconds of each align_take call, with the take's frame rate
CPU: list[tuple[float, float]] = []


def run(spec: SimSpec) -> tuple[object, object]:
    """(take, report or the CaptureError); the CPU time of align_take goes to :data:`CPU`."""
    tk = simulate(spec)
    t0 = time.process_time()
    try:
        _, _, rep = align_take(tk.motion, tk.audio, tk.sample_rate, reaction_s=spec.reaction_s)
    except CaptureError as e:
        rep = e
    CPU.append((spec.fps, time.process_time() - t0))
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


def holds(seeds: int, speech_s: float, first: int = 0) -> list[dict]:
    """Good takes per sway level; returns one record per take (its spec and, unless refused,
    the misalignment and sigmas at both cues and the onset errors)."""
    print(f"good takes ({seeds} per row, {speech_s:.0f} s of speech, idle resumes at the move)")
    print(f"{'sway deg':>8} {'takes':>5} {'refused':>7} {'|mis| med ms':>12} "
          f"{'|mis| max ms':>12} {'cues <= 15 ms':>13} {'cues in 2 sig':>13} "
          f"{'offset in 2 sig':>15} {'drift fitted':>12} {'max |drift err| ppm':>19}")
    out = []
    for row, sway in enumerate(SWAYS):
        mis, cov, ocov, refused, derr = [], [], [], 0, []
        for s in range(first, first + seeds):
            spec = random_spec(1000 * int(sway * 100) + s, turn=s + row, sway_deg=sway,
                               speech_s=speech_s)
            tk, rep = run(spec)
            rec = {"spec": spec, "refused": isinstance(rep, CaptureError)}
            out.append(rec)
            if isinstance(rep, CaptureError):
                refused += 1
                if VERBOSE:
                    print(f"    refused (seed {spec.seed}, {spec.fps:g} fps, {spec.shape}, "
                          f"axis {spec.axis}): {str(rep)[:400]}")
                continue
            e = misalignment(tk, rep)
            on = np.asarray(tk.move_onsets_s, dtype=float)
            rec.update(mis=np.abs(e), sig=np.asarray(rep.alignment_sigma_s),
                       onset_err=np.asarray(rep.motion_events_s) - on,
                       onset_sig=np.asarray(rep.event_sigma_s),
                       phase=np.mod(on * spec.fps, 1.0), drift=rep.drift_ppm,
                       drift_fitted=rep.drift_fitted,
                       offset_ok=abs(rep.offset_s - spec.offset_s) <= 2 * rep.offset_sigma_s)
            mis += list(np.abs(e))
            cov += list(np.abs(e) <= 2 * np.asarray(rep.alignment_sigma_s))
            ocov.append(rec["offset_ok"])
            if rep.drift_fitted:
                derr.append(abs(rep.drift_ppm - spec.drift_ppm))
        mis_ms = 1000 * np.asarray(mis) if mis else np.array([np.nan])
        print(f"{sway:8.2f} {seeds:5d} {refused:7d} {np.median(mis_ms):12.1f} "
              f"{np.max(mis_ms):12.1f} {100 * np.mean(mis_ms <= 15):12.0f}% "
              f"{100 * np.mean(cov) if cov else np.nan:12.0f}% "
              f"{100 * np.mean(ocov) if ocov else np.nan:14.0f}% {len(derr):12d} "
              f"{max(derr) if derr else float('nan'):19.0f}")
    return out


def _row(label: str, recs: list[dict]) -> None:
    ok = [r for r in recs if not r["refused"]]
    mis = 1000 * np.concatenate([r["mis"] for r in ok]) if ok else np.array([np.nan])
    cov = np.concatenate([r["mis"] <= 2 * r["sig"] for r in ok]) if ok else np.array([np.nan])
    print(f"{label:>14} {len(recs):5d} {len(recs) - len(ok):7d} {np.median(mis):12.1f} "
          f"{np.max(mis):12.1f} {100 * np.mean(mis <= 15):12.0f}% {100 * np.mean(cov):12.0f}%")


def cases(recs: list[dict], worst: int) -> None:
    """The good takes with at most 0.3 deg of sway, by frame rate, shape, SNR and phase; and the
    worst cues."""
    bar = [r for r in recs if r["spec"].sway_deg <= 0.3]
    print(f"\nthe {len(bar)} good takes with <= 0.3 deg of sway, by case")
    print(f"{'case':>14} {'takes':>5} {'refused':>7} {'|mis| med ms':>12} {'|mis| max ms':>12} "
          f"{'cues <= 15 ms':>13} {'cues in 2 sig':>13}")
    _row("all", bar)
    for fps in FPS:
        _row(f"{fps:g} fps", [r for r in bar if r["spec"].fps == fps])
    for shape in sorted(SHAPES):
        _row(f"shape {shape}", [r for r in bar if r["spec"].shape == shape])
    for snr in (0.0, 10.0):
        _row(f"SNR {snr:g} dB", [r for r in bar if r["spec"].snr_db == snr])
    # phase of the start move's onset within its frame
    for lo in (0.0, 0.5):
        _row(f"phase {lo:.1f}-{lo + 0.5:.1f}",
             [r for r in bar if not r["refused"] and lo <= r["phase"][0] < lo + 0.5])
    if worst <= 0:
        return
    ok = sorted((r for r in recs if not r["refused"]), key=lambda r: -float(np.max(r["mis"])))
    print(f"\nworst {min(worst, len(ok))} takes (all sways): misalignment at both cues, onset "
          "error of both moves against their truth and its reported sigma (ms)")
    for r in ok[:worst]:
        sp = r["spec"]
        ms = lambda v: ",".join(f"{1000 * x:+.1f}" for x in v)  # noqa: E731
        print(f"  seed {sp.seed}: sway {sp.sway_deg:.2f} deg, {sp.fps:g} fps, {sp.shape} "
              f"{sp.move_s:.2f} s {sp.angle_deg:.0f} deg axis {sp.axis}, SNR {sp.snr_db:g} dB; "
              f"|mis| {ms(r['mis'])} (2 sig {ms(2 * r['sig'])}); onset err {ms(r['onset_err'])}"
              f" sig {ms(r['onset_sig'])}; phase {r['phase'][0]:.2f},{r['phase'][1]:.2f}; "
              f"drift {r['drift']:+.0f} ppm (true {sp.drift_ppm:+.0f}, "
              f"{'fitted' if r['drift_fitted'] else 'not fitted'})")


def flaws(seeds: int, speech_s: float, first: int = 0) -> None:
    print(f"\nflawed end moves ({seeds} per row)")
    print(f"{'end move':>14} {'refused':>7} {'named right':>11} {'exit 0':>6} "
          f"{'max |mis| ms when exit 0':>25}")
    for end, late in FLAWS:
        refused, named, ok, worst = 0, 0, 0, 0.0
        for s in range(first, first + seeds):
            spec = random_spec(500 + s, turn=s, end=end, late_s=late or 0.8, speech_s=speech_s)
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
    ap.add_argument("--first-seed", type=int, default=0,
                    help="first take of each row (other values draw other takes)")
    ap.add_argument("--worst", type=int, default=6, help="print the worst takes (default 6)")
    ap.add_argument("--quick", action="store_true", help="2 seeds, 20 s of speech")
    ap.add_argument("--verbose", action="store_true", help="print why good takes were refused")
    a = ap.parse_args()
    global VERBOSE
    VERBOSE = a.verbose
    if a.quick:
        a.seeds, a.speech_s = 2, 20.0
    t0 = time.perf_counter()
    cases(holds(a.seeds, a.speech_s, a.first_seed), a.worst)
    flaws(max(2, a.seeds // 2), a.speech_s, a.first_seed)
    cpu = np.array([c for _, c in CPU])
    by_fps = ", ".join(f"{f:g} fps {np.median([c for g, c in CPU if g == f]):.2f}" for f in FPS)
    print(f"\nalign_take CPU per take ({cpu.size} takes of {a.speech_s + 6:.0f} s between the "
          f"cues): median {np.median(cpu):.2f} s, max {cpu.max():.2f} s; median by frame rate: "
          f"{by_fps}")
    print(f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
