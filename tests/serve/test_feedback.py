"""Press attribution (the paper's rule), the session history it reads, the feedback log on disk
and its replay by ``kinesics refine --log``."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from kinesics.errors import KinesicsError
from kinesics.model import Feedback
from kinesics.serve.feedback import (
    FeedbackLog,
    Press,
    SessionLog,
    attribute,
    press_record,
    read_feedback_log,
)

RT = SimpleNamespace(fps=10.0)


def _log(edges, combos, history_s=100.0):
    log = SessionLog(10.0, history_s)
    log.record(0, np.array(edges), np.array(combos))
    return log


def test_the_press_rates_the_edge_and_combination_a_reaction_allowance_earlier():
    # frames 0..9: edge 3, then edge 7 from frame 10; combination changes at frame 12
    log = _log([3] * 10 + [7] * 10, [0] * 12 + [2] * 8)
    assert attribute(Press("good", 19, 1.9, 0.5), log, RT) == [Feedback(7, 2, "good")]
    assert attribute(Press("bad", 16, 1.6, 0.5), log, RT) == [Feedback(7, 0, "bad")]
    assert attribute(Press("very_bad", 14, 1.4, 0.5), log, RT) == [Feedback(3, 0, "very_bad")]
    # no allowance: the frame itself
    assert attribute(Press("good", 12, 1.2, 0.0), log, RT) == [Feedback(7, 2, "good")]
    # before the first frame: the first clip
    assert attribute(Press("good", 2, 0.2, 0.5), log, RT) == [Feedback(3, 0, "good")]


def test_nothing_to_rate_before_any_frame():
    assert attribute(Press("good", 0, 0.0), SessionLog(10.0), RT) == []


def test_the_session_log_keeps_only_its_history():
    log = SessionLog(10.0, history_s=1.0)  # 10 frames
    for start in range(0, 30, 3):
        log.record(start, np.full(3, start), np.full(3, start % 4))
    assert log.next_frame == 30 and log.first_frame == 20
    assert log.at(25) == (24, 0) and log.at(29) == (27, 3)
    assert log.at(3) == log.at(20)  # clamped to the oldest kept frame
    with pytest.raises(KinesicsError, match="in order"):
        log.record(31, np.zeros(1), np.zeros(1))
    big = SessionLog(10.0, history_s=0.5)
    big.record(0, np.arange(12), np.zeros(12))  # more than the capacity in one block
    assert big.first_frame == 7 and big.at(11) == (11, 0)


def _write_log(path, entries, model=None):
    log = FeedbackLog(path, model or {"path": "m.kin", "edges": 50, "combinations": 4})
    ids = []
    for e in entries:
        if e[0] == "undo":
            log.write({"type": "undo", "press": ids[e[1]], "session": "s1"})
            continue
        pid = log.next_id()
        ids.append(pid)
        items = [Feedback(*it) for it in e]
        log.write(press_record(pid, Press(items[0].label, 30, 3.0, 0.5, "s1"), items))
    log.close()
    return ids


def test_log_lines_and_replay_without_undone_presses(tmp_path):
    path = tmp_path / "f.jsonl"
    _write_log(path, [[(1, 2, "good")], [(4, 0, "bad"), (5, 0, "bad")], [(9, 3, "very_bad")],
                      ("undo", 1)])
    lines = [json.loads(s) for s in path.read_text().splitlines()]
    assert [x["type"] for x in lines] == ["open", "press", "press", "press", "undo"]
    p = lines[1]
    assert {k: p[k] for k in ("session", "frame", "time_s", "edge", "combination", "label")} \
        == {"session": "s1", "frame": 30, "time_s": 3.0, "edge": 1, "combination": 2,
            "label": "good"}
    assert read_feedback_log(path, edges=50, combinations=4) == [(1, 2, "good"),
                                                                  (9, 3, "very_bad")]
    # a second run appends (never truncates), with its own ids
    _write_log(path, [[(7, 1, "good")]])
    assert read_feedback_log(path)[-1] == (7, 1, "good")
    assert sum(json.loads(s)["type"] == "open" for s in path.read_text().splitlines()) == 2


def test_a_line_cut_by_a_crash_is_skipped_but_damage_elsewhere_is_refused(tmp_path):
    path = tmp_path / "f.jsonl"
    _write_log(path, [[(1, 2, "good")]])
    with open(path, "ab") as fh:
        fh.write(b'{"type":"press","press":"x-9","ite')  # never acknowledged
    assert read_feedback_log(path) == [(1, 2, "good")]
    # the next run starts on a line of its own
    _write_log(path, [[(3, 3, "bad")]])
    text = path.read_text().splitlines()
    text.insert(1, "garbage")
    bad = tmp_path / "bad.jsonl"
    bad.write_text("\n".join(text) + "\n")
    with pytest.raises(KinesicsError, match=r"bad\.jsonl:2: not a feedback log line"):
        read_feedback_log(bad)
    with pytest.raises(KinesicsError, match="is of a model with 50 edges"):
        read_feedback_log(path, edges=51)
    no_open = tmp_path / "no_open.jsonl"
    no_open.write_text(path.read_text().splitlines()[1] + "\n")
    with pytest.raises(KinesicsError, match="does not start with an 'open' line"):
        read_feedback_log(no_open)


def test_refine_replays_a_log(interest_model, tmp_path):
    from kinesics.cli import main
    from kinesics.model import ListenerModel

    model, path = interest_model
    E, n_f = model.value_.V0_.shape
    log = tmp_path / "f.jsonl"
    _write_log(log, [[(1, 0, "good")], [(2, 1, "very_bad")], ("undo", 0)],
               {"path": str(path), "edges": E, "combinations": n_f})
    csv = tmp_path / "f.csv"
    csv.write_text("edge,combination,label\n5,0,bad\n")
    out = tmp_path / "new.kin"
    assert main(["refine", str(path), str(csv), "--log", str(log), "--out", str(out)]) == 0
    m = ListenerModel.load(out)
    assert [(f.edge, f.combination, f.label) for f in m.feedback_] == [(5, 0, "bad"),
                                                                       (2, 1, "very_bad")]
    ref = ListenerModel.load(path)
    ref.refine([(5, 0, "bad"), (2, 1, "very_bad")])
    assert np.array_equal(m.value_.V0_, ref.value_.V0_)
    wrong = tmp_path / "wrong.jsonl"
    _write_log(wrong, [[(1, 0, "good")]], {"path": "x", "edges": E + 1, "combinations": n_f})
    assert main(["refine", str(path), "--log", str(wrong), "--out", str(out)]) == 2
