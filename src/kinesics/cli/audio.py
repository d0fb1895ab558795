"""Command ``kinesics features``: prosody features of a speech recording as CSV (and a plot)."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from kinesics.cli import add_number, check_outputs, progress
from kinesics.cli.bvh import FPS_RANGE
from kinesics.errors import KinesicsError

#: Image formats of ``--plot`` (by the file name's suffix).
PLOT_FORMATS = ("png", "pdf", "svg")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``features`` command."""
    p = subparsers.add_parser(
        "features", help="voice features (pitch, intensity, windowed statistics) as CSV",
        description="Analyse AUDIO with Praat and write, for every frame at --fps: time_s, the "
                    "raw pitch_hz (empty when unvoiced) and intensity_db at that time, then the "
                    "windowed statistics the models use: pitch_mean, pitch_var (Hz and Hz^2, or "
                    "semitones with --semitones; a window without voice gives pitch_mean 0 Hz "
                    "(semitones: a constant below any real pitch) and pitch_var 0), "
                    "intensity_mean (dB), intensity_var (dB^2) and voiced_share (0-1). The "
                    "statistics summarise the causal window ending shortly before each frame "
                    "(latency is printed).")
    p.add_argument("audio", metavar="AUDIO.wav", help="WAV, FLAC or OGG speech recording")
    p.add_argument("--out", required=True, metavar="F.csv", help="CSV file to write")
    add_number(p, "--fps", lo=FPS_RANGE[0], hi=FPS_RANGE[1], default=30.0, metavar="FPS",
               help="frames per second of the output (default 30)")
    add_number(p, "--channel", kind=int, lo=0, hi=1023, default=None, metavar="N",
               help="use channel N (0-based) of a multi-channel file (default: mix down)")
    add_number(p, "--window", lo=0.01, hi=600.0, default=None, metavar="S",
               help="length of the statistics window in seconds (default 1)")
    p.add_argument("--semitones", action="store_true",
                   help="pitch statistics in semitones relative to the running median F0")
    add_number(p, "--pitch-floor", lo=20.0, hi=1000.0, default=None, metavar="HZ",
               help="lowest F0 considered (default 75)")
    add_number(p, "--pitch-ceiling", lo=40.0, hi=5000.0, default=None, metavar="HZ",
               help="highest F0 considered (default 600; above the floor)")
    p.add_argument("--plot", default=None, metavar="F.png",
                   help="also draw the features over time to this image (.png, .pdf or .svg); "
                        "the CSV and the image are written together or not at all")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=features_command)


def _config(args: argparse.Namespace):
    from kinesics.audio import ProsodyConfig

    kw: dict = {"semitones": bool(args.semitones)}
    if args.window is not None:
        kw["window_s"] = args.window
    if args.pitch_floor is not None:
        kw["pitch_floor_hz"] = args.pitch_floor
    if args.pitch_ceiling is not None:
        kw["pitch_ceiling_hz"] = args.pitch_ceiling
    try:
        return ProsodyConfig(**kw)
    except KinesicsError as exc:  # e.g. a ceiling below the floor: say it with the options
        msg = str(exc).replace("ProsodyConfig.pitch_ceiling_hz", "--pitch-ceiling").replace(
            "pitch_floor_hz", "--pitch-floor").replace("ProsodyConfig.window_s", "--window")
        raise KinesicsError(msg) from None


def _fmt(v: float) -> str:
    return "" if not math.isfinite(v) else f"{v:.6g}"


def _csv_rows(times: np.ndarray, track, pitch_hz: np.ndarray, intensity_db: np.ndarray) -> str:
    """CSV lines: the time (``%.6f``), raw pitch and intensity (``%.6g``, empty when not
    finite) and the track's values (``%.6g``; a FeatureTrack is always finite). One format
    operation per line (a call per value cost the 1 h ``features`` run seconds)."""
    line = "%.6f,%s,%s" + ",%.6g" * track.n_features + "\r\n"
    return "".join([line % (t, _fmt(p), _fmt(i), *v) for t, p, i, v in
                    zip(np.asarray(times).tolist(), np.asarray(pitch_hz).tolist(),
                        np.asarray(intensity_db).tolist(), track.values.tolist(), strict=True)])


def write_features_csv(path: str | Path, track, pitch_hz: np.ndarray,
                       intensity_db: np.ndarray) -> None:
    """Write ``time_s, pitch_hz, intensity_db`` and the track's columns, atomically."""
    from kinesics.fileio import atomic_write

    with atomic_write(path, "w", newline="") as fh:
        fh.write(",".join(["time_s", "pitch_hz", "intensity_db", *track.names]) + "\r\n")
        fh.write(_csv_rows(track.times_s(), track, pitch_hz, intensity_db))


