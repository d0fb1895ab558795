"""Commands ``kinesics countdown`` (sync stimulus) and ``kinesics sync`` (align a raw take)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from kinesics.cli import add_number, check_output_folder, check_outputs, progress

PROTOCOL = (
    "Protocol: play the stimulus of 'kinesics countdown' to the actor while recording motion and "
    "audio. Through each countdown ('3, 2, 1', one tone a second) the actor holds still for at "
    "least 1.5 s; on the cue (the click after the last tone) they turn one joint sharply by "
    "about 20 degrees (a head nod or turn, or an arm raise; at least 10 degrees within 0.6 s, "
    "in about 0.3 s), the same move at both cues. Move ON the click, not after it: the "
    "countdown lets the actor anticipate it; a constant reaction delay becomes part of the "
    "offset (give it with --reaction-s), and a different delay at the two cues is reported "
    "(the sync refuses when the two events disagree by more than clock drift and their "
    "timing explain, when the end move is not the same move as the start move, or when a hold "
    "is shorter than 1 s; exit status 2 with what is missing or late; --start-move and "
    "--end-move mark the moves by hand). The aligned take runs from the start cue to the end "
    "cue; with the default stimulus, --trim-start 2 --trim-end 4 keep exactly the speech "
    "(settle_s after the start cue; gap_s + the 3 s closing countdown before the end cue; "
    "'kinesics countdown' prints the values for its layout).")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the capture commands."""
    p = subparsers.add_parser(
        "countdown", help="write the sync stimulus: countdown + cue, speech, countdown + cue",
        description="Write the audio to play to the actor: a '3, 2, 1' countdown of tones and a "
                    "sharp cue before the speech, and the same after it. The actor holds a "
                    "still posture through each countdown and moves sharply at the cue "
                    "(see 'kinesics sync --help' for the protocol).")
    p.add_argument("speech", metavar="SPEECH.wav", help="the speech to respond to")
    p.add_argument("--out", required=True, metavar="STIMULUS.wav", help="stimulus to write")
    add_number(p, "--channel", kind=int, lo=0, hi=1023, default=None,
               help="audio channel of SPEECH to use, 0-based (default: mix down)")
    p.add_argument("--meta", metavar="META.json", default=None,
                   help="also write the cue times and layout as JSON")
    add_number(p, "--settle-s", lo=0.03, hi=60.0, default=2.0,
               help="seconds from the start cue to the speech (default 2)")
    add_number(p, "--gap-s", lo=0.0, hi=60.0, default=1.0,
               help="seconds from the speech's end to the closing countdown (default 1)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=countdown_command)

    p = subparsers.add_parser(
        "sync", help="align a raw take's motion and audio by its sync events",
        description="Find the sync cue in the audio and the actor's sharp move out of the held "
                    "posture in the motion, at both ends (paired by their separation, timed "
                    "between frames); fit the offset, and the clock drift where the events can "
                    "tell it; write the aligned take (NAME.bvh + NAME.wav, the audio on the "
                    "motion's clock, from the start cue to the end cue). " + PROTOCOL)
    p.add_argument("bvh", metavar="TAKE.bvh")
    p.add_argument("wav", metavar="TAKE.wav")
    p.add_argument("--out", required=True, metavar="DIR", help="capture folder to write into")
    p.add_argument("--name", default=None, help="take name (default: the BVH's stem)")
    add_number(p, "--channel", kind=int, lo=0, hi=1023, default=None,
               help="audio channel, 0-based (default: mix)")
    add_number(p, "--trim-start", lo=0.0, hi=3600.0, default=0.0, metavar="S",
               help="also drop S seconds after the start cue (2 with the default stimulus: "
                    "the settle time before the speech)")
    add_number(p, "--trim-end", lo=0.0, hi=3600.0, default=0.0, metavar="S",
               help="also drop S seconds before the end cue (4 with the default stimulus: "
                    "the gap after the speech and the closing countdown)")
    add_number(p, "--reaction-s", lo=0.0, hi=2.0, default=0.0, metavar="S",
               help="the actor's reaction time to the cue (default 0: part of the offset)")
    add_number(p, "--cue-threshold", lo=0.0, hi=1.0, lo_open=True, default=0.5,
               help="matched-filter score a cue must reach (default 0.5)")
    p.add_argument("--drift", choices=("auto", "fit", "none"), default="auto",
                   help="clock drift: 'auto' (default) fits it only when the two events can "
                        "tell it from their timing uncertainty, 'fit' always, 'none' never "
                        "(offset only, e.g. when the actor reacted differently at the cues)")
    add_number(p, "--max-drift-ppm", lo=0.0, hi=10000.0, default=300.0,
               help="largest clock drift accepted (parts per million, default 300); events "
                    "that disagree by more are refused")
    add_number(p, "--start-move", lo=0.0, hi=1e6, default=None, metavar="S",
               help="hand-marked onset of the start sync move (seconds of motion); with "
                    "--end-move, for takes where the actor did something unexpected")
    add_number(p, "--end-move", lo=0.0, hi=1e6, default=None, metavar="S",
               help="hand-marked onset of the end sync move (seconds of motion)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.set_defaults(func=sync_command)


def countdown_command(args: argparse.Namespace) -> int:
    """``kinesics countdown``."""
    from kinesics.audio import read_audio
    from kinesics.capture.countdown import make_stimulus
    from kinesics.capture.take import save_audio
    from kinesics.fileio import atomic_write

    check_outputs(args.out, args.meta)
    speech = read_audio(args.speech, channel=args.channel)
    samples, sr, meta = make_stimulus(speech, settle_s=args.settle_s, gap_s=args.gap_s)
    out = Path(args.out)
    save_audio(out, samples, sr)
    meta = dict(meta, speech_path=str(args.speech), path=str(out))
    lay = meta["layout"]
    meta["sync_trim_s"] = [lay["settle_s"], lay["gap_s"] + lay["count"] * lay["interval_s"]]
    if args.meta:
        with atomic_write(args.meta, "w", encoding="utf-8") as fh:
            json.dump(meta, fh, indent=2)
    trim = meta["sync_trim_s"]
    if args.json:
        print(json.dumps(meta))
    else:
        print(f"wrote {out}: {meta['duration_s']:.2f} s at {sr:g} Hz; start cue at "
              f"{meta['start_cue_s']:.3f} s, speech {meta['speech_start_s']:.3f}-"
              f"{meta['speech_end_s']:.3f} s, end cue at {meta['end_cue_s']:.3f} s; after "
              f"recording, 'kinesics sync ... --trim-start {trim[0]:g} --trim-end {trim[1]:g}' "
              "keeps only the speech")
    return 0


def sync_command(args: argparse.Namespace) -> int:
    """``kinesics sync``."""
    import soundfile as sf

    from kinesics.audio import read_audio
    from kinesics.capture.sync import align_take
    from kinesics.capture.take import save_take
    from kinesics.errors import CaptureError
    from kinesics.motion.bvh import read_bvh

    if (args.start_move is None) != (args.end_move is None):
        raise CaptureError("--start-move and --end-move go together: mark both sync moves "
                           "(motion seconds) or neither")
    out = Path(args.out)
    check_output_folder(out)
    motion = read_bvh(args.bvh)
    audio = read_audio(args.wav, channel=args.channel)
    progress(f"sync: {args.bvh} ({motion.n_frames} frames at {motion.fps:g} fps), "
             f"{args.wav} ({audio.duration_s:.2f} s at {audio.sample_rate:g} Hz)")
    aligned, samples, report = align_take(
        motion, audio, trim_start_s=args.trim_start, trim_end_s=args.trim_end,
        reaction_s=args.reaction_s, cue_threshold=args.cue_threshold, drift=args.drift,
        max_drift_ppm=args.max_drift_ppm, start_move_s=args.start_move,
        end_move_s=args.end_move)
    for w in report.warnings:
        progress(f"sync: warning: {w}")
    for w in report.notes:
        progress(f"sync: note: {w}")
    try:
        subtype = sf.info(args.wav).subtype
    except (sf.LibsndfileError, RuntimeError):
        subtype = "PCM_16"
    if subtype not in ("PCM_16", "PCM_24", "PCM_32", "FLOAT", "DOUBLE"):
        subtype = "PCM_16"
    if subtype.startswith("PCM"):
        samples = np.clip(samples, -1.0, 1.0)  # interpolation may overshoot by a hair
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    name = args.name or Path(args.bvh).stem
    try:
        bvh_path, wav_path = save_take(out, name, aligned, samples, report.sample_rate,
                                       subtype=subtype)
    except BaseException:
        if created and not any(out.iterdir()):
            out.rmdir()  # leave no empty folder behind either
        raise
    d = dict(report.to_dict(), bvh=str(bvh_path), wav=str(wav_path), name=name)
    if args.json:
        print(json.dumps(d))
    else:
        drift = (f"drift {report.drift_ppm:+.1f} +- {report.drift_sigma_ppm:.1f} ppm"
                 if report.drift_fitted else
                 f"drift not fitted (+- {report.drift_sigma_ppm:.0f} ppm from the events)")
        print(f"take {name}: offset {report.offset_s:+.4f} +- {report.offset_sigma_s * 1000:.1f} "
              f"ms, {drift}; alignment error at the events "
              f"{', '.join(f'{r * 1000:+.1f}' for r in report.residuals_s)} ms (+- "
              f"{', '.join(f'{r * 1000:.1f}' for r in report.alignment_sigma_s)} ms)")
        print(f"  cues in audio at {report.audio_events_s[0]:.3f} s and "
              f"{report.audio_events_s[1]:.3f} s; moves in motion at "
              f"{report.motion_events_s[0]:.3f} s and {report.motion_events_s[1]:.3f} s")
        print(f"  wrote {bvh_path} and {wav_path}: {report.n_frames} frames "
              f"({report.duration_s:.2f} s, motion frames {report.start_frame}-"
              f"{report.end_frame - 1})")
    return 0
