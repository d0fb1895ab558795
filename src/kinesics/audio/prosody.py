"""Prosody features: Praat pitch and intensity, summarised per motion frame over a causal window.

How the analysis is laid out (and why batch and streaming agree exactly)
-----------------------------------------------------------------------
Praat's pitch tracker (``Sound.to_pitch_ac``) chooses its path through the pitch candidates by
a Viterbi search over the *whole* sound, and judges silence relative to the sound's global peak.
A value at one time therefore depends on audio long after it, and analysing a stream block by
block would give other values than analysing the file at once. So both extractors here are
defined as the same thing: Praat run on **fixed, overlapping segments on a fixed time grid**.

* The audio is cut at boundaries ``b_k = k * hop`` (``hop = ProsodyConfig.hop_s``, rounded to
  whole samples). Segment ``k >= 1`` is the audio from ``b_(k-1) - context_s`` to
  ``b_k + lookahead`` (zeros before time 0); Praat analyses it alone, and the analysis frames
  (one every ``time_step_s``) centred in ``(b_(k-1), b_k]``, its *core*, are kept. Cores tile
  time, so the kept frames form one regular frame track.
* ``lookahead`` is half the longest Praat analysis window (intensity: ``3.2 / pitch_floor_hz``,
  42.7 ms at 75 Hz) plus one time step, plus the half-length of the anti-alias filter when the
  audio is decimated. ``context_s`` gives the path finder some history before the core.
* Feature frame ``i`` at time ``t = i / fps`` summarises the ``window_s`` of analysis frames
  ending at the latest boundary ``b`` whose segment is complete at ``t`` (its last sample lies
  before ``t``). This only uses audio before ``t`` (causal), and ``t - b`` lies in
  ``[lookahead, lookahead + hop)``: that is the latency of the features, the same offline and
  live. A streaming extractor emits a frame as soon as the audio reaches its time.
* Segments never depend on how the audio arrived, so the stream gives bit-identical values.
* Praat calls a frame silent when its peak is below 3% of the peak of the whole sound it was
  given. Here that reference is the loudest segment of the last 30 s (causal), not the
  segment's own peak, so a segment of faint noise in a pause is not taken for voice.
* Audio sampled above ``2 * analysis_rate_hz`` is low-pass filtered and decimated by an integer
  factor inside each segment (48 kHz -> 16 kHz), which makes Praat 2-3 times faster and changes
  pitch by ~0.01% (median) on speech; intensity then ignores energy above the new Nyquist
  frequency (negligible for speech). ``analysis_rate_hz=None`` analyses at the file's own rate.

Runs of segments (what it costs)
--------------------------------
A segment is ``context + hop + lookahead`` long (0.40 s for a 0.25 s hop), so analysing each
alone costs Praat about 1.6 times the audio. When several segments are complete at once (a
file, a long block), a *run* of up to 40 of them is analysed together with the same values,
bit for bit (tests/audio/test_runs.py compares with the one-segment analysis on real speech):

* Intensity: one ``to_intensity`` call on the run's audio. Praat centres every intensity frame
  on its nearest sample and uses only that frame's samples, so the run's frames that sit on
  the kept frames' samples hold their values exactly (used when the kept centres fall on whole
  samples, so that no rounding tie is involved).
* Pitch: Praat first computes each frame's candidates (frequency, strength) from the frame's
  own samples, then chooses a path through them for the whole sound (a Viterbi search,
  Pitch_pathFinder). One ``to_pitch_ac`` call on the run gives every frame's candidates when its
  frames sit on the same samples as each segment's; the run's start time is chosen so that
  they do (Praat's frame-grid arithmetic is replicated to check that every frame falls on the
  same sample). What depends on the segment (each frame's peak relative to the segment's peak,
  which prices "unvoiced", and the path itself) is then computed as Praat computes it,
  operation by operation, for all segments of the run at once. This is checked once per layout
  against the one-segment analysis on a test signal; layouts where the grids do not line up
  (e.g. 22.05 kHz, or a hop that is not a whole number of samples per frame) and single
  segments (live 100 ms blocks) are analysed one segment per call, as before.

Threads and processes
---------------------
parselmouth holds Python's GIL for the whole of each Praat call (measured by
``benchmarks/bench_session.py``: two threads running ``to_pitch_ac`` take longer than one, and
give bit-identical values), so Praat calls of different threads never overlap and need no lock
of their own, and no session's analysis waits on a kinesics lock. The same fact means threads
give no parallelism for this work: a server that wants more than one core of feature extraction
runs sessions in several processes.

Statistics
----------
Over the frames of the window: ``pitch_mean``, ``pitch_var`` over *voiced* frames only (Praat
gives F0 = 0 for unvoiced frames, which never enters them), ``intensity_mean``,
``intensity_var`` (Praat intensity in dB, clamped below at ``intensity_floor_db``: digital
silence gives 30 dB, not -300 dB), and ``voiced_share`` (voiced frames / frames). They come from
cumulative sums over the frame track indexed by the window bounds: O(T) for T frames.

When a window holds no voiced frame, ``pitch_mean`` is :func:`no_pitch_value` (0 Hz, or in
semitone mode 12 semitones below the lowest pitch the tracker can report) and ``pitch_var`` is 0:
a constant below every real value. It is deliberately not a held pitch: a quantizer
threshold can then never put "no voice" among real pitch values; it falls in the lowest level
with the lowest pitches, and ``voiced_share = 0`` says exactly what happened. Before the first
segment is complete (the first ``hop + lookahead`` seconds) a window holds no frame at all; it
reads as silence (intensity at the floor, no pitch).

With ``semitones=True`` pitch is ``12 * log2(F0 / reference)``; the reference is
``pitch_reference_hz`` when given (e.g. a speaker's known median), else the median voiced F0
of all audio analysed up to the window's end (a running median: causal, so it agrees live and
offline; it settles within the first seconds of speech).

The rich bank (``bank="rich"``)
-------------------------------
A listener follows a voice over seconds, and nods follow brief events (a pause after a pitch
fall), so ``ProsodyConfig(bank="rich")`` appends more candidates for the quantizer's selection,
after the paper's columns (and the ``_long`` ones), which keep their names and values bit for
bit. Every column is computed at the same window end ``b`` as the paper's (so the latency is
the same) from the same Praat analysis, from more rows of the same cumulative sums. Window
lengths are rounded to whole analysis frames (``time_step_s``); a length in a column name is
the configured one, written ``2s`` for whole seconds, else in milliseconds (``500ms``). ``W``
below stands for such a tag. "Voiced" means Praat found an F0 in the frame.

Columns, with unit and (in brackets) the value when there is no voice:

* the five paper statistics over each of ``windows_s``, named ``pitch_mean_2s`` etc. (as the
  paper's).
* ``intensity_voiced_mean`` (dB [``intensity_floor_db``]) and ``intensity_voiced_var``
  (dB^2 [0]): mean and variance of the intensity over the *voiced* frames of the main window,
  i.e. loudness while talking, not diluted by pauses; ``..._2s`` etc. over ``windows_s``.
* ``pitch_range`` (semitones, also in Hz mode [0]): 2 x the standard deviation of the voiced
  frames' pitch in semitones over the main window; ``pitch_range_2s`` etc. over ``windows_s``.
* ``pitch_speech_mean_W`` (Hz, or semitones [:func:`no_pitch_value`]),
  ``pitch_speech_var_W`` (Hz^2 or semitones^2 [0]) and ``intensity_speech_mean_W`` (dB
  [``intensity_floor_db``]): over the last ``W`` of *voiced* frames (``speech_windows_s``),
  looking back past pauses but no further than ``lookback_s``.
* ``pitch_slope_W`` (semitones per second [0]): least-squares slope of the pitch in
  semitones against time over the voiced frames of the last ``W`` (``slope_windows_s``).
* ``loudness_W`` (dB [``intensity_floor_db`` minus the level; 0 with no voice in the last
  ``lookback_s``]): mean intensity of the voiced frames of the last ``W``
  (``loud_windows_s``, default 0.25 and 0.5 s) minus the speaker's level, the mean intensity
  of the voiced frames of the last ``lookback_s``: a brief loud stretch of speech stands out
  here (its 1 s and longer means dilute it), relative to how loud this speaker talks, so the
  same column means the same for a quiet and a loud recording.
* ``loud_rise_zNNN`` (seconds [``lookback_s``]): time since the voice last *became* loud,
  one column per margin ``z`` of ``rise_z`` (``NNN`` = 100 z: ``loud_rise_z050`` for half a
  standard deviation): an analysis frame is loud when it is voiced and its intensity is at
  least ``z`` standard deviations (at least 1 dB: a steady tone's jitter is no rise) above
  the mean of the speaker's voiced intensity over the last ``lookback_s`` (up to that
  frame), and the voice becomes loud at the frame where the
  loud share of the last ``rise_hold_s`` first reaches 3/4. Like ``pause_now_s`` it counts
  to the frame's own time (it grows frame by frame; at most ``lookback_s``, which is also
  the value when there was no rise in the last ``lookback_s``). A listener who answers
  a burst of emphatic speech answers its start, a moment after it: the ``loudness_*``
  means say that the voice is loud, not since when, and in 0.25 s steps a brief burst
  falls between them (measured: the scripted head-shake cue, loud for 0.2 s, was met by
  no threshold on them better than F1 0.49; by this column, 0.70).
* ``pitch_final_slope`` (semitones per second [0]): the same over the last ``final_slope_s``
  of the last voiced run (ending at its last voiced frame, not reaching before its start),
  so a fall before a pause is held through the pause.
* ``pause_s`` (seconds [``lookback_s``]): time since the last voiced frame, 0 while voiced,
  at most ``lookback_s``.
* ``voiced_run_s`` (seconds [0]): length of the current or last voiced run, from its first to
  its last voiced frame, unvoiced gaps shorter than ``run_gap_s`` bridged; at most
  ``lookback_s``.
* ``intensity_drop`` (dB [0]): mean intensity (all frames) of the ``drop_before_s`` before
  the last ``drop_recent_s``, minus the mean of the last ``drop_recent_s``: positive when the
  voice has just become quieter; 0 until both windows hold a frame.
* ``pause_now_s`` (seconds [``lookback_s``]): the pause as of the frame's own time: ``pause_s``
  plus the time from the window's end to the frame (the features' age, between the latency
  bounds) when the window ends in a pause, else 0. Every other column changes only at the
  0.25 s segment boundaries; this one grows frame by frame through a pause, so a cue timed
  from the end of the voice (a backchannel about 0.5 s into a pause) can be placed at the
  frame. Still causal: it assumes the pause goes on until audio says otherwise.
* ``since_pause_s`` (seconds [``lookback_s``]) and ``pitch_pause_slope`` (semitones per
  second [0]), with ``after_pause``: the time since the last pause began, as of the frame's
  own time like ``pause_now_s``, and the ``pitch_final_slope`` of the voiced run that ended
  there. A pause is an unvoiced gap of at least ``run_gap_s`` (a shorter one is part of the
  run, as for ``voiced_run_s``): from then on they are ``pause_now_s`` and
  ``pitch_final_slope``, and once the voice resumes they keep following that pause until the
  next one, where the event columns start on the new run. A listener who answers the end of
  a phrase 0.5-1 s later answers it whether or not the speaker has gone on (measured: on the
  demo's scripted listeners a third of the nods after a fall and a pause came after the voice
  had resumed, where ``pause_now_s`` is 0 and the final slope is the new run's).

A slope needs at least ``max(3, n / 4)`` voiced frames in its window of ``n`` frames, else it
is 0. "No voice" means no voiced frame in the window (for the ``speech``, event and final-slope
columns: none in the last ``lookback_s``); the start of the audio reads as a long silence.
Like every column, the event columns describe the audio up to the window end ``b``: they move
in steps of ``hop_s``.

How they fit the cumulative sums: the rich bank adds rows ``v * I``, ``v * I^2``, ``v * s``,
``v * s^2`` (``v`` voiced 0/1, ``I`` intensity, ``s`` log pitch), the moments ``v * tau``,
``v * tau^2``, ``v * s * tau`` of the frame time ``tau`` for the slopes, and a count of "ends of
a long gap" (frames closing ``run_gap_s`` of unvoiced frames) for the voiced runs. A window's
sums are differences of two columns as before. The look-back columns find their window start
with a binary search in the (non-decreasing) voiced-frame count (the start of the last ``W`` of
voiced frames, the last voiced frame) or the gap count (the start of the run), never looking
further back than ``lookback_s``; so what a stream keeps stays bounded by ``lookback_s`` plus
the longest window. ``tau`` is the frame index modulo a power of two ``E`` longer than every
slope window (a window spans at most one wrap, corrected exactly), so the time moments stay
small integers and the slopes keep full precision however long a stream runs.
"""

