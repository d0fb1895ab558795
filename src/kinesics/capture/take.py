"""Captures on disk: a folder of takes, each a motion and the audio heard, on one time axis.

Folder layout
-------------
::

    CAPTURE/
      NAME.bvh        motion of take NAME
      NAME.wav        audio of take NAME (also .flac / .ogg); starts with the motion unless
                      capture.toml says otherwise
      capture.toml    optional

Files whose name starts with ``.`` are ignored (temporary files of atomic writes); other files
(notes, images) are ignored too. Every ``.bvh`` needs its audio and every audio file its ``.bvh``.

capture.toml
------------
::

    [capture]                       # capture-level settings, all optional
    notes = "actor A listening to speaker B"
    channel = 0                     # audio channel of every take (omit: mix stereo down)
    duration_tolerance_s = 0.5      # motion and audio durations must agree within
    duration_tolerance_frac = 0.01  #   max(tolerance_s, tolerance_frac * motion duration)

    [prosody]                       # ProsodyConfig fields, used when load_capture gets none
    pitch_floor_hz = 75.0

    [takes.NAME]                    # per take, all optional (quote names: [takes."take 1"])
    offset_s = 0.0                  # audio time of motion frame 0 (s); > 0: audio began first
    drift_ppm = 0.0                 # clock drift of the audio against the motion, parts per
                                    # million (or drift = audio s per motion s: 1 + ppm/1e6)
    channel = 1
    notes = "..."

    [meta]                          # free-form, kept in Capture.meta["meta"]

The clock model is the one of :mod:`kinesics.capture.sync`: motion time ``t`` is heard at audio
time ``offset_s + (1 + drift_ppm * 1e-6) * t``. A take written by ``kinesics sync`` has
``offset_s = 0`` and ``drift_ppm = 0``.

Time axis of a loaded take
--------------------------
The motion is the reference: its frames and fps are kept as they are. The audio is put on the
motion clock (offset and drift undone, :func:`kinesics.capture.sync.resample_clock`) and cut to
exactly the samples that give ``motion.n_frames`` feature frames at the motion's fps. Where the
audio is shorter than the motion (or starts after it), the missing part is *digital silence*, so
the features there are those of silence (valid, finite values); where it is longer, the audio
past the motion's last frame is dropped. Both are only allowed within the duration tolerance,
and the amounts are recorded in ``Capture.meta["takes"][NAME]`` (``padded_s``, ``dropped_s``).
"""

from __future__ import annotations

import math
import os
import re
import tomllib
import typing
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import soundfile as sf

from kinesics.audio import Audio, FeatureTrack, ProsodyConfig, extract_features, read_audio
from kinesics.audio.features import n_samples_for_frames
from kinesics.capture.sync import resample_clock
from kinesics.errors import CaptureError, KinesicsError, SkeletonMismatchError
from kinesics.fileio import atomic_write, check_input_file, type_problem
from kinesics.motion import Motion
from kinesics.motion.bvh import read_bvh, write_bvh

TOML_NAME = "capture.toml"
AUDIO_SUFFIXES = (".wav", ".flac", ".ogg")
DEFAULT_TOLERANCE_S = 0.5
DEFAULT_TOLERANCE_FRAC = 0.01

_CAPTURE_KEYS = {"notes": str, "channel": int, "duration_tolerance_s": float,
                 "duration_tolerance_frac": float, "name": str}
_TAKE_KEYS = {"offset_s": float, "drift": float, "drift_ppm": float, "channel": int,
              "notes": str}
#: Inclusive range of every number of capture.toml's [capture] and [takes.NAME] tables.
LIMITS = {"channel": (0, 1023), "duration_tolerance_s": (0.0, 3600.0),
          "duration_tolerance_frac": (0.0, 1.0), "offset_s": (-86400.0, 86400.0),
          "drift": (0.9, 1.1), "drift_ppm": (-1e5, 1e5)}
_TOP_KEYS = ("capture", "prosody", "takes", "meta")


