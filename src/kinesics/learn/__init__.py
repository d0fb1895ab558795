"""Learning: motion codes (PCA + k-means), MI-optimal quantization of the voice features and
feature selection, information measures (and the value function, in ``kinesics.learn.value``).
"""

from kinesics.learn.codes import MotionCodes, heading, motion_features
from kinesics.learn.mi import (
    conditional_entropy,
    contingency,
    entropy,
    joint_labels,
    mutual_information,
)
from kinesics.learn.quantize import MIQuantizer, best_threshold, best_thresholds, levels_of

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