from __future__ import annotations

import functools
import heapq
import math
from collections import deque
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from kinesics.audio.features import FeatureTrack, n_frames_for, samples_at_frames
from kinesics.audio.integrate import INTEGRATED, FeatureIntegrator, integrated_names
from kinesics.audio.io import Audio
from kinesics.cache import recall, remember
from kinesics.errors import AudioError

FEATURE_NAMES: tuple[str, ...] = ("pitch_mean", "pitch_var", "intensity_mean", "intensity_var",
                                  "voiced_share")
LONG_SUFFIX = "_long"
#: Feature banks of :class:`ProsodyConfig`: the paper's five statistics, or those and more.
BANKS: tuple[str, ...] = ("paper", "rich")
#: Event columns of the rich bank (after its windowed ones), see the module notes.
EVENT_NAMES: tuple[str, ...] = ("pitch_final_slope", "pause_s", "voiced_run_s",
                                "intensity_drop", "pause_now_s")
#: The columns that follow the last pause after the voice resumes (``ProsodyConfig
#: .after_pause``; after :data:`EVENT_NAMES`), see the module notes.
AFTER_PAUSE_NAMES: tuple[str, ...] = ("since_pause_s", "pitch_pause_slope")


def window_tag(seconds: float) -> str:
    """The name suffix of a window length: ``"2s"`` for whole seconds, else milliseconds
    (``"500ms"``)."""
    ms = max(1, int(round(float(seconds) * 1000.0)))
    return f"{ms // 1000}s" if ms % 1000 == 0 else f"{ms}ms"


def feature_names(config: ProsodyConfig | None = None) -> tuple[str, ...]:
    """Names of the feature columns a config produces, in order.

    :data:`FEATURE_NAMES`; then the same statistics over ``long_window_s`` (suffix ``_long``)
    when that is set; then, with ``bank="rich"``, the rich bank's columns (module notes): the
    five statistics over each of ``windows_s`` (suffix ``_2s`` etc.), per window (the main one,
    then each of ``windows_s``) ``intensity_voiced_mean``, ``intensity_voiced_var`` and
    ``pitch_range``, per ``speech_windows_s`` ``pitch_speech_mean``, ``pitch_speech_var`` and
    ``intensity_speech_mean``, per ``slope_windows_s`` ``pitch_slope``, and
    :data:`EVENT_NAMES`.
    """
    return _feature_names(config if config is not None else ProsodyConfig())


@functools.lru_cache(maxsize=256)
def brief_feature_names(config: ProsodyConfig | None = None) -> tuple[str, ...]:
    """The columns of :func:`feature_names` that follow the voice within a second: the event
    columns, the pitch slopes and the brief loudness (empty for the paper bank).

    A brief head gesture is timed by such a cue (a pause after a fall, a stretch of loud
    speech); the slower columns (1-8 s statistics) mostly tell one recording from another,
    and a trigger that may use them learns which voices were nodded at rather than when
    (measured: held-out trigger F1 on scripted listeners 0.23-0.71 over every column,
    0.42-0.73 over these alone)."""
    cfg = config if config is not None else ProsodyConfig()
    if cfg.bank != "rich":
        return ()
    return (tuple(f"pitch_slope_{window_tag(w)}" for w in cfg.slope_windows_s)
            + tuple(f"loudness_{window_tag(w)}" for w in cfg.loud_windows_s)
            + rise_names(cfg) + EVENT_NAMES + after_pause_names(cfg))


def after_pause_names(config: ProsodyConfig) -> tuple[str, ...]:
    """:data:`AFTER_PAUSE_NAMES` when the config has them (``after_pause``), else ``()``."""
    return AFTER_PAUSE_NAMES if config.after_pause else ()


def rise_names(config: ProsodyConfig) -> tuple[str, ...]:
    """Names of the ``loud_rise_*`` columns of a config (one per ``rise_z``: ``loud_rise_z050``
    for 0.5 standard deviations)."""
    return tuple(f"loud_rise_z{int(round(100 * z)):03d}" for z in config.rise_z)


@functools.lru_cache(maxsize=256)
def _feature_names(cfg: ProsodyConfig) -> tuple[str, ...]:
    """:func:`feature_names` of a config (cached: a stream asks at every push)."""
    names = list(FEATURE_NAMES)
    if cfg.long_window_s is not None:
        names += [n + LONG_SUFFIX for n in FEATURE_NAMES]
    if cfg.bank == "rich":
        tags = ["_" + window_tag(w) for w in cfg.windows_s]
        names += [n + t for t in tags for n in FEATURE_NAMES]
        for t in ["", *tags]:
            names += [f"intensity_voiced_mean{t}", f"intensity_voiced_var{t}", f"pitch_range{t}"]
        for w in cfg.speech_windows_s:
            t = window_tag(w)
            names += [f"pitch_speech_mean_{t}", f"pitch_speech_var_{t}",
                      f"intensity_speech_mean_{t}"]
        names += [f"pitch_slope_{window_tag(w)}" for w in cfg.slope_windows_s]
        names += [f"loudness_{window_tag(w)}" for w in cfg.loud_windows_s]
        names += rise_names(cfg)
        names += EVENT_NAMES
        names += after_pause_names(cfg)
        names += integrated_names(cfg.integrate_s, window_tag)
    return tuple(names)

_PERIODS_PER_WINDOW = 3.0  # Praat's standard for to_pitch_ac (window = 3 / pitch floor)
_INTENSITY_WINDOW = 6.4  # Praat's intensity window is 6.4 / minimum pitch long (3.2 effective)
_INTENSITY_CENTRE_DB = 60.0  # shift for numerically safe sums of squares
_SILENCE_THRESHOLD = 0.03  # Praat's standard, relative to the loudest recent audio
_PEAK_MEMORY_S = 30.0  # how long a loud moment sets the silence level
_RISE_SHARE = 0.75  # "loud for most of rise_hold_s": the share of its frames that are loud
_RISE_MIN_SD_DB = 1.0  # a steady voice's spread is taken as at least this (no rise by jitter)
_RUN_SEGMENTS = 40  # segments analysed together (10 s at the default hop): bounded memory
#: Start times tried for a run's sound, so that Praat puts its pitch frames on the same samples
#: as in each segment (module notes); the first that does so for a run length is used.
_RUN_START_TIMES = (0.001, 0.0, 1024.0, *(0.001 * k for k in range(2, 64)), 512.0, 2048.0)
_LOG2E = 1.442695040888963407359924681001892137  # Praat's NUMlog2e
#: Cache file of the layout checks' answers (:meth:`_Plan.shared_pitch_ok`), per layout.
_CHECKS_FILE = "praat-layouts.json"


@functools.lru_cache(maxsize=1)
def _source_digest() -> str:
    """A digest of this module's source: a changed analysis never reuses an old check."""
    import hashlib
    from pathlib import Path

    return hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]


