"""Learning: motion codes (PCA + k-means), MI-optimal quantization of the voice features and
feature selection, information measures (and the value function, in ``kinesics.learn.value``).
"""

from kinesics._lazy import lazy_exports

#: Public name -> the module it lives in (imported on first use).
_EXPORTS = {
    "MotionCodes": "kinesics.learn.codes",
    "heading": "kinesics.learn.codes",
    "motion_features": "kinesics.learn.codes",
    "conditional_entropy": "kinesics.learn.mi",
    "contingency": "kinesics.learn.mi",
    "entropy": "kinesics.learn.mi",
    "joint_labels": "kinesics.learn.mi",
    "mutual_information": "kinesics.learn.mi",
    "MIQuantizer": "kinesics.learn.quantize",
    "best_threshold": "kinesics.learn.quantize",
    "best_thresholds": "kinesics.learn.quantize",
    "levels_of": "kinesics.learn.quantize",
}

__all__ = [
    "MIQuantizer",
    "MotionCodes",
    "best_threshold",
    "best_thresholds",
    "conditional_entropy",
    "contingency",
    "entropy",
    "heading",
    "joint_labels",
    "levels_of",
    "motion_features",
    "mutual_information",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
