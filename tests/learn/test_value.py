"""Value function: hand-computed V0 and V*, the choice rule on edge cases, refinement."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.errors import KinesicsError, NotFittedError
from kinesics.learn.value import (
    EdgeTable,
    ValueFunction,
    choice_probability,
    feature_transition_matrix,
    level_given_code_pairs,
    level_given_codes,
    match_values,
    state_match_values,
)


def toy_table() -> EdgeTable:
    # Nodes 0, 1, 2 at frames 0, 3, 6; one take of 9 frames.
    # e0: 0 -> 1 continuation, frames [0, 3)
    # e1: 1 -> 2 continuation, frames [3, 6)
    # e2: 2 -> 0 transition (blend 1 frame, D = 1), then cont of 0 (e0): M = [0, 3), next = 1
    # e3: 1 -> 0 transition (D = 2), then e0: M = [0, 3), next = 1
    return EdgeTable(
        n_nodes=3,
        src=np.array([0, 1, 2, 1]),
        next_node=np.array([1, 2, 1, 1]),
        kind=np.array([0, 0, 1, 1], dtype=np.int8),
        distance=np.array([0.0, 0.0, 1.0, 2.0]),
        duration_frames=np.array([3, 3, 4, 4]),
        motion_start=np.array([0, 3, 0, 0]),
        motion_stop=np.array([3, 6, 3, 3]),
    )


LEVELS = np.array([[0], [0], [0], [1], [1], [1], [0], [0], [1]])
COMBOS = np.array([[0], [1]])


def test_match_values_hand_computed():
    V0 = match_values(LEVELS, COMBOS, np.array([0, 3, 6, 5]), np.array([3, 6, 9, 7]))
    expected = np.array([[1, 0], [0, 1], [2 / 3, 1 / 3], [0.5, 0.5]])
    np.testing.assert_allclose(V0, expected)


def test_match_values_two_dims_share():
    levels = np.array([[0, 1], [1, 1], [0, 0], [1, 0]])
    combos = np.array([[0, 0], [0, 1], [1, 0], [1, 1]])
    V0 = match_values(levels, combos, np.array([0]), np.array([4]))
    # each dim is level 0 half the time and level 1 half the time: every combo matches 1 of 2
    np.testing.assert_allclose(V0, [[0.5, 0.5, 0.5, 0.5]])
    V0 = match_values(levels, combos, np.array([0]), np.array([2]))
    # frames (0,1), (1,1): dim0 matches 0 half, 1 half; dim1 always 1
    np.testing.assert_allclose(V0, [[0.25, 0.75, 0.25, 0.75]])


def test_transition_matrix_counts_and_groups():
    idx = np.array([0, 0, 1, 1, 0])
    P = feature_transition_matrix(idx, 2, prior=0.0)
    np.testing.assert_allclose(P, [[0.5, 0.5], [0.5, 0.5]])
    P = feature_transition_matrix(idx, 2, groups=np.array([0, 0, 0, 1, 1]), prior=0.0)
    # steps counted: 0->0, 0->1 (take 0); 1->0 (take 1)
    np.testing.assert_allclose(P, [[0.5, 0.5], [1.0, 0.0]])
    P = feature_transition_matrix(np.array([0, 0]), 3, prior=0.0)
    np.testing.assert_allclose(P.sum(axis=1), 1.0)


@pytest.mark.parametrize("best,cont,expected", [
    (1.0, 1.0, 0.5), (3.0, 1.0, 0.75), (0.0, 0.0, 0.5), (-1.0, 0.5, 0.0), (0.5, -1.0, 1.0),
    (-1.0, -0.5, 0.0), (-0.5, -1.0, 1.0), (-1.0, -1.0, 0.5), (0.0, 2.0, 0.0),
])
def test_choice_probability_edge_cases(best, cont, expected):
    p = choice_probability(np.array(best), np.array(cont))
    assert 0.0 <= p <= 1.0
    assert p == pytest.approx(expected)


def reference_solve(table, V0, P, gamma, p_t, expectation="exact", sweeps=200):
    """Plain-loop Bellman iteration, written independently of the vectorised code."""
    E, n_f = V0.shape
    V = V0.copy()
    for _ in range(sweeps):
        node_val = np.zeros((table.n_nodes, n_f))
        for n in range(table.n_nodes):
            out = [e for e in range(E) if table.src[e] == n]
            cont = [e for e in out if table.kind[e] == 0]
            for f in range(n_f):
                best = max(out, key=lambda e: (p_t[e] * V[e, f], -e))
                sb = p_t[best] * V[best, f]
                vb = sb if expectation == "paper" else V[best, f]
                if not cont:
                    node_val[n, f] = vb
                    continue
                vc = V[cont[0], f]
                a, b = max(sb, 0), max(vc, 0)
                pm = a / (a + b) if a + b > 0 else (1.0 if sb > vc else 0.0 if sb < vc else 0.5)
                node_val[n, f] = pm * vb + (1 - pm) * vc
        new = np.zeros_like(V)
        for e in range(E):
            Pk = np.linalg.matrix_power(P, int(table.duration_frames[e]))
            new[e] = V0[e] + gamma * Pk @ node_val[table.next_node[e]]
        V = new
    return V


@pytest.mark.parametrize("expectation", ["exact", "paper"])
def test_value_iteration_matches_reference(expectation):
    table = toy_table()
    index = LEVELS[:, 0]
    vf = ValueFunction(gamma=0.5, sigma=1.0, expectation=expectation, prior=0.0, tol=1e-12)
    vf.fit(table, LEVELS, COMBOS, index)
    np.testing.assert_allclose(vf.V0_, [[1, 0], [0, 1], [1, 0], [1, 0]])
    p_t = np.array([1.0, 1.0, np.exp(-1.0), np.exp(-2.0)])
    np.testing.assert_allclose(vf.p_t_, p_t)
    ref = reference_solve(table, vf.V0_, vf.P_, 0.5, p_t, expectation)
    np.testing.assert_allclose(vf.V_, ref, atol=1e-9)
    assert 1 < vf.sweeps_ < 100


def test_two_node_cycle_by_hand():
    # Two nodes, each with one continuation to the other, one feature combination, P = [[1]].
    # V* = V0 + gamma * V*(other) => V*a = (V0a + g V0b) / (1 - g^2).
    table = EdgeTable(n_nodes=2, src=np.array([0, 1]), next_node=np.array([1, 0]),
                      kind=np.array([0, 0], dtype=np.int8), distance=np.zeros(2),
                      duration_frames=np.array([2, 2]), motion_start=np.array([0, 2]),
                      motion_stop=np.array([2, 4]))
    levels = np.array([[0], [0], [0], [1]])
    vf = ValueFunction(gamma=0.2, prior=0.0, tol=1e-14).fit(table, levels, np.array([[0]]),
                                                           np.zeros(4, dtype=int))
    a, b = 1.0, 0.5
    g = 0.2
    np.testing.assert_allclose(vf.V_[:, 0], [(a + g * b) / (1 - g * g), (b + g * a) / (1 - g * g)])


def test_gamma_zero_gives_v0_and_one_step_option():
    table = toy_table()
    vf = ValueFunction(gamma=0.0).fit(table, LEVELS, COMBOS, LEVELS[:, 0])
    np.testing.assert_allclose(vf.V_, vf.V0_)
    one = ValueFunction(gamma=0.5, transition="one_step", prior=0.0).fit(
        table, LEVELS, COMBOS, LEVELS[:, 0])
    edge = ValueFunction(gamma=0.5, transition="edge", prior=0.0).fit(
        table, LEVELS, COMBOS, LEVELS[:, 0])
    assert not np.allclose(one.V_, edge.V_)


def test_refine_sets_v0_and_stays_bounded():
    table = toy_table()
    vf = ValueFunction(gamma=0.5, sigma=1.0, prior=0.0, tol=1e-12).fit(
        table, LEVELS, COMBOS, LEVELS[:, 0])
    before = vf.V_.copy()
    vf.refine(np.array([0, 3]), np.array([0, 1]), np.array([-1.0, 1.0]))
    assert vf.V0_[0, 0] == -1.0 and vf.V0_[3, 1] == 1.0
    ref = reference_solve(table, vf.V0_, vf.P_, 0.5, vf.p_t_)
    np.testing.assert_allclose(vf.V_, ref, atol=1e-9)
    assert vf.V_[0, 0] < before[0, 0]
    assert np.all(np.isfinite(vf.V_))
    # node values stay finite and within the range a choice can produce
    nv = vf.node_values(vf.V_)
    assert np.all(nv <= vf.V_.max() + 1e-12) and np.all(nv >= vf.V_.min() - 1e-12)


def test_errors():
    with pytest.raises(NotFittedError):
        ValueFunction().refine(np.array([0]), np.array([0]), np.array([1.0]))
    with pytest.raises(KinesicsError, match="gamma"):
        ValueFunction(gamma=1.5).fit(toy_table(), LEVELS, COMBOS, LEVELS[:, 0])
    vf = ValueFunction().fit(toy_table(), LEVELS, COMBOS, LEVELS[:, 0])
    with pytest.raises(KinesicsError, match="edge"):
        vf.refine(np.array([9]), np.array([0]), np.array([1.0]))


def test_arrays_round_trip_and_shape_check():
    table = toy_table()
    vf = ValueFunction(gamma=0.5, sigma=1.0, prior=0.0).fit(table, LEVELS, COMBOS, LEVELS[:, 0])
    back = ValueFunction.from_arrays(table, vf.to_arrays(), gamma=0.5, prior=0.0)
    np.testing.assert_array_equal(back.V_, vf.V_)
    assert back.sigma_ == vf.sigma_ and back.sweeps_ == vf.sweeps_
    items = (np.array([1]), np.array([0]), np.array([-1.0]))
    vf.refine(*items)
    back.refine(*items)
    np.testing.assert_allclose(back.V_, vf.V_)
    bad = vf.to_arrays()
    bad["V"] = bad["V"][:2]
    with pytest.raises(KinesicsError, match="do not fit"):
        ValueFunction.from_arrays(table, bad)
    with pytest.raises(KinesicsError, match="missing P"):
        ValueFunction.from_arrays(table, {k: v for k, v in vf.to_arrays().items() if k != "P"})


# ---------------------------------------------------------------- beyond the paper
def test_level_given_codes_pools_over_frames_with_the_same_code():
    from kinesics.learn.value import level_given_codes

    levels = np.array([[0], [0], [1], [1], [1], [0]])
    codes = np.array([0, 0, 0, 1, 1, 1])
    (p,) = level_given_codes(levels, codes, np.array([2]), prior=0.0)
    # code 0 answered levels 0, 0, 1; code 1 answered 1, 1, 0
    np.testing.assert_allclose(p[0], [2 / 3, 1 / 3])
    np.testing.assert_allclose(p[4], [1 / 3, 2 / 3])
    # with a lag of one frame inside each take (two takes of 3 frames)
    (q,) = level_given_codes(levels, codes, np.array([2]), lag_frames=1,
                             groups=np.array([0, 0, 0, 1, 1, 1]), prior=0.0)
    # take 0 answers levels [0, 0, 0] (frame 0 repeats), take 1 answers [1, 1, 1]
    np.testing.assert_allclose(q[0], [1.0, 0.0])
    np.testing.assert_allclose(q[3], [0.0, 1.0])
    # one-hot probabilities give the paper's match values exactly
    onehot = [np.eye(2)[LEVELS[:, 0]]]
    start, stop = np.array([0, 3, 6, 5]), np.array([3, 6, 9, 7])
    np.testing.assert_allclose(match_values(onehot, COMBOS, start, stop),
                               match_values(LEVELS, COMBOS, start, stop))


class _AlwaysBest:
    """The argmax rule's p_best without its ``always_best`` mark: the general path."""

    def p_best(self, best, cont):
        return np.ones(np.broadcast(np.asarray(best), np.asarray(cont)).shape)