@dataclass(frozen=True)
class ProsodyConfig:
    """Settings of the prosody features.

    Parameters
    ----------
    pitch_floor_hz, pitch_ceiling_hz : float
        Range of F0 candidates (Praat ``to_pitch_ac``); the floor also sets Praat's window
        lengths (pitch: 3 / floor; intensity: 6.4 / floor). Defaults suit most adult speech.
    time_step_s : float
        Spacing of the Praat analysis frames (adjusted so that a whole number of them fills a
        hop exactly).
    intensity_floor_db : float
        Praat intensities (dB re 2e-5, i.e. a full-scale sine is ~91 dB) are clamped below at
        this value. 30 dB is ~61 dB under full scale, below the noise floor of ordinary
        recordings, so speech is never clamped but digital silence reads as 30 dB, not -300.
    window_s : float
        Length of the causal window the statistics summarise.
    semitones : bool
        Pitch statistics in semitones relative to a reference (see ``pitch_reference_hz``)
        instead of Hz.
    pitch_reference_hz : float or None
        Reference for ``semitones``; ``None`` uses the running median voiced F0.
    hop_s : float
        Spacing of the analysis segments; the features' latency is between ``lookahead`` and
        ``lookahead + hop_s``. Smaller is fresher but slower (Praat costs ~0.4 ms per call).
    context_s : float
        Audio before each segment's core given to Praat's path finder (at least half a window).
    analysis_rate_hz : float or None
        Audio above twice this rate is decimated by an integer factor before analysis.
    long_window_s : float or None
        Beyond the paper: also give the five statistics over this longer causal window (e.g.
        3 s), as columns named ``..._long``. A listener's posture tends to follow the voice
        over several seconds, which a 1 s window cannot see; the quantizer's MI selection picks
        whichever window tells more about the motion.
    bank : {"paper", "rich"}
        ``"paper"``: the five statistics (and the ``_long`` ones). ``"rich"``: those, then the
        columns of the rich bank (see the module notes and :func:`feature_names`). The fields
        below only shape the rich bank.
    windows_s : tuple of float
        Further windows for the five statistics and the speaking-only ones (seconds).
    speech_windows_s : tuple of float
        Amounts of *voiced* audio (seconds) over which ``pitch_speech_*`` and
        ``intensity_speech_mean_*`` look back past pauses; at most ``lookback_s``.
    slope_windows_s : tuple of float
        Windows of the ``pitch_slope_*`` columns (seconds, at least two analysis frames).
    loud_windows_s : tuple of float
        Windows of the ``loudness_*`` columns (seconds; clamped to ``lookback_s``): brief
        loudness against the speaker's own level. ``()`` gives the bank as it was before
        these columns (model files written before them load so).
    rise_z : tuple of float
        Margins of the ``loud_rise_*`` columns, in standard deviations of the speaker's voiced
        intensity over ``lookback_s`` above its mean (from 0 to 5, distinct to a hundredth).
        ``()`` gives the bank as it was before these columns (model files written before
        them load so).
    rise_hold_s : float
        How long the voice must be loud, for most of the time (:data:`_RISE_SHARE`), before
        a ``loud_rise_*`` column counts a rise (seconds).
    after_pause : bool
        Add the ``since_pause_s`` and ``pitch_pause_slope`` columns (module notes). False
        gives the bank as it was before them (model files written before them load so).
    final_slope_s : float
        End of a voiced run over which ``pitch_final_slope`` is fitted (seconds; 0.3 s is the
        fall window of the scripted nod rule).
    run_gap_s : float
        Unvoiced gaps shorter than this are bridged in ``voiced_run_s`` (unvoiced consonants
        and pitch-tracker dropouts); a gap this long ends a run.
    drop_recent_s, drop_before_s : float
        The two adjacent windows of ``intensity_drop``: the last ``drop_recent_s`` and the
        ``drop_before_s`` before them.
    integrate_s : tuple of float
        Windows of the slow percepts (:mod:`kinesics.audio.integrate`): moving averages of the
        five 1 s statistics over the last W s of voiced feature frames.
    integrate_min_voiced : float
        Least ``voiced_share`` of a feature frame that counts as voice for them.
    lookback_s : float
        How far the look-back columns (speech windows, pause, run, final slope) search, which
        also caps ``pause_s`` and ``voiced_run_s``; it bounds what a stream keeps.

    Notes
    -----
    Every field is checked on construction: its type (``semitones`` must be a bool, not the
    string ``"false"``), and every number lies in its range of :attr:`LIMITS` (seconds, Hz and
    dB; windows at most 10 minutes, so that what a stream keeps stays bounded).
    """

    #: Inclusive range of every numeric field (and of each entry of the window tuples).
    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {
        "pitch_floor_hz": (20.0, 1000.0), "pitch_ceiling_hz": (40.0, 5000.0),
        "time_step_s": (0.001, 0.1), "intensity_floor_db": (-100.0, 150.0),
        "window_s": (0.01, 600.0), "pitch_reference_hz": (20.0, 5000.0),
        "hop_s": (0.01, 5.0), "context_s": (0.0, 10.0), "analysis_rate_hz": (1000.0, 768000.0),
        "long_window_s": (0.01, 600.0), "windows_s": (0.01, 600.0),
        "speech_windows_s": (0.01, 600.0), "slope_windows_s": (0.002, 600.0),
        "loud_windows_s": (0.01, 600.0), "rise_hold_s": (0.01, 10.0),
        "final_slope_s": (0.002, 600.0), "run_gap_s": (0.001, 600.0),
        "drop_recent_s": (0.01, 600.0), "drop_before_s": (0.01, 600.0),
        "lookback_s": (0.01, 600.0), "integrate_s": (0.01, 600.0),
        "integrate_min_voiced": (0.0, 1.0),
    }

    pitch_floor_hz: float = 75.0
    pitch_ceiling_hz: float = 600.0
    time_step_s: float = 0.01
    intensity_floor_db: float = 30.0
    window_s: float = 1.0
    semitones: bool = False
    pitch_reference_hz: float | None = None
    hop_s: float = 0.25
    context_s: float = 0.1
    analysis_rate_hz: float | None = 16000.0
    long_window_s: float | None = None
    bank: str = "rich"
    windows_s: tuple[float, ...] = (2.0, 4.0)
    speech_windows_s: tuple[float, ...] = (1.0, 4.0)
    slope_windows_s: tuple[float, ...] = (0.5, 1.0)
    loud_windows_s: tuple[float, ...] = (0.25, 0.5)
    rise_z: tuple[float, ...] = (0.5, 1.0)
    rise_hold_s: float = 0.25
    after_pause: bool = True
    final_slope_s: float = 0.3
    run_gap_s: float = 0.2
    drop_recent_s: float = 0.25
    drop_before_s: float = 1.0
    lookback_s: float = 30.0
    integrate_s: tuple[float, ...] = (2.0, 4.0, 8.0)
    integrate_min_voiced: float = 0.2

    def __post_init__(self) -> None:
        for name in ("semitones",):
            if not isinstance(getattr(self, name), bool):
                raise AudioError(f"ProsodyConfig.{name} must be true or false, got "
                                 f"{getattr(self, name)!r}")

        def positive(name: str) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                    or v <= 0:
                raise AudioError(f"ProsodyConfig.{name} must be a positive number, got {v!r}")

        def windows(name: str) -> None:  # a sequence of positive seconds, stored as a tuple
            v = getattr(self, name)
            if isinstance(v, str | bytes) or not isinstance(v, tuple | list):
                raise AudioError(f"ProsodyConfig.{name} must be a tuple of positive numbers of "
                                 f"seconds, got {v!r}")
            for w in v:
                if isinstance(w, bool) or not isinstance(w, int | float) \
                        or not math.isfinite(w) or w <= 0:
                    raise AudioError(f"ProsodyConfig.{name} must hold positive numbers of "
                                     f"seconds, got {w!r} in {v!r}")
            tags = [window_tag(w) for w in v]
            if len(set(tags)) != len(tags):
                raise AudioError(f"ProsodyConfig.{name} must not repeat a window (to the "
                                 f"millisecond), got {v!r}")
            object.__setattr__(self, name, tuple(float(w) for w in v))

        if not isinstance(self.bank, str) or self.bank not in BANKS:
            raise AudioError(f"ProsodyConfig.bank must be one of {', '.join(map(repr, BANKS))}, "
                             f"got {self.bank!r}")
        for name in ("windows_s", "speech_windows_s", "slope_windows_s", "loud_windows_s",
                     "integrate_s"):
            windows(name)
        for name in ("final_slope_s", "run_gap_s", "drop_recent_s", "drop_before_s",
                     "lookback_s", "rise_hold_s"):
            positive(name)
        rz = self.rise_z
        if isinstance(rz, str | bytes) or not isinstance(rz, tuple | list) or any(
                isinstance(z, bool) or not isinstance(z, int | float) or not math.isfinite(z)
                or not 0.0 <= z <= 5.0 for z in rz):
            raise AudioError(f"ProsodyConfig.rise_z must be a tuple of numbers from 0 to 5 "
                             f"(standard deviations), got {rz!r}")
        if len({int(round(100 * z)) for z in rz}) != len(rz):
            raise AudioError(f"ProsodyConfig.rise_z must not repeat a margin (to a hundredth), "
                             f"got {rz!r}")
        object.__setattr__(self, "rise_z", tuple(float(z) for z in rz))
        if not isinstance(self.after_pause, bool):
            raise AudioError(f"ProsodyConfig.after_pause must be true or false, got "
                             f"{self.after_pause!r}")
        mv = self.integrate_min_voiced
        if isinstance(mv, bool) or not isinstance(mv, int | float) or not 0 <= mv <= 1:
            raise AudioError(f"ProsodyConfig.integrate_min_voiced must be a share in [0, 1], "
                             f"got {mv!r}")

        for name in ("pitch_floor_hz", "pitch_ceiling_hz", "time_step_s", "window_s", "hop_s"):
            positive(name)
        if self.pitch_ceiling_hz <= self.pitch_floor_hz:
            raise AudioError(f"ProsodyConfig.pitch_ceiling_hz ({self.pitch_ceiling_hz}) must be "
                             f"above pitch_floor_hz ({self.pitch_floor_hz})")
        if not math.isfinite(self.intensity_floor_db):
            raise AudioError("ProsodyConfig.intensity_floor_db must be finite")
        if not math.isfinite(self.context_s) or self.context_s < 0:
            raise AudioError(f"ProsodyConfig.context_s must be >= 0, got {self.context_s!r}")
        if self.time_step_s > self.hop_s:
            raise AudioError(f"ProsodyConfig.time_step_s ({self.time_step_s}) must not exceed "
                             f"hop_s ({self.hop_s})")
        if self.pitch_reference_hz is not None:
            positive("pitch_reference_hz")
        if self.long_window_s is not None:
            positive("long_window_s")
        if self.analysis_rate_hz is not None:
            positive("analysis_rate_hz")
            if self.analysis_rate_hz < 2.5 * self.pitch_ceiling_hz:
                raise AudioError(f"ProsodyConfig.analysis_rate_hz ({self.analysis_rate_hz}) is "
                                 f"too low for a pitch ceiling of {self.pitch_ceiling_hz} Hz")
        for w in (*self.slope_windows_s, self.final_slope_s):
            if w < 2 * self.time_step_s:
                raise AudioError(f"ProsodyConfig slope windows must span at least two analysis "
                                 f"frames (2 x time_step_s = {2 * self.time_step_s:g} s), got "
                                 f"{w:g} s")
        longest = max(self.speech_windows_s, default=0.0)
        if self.lookback_s < max(longest, self.run_gap_s):
            raise AudioError(f"ProsodyConfig.lookback_s ({self.lookback_s:g} s) must be at least "
                             f"the longest speech window ({longest:g} s) and run_gap_s "
                             f"({self.run_gap_s:g} s)")
        for name, (lo, hi) in self.LIMITS.items():
            v = getattr(self, name)
            for w in (v if isinstance(v, tuple | list) else (v,)):
                if w is None or isinstance(w, bool) or not isinstance(w, int | float):
                    continue  # checked above
                if not (math.isfinite(w) and lo <= w <= hi):
                    raise AudioError(f"ProsodyConfig.{name} must be from {lo:g} to {hi:g}, got "
                                     f"{w!r}")


def integrator_for(config: ProsodyConfig, fps: float) -> FeatureIntegrator:
    """A fresh :class:`~kinesics.audio.integrate.FeatureIntegrator` for rows of this config's
    columns (before the integrated ones) at ``fps``."""
    names = feature_names(config)
    base = names[:len(names) - len(config.integrate_s) * len(INTEGRATED)]
    silence = (no_pitch_value(config), 0.0, config.intensity_floor_db, 0.0, 0.0)
    return FeatureIntegrator(base, fps, config.integrate_s, config.integrate_min_voiced,
                             silence)


def no_pitch_value(config: ProsodyConfig) -> float:
    """``pitch_mean`` of a window without a voiced frame: 0 Hz, or in semitone mode
    ``-12 * log2(ceiling / floor) - 12`` (below any value the tracker can produce)."""
    if config.semitones:
        return -12.0 * math.log2(config.pitch_ceiling_hz / config.pitch_floor_hz) - 12.0
    return 0.0


def _design_lowpass(q: int) -> np.ndarray:
    """Symmetric FIR anti-alias filter for decimation by ``q``; its length has q's parity."""
    from scipy.signal import firwin

    n = 16 * q + (q % 2)
    return firwin(n, 0.9 / q)


