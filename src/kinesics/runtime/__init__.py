"""kinesics.runtime: playing a trained listener, live or offline, through one seam.

- :class:`RuntimeModel` (``ListenerModel.compile()``): the frozen, shareable part of a model.
- :class:`ListenerSession`: one listening character; audio samples in, pose frames out, no I/O
  and no clock (the Sans-I/O core every driver shares).
- :mod:`kinesics.runtime.choice`: the choice rules (:class:`RatioRule`, :class:`ArgmaxRule`,
  :class:`RandomRule`).
- :class:`PoseEncoder`: poses to BVH channel values chunk by chunk, Euler angles continuous.
"""

from kinesics._lazy import lazy_exports

#: Public name -> the module it lives in (imported on first use).
_EXPORTS = {
    "PoseEncoder": "kinesics.motion.bvh",
    "ArgmaxRule": "kinesics.runtime.choice",
    "ChoiceRule": "kinesics.runtime.choice",
    "RandomRule": "kinesics.runtime.choice",
    "RatioRule": "kinesics.runtime.choice",
    "rule_from_dict": "kinesics.runtime.choice",
    "POLICIES": "kinesics.runtime.model",
    "Policy": "kinesics.runtime.model",
    "RuntimeModel": "kinesics.runtime.model",
    "Decision": "kinesics.runtime.session",
    "Frame": "kinesics.runtime.session",
    "FrameBlock": "kinesics.runtime.session",
    "ListenerSession": "kinesics.runtime.session",
    "SessionState": "kinesics.runtime.session",
}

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
    "rule_from_dict",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
