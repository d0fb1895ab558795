"""kinesics.audio: audio in, Praat prosody per motion frame, and a streaming extractor.

See :mod:`kinesics.audio.prosody` for how the analysis is laid out so that the batch and the
streaming extractors agree exactly and stay causal.
"""

from kinesics._lazy import lazy_exports

#: Public name -> the module it lives in (imported on first use).
_EXPORTS = {
    "FeatureTrack": "kinesics.audio.features",
    "n_frames_for": "kinesics.audio.features",
    "n_samples_for_frames": "kinesics.audio.features",
    "samples_at_frames": "kinesics.audio.features",
    "Audio": "kinesics.audio.io",
    "read_audio": "kinesics.audio.io",
    "FEATURE_NAMES": "kinesics.audio.prosody",
    "ProsodyConfig": "kinesics.audio.prosody",
    "describe_latency": "kinesics.audio.prosody",
    "extract_features": "kinesics.audio.prosody",
    "feature_names": "kinesics.audio.prosody",
    "brief_feature_names": "kinesics.audio.prosody",
    "features_and_frames": "kinesics.audio.prosody",
    "no_pitch_value": "kinesics.audio.prosody",
    "prosody_frames": "kinesics.audio.prosody",
    "StreamingExtractor": "kinesics.audio.stream",
}

__all__ = [
    "FEATURE_NAMES",
    "Audio",
    "FeatureTrack",
    "ProsodyConfig",
    "StreamingExtractor",
    "describe_latency",
    "extract_features",
    "feature_names",
    "brief_feature_names",
    "features_and_frames",
    "n_frames_for",
    "n_samples_for_frames",
    "no_pitch_value",
    "prosody_frames",
    "read_audio",
    "samples_at_frames",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
