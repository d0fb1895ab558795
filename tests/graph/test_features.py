"""Frame features: invariance to floor position and heading, the screen versus the exact."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.errors import GraphError
from kinesics.graph import GraphConfig, compute_features, default_joint_weights, distance_block
from kinesics.graph.features import heading, quat_outer, screen_distance_pairs, yaw_quat
from kinesics.motion import quat
from tests.graph.synthetic import sine_take, small_skeleton, transformed


def _full(features, exact=False):
    n = features.n_frames
    return distance_block(features, slice(0, n), slice(0, n), exact=exact)


def test_distance_invariant_to_floor_translation_and_heading():
    m = sine_take(8.0, seed=3, walk=0.3)
    moved = transformed(m, yaw=1.1, shift=(2.5, -4.0))
    cfg = GraphConfig(dtype="float64")
    a, b = compute_features([m], cfg), compute_features([moved], cfg)
    np.testing.assert_allclose(_full(a, exact=True), _full(b, exact=True), atol=1e-10)
    np.testing.assert_allclose(_full(a), _full(b), atol=1e-9)


def test_distance_changes_with_pose():
    m = sine_take(4.0, seed=1)
    f = compute_features([m], GraphConfig(dtype="float64"))
    D = _full(f, exact=True)
    assert np.allclose(np.diag(D), 0.0, atol=1e-12)
    assert D[0, 40] > 1e-4


def test_quat_outer_dot_is_squared_quaternion_dot(rng):
    a = quat.normalize(rng.normal(size=(50, 4)))
    b = quat.normalize(rng.normal(size=(50, 4)))
    np.testing.assert_allclose(np.sum(quat_outer(a) * quat_outer(b), axis=-1),
                               np.sum(a * b, axis=-1) ** 2, atol=1e-12)


def test_screen_ranks_pairs_per_joint_like_the_geodesic_angle(rng):
    ref = quat.normalize(rng.normal(size=4))
    q = quat.normalize(rng.normal(size=(400, 4)))
    theta = quat.angle_between(np.broadcast_to(ref, q.shape), q)
    screen = 1.0 - (q @ ref) ** 2
    assert np.array_equal(np.argsort(theta, kind="stable"), np.argsort(screen, kind="stable"))
    np.testing.assert_allclose(screen, np.sin(theta / 2) ** 2, atol=1e-12)


def test_gemm_screen_matches_its_definition_and_bounds_the_exact():
    m = sine_take(5.0, seed=2)
    for dtype, rank_tol, tol in (("float64", 0.0, 1e-10), ("float64", 1e-9, 1e-7),
                                 ("float32", 1e-9, 2e-4)):
        f = compute_features([m], GraphConfig(dtype=dtype, screen_rank_tol=rank_tol))
        S = _full(f)
        n = f.n_frames
        a, b = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        ref = screen_distance_pairs(f, a.ravel(), b.ravel()).reshape(n, n)
        np.testing.assert_allclose(S, ref, atol=tol * max(1.0, ref.max()))
    D = _full(f, exact=True)
    assert np.all(ref <= D + 1e-12)
    small = D < 0.01
    np.testing.assert_allclose(ref[small], D[small], rtol=0.01, atol=1e-9)


def test_heading_removed_from_root():
    q = quat.from_euler(np.array([[0.1, 0.7, -0.2]]), "XYZ")
    for psi in (-2.0, 0.5, 3.0):
        turned = quat.mul(yaw_quat(psi), q)
        d = heading(turned) - heading(q)
        assert np.isclose((d - psi + np.pi) % (2 * np.pi) - np.pi, 0.0, atol=1e-12)


def test_default_weights_follow_bone_length():
    sk = small_skeleton(arm=0.3)
    w = default_joint_weights(sk)
    assert w[0] == pytest.approx(1.0)
    names = sk.names
    assert w[names.index("spine")] > w[names.index("neck")] > w[names.index("head")] > 0
    longer = default_joint_weights(small_skeleton(arm=0.6))
    assert longer[names.index("arm.L")] > w[names.index("arm.L")]


def test_joint_weight_override_by_name_and_unknown_name():
    m = sine_take(3.0, seed=0)
    f = compute_features([m], GraphConfig(joint_weights={"arm.L": 0.0, "arm.R": 0.0}))
    assert f.weights[4] == 0.0 and f.weights[5] == 0.0
    with pytest.raises(GraphError, match="not a joint"):
        compute_features([m], GraphConfig(joint_weights={"tail": 1.0}))


def test_config_rejects_bad_values():
    with pytest.raises(GraphError, match="blend_s must be a positive number, got 0"):
        GraphConfig(blend_s=0)
    with pytest.raises(GraphError, match=r"threshold_quantile must be in \(0, 1\], got 1.5"):
        GraphConfig(threshold_quantile=1.5)
    with pytest.raises(GraphError, match="block_size must be a positive integer, got 0"):
        GraphConfig(block_size=0)