def plot_features(path: str | Path, track, pitch_hz: np.ndarray, intensity_db: np.ndarray,
                  title: str = "", semitones: bool = False) -> None:
    """Draw raw pitch and intensity with their windowed mean +- one standard deviation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from kinesics.fileio import atomic_write

    t = track.times_s()
    voiced = track.column("voiced_share") > 0
    fig, axes = plt.subplots(3, 1, figsize=(11, 7), sharex=True,
                             gridspec_kw={"height_ratios": [3, 3, 1.3]})
    ax = axes[0]
    m, sd = track.column("pitch_mean"), np.sqrt(track.column("pitch_var"))
    pm = np.where(voiced, m, np.nan)
    if not semitones:
        ax.plot(t, pitch_hz, ".", ms=2.5, color="0.45", label="F0 (raw)")
    ax.plot(t, pm, color="C0", label="window mean")
    ax.fill_between(t, pm - sd, pm + sd, color="C0", alpha=0.2, lw=0, label="+- 1 sd")
    ax.set_ylabel("pitch (semitones)" if semitones else "pitch (Hz)")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[1]
    m, sd = track.column("intensity_mean"), np.sqrt(track.column("intensity_var"))
    ax.plot(t, intensity_db, color="0.45", lw=0.8, label="intensity (raw)")
    ax.plot(t, m, color="C1", label="window mean")
    ax.fill_between(t, m - sd, m + sd, color="C1", alpha=0.2, lw=0, label="+- 1 sd")
    ax.set_ylabel("intensity (dB)")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[2]
    ax.fill_between(t, track.column("voiced_share"), color="C2", alpha=0.6, lw=0)
    ax.set_ylim(0, 1)
    ax.set_ylabel("voiced")
    ax.set_xlabel("time (s)")
    if title:
        axes[0].set_title(title, fontsize=10)
    fig.tight_layout()
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    try:
        with atomic_write(path, "wb") as fh:
            fig.savefig(fh, format=fmt, dpi=110)
    except ValueError as exc:
        raise KinesicsError(f"cannot write plot {path}: {exc} (use .png, .pdf or .svg)") from None
    finally:
        plt.close(fig)


def features_command(args: argparse.Namespace) -> int:
    """``kinesics features AUDIO.wav --out F.csv [--plot F.png] ...``.

    The audio is read and analysed in blocks and the CSV written as the frames come (memory
    flat in the audio's length: what grows is 8 bytes per frame for the summary, 40 with
    ``--plot``). CSV and plot are committed together (:func:`kinesics.fileio.output_group`).
    """
    from kinesics.audio import FeatureTrack, describe_latency
    from kinesics.audio.stream import open_audio_stream, stream_file_features
    from kinesics.fileio import atomic_write

    if args.plot is not None:
        fmt = Path(args.plot).suffix.lstrip(".").lower()
        if fmt not in PLOT_FORMATS:
            raise KinesicsError(f"--plot {args.plot}: expected a file name ending in "
                                f"{', '.join('.' + f for f in PLOT_FORMATS)}, found "
                                f"{'.' + fmt if fmt else 'no suffix'}")
    check_outputs(args.out, args.plot)
    config = _config(args)
    t0 = time.perf_counter()
    info = open_audio_stream(args.audio, args.channel)
    sr = float(info.samplerate)
    duration = info.frames / sr
    progress(f"read {args.audio}: {duration:.2f} s at {sr:g} Hz (streamed)")
    plot_cols = ("pitch_mean", "pitch_var", "intensity_mean", "intensity_var", "voiced_share")
    pitch_parts, inten_parts, plot_parts = [], [], []
    n = 0
    with atomic_write(args.out, "w", newline="") as fh:
        names = None
        for track, p, i in stream_file_features(args.audio, args.fps, config, args.channel,
                                                keep_raw=True):
            if names is None:
                names = track.names
                fh.write(",".join(["time_s", "pitch_hz", "intensity_db", *names]) + "\r\n")
            fh.write(_csv_rows(track.times_s(), track, p, i))
            pitch_parts.append(p.astype(np.float32))
            inten_parts.append(i.astype(np.float32))
            if args.plot:
                plot_parts.append(track.select(plot_cols).values)
            n += track.n_frames
    pitch_hz = np.concatenate(pitch_parts).astype(float)
    intensity_db = np.concatenate(inten_parts).astype(float)
    elapsed = time.perf_counter() - t0
    if args.plot:
        track = FeatureTrack(np.concatenate(plot_parts), plot_cols, args.fps)
        plot_features(args.plot, track, pitch_hz, intensity_db, title=Path(args.audio).name,
                      semitones=config.semitones)
    lat = describe_latency(sr, config)
    voiced = ~np.isnan(pitch_hz)
    from kinesics.audio import feature_names

    summary = {
        "audio": str(args.audio),
        "out": str(args.out),
        "plot": args.plot,
        "duration_s": duration,
        "sample_rate": sr,
        "fps": float(args.fps),
        "frames": n,
        "columns": ["time_s", "pitch_hz", "intensity_db", *feature_names(config)],
        "voiced_share": float(voiced.mean()) if len(voiced) else 0.0,
        "median_pitch_hz": float(np.median(pitch_hz[voiced])) if voiced.any() else None,
        "median_intensity_db": float(np.median(intensity_db)) if len(intensity_db) else None,
        "window_s": config.window_s,
        "semitones": config.semitones,
        "latency_s": [lat["latency_min_s"], lat["latency_max_s"]],
        "seconds": elapsed,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        med = summary["median_pitch_hz"]
        print(f"{args.out}: {n} frames at {args.fps:g} fps over "
              f"{duration:.2f} s; voiced {100 * summary['voiced_share']:.0f}%, median F0 "
              f"{'-' if med is None else f'{med:.1f} Hz'}, median intensity "
              f"{summary['median_intensity_db']:.1f} dB; statistics lag "
              f"{lat['latency_min_s']:.2f}-{lat['latency_max_s']:.2f} s"
              + (f"; plot {args.plot}" if args.plot else ""))
    return 0