def test_argmax_sweeps_take_the_best_edge_as_the_general_formula_does():
    """With the argmax rule and unweighted transitions, the sweeps take each node's best
    out-edge directly: the same V* as a plain loop over nodes, and bit for bit the values
    of the general formula (p_best 1), cold, warm and with forbidden pairs; lengths of
    edges in several groups, a node without out-edges."""
    from kinesics.runtime.choice import ArgmaxRule

    t = EdgeTable(n_nodes=4, src=np.array([0, 1, 2, 1, 2]), next_node=np.array([1, 2, 1, 0, 3]),
                  kind=np.array([0, 0, 1, 1, 1], dtype=np.int8),
                  distance=np.array([0.0, 0.0, 1.0, 2.0, 0.5]),
                  duration_frames=np.array([3, 3, 4, 5, 2]),
                  motion_start=np.array([0, 3, 0, 0, 6]), motion_stop=np.array([3, 6, 3, 3, 9]))
    idx = LEVELS[:, 0]
    kw = dict(gamma=0.6, weigh_transitions=False, prior=0.1, tol=1e-13)
    fast = ValueFunction(choice=ArgmaxRule(), **kw).fit(t, LEVELS, COMBOS, idx)
    slow = ValueFunction(choice=_AlwaysBest(), **kw).fit(t, LEVELS, COMBOS, idx)
    np.testing.assert_array_equal(fast.V_, slow.V_)
    np.testing.assert_array_equal(fast.node_values(fast.V_), slow.node_values(slow.V_))
    assert fast.node_values(fast.V_)[3].tolist() == [0.0, 0.0]  # no out-edges
    # the plain loop: <V>(n, f) = max over n's out-edges of V[e, f]
    V = fast.V0_.copy()
    for _ in range(400):
        nv = np.zeros((4, 2))
        for n in range(4):
            out = [e for e in range(5) if t.src[e] == n]
            if out:
                nv[n] = V[out].max(axis=0)
        V = np.array([fast.V0_[e] + 0.6 * np.linalg.matrix_power(fast.P_, int(
            t.duration_frames[e])) @ nv[t.next_node[e]] for e in range(5)])
    np.testing.assert_allclose(fast.V_, V, atol=1e-10)
    mask = np.zeros((5, 2), bool)
    mask[2, 0] = True
    for vf in (fast, slow):
        vf.set_forbidden(mask)
    a, na = fast.solve(fast.V0_ * 0.5, warm=fast.V_, tol=1e-9)
    b, nb = slow.solve(slow.V0_ * 0.5, warm=slow.V_, tol=1e-9)
    np.testing.assert_array_equal(a, b)
    assert na == nb and a[2, 0] == b[2, 0] < -1000  # forbidden


