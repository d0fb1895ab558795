"""Takes and captures on disk, the sync stimulus, sync-event detection and alignment.

* :mod:`kinesics.capture.take`: capture folders (``NAME.bvh`` + ``NAME.wav`` + optional
  ``capture.toml``), :func:`load_capture`, :func:`save_take`, :func:`write_capture_toml`.
* :mod:`kinesics.capture.countdown`: the stimulus played to the actor (:func:`make_stimulus`).
* :mod:`kinesics.capture.sync`: finding the cue in the audio and the sharp move in the motion,
  fitting offset and clock drift, and cutting an aligned take (:func:`align_take`).
"""

from kinesics.capture.countdown import cue_waveform, make_stimulus
from kinesics.capture.sync import (
    ClockFit,
    MotionEvent,
    MotionEventConfig,
    SyncFit,
    SyncReport,
    align_take,
    detect_audio_cues,
    detect_motion_events,
    find_audio_cues,
    find_motion_events,
    fit_clock,
    fit_sync,
    joint_speed,
    motion_event_candidates,
    motion_speed,
    pair_events,
    resample_clock,
)
from kinesics.capture.take import (
    Capture,
    Take,
    audio_on_motion_clock,
    load_capture,
    read_capture_toml,
    save_audio,
    save_take,
    take_features,
    write_capture_toml,
)

__all__ = [
    "Capture",
    "ClockFit",
    "MotionEvent",
    "MotionEventConfig",
    "SyncFit",
    "SyncReport",
    "Take",
    "align_take",
    "cue_waveform",
    "detect_audio_cues",
    "detect_motion_events",
    "find_audio_cues",
    "find_motion_events",
    "fit_clock",
    "fit_sync",
    "joint_speed",
    "motion_event_candidates",
    "pair_events",
    "load_capture",
    "make_stimulus",
    "motion_speed",
    "read_capture_toml",
    "resample_clock",
    "save_audio",
    "save_take",
    "audio_on_motion_clock",
    "take_features",
    "write_capture_toml",
]
