"""Captures with a known answer: a scripted listener's response to speech, as a capture folder.

:func:`build_capture` takes speech (synthetic :class:`~kinesics.synth.speech.SpeechSample`,
real :class:`~kinesics.audio.Audio`, or a sound file), computes the voice features the listener
model will see, applies a :class:`~kinesics.synth.rules.ResponseRule` to get the known answer (a
:class:`~kinesics.synth.figure.BehaviourSchedule`), realises it as motion (fully procedural,
or layered on real idle motion) and writes a capture folder that
:func:`kinesics.capture.load_capture` reads::

    OUT/
      NAME.bvh          the listener's motion (the realised answer)
      NAME.wav          the speech heard (cut to whole feature frames)
      NAME.answer.json  the known answer: fps, posture per frame, fidget per frame, nod onsets,
                        the rule and its resolved parameters, and what is known of the speech
      capture.toml      capture settings ([prosody] when a config is given) and [meta]

Rule thresholds chosen from the speech are chosen once over *all* takes of the capture, so that
every take follows the same rule. The folder is built beside ``OUT`` and renamed into place, so
a capture is never left half-written.

:func:`builtin_scenario` builds the paper's three scenarios from synthetic speech (no data
needed): ``interest`` (varied vs monotonous speech: lean in vs slump, nods, fidgeting when the
voice is flat), ``exercise`` (energetic vs calming: lean in vs slump by loudness, nods) and
``anger`` (calm vs angry: lean in vs lean back by mean pitch, nods).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kinesics.errors import CaptureError, KinesicsError
from kinesics.fileio import atomic_write
from kinesics.synth.rules import FidgetRule, NodRule, PostureRule, ResponseRule, voice_frames
from kinesics.synth.speech import SpeechSample, synthesize_script

__all__ = [
    "ANSWER_FORMAT",
    "ANSWER_SUFFIX",
    "ANSWER_VERSION",
    "SCENARIOS",
    "Scenario",
    "answer_path",
    "build_capture",
    "builtin_scenario",
    "load_answer",
    "scenario_rule",
    "scenario_script",
]

ANSWER_SUFFIX = ".answer.json"
ANSWER_FORMAT = "kinesics-answer"
ANSWER_VERSION = 1


@dataclass(frozen=True)
class Scenario:
    """A built-in scenario: two speaking styles and the rule a listener follows.

    ``styles[0]`` is the style that drives the ``high`` posture level, ``styles[1]`` the low one;
    ``expected`` maps each style to the posture the rule should reach while it is spoken.
    """

    name: str
    styles: tuple[str, str]
    rule: ResponseRule
    expected: dict[str, int]
    description: str


def _scenarios() -> dict[str, Scenario]:
    nods = NodRule(fall_st=2.0, fall_window_s=0.3, min_pause_s=0.2, delay_s=0.6,
                   refractory_s=2.5)
    # two postures (one threshold midway between the two styles' means, no neutral band): a
    # neutral the answer only passes through would weigh a third of a balanced accuracy
    posture = {"split": "two_means", "gap_low": 0.5, "gap_high": 0.5, "hysteresis": 0.0,
               "smooth_s": 1.0, "delay_s": 0.5, "min_dwell_s": 1.5, "min_voiced_share": 0.2}
    return {
        "interest": Scenario(
            "interest", ("varied", "monotonous"),
            ResponseRule("interest", posture=PostureRule(
                feature="pitch_var", log=True, high_state=1, low_state=-1, initial=-1,
                **posture),
                nods=nods, fidget=FidgetRule(feature="pitch_var", log=True, gap=0.5,
                                             min_flat_s=2.0, hold_s=0.5, delay_s=0.5)),
            {"varied": 1, "monotonous": -1},
            "interested listener: leans in while the speaker's pitch varies, slumps and "
            "fidgets while it is flat; nods after a pitch fall followed by a pause"),
        "exercise": Scenario(
            "exercise", ("energetic", "calming"),
            ResponseRule("exercise", posture=PostureRule(
                feature="intensity_mean", high_state=1, low_state=-1, initial=-1, **posture),
                nods=nods, fidget=None),
            {"energetic": 1, "calming": -1},
            "exercise class: leans in (tense, ready) while the instructor is loud and "
            "energetic, slumps (relaxes) while calm and soft; nods after falls + pauses"),
        "anger": Scenario(
            "anger", ("angry", "calm"),
            ResponseRule("anger", posture=PostureRule(
                feature="pitch_mean", high_state=-1, low_state=1, initial=1, **posture),
                nods=nods, fidget=None),
            {"angry": -1, "calm": 1},
            "angry speaker: the listener leans back (withdraws) while the voice is high and "
            "angry, leans in while it is low and calm; nods after falls + pauses"),
    }


#: The built-in scenarios by name.
SCENARIOS: dict[str, Scenario] = _scenarios()


def scenario_rule(name: str) -> ResponseRule:
    """The (unresolved) response rule of a built-in scenario."""
    return _scenario(name).rule


def _scenario(name: str) -> Scenario:
    try:
        return SCENARIOS[name]
    except KeyError:
        raise KinesicsError(f"unknown scenario {name!r}; built-in scenarios are "
                            f"{', '.join(SCENARIOS)}") from None


# ---------------------------------------------------------------------------------- helpers
def _as_audio(item: Any, name: str):
    """(Audio, speech-info dict) of a SpeechSample, Audio or sound file path."""
    from kinesics.audio import Audio, read_audio

    if isinstance(item, SpeechSample):
        info = {"source": "synthetic", "segments": item.segments_dicts(),
                "pauses": item.pauses.tolist(), "seed": item.meta.get("seed")}
        return Audio(np.clip(item.samples, -1.0, 1.0), float(item.sample_rate), None), info
    if isinstance(item, str | os.PathLike):
        a = read_audio(item)
        return a, {"source": str(item)}
    if isinstance(item, Audio) or (hasattr(item, "samples") and hasattr(item, "sample_rate")):
        path = getattr(item, "path", None)
        return item, {"source": str(path) if path else "audio"}
    raise KinesicsError(f"speech of take {name!r} must be a SpeechSample, an Audio or a sound "
                        f"file path, got {type(item).__name__}")


def _cut_to_frames(audio, fps: float):
    """The audio cut to exactly the samples of its whole feature frames (what the loader uses)."""
    from kinesics.audio import Audio, n_frames_for, n_samples_for_frames

    sr = float(audio.sample_rate)
    T = n_frames_for(audio.samples.shape[0], sr, fps)
    if T < 2:
        raise KinesicsError(f"speech of {audio.samples.shape[0] / sr:.3f} s is too short for a "
                            f"take at {fps} fps")
    n = n_samples_for_frames(T, fps, sr)
    x = np.clip(np.asarray(audio.samples[:n], dtype=float), -1.0, 1.0)
    return Audio(x, sr, getattr(audio, "path", None)), T


def _quantise_pcm16(x: np.ndarray) -> np.ndarray:
    """The samples as a 16-bit WAV stores and reads them back (so rule and loader agree)."""
    return np.clip(np.round(x * 32768.0), -32768, 32767) / 32768.0


def _base_for_take(base, i: int, T: int, fps: float, rng: np.random.Generator):
    """Take ``i``'s base motion, cut to the take's duration from a random start if longer.

    ``realise`` resamples it to ``fps`` and fits it to exactly ``T`` frames (looping it with
    cross-faded seams when it is shorter).
    """
    if base is None:
        return None, None
    from kinesics.motion import Motion

    if isinstance(base, Motion):
        motions = [base]
    else:
        motions = list(base)
        if not motions:
            raise KinesicsError("base_motion is an empty list; give motions or None")
    k = i % len(motions)
    m = motions[k]
    if not isinstance(m, Motion):
        raise KinesicsError(f"base_motion[{k}] is a {type(m).__name__}, expected a Motion")
    need = int(np.ceil(T / fps * m.fps)) + 3  # frames of m covering the take (+ margin)
    start = 0
    if m.n_frames > need:
        start = int(rng.integers(0, m.n_frames - need + 1))
        m = m[start:start + need]
    return m, {"index": k, "start_frame": start, "fps": float(motions[k].fps)}


def answer_path(folder: str | os.PathLike, name: str) -> Path:
    """Where take ``name``'s known answer lives: ``folder/NAME.answer.json``."""
    return Path(folder) / f"{name}{ANSWER_SUFFIX}"