def test_discount_by_time_cost_and_unweighted_transitions():
    t = EdgeTable(n_nodes=3, src=np.array([0, 1, 2, 1]), next_node=np.array([1, 2, 1, 1]),
                  kind=np.array([0, 0, 1, 1], dtype=np.int8),
                  distance=np.array([0.0, 0.0, 1.0, 2.0]),
                  duration_frames=np.array([3, 3, 4, 4]), motion_start=np.array([0, 3, 0, 0]),
                  motion_stop=np.array([3, 6, 3, 3]), fps=3.0)
    idx = LEVELS[:, 0]
    vf = ValueFunction(half_life_s=1.0, transition="persist", weigh_transitions=False,
                       transition_cost=0.0, tol=1e-12).fit(t, LEVELS, COMBOS, idx)
    np.testing.assert_array_equal(vf.p_t_, 1.0)
    d = 2.0 ** (-t.duration_frames / 3.0)  # 3 frames at 3 fps: one half-life
    assert vf._discount == pytest.approx(d)
    # persist: V[e, f] = V0[e, f] + d_e * <V>(next, f), the same f
    W = vf.node_values(vf.V_)[t.next_node]
    np.testing.assert_allclose(vf.V_, vf.V0_ + d[:, None] * W, atol=1e-9)
    # a transition cost lowers transition edges by cost * D / median(D), nothing else
    c = ValueFunction(half_life_s=1.0, transition="persist", weigh_transitions=False,
                      transition_cost=0.3, gamma=0.0, tol=1e-12).fit(t, LEVELS, COMBOS, idx)
    z = ValueFunction(half_life_s=1.0, transition="persist", weigh_transitions=False,
                      transition_cost=0.0).fit(t, LEVELS, COMBOS, idx)
    W = c.node_values(c.V_)[t.next_node]
    np.testing.assert_allclose(c.V_ - d[:, None] * W, z.V0_ - np.array(
        [[0], [0], [0.3 * 1 / 1.5], [0.3 * 2 / 1.5]]), atol=1e-9)
    with pytest.raises(KinesicsError, match="fps"):
        ValueFunction(half_life_s=1.0).fit(toy_table(), LEVELS, COMBOS, idx)
    with pytest.raises(KinesicsError, match="transition"):
        ValueFunction(transition="sometimes").fit(toy_table(), LEVELS, COMBOS, idx)


