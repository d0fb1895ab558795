"""Commands on listener models: train, generate, info, refine."""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time

from kinesics.cli import add_number, add_seed, check_outputs, progress
from kinesics.errors import KinesicsError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train a listener model on a capture folder",
                       description="Fit motion graph, motion codes, voice quantizer and value "
                                   "function on a capture (NAME.bvh + NAME.wav takes).")
    p.add_argument("capture", metavar="CAPTURE_DIR")
    p.add_argument("--out", required=True, metavar="MODEL", help="model file to write")
    add_seed(p, "seed of k-means, the chance shifts and the gestures")
    add_number(p, "--codes", kind=int, lo=2, hi=1000, default=100,
               help="motion codes (k-means clusters, default 100)")
    add_number(p, "--levels", kind=int, lo=2, hi=10, default=2,
               help="levels per voice dimension (default 2)")
    add_number(p, "--dims", kind=int, lo=1, hi=20, default=None,
               help="select this many voice dimensions greedily (default: the paper's rule)")
    add_number(p, "--gamma", lo=0.0, hi=1.0, hi_open=True, default=None,
               help="discount of the value function (default 0.2, as in the paper)")
    add_number(p, "--sigma", lo=0.0, hi=1e6, lo_open=True, default=None,
               help="p_t = exp(-D/sigma); default: median transition distance")
    p.add_argument("--transition", choices=("edge", "one_step"), default=None,
                   help="feature transitions over each edge's duration (P^k, default) or one "
                        "step (paper)")
    p.add_argument("--expectation", choices=("exact", "paper"), default=None,
                   help="<V*> as the exact expectation (default) or the paper's printed form")
    add_number(p, "--choice-power", lo=0.0, hi=100.0, lo_open=True, default=None,
                   help="sharpness of the best-vs-continuation choice (default 3; paper 1)")
    p.add_argument("--paper", action="store_true",
                   help="the method exactly as printed (raw-MI selection, one-step P, printed "
                        "<V*>, plain ratio choice); other options override single settings")
    p.add_argument("--semitones", action="store_true",
                   help="pitch in semitones relative to each take's speaker median")
    from kinesics.cli.graph import add_build_options

    add_build_options(p)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("generate", help="generate a listener's response to speech as BVH",
                       description="Drive a trained model with an audio file; frame i of the "
                                   "output is the response at time i/fps of the audio.")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("audio", metavar="AUDIO")
    p.add_argument("--out", required=True, metavar="OUT.bvh")
    add_seed(p, "seed of the policy's choices")
    p.add_argument("--policy", choices=("value", "greedy", "random"), default="value")
    add_number(p, "--channel", kind=int, lo=0, hi=1023, default=None,
               help="audio channel to use, 0-based (default: mix all channels)")
    p.add_argument("--features-out", metavar="F.csv", default=None,
                   help="also write per-frame discrete features and chosen edges")
    p.add_argument("--html", metavar="OUT.html", default=None,
                   help="also write the viewer as one self-contained HTML file that plays the "
                        "result with its audio (offline, no Python needed)")
    add_number(p, "--audience", kind=int, lo=1, hi=64, default=1, metavar="N",
               help="with --html: an audience of N characters hearing the audio, character i "
                    "with seed SEED+i (the models in turn)")
    p.add_argument("--audience-model", metavar="MODEL", action="append", default=[],
                   help="with --html: another model for the audience's characters (repeatable; "
                        "MODEL first, then these, in turn)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser("info", help="describe a model file")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("refine", help="apply good/bad/very_bad feedback to a model",
                       description="FEEDBACK.csv has columns edge, combination, label "
                                   "(good | bad | very_bad) and optionally scope (context | "
                                   "everywhere); a row means the motion of that edge's clip in "
                                   "that voice context (the ids are those written by 'generate "
                                   "--features-out'). --log replays the feedback log of "
                                   "'kinesics serve' (every press not undone, in order). good "
                                   "raises that motion's value, bad lowers it, very_bad forbids "
                                   "it (scope everywhere: never play it).")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("feedback", metavar="FEEDBACK.csv", nargs="?", default=None)
    p.add_argument("--log", metavar="FEEDBACK.jsonl", default=None,
                   help="a feedback log written by 'kinesics serve' (applied after the CSV)")
    p.add_argument("--out", default=None, metavar="NEW_MODEL",
                   help="the refined model to write (needed unless --list)")
    p.add_argument("--list", action="store_true",
                   help="list the model's refinements (after the changes asked for)")
    p.add_argument("--all", action="store_true", help="with --list: also the undone ones")
    p.add_argument("--undo", action="append", default=[], metavar="ID",
                   help="deactivate the refinement with this id (see --list; repeatable)")
    add_number(p, "--undo-last", kind=int, lo=0, hi=10**6, default=0, metavar="N",
               help="first deactivate the last N active refinements")
    p.add_argument("--paper", action="store_true",
                   help="the paper's rule: a label sets V0 of its one edge (the model keeps "
                        "this rule from now on)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_refine)


def cmd_train(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from kinesics.capture import load_capture
    from kinesics.model import ListenerModel, TrainSettings

    check_outputs(args.out)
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
    if args.exact:
        settings = replace(settings, graph=replace(settings.graph, search="exact"))
    from kinesics.cli.graph import engine_from_args

    with engine_from_args(args) as engine:
        model = ListenerModel(settings).fit(capture, progress=progress, engine=engine)
    t1 = time.perf_counter()
    model.save(args.out)
    summary = model.summary()
    summary["seconds"]["load_s"] = round(load_s, 3)
    summary["seconds"]["save_s"] = round(time.perf_counter() - t1, 3)
    summary["seconds"]["total_s"] = round(time.perf_counter() - t0, 3)
    summary["model"] = str(args.out)
    _warn(summary)
    _print(summary, args.json, format_summary)
    return 0


def _warn(summary: dict) -> None:
    """Each of the model's warnings as one ``warning:`` line on stderr."""
    for w in summary.get("warnings", []):
        print(f"warning: {w}", file=sys.stderr, flush=True)


def _print(result: dict, as_json: bool, fmt) -> None:
    """One JSON object, or the human-readable form ``fmt(result)``, on stdout."""
    if as_json:
        json.dump(result, sys.stdout)
        print()
    else:
        print(fmt(result))


def _why_selected(dims: list[dict], sel: dict) -> list[str]:
    """One line per selected voice feature saying why it was chosen: its score (MI minus its
    chance level when the selection is chance-corrected, else the raw MI), its rank among all
    candidate columns, whether it beats the chance p95, and the best column left out."""
    corrected = bool(sel.get("chance_corrected"))

    def score(r: dict) -> float:
        if r.get("constant"):
            return float("-inf")
        c = r.get("chance_mean_bits")
        return r["mi_bits"] - (c or 0.0) if corrected else r["mi_bits"]

    ranked = sorted(dims, key=score, reverse=True)
    rank = {r["name"]: i + 1 for i, r in enumerate(ranked)}
    left_out = next((r for r in ranked if not r["selected"]), None)
    what = "MI above chance" if corrected else "raw MI"
    out = []
    for r in (r for r in dims if r["selected"]):
        beats = r.get("above_chance")
        p95 = ("beats the chance p95" if beats else "does not beat the chance p95"
               if beats is not None else "no chance baseline")
        out.append(f"  why        {r['name']}: {what} {score(r):.4f} bits, rank "
                   f"{rank[r['name']]} of {len(dims)} columns; {p95}"
                   + (f"; best left out {left_out['name']} {score(left_out):.4f}"
                      if left_out is not None else ""))
    return out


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
            lines += _why_selected(dims, sel)
    g = s.get("gestures")
    if g is not None:
        per = g.get("found_per_take")
        found = (f"{sum(per.values())} found ("
                 + ", ".join(f"{k} {v}" for k, v in per.items()) + "), ") if per else ""
        trig = (f"trigger F1 {g['trigger_train_f1']:.2f} on the training takes"
                if g["trigger_fires"] and g.get("trigger_train_f1") is not None
                else "trigger fires" if g["trigger_fires"] else "no trigger (never nods)")
        lines.append(f"gestures     {found}{g['clips']} clips, {trig}")
        for kind, k in (g.get("kinds") or {}).items():
            held = (f"F1 {k['trigger_held_out_f1']:.2f} on takes left out, "
                    if k.get("trigger_held_out_f1") is not None else "")
            depth = (f"depth {k['trigger_depth']}: " if k.get("trigger_depth") is not None
                     else "")
            once = {True: ", once per cue", False: ", on every frame over its threshold"}.get(
                k.get("trigger_once_per_cue"), "")
            kt = (f"trigger {depth}{held}F1 {k['trigger_train_f1']:.2f} on the training takes"
                  f"{once}" if k["trigger_fires"] and k.get("trigger_train_f1") is not None
                  else "trigger fires" if k["trigger_fires"]
                  else "too rare or not timed by the voice: not the listener's own (left "
                       "to the graph)"
                  if k["found"] and not k["clips"] else "no trigger (never played)")
            lines.append(f"  {kind:<10} {k['found']} found, {k['clips']} clips, {kt}")
    lines.append(f"value        {s['sweeps']} sweeps, sigma {s['sigma']:.4g}; feedback "
                 f"{s.get('feedback_active', 0)} active of {s.get('feedback', 0)}")
    if s.get("refinements"):
        lines.append(format_refinements(s))
    secs = s.get("seconds", {})
    if secs:
        lines.append("seconds      " + ", ".join(f"{k[:-2]} {v:.2f}" for k, v in secs.items()))
    return "\n".join(lines)


def cmd_generate(args: argparse.Namespace) -> int:
    from kinesics.audio.stream import open_audio_stream
    from kinesics.model import generate_file, load_runtime

    check_outputs(args.out, args.features_out, args.html)
    if (args.audience > 1 or args.audience_model) and args.html is None:
        raise KinesicsError("--audience and --audience-model shape the --html page; give "
                            "--html OUT.html")
    from kinesics.fileio import check_input_file

    for m in args.audience_model:
        check_input_file(m)
    open_audio_stream(args.audio, args.channel)  # a bad audio path is named before any work
    t0 = time.perf_counter()
    runtime = load_runtime(args.model)
    result = generate_file(runtime, args.audio, args.out, policy=args.policy, seed=args.seed,
                           channel=args.channel, features_out=args.features_out)
    if args.html is not None:  # committed with the BVH (the command's output group)
        from pathlib import Path

        from kinesics.serve.export import write_html

        more = [(load_runtime(m), Path(m).name) for m in args.audience_model]
        result["html"] = write_html(runtime, args.audio, args.html, policy=args.policy,
                                    seed=args.seed, channel=args.channel,
                                    model_name=Path(args.model).name,
                                    audience=args.audience, more=more)
    result["seconds"] = round(time.perf_counter() - t0, 3)
    _print(result, args.json, lambda r: (
        f"wrote {args.out}: {r['frames']} frames at {r['fps']:g} fps ({r['audio_s']:.2f} s of "
        f"audio), {r['decisions']} decisions, {r['seconds']:.2f} s "
        f"({r['audio_s'] / max(r['seconds'], 1e-9):.0f}x real time)"
        + (f"\nwrote {r['html']['html']}: {r['html']['bytes'] / 1e6:.2f} MB" if "html" in r
           else "")))
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from kinesics.model import ListenerModel

    model = ListenerModel.load(args.model)
    summary = model.summary()
    summary["model"] = str(args.model)
    _warn(summary)
    _print(summary, args.json, format_summary)
    return 0


def read_feedback(path: str, edges: int | None = None,
                  combinations: int | None = None) -> list[tuple[int, int, str]]:
    """Read a feedback CSV (a header with the columns edge, combination, label, then one row
    per label); every problem is ``FILE:LINE: what was expected, what was found``.

    Parameters
    ----------
    path : str
    edges, combinations : int, optional
        The model's edge and feature-combination counts: ids must lie in ``0..count-1``.

    Raises
    ------
    KinesicsError
        Unreadable or non-UTF-8 file, not CSV (a field over the csv module's size limit, NUL
        bytes), a missing column, a row with too few or too many fields, ids that are not
        whole numbers or not in the model, unknown labels.
    """
    import io

    from kinesics.fileio import check_input_file
    from kinesics.learn.value import LABELS, SCOPES

    check_input_file(path, KinesicsError, "feedback CSV file")
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise KinesicsError(f"{path}: cannot read feedback file ({exc.strerror})") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        col = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise KinesicsError(f"{path}:{line}: expected UTF-8 text, found the byte "
                            f"0x{data[exc.start]:02x} at column {col}; save the file as UTF-8"
                            ) from None
    reader = csv.reader(io.StringIO(text, newline=""))
    need = ("edge", "combination", "label")
    items: list[tuple] = []
    header: list[str] | None = None
    line = 0
    try:
        for row in reader:
            line = reader.line_num
            if not row or all(not c.strip() for c in row):
                continue
            if header is None:
                header = [c.strip() for c in row]
                missing = [c for c in need if c not in header]
                if missing:
                    raise KinesicsError(f"{path}:{line}: expected a header with the columns "
                                        f"edge, combination, label; found {header} (missing "
                                        f"{', '.join(missing)})")
                col = [header.index(c) for c in need]
                scope_col = header.index("scope") if "scope" in header else None
                continue
            if len(row) != len(header):
                raise KinesicsError(f"{path}:{line}: expected {len(header)} fields "
                                    f"({', '.join(header)}), found {len(row)}")
            e_txt, c_txt, label = (row[i].strip() for i in col)
            ids = []
            for what, txt, count in (("edge", e_txt, edges),
                                     ("combination", c_txt, combinations)):
                try:
                    v = int(txt)
                except ValueError:
                    raise KinesicsError(f"{path}:{line}: {what} must be a whole number, found "
                                        f"{txt[:40]!r}") from None
                if count is not None and not 0 <= v < count:
                    raise KinesicsError(f"{path}:{line}: {what} {v} does not exist: the model "
                                        f"has {what}s 0 to {count - 1}")
                ids.append(v)
            if label not in LABELS:
                raise KinesicsError(f"{path}:{line}: label must be one of "
                                    f"{', '.join(LABELS)}, found {label[:40]!r}")
            scope = row[scope_col].strip() if scope_col is not None else ""
            if scope and scope not in SCOPES:
                raise KinesicsError(f"{path}:{line}: scope must be one of "
                                    f"{', '.join(SCOPES)} (or empty), found {scope[:40]!r}")
            items.append((ids[0], ids[1], label, scope or "context"))
    except csv.Error as exc:
        raise KinesicsError(f"{path}:{reader.line_num or line or 1}: not a valid CSV row "
                            f"({exc})") from None
    if header is None:
        raise KinesicsError(f"{path}:1: expected a header with the columns edge, combination, "
                            "label; the file is empty")
    return items


def cmd_refine(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from kinesics.model import ListenerModel

    if args.out is None and not args.list:
        raise KinesicsError("give --out NEW_MODEL for the refined model (or --list to list "
                            "the refinements)")
    changes = bool(args.undo or args.undo_last or args.feedback or args.log or args.paper)
    if args.out is not None:
        check_outputs(args.out)
        if not changes:
            raise KinesicsError("nothing to do: give a FEEDBACK.csv, --log FEEDBACK.jsonl, "
                                "--undo ID and/or --undo-last N")
    model = ListenerModel.load(args.model)
    if args.paper:
        model.settings = replace(model.settings, refine_rule="paper")
    t0 = time.perf_counter()
    sweeps = 0
    if args.undo_last:
        sweeps += model.undo(args.undo_last)
    if args.undo:
        sweeps += model.undo_id(args.undo)
    n = 0
    E, n_f = model.value_.V0_.shape
    if args.feedback:
        items = read_feedback(args.feedback, edges=E, combinations=n_f)
        n = len(items)
        sweeps += model.refine([model.as_refinement(it, source="csv") for it in items])
    if args.log:
        from kinesics.serve.feedback import read_feedback_log

        items = read_feedback_log(args.log, edges=E, combinations=n_f)
        n += len(items)
        sweeps += model.refine(items)
    if args.paper and not (n or args.undo or args.undo_last):
        sweeps += model._rebuild()  # the active labels again, by the paper's rule
    solve_s = time.perf_counter() - t0
    if args.list:
        rows = model.refinements(active_only=not args.all)
        if args.out is None:
            _print({"model": str(args.model), "refine_rule": model.refine_rule,
                    "refinements": rows}, args.json, format_refinements)
            return 0
    model.save(args.out)
    out = {"model": str(args.out), "applied": n, "undone": args.undo_last + len(args.undo),
           "sweeps": sweeps, "solve_s": round(solve_s, 4), "feedback": len(model.feedback_),
           "feedback_active": int(sum(model.active_)), "refine_rule": model.refine_rule,
           "reports": {r.id: model.reports_.get(r.id) for r in model.feedback_[
               len(model.feedback_) - n:]} if n else {}}
    if args.list:
        out["refinements"] = model.refinements(active_only=not args.all)

    def fmt(r: dict) -> str:
        text = (f"wrote {args.out}: applied {n}, undid {r['undone']}, {sweeps} sweeps in "
                f"{solve_s * 1000:.1f} ms; history {r['feedback_active']} active of "
                f"{r['feedback']} ({r['refine_rule']} rule)")
        notes = [f"  {i}: could not: {c}" for i, rep in r["reports"].items() if rep
                 for c in rep.get("could_not", [])]
        if args.list:
            notes.append(format_refinements(r))
        return "\n".join([text, *notes])

    _print(out, args.json, fmt)
    return 0


def format_refinements(r: dict) -> str:
    """The refinement history as a table (``kinesics info`` and ``refine --list``)."""
    rows = r.get("refinements") or []
    if not rows:
        return "refinements  none"
    lines = [f"refinements  {len(rows)} ({r.get('refine_rule', '?')} rule)",
             "  id              label     scope       context  frames  edges  forbidden  "
             "source   time"]
    for x in rows:
        when = (time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(x["time"])) if x["time"]
                else "-")
        def n(v):
            return "-" if v is None else str(v)

        lines.append(f"  {x['id']:<15} {x['label']:<9} {x['scope']:<11} {x['combination']:>7}"
                     f"  {x['frames']:>6}  {n(x['edges']):>5}  {n(x['forbidden_edges']):>9}  "
                     f"{x['source']:<8} {when}{'' if x['active'] else '  (undone)'}")
    return "\n".join(lines)
