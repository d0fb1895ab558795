"""kinesics.evaluation: how good is a listener? Metrics, cross-validation, reports and the demo.

- :mod:`kinesics.evaluation.metrics` -- pure figures (mutual information with chance, JSD,
  posture share, nod timing, lags, angular-speed distances, jerk, transition pops).
- :mod:`kinesics.evaluation.run` -- :func:`evaluate_capture` (folds over takes) and
  :func:`evaluate_split` (train on one capture, test on another).
- :mod:`kinesics.evaluation.report` -- :func:`write_report` (``report.json`` + ``report.html``
  with embedded plots) and :func:`format_table`.
- :mod:`kinesics.evaluation.demo` -- :func:`run_demo`, the built-in scenarios end to end.
"""

from kinesics.evaluation.run import FIGURES, evaluate_capture, evaluate_split, fold_takes

__all__ = ["FIGURES", "evaluate_capture", "evaluate_split", "fold_takes", "format_table",
           "run_demo", "write_report"]


def __getattr__(name: str):
    # report (matplotlib) and demo are imported on first use: evaluating needs neither
    if name in ("write_report", "format_table"):
        from kinesics.evaluation import report

        return getattr(report, name)
    if name == "run_demo":
        from kinesics.evaluation.demo import run_demo

        return run_demo
    raise AttributeError(f"module 'kinesics.evaluation' has no attribute {name!r}")