def _write_json(path: Path, obj: dict) -> None:
    text = json.dumps(obj, indent=1, allow_nan=False)
    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write(text)


# ---------------------------------------------------------------------------------- builder
def build_capture(out_dir: str | os.PathLike,
                  speech: Sequence[tuple[str, Any]],
                  rule: ResponseRule | str = "interest",
                  base_motion=None, fps: float = 30.0, seed: int = 0, config=None, *,
                  overwrite: bool = False, notes: str = "",
                  meta: dict[str, Any] | None = None) -> Path:
    """Write a capture folder whose correct response is known.

    Parameters
    ----------
    out_dir : path
        The capture folder to create (its parent must exist).
    speech : sequence of (name, speech)
        One take per item: a take name (plain file name) and its speech, a
        :class:`SpeechSample`, a :class:`kinesics.audio.Audio` or a sound file path.
    rule : ResponseRule or str
        The scripted listener, or the name of a built-in scenario's rule. Unset thresholds are
        chosen from all the takes' speech together.
    base_motion : Motion, list of Motion, or None
        None: the behaviours are realised on procedural idle motion of the built-in figure.
        Otherwise real idle motion to layer them on (take ``i`` uses ``base_motion[i % len]``,
        resampled to ``fps`` and cut to the take's length from a seeded random start).
    fps : float
        Frame rate of the motion and the answer.
    seed : int
        Seed of every random choice (realisation, base cut).
    config : ProsodyConfig, optional
        Feature settings (written to capture.toml's [prosody] so the loader uses them too).
    overwrite : bool
        Replace ``out_dir`` if it exists (else an existing non-empty folder is refused).
    notes : str
        Written to capture.toml.
    meta : dict, optional
        Extra flat metadata for capture.toml's [meta] table.

    Returns
    -------
    Path
        ``out_dir``.
    """
    from kinesics.motion.bvh import write_bvh
    from kinesics.synth.figure import realise

    out = Path(out_dir)
    fps = float(fps)
    if not np.isfinite(fps) or fps <= 0:
        raise KinesicsError(f"fps must be a positive number, got {fps!r}")
    if isinstance(rule, str):
        rule = scenario_rule(rule)
    if not isinstance(rule, ResponseRule):
        raise KinesicsError(f"rule must be a ResponseRule or a scenario name, got "
                            f"{type(rule).__name__}")
    items = list(speech)
    if not items:
        raise KinesicsError("build_capture needs at least one (name, speech) take")
    names = [str(n) for n, _ in items]
    if len(set(names)) != len(names):
        raise KinesicsError(f"take names must be distinct, got {names}")
    for n in names:
        if not n or n.startswith(".") or "/" in n or "\\" in n or n != n.strip():
            raise CaptureError(f"invalid take name {n!r}: use a plain file name")
    if out.exists() and not out.is_dir():
        raise CaptureError(f"{out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise CaptureError(f"{out} already exists and is not empty; pass overwrite=True to "
                           "replace it or choose another folder")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise CaptureError(f"cannot create {out}: folder {parent} does not exist")

    # 1. the speech as the loader will see it: cut to whole frames, 16-bit
    from kinesics.audio import Audio

    audios, infos, T_of = [], [], []
    for name, item in items:
        a, info = _as_audio(item, name)
        a, T = _cut_to_frames(a, fps)
        a = Audio(_quantise_pcm16(a.samples), a.sample_rate, getattr(a, "path", None))
        audios.append(a)
        infos.append(info)
        T_of.append(T)
    # 2. features, one rule resolved over all takes, schedules
    frames = [voice_frames(a, fps, config) for a in audios]
    resolved = rule.resolve([f for f, _, _ in frames])
    schedules = [resolved.schedule(f, p, i) for f, p, i in frames]
    # 3. motion, files: built in a temporary folder beside out, renamed into place
    gesture = resolved.nods.kind if resolved.nods is not None else "nod"
    ss = np.random.SeedSequence(int(seed))
    take_seeds = ss.spawn(len(items))
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent))
    try:
        toml_takes: dict[str, dict[str, Any]] = {}
        for k, (name, a, info, sched, T) in enumerate(zip(names, audios, infos, schedules, T_of,
                                                          strict=True)):
            rng = np.random.default_rng(take_seeds[k])
            base, base_info = _base_for_take(base_motion, k, T, fps, rng)
            realise_seed = int(rng.integers(0, 2**31 - 1))
            motion = realise(sched, base, seed=realise_seed, gesture=gesture)
            if motion.n_frames != T:
                raise KinesicsError(f"realise gave {motion.n_frames} frames for take {name!r}, "
                                    f"expected {T} (one per feature frame)")
            _save_wav(tmp / f"{name}.wav", a.samples, a.sample_rate)
            write_bvh(motion, tmp / f"{name}.bvh")
            answer = {
                "format": ANSWER_FORMAT, "version": ANSWER_VERSION, "take": name,
                "fps": fps, "n_frames": int(T),
                "posture": np.asarray(sched.posture).astype(int).tolist(),
                "fidget": np.asarray(sched.fidget).astype(int).tolist(),
                "nods": [float(t) for t in np.asarray(sched.nods)],
                "rule": resolved.to_dict(),
                "speech": info,
                "base_motion": base_info,
                "seed": int(seed),
                "realise_seed": realise_seed,
            }
            _write_json(answer_path(tmp, name), answer)
            toml_takes[name] = {"notes": f"scripted listener {resolved.name!r}; known answer in "
                                         f"{name}{ANSWER_SUFFIX}"}
        _write_toml(tmp, toml_takes, resolved, notes, config, fps, seed, base_motion, meta)
        if out.exists():
            trash = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=parent))
            os.replace(out, trash / out.name)
            os.replace(tmp, out)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _save_wav(path: Path, samples: np.ndarray, sample_rate: float) -> None:
    try:
        from kinesics.capture.take import save_audio
    except ImportError:  # pragma: no cover - the capture area provides it
        from kinesics.synth.speech import write_wav

        write_wav(path, samples, sample_rate)
        return
    save_audio(path, samples, sample_rate)


