"""Blocked minima equal a brute-force computation on the whole matrix."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.graph import GraphConfig, compute_features, distance_block, minima_block
from kinesics.graph.distance import all_minima, nearest_neighbours, upper_blocks
from kinesics.graph.features import screen_distance_pairs
from tests.graph.synthetic import sine_take


def brute_minima(f, thr, thr_same):
    """Local minima of the full screen matrix by plain array shifts (independent code)."""
    n = f.n_frames
    a, b = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    S = screen_distance_pairs(f, a.ravel(), b.ravel()).reshape(n, n)
    take = f.take
    ok = np.ones((n, n), dtype=bool)
    pad = np.pad(S, 1, constant_values=np.inf)
    tpad = np.pad(take, 1, constant_values=-1)
    for da in (-1, 0, 1):
        for db in (-1, 0, 1):
            if da == db == 0:
                continue
            nv = pad[1 + da:1 + da + n, 1 + db:1 + db + n]
            valid = ((tpad[1 + da:1 + da + n] == take)[:, None]
                     & (tpad[1 + db:1 + db + n] == take)[None, :])
            after = da > 0 or (da == 0 and db > 0)
            better = (S <= nv) if after else (S < nv)
            ok &= better | ~valid
    same = take[:, None] == take[None, :]
    ok &= S < np.where(same, thr_same, thr)
    ok &= a < b
    ok &= ~(same & (np.abs(a - b) < f.exclude_frames))
    ia, ib = np.nonzero(ok)
    return set(zip(ia.tolist(), ib.tolist(), strict=True))


@pytest.fixture(scope="module")
def feats():
    takes = [sine_take(9.0, seed=s) for s in (0, 1, 2)]
    return compute_features(takes, GraphConfig(dtype="float64", exclude_s=1.0, screen_rank_tol=0.0,
                                               blend_s=0.33))


@pytest.mark.parametrize("block", [7, 64, 100, 1000])
def test_blocked_minima_equal_brute_force(feats, block):
    n = feats.n_frames
    S = distance_block(feats, slice(0, n), slice(0, n))
    thr = float(np.quantile(S, 0.05))
    thr_same = 0.5 * thr
    want = brute_minima(feats, thr, thr_same)
    assert len(want) > 20
    got = all_minima(feats, thr, block, threshold_same=thr_same)
    assert set(zip(got.a.tolist(), got.b.tolist(), strict=True)) == want
    assert got.a.shape[0] == len(want)  # no duplicates across blocks


def test_minima_found_across_block_boundaries(feats):
    n = feats.n_frames
    S = distance_block(feats, slice(0, n), slice(0, n))
    thr = float(np.quantile(S, 0.05))
    want = brute_minima(feats, thr, thr)
    block = 50
    on_edge = [p for p in want if p[0] % block in (0, block - 1) or p[1] % block in (0, block - 1)]
    assert on_edge, "test data should have minima on block edges"
    got = all_minima(feats, thr, block)
    assert set(on_edge) <= set(zip(got.a.tolist(), got.b.tolist(), strict=True))


def test_dense_prefilter_does_not_change_the_result(feats):
    # A threshold above every value forces the dense neighbour prefilter in every block.
    n = feats.n_frames
    S = distance_block(feats, slice(0, n), slice(0, n))
    thr = float(S.max()) + 1.0
    want = brute_minima(feats, thr, thr)
    got = all_minima(feats, thr, 123)
    assert set(zip(got.a.tolist(), got.b.tolist(), strict=True)) == want


def test_block_is_a_pure_function_of_its_ranges(feats):
    r, c = slice(40, 90), slice(200, 260)
    m1 = minima_block(feats, r, c, 1e9)
    distance_block(feats, slice(0, 10), slice(0, 10))
    m2 = minima_block(feats, r, c, 1e9)
    assert np.array_equal(m1.a, m2.a) and np.array_equal(m1.b, m2.b)
    full = distance_block(feats, slice(0, feats.n_frames), slice(0, feats.n_frames))
    np.testing.assert_allclose(distance_block(feats, r, c), full[r, c], atol=1e-12)


def test_upper_blocks_cover_the_upper_triangle_once():
    n, bs = 23, 5
    cover = np.zeros((n, n), dtype=int)
    for r, c in upper_blocks(n, bs):
        cover[r, c] += 1
    iu = np.triu_indices(n)
    assert np.all(cover[iu] == 1)
    assert np.all(cover[np.tril_indices(n, -bs)] == 0)


def test_nearest_neighbours_respect_exclusion_and_kind(feats):
    frames = np.array([5, 100, 250, 400])
    arg, dist = nearest_neighbours(feats, frames, 64, where="any")
    t = feats.take
    same = t[arg] == t[frames]
    assert np.all(~same | (np.abs(arg - frames) >= feats.exclude_frames))
    arg_o, _ = nearest_neighbours(feats, frames, 64, where="other")
    assert np.all(t[arg_o] != t[frames])
    arg_s, _ = nearest_neighbours(feats, frames, 64, where="same")
    assert np.all(t[arg_s] == t[frames])
    n = feats.n_frames
    S = distance_block(feats, slice(0, n), slice(0, n))
    cols = np.arange(n)
    for f, a in zip(frames, arg, strict=True):
        row = np.where(feats.excluded(np.full(n, f), cols), np.inf, S[f])
        assert row[a] == pytest.approx(row.min())
    assert np.all(dist >= 0)


@pytest.mark.parametrize("block", [7, 64, 1000])
def test_nearest_neighbours_equal_brute_force(feats, block):
    rng = np.random.default_rng(0)
    n = feats.n_frames
    frames = rng.choice(n, 40, replace=False)
    among = rng.random(n) < 0.6
    S = distance_block(feats, slice(0, n), slice(0, n))
    cols = np.arange(n)
    t = feats.take
    for where in ("any", "same", "other"):
        for mask in (None, among):
            arg, dist = nearest_neighbours(feats, frames, block, where=where, among=mask)
            for f, a, d in zip(frames, arg, dist, strict=True):
                ok = ~feats.excluded(np.full(n, f), cols)
                if where == "same":
                    ok &= t == t[f]
                elif where == "other":
                    ok &= t != t[f]
                if mask is not None:
                    ok &= mask
                row = np.where(ok, S[f], np.inf)
                if not np.isfinite(row.min()):
                    assert a == -1 and d == np.inf
                    continue
                assert ok[a] and row[a] == pytest.approx(row.min())
                assert d >= row[a] - 1e-9  # the exact distance is never below the screen


def test_left_factor_from_right_is_the_screen():
    """Only ``right`` is stored; ``left`` made from its rows gives the screen by definition."""
    from kinesics.graph.features import left_of

    f = compute_features([sine_take(8.0, seed=0), sine_take(8.0, seed=1)], GraphConfig())
    rows = np.arange(0, f.n_frames, 7)
    L = left_of(f.right[rows])
    Z = f.right[rows, :-2].astype(np.float64)
    np.testing.assert_array_equal(L[:, :-2], (-2.0 * f.right[rows, :-2]))
    np.testing.assert_array_equal(L[:, -2], f.right[rows, -1])
    np.testing.assert_array_equal(L[:, -1], np.ones(rows.shape[0], dtype=L.dtype))
    np.testing.assert_array_equal(f.left_rows(rows), L)
    S = L.astype(np.float64) @ f.right[rows].astype(np.float64).T
    ref = np.sum((Z[:, None, :] - Z[None, :, :]) ** 2, axis=-1)
    np.testing.assert_allclose(S, ref, atol=1e-4 * ref.max())
    a, b = np.meshgrid(rows, rows, indexing="ij")
    exact = screen_distance_pairs(f, a.ravel(), b.ravel()).reshape(S.shape)
    np.testing.assert_allclose(S, exact, atol=1e-4 * exact.max())


def test_pair_blocks_equal_a_stack_of_products():
    """The candidate blocks made by one product per source window equal the stacked small
    products they replace (to float32 rounding)."""
    from kinesics.graph.search import Screen, _pair_blocks

    f = compute_features([sine_take(8.0, seed=0), sine_take(8.0, seed=1)], GraphConfig())
    screen = Screen.of(f)
    rng = np.random.default_rng(0)
    w, F = 12, f.n_frames
    pairs = np.sort(rng.integers(0, F // w, size=(60, 2)), axis=1)
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    off = np.arange(-1, w + 1)
    rac = np.clip(pairs[:, 0, None] * w + off, 0, F - 1)
    cbc = np.clip(pairs[:, 1, None] * w + off, 0, F - 1)
    S = _pair_blocks(screen, f.right, pairs[:, 0], rac, cbc)
    ref = np.matmul(f.left_rows(rac.ravel()).reshape(rac.shape + (-1,)),
                    f.right[cbc].transpose(0, 2, 1))
    assert S.shape == (60, w + 2, w + 2)
    np.testing.assert_allclose(S, ref, rtol=1e-5, atol=1e-5 * np.abs(ref).max())
