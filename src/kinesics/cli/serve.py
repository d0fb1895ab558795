"""``kinesics serve``: the live server (WebSocket sessions, --play, VMC output, refinement)."""

from __future__ import annotations

import argparse
import json
import sys

from kinesics.cli import add_number, add_seed, check_outputs, progress
from kinesics.errors import KinesicsError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "serve", help="serve a model live: WebSocket sessions, --play FILE, VMC output",
        description="Serve a listener model: each WebSocket client at /ws streams audio and "
                    "gets pose frames (docs/protocol.md); --play streams a file as if live; "
                    "--vmc sends the frames to a VMC (OSC/UDP) receiver. Feedback presses are "
                    "logged (fsynced) and refine the model while it plays. Needs the live "
                    "extra: pip install 'kinesics[live]'.")
    p.add_argument("model", metavar="MODEL", help="model file (kinesics train --out); never "
                                                  "overwritten")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only; "
                        "anything else, e.g. 0.0.0.0, needs the per-run token printed in the "
                        "URL)")
    p.add_argument("--allow-origin", metavar="ORIGIN", action="append", default=[],
                   help="also let pages of this origin (e.g. http://localhost:3000) open "
                        "sessions; repeatable (default: only the server's own page)")
    p.add_argument("--token", metavar="VALUE", default=None,
                   help="the secret every page load and /ws connection must carry "
                        "(?token=VALUE); default: a new random one per run when listening "
                        "beyond loopback, none on loopback")
    add_number(p, "--port", kind=int, lo=0, hi=65535, default=8000,
               help="TCP port (default 8000; 0: any free port)")
    p.add_argument("--no-http", action="store_true",
                   help="no HTTP/WebSocket server (headless: --play with --vmc)")
    p.add_argument("--play", metavar="FILE.wav", default=None,
                   help="stream this audio file into a session in real time")
    add_number(p, "--speed", lo=0.0, hi=1000.0, lo_open=True, default=1.0,
               help="play the file this many times faster than real time (default 1)")
    p.add_argument("--loop", action="store_true", help="play the file over and over")
    p.add_argument("--policy", choices=("value", "greedy", "random"), default="value",
                   help="policy of the --play session")
    add_seed(p, "seed of the --play session")
    p.add_argument("--vmc", metavar="HOST[:PORT]", default=None,
                   help="send frames as VMC over OSC/UDP (default port 39539): the --play "
                        "session's, else the oldest WebSocket session's")
    p.add_argument("--vmc-map", metavar="MAP.json", default=None,
                   help='JSON object {"UnityBone": "joint" | null} overriding the default '
                        "bone map")
    add_number(p, "--vmc-scale", lo=0.0, hi=1e6, lo_open=True, default=1.0,
               help="metres per length unit of the capture (default 1)")
    add_number(p, "--reaction-s", lo=0.0, hi=30.0, hi_open=True, default=0.5,
               help="a press rates what was on screen this long before it (default 0.5)")
    p.add_argument("--feedback-log", metavar="LOG.jsonl", default=None,
                   help="append presses here (default ./MODELNAME.feedback.jsonl)")
    p.add_argument("--save-to", metavar="NEW.kin", default=None,
                   help="write the refined model here on exit and on a 'save' message")
    add_number(p, "--max-sessions", kind=int, lo=1, hi=100_000, default=256,
               help="sessions held at once (default 256)")
    add_number(p, "--workers", kind=int, lo=0, hi=64, default=0, metavar="N",
               help="run the sessions in N worker processes (default 0: in the server's "
                    "own process; Praat holds the GIL, so one process uses one core)")
    p.add_argument("--refine", choices=("process", "thread"), default="process",
                   help="solve refinements in a child process (default: keeps the GIL free "
                        "for the sessions) or in a thread of the server")
    add_number(p, "--max-message", kind=int, lo=1024, hi=1 << 30, default=1 << 20,
               metavar="BYTES", help="largest binary message accepted (default 1 MiB)")
    p.add_argument("--log-level", default="warning",
                   choices=("critical", "error", "warning", "info", "debug"),
                   help="uvicorn's log level")
    p.add_argument("--json", action="store_true", help="print the exit summary as JSON")
    # a server writes files while it runs (the log, a model on a 'save' message): each one is
    # committed when written, not when the command ends
    p.set_defaults(func=cmd_serve, group_outputs=False)


def _need_live_extra() -> None:
    import importlib.util

    missing = [m for m in ("starlette", "uvicorn", "pythonosc")
               if importlib.util.find_spec(m) is None]
    if missing:
        raise KinesicsError(f"kinesics serve needs the live extra ({', '.join(missing)} not "
                            "installed): pip install 'kinesics[live]'")


def cmd_serve(args: argparse.Namespace) -> int:
    from kinesics.fileio import check_input_file

    _need_live_extra()
    from kinesics.serve.app import Limits, ServeConfig, run
    from kinesics.serve.vmc import parse_target

    check_input_file(args.model)
    if args.play:
        check_input_file(args.play)
    check_outputs(args.save_to)
    vmc_map = {}
    if args.vmc_map:
        check_input_file(args.vmc_map)
        try:
            with open(args.vmc_map, encoding="utf-8") as fh:
                vmc_map = json.load(fh)
        except ValueError as exc:
            raise KinesicsError(f"{args.vmc_map}: not JSON ({exc})") from None
        if not isinstance(vmc_map, dict) or not all(
                isinstance(v, str | type(None)) for v in vmc_map.values()):
            raise KinesicsError(f'{args.vmc_map}: expected a JSON object {{"UnityBone": '
                                f'"joint name" or null}}')
    cfg = ServeConfig(model=args.model, host=args.host, port=args.port, http=not args.no_http,
                      play=args.play, speed=args.speed, loop_play=args.loop,
                      policy=args.policy, seed=args.seed,
                      vmc=None if args.vmc is None else parse_target(args.vmc),
                      vmc_map=vmc_map, vmc_scale=args.vmc_scale, reaction_s=args.reaction_s,
                      feedback_log=args.feedback_log, save_to=args.save_to,
                      max_sessions=args.max_sessions, refine=args.refine,
                      workers=args.workers,
                      limits=Limits(max_message_bytes=args.max_message),
                      log_level=args.log_level, allow_origins=tuple(args.allow_origin),
                      token=args.token)
    from kinesics.serve.security import is_loopback_host

    if not is_loopback_host(args.host) and not args.no_http:
        progress(f"listening on {args.host}: every page load and session needs the token in "
                 "the URL below (no TLS: put a reverse proxy in front for that)")

    def ready(info: dict) -> None:
        if info.get("url"):
            print(f"serving {info['url']}", flush=True)
        if info.get("play"):
            progress(f"playing {info['play']} at {args.speed:g}x")
        if info.get("vmc"):
            v = info["vmc"]
            progress(f"VMC to {v['target']}: " + ", ".join(f"{b}={j}"
                                                           for b, j in v["bones"].items()))
        if info.get("feedback_log"):
            progress(f"feedback log {info['feedback_log']}")

    result = run(cfg, ready)
    if result.get("save_error"):
        progress(f"kinesics: error: {result['save_error']}")
    if args.json:
        json.dump(result, sys.stdout)
        print()
    else:
        saved = f", saved {result['saved']}" if result.get("saved") else ""
        progress(f"stopped: {result['presses']} presses{saved}")
    return 2 if result.get("save_error") else 0