@dataclass(frozen=True, eq=False)
class Take:
    """One take: the motion and the audio heard, on the motion's time axis.

    Parameters
    ----------
    name : str
    motion : Motion
        ``F`` frames at ``fps``.
    audio : Audio
        The audio on the motion clock (offset and drift undone), exactly the samples that give
        ``F`` feature frames at ``fps``.
    audio_path, bvh_path : Path or None
        The files it came from.
    offset_s : float
        Audio time of motion frame 0 in the original recording.
    drift_ppm : float
        Clock drift of the audio against the motion, parts per million.
    channel : int or None
        Audio channel used (None: mixed down).
    notes : str
    features : FeatureTrack or None
        Voice features on the motion's frames (``F`` frames at ``fps``) once computed by
        :meth:`Capture.with_features`; None straight after :func:`load_capture`.
    """

    name: str
    motion: Motion
    audio: Audio
    audio_path: Path | None = None
    bvh_path: Path | None = None
    offset_s: float = 0.0
    drift_ppm: float = 0.0
    channel: int | None = None
    notes: str = ""
    features: FeatureTrack | None = None

    @property
    def n_frames(self) -> int:
        """Frames of the take (motion and features alike)."""
        return self.motion.n_frames

    @property
    def fps(self) -> float:
        """Frame rate of the take."""
        return self.motion.fps


@dataclass(frozen=True, eq=False)
class Capture:
    """A loaded capture folder.

    Loading reads the takes (motion and audio) only; voice features are a stage of their own,
    :meth:`with_features`, computed once per feature setting and cached on the capture.

    Parameters
    ----------
    path : Path
        The folder.
    takes : tuple of Take
        In name order (or in the order asked for).
    prosody : ProsodyConfig
        The capture's feature settings (capture.toml's [prosody] table, else the defaults).
    meta : dict
        ``settings`` (the [capture] table with defaults filled in), ``meta`` (the free-form
        [meta] table), ``toml`` (path or None) and ``takes`` (per take: offset_s, drift_ppm,
        channel, notes, motion_duration_s, audio_duration_s, padded_s, dropped_s).
    """

    path: Path
    takes: tuple[Take, ...]
    prosody: ProsodyConfig = field(default_factory=ProsodyConfig)
    meta: dict = field(default_factory=dict)
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def names(self) -> tuple[str, ...]:
        """Take names in order."""
        return tuple(t.name for t in self.takes)

    def __len__(self) -> int:
        return len(self.takes)

    def __iter__(self) -> Iterator[Take]:
        return iter(self.takes)

    def __getitem__(self, key: int | str) -> Take:
        if isinstance(key, str):
            for t in self.takes:
                if t.name == key:
                    return t
            raise CaptureError(f"capture {self.path} has no take {key!r}; takes are: "
                               f"{', '.join(self.names)}")
        return self.takes[key]

    @property
    def motions(self) -> list[Motion]:
        """The takes' motions in order."""
        return [t.motion for t in self.takes]

    @property
    def has_features(self) -> bool:
        """True when every take carries its voice features."""
        return all(t.features is not None for t in self.takes)

    def subset(self, names: Sequence[str]) -> Capture:
        """The same capture with only the takes ``names`` (in that order), sharing the cache."""
        by = {t.name: t for t in self.takes}
        missing = [n for n in names if n not in by]
        if missing:
            raise CaptureError(f"capture {self.path} has no take {missing[0]!r}; takes are: "
                               f"{', '.join(self.names)}")
        return replace(self, takes=tuple(by[n] for n in names))

    def with_features(self, config: ProsodyConfig | None = None) -> Capture:
        """The capture with every take's voice features (:func:`take_features`).

        ``config`` defaults to :attr:`prosody`; the result's :attr:`prosody` is the config
        used. Features are computed once per take and config and cached on this capture (and
        shared with its :meth:`subset` copies).
        """
        config = self.prosody if config is None else config
        if not isinstance(config, ProsodyConfig):
            raise KinesicsError(f"config must be a ProsodyConfig, got {type(config).__name__}")
        if config == self.prosody and self.has_features:
            return self
        takes = []
        for t in self.takes:
            key = (t.name, id(t.audio), config)
            feats = self._cache.get(key)
            if feats is None:
                feats = take_features(t.motion, t.audio, config)
                self._cache[key] = feats
            takes.append(replace(t, features=feats))
        return replace(self, takes=tuple(takes), prosody=config)


