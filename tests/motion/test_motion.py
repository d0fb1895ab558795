"""Motion and Skeleton: hand-checked forward kinematics, velocities, resampling, slicing."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from kinesics.errors import KinesicsError, SkeletonMismatchError
from kinesics.motion import Motion, Skeleton, angular_velocity, concatenate, quat
from kinesics.motion.bvh import read_bvh

DATA = Path(__file__).parent / "data"
XYZ = ("Xrotation", "Yrotation", "Zrotation")
POS = ("Xposition", "Yposition", "Zposition")


# Rotations by +90 degrees about each axis, written out by hand (right-handed):
def rx90(v):  # y -> z, z -> -y
    return np.array([v[0], -v[2], v[1]])


def ry90(v):  # z -> x, x -> -z
    return np.array([v[2], v[1], -v[0]])


def rz90(v):  # x -> y, y -> -x
    return np.array([-v[1], v[0], v[2]])


def chain_skeleton(offsets=((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0))) -> Skeleton:
    return Skeleton(("root", "a", "b"), np.array([-1, 0, 1]), np.array(offsets),
                    (POS + XYZ, XYZ, XYZ), end_site_parents=np.array([2]),
                    end_site_offsets=np.array([[0.0, 0.5, 0.0]]),
                    position_absolute=(True, True, True))


def constant_rate(n_frames: int, fps: float, axis, rate: float, J: int = 3) -> Motion:
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    t = np.arange(n_frames) / fps
    q = quat.from_axis_angle(axis, rate * t)  # (F, 4)
    rot = np.repeat(q[:, None, :], J, axis=1)
    root = np.stack((0.2 * t, 1.0 + 0 * t, -0.1 * t), axis=1)
    return Motion.from_root(chain_skeleton(), root, rot, fps)


# ------------------------------------------------------------------ hand-checked FK
def test_tiny_bvh_forward_kinematics_by_hand() -> None:
    m = read_bvh(DATA / "tiny.bvh")
    sk = m.skeleton
    assert sk.names == ("hips", "chest", "arm", "leg")
    assert [sk.rotation_order(j) for j in range(4)] == ["ZXY", "YXZ", "ZYX", "X"]
    assert sk.position_absolute[:2] == (False, True)  # root added to OFFSET, chest replaces it
    assert m.fps == 2.0
    pos = m.global_positions()
    ends = m.end_site_positions()
    hips = np.array([0.0, 1.0, 0.0]) + np.array([10.0, 0.0, 5.0])  # OFFSET + channels

    # frame 0: rest pose, everything is a sum of offsets
    np.testing.assert_allclose(pos[0], [hips, hips + [0, 2, 0], hips + [1, 2, 0],
                                        hips + [0, -1, 0]], atol=1e-12)
    np.testing.assert_allclose(ends[0], [hips + [1.5, 2, 0], hips + [0, -1, 1]], atol=1e-12)

    # frame 1: hips Yrot 90; chest Zrot 90 (order YXZ); arm Yrot 90; leg Xrot 90
    chest = hips + ry90([0, 2, 0])
    arm = chest + ry90(rz90([1, 0, 0]))
    arm_end = arm + ry90(rz90(ry90([0.5, 0, 0])))
    leg = hips + ry90([0, -1, 0])
    leg_end = leg + ry90(rx90([0, 0, 1]))
    np.testing.assert_allclose(pos[1], [hips, chest, arm, leg], atol=1e-12)
    np.testing.assert_allclose(ends[1], [arm_end, leg_end], atol=1e-12)
    # the same numbers, written out: arm at (10, 4, 5), its end at (9.5, 4, 5)
    np.testing.assert_allclose(pos[1, 2], [10, 4, 5], atol=1e-12)
    np.testing.assert_allclose(ends[1], [[9.5, 4, 5], [10, -1, 5]], atol=1e-12)

    # frame 2: chest translation channel (0, 2.5, 0) replaces its OFFSET; chest Y 90 then X 90
    chest = hips + [0, 2.5, 0]
    arm = chest + ry90(rx90([1, 0, 0]))  # = chest + (0, 0, -1); X then Y would give (0, 1, 0)
    np.testing.assert_allclose(pos[2, 1:3], [chest, arm], atol=1e-12)
    np.testing.assert_allclose(pos[2, 2], [10, 3.5, 4], atol=1e-12)
    np.testing.assert_allclose(ends[2, 0], arm + ry90(rx90([0.5, 0, 0])), atol=1e-12)

    # global rotations compose down the chain (frame 1, arm = Ry90 Rz90 Ry90)
    _, grot = m.forward_kinematics()
    v = np.array([0.3, -0.7, 1.1])
    np.testing.assert_allclose(quat.rotate(grot[1, 2], v), ry90(rz90(ry90(v))), atol=1e-12)


def test_forward_kinematics_module_function_broadcasts() -> None:
    m = constant_rate(5, 10.0, [0, 0, 1], 1.0)
    from kinesics.motion import forward_kinematics
    p, r = forward_kinematics(m.skeleton, m.translations[None], m.rotations[None])
    np.testing.assert_allclose(p[0], m.global_positions(), atol=1e-14)
    assert r.shape == (1, 5, 3, 4)


# ------------------------------------------------------------------ velocities
@pytest.mark.parametrize("fps", [24.0, 1 / 0.041667])
def test_angular_velocity_of_a_constant_rate_rotation(fps: float) -> None:
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    m = constant_rate(20, fps, axis, 1.5)
    w = m.angular_velocity()
    assert w.shape == (20, 3, 3)
    np.testing.assert_allclose(w, np.broadcast_to(1.5 * axis, w.shape), atol=1e-10)
    # the sign of q does not matter (q and -q are the same rotation)
    flips = np.where(np.arange(20) % 3 == 0, -1.0, 1.0)[:, None, None]
    np.testing.assert_allclose(angular_velocity(m.rotations * flips, fps), w, atol=1e-10)
    # root velocity: the root moves at (0.2, 0, -0.1) per second
    np.testing.assert_allclose(m.root_velocity(), np.broadcast_to([0.2, 0, -0.1], (20, 3)),
                               atol=1e-12)


def test_angular_velocity_of_one_frame_is_zero() -> None:
    m = constant_rate(1, 30.0, [0, 1, 0], 2.0)
    np.testing.assert_array_equal(m.angular_velocity(), np.zeros((1, 3, 3)))
    np.testing.assert_array_equal(m.root_velocity(), np.zeros((1, 3)))


# ------------------------------------------------------------------ resampling
def test_resample_30_24_30_preserves_a_constant_rate_rotation_exactly() -> None:
    m = constant_rate(31, 30.0, [0, 1, 1], 2.0)  # 1 s + one frame
    down = m.resample(24.0)
    assert down.fps == 24.0 and down.n_frames == round(31 * 24 / 30)
    # every 24 fps frame is the pose at k/24 s
    ref = constant_rate(down.n_frames, 24.0, [0, 1, 1], 2.0)
    np.testing.assert_allclose(np.abs(np.sum(down.rotations * ref.rotations, -1)), 1.0,
                               atol=1e-12)
    back = down.resample(30.0)
    assert back.n_frames == 31
    n = 30  # the last frame lies past the 24 fps take's end and is clamped
    np.testing.assert_allclose(quat.angle_between(back.rotations[:n], m.rotations[:n]), 0.0,
                               atol=1e-7)
    np.testing.assert_allclose(back.translations[:n], m.translations[:n], atol=1e-12)


def test_resample_smooth_motion_round_trip_is_close() -> None:
    t = np.arange(90) / 30.0
    ang = np.stack((0.5 * np.sin(2 * t), 0.3 * np.cos(1.3 * t), 0.2 * t), axis=-1)
    rot = np.repeat(quat.from_euler(ang, "XYZ")[:, None], 3, axis=1)
    m = Motion.from_root(chain_skeleton(), np.stack((np.sin(t), t, 0 * t), 1), rot, 30.0)
    back = m.resample(24.0).resample(30.0)
    err = quat.angle_between(back.rotations[:88], m.rotations[:88])
    assert np.max(err) < 2e-3  # linear-in-time slerp of a smooth curve
    assert np.max(err) > 0  # (it is an interpolation, not a copy)


def test_resample_midpoints_are_slerp_midpoints() -> None:
    sk = chain_skeleton()
    q0 = quat.identity((3,))
    q1 = quat.from_euler(np.array([[0.4, -0.2, 1.0]] * 3), "XYZ")
    m = Motion.from_root(sk, np.array([[0.0, 0, 0], [1.0, 2.0, 3.0]]), np.stack((q0, q1)), 10.0)
    up = m.resample(20.0, n_frames=3)
    half = quat.angle_between(q0, q1) / 2
    np.testing.assert_allclose(quat.angle_between(up.rotations[1], q0), half, atol=1e-12)
    np.testing.assert_allclose(quat.angle_between(up.rotations[1], q1), half, atol=1e-12)
    np.testing.assert_allclose(up.root_pos[1], [0.5, 1.0, 1.5], atol=1e-12)


def test_sample_clamps_and_resample_checks_fps() -> None:
    m = constant_rate(10, 10.0, [1, 0, 0], 1.0)
    s = m.sample(np.array([-1.0, 0.0, 5.0]))
    np.testing.assert_allclose(s.rotations[0], m.rotations[0], atol=1e-12)
    np.testing.assert_allclose(s.rotations[2], m.rotations[-1], atol=1e-12)
    for bad in (0.0, -5.0, float("nan")):
        with pytest.raises(KinesicsError, match="fps"):
            m.resample(bad)
    with pytest.raises(KinesicsError, match="empty"):
        m[0:0].sample(np.array([0.0]))


# ------------------------------------------------------------------ slicing / joining
def test_slice_index_and_concatenate() -> None:
    m = constant_rate(12, 30.0, [0, 0, 1], 1.0)
    a, b = m[:5], m.slice(5, 12)
    assert (a.n_frames, b.n_frames, len(m)) == (5, 7, 12)
    assert a.duration_s == pytest.approx(5 / 30)
    j = concatenate([a, b])
    np.testing.assert_array_equal(j.rotations, m.rotations)
    np.testing.assert_array_equal(j.translations, m.translations)
    one = m[-1]
    assert one.n_frames == 1
    np.testing.assert_array_equal(one.rotations[0], m.rotations[11])
    np.testing.assert_array_equal(m[3].rotations[0], m.rotations[3])
    with pytest.raises(IndexError, match="frame 12 out of range"):
        m[12]
    picked = m[np.array([0, 2, 4])]
    np.testing.assert_array_equal(picked.root_pos, m.root_pos[[0, 2, 4]])


def test_concatenate_takes_the_first_skeleton_and_refuses_mismatches() -> None:
    m = constant_rate(4, 30.0, [0, 0, 1], 1.0)
    other = m.with_skeleton(chain_skeleton(((0, 0, 0), (0, 2.0, 0), (0, 3.0, 0))))
    j = concatenate([m, other])
    assert j.skeleton is m.skeleton
    np.testing.assert_allclose(j.translations[4:, 1], np.broadcast_to([0, 1.0, 0], (4, 3)))
    with pytest.raises(KinesicsError, match="fps"):
        concatenate([m, m.resample(24.0)])
    renamed = Skeleton(("root", "a", "c"), np.array([-1, 0, 1]), m.skeleton.offsets,
                       m.skeleton.channels)
    with pytest.raises(SkeletonMismatchError, match="'b' vs 'c'"):
        concatenate([m, Motion(renamed, m.translations, m.rotations, m.fps)])
    with pytest.raises(KinesicsError, match="nothing to concatenate"):
        concatenate([])


def test_with_skeleton_keeps_animated_translations_and_takes_new_offsets() -> None:
    sk = Skeleton(("root", "a", "b"), np.array([-1, 0, 1]),
                  np.array([[0, 1.0, 0], [0, 1.0, 0], [0, 1.0, 0]]),
                  (POS + XYZ, ("Yposition",) + XYZ, XYZ), position_absolute=(False, True, True))
    t = np.zeros((2, 3, 3))
    t[:, 0] = [[5, 1, 5], [6, 1, 6]]
    t[:, 1] = [[0, 1.2, 0], [0, 1.3, 0]]
    t[:, 2] = [0, 1.0, 0]
    m = Motion(sk, t, quat.identity((2, 3)), 30.0)
    new = Skeleton(sk.names, sk.parents, np.array([[0, 2.0, 0], [7.0, 2.0, 7.0], [0, 3.0, 0]]),
                   sk.channels, position_absolute=sk.position_absolute)
    w = m.with_skeleton(new)
    assert w.skeleton is new
    np.testing.assert_array_equal(w.root_pos, m.root_pos)  # pose data
    np.testing.assert_array_equal(w.translations[:, 1, 1], [1.2, 1.3])  # animated Y kept
    np.testing.assert_array_equal(w.translations[:, 1, [0, 2]], [[7.0, 7.0]] * 2)  # X, Z offsets
    np.testing.assert_array_equal(w.translations[:, 2], [[0, 3.0, 0]] * 2)
    np.testing.assert_array_equal(m.translations[:, 2], [[0, 1.0, 0]] * 2)  # input untouched
    bad = Skeleton(("root", "a", "b"), np.array([-1, 0, 0]), sk.offsets, sk.channels)
    with pytest.raises(SkeletonMismatchError, match="parent of 'b'"):
        m.with_skeleton(bad)


# ------------------------------------------------------------------ immutability / checks
def test_motion_and_skeleton_are_frozen() -> None:
    m = constant_rate(3, 30.0, [0, 0, 1], 1.0)
    with pytest.raises(ValueError, match="read-only"):
        m.rotations[0, 0, 0] = 2.0
    with pytest.raises(ValueError, match="read-only"):
        m.translations[0, 0, 0] = 2.0
    with pytest.raises(ValueError, match="read-only"):
        m.skeleton.offsets[0, 0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError, match="cannot assign to field 'fps'"):
        m.fps = 10.0  # type: ignore[misc]
    # construction copies: changing the source array later does not change the motion
    r = np.array(m.rotations)
    m2 = Motion(m.skeleton, m.translations, r, m.fps)
    r[:] = 0
    assert np.all(m2.rotations[..., 0] != 0)
    before = np.array(m.rotations)
    m.resample(24.0)
    m.with_skeleton(chain_skeleton())
    np.testing.assert_array_equal(m.rotations, before)


def test_motion_validates_its_arrays() -> None:
    sk = chain_skeleton()
    good_t, good_r = np.zeros((2, 3, 3)), quat.identity((2, 3))
    with pytest.raises(KinesicsError, match="translations"):
        Motion(sk, np.zeros((2, 4, 3)), good_r, 30.0)
    with pytest.raises(KinesicsError, match="rotations"):
        Motion(sk, good_t, quat.identity((3, 3)), 30.0)
    with pytest.raises(KinesicsError, match="fps"):
        Motion(sk, good_t, good_r, 0.0)
    bad = good_t.copy()
    bad[1, 1, 1] = np.nan
    with pytest.raises(KinesicsError, match="non-finite"):
        Motion(sk, bad, good_r, 30.0)


def test_skeleton_queries_and_checks() -> None:
    sk = chain_skeleton()
    assert sk.n_joints == 3 and sk.n_channels == 12
    assert sk.index("b") == 2 and sk.children(0) == [1]
    assert sk.has_position_channels(0) and not sk.has_position_channels(1)
    np.testing.assert_array_equal(sk.rest_positions(), [[0, 0, 0], [0, 1, 0], [0, 2, 0]])
    assert sk.size() == pytest.approx(2.5)  # root to End Site: 1 + 1 + 0.5 along Y
    other = chain_skeleton(((0, 0, 0), (0, 1.0, 0), (0, 1.25, 0)))
    assert sk.max_offset_difference(other) == pytest.approx(0.25)
    assert sk.equals(sk) and not sk.equals(other) and sk.equals(other, atol=0.3)
    with pytest.raises(KinesicsError, match="no joint named"):
        sk.index("nope")
    with pytest.raises(KinesicsError, match="duplicate"):
        Skeleton(("a", "a"), np.array([-1, 0]), np.zeros((2, 3)), ((), ()))
    with pytest.raises(KinesicsError, match="channel"):
        Skeleton(("a",), np.array([-1]), np.zeros((1, 3)), (("Wrotation",),))
    with pytest.raises(KinesicsError, match="euler_reference"):
        Skeleton(("a",), np.array([-1]), np.zeros((1, 3)), ((),), euler_reference=np.zeros(3))