def test_unconverged_iteration_warns():
    from kinesics.errors import KinesicsWarning

    with pytest.warns(KinesicsWarning, match="without converging"):
        ValueFunction(gamma=0.9, max_sweeps=2).fit(toy_table(), LEVELS, COMBOS, LEVELS[:, 0])


def test_code_pairs_learn_hysteresis_and_edges_are_valued_from_their_source():
    """A listener with hysteresis: in code 0 it stays through the middle voice level 1 and
    leaves for code 1 only at level 2; in code 1 it stays through level 1 too. Given where it
    was, the middle level says 'stay'; the codes alone cannot say it. Hand-counted tables
    (backoff 0), and an edge into code 1 is worth more from code 1 than from code 0 at the
    middle level."""
    codes = np.array([0, 0, 0, 1, 1, 1, 1, 0, 0])
    levels = np.array([[1], [1], [2], [2], [1], [1], [0], [0], [1]])
    tabs = level_given_code_pairs(levels, codes, np.array([3]), lag_frames=0, prev_frames=1,
                                  backoff=0.0)
    t = tabs[0]
    assert t.shape == (2, 2, 3)
    # now 1, before 0: only frame 3 (level 2)
    np.testing.assert_allclose(t[1, 0], [0, 0, 1])
    # now 1, before 1: frames 4, 5, 6 (levels 1, 1, 0)
    np.testing.assert_allclose(t[1, 1], [1 / 3, 2 / 3, 0])
    # now 0, before 0: frames 0 (before = itself), 1, 2, 8 -> levels 1, 1, 2, 1
    np.testing.assert_allclose(t[0, 0], [0, 3 / 4, 1 / 4])
    # backoff: a pair never seen reads as its code alone
    b = level_given_code_pairs(levels, codes, np.array([3]), 0, 1, backoff=5.0)[0]
    single = level_given_codes(levels, codes, np.array([3]))[0]
    np.testing.assert_allclose(b[0, 1], single[np.flatnonzero(codes == 0)[0]], atol=0.15)
    # an edge whose motion is all code 1, from a code-1 node vs a code-0 node, at level 1
    comb = np.array([[0], [1], [2]])
    V0 = state_match_values(tabs, np.array([[0.0, 1.0], [0.0, 1.0]]), np.array([1, 0]), comb)
    np.testing.assert_allclose(V0[:, 1], [2 / 3, 0.0])
    np.testing.assert_allclose(V0[:, 2], [0.0, 1.0])