# ---------------------------------------------------------------------------- capture.toml


def _line_of(text: str, table: str | None, key: str | None = None) -> int | None:
    """Best-effort 1-based line of ``key`` inside ``[table]`` (or of the table header)."""
    lines = text.splitlines()
    start = 0
    if table is not None:
        parts = table.split(".")
        pat = re.compile(r"^\s*\[\s*" + r"\s*\.\s*".join(
            r"(?:" + re.escape(p) + r"|\"" + re.escape(p) + r"\"|'" + re.escape(p) + r"')"
            for p in parts) + r"\s*\]\s*(#.*)?$")
        for i, ln in enumerate(lines):
            if pat.match(ln):
                start = i
                break
        else:
            return None
        if key is None:
            return start + 1
    kpat = re.compile(r"^\s*(?:" + re.escape(key) + r"|\"" + re.escape(key) + r"\")\s*=")
    for i in range(start, len(lines)):
        if i > start and table is not None and lines[i].lstrip().startswith("["):
            break
        if kpat.match(lines[i]):
            return i + 1
    return None


def _where(path: Path, text: str, table: str | None, key: str | None = None) -> str:
    line = _line_of(text, table, key)
    return f"{path}:{line}" if line else f"{path}"


def _check_value(value: Any, typ: type, path: Path, text: str, table: str, key: str) -> Any:
    ok = (isinstance(value, str) if typ is str else
          isinstance(value, int) and not isinstance(value, bool) if typ is int else
          isinstance(value, int | float) and not isinstance(value, bool))
    if ok and typ is float and not math.isfinite(float(value)):
        ok = False
    if not ok:
        kind = {str: "a string", int: "an integer", float: "a finite number"}[typ]
        raise CaptureError(f"{_where(path, text, table, key)}: [{table}] {key} must be {kind}, "
                           f"got {value!r}")
    if key in LIMITS:
        lo, hi = LIMITS[key]
        if not lo <= value <= hi:
            raise CaptureError(f"{_where(path, text, table, key)}: [{table}] {key} must be from "
                               f"{lo:g} to {hi:g}, got {value!r}")
    return float(value) if typ is float else value


def _check_prosody(table: dict[str, Any], path: Path, text: str) -> dict[str, Any]:
    """The [prosody] table checked against :class:`ProsodyConfig`'s own fields, types and
    ranges, each problem named by file:line."""
    names = {f.name for f in fields(ProsodyConfig)}
    hints = typing.get_type_hints(ProsodyConfig)
    for k, v in table.items():
        if k not in names:
            raise CaptureError(f"{_where(path, text, 'prosody', k)}: unknown key {k!r} in "
                               f"[prosody]; ProsodyConfig fields are: {', '.join(sorted(names))}")
        problem = type_problem(v, hints[k])
        if problem is not None:
            raise CaptureError(f"{_where(path, text, 'prosody', k)}: [prosody] {k} must be "
                               f"{problem}, got {v!r}")
    try:
        ProsodyConfig(**table)
    except (KinesicsError, TypeError, ValueError) as exc:
        m = re.search(r"ProsodyConfig\.(\w+)", str(exc))
        key = m.group(1) if m and m.group(1) in table else None
        where = _where(path, text, "prosody", key) if key else _where(path, text, "prosody")
        raise CaptureError(f"{where}: bad [prosody] settings: {exc}") from None
    return dict(table)


