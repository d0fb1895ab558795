"""Command ``kinesics quantize``: how much each voice feature tells about the motion."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from kinesics.cli import add_number, add_seed, progress


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the learn commands."""
    from kinesics.model import TrainSettings

    p = subparsers.add_parser(
        "quantize", help="MI of every voice feature with the motion, against chance",
        description="Fit motion codes (PCA + k-means) to a capture's motion and, for every "
                    "audio feature dimension, the threshold(s) maximising the mutual "
                    "information with the codes; report each MI beside its chance baseline "
                    "(the audio circularly shifted against the motion inside each take) and "
                    "the dimensions and thresholds the selection rule picks.")
    p.add_argument("capture", metavar="CAPTURE_DIR", help="capture folder (NAME.bvh + NAME.wav)")
    d = TrainSettings()
    add_number(p, "--codes", kind=int, lo=2, hi=1000, default=d.n_codes,
               help=f"motion codes (default {d.n_codes}, as 'kinesics train')")
    add_number(p, "--levels", kind=int, lo=2, hi=10, default=d.n_levels,
               help=f"levels per audio dimension (default {d.n_levels})")
    add_number(p, "--margin", lo=0.0, hi=1.0, default=d.margin,
                   help="paper's rule: keep the best single dimension if its MI is at least "
                        f"(1 - margin) x the best pitch + intensity pair's (default {d.margin})")
    p.add_argument("--raw-mi", dest="chance_corrected", action="store_false",
                   help="apply the paper's rule to the raw MI, as printed (default: to MI minus "
                        "its chance mean, as 'kinesics train' does; that removes the plug-in "
                        "bias that favours the pair)")
    add_number(p, "--dims", kind=int, lo=1, hi=20, default=d.n_dims,
               help="instead select this many dimensions greedily by joint MI")
    add_number(p, "--shifts", kind=int, lo=0, hi=10000, default=d.n_shifts,
               help=f"random circular shifts for the chance baseline (default {d.n_shifts})")
    add_number(p, "--min-shift-s", lo=0.0, hi=3600.0, default=d.min_shift_s,
               help=f"smallest shift in seconds (default {d.min_shift_s:g})")
    add_seed(p, "seed of k-means and the shifts", default=d.seed)
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=quantize_command)


def _bits(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.4f}"


def quantize_command(args: argparse.Namespace) -> int:
    """``kinesics quantize``."""
    from kinesics.capture import load_capture
    from kinesics.errors import KinesicsError
    from kinesics.model import TrainSettings, fit_features

    settings = TrainSettings(n_codes=args.codes, n_levels=args.levels, margin=args.margin,
                             n_dims=args.dims, n_shifts=args.shifts,
                             min_shift_s=args.min_shift_s, seed=args.seed,
                             chance_corrected=args.chance_corrected)
    progress(f"loading capture {args.capture}")
    cap = fit_features(load_capture(args.capture), settings)
    takes = list(cap.takes)
    fps = takes[0].motion.fps
    for t in takes[1:]:
        if abs(t.motion.fps - fps) > 1e-6 * fps:
            raise KinesicsError(f"take {t.name!r} is at {t.motion.fps:g} fps but take "
                                f"{takes[0].name!r} at {fps:g} fps: use one frame rate")
    n_frames = sum(t.n_frames for t in takes)
    progress(f"motion codes: {args.codes} codes over {n_frames} frames of {len(takes)} takes")
    codes = settings.motion_codes().fit([t.motion for t in takes])
    feats = np.concatenate([t.features.values for t in takes])
    names = tuple(takes[0].features.names)
    groups = np.repeat(np.arange(len(takes)), [t.n_frames for t in takes])
    progress(f"quantizer: thresholds of {len(names)} dimensions, {args.shifts} chance shifts")
    q = settings.quantizer(fps)
    q.fit(feats, codes.labels_, names, groups=groups, n_codes=args.codes)
    table = q.mi_table_
    result = {
        "capture": str(cap.path), "takes": list(cap.names), "n_frames": int(n_frames),
        "fps": float(fps),
        "codes": {"n_codes": int(args.codes), "n_components": int(codes.n_components_),
                  "velocity_time_s": float(codes.velocity_time_s_),
                  "used": int(np.unique(codes.labels_).size)},
        "n_shifts": int(args.shifts), "min_shift_s": float(args.min_shift_s),
        **table,
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"capture {cap.path}: {len(takes)} takes, {n_frames} frames at {fps:g} fps")
    print(f"motion codes: {args.codes} ({result['codes']['used']} used), "
          f"{codes.n_components_} PCA components, H(m) = {table['code_entropy_bits']:.3f} bits")
    print(f"chance: {args.shifts} circular shifts of the audio against the motion, "
          f">= {args.min_shift_s:g} s, inside each take")
    w = max(9, *(len(n) for n in names))
    print(f"{'dimension':<{w}}  {'threshold(s)':<24} {'MI bits':>8} {'chance':>8} "
          f"{'p95':>8}  ")
    for row in table["dimensions"]:
        th = ("(constant)" if row["constant"] else
              ", ".join(f"{t:.6g}" for t in row["thresholds"]))
        flag = ("*" if row["selected"] else " ") + (
            " above chance" if row["above_chance"] else
            (" at chance" if row["above_chance"] is False else ""))
        print(f"{row['name']:<{w}}  {th:<24} {row['mi_bits']:>8.4f} "
              f"{_bits(row['chance_mean_bits']):>8} {_bits(row['chance_p95_bits']):>8} {flag}")
    sel = table["selection"]
    if sel["kind"] == "greedy":
        why = f"greedy joint-MI selection of {len(sel['dims'])} dimensions"
    elif sel["pair"] is None:
        why = "paper's rule: no pitch + intensity pair, best single dimension"
    else:
        best = max(r["mi_bits"] for r in table["dimensions"])
        cmp = ">=" if sel["kind"] == "single" else "<"
        pair = sel["pair_mi_bits"]
        if sel["chance_corrected"]:
            b = max(table["dimensions"], key=lambda r: r["mi_bits"])
            best -= b["chance_mean_bits"]
            pair -= sel["pair_chance_mean_bits"]
        what = "above chance " if sel["chance_corrected"] else ""
        why = (f"paper's rule: best single {what}{best:.4f} {cmp} (1 - {sel['margin']:g}) x "
               f"pair {what}{pair:.4f}")
    print(f"selected: {' + '.join(sel['names'])} ({why})")
    for n, th in zip(sel["names"], sel["thresholds"], strict=True):
        print(f"  {n}: thresholds {', '.join(f'{t:.6g}' for t in th)}")
    print(f"joint MI {sel['joint_mi_bits']:.4f} bits (chance mean "
          f"{_bits(sel['joint_chance_mean_bits'])}, p95 {_bits(sel['joint_chance_p95_bits'])});"
          f" {sel['n_combinations']} feature combinations")
    return 0