def test_forbidden_pairs_leave_the_choices_and_the_look_ahead():
    from kinesics.learn.value import FORBIDDEN

    table = toy_table()
    vf = ValueFunction(gamma=0.5, sigma=1.0, prior=0.0, tol=1e-12).fit(
        table, LEVELS, COMBOS, LEVELS[:, 0])
    free = vf.V_.copy()
    mask = np.zeros((4, 2), dtype=bool)
    mask[3, 0] = True  # the transition 1 -> 0, in combination 0 only
    vf.set_forbidden(mask)
    vf.V_, _ = vf.solve(vf.V0_, warm=vf.V_)
    assert vf.V_[3, 0] == FORBIDDEN and vf.V_[3, 1] > FORBIDDEN / 2
    # at node 1 in combination 0 only the continuation is left: the expectation is its value
    assert vf.node_values(vf.V_)[1, 0] == pytest.approx(vf.V_[1, 0], abs=1e-12)
    V, V0 = vf.tables()
    assert V0[3, 0] == FORBIDDEN and V0[3, 1] == vf.V0_[3, 1] and np.isfinite(V).all()
    assert vf.forbid_report() == {"forbidden": 1, "dead_ends": 0, "unreachable": 0,
                                  "empty": 0}
    # node 0's only out-edge forbidden: a dead end, played (lowered, not forbidden) there
    mask[0, 1] = True
    vf.set_forbidden(mask)
    vf.V_, _ = vf.solve(vf.V0_, warm=vf.V_)
    assert vf.V_[0, 1] > FORBIDDEN / 2
    rep = vf.forbid_report()
    assert rep["dead_ends"] == 1 and rep["forbidden"] == 1
    # lifting the mask: a warm start from the forbidden values reaches the free solution
    vf.set_forbidden(None)
    V2, _ = vf.solve(vf.V0_, warm=vf.V_)
    np.testing.assert_allclose(V2, free, atol=1e-9)
    with pytest.raises(KinesicsError, match="shape"):
        vf.set_forbidden(np.ones((3, 2), dtype=bool))