def read_capture_toml(path: str | os.PathLike) -> dict[str, Any]:
    """Read and check a ``capture.toml``.

    Returns
    -------
    dict
        ``capture`` (settings, defaults filled in), ``prosody`` (dict), ``takes`` (name ->
        dict with ``offset_s``, ``drift_ppm``, ``channel``, ``notes``), ``meta`` (dict).

    Raises
    ------
    CaptureError
        Unreadable TOML (file:line from the parser), unknown tables or keys, values of the
        wrong type, ``drift`` together with ``drift_ppm``, a non-positive drift.
    """
    path = check_input_file(path, CaptureError, "capture.toml settings file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise CaptureError(f"{path}: capture settings must be UTF-8 text: byte "
                           f"{exc.start} is not ({exc.reason})") from None
    except OSError as exc:
        raise CaptureError(f"{path}: cannot read capture settings ({exc.strerror or exc})"
                           ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        where = f"{path}:{m.group(1)}" if m else f"{path}"
        msg = re.sub(r"\s*\(at line \d+, column \d+\)", "", msg)
        col = f" (column {m.group(2)})" if m else ""
        raise CaptureError(f"{where}: not valid TOML: {msg}{col}") from None
    unknown = [k for k in data if k not in _TOP_KEYS]
    if unknown:
        line = _line_of(text, unknown[0]) or _line_of(text, None, unknown[0])
        where = f"{path}:{line}" if line else f"{path}"
        raise CaptureError(f"{where}: unknown table or key "
                           f"{unknown[0]!r} in capture.toml; expected only "
                           f"{', '.join(f'[{k}]' for k in _TOP_KEYS)}")
    for k in _TOP_KEYS:
        if k in data and not isinstance(data[k], dict):
            raise CaptureError(f"{_where(path, text, None, k)}: {k!r} must be a table "
                               f"([{k}]), got {data[k]!r}")
    cap = dict(data.get("capture", {}))
    for k, v in cap.items():
        if k not in _CAPTURE_KEYS:
            raise CaptureError(f"{_where(path, text, 'capture', k)}: unknown key {k!r} in "
                               f"[capture]; known keys: {', '.join(sorted(_CAPTURE_KEYS))} "
                               "(put free-form data under [meta])")
        cap[k] = _check_value(v, _CAPTURE_KEYS[k], path, text, "capture", k)
    cap.setdefault("duration_tolerance_s", DEFAULT_TOLERANCE_S)
    cap.setdefault("duration_tolerance_frac", DEFAULT_TOLERANCE_FRAC)
    cap.setdefault("channel", None)
    cap.setdefault("notes", "")
    takes: dict[str, dict[str, Any]] = {}
    for name, tab in data.get("takes", {}).items():
        table = f"takes.{name}"
        if not isinstance(tab, dict):
            raise CaptureError(f"{_where(path, text, 'takes', name)}: takes.{name} must be a "
                               f"table ([takes.{name}]), got {tab!r}")
        t: dict[str, Any] = {}
        for k, v in tab.items():
            if k not in _TAKE_KEYS:
                raise CaptureError(f"{_where(path, text, table, k)}: unknown key {k!r} in "
                                   f"[takes.{name}]; known keys: "
                                   f"{', '.join(sorted(_TAKE_KEYS))}")
            t[k] = _check_value(v, _TAKE_KEYS[k], path, text, table, k)
        if "drift" in t and "drift_ppm" in t:
            raise CaptureError(f"{_where(path, text, table, 'drift_ppm')}: [takes.{name}] gives "
                               "both drift and drift_ppm; give one")
        drift = t.pop("drift", None)
        ppm = t.pop("drift_ppm", None)
        if drift is not None and not drift > 0:
            raise CaptureError(f"{_where(path, text, table, 'drift')}: [takes.{name}] drift "
                               f"must be a positive clock ratio (about 1), got {drift}")
        ppm = (drift - 1.0) * 1e6 if drift is not None else (0.0 if ppm is None else ppm)
        if not ppm > -1e6:
            raise CaptureError(f"{_where(path, text, table, 'drift_ppm')}: [takes.{name}] "
                               f"drift_ppm must be above -1e6 (a running clock), got {ppm}")
        if t.get("channel", 0) < 0:
            raise CaptureError(f"{_where(path, text, table, 'channel')}: [takes.{name}] channel "
                               f"must be >= 0, got {t['channel']}")
        takes[name] = {"offset_s": t.get("offset_s", 0.0), "drift_ppm": ppm,
                       "channel": t.get("channel", cap["channel"]),
                       "notes": t.get("notes", ""), "line": _line_of(text, table)}
    prosody = _check_prosody(dict(data.get("prosody", {})), path, text)
    return {"capture": cap, "prosody": prosody, "takes": takes,
            "meta": dict(data.get("meta", {})), "text": text}


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else _toml_str(k)


def _toml_str(s: str) -> str:
    out = s.replace("\\", "\\\\").replace('"', '\\"')
    out = "".join(c if c >= " " and c != "\x7f" else f"\\u{ord(c):04x}" for c in out)
    return f'"{out}"'


def _toml_value(v: Any, where: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        if not math.isfinite(float(v)):
            raise CaptureError(f"{where}: cannot write the non-finite number {v} to TOML")
        return repr(float(v))
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x, where) for x in v) + "]"
    raise CaptureError(f"{where}: cannot write a {type(v).__name__} to capture.toml "
                       "(strings, numbers, booleans and lists of them only)")


