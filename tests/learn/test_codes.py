"""Motion codes: features invariant to floor position and heading, determinism, saving."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.errors import KinesicsError, NotFittedError, SkeletonMismatchError
from kinesics.fileio import load_archive, save_archive
from kinesics.learn import MotionCodes, heading, motion_features
from kinesics.motion import Motion, Skeleton, quat

PARENTS = (-1, 0, 1, 2, 2, 4, 2, 6, 0, 8, 0, 10)


def skeleton(scale: float = 1.0, names: tuple[str, ...] | None = None) -> Skeleton:
    offsets = np.array([
        [0, 0.95, 0], [0, 0.1, 0], [0, 0.3, 0], [0, 0.2, 0], [0.15, 0.1, 0], [0.3, 0, 0],
        [-0.15, 0.1, 0], [-0.3, 0, 0], [0.1, -0.05, 0], [0, -0.45, 0], [-0.1, -0.05, 0],
        [0, -0.45, 0],
    ]) * scale
    J = len(PARENTS)
    ch = (("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),)
    ch += (("Zrotation", "Xrotation", "Yrotation"),) * (J - 1)
    names = names or tuple(f"j{j}" for j in range(J))
    return Skeleton(names, np.array(PARENTS), offsets, ch)


def wobble(F: int = 600, seed: int = 0, sk: Skeleton | None = None, fps: float = 30.0) -> Motion:
    """Smooth random joint motion with a wandering, turning root."""
    sk = sk or skeleton()
    rng = np.random.default_rng(seed)
    t = np.arange(F) / fps
    J = sk.n_joints
    freq = rng.uniform(0.1, 1.0, (J, 3))
    phase = rng.uniform(0, 2 * np.pi, (J, 3))
    rv = 0.4 * np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None])
    yaw = 0.8 * np.sin(0.3 * t)
    rv[:, 0] = 0.1 * rv[:, 0]
    root_rot = quat.mul(quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), yaw),
                        quat.from_rotvec(rv[:, 0]))
    rot = quat.from_rotvec(rv)
    rot[:, 0] = root_rot
    root = np.stack((0.3 * np.sin(0.2 * t), 0.95 + 0.02 * np.sin(t), 0.2 * t), axis=1)
    return Motion.from_root(sk, root * sk.offsets[0, 1] / 0.95, rot, fps)


def moved(m: Motion, yaw: float, shift: tuple[float, float]) -> Motion:
    """The same motion turned by `yaw` about world Y and moved on the floor."""
    q = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.array(yaw))
    t = m.translations.copy()
    r = m.rotations.copy()
    t[:, 0] = quat.rotate(q, t[:, 0]) + np.array([shift[0], 0.0, shift[1]])
    r[:, 0] = quat.mul(q, r[:, 0])
    return Motion(m.skeleton, t, r, m.fps)


def test_heading_is_the_twist_about_y():
    q_yaw = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.array(0.7))
    tilt = quat.from_axis_angle(np.array([1.0, 0.0, 0.0]), np.array(0.3))
    h = heading(quat.mul(q_yaw, tilt))
    np.testing.assert_allclose(np.abs(np.sum(h * q_yaw, axis=-1)), 1.0, atol=1e-12)
    np.testing.assert_allclose(heading(quat.identity((1,))), quat.identity((1,)))


def test_features_invariant_to_floor_position_and_heading():
    m = wobble(200)
    f = motion_features(m)
    assert f.shape == (200, 6 * m.n_joints)
    g = motion_features(moved(m, 2.1, (5.0, -3.0)))
    np.testing.assert_allclose(g, f, atol=1e-9)
    # but not to a change of pose
    assert not np.allclose(motion_features(wobble(200, seed=1)), f, atol=1e-3)


def test_features_are_unit_free():
    m = wobble(100)
    big = wobble(100, sk=skeleton(scale=100.0))  # same motion in centimetres
    np.testing.assert_allclose(motion_features(big), motion_features(m), atol=1e-9)


def test_codes_invariant_to_floor_position_and_heading():
    m = wobble(600)
    mc = MotionCodes(n_codes=12, seed=0).fit([m])
    codes = mc.transform(m)
    np.testing.assert_array_equal(codes, mc.labels_)
    for yaw, shift in ((0.5, (1.0, 2.0)), (np.pi, (-4.0, 0.3)), (-2.0, (0.0, 0.0))):
        np.testing.assert_array_equal(mc.transform(moved(m, yaw, shift)), codes)


def test_deterministic_per_seed_and_n_codes_respected():
    ms = [wobble(400, seed=1), wobble(300, seed=2)]
    a = MotionCodes(n_codes=15, seed=3).fit(ms)
    b = MotionCodes(n_codes=15, seed=3).fit(ms)
    np.testing.assert_array_equal(a.labels_, b.labels_)
    np.testing.assert_array_equal(a.cluster_centers_, b.cluster_centers_)
    assert a.labels_.shape == (700,)
    assert a.cluster_centers_.shape == (15, a.n_components_)
    assert a.labels_.min() >= 0 and a.labels_.max() < 15
    assert np.unique(a.labels_).size == 15
    np.testing.assert_array_equal(
        a.labels_, np.concatenate([a.transform(ms[0]), a.transform(ms[1])]))
    np.testing.assert_array_equal(MotionCodes(n_codes=15, seed=3).fit_transform(ms), a.labels_)
    c = MotionCodes(n_codes=15, seed=4).fit(ms)
    assert not np.array_equal(c.cluster_centers_, a.cluster_centers_)


def test_components_share_and_count():
    m = wobble(500)
    a = MotionCodes(n_codes=5, n_components=0.9).fit([m])
    assert a.explained_variance_ratio_.sum() >= 0.9
    assert a.explained_variance_ratio_[:-1].sum() < 0.9  # the fewest that reach it
    b = MotionCodes(n_codes=5, n_components=4).fit([m])
    assert b.n_components_ == 4 and b.components_.shape == (4, 6 * m.n_joints)


def test_block_scaling_balances_positions_and_velocities():
    m = wobble(500)
    mc = MotionCodes(n_codes=5).fit([m])
    Z = (motion_features(m) - mc.feature_mean_) / mc.feature_scale_
    half = Z.shape[1] // 2
    assert Z[:, :half].var(axis=0).sum() == pytest.approx(Z[:, half:].var(axis=0).sum())
    assert mc.velocity_time_s_ > 0
    mc2 = MotionCodes(n_codes=5, scaling="dim").fit([m])
    Z2 = (motion_features(m) - mc2.feature_mean_) / mc2.feature_scale_
    v = Z2.var(axis=0)
    assert np.allclose(v[v > 1e-20], 1.0)


def test_to_arrays_roundtrip_transforms_identically(tmp_path):
    ms = [wobble(400, seed=1), wobble(300, seed=2)]
    mc = MotionCodes(n_codes=10, seed=1).fit(ms)
    arrays = mc.to_arrays()
    assert all(np.asarray(v).dtype != object for v in arrays.values())
    save_archive(tmp_path / "codes.k", "codes-test", 1, {}, arrays)
    _, loaded, _ = load_archive(tmp_path / "codes.k", "codes-test", (1,))
    r = MotionCodes.from_arrays(loaded)
    other = wobble(250, seed=9)
    np.testing.assert_array_equal(r.transform(other), mc.transform(other))
    np.testing.assert_array_equal(r.labels_, mc.labels_)
    assert r.get_params() == mc.get_params()
    with pytest.raises(KinesicsError, match="missing"):
        MotionCodes.from_arrays({k: v for k, v in arrays.items() if k != "components"})


def test_errors():
    m = wobble(50)
    with pytest.raises(NotFittedError):
        MotionCodes().transform(m)
    with pytest.raises(NotFittedError):
        MotionCodes().to_arrays()
    with pytest.raises(KinesicsError, match="50 frames"):
        MotionCodes(n_codes=100).fit([m])
    with pytest.raises(KinesicsError, match="n_components"):
        MotionCodes(n_codes=3, n_components=1.5).fit([m])
    mc = MotionCodes(n_codes=3).fit([m])
    other = wobble(50, sk=skeleton(names=tuple(f"k{j}" for j in range(len(PARENTS)))))
    with pytest.raises(SkeletonMismatchError):
        mc.transform(other)
    with pytest.raises(SkeletonMismatchError):
        MotionCodes(n_codes=3).fit([m, other])


def test_real_idle_motion_codes(reactidle):
    bvh = pytest.importorskip("kinesics.motion.bvh", reason="BVH reader not available yet")
    m = bvh.read_bvh(reactidle[0])[:2400]
    mc = MotionCodes(n_codes=20, seed=0).fit([m])
    codes = mc.transform(moved(m, 1.0, (2.0, 3.0)))
    np.testing.assert_array_equal(codes, mc.labels_)
    # codes of idle motion persist over several frames (motion is smooth at 24 fps)
    assert np.mean(codes[1:] != codes[:-1]) < 0.3


def test_response_axis_finds_the_direction_the_voice_drives():
    """A figure leans in when a voice feature is high and slumps when it is low (0.5 s
    later), with idle movement besides: the response axis separates the postures, and its
    codes are equally populated bins along it."""
    from kinesics.learn import MotionCodes
    from kinesics.learn.codes import ResponseAxis
    from kinesics.synth.figure import BehaviourSchedule, realise

    fps, T = 30.0, 1800
    r = np.random.default_rng(4)
    level = np.repeat(r.integers(0, 2, T // 150), 150)  # a feature that switches every 5 s
    feat = np.stack([level + 0.3 * r.normal(size=T), r.normal(size=T)], axis=1)
    posture = np.where(np.r_[np.zeros(15), level[:-15]] > 0, 1, -1).astype(np.int8)
    m = realise(BehaviourSchedule(fps, posture, np.zeros(0), np.zeros(T, dtype=bool)), seed=3)
    codes = MotionCodes(n_codes=20, seed=0).fit([m])
    ra = ResponseAxis(n_bins=4, lag_s=0.5).fit(codes, [m], [feat])
    resp = ra.response(codes, m)
    assert abs(np.corrcoef(resp, posture)[0, 1]) > 0.9
    assert ra.r2_ > 0.5
    np.testing.assert_allclose(np.bincount(ra.labels_) / T, 0.25, atol=0.02)
    assert np.linalg.norm(ra.axis_) == pytest.approx(1.0)
    with pytest.raises(KinesicsError, match="one feature array per motion"):
        ResponseAxis().fit(codes, [m], [])
