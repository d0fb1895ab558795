"""kinesics.synth: synthetic speech and scripted listeners (captures with a known answer).

- :mod:`kinesics.synth.speech` -- a source-filter speech synthesiser with commanded prosody and
  styles for the paper's scenarios (:func:`synthesize`, :func:`synthesize_script`).
- :mod:`kinesics.synth.rules` -- causal response rules turning voice features into a
  :class:`~kinesics.synth.figure.BehaviourSchedule` (:class:`ResponseRule`).
- :mod:`kinesics.synth.scripted` -- capture folders whose correct response is known
  (:func:`build_capture`, :func:`load_answer`, :func:`builtin_scenario`).
"""

from kinesics.synth.rules import FidgetRule, NodRule, PostureRule, ResponseRule
from kinesics.synth.scripted import (
    SCENARIOS,
    Scenario,
    answer_path,
    build_capture,
    builtin_scenario,
    load_answer,
    scenario_rule,
)
from kinesics.synth.speech import (
    STYLES,
    SpeechSample,
    SpeechStyle,
    StyleSegment,
    synthesize,
    synthesize_script,
)

__all__ = [
    "SCENARIOS",
    "STYLES",
    "FidgetRule",
    "NodRule",
    "PostureRule",
    "ResponseRule",
    "Scenario",
    "SpeechSample",
    "SpeechStyle",
    "StyleSegment",
    "answer_path",
    "build_capture",
    "builtin_scenario",
    "load_answer",
    "scenario_rule",
    "synthesize",
    "synthesize_script",
]