class _Plan:
    """Segment layout for one sample rate and config (see the module notes); immutable."""

    def __init__(self, sample_rate: float, config: ProsodyConfig):
        self.config = config
        self.sample_rate = sr = float(sample_rate)
        if not math.isfinite(sr) or sr <= 0:
            raise AudioError(f"sample rate must be positive, got {sample_rate!r}")
        ar = config.analysis_rate_hz
        q = 1 if ar is None else max(1, int(math.floor(sr / ar + 1e-9)))
        if q == 1 and sr < 2.2 * config.pitch_ceiling_hz:
            raise AudioError(f"a sample rate of {sr:g} Hz is too low for a pitch ceiling of "
                             f"{config.pitch_ceiling_hz:g} Hz")
        self.q = q
        self.rate = sr / q  # analysis rate
        if q > 1:
            self.h = _design_lowpass(q)
            n = len(self.h)
            self.offset = (q - 1) // 2 - (n - 1) // 2  # input index of tap 0 for sample 0
        else:
            self.h = np.ones(1)
            self.offset = 0
        self.hop = max(1, int(round(config.hop_s * self.rate)))  # analysis samples
        self.hop_time = self.hop / self.rate
        self.m = max(1, int(round(self.hop_time / config.time_step_s)))  # frames per core
        self.dt = self.hop_time / self.m
        half = 0.5 * max(_PERIODS_PER_WINDOW, _INTENSITY_WINDOW) / config.pitch_floor_hz
        self.context = int(math.ceil(max(config.context_s, half + self.dt) * self.rate))
        self.window_frames = max(1, int(round(config.window_s / self.dt)))
        self.windows = (self.window_frames,) if config.long_window_s is None else (
            self.window_frames, max(1, int(round(config.long_window_s / self.dt))))
        self.max_window_frames = max(self.windows)  # history the statistics reach back to
        self.rich = config.bank == "rich"
        if self.rich:
            def frames(seconds: float, least: int = 1) -> int:
                return max(least, int(round(seconds / self.dt)))

            self.extra_windows = tuple(frames(w) for w in config.windows_s)
            self.speech_frames = tuple(frames(w) for w in config.speech_windows_s)
            self.slope_frames = tuple(frames(w, 2) for w in config.slope_windows_s)
            self.loud_frames = tuple(frames(w) for w in config.loud_windows_s)
            self.rise_z = tuple(config.rise_z)
            self.rise_frames = frames(config.rise_hold_s)
            self.final_frames = frames(config.final_slope_s, 2)
            self.after_pause = bool(config.after_pause)
            self.gap_frames = frames(config.run_gap_s)
            self.lookback_frames = frames(config.lookback_s)
            self.drop_frames = (frames(config.drop_recent_s), frames(config.drop_before_s))
            # slope time axis: frame index modulo a power of two longer than every slope window
            longest_slope = max((*self.slope_frames, self.final_frames))
            self.epoch = 1 << max(6, longest_slope.bit_length())
            # every look-back search and the final slope stay within lookback_frames
            self.max_window_frames = max(self.max_window_frames, *self.extra_windows,
                                         sum(self.drop_frames), self.gap_frames,
                                         self.lookback_frames)
        self.centre_hz = math.sqrt(config.pitch_floor_hz * config.pitch_ceiling_hz)
        self.log_centre = math.log2(self.centre_hz)
        # Find a lookahead for which both Praat grids put exactly m frames in every core.
        look = int(math.ceil((half + self.dt) * self.rate))
        for _ in range(50):
            ok = self._template(look)
            if ok:
                break
            look += max(1, int(round(0.25 * self.dt * self.rate)))
        else:  # pragma: no cover - Praat grids are regular; this is a safety net
            raise AudioError("could not lay out prosody segments for this configuration")
        self.look = look
        self.length = self.context + self.hop + self.look  # analysis samples per segment
        # latency of the features: from a boundary to the time its segment is complete
        self.lookahead_s = ((self.look - 1) * q + self.offset + len(self.h)) / sr
        self._frame_constants()
        self._runs: dict[int, tuple[float, int, int, float] | None] = {}
        self._shared_checked: bool | None = None

    # ---------------------------------------------------------------- shared pitch frames
    def _frame_constants(self) -> None:
        """Praat's per-frame constants of ``to_pitch_ac`` (Sound_to_Pitch.cpp, AC method)."""
        cfg = self.config
        dx = 1.0 / self.rate
        self.nsamp_period = math.floor(1.0 / dx / cfg.pitch_floor_hz)
        half_period = self.nsamp_period // 2 + 1
        half_window = math.floor(_PERIODS_PER_WINDOW / cfg.pitch_floor_hz / dx) // 2 - 1
        n_window = 2 * half_window
        window = np.array([0.5 - 0.5 * math.cos(i * 2 * math.pi / (n_window + 1))
                           for i in range(1, n_window + 1)])
        j0 = max(1, half_window + 1 - half_period)
        j1 = min(n_window, half_window + half_period)
        # frame sample j (1-based) is input sample left - half_window + j (0-based left)
        self.peak_offsets = np.arange(j0, j1 + 1) - half_window
        self.peak_window = window[j0 - 1:j1]
        self.ceiling = min(cfg.pitch_ceiling_hz, 0.5 / dx)
        seg = self._pitch_grid(self.length, 0.0)
        self.seg_left = None if seg is None else seg[1]

    def _pitch_grid(self, nx: int, start: float) -> tuple[float, np.ndarray] | None:
        """Praat's pitch frame grid for ``nx`` samples starting at ``start`` s: the first
        frame's time and each frame's left sample (0-based), or ``None`` when a frame time
        falls so near a sample that its rounding is in doubt (Sampled_shortTermAnalysis,
        Sampled_indexToX and Sampled_xToLowIndex, replicated operation by operation)."""
        dx = 1.0 / self.rate
        x1 = start + 0.5 * dx
        duration = dx * nx
        n = math.floor((duration - _PERIODS_PER_WINDOW / self.config.pitch_floor_hz)
                       / self.dt) + 1
        if n < 1:
            return None
        t1 = x1 - 0.5 * dx + 0.5 * duration - 0.5 * (n * self.dt) + 0.5 * self.dt
        left = np.empty(n, dtype=np.int64)
        for i in range(n):
            v = (t1 + i * self.dt - x1) / dx
            a = math.floor(v)
            if a != math.floor(v + 1.0) - 1:
                return None  # the two forms of Praat's floor disagree: in doubt
            left[i] = a
        return t1, left

    def pitch_run(self, n: int) -> tuple[float, int, int, float] | None:
        """How one Praat pitch analysis of a run of ``n`` segments gives every segment's own
        frames (module notes): ``(start_time, first, n_frames, t1)``: the run's sound starts at
        ``start_time`` s, segment ``i``'s frames are the run's frames from ``first + i * m``
        on, it has ``n_frames`` frames, the first at ``t1``. ``None``: analyse one by one."""
        if n in self._runs:
            return self._runs[n]
        found = None
        m, step = self.m, self.hop // self.m
        if n > 1 and self.seg_left is not None and self.hop % m == 0 \
                and np.all(np.diff(self.seg_left) == step):
            want = (np.arange(n)[:, None] * self.hop + self.seg_left[None, :])
            for start in _RUN_START_TIMES:
                g = self._pitch_grid((n - 1) * self.hop + self.length, start)
                if g is None or np.any(np.diff(g[1]) != step):
                    continue
                first = (int(self.seg_left[0]) - int(g[1][0])) // step
                idx = first + np.arange(n)[:, None] * m + np.arange(len(self.seg_left))
                if first >= 0 and idx.max() < len(g[1]) and np.array_equal(g[1][idx], want):
                    found = (start, first, len(g[1]), g[0])
                    break
        self._runs[n] = found
        return found

    def shared_pitch_ok(self) -> bool:
        """Whether the shared analysis reproduces the one-segment analysis here: checked once
        per layout on a test signal (a chirp with noise and pauses), bit for bit. The answer
        is kept in the user's cache folder (:mod:`kinesics.cache`) under a key of Praat's and
        numpy's versions, this module's source and the layout, so later processes skip the
        check (about 30 ms) until any of them changes."""
        if self._shared_checked is None:
            key = self._check_key()
            known = recall(_CHECKS_FILE, key)
            if isinstance(known, bool):
                self._shared_checked = known
                return known
            self._shared_checked = False  # while checking, and if the check fails
            n = 6
            if self.pitch_run(n) is not None:
                rng = np.random.default_rng(0)
                length = (n - 1) * self.hop + self.length
                t = np.arange(length) / self.rate
                f0 = 0.5 * (self.config.pitch_floor_hz + self.ceiling) * \
                    (1.0 + 0.3 * np.sin(2 * np.pi * 1.3 * t))
                x = 0.3 * np.sin(2 * np.pi * np.cumsum(f0) / self.rate) \
                    * (np.sin(2 * np.pi * 1.7 * t) > -0.4) + 0.01 * rng.standard_normal(length)
                silence = np.linspace(0.02, 0.09, n)
                shared = _shared_pitch(self, x, n, silence)
                one = np.concatenate([_one_pitch(self, x[i * self.hop:i * self.hop
                                                       + self.length], silence[i])
                                      for i in range(n)])
                self._shared_checked = shared is not None and np.array_equal(shared, one)
            remember(_CHECKS_FILE, key, self._shared_checked)
        return self._shared_checked

    def _check_key(self) -> str:
        """What the layout check's answer depends on: Praat's build, numpy, this module's
        source (the shared path's code) and the layout (rate and settings)."""
        import parselmouth

        return "|".join([parselmouth.__version__, parselmouth.PRAAT_VERSION, np.__version__,
                         _source_digest(), repr(self.rate), repr(self.config)])

    def _template(self, look: int) -> bool:
        length = self.context + self.hop + look
        import parselmouth

        snd = parselmouth.Sound(np.zeros(length), sampling_frequency=self.rate)
        cfg = self.config
        pt = snd.to_pitch_ac(time_step=self.dt, pitch_floor=cfg.pitch_floor_hz,
                             pitch_ceiling=cfg.pitch_ceiling_hz).xs()
        it = snd.to_intensity(minimum_pitch=cfg.pitch_floor_hz, time_step=self.dt).xs()
        lo = self.context / self.rate
        hi = (self.context + self.hop) / self.rate
        eps = 1e-6 * self.dt
        sel = []
        for xs in (np.asarray(pt), np.asarray(it)):
            idx = np.flatnonzero((xs > lo + eps) & (xs <= hi + eps))
            if len(idx) != self.m:
                return False
            sel.append(idx)
        self.pitch_idx, self.intensity_idx = sel
        # centre of the first kept pitch frame of segment 1, in absolute time
        self.first_centre = float(pt[sel[0][0]]) - self.context / self.rate
        # Intensity frames are local: Praat centres each on the sample nearest its time, so a
        # run of segments analysed at once gives the kept frames' values exactly when they sit
        # on the same samples, i.e. when the kept centres fall on whole samples (no rounding
        # tie) and a hop holds a whole number of samples per frame.
        pos = np.asarray(it)[self.intensity_idx] * self.rate - 0.5  # sample positions
        self.intensity_pos = pos
        self.run_intensity = bool(np.all(np.abs(pos - np.rint(pos)) < 1e-6)
                                  and self.hop % self.m == 0)
        return True

    def run_intensity_frames(self, xs: np.ndarray, n: int) -> np.ndarray | None:
        """Indices into the frames (centres ``xs``, seconds from the run's start) of one Praat
        intensity analysis of a run of ``n`` segments that hold each segment's kept frames, in
        order; ``None`` if any of them is not on the same sample."""
        pos = xs * self.rate - 0.5
        want = (np.arange(n)[:, None] * self.hop + self.intensity_pos[None, :]).ravel()
        step = self.hop // self.m
        j = np.rint((want - pos[0]) / step).astype(np.int64)
        if j.min() < 0 or j.max() >= len(pos) or np.any(np.abs(pos[j] - want) > 1e-6):
            return None
        return j

    # ---------------------------------------------------------------- segment bookkeeping
    def need(self, k: int) -> int:
        """Number of input samples (from sample 0) that segment ``k`` needs."""
        return (k * self.hop + self.look - 1) * self.q + self.offset + len(self.h)

    def complete_segments(self, n_samples: np.ndarray | int) -> np.ndarray | int:
        """Index of the last segment complete with ``n_samples`` input samples (0: none)."""
        n = np.asarray(n_samples, dtype=np.int64)
        a = (n - self.offset - len(self.h)) // self.q  # last analysis sample computable
        k = (a - self.look + 1) // self.hop
        k = np.maximum(k, 0)
        return int(k) if k.ndim == 0 else k

    def input_range(self, k: int) -> tuple[int, int]:
        """Input sample range ``[start, stop)`` segment ``k`` reads (may start below 0)."""
        a0 = (k - 1) * self.hop - self.context
        start = a0 * self.q + self.offset
        stop = (a0 + self.length - 1) * self.q + self.offset + len(self.h)
        return start, stop