def test_shown_frames_and_clip_shares():
    from kinesics.graph.blend import smoothstep
    from kinesics.learn.value import clip_shares, shown_frames

    table = toy_table()
    node_frame = np.array([0, 3, 6])
    # e1 plays frames 3..5; e2 (2 -> 0) first shows a 1-frame blend of source frame 6 into
    # the frame before node 0 (clipped to frame 0), then e0's frames 0..2
    fa, wa, fb, wb = shown_frames(node_frame, table, 1, np.array([1, 1, 1, 2, 2, 2, 2]),
                                  np.array([0, 1, 2, 0, 1, 2, 3]))
    a = smoothstep(1)[0]
    assert fa.tolist() == [3, 4, 5, 0, 0, 1, 2]
    np.testing.assert_allclose(wa, [1, 1, 1, a, 1, 1, 1])
    assert fb[3] == 6 and wb[3] == pytest.approx(1 - a) and np.all(wb[[0, 1, 2, 4, 5, 6]] == 0)
    w = np.zeros(9)
    w[3:5] = 1.0
    np.testing.assert_allclose(clip_shares(w, table.motion_start, table.motion_stop),
                               [0, 2 / 3, 0, 0])


def test_shown_reach_counts_what_a_blend_fades_out_of():
    """A transition's share of a motion counts the source frames its blend fades out of
    (weighted 1 - a); its fade peak is the largest share of the picture the motion takes as
    the blend fades out of it or into it, as shown_frames draws it."""
    from kinesics.graph.blend import smoothstep
    from kinesics.learn.value import shown_frames, shown_reach

    table = toy_table()
    node_frame = np.array([0, 3, 6])
    a = smoothstep(1)[0]
    w = np.zeros(9)
    w[6] = 1.0  # the frame e2's blend fades out of (node 2)
    np.testing.assert_allclose(shown_reach(w, node_frame, table, 1)[0], [0, 0, (1 - a) / 3, 0])
    w[3] = 1.0  # node 1: e1's first frame, and what e3's blend fades out of
    np.testing.assert_allclose(shown_reach(w, node_frame, table, 1)[0],
                               [0, 1 / 3, (1 - a) / 3, (1 - a) / 3])
    peaks = shown_reach(w, node_frame, table, 1)[1]
    np.testing.assert_allclose(peaks, [0, 0, 1 - a, 1 - a])
    # the same as the largest faded-out share of the picture shown_frames gives
    for e in (2, 3):
        fa, wa, fb, wb = shown_frames(node_frame, table, 1, np.full(4, e), np.arange(4))
        assert peaks[e] == pytest.approx(np.max(wb * w[fb]))
    # fading in: the destination's first frame shown in the blend (weight a), e2's frame 0
    w = np.zeros(9)
    w[0] = 1.0
    peaks = shown_reach(w, node_frame, table, 1)[1]
    np.testing.assert_allclose(peaks, [0, 0, a, a])  # e2 and e3 both blend into node 0
    for e in (2, 3):
        fa, wa, fb, wb = shown_frames(node_frame, table, 1, np.full(4, e), np.arange(4))
        into = np.where(np.arange(4) < 1, wa, 0.0) * w[fa]  # the blend frames only
        assert peaks[e] == pytest.approx(max(np.max(wb * w[fb]), np.max(into)))
    assert np.all(shown_reach(np.ones(9), node_frame, table, 1)[0] <= 1.0)


