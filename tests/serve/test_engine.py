"""Refinement in a child process gives the same model as in the server's own process."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.errors import KinesicsError
from kinesics.model import Feedback, ListenerModel
from kinesics.serve.engine import LocalEngine, ProcessEngine, make_engine


def test_process_engine_equals_the_local_one(interest_model, tmp_path):
    _, path = interest_model
    local = LocalEngine(ListenerModel.load(path))
    child = ProcessEngine(path)
    try:
        items = [Feedback(3, 0, "good"), Feedback(10, 1, "very_bad")]
        assert child.refine(items) == local.refine(items)
        assert child.refine([(5, 2, "bad")]) == local.refine([(5, 2, "bad")])
        assert child.undo(2) == local.undo(2)
        for a, b in zip(child.tables(), local.tables(), strict=True):
            assert np.array_equal(a, b)
        child.save(tmp_path / "child.kin")
        m = ListenerModel.load(tmp_path / "child.kin")
        assert [(f.edge, f.label) for f in m.feedback_] == [(3, "good"), (10, "very_bad"),
                                                            (5, "bad")]
        assert m.active_ == [True, False, False]
        with pytest.raises(KinesicsError, match="outside"):
            child.refine([(10**6, 0, "good")])
        child.refine([(1, 0, "good")])  # still serving after an error
    finally:
        child.close()
    assert child.proc.poll() == 0
    with pytest.raises(KinesicsError, match="stopped"):
        child.refine([(1, 0, "good")])


def test_a_missing_model_file_is_reported(tmp_path):
    e = ProcessEngine(tmp_path / "none.kin")
    with pytest.raises(KinesicsError, match="could not load"):
        e.tables()
    e.close()
    with pytest.raises(KinesicsError, match="'thread' or 'process'"):
        make_engine("gpu", None, None)
