"""Commands on listener models: train, generate, info, refine."""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time

from kinesics.cli import progress
from kinesics.errors import KinesicsError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train a listener model on a capture folder",
                       description="Fit motion graph, motion codes, voice quantizer and value "
                                   "function on a capture (NAME.bvh + NAME.wav takes).")
    p.add_argument("capture", metavar="CAPTURE_DIR")
    p.add_argument("--out", required=True, metavar="MODEL", help="model file to write")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--codes", type=int, default=100, help="motion codes (k-means clusters)")
    p.add_argument("--levels", type=int, default=2, help="levels per voice dimension")
    p.add_argument("--dims", type=int, default=None,
                   help="select this many voice dimensions greedily (default: the paper's rule)")
    p.add_argument("--gamma", type=float, default=None,
                   help="discount of the value function (default 0.2, as in the paper)")
    p.add_argument("--sigma", type=float, default=None,
                   help="p_t = exp(-D/sigma); default: median transition distance")
    p.add_argument("--transition", choices=("edge", "one_step"), default=None,
                   help="feature transitions over each edge's duration (P^k, default) or one "
                        "step (paper)")
    p.add_argument("--expectation", choices=("exact", "paper"), default=None,
                   help="<V*> as the exact expectation (default) or the paper's printed form")
    p.add_argument("--choice-power", type=float, default=None,
                   help="sharpness of the best-vs-continuation choice (default 3; paper 1)")
    p.add_argument("--paper", action="store_true",
                   help="the method exactly as printed (raw-MI selection, one-step P, printed "
                        "<V*>, plain ratio choice); other options override single settings")
    p.add_argument("--semitones", action="store_true",
                   help="pitch in semitones relative to each take's speaker median")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("generate", help="generate a listener's response to speech as BVH",
                       description="Drive a trained model with an audio file; frame i of the "
                                   "output is the response at time i/fps of the audio.")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("audio", metavar="AUDIO")
    p.add_argument("--out", required=True, metavar="OUT.bvh")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", choices=("value", "greedy", "random"), default="value")
    p.add_argument("--channel", type=int, default=None,
                   help="audio channel to use (default: mix all channels)")
    p.add_argument("--features-out", metavar="F.csv", default=None,
                   help="also write per-frame discrete features and chosen edges")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser("info", help="describe a model file")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("refine", help="apply good/bad/very_bad feedback to a model",
                       description="FEEDBACK.csv has columns edge, combination, label "
                                   "(good | bad | very_bad); the ids are those written by "
                                   "'generate --features-out'.")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("feedback", metavar="FEEDBACK.csv", nargs="?", default=None)
    p.add_argument("--out", required=True, metavar="NEW_MODEL")
    p.add_argument("--undo", type=int, default=0, metavar="N",
                   help="first deactivate the last N active feedback items")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_refine)


