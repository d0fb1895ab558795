"""kinesics.audio: audio in, Praat prosody per motion frame, and a streaming extractor.

See :mod:`kinesics.audio.prosody` for how the analysis is laid out so that the batch and the
streaming extractors agree exactly and stay causal.
"""

from kinesics.audio.features import (
    FeatureTrack,
    n_frames_for,
    n_samples_for_frames,
    samples_at_frames,
)
from kinesics.audio.io import Audio, read_audio
from kinesics.audio.prosody import (
    FEATURE_NAMES,
    ProsodyConfig,
    describe_latency,
    extract_features,
    feature_names,
    features_and_frames,
    no_pitch_value,
    prosody_frames,
)
from kinesics.audio.stream import StreamingExtractor

__all__ = [
    "FEATURE_NAMES",
    "Audio",
    "FeatureTrack",
    "ProsodyConfig",
    "StreamingExtractor",
    "describe_latency",
    "extract_features",
    "feature_names",
    "features_and_frames",
    "n_frames_for",
    "n_samples_for_frames",
    "no_pitch_value",
    "prosody_frames",
    "read_audio",
    "samples_at_frames",
]
