"""Takes and captures on disk, the sync stimulus, sync-event detection and alignment.

* :mod:`kinesics.capture.take`: capture folders (``NAME.bvh`` + ``NAME.wav`` + optional
  ``capture.toml``), :func:`load_capture`, :func:`save_take`, :func:`write_capture_toml`.
* :mod:`kinesics.capture.countdown`: the stimulus played to the actor (:func:`make_stimulus`).
* :mod:`kinesics.capture.sync`: finding the cue in the audio and the sharp move in the motion,
  fitting offset and clock drift, and cutting an aligned take (:func:`align_take`).
"""

from kinesics._lazy import lazy_exports

#: Public name -> the module it lives in (imported on first use).
_EXPORTS = {
    "cue_waveform": "kinesics.capture.countdown",
    "make_stimulus": "kinesics.capture.countdown",
    "ClockFit": "kinesics.capture.sync",
    "MotionEvent": "kinesics.capture.sync",
    "MotionEventConfig": "kinesics.capture.sync",
    "SyncFit": "kinesics.capture.sync",
    "SyncReport": "kinesics.capture.sync",
    "align_take": "kinesics.capture.sync",
    "detect_audio_cues": "kinesics.capture.sync",
    "detect_motion_events": "kinesics.capture.sync",
    "find_audio_cues": "kinesics.capture.sync",
    "find_motion_events": "kinesics.capture.sync",
    "fit_clock": "kinesics.capture.sync",
    "fit_sync": "kinesics.capture.sync",
    "joint_speed": "kinesics.capture.sync",
    "motion_event_candidates": "kinesics.capture.sync",
    "motion_speed": "kinesics.capture.sync",
    "pair_events": "kinesics.capture.sync",
    "resample_clock": "kinesics.capture.sync",
    "Capture": "kinesics.capture.take",
    "Take": "kinesics.capture.take",
    "audio_on_motion_clock": "kinesics.capture.take",
    "load_capture": "kinesics.capture.take",
    "read_capture_toml": "kinesics.capture.take",
    "save_audio": "kinesics.capture.take",
    "save_take": "kinesics.capture.take",
    "take_features": "kinesics.capture.take",
    "write_capture_toml": "kinesics.capture.take",
}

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

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