def _write_toml(folder: Path, takes: dict, rule: ResponseRule, notes: str, config, fps: float,
                seed: int, base_motion, meta: dict[str, Any] | None) -> None:
    import dataclasses

    from kinesics.capture.take import write_capture_toml

    m: dict[str, Any] = {"scripted_rule": rule.name, "answer_suffix": ANSWER_SUFFIX,
                         "answer_version": ANSWER_VERSION, "fps": fps, "seed": int(seed),
                         "realised_on": "procedural" if base_motion is None else "base motion"}
    for k, v in (meta or {}).items():
        m[str(k)] = v
    prosody = None
    if config is not None:
        prosody = {k: v for k, v in dataclasses.asdict(config).items() if v is not None}
    capture = {"notes": notes or f"scripted listener {rule.name!r} (kinesics.synth)"}
    write_capture_toml(folder, takes, capture=capture, prosody=prosody, meta=m)


# ---------------------------------------------------------------------------------- answers
def load_answer(path_or_dir: str | os.PathLike, name: str | None = None):
    """Read a take's known answer.

    Parameters
    ----------
    path_or_dir : path
        An ``NAME.answer.json`` file, or a capture folder (then ``name`` picks the take; it may
        be omitted when the folder holds one answer).
    name : str, optional

    Returns
    -------
    schedule : BehaviourSchedule
    meta : dict
        Everything else in the file: ``take``, ``rule`` (a dict, see
        :meth:`ResponseRule.from_dict`), ``speech`` (style segments and pauses when synthetic),
        ``base_motion`` (which base motion and where it was cut, or None), ``seed`` and
        ``realise_seed`` (the seed given to ``procedural.realise``).

    Raises
    ------
    CaptureError
        Missing, damaged, foreign or unknown-version file.
    """
    from kinesics.synth.figure import BehaviourSchedule

    p = Path(path_or_dir)
    if p.is_dir():
        if name is None:
            found = sorted(p.glob(f"*{ANSWER_SUFFIX}"))
            found = [f for f in found if not f.name.startswith(".")]
            if len(found) != 1:
                raise CaptureError(f"{p}: holds {len(found)} answer files; name the take")
            p = found[0]
        else:
            p = answer_path(p, name)
    if not p.is_file():
        raise CaptureError(f"{p}: no known-answer file (expected NAME{ANSWER_SUFFIX}, written by "
                           "kinesics.synth.build_capture)")
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CaptureError(f"{p}: damaged answer file ({exc})") from None
    if not isinstance(d, dict) or d.get("format") != ANSWER_FORMAT:
        raise CaptureError(f"{p}: not a kinesics answer file")
    if d.get("version") != ANSWER_VERSION:
        raise CaptureError(f"{p}: answer format version {d.get('version')!r} is not supported "
                           f"(this kinesics reads version {ANSWER_VERSION})")
    try:
        fps = float(d["fps"])
        n = int(d["n_frames"])
        posture = np.asarray(d["posture"], dtype=np.int8)
        fidget = np.asarray(d["fidget"], dtype=bool)
        nods = np.asarray(d["nods"], dtype=float).reshape(-1)
    except (KeyError, TypeError, ValueError) as exc:
        raise CaptureError(f"{p}: damaged answer file (missing or bad field: {exc})") from None
    if posture.shape != (n,) or fidget.shape != (n,):
        raise CaptureError(f"{p}: damaged answer file: posture/fidget lengths "
                           f"{posture.shape}/{fidget.shape} do not match n_frames={n}")
    schedule = BehaviourSchedule(fps=fps, posture=posture, nods=nods, fidget=fidget)
    meta = {k: v for k, v in d.items() if k not in ("posture", "fidget", "nods")}
    return schedule, meta