def _toml_table(name: str, tab: Mapping[str, Any]) -> list[str]:
    lines = [f"[{name}]"]
    for k, v in tab.items():
        if v is None:
            continue
        if isinstance(v, Mapping):
            raise CaptureError(f"[{name}] {k}: nested tables are not supported in capture.toml")
        lines.append(f"{_toml_key(str(k))} = {_toml_value(v, f'[{name}] {k}')}")
    return lines + [""]


def write_capture_toml(folder: str | os.PathLike,
                       takes: Mapping[str, Mapping[str, Any]] | None = None, *,
                       capture: Mapping[str, Any] | None = None,
                       prosody: Mapping[str, Any] | None = None,
                       meta: Mapping[str, Any] | None = None) -> Path:
    """Write ``folder/capture.toml`` atomically (and check it reads back).

    Parameters
    ----------
    folder : path
        The capture folder (must exist).
    takes : mapping, optional
        Take name -> per-take settings (``offset_s``, ``drift`` or ``drift_ppm``, ``channel``,
        ``notes``); ``None`` values are left out.
    capture, prosody, meta : mapping, optional
        The [capture], [prosody] and [meta] tables (flat: scalars and lists).

    Returns
    -------
    Path
        The written file.
    """
    folder = Path(folder)
    lines = ["# kinesics capture settings (see kinesics.capture.take)", ""]
    if capture:
        lines += _toml_table("capture", capture)
    if prosody:
        lines += _toml_table("prosody", prosody)
    for name, tab in (takes or {}).items():
        lines += _toml_table(f"takes.{_toml_key(str(name))}", tab)
    if meta:
        lines += _toml_table("meta", meta)
    text = "\n".join(lines)
    path = folder / TOML_NAME
    if not folder.is_dir():
        raise CaptureError(f"cannot write {path}: folder {folder} does not exist")
    # check before writing: what we write must read back
    tmp_check = tomllib.loads(text)
    del tmp_check
    with atomic_write(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)
    read_capture_toml(path)
    return path


# ---------------------------------------------------------------------------- writing takes


def _check_name(name: str) -> str:
    name = str(name)
    if (not name or name.startswith(".") or "/" in name or "\\" in name or name != name.strip()
            or name == TOML_NAME):
        raise CaptureError(f"invalid take name {name!r}: use a plain file name without "
                           "folders, leading dot or surrounding spaces")
    return name


