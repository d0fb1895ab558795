"""Controller: the choice rule, determinism, frame-by-frame equals batch, policies, reporting."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.errors import KinesicsError
from kinesics.learn.value import TRANSITION
from kinesics.runtime.controller import Controller


@pytest.fixture
def model(interest_model):
    return interest_model[0]


def make(model, policy="value", seed=0, **kw):
    return model.controller(policy, seed, **kw)


def test_same_seed_same_output_and_different_seed_differs(model, rng):
    combos = rng.integers(0, model.quantizer_.n_combinations_, 600)
    a = make(model, seed=4).run(combos)
    b = make(model, seed=4).run(combos)
    c = make(model, seed=5).run(combos)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[1], c[1])


def test_run_equals_frame_by_frame(model, rng):
    n_f = model.quantizer_.n_combinations_
    combos = np.repeat(rng.integers(0, n_f, 40), 17)[:500]
    t, r, e = make(model, seed=2, start_node=3).run(combos)
    ctl = make(model, seed=2, start_node=3)
    tt, rr, ee = [], [], []
    for f in combos:
        ctl.set_features(int(f))
        a, b = ctl.next_frame()
        tt.append(a)
        rr.append(b)
        ee.append(ctl.current_edge)
    np.testing.assert_array_equal(t, np.array(tt))
    np.testing.assert_array_equal(r, np.array(rr))
    np.testing.assert_array_equal(e, np.array(ee))


def test_run_in_chunks_equals_run_at_once(model, rng):
    combos = rng.integers(0, model.quantizer_.n_combinations_, 700)
    whole = make(model, seed=9).run(combos)
    ctl = make(model, seed=9)
    parts = [ctl.run(combos[a:b]) for a, b in ((0, 1), (1, 250), (250, 251), (251, 700))]
    for i in range(3):
        np.testing.assert_array_equal(whole[i], np.concatenate([p[i] for p in parts]))


def test_exact_length_and_root_continuity(model):
    combos = np.zeros(901, dtype=int)
    t, r, e = make(model, "random", seed=1).run(combos)
    assert t.shape[0] == r.shape[0] == e.shape[0] == 901
    step = np.linalg.norm(np.diff(t[:, 0, [0, 2]], axis=0), axis=1)
    src = model.graph_.frames.root_pos
    src_step = np.linalg.norm(np.diff(src[:, [0, 2]], axis=0), axis=1)
    assert step.max() <= src_step.max() + 1e-9


def test_choice_follows_values(model):
    """With values that make one transition of a node overwhelmingly best, the controller
    takes it with the probability the rule gives, and never takes an edge marked -1."""
    table = model.table_
    node = next(n for n in range(table.n_nodes)
                if table.continuation[n] >= 0 and len(table.out_edges(n)) >= 3)
    out = table.out_edges(node)
    cont = int(table.continuation[node])
    tr = [int(e) for e in out if table.kind[e] == TRANSITION]
    V = np.zeros((table.n_edges, 1))
    V[tr[0]] = 1.0 / model.value_.p_t_[tr[0]]  # score exactly 1
    V[cont] = 1.0 / 3.0
    V[tr[1:]] = -1.0
    ctl = Controller(model.graph_, table, V, model.value_.p_t_, seed=0, start_node=node,
                     choice_power=1.0)
    picks = [ctl.choose(node, 0)[0] for _ in range(4000)]
    share = np.mean(np.array(picks) == tr[0])
    assert share == pytest.approx(0.75, abs=0.03)  # 1 / (1 + 1/3)
    assert set(picks) <= {tr[0], cont}
    sharp = Controller(model.graph_, table, V, model.value_.p_t_, seed=0, start_node=node,
                       choice_power=3.0)
    share3 = np.mean([sharp.choose(node, 0)[0] == tr[0] for _ in range(4000)])
    assert share3 == pytest.approx(1 / (1 + (1 / 3) ** 3), abs=0.03)
    # all alternatives negative: the continuation (0 > -1) is taken, never a -1 edge
    V[tr[0]] = -1.0
    V[cont] = 0.0
    ctl = Controller(model.graph_, table, V, model.value_.p_t_, seed=0, start_node=node)
    assert {ctl.choose(node, 0)[0] for _ in range(200)} == {cont}


def test_random_policy_ignores_values(model, rng):
    combos = rng.integers(0, model.quantizer_.n_combinations_, 400)
    table = model.table_
    a = Controller(model.graph_, table, np.zeros((table.n_edges, 2)), model.value_.p_t_,
                   policy="random", seed=3, start_node=0).run(combos % 2)
    b = Controller(model.graph_, table, rng.random((table.n_edges, 2)), model.value_.p_t_,
                   policy="random", seed=3, start_node=0).run(combos % 2)
    np.testing.assert_array_equal(a[0], b[0])


def test_reports_current_edge_and_features(model):
    ctl = make(model, seed=0)
    assert ctl.current_edge == -1
    ctl.set_features(1)
    ctl.next_frame()
    assert ctl.current_features == 1
    assert 0 <= ctl.current_edge < model.table_.n_edges
    assert ctl.decisions[0].edge == ctl.current_edge
    assert ctl.decisions[0].node == model.table_.src[ctl.current_edge]
    assert 0.0 <= ctl.decisions[0].probability <= 1.0


def test_push_raw_quantizes(model, interest_capture):
    from kinesics.capture import load_capture

    take = load_capture(interest_capture).takes[0]
    ctl = make(model)
    expected = model.quantizer_.encode(model.quantizer_.transform(take.features.values[:50]))
    got = [ctl.push_raw(row) for row in take.features.values[:50]]
    np.testing.assert_array_equal(got, expected)


def test_errors(model):
    with pytest.raises(KinesicsError, match="policy"):
        make(model, policy="clever")
    ctl = make(model)
    with pytest.raises(KinesicsError, match="combination"):
        ctl.set_features(99)
    with pytest.raises(KinesicsError, match="combinations"):
        ctl.run(np.array([0, 99]))
    with pytest.raises(KinesicsError, match="start node"):
        make(model, start_node=10**6)
    table = model.table_
    with pytest.raises(KinesicsError, match="quantizer"):
        Controller(model.graph_, table, model.value_.V_, model.value_.p_t_).push_raw(
            np.zeros(5))


def test_scalar_choice_rule_equals_vectorised(rng):
    from kinesics.learn.value import choice_probability
    from kinesics.runtime.controller import _choice_scalar

    vals = np.concatenate([rng.normal(size=(500, 2)), rng.integers(-1, 2, (100, 2)) * 1.0])
    for power in (1.0, 3.0, 20.0):
        vec = choice_probability(vals[:, 0], vals[:, 1], power)
        sca = [_choice_scalar(a, b, power) for a, b in vals]
        np.testing.assert_allclose(sca, vec, atol=1e-12)
