"""Command line: ``kinesics <command> ...``. Thin: parses arguments, calls the library, prints.

Each area has its own module here with ``register(subparsers)``; a command's handler takes the
parsed arguments and returns an exit code.

What every command guarantees (the README's "Guarantees"):

- An error it can name (a :class:`KinesicsError`, a bad argument, an operating-system error)
  prints one line on stderr and exits with status 2; ``--debug`` shows the traceback.
- Every numeric option has a range, stated in ``--help`` and checked before any work
  (:func:`add_number`); every output path is checked before any work (:func:`check_outputs`).
- All files of one command are committed together or not at all
  (:func:`kinesics.fileio.output_group`): an error, Ctrl-C (SIGINT), SIGTERM or SIGHUP leaves
  neither a half-written output nor a temporary file, and previous outputs untouched.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import math
import os
import signal
import sys
import threading
from collections.abc import Sequence

from kinesics import __version__
from kinesics.errors import KinesicsError

# Modules under kinesics.cli that add commands, in help order.
COMMAND_MODULES = ("bvh", "graph", "audio", "capture", "learn", "model", "evaluate", "demo",
                   "serve")
#: The module that adds each command: a command line that names one builds only that module's
#: parsers (every parser of every command takes ~20 ms to build). The tests check it against
#: what the modules register.
COMMANDS = {"bvh": "bvh", "graph": "graph", "features": "audio", "countdown": "capture",
            "sync": "capture", "quantize": "learn", "train": "model", "generate": "model",
            "info": "model", "refine": "model", "evaluate": "evaluate", "demo": "demo",
            "serve": "serve"}

#: Seeds: what numpy's generators accept.
SEED_MAX = 2**32 - 1


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (and exit status 2)."""

    def error(self, message: str):  # noqa: D102 - argparse API
        print(f"{self.prog}: error: {message} (see '{self.prog} --help')", file=sys.stderr)
        sys.exit(2)