def cmd_train(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from kinesics.capture import load_capture
    from kinesics.model import ListenerModel, TrainSettings

    t0 = time.perf_counter()
    progress(f"capture: loading {args.capture}")
    capture = load_capture(args.capture)  # feature settings: the capture's [prosody] table
    load_s = time.perf_counter() - t0
    make = TrainSettings.paper if args.paper else TrainSettings
    chosen = {k: v for k, v in (("gamma", args.gamma), ("transition", args.transition),
                                ("expectation", args.expectation),
                                ("choice_power", args.choice_power)) if v is not None}
    if args.semitones:
        chosen["prosody"] = replace(capture.prosody, semitones=True)
    settings = make(n_codes=args.codes, n_levels=args.levels, n_dims=args.dims,
                    sigma=args.sigma, seed=args.seed, **chosen)
    model = ListenerModel(settings).fit(capture, progress=progress)
    t1 = time.perf_counter()
    model.save(args.out)
    summary = model.summary()
    summary["seconds"]["load_s"] = round(load_s, 3)
    summary["seconds"]["save_s"] = round(time.perf_counter() - t1, 3)
    summary["seconds"]["total_s"] = round(time.perf_counter() - t0, 3)
    summary["model"] = str(args.out)
    _print(summary, args.json, format_summary)
    return 0


def _print(result: dict, as_json: bool, fmt) -> None:
    """One JSON object, or the human-readable form ``fmt(result)``, on stdout."""
    if as_json:
        json.dump(result, sys.stdout)
        print()
    else:
        print(fmt(result))


def format_summary(s: dict) -> str:
    """Human-readable training / info summary."""
    lines = [
        f"model        {s.get('model', '')}",
        f"takes        {len(s['takes'])}: {', '.join(s['takes'])}",
        f"frames       {s['frames']} at {s['fps']:g} fps",
        f"graph        {s['nodes']} nodes, {s['continuation_edges']} continuation + "
        f"{s['transition_edges']} transition edges",
        f"features     {s['feature_combinations']} combinations of:",
    ]
    for f in s["features"]:
        th = ", ".join(f"{t:.4g}" for t in f["thresholds"])
        lines.append(f"               {f['name']} cut at {th}")
    mi = s.get("mi_table") or {}
    dims = mi.get("dimensions", []) if isinstance(mi, dict) else []
    if dims:
        lines.append("MI (bits)    dimension          MI      chance  chance95  selected")
        def f(x):
            return "    -" if x is None else f"{x:7.4f}"

        for row in dims:
            lines.append(f"             {row['name']:<16} {f(row['mi_bits'])} "
                         f"{f(row['chance_mean_bits'])} {f(row['chance_p95_bits'])}  "
                         f"{'yes' if row['selected'] else ''}")
        sel = mi.get("selection", {})
        if sel:
            lines.append(f"selection    {sel.get('kind')} ({sel.get('rule')} rule): joint MI "
                         f"{sel.get('joint_mi_bits', 0):.4f} bits, chance "
                         f"{sel.get('joint_chance_mean_bits') or 0:.4f}")
    lines.append(f"value        {s['sweeps']} sweeps, sigma {s['sigma']:.4g}; feedback "
                 f"{s.get('feedback_active', 0)} active of {s.get('feedback', 0)}")
    secs = s.get("seconds", {})
    if secs:
        lines.append("seconds      " + ", ".join(f"{k[:-2]} {v:.2f}" for k, v in secs.items()))
    return "\n".join(lines)


def cmd_generate(args: argparse.Namespace) -> int:
    from kinesics.model import generate_file, load_runtime

    t0 = time.perf_counter()
    runtime = load_runtime(args.model)
    result = generate_file(runtime, args.audio, args.out, policy=args.policy, seed=args.seed,
                           channel=args.channel, features_out=args.features_out)
    result["seconds"] = round(time.perf_counter() - t0, 3)
    _print(result, args.json, lambda r: (
        f"wrote {args.out}: {r['frames']} frames at {r['fps']:g} fps ({r['audio_s']:.2f} s of "
        f"audio), {r['decisions']} decisions, {r['seconds']:.2f} s "
        f"({r['audio_s'] / max(r['seconds'], 1e-9):.0f}x real time)"))
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from kinesics.model import ListenerModel

    model = ListenerModel.load(args.model)
    summary = model.summary()
    summary["model"] = str(args.model)
    _print(summary, args.json, format_summary)
    return 0


def read_feedback(path: str) -> list[tuple[int, int, str]]:
    """Read a feedback CSV (columns edge, combination, label); errors name file and line."""
    try:
        fh = open(path, newline="", encoding="utf-8")
    except OSError as exc:
        raise KinesicsError(f"{path}: cannot read feedback file ({exc.strerror})") from None
    items = []
    with fh:
        reader = csv.DictReader(fh)
        need = {"edge", "combination", "label"}
        if reader.fieldnames is None or not need <= set(reader.fieldnames):
            raise KinesicsError(f"{path}:1: feedback CSV needs the columns edge, combination, "
                                f"label; found {reader.fieldnames}")
        for row in reader:
            line = reader.line_num
            try:
                items.append((int(row["edge"]), int(row["combination"]),
                              row["label"].strip()))
            except (TypeError, ValueError):
                raise KinesicsError(f"{path}:{line}: edge and combination must be integers, "
                                    f"got {row['edge']!r}, {row['combination']!r}") from None
    return items


def cmd_refine(args: argparse.Namespace) -> int:
    from kinesics.model import ListenerModel

    model = ListenerModel.load(args.model)
    t0 = time.perf_counter()
    sweeps = 0
    if args.undo:
        sweeps += model.undo(args.undo)
    n = 0
    if args.feedback:
        items = read_feedback(args.feedback)
        n = len(items)
        sweeps += model.refine(items)
    if not args.undo and not args.feedback:
        raise KinesicsError("nothing to do: give a FEEDBACK.csv and/or --undo N")
    solve_s = time.perf_counter() - t0
    model.save(args.out)
    out = {"model": str(args.out), "applied": n, "undone": args.undo, "sweeps": sweeps,
           "solve_s": round(solve_s, 4), "feedback": len(model.feedback_),
           "feedback_active": int(sum(model.active_))}
    _print(out, args.json, lambda r: (
        f"wrote {args.out}: applied {n}, undid {args.undo}, {sweeps} sweeps in "
        f"{solve_s * 1000:.1f} ms; history {r['feedback_active']} active of {r['feedback']}"))
    return 0
