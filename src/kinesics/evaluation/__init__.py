"""kinesics.evaluation: how good is a listener? Metrics, cross-validation, reports and the demo.

- :mod:`kinesics.evaluation.metrics` -- pure figures (mutual information with chance, JSD,
  posture share, nod timing, lags, angular-speed distances, jerk, transition pops).
- :mod:`kinesics.evaluation.run` -- :func:`evaluate_capture` (folds over takes) and
  :func:`evaluate_split` (train on one capture, test on another).
- :mod:`kinesics.evaluation.report` -- :func:`write_report` (``report.json`` + ``report.html``
  with embedded plots) and :func:`format_table`.
- :mod:`kinesics.evaluation.demo` -- :func:`run_demo`, the built-in scenarios end to end.
"""

from kinesics._lazy import lazy_exports

#: Public name -> the module it lives in (imported on first use: evaluating, reporting
#: (matplotlib) and the demo each need their own libraries).
_EXPORTS = {
    "FIGURES": "kinesics.evaluation.run",
    "evaluate_capture": "kinesics.evaluation.run",
    "evaluate_split": "kinesics.evaluation.run",
    "fold_takes": "kinesics.evaluation.run",
    "format_table": "kinesics.evaluation.report",
    "write_report": "kinesics.evaluation.report",
    "run_demo": "kinesics.evaluation.demo",
}

__all__ = ["FIGURES", "evaluate_capture", "evaluate_split", "fold_takes", "format_table",
           "run_demo", "write_report"]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
