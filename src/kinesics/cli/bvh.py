"""Commands ``kinesics bvh convert`` (re-write, optionally resampled) and ``kinesics bvh info``."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from kinesics.cli import add_number, check_outputs, progress

#: Frame rates ``bvh convert --fps`` accepts (and ``features --fps``): 1 to 1000 per second.
FPS_RANGE = (1.0, 1000.0)
#: Frames resampled and written at a time (memory stays flat in the take's length).
CHUNK_FRAMES = 4096


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bvh`` command group."""
    p = subparsers.add_parser("bvh", help="read, inspect and re-write BVH motion files",
                              description="BVH motion files: inspect or re-write them.")
    sub = p.add_subparsers(dest="bvh_command", metavar="SUBCOMMAND")

    c = sub.add_parser(
        "convert", help="re-write a BVH file, optionally resampled to another frame rate",
        description="Read IN.bvh and write it again with the same joints, channel layout, "
                    "rotation orders and End Sites; with --fps, resampled (slerp for rotations, "
                    "linear for translations) to F frames per second over the same duration.")
    c.add_argument("input", metavar="IN.bvh")
    c.add_argument("--out", required=True, metavar="OUT.bvh", help="file to write")
    add_number(c, "--fps", lo=FPS_RANGE[0], hi=FPS_RANGE[1], default=None, metavar="F",
               help="resample to F frames per second (default: keep the file's rate and "
                    "write every channel value as the file has it)")
    add_number(c, "--precision", kind=int, lo=0, hi=17, default=6, metavar="N",
               help="decimals of the written numbers (default 6)")
    c.add_argument("--json", action="store_true", help="print the result as one JSON object")
    c.set_defaults(func=convert_command)

    i = sub.add_parser("info", help="frames, frame rate, duration, joints and channels",
                       description="Print what a BVH file holds.")
    i.add_argument("input", metavar="IN.bvh")
    i.add_argument("--json", action="store_true", help="print the result as one JSON object")
    i.set_defaults(func=info_command)

    def no_sub(args: argparse.Namespace) -> int:
        p.print_help(sys.stderr)
        return 2

    p.set_defaults(func=no_sub)


def _describe(motion, path: str) -> dict:
    sk = motion.skeleton
    joints = []
    for j in range(sk.n_joints):
        pos = [c for c in sk.channels[j] if c.endswith("position")]
        joints.append({
            "name": sk.names[j],
            "parent": sk.names[sk.parents[j]] if sk.parents[j] >= 0 else None,
            "channels": list(sk.channels[j]),
            "rotation_order": sk.rotation_order(j),
            "translation": (None if not pos else
                            "absolute" if sk.position_absolute[j] else "added to OFFSET"),
        })
    return {
        "path": path,
        "frames": motion.n_frames,
        "fps": motion.fps,
        "frame_time_s": motion.frame_time_s,
        "duration_s": motion.duration_s,
        "n_joints": sk.n_joints,
        "n_channels": sk.n_channels,
        "n_end_sites": int(len(sk.end_site_parents)),
        "skeleton_size": sk.size(),
        "file_bytes": os.path.getsize(path) if os.path.isfile(path) else None,
        "joints": joints,
    }


def info_command(args: argparse.Namespace) -> int:
    """``kinesics bvh info IN.bvh [--json]``."""
    from kinesics.motion.bvh import read_bvh

    m = read_bvh(args.input)
    d = _describe(m, args.input)
    if args.json:
        print(json.dumps(d))
        return 0
    print(f"{d['path']}: {d['frames']} frames at {d['fps']:.6g} fps "
          f"(Frame Time {d['frame_time_s']:.6g} s), {d['duration_s']:.3f} s")
    print(f"{d['n_joints']} joints, {d['n_channels']} channels, {d['n_end_sites']} End Sites, "
          f"figure size {d['skeleton_size']:.4g} (file units), {d['file_bytes']} bytes")
    for jd in d["joints"]:
        extra = f", translation {jd['translation']}" if jd["translation"] else ""
        print(f"  {jd['name']}: parent {jd['parent']}, {len(jd['channels'])} channels "
              f"({' '.join(jd['channels'])}), rotation order {jd['rotation_order'] or '-'}"
              f"{extra}")
    return 0


def convert_command(args: argparse.Namespace) -> int:
    """``kinesics bvh convert IN.bvh --out OUT.bvh [--fps F]``.

    Without ``--fps`` every channel value is written as the file holds it (the same Euler
    angles, also outside the principal range or on the other branch). With ``--fps`` the take
    is resampled and written in chunks of :data:`CHUNK_FRAMES` frames (memory stays flat).
    """
    import numpy as np

    from kinesics.motion.bvh import BVHWriter, read_bvh, write_bvh

    check_outputs(args.out)
    t0 = time.perf_counter()
    m = read_bvh(args.input)
    progress(f"read {args.input}: {m.n_frames} frames at {m.fps:.6g} fps")
    src_frames, src_fps = m.n_frames, m.fps
    fps, n = m.fps, m.n_frames
    if args.fps is not None and args.fps != m.fps:
        if m.n_frames == 0:
            from kinesics.errors import BVHError

            raise BVHError("cannot resample a take of 0 frames", args.input)
        fps = float(args.fps)
        n = max(1, int(round(m.n_frames * fps / m.fps)))
        with BVHWriter(args.out, m.skeleton, n, fps, precision=args.precision) as w:
            for a in range(0, n, CHUNK_FRAMES):
                w.write(m.sample(np.arange(a, min(n, a + CHUNK_FRAMES)) / fps, fps))
        progress(f"resampled to {n} frames at {fps:.6g} fps")
    else:
        write_bvh(m, args.out, precision=args.precision)
    d = {"input": args.input, "out": args.out, "input_frames": src_frames, "input_fps": src_fps,
         "frames": n, "fps": fps, "duration_s": n / fps, "seconds": time.perf_counter() - t0}
    if args.json:
        print(json.dumps(d))
    else:
        print(f"wrote {args.out}: {n} frames at {fps:.6g} fps ({n / fps:.3f} s)")
    return 0
