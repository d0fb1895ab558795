"""Property tests of the quaternion math, with scipy's Rotation as an independent reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from kinesics.errors import KinesicsError
from kinesics.motion import quat

SETTINGS = settings(max_examples=60, deadline=None)
seeds = st.integers(min_value=0, max_value=2**32 - 1)


def random_quats(rng: np.random.Generator, n: int) -> np.ndarray:
    return quat.normalize(rng.normal(size=(n, 4)))


def same_rotation(a: np.ndarray, b: np.ndarray, atol: float = 1e-9) -> bool:
    """q and -q are the same rotation."""
    d = np.abs(np.sum(a * b, axis=-1))
    return bool(np.all(np.abs(d - 1.0) < atol))


def to_scipy(q: np.ndarray) -> Rotation:
    return Rotation.from_quat(q[..., [1, 2, 3, 0]])  # scipy stores x, y, z, w


def from_scipy(r: Rotation) -> np.ndarray:
    return r.as_quat()[..., [3, 0, 1, 2]]


@SETTINGS
@given(seeds)
def test_mul_is_associative_and_matches_matrix_product(seed: int) -> None:
    rng = np.random.default_rng(seed)
    a, b, c = (random_quats(rng, 8) for _ in range(3))
    np.testing.assert_allclose(quat.mul(quat.mul(a, b), c), quat.mul(a, quat.mul(b, c)),
                               atol=1e-12)
    np.testing.assert_allclose(quat.to_matrix(quat.mul(a, b)),
                               quat.to_matrix(a) @ quat.to_matrix(b), atol=1e-12)
    # Hamilton product agrees with scipy's composition (a * b applies b first).
    assert same_rotation(quat.mul(a, b), from_scipy(to_scipy(a) * to_scipy(b)))


@SETTINGS
@given(seeds)
def test_inverse_and_conjugate(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = random_quats(rng, 8)
    ident = quat.identity((8,))
    np.testing.assert_allclose(quat.mul(q, quat.conj(q)), ident, atol=1e-12)
    np.testing.assert_allclose(quat.mul(quat.inv(q), q), ident, atol=1e-12)
    # inv of a non-unit quaternion
    p = q * 3.0
    np.testing.assert_allclose(quat.mul(p, quat.inv(p)), ident, atol=1e-12)


@SETTINGS
@given(seeds)
def test_rotate_matches_matrix_and_scipy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = random_quats(rng, 10)
    v = rng.normal(size=(10, 3))
    r = quat.rotate(q, v)
    np.testing.assert_allclose(r, np.einsum("nij,nj->ni", quat.to_matrix(q), v), atol=1e-12)
    np.testing.assert_allclose(r, to_scipy(q).apply(v), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), np.linalg.norm(v, axis=1), rtol=1e-12)


@SETTINGS
@given(seeds)
def test_matrix_round_trip(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = random_quats(rng, 20)
    back = quat.from_matrix(quat.to_matrix(q))
    assert np.all(back[:, 0] >= 0)
    assert same_rotation(back, q, atol=1e-12)
    np.testing.assert_allclose(quat.to_matrix(q), to_scipy(q).as_matrix(), atol=1e-12)


@pytest.mark.parametrize("order", quat.EULER_ORDERS)
@SETTINGS
@given(seed=seeds)
def test_euler_both_ways_all_orders_vs_scipy(order: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    ang = rng.uniform(-np.pi, np.pi, size=(16, 3))
    ang[:, 1] = rng.uniform(-np.pi / 2, np.pi / 2, size=16)
    q = quat.from_euler(ang, order)
    # BVH order "ZXY" = R = Rz Rx Ry = scipy's intrinsic (upper-case) "ZXY".
    assert same_rotation(q, from_scipy(Rotation.from_euler(order, ang)))
    back = quat.to_euler(q, order)
    np.testing.assert_allclose(back, ang, atol=1e-9)
    # and from any rotation: to_euler then from_euler is the same rotation
    r = random_quats(rng, 16)
    e = quat.to_euler(r, order)
    assert same_rotation(quat.from_euler(e, order), r)
    np.testing.assert_allclose(e, to_scipy(r).as_euler(order), atol=1e-9)
    assert np.all(np.abs(e[:, 1]) <= np.pi / 2 + 1e-12)


@pytest.mark.parametrize("order", quat.EULER_ORDERS)
@pytest.mark.parametrize("mid", [np.pi / 2, -np.pi / 2])
def test_euler_gimbal_lock_still_same_rotation(order: str, mid: float) -> None:
    rng = np.random.default_rng(3)
    ang = rng.uniform(-np.pi, np.pi, size=(12, 3))
    ang[:, 1] = mid
    q = quat.from_euler(ang, order)
    e = quat.to_euler(q, order)
    assert same_rotation(quat.from_euler(e, order), q, atol=1e-9)


@pytest.mark.parametrize("order", quat.EULER_ORDERS)
def test_euler_reference_recovers_angles_outside_principal_range(order: str) -> None:
    # Angles beyond +-180 and a middle angle beyond 90 degrees: the other Euler branch.
    ang = np.deg2rad(np.array([[200.0, 120.0, -250.0], [-370.0, 100.0, 45.0]]))
    q = quat.from_euler(ang, order)
    np.testing.assert_allclose(quat.to_euler(q, order, reference=ang + 0.1), ang, atol=1e-9)


def test_to_euler_of_a_non_unit_quaternion_is_that_of_its_direction() -> None:
    q = quat.from_euler(np.array([0.3, -0.4, 1.2]), "ZXY")
    np.testing.assert_allclose(quat.to_euler(1.7 * q, "ZXY"), [0.3, -0.4, 1.2], atol=1e-12)


def test_unknown_euler_order_is_an_error() -> None:
    with pytest.raises(KinesicsError, match="unknown Euler order"):
        quat.from_euler(np.zeros(3), "XXY")


@pytest.mark.parametrize("order", quat.EULER_ORDERS)
def test_to_euler_continuous_follows_a_curve_past_180_and_through_the_other_branch(
        order: str) -> None:
    t = np.linspace(0.0, 1.0, 400)
    ang = np.stack((np.deg2rad(-100 + 500 * t),           # passes +-180 and +360
                    np.deg2rad(60 + 60 * np.sin(3 * t)),  # goes beyond 90 degrees
                    np.deg2rad(170 - 400 * t)), axis=1)
    q = quat.from_euler(ang, order)
    # Seeded with frame 0's angles, the whole curve is reproduced (continuity + unwrap).
    out = quat.to_euler_continuous(q, order, first_reference=ang[0])
    np.testing.assert_allclose(out, ang, atol=1e-9)
    # Along another axis layout (joints first, time second).
    out2 = quat.to_euler_continuous(np.stack((q, q)), order, first_reference=ang[[0, 0]],
                                    axis=1)
    np.testing.assert_allclose(out2, np.stack((ang, ang)), atol=1e-9)


def test_to_euler_continuous_fast_path_unwraps_a_wrap() -> None:
    t = np.linspace(0, 1, 50)
    ang = np.stack((np.deg2rad(150 + 100 * t), 0.1 * t, 0.0 * t), axis=1)
    q = quat.from_euler(ang, "XYZ")
    out = quat.to_euler_continuous(q, "XYZ")
    np.testing.assert_allclose(out, ang, atol=1e-9)
    assert np.max(np.abs(np.diff(out, axis=0))) < 0.1


@SETTINGS
@given(seeds)
def test_slerp_endpoints_midpoint_and_constant_speed(seed: int) -> None:
    rng = np.random.default_rng(seed)
    a, b = random_quats(rng, 6), random_quats(rng, 6)
    assert same_rotation(quat.slerp(a, b, 0.0), a)
    assert same_rotation(quat.slerp(a, b, 1.0), b)
    total = quat.angle_between(a, b)
    for t in (0.25, 0.5, 0.8):
        m = quat.slerp(a, b, t)
        np.testing.assert_allclose(quat.angle_between(a, m), t * total, atol=1e-9)
        np.testing.assert_allclose(quat.angle_between(m, b), (1 - t) * total, atol=1e-9)
    # against scipy's Slerp, one pair
    from scipy.spatial.transform import Slerp
    s = Slerp([0.0, 1.0], to_scipy(np.stack((a[0], b[0]))))
    assert same_rotation(quat.slerp(a[0], b[0], 0.3), from_scipy(s([0.3]))[0])


def test_slerp_of_nearly_equal_quaternions_is_accurate() -> None:
    a = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), np.array(0.3))
    b = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), np.array(0.3 + 2e-9))
    m = quat.slerp(a, b, 0.5)
    np.testing.assert_allclose(quat.to_rotvec(m)[2], 0.3 + 1e-9, atol=1e-15)


def test_slerp_takes_the_short_way_for_opposite_signs() -> None:
    a = quat.identity()
    b = -quat.from_axis_angle(np.array([1.0, 0.0, 0.0]), np.array(0.4))
    np.testing.assert_allclose(quat.angle_between(a, quat.slerp(a, b, 0.5)), 0.2, atol=1e-12)


@SETTINGS
@given(seeds)
def test_log_exp_rotvec_round_trip(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = random_quats(rng, 10)
    q[:, 0] = np.abs(q[:, 0])
    np.testing.assert_allclose(quat.exp(quat.log(q)), q, atol=1e-12)
    rv = quat.to_rotvec(q)
    assert np.all(np.linalg.norm(rv, axis=1) <= np.pi + 1e-12)
    np.testing.assert_allclose(rv, to_scipy(q).as_rotvec(), atol=1e-9)
    assert same_rotation(quat.from_rotvec(rv), q)
    np.testing.assert_allclose(quat.angle(q), np.linalg.norm(rv, axis=1), atol=1e-12)


def test_log_exp_small_and_degenerate() -> None:
    v = np.array([[1e-14, 0.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(quat.log(quat.exp(v)), v, atol=1e-20)
    # -identity is the identity rotation: a zero rotation vector, not NaN.
    rv = quat.to_rotvec(np.array([-1.0, 0.0, 0.0, 0.0]))
    np.testing.assert_array_equal(rv, np.zeros(3))
    assert np.all(np.isfinite(quat.log(np.array([-1.0, 1e-14, 0.0, 0.0]))))


def test_axis_angle_and_angle_between() -> None:
    q = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.array(np.pi / 2))
    np.testing.assert_allclose(quat.rotate(q, np.array([1.0, 0.0, 0.0])), [0.0, 0.0, -1.0],
                               atol=1e-15)
    np.testing.assert_allclose(quat.axis_quat("Y", np.array(np.pi / 2)), q, atol=1e-15)
    np.testing.assert_allclose(quat.angle_between(q, -q), 0.0, atol=1e-7)


@SETTINGS
@given(seeds)
def test_make_continuous(seed: int) -> None:
    rng = np.random.default_rng(seed)
    # a smooth path with random sign flips
    t = np.linspace(0, 2, 40)[:, None]
    q = quat.from_rotvec(t * rng.normal(size=(1, 3)))
    flips = rng.choice([-1.0, 1.0], size=(40, 1))
    c = quat.make_continuous(q * flips)
    assert np.all(np.sum(c[1:] * c[:-1], axis=-1) >= 0)
    np.testing.assert_allclose(c, q * flips[0], atol=1e-15)
    # along axis 1 (joints first)
    c2 = quat.make_continuous(np.stack((q * flips, q * flips)), axis=1)
    np.testing.assert_allclose(c2[1], c, atol=1e-15)


def test_normalize_zero_becomes_identity() -> None:
    out = quat.normalize(np.array([[0.0, 0, 0, 0], [0, 2.0, 0, 0]]))
    np.testing.assert_array_equal(out, [[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