# ---------------------------------------------------------------------------------- scenarios
def scenario_script(name: str, seconds: float, rng: np.random.Generator,
                    start: int = 0, segment_s: tuple[float, float] = (6.0, 10.0)
                    ) -> list[tuple[str, float]]:
    """Alternate a scenario's two styles in segments of ``segment_s`` seconds filling ``seconds``.

    ``start`` picks which style comes first (0 or 1).
    """
    sc = _scenario(name)
    parts: list[tuple[str, float]] = []
    left = float(seconds)
    k = int(start) % 2
    while left > 1e-9:
        d = float(rng.uniform(*segment_s))
        if left - d < segment_s[0] * 0.5:  # do not leave a stub
            d = left
        d = min(d, left)
        parts.append((sc.styles[k], d))
        left -= d
        k = 1 - k
    return parts


def builtin_scenario(name: str, out_dir: str | os.PathLike, seed: int = 0, n_takes: int = 4,
                     seconds: float = 30.0, *, base_motion=None, fps: float = 30.0,
                     sample_rate: float = 16000.0, config=None, overwrite: bool = False,
                     segment_s: tuple[float, float] = (6.0, 10.0)) -> Path:
    """Build one of the built-in scenarios (``interest``, ``exercise``, ``anger``) as a capture.

    Each take is synthetic speech alternating the scenario's two styles in segments of
    ``segment_s`` seconds (the first style alternates from take to take), answered by the
    scenario's rule (see :data:`SCENARIOS`) and realised as motion.

    Parameters
    ----------
    name : str
        Scenario name.
    out_dir : path
        Capture folder to create.
    seed : int
        Seed of the speech, the script and the motion.
    n_takes : int
        Number of takes, named ``{name}_{i:02d}``.
    seconds : float
        Length of each take.
    base_motion, fps, config, overwrite
        As for :func:`build_capture`.
    sample_rate : float
        Of the synthetic speech.
    segment_s : (float, float)
        Range of the length of one style segment.

    Returns
    -------
    Path
        ``out_dir``.
    """
    sc = _scenario(name)
    if int(n_takes) < 1:
        raise KinesicsError(f"n_takes must be at least 1, got {n_takes}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7]))
    speech = []
    for i in range(int(n_takes)):
        script = scenario_script(name, seconds, rng, start=i, segment_s=segment_s)
        sub = int(rng.integers(0, 2**31 - 1))
        speech.append((f"{name}_{i:02d}", synthesize_script(script, sample_rate=sample_rate,
                                                            seed=sub)))
    meta = {"scenario": name, "styles": list(sc.styles),
            "expected_posture": [f"{k}={v:+d}" for k, v in sc.expected.items()],
            "description": sc.description}
    return build_capture(out_dir, speech, rule=sc.rule, base_motion=base_motion, fps=fps,
                         seed=seed, config=config, overwrite=overwrite,
                         notes=f"built-in scenario {name!r}: {sc.description}", meta=meta)