def save_audio(path: str | os.PathLike, samples: np.ndarray, sample_rate: float,
               subtype: str = "PCM_16") -> Path:
    """Write mono or multi-channel audio ``(N,)`` / ``(N, C)`` in [-1, 1] as WAV, atomically.

    ``subtype`` is a soundfile WAV subtype (``"PCM_16"``, ``"PCM_24"``, ``"FLOAT"``...).
    """
    path = Path(path)
    x = np.asarray(samples, dtype=float)
    if x.ndim not in (1, 2) or x.shape[0] == 0:
        raise CaptureError(f"{path}: audio samples must have shape (N,) or (N, C) with N > 0, "
                           f"got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise CaptureError(f"{path}: audio samples hold non-finite values")
    peak = float(np.max(np.abs(x)))
    if peak > 1.0 and not subtype.upper().startswith(("FLOAT", "DOUBLE")):
        raise CaptureError(f"{path}: audio samples reach {peak:.3f}, outside [-1, 1] (they "
                           f"would clip in {subtype}); scale them or use subtype='FLOAT'")
    sr = float(sample_rate)
    if not np.isfinite(sr) or sr <= 0 or abs(sr - round(sr)) > 1e-6:
        raise CaptureError(f"{path}: a WAV sample rate must be a positive whole number of Hz, "
                           f"got {sample_rate!r}")
    with atomic_write(path, "wb") as fh:
        try:
            sf.write(fh, x, int(round(sr)), format="WAV", subtype=subtype)
        except (sf.LibsndfileError, ValueError, TypeError) as exc:
            raise CaptureError(f"{path}: cannot write WAV ({exc})") from None
    return path


def save_take(folder: str | os.PathLike, name: str, motion: Motion, audio_samples: np.ndarray,
              sample_rate: float, *, subtype: str = "PCM_16",
              precision: int = 6) -> tuple[Path, Path]:
    """Write take ``name`` of a capture folder: ``NAME.bvh`` and ``NAME.wav``, atomically.

    The audio must start with the motion (the loader assumes offset 0 and drift 1 unless
    capture.toml says otherwise) and should last as long as it.

    Parameters
    ----------
    folder : path
        Existing capture folder.
    name : str
        Take name (a plain file name).
    motion : Motion
    audio_samples : ndarray, shape (N,) or (N, C)
        In [-1, 1] (floats beyond need ``subtype="FLOAT"``).
    sample_rate : float
        Whole Hz.
    subtype : str
        WAV sample format.
    precision : int
        Decimals of the BVH channel values.

    Returns
    -------
    bvh_path, wav_path : Path
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise CaptureError(f"capture folder {folder} does not exist; create it first")
    name = _check_name(name)
    bvh_path, wav_path = folder / f"{name}.bvh", folder / f"{name}.wav"
    save_audio(wav_path, audio_samples, sample_rate, subtype)
    write_bvh(motion, bvh_path, precision=precision)
    return bvh_path, wav_path


# ---------------------------------------------------------------------------- loading


def _scan(folder: Path) -> tuple[dict[str, Path], dict[str, Path]]:
    bvhs: dict[str, Path] = {}
    audios: dict[str, Path] = {}
    for p in sorted(folder.iterdir()):
        if p.name.startswith(".") or not p.is_file():
            continue
        suf = p.suffix.lower()
        if suf == ".bvh":
            if p.stem in bvhs:
                raise CaptureError(f"{folder}: two motion files for take {p.stem!r}: "
                                   f"{bvhs[p.stem].name} and {p.name}")
            bvhs[p.stem] = p
        elif suf in AUDIO_SUFFIXES:
            if p.stem in audios:
                raise CaptureError(f"{folder}: two audio files for take {p.stem!r}: "
                                   f"{audios[p.stem].name} and {p.name}; keep one")
            audios[p.stem] = p
    return bvhs, audios


def _prosody_config(table: Mapping[str, Any], where: str) -> ProsodyConfig:
    names = {f.name for f in fields(ProsodyConfig)}
    bad = [k for k in table if k not in names]
    if bad:
        raise CaptureError(f"{where}: unknown key {bad[0]!r} in [prosody]; ProsodyConfig "
                           f"fields are: {', '.join(sorted(names))}")
    try:
        return ProsodyConfig(**table)
    except (KinesicsError, TypeError, ValueError) as exc:
        raise CaptureError(f"{where}: bad [prosody] settings: {exc}") from None


def _fit_rows(track: FeatureTrack, n: int) -> FeatureTrack:
    """``track`` with exactly ``n`` frames: cut, or padded by repeating its last frame."""
    if track.n_frames == n:
        return track
    v = np.asarray(track.values)
    if v.shape[0] > n:
        v = v[:n]
    else:
        last = v[-1:] if v.shape[0] else np.zeros((1, v.shape[1]))
        v = np.concatenate([v, np.repeat(last, n - v.shape[0], axis=0)])
    return FeatureTrack(v, track.names, track.fps, track.start_s)


def take_features(motion: Motion, audio: Audio, config: ProsodyConfig | None = None
                  ) -> FeatureTrack:
    """Voice features of a take's audio (already on the motion clock) on the motion's frames.

    Returns
    -------
    FeatureTrack
        Exactly ``motion.n_frames`` frames at ``motion.fps`` (the audio is cut or padded with
        digital silence to whole frames at load, so this only trims rounding).
    """
    track = extract_features(audio, motion.fps, config)
    return _fit_rows(track, motion.n_frames)


def audio_on_motion_clock(motion: Motion, audio: Audio, offset_s: float = 0.0,
                          drift_ppm: float = 0.0) -> Audio:
    """The audio resampled onto the motion's clock (offset and drift undone) and cut or padded
    with digital silence to exactly the samples that give ``motion.n_frames`` feature frames."""
    sr = float(audio.sample_rate)
    n = n_samples_for_frames(motion.n_frames, motion.fps, sr)
    y = resample_clock(np.asarray(audio.samples, dtype=float), sr, offset_s, drift_ppm, n)
    return Audio(y, sr, getattr(audio, "path", None))


def load_capture(path: str | os.PathLike, config: ProsodyConfig | None = None,
                 takes: Sequence[str] | None = None) -> Capture:
    """Load a capture folder (module docstring for the layout and the time axis).

    Parameters
    ----------
    path : path
        The capture folder.
    config : ProsodyConfig, optional
        The capture's feature settings (:attr:`Capture.prosody`); default: the [prosody]
        table of capture.toml, else ProsodyConfig(). No features are computed here: call
        :meth:`Capture.with_features`.
    takes : list of str, optional
        Load only these takes, in this order; default all, in name order.

    Returns
    -------
    Capture

    Raises
    ------
    CaptureError
        Not a folder, no takes, a .bvh without audio or audio without .bvh, unknown take names,
        a bad capture.toml, motion and audio durations that disagree.
    SkeletonMismatchError
        Takes whose skeletons differ in joint names or hierarchy.
    """
    folder = Path(path)
    if not folder.is_dir():
        raise CaptureError(f"capture folder {folder} does not exist or is not a folder")
    bvhs, audios = _scan(folder)
    toml_path = folder / TOML_NAME
    settings = read_capture_toml(toml_path) if os.path.lexists(toml_path) else {
        "capture": {"duration_tolerance_s": DEFAULT_TOLERANCE_S,
                    "duration_tolerance_frac": DEFAULT_TOLERANCE_FRAC, "channel": None,
                    "notes": ""}, "prosody": {}, "takes": {}, "meta": {}, "text": ""}
    if not bvhs and not audios:
        raise CaptureError(f"capture folder {folder} holds no takes: expected pairs NAME.bvh + "
                           "NAME.wav (motion and the audio heard, starting together)")
    available = sorted(set(bvhs) | set(audios))
    if takes is None:
        selected = available
    else:
        selected = [str(t) for t in takes]
        unknown = [t for t in selected if t not in available]
        if unknown:
            raise CaptureError(f"capture {folder} has no take {unknown[0]!r}; takes are: "
                               f"{', '.join(available)}")
        if len(set(selected)) != len(selected):
            raise CaptureError(f"take names given twice: {selected}")
    for name in selected:
        if name not in audios:
            raise CaptureError(f"{bvhs[name]}: motion of take {name!r} has no audio beside it; "
                               f"expected {folder / (name + '.wav')}")
        if name not in bvhs:
            raise CaptureError(f"{audios[name]}: audio of take {name!r} has no motion beside "
                               f"it; expected {folder / (name + '.bvh')}")
    for name, t in settings["takes"].items():
        if name not in available:
            line = f":{t['line']}" if t.get("line") else ""
            raise CaptureError(f"{toml_path}{line}: [takes.{name}] describes a take that is not "
                               f"in the folder (takes: {', '.join(available)})")
    if config is None:
        config = (_prosody_config(settings["prosody"], str(toml_path))
                  if settings["prosody"] else ProsodyConfig())
    cap = settings["capture"]
    motions = {name: read_bvh(bvhs[name]) for name in selected}
    first = selected[0]
    for name in selected[1:]:
        try:
            motions[first].skeleton.check_same_topology(motions[name].skeleton)
        except SkeletonMismatchError as exc:
            raise SkeletonMismatchError(
                f"take {name!r} ({bvhs[name]}) and take {first!r} ({bvhs[first]}) have "
                f"different skeletons: {exc}"
            ) from None
    out, per_take = [], {}
    for name in selected:
        motion = motions[name]
        if motion.n_frames == 0:
            raise CaptureError(f"{bvhs[name]}: take {name!r} has no motion frames (its Frames: "
                               "is 0); a take needs motion as long as its audio: re-export it "
                               "or remove the take")
        ts = settings["takes"].get(name, {})
        offset = float(ts.get("offset_s", 0.0))
        drift_ppm = float(ts.get("drift_ppm", 0.0))
        drift = 1.0 + drift_ppm * 1e-6
        channel = ts.get("channel", cap["channel"])
        audio = read_audio(audios[name], channel=channel)
        audio_end = (audio.duration_s - offset) / drift  # on the motion clock
        tol = max(cap["duration_tolerance_s"], cap["duration_tolerance_frac"] * motion.duration_s)
        if abs(audio_end - motion.duration_s) > tol:
            adj = (f" (it ends {audio_end:.3f} s after motion frame 0 with offset_s={offset:g} "
                   f"and drift_ppm={drift_ppm:g})" if (offset != 0 or drift_ppm != 0) else "")
            raise CaptureError(
                f"take {name!r}: motion lasts {motion.duration_s:.3f} s ({motion.n_frames} "
                f"frames at {motion.fps:g} fps, {bvhs[name].name}) but audio lasts "
                f"{audio.duration_s:.3f} s ({audios[name].name}){adj}; they must agree within "
                f"{tol:.3f} s. Sync the take first (kinesics sync), set offset_s/drift for it "
                f"in {TOML_NAME}, or raise duration_tolerance_s."
            )
        on_clock = audio_on_motion_clock(motion, audio, offset, drift_ppm)
        start_gap = max(0.0, -offset / drift)
        padded = start_gap + max(0.0, motion.duration_s - audio_end)
        per_take[name] = {
            "offset_s": offset, "drift_ppm": drift_ppm, "channel": channel,
            "notes": ts.get("notes", ""),
            "motion_duration_s": motion.duration_s, "audio_duration_s": audio.duration_s,
            "padded_s": padded, "dropped_s": max(0.0, audio_end - motion.duration_s)
            + max(0.0, offset / drift),
        }
        out.append(Take(name, motion, on_clock, audios[name], bvhs[name], offset, drift_ppm,
                        channel, ts.get("notes", "")))
    meta = {"settings": {k: v for k, v in cap.items()}, "meta": settings["meta"],
            "toml": str(toml_path) if toml_path.is_file() else None, "takes": per_take}
    return Capture(folder, tuple(out), config, meta)
