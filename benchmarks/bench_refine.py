"""Refinement with a simulated watcher: balanced accuracy on new voices after N presses.

    python benchmarks/bench_refine.py [--listener lively] [--seeds 3] [--paper]

Builds the benchmark's scripted listener (``bench_listener.py``: real ReActIdle idle motion,
real speech, a listener rule with delay, dwell and hysteresis), trains on four voices, lets
:func:`kinesics.evaluation.watcher.watch` press good / bad / very bad on a fifth (about one
press every 5 s, a 0.3-0.8 s reaction delay), and scores the posture's balanced accuracy on
the two remaining voices after the first N presses (N = 5, 10, 20, 50), against the model
before any press. Each row: the change (mean +- std over watcher seeds), for the watched voice
given; ``random`` rows press random labels (the noise floor of the measurement). ``--paper``
also runs the model with the paper's settings, which starts far below its feature ceiling.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_listener import base_motions, listeners, speech_takes  # noqa: E402

PRESSES = (5, 10, 20, 50)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--listener", default="lively")
    ap.add_argument("--seeds", type=int, default=3, help="watcher seeds")
    ap.add_argument("--capture-seed", type=int, default=0)
    ap.add_argument("--paper", action="store_true", help="also the paper's settings")
    ap.add_argument("--rules", nargs="+", default=["paper", "seen"],
                    choices=("paper", "seen"), help="press attribution rules to run")
    ap.add_argument("--out", default=None, help="folder for the capture")
    args = ap.parse_args(argv)

    from kinesics.capture import load_capture
    from kinesics.evaluation.watcher import refinement_curve
    from kinesics.model import TrainSettings
    from kinesics.synth import build_capture

    speech = speech_takes()
    base, _ = base_motions("007")
    if speech is None or not base:
        print("skipped: shared speech or ReActIdle data not found")
        return 0
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_refine."))
    out.mkdir(parents=True, exist_ok=True)
    cap_dir = build_capture(out / f"{args.listener}_{args.capture_seed}", speech,
                            rule=listeners()[args.listener], base_motion=base, fps=30.0,
                            seed=args.capture_seed, overwrite=True)
    cap = load_capture(cap_dir)
    names = [t.name for t in cap.takes]
    train, rest = names[:4], names[4:]
    watched_voices = rest[:2]
    variants = [("default", TrainSettings())]
    if args.paper:
        variants.append(("paper", TrainSettings.paper()))
    print(f"listener {args.listener}; train on {', '.join(train)}; "
          f"{args.seeds} watcher seeds")
    print(f"{'settings':9} {'rule':6} {'labels':7} {'watched':13} {'before':>6} "
          + " ".join(f"{'N=' + str(n):>13}" for n in PRESSES))
    for variant, settings in variants:
        for rule in args.rules:
            for labels in ("answer", "random"):
                for watched in watched_voices:
                    test = [n for n in rest if n != watched]
                    if len(test) < 1:
                        test = train[:1]
                    t0 = time.perf_counter()
                    r = refinement_curve(cap, train, watched, test, settings, PRESSES,
                                         seeds=args.seeds, labels=labels, rule=rule)
                    cells = " ".join(f"{r['delta'][n]['mean']:+.3f}+-{r['delta'][n]['std']:.3f}"
                                     for n in PRESSES)
                    print(f"{variant:9} {rule:6} {labels:7} {watched:13} {r['before']:6.3f} "
                          f"{cells}  ({time.perf_counter() - t0:.0f} s; test "
                          f"{','.join(test)})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