def _fmt(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def number(kind: type = float, lo: float | None = None, hi: float | None = None, *,
           lo_open: bool = False, hi_open: bool = False):
    """An argparse ``type=`` that parses ``kind`` (int or float) and checks the range.

    ``lo``/``hi`` are inclusive unless ``lo_open``/``hi_open``; floats must be finite.
    """
    rng = describe_range(kind, lo, hi, lo_open=lo_open, hi_open=hi_open)

    def parse(text: str):
        try:
            v = kind(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(
                f"expected {'a whole number' if kind is int else 'a number'} {rng}, got "
                f"{text!r}") from None
        bad = (kind is float and not math.isfinite(v)) \
            or (lo is not None and (v <= lo if lo_open else v < lo)) \
            or (hi is not None and (v >= hi if hi_open else v > hi))
        if bad:
            raise argparse.ArgumentTypeError(f"expected a number {rng}, got {text!r}")
        return v

    parse.__name__ = kind.__name__  # argparse names the type in some messages
    parse.range = (kind, lo, hi, lo_open, hi_open)  # what the fuzz tests check against
    return parse


def describe_range(kind: type, lo: float | None, hi: float | None, *, lo_open: bool = False,
                   hi_open: bool = False) -> str:
    """``"from 1 to 1000"``, ``"above 0 and at most 10"``, ``">= 0"`` ... for messages."""
    if lo is not None and hi is not None:
        a = f"above {_fmt(lo)}" if lo_open else f"from {_fmt(lo)}"
        b = f"below {_fmt(hi)}" if hi_open else (f"at most {_fmt(hi)}" if lo_open
                                                 else f"to {_fmt(hi)}")
        return f"{a} {'and ' if lo_open else ''}{b}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {_fmt(lo)}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {_fmt(hi)}"
    return "(any finite value)" if kind is float else ""


def add_number(p: argparse.ArgumentParser, *flags: str, kind: type = float,
               lo: float | None = None, hi: float | None = None, lo_open: bool = False,
               hi_open: bool = False, help: str = "", **kwargs) -> argparse.Action:
    """``p.add_argument`` for a number with a range, stated in ``--help`` and checked by the
    parser before the command runs (an out-of-range value is a one-line error, status 2)."""
    rng = describe_range(kind, lo, hi, lo_open=lo_open, hi_open=hi_open)
    text = f"{help}; {rng}" if help else rng
    return p.add_argument(*flags, type=number(kind, lo, hi, lo_open=lo_open, hi_open=hi_open),
                          help=text, **kwargs)


def add_seed(p: argparse.ArgumentParser, help: str = "seed", default: int = 0
             ) -> argparse.Action:
    """The ``--seed N`` option of every command (0 to 2**32 - 1)."""
    return add_number(p, "--seed", kind=int, lo=0, hi=SEED_MAX, default=default,
                      help=f"{help} (default {default})")


def check_outputs(*paths: str | os.PathLike | None) -> None:
    """Check every output file of a command before any work: each must be writable
    (:func:`kinesics.fileio.check_output_file`) and no two may be the same file."""
    from kinesics.fileio import check_output_file

    seen: dict[str, str] = {}
    for p in paths:
        if p is None:
            continue
        real = os.path.realpath(check_output_file(p))
        if real in seen:
            raise KinesicsError(f"two outputs name the same file: {seen[real]} and {p}")
        seen[real] = str(p)


def check_output_folder(path: str | os.PathLike) -> None:
    """Check an output folder before any work: an existing folder, or one that can be
    created (its parent exists and is writable); never an existing file."""
    name = os.fspath(path)
    if name == "":
        raise KinesicsError("cannot write into '': expected a folder name, got an empty string")
    if os.path.isdir(name):
        if not os.access(name, os.W_OK | os.X_OK):
            raise KinesicsError(f"cannot write into {name}: permission denied")
        return
    if os.path.lexists(name):
        raise KinesicsError(f"cannot write into {name}: it exists and is not a folder")
    parent = os.path.dirname(os.path.abspath(name))
    if not os.path.isdir(parent):
        raise KinesicsError(f"cannot create the folder {name}: its parent {parent} does not "
                            "exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise KinesicsError(f"cannot create the folder {name}: permission denied in {parent}")
    if len(os.fsencode(os.path.basename(name))) > 255:
        raise KinesicsError(f"cannot create the folder {name[:40]}...: the name is longer than "
                            "255 bytes")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser with every command registered, or, given a ``command`` of
    :data:`COMMANDS`, with those of its module only (what parsing that command needs)."""
    modules = (COMMANDS[command],) if command in COMMANDS else COMMAND_MODULES
    parser = Parser(
        prog="kinesics",
        description="Responsive listening body language: motion graphs driven by a voice.",
    )
    parser.add_argument("--version", action="version", version=f"kinesics {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in modules:
        try:
            mod = importlib.import_module(f"kinesics.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"kinesics.cli.{name}":
                continue
            raise
        mod.register(sub)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP arrived: unwound like Ctrl-C, so that every temporary file goes."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _on_signal(signum: int, frame) -> None:
    raise Terminated(signum)


@contextlib.contextmanager
def _signals_as_interrupts():
    """SIGTERM and SIGHUP raise :class:`Terminated` for the duration (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {}
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None:
            old[sig] = signal.signal(sig, _on_signal)
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``kinesics`` command; returns the exit code."""
    args_in = sys.argv[1:] if argv is None else list(argv)
    named = next((a for a in args_in if not a.startswith("-")), None)  # --debug takes no value
    parser = build_parser(named)
    try:
        args = parser.parse_args(args_in)
    except SystemExit as exc:  # a bad argument (one line already printed), --help, --version
        return exc.code if isinstance(exc.code, int) else 2
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    from kinesics.fileio import output_group  # numpy: not needed for --help

    group = output_group() if getattr(args, "group_outputs", True) else contextlib.nullcontext()
    try:
        with _signals_as_interrupts(), group:
            return int(args.func(args) or 0)
    except KinesicsError as exc:
        if args.debug:
            raise
        print(f"kinesics: error: {exc}", file=sys.stderr)
        return 2
    except Terminated as exc:
        name = signal.Signals(exc.signum).name
        print(f"kinesics: terminated by {name}; no output was written", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        print("kinesics: interrupted; no output was written", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # stdout closed early (e.g. piped into `head`): not an error of ours
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
    except OSError as exc:  # the environment refused something (a file, a folder, a device)
        if args.debug:
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"kinesics: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except MemoryError:
        if args.debug:
            raise
        print("kinesics: error: out of memory; use smaller inputs or options", file=sys.stderr)
        return 2


def progress(message: str) -> None:
    """Print a progress line on stderr (commands keep stdout for results)."""
    print(message, file=sys.stderr, flush=True)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