def _one_pitch(plan: _Plan, x: np.ndarray, silence: float) -> np.ndarray:
    """F0 (Hz, 0 when unvoiced) of one segment's kept frames ``(m,)``: Praat on the segment."""
    import parselmouth

    cfg = plan.config
    snd = parselmouth.Sound(x, sampling_frequency=plan.rate)
    pitch = snd.to_pitch_ac(time_step=plan.dt, pitch_floor=cfg.pitch_floor_hz,
                            pitch_ceiling=cfg.pitch_ceiling_hz, silence_threshold=silence)
    return pitch.selected_array["frequency"][plan.pitch_idx]


def _shared_pitch(plan: _Plan, x: np.ndarray, n: int, silence: np.ndarray
                  ) -> np.ndarray | None:
    """F0 of the kept frames of a run of ``n`` segments ``(n * m,)``, the same values as
    :func:`_one_pitch` on each segment with its ``silence[i]``, from one Praat analysis.

    Praat's pitch tracker computes each frame's candidates (frequency, strength) from the
    frame's own samples, then chooses a path through them for the whole sound (Viterbi,
    Pitch_pathFinder). The frames of a segment are frames of the run's analysis when they sit
    on the same samples (:meth:`_Plan.pitch_run`); what depends on the segment is only the
    path and the frames' intensity relative to the segment's peak (which sets the cost of
    "unvoiced"). Both are computed here as Praat computes them, operation by operation.
    ``None`` when Praat's frame grid is not the one predicted (then analyse one by one).
    """
    import parselmouth

    geo = plan.pitch_run(n)
    if geo is None:
        return None
    start, first, n_frames, t1 = geo
    cfg, m, hop, length = plan.config, plan.m, plan.hop, plan.length
    pitch = parselmouth.Sound(x, sampling_frequency=plan.rate, start_time=start).to_pitch_ac(
        time_step=plan.dt, pitch_floor=cfg.pitch_floor_hz, pitch_ceiling=cfg.pitch_ceiling_hz)
    if pitch.n_frames != n_frames or pitch.t1 != t1:  # pragma: no cover - a safety net
        return None
    # each segment's peak as Praat finds it (its own mean subtracted, Praat's NUMmean)
    peaks = np.empty(n)
    for i in range(n):
        snd = parselmouth.Sound(x[i * hop:i * hop + length], sampling_frequency=plan.rate)
        snd.subtract_mean()
        peaks[i] = np.max(np.abs(snd.values))
    f0 = np.zeros((n, m))
    live = peaks > 0  # Praat gives no candidates (all unvoiced) for a silent sound
    if not live.any():
        return f0.ravel()
    cand = pitch.to_array()  # (C, frames), NaN-padded, the run's path moved to row 0
    freq, strength = cand["frequency"], cand["strength"]
    cols = np.arange(freq.shape[1])
    z = np.argmax(freq == 0.0, axis=0)  # where the path finder put the unvoiced candidate
    for a in (freq, strength):
        row0, moved = a[0].copy(), a[z, cols]
        a[0] = moved
        a[z, cols] = row0
    # the frames' local peaks (Sound_into_PitchFrame): samples minus the local mean (a plain
    # running sum over one longest period each side), Hanning-windowed, around the centre
    n_seg = len(plan.seg_left)
    frames = first + np.arange(n)[:, None] * m + np.arange(n_seg)  # (n, n_seg) run frames
    f_lo, f_hi = int(frames.min()), int(frames.max()) + 1
    step = hop // m
    left = np.arange(f_lo, f_hi) * step + (plan.seg_left[0] - first * step)
    acc = np.zeros(f_hi - f_lo)
    base = int(left[0]) + 1 - plan.nsamp_period
    stop = base + step * len(acc)
    for q in range(2 * plan.nsamp_period):
        acc += x[base + q:stop + q:step]
    mean = acc / (2 * plan.nsamp_period)
    lo = int(left[0] + plan.peak_offsets[0])  # a view: frame i's samples from lo + i * step
    span = np.lib.stride_tricks.as_strided(x[lo:], shape=(len(left), len(plan.peak_offsets)),
                                           strides=(x.strides[0] * step, x.strides[0]),
                                           writeable=False)
    local = np.max(np.abs((span - mean[:, None]) * plan.peak_window[None, :]), axis=1)
    return _path(plan, freq[:, f_lo:f_hi], strength[:, f_lo:f_hi], frames - f_lo, local,
                 peaks, silence, live)


def _path(plan: _Plan, freq: np.ndarray, strength: np.ndarray, frames: np.ndarray,
          local: np.ndarray, peaks: np.ndarray, silence: np.ndarray, live: np.ndarray
          ) -> np.ndarray:
    """Praat's Pitch_pathFinder on each segment's frames at once; the kept frames' F0.

    ``freq``, ``strength`` ``(C, F)`` candidates of the run's frames (NaN-padded, in Praat's
    order), ``frames (n, N)`` each segment's frames among them, ``local (F,)`` their local
    peaks, ``peaks``, ``silence``, ``live`` ``(n,)`` each segment's peak, silence threshold
    and whether it has any sound. Every operation is Praat's, in Praat's order (with the
    default voicing threshold and costs of ``to_pitch_ac``), so the choices are bit for bit.
    """
    vt, oc, ojc, vuc = 0.45, 0.01, 0.35, 0.14
    correction = 0.01 / plan.dt
    ojc, vuc = ojc * correction, vuc * correction
    ceiling = plan.ceiling
    f, st = freq.T, strength.T  # (F, C): frames first, candidates contiguous
    valid = ~np.isnan(f)
    voiced = valid & (f > 0.0) & (f < ceiling)
    with np.errstate(divide="ignore", invalid="ignore"):
        d_voiced = st - oc * (np.log(ceiling / f) * _LOG2E)
    # transition cost from candidate c1 of frame j to candidate c2 of frame j + 1
    v1, v2 = voiced[:-1, None, :], voiced[1:, :, None]
    both = v1 & v2
    cost = np.where(v1 | v2, vuc, 0.0)  # (F - 1, C2, C1)
    j, c2, c1 = np.nonzero(both)
    cost[j, c2, c1] = ojc * np.abs(np.log(f[j, c1] / f[j + 1, c2]) * _LOG2E)
    peaks_safe = np.where(live, peaks, 1.0)
    intensity = np.where(local[frames] > peaks_safe[:, None], 1.0,
                         local[frames] / peaks_safe[:, None])  # (n, N)
    unvoiced = 2.0 - intensity / (silence[:, None] / (1.0 + vt))
    unvoiced = vt + np.maximum(0.0, unvoiced)
    delta = np.where(voiced[frames], d_voiced[frames], unvoiced[:, :, None])  # (n, N, C)
    ok = valid[frames]
    delta = np.where(ok, delta, -np.inf)
    n, n_frames = frames.shape
    psi = np.zeros((n_frames, n, f.shape[1]), dtype=np.int64)
    cur = delta[:, 0]  # (n, C)
    for i in range(1, n_frames):
        # value = prevDelta - transitionCost + curDelta; the first maximum wins
        value = (cur[:, None, :] - cost[frames[:, i - 1]]) + delta[:, i, :, None]
        psi[i] = np.argmax(value, axis=2)
        cur = np.where(ok[:, i], value.max(axis=2), -np.inf)
    place = np.argmax(cur, axis=1)  # (n,)
    segs = np.arange(n)
    chosen = np.empty((n, n_frames), dtype=np.int64)
    for i in range(n_frames - 1, -1, -1):
        chosen[:, i] = place
        place = psi[i][segs, place]
    out = f[frames, chosen]  # (n, N)
    out = np.where(live[:, None], out, 0.0)
    return out[:, plan.pitch_idx].ravel()


@functools.lru_cache(maxsize=64)
def _plan_for(sample_rate: float, config: ProsodyConfig) -> _Plan:
    """The (immutable, shared) segment layout of a sample rate and config."""
    return _Plan(sample_rate, config)


