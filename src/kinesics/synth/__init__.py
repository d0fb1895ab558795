"""kinesics.synth: synthetic speech and scripted listeners (captures with a known answer).

- :mod:`kinesics.synth.speech` -- a source-filter speech synthesiser with commanded prosody and
  styles for the paper's scenarios (:func:`synthesize`, :func:`synthesize_script`).
- :mod:`kinesics.synth.rules` -- causal response rules turning voice features into a
  :class:`~kinesics.synth.figure.BehaviourSchedule` (:class:`ResponseRule`).
- :mod:`kinesics.synth.scripted` -- capture folders whose correct response is known
  (:func:`build_capture`, :func:`load_answer`, :func:`builtin_scenario`).
"""

from kinesics._lazy import lazy_exports

#: Public name -> the module it lives in (imported on first use).
_EXPORTS = {
    "FidgetRule": "kinesics.synth.rules",
    "NodRule": "kinesics.synth.rules",
    "PostureRule": "kinesics.synth.rules",
    "ResponseRule": "kinesics.synth.rules",
    "SCENARIOS": "kinesics.synth.scripted",
    "Scenario": "kinesics.synth.scripted",
    "answer_path": "kinesics.synth.scripted",
    "build_capture": "kinesics.synth.scripted",
    "builtin_scenario": "kinesics.synth.scripted",
    "load_answer": "kinesics.synth.scripted",
    "scenario_rule": "kinesics.synth.scripted",
    "STYLES": "kinesics.synth.speech",
    "SpeechSample": "kinesics.synth.speech",
    "SpeechStyle": "kinesics.synth.speech",
    "StyleSegment": "kinesics.synth.speech",
    "synthesize": "kinesics.synth.speech",
    "synthesize_script": "kinesics.synth.speech",
}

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

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
