"""Press attribution (the paper's rule), the session history it reads, the feedback log on disk
and its replay by ``kinesics refine --log``."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from kinesics.errors import KinesicsError
from kinesics.graph.blend import smoothstep
from kinesics.learn.value import EdgeTable
from kinesics.model import Refinement
from kinesics.serve.feedback import (
    FeedbackLog,
    Press,
    SessionLog,
    attribute,
    press_record,
    read_feedback_log,
)


def _runtime():
    """Ten nodes 10 frames apart, continuations 0..8 (node i -> i+1, frames 10i..10i+9), and
    one transition (edge 9: node 2 -> node 5, a 2-frame blend, then node 5's clip)."""
    node_frame = np.arange(0, 100, 10)
    src = np.r_[np.arange(9), 2]
    kind = np.r_[np.zeros(9, dtype=np.int8), 1].astype(np.int8)
    start = np.r_[node_frame[:9], 50]
    stop = np.r_[node_frame[1:], 60]
    nxt = np.r_[np.arange(1, 10), 6]
    table = EdgeTable(n_nodes=10, src=src, next_node=nxt, kind=kind, distance=np.zeros(10),
                      duration_frames=np.r_[np.full(9, 10), 12], motion_start=start,
                      motion_stop=stop, fps=10.0)
    return SimpleNamespace(fps=10.0, table=table,
                           graph=SimpleNamespace(node_frame=node_frame, blend_frames=2))


RT = _runtime()


def _log(edges, combos, history_s=100.0, decision=None):
    log = SessionLog(10.0, history_s)
    log.record(0, np.array(edges), np.array(combos), decision)
    return log


def _ref(label, comb, frames, edge, weights=None, scope="context"):
    frames = tuple(frames)
    return Refinement(label, comb, scope, frames, tuple(weights or [1.0] * len(frames)), edge,
                      source="press")


def _same(got, label, comb, frames, edge, weights=None, scope="context"):
    (r,) = got
    assert (r.label, r.combination, r.scope, r.edge) == (label, comb, scope, edge)
    assert r.frames == tuple(frames)
    np.testing.assert_allclose(r.weights, weights if weights is not None else
                               [1.0] * len(r.frames), atol=1e-9)


def test_a_press_rates_the_frames_on_screen_from_the_motion_s_onset_to_the_press():
    # output frames 0..9 play edge 3 (store frames 30..39), then edge 7 (70..79) from frame
    # 10; the combination changes at frame 12
    log = _log([3] * 10 + [7] * 10, [0] * 12 + [2] * 8)
    # press at frame 19, reaction 0.5 +- 0.25 s: the motion pressed about appeared in frames
    # 12..17 (0.75 .. 0.25 s before); frames 12..19 are rated, each by the chance that it
    # had appeared by then (0.1, 0.3, ..., 0.9, then 1), in the context of frame 14
    _same(attribute(Press("good", 19, 1.9, 0.5), log, RT), "good", 2, range(72, 80), 7,
          [0.1, 0.3, 0.5, 0.7, 0.9, 1.0, 1.0, 1.0])
    # a window across the decision shows both clips; the context is the centre's
    _same(attribute(Press("bad", 16, 1.6, 0.5), log, RT), "bad", 0, [39, 70, 71, 72, 73, 74,
                                                                      75, 76], 7,
          [0.1, 0.3, 0.5, 0.7, 0.9, 1.0, 1.0, 1.0])
    _same(attribute(Press("very_bad", 12, 1.2, 0.5, scope="everywhere"), log, RT), "very_bad",
          0, [35, 36, 37, 38, 39, 70, 71, 72], 3, [0.1, 0.3, 0.5, 0.7, 0.9, 1.0, 1.0, 1.0],
          scope="everywhere")
    # no reaction spread: the frames from reaction_s before the press on, all surely
    _same(attribute(Press("good", 12, 1.2, 0.2, window_s=0.0), log, RT), "good", 0,
          [70, 71, 72], 7)
    # before the first frame: the first frames
    _same(attribute(Press("good", 2, 0.2, 0.5), log, RT), "good", 0, [30, 31, 32], 3)


def test_a_blend_shows_both_of_its_takes():
    # the transition (edge 9) plays a 2-frame blend of 20, 21 into 48, 49, then 50..59
    log = _log([9] * 12, [1] * 12)
    # output frames 0..5 are 0.55 .. 0.05 s before the press; the onset was 0.4-0.6 s before,
    # so frames 0 and 1 count 0.25 and 0.75, the rest fully
    (r,) = attribute(Press("bad", 5, 0.55, 0.5, window_s=0.2), log, RT)
    blend = smoothstep(2)
    assert r.frames == (20, 21, 48, 49, 50, 51, 52, 53) and r.edge == 9
    np.testing.assert_allclose(r.weights, [0.25 * (1 - blend[0]), 0.75 * (1 - blend[1]),
                                           0.25 * blend[0], 0.75 * blend[1], 1, 1, 1, 1],
                               atol=1e-9)


def test_offsets_follow_decisions_across_blocks():
    log = SessionLog(10.0, 100.0)
    log.record(0, np.array([3, 3, 3]), np.zeros(3), np.array([True, False, False]))
    log.record(3, np.array([3, 3, 3]), np.zeros(3), np.array([False, True, False]))  # again 3
    edges, offs = log.window(0, 6)
    assert edges.tolist() == [3] * 6 and offs.tolist() == [0, 1, 2, 3, 0, 1]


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
        items = [Refinement(lab, c, "context", (10 * ed,), (1.0,), ed) for ed, c, lab in e]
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
    assert _triples(read_feedback_log(path, edges=50, combinations=4)) == [
        (1, 2, "good"), (9, 3, "very_bad")]
    back = read_feedback_log(path)
    assert back[0].frames == (10,) and back[0].id == p["press"] and back[0].source == "log"
    # a second run appends (never truncates), with its own ids
    _write_log(path, [[(7, 1, "good")]])
    assert _triples(read_feedback_log(path))[-1] == (7, 1, "good")
    assert sum(json.loads(s)["type"] == "open" for s in path.read_text().splitlines()) == 2


def _triples(items):
    return [(r.edge, r.combination, r.label) for r in items]


def test_a_line_cut_by_a_crash_is_skipped_but_damage_elsewhere_is_refused(tmp_path):
    path = tmp_path / "f.jsonl"
    _write_log(path, [[(1, 2, "good")]])
    with open(path, "ab") as fh:
        fh.write(b'{"type":"press","press":"x-9","ite')  # never acknowledged
    assert _triples(read_feedback_log(path)) == [(1, 2, "good")]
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
    ref.refine([(5, 0, "bad"), *read_feedback_log(log)])
    ref.polish()
    assert np.array_equal(m.value_.V0_, ref.value_.V0_)
    assert np.array_equal(m.value_.V_, ref.value_.V_)
    wrong = tmp_path / "wrong.jsonl"
    _write_log(wrong, [[(1, 0, "good")]], {"path": "x", "edges": E + 1, "combinations": n_f})
    assert main(["refine", str(path), "--log", str(wrong), "--out", str(out)]) == 2
