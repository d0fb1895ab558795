"""Command ``kinesics demo``: the whole method on built-in synthetic scenarios."""

from __future__ import annotations

import argparse
import json

from kinesics.cli import add_number, add_seed, check_output_folder, progress


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``demo`` command."""
    p = subparsers.add_parser(
        "demo", help="build the built-in scenarios, train, respond to new speech, evaluate",
        description="For each built-in scenario (interest, exercise, anger): build a capture "
                    "of synthetic speech answered by a scripted listener (procedural motion), "
                    "train a model, generate responses to new synthetic speech (BVH) with the "
                    "value, greedy and random policies, evaluate them against the known "
                    "answer and print one table. Needs no data.")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="folder for every file the demo writes (created; replaced per run)")
    add_number(p, "--seconds", lo=10.0, hi=3600.0, default=60.0,
               help="length of each synthetic take in seconds (default 60)")
    add_seed(p, "seed of everything")
    p.add_argument("--scenarios", default=None,
                   help="comma-separated subset of interest,exercise,anger (default all)")
    add_number(p, "--train-takes", kind=int, lo=1, hi=20, default=3,
               help="training takes (default 3)")
    add_number(p, "--test-takes", kind=int, lo=1, hi=20, default=2,
               help="new-speech takes (default 2)")
    add_number(p, "--seeds", kind=int, lo=1, hi=100, default=3,
               help="controller seeds per policy (default 3)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    # the demo writes captures and reads them back: its files are committed one by one
    p.set_defaults(func=demo_command, group_outputs=False)


def demo_command(args: argparse.Namespace) -> int:
    """``kinesics demo``."""
    from kinesics.evaluation.demo import format_demo_table, run_demo
    from kinesics.fileio import clean_json

    check_output_folder(args.out)
    scen = None if args.scenarios is None else [s.strip() for s in args.scenarios.split(",")
                                                if s.strip()]
    res = run_demo(args.out, seconds=args.seconds, seed=args.seed, scenarios=scen,
                   n_train=args.train_takes, n_test=args.test_takes, n_seeds=args.seeds,
                   progress=progress)
    if args.json:
        print(json.dumps(clean_json(res), allow_nan=False))
    else:
        print(format_demo_table(res))
        print(serve_hint(args.out, [r["scenario"] for r in res["rows"]]))
    return 0


def serve_hint(out: str, scenarios: list[str]) -> str:
    """The command that opens the page with the demo's listeners (one per scenario)."""
    import shlex
    from pathlib import Path

    models = " ".join(shlex.quote(str(Path(out) / s / "model.kin")) for s in scenarios)
    return (f"\nsee them listen (one voice, {len(scenarios)} listeners):\n"
            f"  .venv/bin/kinesics serve {models}\n"
            f"  then open http://127.0.0.1:8000/?audience={max(len(scenarios), 3)}")
