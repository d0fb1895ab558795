"""Command ``kinesics evaluate``: cross-validate a listener on a capture and write a report."""

from __future__ import annotations

import argparse
import json

from kinesics.cli import add_number, add_seed, check_output_folder, progress

POLICIES = ("value", "greedy", "random")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``evaluate`` command."""
    p = subparsers.add_parser(
        "evaluate", help="leave takes out, train, generate, compare with the real motion",
        description="Cross-validate a listener model on a capture: for each fold, train on "
                    "the other takes, generate for the held-out takes' voice with the value, "
                    "greedy and random policies, and compare with the held-out real motion "
                    "and, when the capture has known answers (NAME.answer.json), with them: "
                    "mutual information, per-feature code distributions, share of time in "
                    "the right posture, nod timing, lags, angular-speed distributions, "
                    "transition pops, jerk. Writes REPORT_DIR/report.json and report.html.")
    p.add_argument("capture", metavar="CAPTURE_DIR", help="capture folder")
    p.add_argument("--out", required=True, metavar="REPORT_DIR",
                   help="folder for report.json and report.html (created if missing)")
    add_number(p, "--folds", kind=int, lo=2, hi=100, default=None,
               help="folds over takes (default: leave one take out, at most 5)")
    add_seed(p, "seed of folds, model and controllers")
    add_number(p, "--seeds", kind=int, lo=1, hi=100, default=3,
               help="controller seeds per policy and held-out take (default 3)")
    p.add_argument("--policies", default="value,greedy,random",
                   help="comma-separated policies (default value,greedy,random)")
    p.add_argument("--diagnose", action="store_true",
                   help="also measure each step's ceiling (features, graph, choice rule) with "
                        "oracles; needs known answers (about doubles the time)")
    p.add_argument("--json", action="store_true",
                   help="print the figures and bars as one JSON object")
    p.set_defaults(func=evaluate_command)


def evaluate_command(args: argparse.Namespace) -> int:
    """``kinesics evaluate``."""
    from kinesics.errors import KinesicsError
    from kinesics.evaluation import evaluate_capture
    from kinesics.evaluation.report import format_table, write_report
    from kinesics.fileio import clean_json

    pols = [x.strip() for x in args.policies.split(",") if x.strip()]
    bad = [x for x in pols if x not in POLICIES]
    if bad or not pols:
        raise KinesicsError(f"--policies: expected a comma-separated list of "
                            f"{', '.join(POLICIES)}, got {args.policies!r}")
    check_output_folder(args.out)
    rep = evaluate_capture(args.capture, folds=args.folds, seed=args.seed, policies=pols,
                           progress=progress, n_seeds=args.seeds, diagnose=args.diagnose)
    paths = write_report(rep, args.out)
    progress(f"wrote {paths['json']} and {paths['html']}")
    if args.json:
        out = {k: rep[k] for k in ("capture", "takes", "has_answer", "policies", "n_folds",
                                   "n_seeds", "seed", "figures", "bars")}
        if "diagnosis" in rep:
            out["diagnosis"] = rep["diagnosis"]["figures"]
        out["report"] = {k: str(v) for k, v in paths.items()}
        print(json.dumps(clean_json(out), allow_nan=False))
    else:
        print(format_table(rep))
        if "diagnosis" in rep:
            from kinesics.evaluation.diagnose import format_diagnosis

            print("ceilings per step (kinesics.evaluation.diagnose):")
            print(format_diagnosis(rep["diagnosis"]))
    return 0
