"""Command line: ``kinesics <command> ...``. Thin: parses arguments, calls the library, prints.

Each area has its own module here with ``register(subparsers)``; a command's handler takes the
parsed arguments and returns an exit code. Errors derived from :class:`KinesicsError` print as
one line on stderr with exit code 2 (``--debug`` shows the traceback).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from kinesics import __version__
from kinesics.errors import KinesicsError

# Modules under kinesics.cli that add commands, in help order.
COMMAND_MODULES = ("bvh", "graph", "audio", "capture", "learn", "model", "evaluate", "demo")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every command registered."""
    parser = argparse.ArgumentParser(
        prog="kinesics",
        description="Responsive listening body language: motion graphs driven by a voice.",
    )
    parser.add_argument("--version", action="version", version=f"kinesics {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(f"kinesics.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"kinesics.cli.{name}":
                continue
            raise
        mod.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``kinesics`` command; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except KinesicsError as exc:
        if args.debug:
            raise
        print(f"kinesics: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("kinesics: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # stdout closed early (e.g. piped into `head`): not an error of ours
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0


def progress(message: str) -> None:
    """Print a progress line on stderr (commands keep stdout for results)."""
    print(message, file=sys.stderr, flush=True)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
