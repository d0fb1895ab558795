"""Commands ``kinesics countdown`` (sync stimulus) and ``kinesics sync`` (align a raw take)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from kinesics.cli import progress
from kinesics.errors import CaptureError


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the capture commands."""
    p = subparsers.add_parser(
        "countdown", help="write the sync stimulus: countdown + cue, speech, countdown + cue",
        description="Write the audio to play to the actor: a '3, 2, 1' countdown of tones and a "
                    "sharp cue before the speech, and the same after it. The actor holds a "
                    "still posture through each countdown and moves sharply at the cue.")
    p.add_argument("speech", metavar="SPEECH.wav", help="the speech to respond to")
    p.add_argument("--out", required=True, metavar="STIMULUS.wav", help="stimulus to write")
    p.add_argument("--channel", type=int, default=None,
                   help="audio channel of SPEECH to use (default: mix down)")
    p.add_argument("--meta", metavar="META.json", default=None,
                   help="also write the cue times and layout as JSON")
    p.add_argument("--settle-s", type=float, default=2.0,
                   help="seconds from the start cue to the speech (default 2)")
    p.add_argument("--gap-s", type=float, default=1.0,
                   help="seconds from the speech's end to the closing countdown (default 1)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=countdown_command)

    p = subparsers.add_parser(
        "sync", help="align a raw take's motion and audio by its sync events",
        description="Find the sync cue in the audio and the actor's sharp move out of the held "
                    "posture in the motion, at both ends; fit offset and clock drift; write "
                    "the aligned take (NAME.bvh + NAME.wav, the audio on the motion's clock, "
                    "from the start cue to the end cue).")
    p.add_argument("bvh", metavar="TAKE.bvh")
    p.add_argument("wav", metavar="TAKE.wav")
    p.add_argument("--out", required=True, metavar="DIR", help="capture folder to write into")
    p.add_argument("--name", default=None, help="take name (default: the BVH's stem)")
    p.add_argument("--channel", type=int, default=None, help="audio channel (default: mix)")
    p.add_argument("--trim-start", type=float, default=0.0, metavar="S",
                   help="also drop S seconds after the start cue")
    p.add_argument("--trim-end", type=float, default=0.0, metavar="S",
                   help="also drop S seconds before the end cue")
    p.add_argument("--reaction-s", type=float, default=0.0, metavar="S",
                   help="the actor's reaction time to the cue (default 0: part of the offset)")
    p.add_argument("--cue-threshold", type=float, default=0.5,
                   help="matched-filter score a cue must reach, 0-1 (default 0.5)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.set_defaults(func=sync_command)


def countdown_command(args: argparse.Namespace) -> int:
    """``kinesics countdown``."""
    from kinesics.audio import read_audio
    from kinesics.capture.countdown import make_stimulus
    from kinesics.capture.take import save_audio
    from kinesics.fileio import atomic_write

    speech = read_audio(args.speech, channel=args.channel)
    samples, sr, meta = make_stimulus(speech, settle_s=args.settle_s, gap_s=args.gap_s)
    out = Path(args.out)
    save_audio(out, samples, sr)
    meta = dict(meta, speech_path=str(args.speech), path=str(out))
    if args.meta:
        with atomic_write(args.meta, "w", encoding="utf-8") as fh:
            json.dump(meta, fh, indent=2)
    if args.json:
        print(json.dumps(meta))
    else:
        print(f"wrote {out}: {meta['duration_s']:.2f} s at {sr:g} Hz; start cue at "
              f"{meta['start_cue_s']:.3f} s, speech {meta['speech_start_s']:.3f}-"
              f"{meta['speech_end_s']:.3f} s, end cue at {meta['end_cue_s']:.3f} s")
    return 0


def sync_command(args: argparse.Namespace) -> int:
    """``kinesics sync``."""
    import soundfile as sf

    from kinesics.audio import read_audio
    from kinesics.capture.sync import align_take
    from kinesics.capture.take import save_take
    from kinesics.motion.bvh import read_bvh

    motion = read_bvh(args.bvh)
    audio = read_audio(args.wav, channel=args.channel)
    progress(f"sync: {args.bvh} ({motion.n_frames} frames at {motion.fps:g} fps), "
             f"{args.wav} ({audio.duration_s:.2f} s at {audio.sample_rate:g} Hz)")
    aligned, samples, report = align_take(
        motion, audio, trim_start_s=args.trim_start, trim_end_s=args.trim_end,
        reaction_s=args.reaction_s, cue_threshold=args.cue_threshold)
    try:
        subtype = sf.info(args.wav).subtype
    except (sf.LibsndfileError, RuntimeError):
        subtype = "PCM_16"
    if subtype not in ("PCM_16", "PCM_24", "PCM_32", "FLOAT", "DOUBLE"):
        subtype = "PCM_16"
    if subtype.startswith("PCM"):
        samples = np.clip(samples, -1.0, 1.0)  # interpolation may overshoot by a hair
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CaptureError(f"--out {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    name = args.name or Path(args.bvh).stem
    bvh_path, wav_path = save_take(out, name, aligned, samples, report.sample_rate,
                                   subtype=subtype)
    d = dict(report.to_dict(), bvh=str(bvh_path), wav=str(wav_path), name=name)
    if args.json:
        print(json.dumps(d))
    else:
        print(f"take {name}: offset {report.offset_s:+.4f} s, drift {report.drift_ppm:+.1f} ppm, "
              f"residual {report.residual_s * 1000:.2f} ms")
        print(f"  cues in audio at {report.audio_events_s[0]:.3f} s and "
              f"{report.audio_events_s[1]:.3f} s; moves in motion at "
              f"{report.motion_events_s[0]:.3f} s and {report.motion_events_s[1]:.3f} s")
        print(f"  wrote {bvh_path} and {wav_path}: {report.n_frames} frames "
              f"({report.duration_s:.2f} s, motion frames {report.start_frame}-"
              f"{report.end_frame - 1})")
    return 0