class _Segments:
    """Runs Praat on segments and keeps the frame track as cumulative sums (batch and stream).

    The per-frame quantities are computed segment by segment with identical code, and the
    cumulative sums are sequential (``np.cumsum`` continues the running total), so feeding the
    same segments in any grouping gives bit-identical sums. Column ``c`` of :attr:`sums` holds
    the totals over the analysis frames ``[0, base + c)``.
    """

    # rows of the sums: the paper's, then the rich bank's (see the module notes)
    COUNT, VOICED, PITCH, PITCH2, INT, INT2 = range(6)
    V_INT, V_INT2, LOGP, LOGP2, V_TAU, V_TAU2, LOGP_TAU, GAP_ENDS = range(6, 14)
    N_SUMS = 6  # frames, voiced, pitch, pitch^2, intensity, intensity^2
    N_SUMS_RICH = 14  # ... v*I, v*I^2, s, s^2, v*tau, v*tau^2, s*tau, long-gap ends

    def __init__(self, plan: _Plan, keep_raw: bool = False):
        self.plan = plan
        self.k = 0  # segments analysed
        self.base = 0  # frame index of sums[:, 0]
        rows = self.N_SUMS_RICH + 2 * len(plan.rise_z) if plan.rich else self.N_SUMS
        self._buf = np.zeros((rows, 1 + 64 * plan.m))  # cumulative sums, then free columns
        self._n = 1  # used columns of _buf: a leading zero column, then one per frame
        self.median = _RunningMedian()
        self.medians = [math.nan]  # log2 median (shifted) after segment k; index 0 = none
        self.median_base = 0  # segment index of medians[0]
        self.keep_raw = keep_raw
        self.peak_memory = max(1, int(round(_PEAK_MEMORY_S / plan.hop_time)))
        self.peaks: deque[float] = deque(maxlen=self.peak_memory)  # of the recent segments
        self.raw_pitch: list[np.ndarray] = []
        self.raw_intensity: list[np.ndarray] = []
        self._last: tuple[int, np.ndarray] | None = None  # last window end and its row (1, D)
        self.need: np.ndarray | None = None  # see need_columns
        self._rise_sums = True  # keep the loudness rises' sums (see need_columns)
        self._skipped: np.ndarray | None = None  # columns of the groups not computed

    def need_columns(self, need: np.ndarray | None) -> None:
        """Compute only the groups of statistics columns that hold a column of ``need`` (bool
        per column of :meth:`stats`; None: all), before the first segment. The others are
        NaN; a column computed has the value it has when every column is (a live session
        whose client asks for no raw features computes only what its model reads). The
        loudness rises' sums are kept only when a rise column is needed."""
        if self.k:
            raise AudioError("internal: the columns to compute are set before any audio")
        self.need = None if need is None else np.asarray(need, dtype=bool).copy()
        self._skipped = None
        nr = len(self.plan.rise_z) if self.plan.rich else 0
        if self.need is not None and nr:
            names = feature_names(self.plan.config)
            first = names.index(rise_names(self.plan.config)[0])
            self._rise_sums = bool(self.need[first:first + nr].any())

    @property
    def sums(self) -> np.ndarray:
        """The cumulative sums kept, ``(rows, frames kept + 1)`` (a view)."""
        return self._buf[:, :self._n]

    def analyse(self, segment: np.ndarray) -> None:
        """Analyse the next segment from its input samples (length ``plan.input_range``)."""
        self.analyse_run(segment, 1)

    def analyse_run(self, x: np.ndarray, n: int) -> None:
        """Analyse the next ``n`` segments from their joint input samples.

        ``x`` is the input from the start of segment ``k + 1`` to the end of segment ``k + n``
        (``plan.input_range``; ``(n - 1) * hop * q`` samples more than one segment). Each
        segment is still given to Praat's pitch tracker alone (its path finder looks at the
        whole sound it is given), but the parts whose values do not depend on the segment are
        done once for the run: the decimation, Praat's intensity (local to each frame: the
        run's frames at the same sample positions hold the same values, see
        :attr:`_Plan.run_intensity`) and the per-frame bookkeeping. The values are bit for bit
        those of ``n`` calls on one segment each.
        """
        plan, cfg = self.plan, self.plan.config
        import parselmouth

        if plan.q > 1:
            from scipy.signal import upfirdn

            nh = len(plan.h)
            pad = (-(nh - 1)) % plan.q
            y = upfirdn(plan.h, np.concatenate([np.zeros(pad), x]), 1, plan.q)
            first = (nh - 1 + pad) // plan.q
            x = y[first:first + (n - 1) * plan.hop + plan.length]
        m, hop, length = plan.m, plan.hop, plan.length
        f0 = np.empty(n * m)
        db = np.empty(n * m)
        run_intensity = n > 1 and plan.run_intensity
        if run_intensity:
            inten = parselmouth.Sound(x, sampling_frequency=plan.rate).to_intensity(
                minimum_pitch=cfg.pitch_floor_hz, time_step=plan.dt)
            j = plan.run_intensity_frames(np.asarray(inten.xs()), n)
            if j is None:  # pragma: no cover - the plan checked the grid; a safety net
                run_intensity = False
            else:
                db[:] = np.asarray(inten.values)[0, j]
        silence = np.empty(n)
        for i in range(n):
            s = x[i * hop:i * hop + length]
            # Praat judges silence relative to the peak of the sound it is given; make that
            # the loudest audio of the last _PEAK_MEMORY_S seconds instead of this segment's
            # own peak, or a segment of faint noise would be "voiced" (causal, so batch and
            # stream agree).
            peak = float(np.max(np.abs(s - np.mean(s))))
            self.peaks.append(peak)  # the oldest falls out (maxlen)
            loudest = max(self.peaks)
            silence[i] = _SILENCE_THRESHOLD * (loudest / peak) if peak > 0 \
                else _SILENCE_THRESHOLD
        shared = None
        if n > 1 and plan.pitch_run(n) is not None and plan.shared_pitch_ok():
            shared = _shared_pitch(plan, x, n, silence)
        if shared is not None:
            f0[:] = shared
        for i in range(n):
            if shared is not None and run_intensity:
                break
            s = x[i * hop:i * hop + length]
            snd = parselmouth.Sound(s, sampling_frequency=plan.rate)
            if shared is None:
                pitch = snd.to_pitch_ac(time_step=plan.dt, pitch_floor=cfg.pitch_floor_hz,
                                        pitch_ceiling=cfg.pitch_ceiling_hz,
                                        silence_threshold=silence[i])
                f0[i * m:(i + 1) * m] = pitch.selected_array["frequency"][plan.pitch_idx]
            if not run_intensity:
                inten = snd.to_intensity(minimum_pitch=cfg.pitch_floor_hz, time_step=plan.dt)
                db[i * m:(i + 1) * m] = np.asarray(inten.values)[0, plan.intensity_idx]
        db = np.maximum(np.nan_to_num(db, nan=cfg.intensity_floor_db), cfg.intensity_floor_db)
        voiced = np.isfinite(f0) & (f0 > 0)
        f0 = np.where(voiced, f0, 0.0)
        if cfg.semitones or plan.rich:
            logp = np.zeros_like(f0)  # log2 F0 - log2 centre on voiced frames, else 0
            logp[voiced] = np.log2(f0[voiced]) - plan.log_centre
        if cfg.semitones:
            p = logp
            medians = []
            for i in range(n):  # the running median after each segment
                core = p[i * m:(i + 1) * m][voiced[i * m:(i + 1) * m]]
                for v in core.tolist():
                    self.median.push(v)
                medians.append(self.median.value())
        else:
            p = np.where(voiced, f0 - plan.centre_hz, 0.0)
        di = db - _INTENSITY_CENTRE_DB
        vf = voiced.astype(np.float64)
        rows = [np.ones_like(p), vf, p, p * p, di, di * di]
        if plan.rich:
            j = self.k * m + np.arange(n * m)  # absolute frame indices of the cores
            tau = (j % plan.epoch).astype(np.float64)
            vt = vf * tau
            rows += [vf * di, vf * di * di, logp, logp * logp, vt, vt * tau, logp * tau]
        r, c, width = len(rows), self._n, n * m
        self._reserve(width)
        buf = self._buf
        new = buf[:r, c - 1:c + width]  # the last total, then the new frames' quantities
        for row, values in zip(new, rows, strict=True):
            row[1:] = values
        np.cumsum(new, axis=1, out=new)  # sequential: the same sums in any grouping
        if plan.rich:
            # frame j ends a long gap when it and the gap_frames - 1 before it are unvoiced
            # (frames before 0 count as unvoiced): voiced count over [j + 1 - g, j + 1) is 0
            back = np.maximum(j + 1 - plan.gap_frames, 0) - self.base
            ends = buf[self.VOICED, c:c + width] == buf[self.VOICED, back]
            g = buf[self.GAP_ENDS, c - 1:c + width]
            g[1:] = ends
            np.cumsum(g, out=g)
            if plan.rise_z and self._rise_sums:
                self._rises(j, c, width)
        self._n += width
        self.k += n
        self.medians.extend(medians if cfg.semitones else [math.nan] * n)
        if self.keep_raw:
            self.raw_pitch.append(np.where(voiced, f0, np.nan))
            self.raw_intensity.append(db)

    def _rises(self, j: np.ndarray, c: int, width: int) -> None:
        """The ``loud_rise_*`` rows of new frames ``j`` (columns ``c .. c + width`` of the
        buffer, the other rows' sums already in place): per ``z``, a count of loud frames
        (voiced, intensity at least ``z`` standard deviations, never taken as less than
        :data:`_RISE_MIN_SD_DB`, above the mean of the voiced frames of the last
        ``lookback_s`` up to and including the frame) and a count of
        rises (frames where the loud share of the last ``rise_hold_s`` first reaches
        :data:`_RISE_SHARE`). Everything is an exact count of a comparison of the
        cumulative sums, so any grouping of segments gives the same rows."""
        plan, buf = self.plan, self._buf
        back = np.maximum(j + 1 - plan.lookback_frames, 0) - self.base
        rows = [self.VOICED, self.V_INT, self.V_INT2]
        d = buf[rows, c:c + width] - buf[np.asarray(rows)[:, None], back[None, :]]
        nv, si, si2 = d
        has = nv > 1
        nvs = np.where(has, nv, 1.0)
        mean = si / nvs
        sd = np.maximum(np.sqrt(np.maximum(si2 / nvs - mean * mean, 0.0)), _RISE_MIN_SD_DB)
        voiced = buf[self.VOICED, c:c + width] > buf[self.VOICED, c - 1:c + width - 1]
        vi = buf[self.V_INT, c:c + width] - buf[self.V_INT, c - 1:c + width - 1]  # v * I
        n = plan.rise_frames
        need = _RISE_SHARE * n
        for i, z in enumerate(plan.rise_z):
            lr, rr = self.N_SUMS_RICH + 2 * i, self.N_SUMS_RICH + 2 * i + 1
            loud = buf[lr, c - 1:c + width]
            loud[1:] = voiced & has & (vi >= mean + z * sd)
            np.cumsum(loud, out=loud)
            # the loud share over the n frames ending at j, and ending at j - 1
            now = buf[lr, c:c + width] - buf[lr, np.maximum(j + 1 - n, 0) - self.base]
            was = buf[lr, c - 1:c + width - 1] - buf[lr, np.maximum(j - n, 0) - self.base]
            r = buf[rr, c - 1:c + width]
            r[1:] = (now >= need) & (was < need)
            np.cumsum(r, out=r)

    def _reserve(self, extra: int) -> None:
        """Room for ``extra`` more columns (the buffer grows geometrically)."""
        if self._n + extra > self._buf.shape[1]:
            grown = np.zeros((self._buf.shape[0], max(2 * self._buf.shape[1], self._n + extra)))
            grown[:, :self._n] = self._buf[:, :self._n]
            self._buf = grown

    def trim(self, k_min: int) -> None:
        """Forget what no window ending after ``k_min`` or more segments can reach.

        Keeps the memory of a long-running stream bounded; does not change any value.
        """
        first = max(0, k_min * self.plan.m - self.plan.max_window_frames)  # lowest frame used
        extra = first - self.base
        if extra > max(256, self._n // 2):
            keep = self._n - extra
            self._buf[:, :keep] = self._buf[:, extra:self._n]
            self._n = keep
            self.base += extra
        drop = k_min - self.median_base
        if drop > max(64, len(self.medians) // 2):
            self.medians = self.medians[drop:]
            self.median_base += drop

    # ---------------------------------------------------------------- statistics
    def stats(self, k_frames: np.ndarray, times_s: np.ndarray | None = None) -> np.ndarray:
        """Feature rows ``(T, D)`` for windows ending after ``k_frames[i]`` segments, columns
        in the order of :func:`feature_names` (``k_frames`` non-decreasing); ``times_s`` are
        the frames' times (for the rich bank's ``pause_now_s``)."""
        k = np.asarray(k_frames, dtype=np.int64)
        rows = self._stats(k)
        skipped = self._skipped
        if self.plan.rich and len(k):
            if times_s is None:
                raise AudioError("internal: the rich bank needs the frames' times")
            na = len(AFTER_PAUSE_NAMES) if self.plan.after_pause else 0
            ev = len(rows[0]) - len(EVENT_NAMES) - na
            pause = rows[:, ev + EVENT_NAMES.index("pause_s")]
            age = np.asarray(times_s, dtype=float) - k * self.plan.hop_time
            look = self.plan.config.lookback_s
            rows[:, ev + EVENT_NAMES.index("pause_now_s")] = np.where(
                pause > 0, np.minimum(pause + age, look), 0.0)
            nr = len(self.plan.rise_z)
            # the times since a rise and since the last pause as of the frame's own time
            grow = list(range(ev - nr, ev)) + ([ev + len(EVENT_NAMES)] if na else [])
            if grow:
                since = rows[:, grow]
                rows[:, grow] = np.where(since < look, np.minimum(since + age[:, None], look),
                                         look)
            if skipped is not None:
                rows[:, skipped] = np.nan  # the group was not computed: not a time of 0
        return rows

    def _stats(self, k: np.ndarray) -> np.ndarray:
        if len(k) == 0:
            return np.zeros((0, len(feature_names(self.plan.config))))
        # frames that share a window end share their values: compute once per window end
        new = np.empty(len(k), dtype=bool)
        new[0] = True
        np.not_equal(k[1:], k[:-1], out=new[1:])
        ku = k[new]
        # a stream asks again for the window end of its last frames: reuse that row
        reuse = self._last is not None and ku[0] == self._last[0]
        todo = ku[1:] if reuse else ku
        parts = [self._last[1]] if reuse else []
        if len(todo):
            take = _Take(self.need, len(todo))
            five = len(FEATURE_NAMES)
            cols = [self._window_stats(todo, w) if take(five) else take.nan(five)
                    for w in self.plan.windows]
            if self.plan.rich:
                cols += self._rich_stats(todo, take)
            if self.need is not None and self._skipped is None:
                self._skipped = np.repeat(~np.asarray(take.taken), take.widths)
            parts.append(np.concatenate(cols, axis=1))
        rows = np.concatenate(parts)
        self._last = (int(ku[-1]), rows[-1:].copy())
        return rows[np.cumsum(new) - 1]

    def _at(self, row: int | list[int], j: np.ndarray) -> np.ndarray:
        """Cumulative sums of one row ``(K,)`` or of a list of rows ``(R, K)`` at absolute frame
        indices ``j`` (totals over frames ``[0, j)``)."""
        if isinstance(row, list):
            return self.sums[np.asarray(row)[:, None], (j - self.base)[None, :]]
        return self.sums[row, j - self.base]

    def _window_stats(self, k: np.ndarray, window_frames: int) -> np.ndarray:
        """The five statistics over ``window_frames`` analysis frames."""
        plan, cfg = self.plan, self.plan.config
        j1 = k * plan.m
        n = np.minimum(j1, window_frames)
        j0 = j1 - n
        s1 = self.sums[:self.N_SUMS, j1 - self.base]
        s0 = self.sums[:self.N_SUMS, j0 - self.base]
        d = s1 - s0
        cnt, nv, sp, sp2, si, si2 = d
        out = np.empty((len(k), len(FEATURE_NAMES)))
        has = cnt > 0
        cnt_safe = np.where(has, cnt, 1.0)
        mi = si / cnt_safe
        out[:, 2] = np.where(has, _INTENSITY_CENTRE_DB + mi, cfg.intensity_floor_db)
        out[:, 3] = np.where(has, np.maximum(si2 / cnt_safe - mi * mi, 0.0), 0.0)
        out[:, 4] = np.where(has, nv / cnt_safe, 0.0)
        out[:, 0], out[:, 1] = self._pitch_stats(k, nv, sp, sp2)
        return out

    def _pitch_stats(self, k: np.ndarray, nv: np.ndarray, sp: np.ndarray, sp2: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Pitch mean and variance from voiced count and pitch sums (no-pitch values where
        ``nv == 0``), in the config's unit, at window ends ``k``."""
        plan, cfg = self.plan, self.plan.config
        voiced = nv > 0
        nv_safe = np.where(voiced, nv, 1.0)
        mp = sp / nv_safe
        vp = np.maximum(sp2 / nv_safe - mp * mp, 0.0)
        if cfg.semitones:
            if cfg.pitch_reference_hz is not None:
                ref = np.full(len(k), math.log2(cfg.pitch_reference_hz) - plan.log_centre)
            else:
                ref = self._medians_at(k)
            mean = 12.0 * (mp - np.where(voiced, ref, 0.0))
            var = 144.0 * vp
        else:
            mean = plan.centre_hz + mp
            var = vp
        return np.where(voiced, mean, no_pitch_value(cfg)), np.where(voiced, var, 0.0)

    def _voiced_stats(self, j0: np.ndarray, j1: np.ndarray) -> tuple[np.ndarray, ...]:
        """Speaking-only sums over frames ``[j0, j1)``: voiced count, and the sums of pitch,
        pitch^2, intensity, intensity^2, log pitch and log pitch^2 over the voiced frames."""
        rows = [self.VOICED, self.PITCH, self.PITCH2, self.V_INT, self.V_INT2, self.LOGP,
                self.LOGP2]
        d = self._at(rows, j1) - self._at(rows, j0)
        return tuple(d)

    def _slope(self, j0: np.ndarray, j1: np.ndarray, window_frames: int) -> np.ndarray:
        """Least-squares slope (semitones per second) of log pitch against time over the voiced
        frames of ``[j0, j1)`` (``j1 - j0 <= window_frames < epoch``); 0 with fewer than
        ``max(3, window_frames / 4)`` voiced frames.

        Times are ``tau = j mod E`` from the window's first epoch ``o = E * (j0 // E)``: frames
        from the next epoch start ``r`` on have ``tau + E``, which shifts their moments
        exactly (all time moments are integers well below 2^53).
        """
        plan = self.plan
        e = float(plan.epoch)
        r = np.minimum((j0 // plan.epoch + 1) * plan.epoch, j1)
        rows = [self.VOICED, self.V_TAU, self.V_TAU2, self.LOGP, self.LOGP_TAU]
        s1 = self._at(rows, j1)
        d = s1 - self._at(rows, j0)
        late = s1 - self._at(rows, r)  # the part past the wrap (empty when r == j1)
        a = d[0]
        b = d[1] + e * late[0]
        c = d[2] + 2.0 * e * late[1] + e * e * late[0]
        sy = d[3]
        ty = d[4] + e * late[3]
        den = a * c - b * b
        ok = (a >= max(3.0, window_frames / 4.0)) & (den > 0)
        slope = (a * ty - b * sy) / np.where(ok, den, 1.0)  # log2 units per frame
        return np.where(ok, slope * (12.0 / plan.dt), 0.0)

    def _rich_stats(self, k: np.ndarray, take: _Take) -> list[np.ndarray]:
        """The rich bank's columns (after the paper's), each ``(K, c)``, at window ends ``k``;
        a group of columns that ``take`` does not want is NaN (``take.nan``)."""
        plan, cfg = self.plan, self.plan.config
        floor = cfg.intensity_floor_db
        j1 = k * plan.m
        five = len(FEATURE_NAMES)
        cols = [self._window_stats(k, w) if take(five) else take.nan(five)
                for w in plan.extra_windows]

        def voiced_window(n: int) -> np.ndarray:  # intensity_voiced_mean, _var, pitch_range
            nv, _, _, si, si2, sl, sl2 = self._voiced_stats(j1 - np.minimum(j1, n), j1)
            has = nv > 0
            nv_safe = np.where(has, nv, 1.0)
            mi = si / nv_safe
            ml = sl / nv_safe
            return np.stack([np.where(has, _INTENSITY_CENTRE_DB + mi, floor),
                             np.where(has, np.maximum(si2 / nv_safe - mi * mi, 0.0), 0.0),
                             np.where(has, 24.0 * np.sqrt(np.maximum(sl2 / nv_safe - ml * ml,
                                                                     0.0)), 0.0)], axis=1)

        cols += [voiced_window(n) if take(3) else take.nan(3)
                 for n in (plan.window_frames, *plan.extra_windows)]
        # look-back: never before lo; searches run over the kept sums (trim keeps lo and more)
        lo = np.maximum(j1 - plan.lookback_frames, 0)
        cv = self.sums[self.VOICED]
        c1 = self._at(self.VOICED, j1)
        c_lo = self._at(self.VOICED, lo)
        for n in plan.speech_frames:  # the last n voiced frames, at most back to lo
            if not take(3):
                cols.append(take.nan(3))
                continue
            j0 = np.maximum(np.searchsorted(cv, c1 - n, side="left") + self.base, lo)
            nv, sp, sp2, si, _, _, _ = self._voiced_stats(j0, j1)
            mean, var = self._pitch_stats(k, nv, sp, sp2)
            has = nv > 0
            mi = si / np.where(has, nv, 1.0)
            cols.append(np.stack([mean, var, np.where(has, _INTENSITY_CENTRE_DB + mi, floor)],
                                 axis=1))
        for n in plan.slope_frames:
            cols.append(self._slope(j1 - np.minimum(j1, n), j1, n)[:, None] if take(1)
                        else take.nan(1))
        n_loud = len(plan.loud_frames)
        if n_loud and take(n_loud):  # brief loudness against the speaker's level
            at1 = self._at([self.VOICED, self.V_INT], j1)
            nl, il = at1 - self._at([self.VOICED, self.V_INT], lo)
            level = np.where(nl > 0, il / np.where(nl > 0, nl, 1.0), floor - _INTENSITY_CENTRE_DB)
            for n in plan.loud_frames:
                j0 = np.maximum(j1 - np.minimum(j1, n), lo)
                nv, iv = at1 - self._at([self.VOICED, self.V_INT], j0)
                now = np.where(nv > 0, iv / np.where(nv > 0, nv, 1.0),
                               floor - _INTENSITY_CENTRE_DB)
                cols.append((now - level)[:, None])
        elif n_loud:
            cols.append(take.nan(n_loud))
        # events: the last voiced frame is jv - 1, the start of its run js
        spoke = c1 > c_lo
        for i in range(len(plan.rise_z)):  # time since the last rise (lookback_s if none)
            if not take(1):
                cols.append(take.nan(1))
                continue
            rr = self.N_SUMS_RICH + 2 * i + 1
            r1 = self._at(rr, j1)
            rose = r1 > self._at(rr, lo)
            jr = np.searchsorted(self.sums[rr], r1, side="left") + self.base - 1
            cols.append(np.where(rose, (j1 - jr) * plan.dt, cfg.lookback_s)[:, None])
        n_ev = len(EVENT_NAMES) + (len(AFTER_PAUSE_NAMES) if plan.after_pause else 0)
        if not take(n_ev):  # the events and the after-pause columns share their searches
            cols.append(take.nan(n_ev))
            return cols
        jv = np.maximum(np.searchsorted(cv, c1, side="left") + self.base, lo)
        last = np.maximum(jv - 1, lo)  # the last voiced frame (lo when there is none)
        gaps = self._at(self.GAP_ENDS, last)
        js = np.maximum(np.searchsorted(self.sums[self.GAP_ENDS], gaps, side="left")
                        + self.base, lo)
        jf = np.maximum(jv - plan.final_frames, js)  # the final-slope window, within the run
        final = np.where(spoke, self._slope(jf, jv, plan.final_frames), 0.0)
        pause = np.where(spoke, j1 - jv, plan.lookback_frames) * plan.dt
        run = np.where(spoke, jv - js, 0) * plan.dt
        nr, nb = plan.drop_frames
        r0 = j1 - np.minimum(j1, nr)
        b0 = r0 - np.minimum(r0, nb)
        rows = [self.COUNT, self.INT]
        at_r0 = self._at(rows, r0)
        recent = self._at(rows, j1) - at_r0
        before = at_r0 - self._at(rows, b0)
        both = (recent[0] > 0) & (before[0] > 0)
        drop = np.where(both, before[1] / np.where(both, before[0], 1.0)
                        - recent[1] / np.where(both, recent[0], 1.0), 0.0)
        cols.append(np.stack([final, pause, run, drop, np.zeros_like(drop)], axis=1))
        if plan.after_pause:
            # in a pause (run_gap_s of unvoiced frames so far: a shorter gap is still the
            # run): that pause; else the last such gap before this run (its first unvoiced
            # frame jp, one past the last voiced frame of the run before it)
            c_js = self._at(self.VOICED, js)
            jp = np.maximum(np.searchsorted(cv, c_js, side="left") + self.base, lo)
            before = c_js > c_lo  # a run ended at that gap within the look-back
            g2 = self._at(self.GAP_ENDS, np.maximum(jp - 1, lo))
            js2 = np.maximum(np.searchsorted(self.sums[self.GAP_ENDS], g2, side="left")
                             + self.base, lo)
            jf2 = np.maximum(jp - plan.final_frames, js2)
            slope2 = np.where(before, self._slope(jf2, jp, plan.final_frames), 0.0)
            paused = spoke & (j1 - jv >= plan.gap_frames)
            since = np.where(paused, j1 - jv, np.where(spoke & before, j1 - jp,
                                                       plan.lookback_frames)) * plan.dt
            cols.append(np.stack([np.minimum(since, cfg.lookback_s),
                                  np.where(paused, final, slope2)], axis=1))
        return cols

    def _medians_at(self, k: np.ndarray) -> np.ndarray:
        return np.asarray(self.medians, dtype=np.float64)[k - self.median_base]


class _Take:
    """Walks the statistics columns group by group for :meth:`_Segments.stats`: ``take(w)``
    says whether any of the next ``w`` columns is needed (all are when ``need`` is None) and
    moves past them; ``nan(w)`` is the block that stands for a group not computed."""

    def __init__(self, need: np.ndarray | None, n_rows: int):
        self.need, self.n_rows, self.at = need, n_rows, 0
        self.widths: list[int] = []  # the groups walked, and whether each was taken
        self.taken: list[bool] = []

    def __call__(self, width: int) -> bool:
        a = self.at
        self.at += width
        ok = self.need is None or bool(self.need[a:a + width].any())
        self.widths.append(width)
        self.taken.append(ok)
        return ok

    def nan(self, width: int) -> np.ndarray:
        return np.full((self.n_rows, width), np.nan)


class _RunningMedian:
    """Median of a growing sequence (two heaps); the same pushes give the same value."""

    def __init__(self) -> None:
        self.low: list[float] = []  # max-heap (negated)
        self.high: list[float] = []  # min-heap

    def push(self, v: float) -> None:
        if not self.low or v <= -self.low[0]:
            heapq.heappush(self.low, -v)
        else:
            heapq.heappush(self.high, v)
        if len(self.low) > len(self.high) + 1:
            heapq.heappush(self.high, -heapq.heappop(self.low))
        elif len(self.high) > len(self.low):
            heapq.heappush(self.low, -heapq.heappop(self.high))

    def value(self) -> float:
        if not self.low:
            return math.nan
        if len(self.low) > len(self.high):
            return -self.low[0]
        return 0.5 * (-self.low[0] + self.high[0])


def _segment_input(samples: np.ndarray, start: int, stop: int) -> np.ndarray:
    """``samples[start:stop]`` with zeros where the range leaves the signal."""
    n = len(samples)
    lo, hi = max(start, 0), min(stop, n)
    if lo == start and hi == stop:
        return samples[start:stop]
    out = np.zeros(stop - start)
    if hi > lo:
        out[lo - start:hi - start] = samples[lo:hi]
    return out


def _check_fps(fps: float) -> float:
    try:
        f = float(fps)
    except (TypeError, ValueError):
        raise AudioError(f"fps must be a number, got {fps!r}") from None
    if not math.isfinite(f) or f <= 0:
        raise AudioError(f"fps must be positive, got {fps!r}")
    return f


def extract_features(audio: Audio, fps: float, config: ProsodyConfig | None = None
                     ) -> FeatureTrack:
    """Windowed prosody statistics at every motion frame.

    Parameters
    ----------
    audio : Audio
        At least ``config.window_s`` long.
    fps : float
        Frame rate of the result (any positive float, e.g. 1 / 0.041667).
    config : ProsodyConfig or None
        Defaults to ``ProsodyConfig()``.

    Returns
    -------
    FeatureTrack
        ``values (T, 5)`` with :data:`FEATURE_NAMES`, ``T = n_frames_for(N, sr, fps)``, frame
        ``i`` at ``i / fps`` summarising the causal window described in the module notes.
        Units: Hz and Hz^2 (semitones and semitones^2 with ``semitones``), dB and dB^2, share.

    Raises
    ------
    AudioError
        The audio is shorter than the window.
    """
    return _run(audio, fps, config or ProsodyConfig(), raw=False)[0]


def prosody_frames(audio: Audio, fps: float, config: ProsodyConfig | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Raw Praat pitch and intensity sampled at every motion frame (for display and export).

    The analysis frame centred nearest to each frame time ``i / fps`` is taken from the same
    segment analysis as :func:`extract_features` (the end of the file is zero-padded to complete
    the last segment). These are not windowed statistics and not causal: they sit on the
    audio's own time axis. Any length of audio is accepted.

    Returns
    -------
    pitch_hz : ndarray, shape (T,)
        F0 in Hz, NaN where unvoiced (also with ``config.semitones``).
    intensity_db : ndarray, shape (T,)
        Intensity in dB, clamped below at ``config.intensity_floor_db``.
    """
    config = replace(config or ProsodyConfig(), semitones=False)
    _, pitch, inten = _run(audio, fps, config, raw=True, check_length=False)
    return pitch, inten


def features_and_frames(audio: Audio, fps: float, config: ProsodyConfig | None = None
                        ) -> tuple[FeatureTrack, np.ndarray, np.ndarray]:
    """:func:`extract_features` and :func:`prosody_frames` from one analysis (half the cost)."""
    return _run(audio, fps, config or ProsodyConfig(), raw=True)


def _run(audio: Audio, fps: float, config: ProsodyConfig, raw: bool, check_length: bool = True
         ) -> tuple[FeatureTrack, np.ndarray | None, np.ndarray | None]:
    fps = _check_fps(fps)
    if check_length and audio.duration_s + 1e-9 < config.window_s:
        where = f"{audio.path}: " if audio.path else ""
        raise AudioError(f"{where}the audio lasts {audio.duration_s:.3f} s, shorter than the "
                         f"{config.window_s:g} s feature window; use a longer recording or a "
                         "shorter window")
    plan = _plan_for(float(audio.sample_rate), config)
    seg = _Segments(plan, keep_raw=raw)
    n = audio.n_samples
    k_stats = plan.complete_segments(n)
    k_max = k_stats
    if raw:  # zero-padded segments up to the end of the file, for the raw values only
        k_max = max(k_stats, int(math.ceil(audio.duration_s / plan.hop_time + 1e-9)) + 1)
    for k in range(1, k_max + 1, _RUN_SEGMENTS):
        n_run = min(_RUN_SEGMENTS, k_max + 1 - k)
        seg.analyse_run(_segment_input(audio.samples, plan.input_range(k)[0],
                                       plan.input_range(k + n_run - 1)[1]), n_run)
    t = n_frames_for(n, audio.sample_rate, fps)
    kf = plan.complete_segments(samples_at_frames(np.arange(t), fps, audio.sample_rate))
    values = seg.stats(kf, np.arange(t) / fps)
    if config.bank == "rich":
        values = np.concatenate([values, integrator_for(config, fps).push(values)], axis=1)
    track = FeatureTrack(values, feature_names(config), fps, 0.0)
    if not raw:
        return track, None, None
    pitch = np.concatenate(seg.raw_pitch)
    inten = np.concatenate(seg.raw_intensity)
    j = np.rint((np.arange(t) / fps - plan.first_centre) / plan.dt).astype(np.int64)
    j = np.clip(j, 0, len(pitch) - 1)
    return track, pitch[j], inten[j]


def describe_latency(sample_rate: float, config: ProsodyConfig | None = None) -> dict:
    """Timing of the analysis for a sample rate.

    Returns
    -------
    dict
        ``hop_s``, ``lookahead_s``, ``latency_min_s``, ``latency_max_s`` (seconds; the same
        for every column of either bank: all are computed at the same window end),
        ``frame_step_s`` (analysis frame spacing), ``window_frames`` (of the main window),
        ``decimation``, ``analysis_rate_hz``, ``bank``, ``n_features`` (columns), and
        ``memory_s``: the audio history the statistics reach back to (what a stream keeps of
        its analysis frames, at least).
    """
    config = config or ProsodyConfig()
    plan = _plan_for(float(sample_rate), config)
    return {"hop_s": plan.hop_time, "lookahead_s": plan.lookahead_s,
            "latency_min_s": plan.lookahead_s, "latency_max_s": plan.lookahead_s + plan.hop_time,
            "frame_step_s": plan.dt, "window_frames": plan.window_frames,
            "decimation": plan.q, "analysis_rate_hz": plan.rate, "bank": config.bank,
            "n_features": len(feature_names(config)),
            "memory_s": plan.max_window_frames * plan.dt}