@pytest.mark.parametrize("layout", ["per-edge", "per-group", "segments"])
def test_every_sweep_layout_solves_the_same_bellman_equation(layout, monkeypatch):
    """The sweeps apply P per edge (few combinations) or per edge-length group (many), and
    take node maxima by out-edge rank (out-degree <= MAX_RANKS) or by segments: each layout
    gives the V* of a plain loop, with forbidden pairs, on a graph of mixed out-degrees
    (one node without out-edges) and edge lengths."""
    import kinesics.learn.value as value
    from kinesics.runtime.choice import ArgmaxRule

    if layout == "per-group":
        monkeypatch.setattr(value, "MAX_EDGE_COEFFICIENTS", 0)
    if layout == "segments":
        monkeypatch.setattr(value, "MAX_RANKS", 2)
    rng = np.random.default_rng(3)
    N, T = 9, 40
    src, nxt, kind = [], [], []
    for n in range(N - 1):  # node N - 1 has no out-edges
        for k in range(int(rng.integers(1, 6))):
            src.append(n)
            nxt.append(int(rng.integers(0, N)))
            kind.append(0 if k == 0 else 1)
    E = len(src)
    dur = rng.integers(1, 7, E)
    start = rng.integers(0, T - 6, E)
    t = EdgeTable(n_nodes=N, src=np.array(src), next_node=np.array(nxt),
                  kind=np.array(kind, dtype=np.int8), distance=rng.uniform(0.1, 2.0, E) *
                  (np.array(kind) == 1), duration_frames=dur, motion_start=start,
                  motion_stop=start + dur)
    levels = rng.integers(0, 2, (T, 2))
    combos = np.array([[0, 0], [0, 1], [1, 0], [1, 1]])
    vf = ValueFunction(choice=ArgmaxRule(), gamma=0.7, weigh_transitions=False, prior=0.5,
                       tol=1e-13).fit(t, levels, combos, levels[:, 0] * 2 + levels[:, 1])
    assert (vf._coef is None) == (layout == "per-group")
    assert (vf._rank_counts is None) == (layout == "segments")
    mask = np.zeros(vf.V0_.shape, bool)
    mask[rng.choice(E, 3, replace=False), rng.integers(0, 4, 3)] = True
    for forbid in (None, mask):
        vf.set_forbidden(forbid)
        V, _ = vf.solve(vf.V0_, tol=1e-13)
        eff = vf._eff if vf._eff is not None else np.zeros_like(mask)
        R = vf.V0_.copy()
        for _ in range(300):
            nv = np.zeros((N, 4))
            for n in range(N):
                out = [e for e in range(E) if src[e] == n]
                if out:
                    nv[n] = R[out].max(axis=0)
            R = np.array([vf.V0_[e] + 0.7 * np.linalg.matrix_power(vf.P_, int(dur[e]))
                          @ nv[nxt[e]] for e in range(E)])
            R[eff] = -1e5
        np.testing.assert_allclose(V, R, atol=1e-9)


def test_a_loop_with_no_allowed_way_back_is_a_dead_end_not_a_trap():
    """Forbidding the only way out of a loop (4 -> 0) would trap a character that entered it
    (3 <-> 4) in that motion for good: the loop is a dead end, so the way in (1 -> 3) is
    forbidden and the way out stays choosable; nodes that can still get back are untouched."""
    from kinesics.learn.value import FORBIDDEN

    t = EdgeTable(n_nodes=5, src=np.array([0, 1, 2, 1, 3, 4, 4]),
                  next_node=np.array([1, 2, 0, 3, 4, 3, 0]),
                  kind=np.array([0, 0, 1, 1, 0, 1, 1], dtype=np.int8),
                  distance=np.array([0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0]),
                  duration_frames=np.full(7, 3),
                  motion_start=np.array([0, 3, 0, 6, 6, 6, 0]),
                  motion_stop=np.array([3, 6, 3, 9, 9, 9, 3]))
    vf = ValueFunction(gamma=0.5, sigma=1.0, prior=0.0, tol=1e-12).fit(t, LEVELS, COMBOS,
                                                                       LEVELS[:, 0])
    mask = np.zeros((7, 2), dtype=bool)
    mask[6, :] = True  # the only way back from the loop
    vf.set_forbidden(mask)
    assert vf._dead[:, 0].tolist() == [False, False, False, True, True]
    assert vf._eff[:, 0].tolist() == [False, False, False, True, False, False, False]
    vf.V_, _ = vf.solve(vf.V0_, warm=vf.V_)
    assert np.all(vf.V_[3] == FORBIDDEN) and np.all(vf.V_[6] > FORBIDDEN / 2)
    assert vf.forbid_report()["dead_ends"] == 4  # nodes 3 and 4, in both combinations
    # forbidding the loop's turn back (4 -> 3) leaves node 4 its way out: nothing is dead
    mask[:] = False
    mask[5, 1] = True
    vf.set_forbidden(mask)
    assert not vf._dead.any() and vf._eff.tolist() == mask.tolist()
