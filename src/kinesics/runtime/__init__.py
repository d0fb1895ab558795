"""kinesics.runtime: playing a trained listener, live or offline, through one seam.

- :class:`RuntimeModel` (``ListenerModel.compile()``): the frozen, shareable part of a model.
- :class:`ListenerSession`: one listening character; audio samples in, pose frames out, no I/O
  and no clock (the Sans-I/O core every driver shares).
- :mod:`kinesics.runtime.choice`: the choice rules (:class:`RatioRule`, :class:`ArgmaxRule`,
  :class:`RandomRule`).
- :class:`PoseEncoder`: poses to BVH channel values chunk by chunk, Euler angles continuous.
"""

from kinesics.motion.bvh import PoseEncoder
from kinesics.runtime.choice import ArgmaxRule, ChoiceRule, RandomRule, RatioRule, rule_from_dict
from kinesics.runtime.model import POLICIES, Policy, RuntimeModel
from kinesics.runtime.session import (
    Decision,
    Frame,
    FrameBlock,
    ListenerSession,
    SessionState,
    SharedInputs,
    shared_inputs,
)

__all__ = [
    "POLICIES",
    "ArgmaxRule",
    "ChoiceRule",
    "Decision",
    "Frame",
    "FrameBlock",
    "ListenerSession",
    "Policy",
    "PoseEncoder",
    "RandomRule",
    "RatioRule",
    "RuntimeModel",
    "SessionState",
    "SharedInputs",
    "rule_from_dict",
    "shared_inputs",
]
