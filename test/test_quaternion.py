"""ukf_orientation.core.quaternion against scipy.spatial.transform.Rotation.

scipy stores quaternions scalar-last (x, y, z, w); the core is scalar-first (w, x, y, z).
Rotation.apply / as_matrix use the same active, body→world sense as the core.
"""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ukf_orientation.core import quaternion as quat

RNG_SEED = 20240607


@pytest.fixture
def rng():
    return np.random.default_rng(RNG_SEED)


def random_quats(rng, n):
    return quat.normalize(rng.normal(size=(n, 4)))


def to_scipy(q):
    return Rotation.from_quat(quat.to_xyzw(q))


def from_scipy(r):
    return quat.from_xyzw(r.as_quat())


def same_rotation(a, b, atol=1e-9):
    """True where a and b are the same rotation (q ≡ -q)."""
    d = np.abs(np.sum(quat.normalize(a) * quat.normalize(b), axis=-1))
    return np.all(np.abs(d - 1.0) < atol)


# ---- conversions of order -------------------------------------------------------------
def test_xyzw_round_trip_and_order():
    q = np.array([0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(quat.to_xyzw(q), [0.2, 0.3, 0.4, 0.1])
    np.testing.assert_array_equal(quat.from_xyzw([0.2, 0.3, 0.4, 0.1]), q)
    qs = np.arange(24.0).reshape(2, 3, 4)
    np.testing.assert_array_equal(quat.from_xyzw(quat.to_xyzw(qs)), qs)


def test_identity_matches_scipy():
    np.testing.assert_array_equal(quat.identity(), [1, 0, 0, 0])
    np.testing.assert_allclose(to_scipy(quat.identity()).as_matrix(), np.eye(3))
    assert quat.identity((2, 3)).shape == (2, 3, 4)


def test_bad_last_axis_raises_value_error():
    with pytest.raises(ValueError, match="length 4"):
        quat.multiply(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        quat.from_matrix(np.eye(4))


# ---- algebra -------------------------------------------------------------------------
def test_multiply_matches_scipy_composition(rng):
    a, b = random_quats(rng, 200), random_quats(rng, 200)
    ab = quat.multiply(a, b)
    # R(a ⊗ b) = R(a) R(b): b first, then a
    ref = to_scipy(a) * to_scipy(b)
    assert same_rotation(ab, from_scipy(ref))
    np.testing.assert_allclose(quat.to_matrix(ab),
                               quat.to_matrix(a) @ quat.to_matrix(b), atol=1e-12)


def test_multiply_broadcasts_and_inverse(rng):
    a = random_quats(rng, 5)
    b = random_quats(rng, 1)
    assert quat.multiply(a[:, None, :], b[None, :, :]).shape == (5, 1, 4)
    e = quat.multiply(a, quat.conjugate(a))
    np.testing.assert_allclose(e, np.broadcast_to(quat.identity(), e.shape), atol=1e-12)


def test_rotate_matches_scipy_and_matrix(rng):
    q = random_quats(rng, 300)
    v = rng.normal(size=(300, 3))
    ref = to_scipy(q).apply(v)
    np.testing.assert_allclose(quat.rotate(q, v), ref, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", quat.to_matrix(q), v), ref, atol=1e-12)
    np.testing.assert_allclose(quat.rotate_inverse(q, quat.rotate(q, v)), v, atol=1e-12)
    np.testing.assert_allclose(quat.rotate_inverse(q, v), to_scipy(q).inv().apply(v),
                               atol=1e-12)


def test_rotate_known_case():
    # 90° about z turns body x into world y.
    q = quat.from_rotvec([0, 0, np.pi / 2])
    np.testing.assert_allclose(quat.rotate(q, [1, 0, 0]), [0, 1, 0], atol=1e-15)


def test_to_matrix_matches_scipy(rng):
    q = random_quats(rng, 300)
    np.testing.assert_allclose(quat.to_matrix(q), to_scipy(q).as_matrix(), atol=1e-12)
    m = quat.to_matrix(q)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", m, m),
                               np.broadcast_to(np.eye(3), m.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=1e-12)


# ---- from_matrix ---------------------------------------------------------------------
def test_from_matrix_random_rotations(rng):
    r = Rotation.random(500, random_state=RNG_SEED)
    q = quat.from_matrix(r.as_matrix())
    assert same_rotation(q, from_scipy(r))
    assert (q[:, 0] >= 0).all()                           # canonical sign
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat.to_matrix(q), r.as_matrix(), atol=1e-12)


@pytest.mark.parametrize("axis", [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, -2, 3],
                                  [-1, -1, -1]])
@pytest.mark.parametrize("delta", [0.0, 1e-9, 1e-6, 1e-3])
def test_from_matrix_near_180_degrees(axis, delta):
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    r = Rotation.from_rotvec(u * (np.pi - delta))
    q = quat.from_matrix(r.as_matrix())
    np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat.to_matrix(q), r.as_matrix(), atol=1e-9)
    assert quat.angle_between(q, from_scipy(r)) < 1e-7


def test_from_matrix_stacked_shapes(rng):
    q = random_quats(rng, 12).reshape(3, 4, 4)
    back = quat.from_matrix(quat.to_matrix(q))
    assert back.shape == (3, 4, 4)
    assert same_rotation(back.reshape(-1, 4), q.reshape(-1, 4))


# ---- rotation vectors ----------------------------------------------------------------
def test_rotvec_matches_scipy(rng):
    r = rng.normal(size=(300, 3))
    r *= (rng.uniform(0, np.pi, 300) / np.linalg.norm(r, axis=1))[:, None]
    q = quat.from_rotvec(r)
    assert same_rotation(q, from_scipy(Rotation.from_rotvec(r)))
    np.testing.assert_allclose(quat.to_rotvec(q), r, atol=1e-10)


@pytest.mark.parametrize("angle", [0.0, 1e-15, 1e-12, 1e-9, 1e-8, 1e-7, 1e-4])
def test_rotvec_round_trip_tiny_angles(angle):
    u = np.array([0.6, -0.8, 0.0])
    r = u * angle
    q = quat.from_rotvec(r)
    assert np.isfinite(q).all()
    np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-15)
    back = quat.to_rotvec(q)
    assert np.isfinite(back).all()
    np.testing.assert_allclose(back, r, rtol=1e-6, atol=1e-20)


def test_to_rotvec_sign_invariant_and_at_most_pi(rng):
    q = random_quats(rng, 200)
    np.testing.assert_allclose(quat.to_rotvec(q), quat.to_rotvec(-q), atol=1e-12)
    assert (np.linalg.norm(quat.to_rotvec(q), axis=-1) <= np.pi + 1e-12).all()
    np.testing.assert_allclose(quat.to_rotvec(quat.identity()), 0.0)


# ---- Euler ---------------------------------------------------------------------------
def test_euler_matches_scipy_zyx(rng):
    q = random_quats(rng, 300)
    rpy = quat.to_euler(q)
    # REP 103 ZYX: R = Rz(yaw) Ry(pitch) Rx(roll), scipy intrinsic "ZYX" gives yaw, pitch, roll
    ypr = to_scipy(q).as_euler("ZYX")
    np.testing.assert_allclose(rpy[:, ::-1], ypr, atol=1e-9)


def test_euler_round_trip(rng):
    n = 300
    rpy = np.column_stack([rng.uniform(-np.pi, np.pi, n),
                           rng.uniform(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3, n),
                           rng.uniform(-np.pi, np.pi, n)])
    q = quat.from_euler(rpy)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat.to_euler(q), rpy, atol=1e-9)
    ref = Rotation.from_euler("ZYX", rpy[:, ::-1])
    assert same_rotation(q, from_scipy(ref))


@pytest.mark.parametrize("delta", [1e-9, 1e-6, 1e-3])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_euler_near_gimbal_lock_gives_same_rotation(delta, sign):
    rpy = np.array([0.3, sign * (np.pi / 2 - delta), -0.2])
    q = quat.from_euler(rpy)
    back = quat.from_euler(quat.to_euler(q))
    assert quat.angle_between(q, back) < 1e-5


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_euler_exact_gimbal_lock_gives_same_rotation(sign):
    q = quat.from_euler([0.3, sign * np.pi / 2, -0.2])
    back = quat.from_euler(quat.to_euler(q))
    assert quat.angle_between(q, back) < 1e-5


# ---- angle_between and slerp ---------------------------------------------------------
def test_angle_between_sign_invariant_and_matches_scipy(rng):
    a, b = random_quats(rng, 200), random_quats(rng, 200)
    ang = quat.angle_between(a, b)
    ref = (to_scipy(a).inv() * to_scipy(b)).magnitude()
    np.testing.assert_allclose(ang, ref, atol=1e-7)
    np.testing.assert_allclose(quat.angle_between(a, -b), ang, atol=1e-12)
    np.testing.assert_allclose(quat.angle_between(-a, b), ang, atol=1e-12)
    np.testing.assert_allclose(quat.angle_between(a, a), 0.0, atol=1e-7)
    np.testing.assert_allclose(quat.angle_between(a, -a), 0.0, atol=1e-7)
    assert ((ang >= 0) & (ang <= np.pi)).all()


def test_angle_between_known_value():
    a = quat.identity()
    b = quat.from_rotvec([0.0, 0.0, 0.5])
    assert quat.angle_between(a, b) == pytest.approx(0.5, abs=1e-12)


def test_slerp_endpoints_and_midpoint(rng):
    a, b = random_quats(rng, 100), random_quats(rng, 100)
    assert same_rotation(quat.slerp(a, b, 0.0), a)
    assert same_rotation(quat.slerp(a, b, 1.0), b)
    mid = quat.slerp(a, b, 0.5)
    half = 0.5 * quat.angle_between(a, b)
    np.testing.assert_allclose(quat.angle_between(a, mid), half, atol=1e-7)
    np.testing.assert_allclose(quat.angle_between(mid, b), half, atol=1e-7)


def test_slerp_takes_short_arc_and_matches_scipy():
    a = quat.identity()
    b = -quat.from_rotvec([0.0, 0.0, 1.0])           # same rotation as +, opposite sign
    mid = quat.slerp(a, b, 0.5)
    assert quat.angle_between(mid, quat.from_rotvec([0, 0, 0.5])) < 1e-12
    from scipy.spatial.transform import Slerp

    ref = Slerp([0.0, 1.0], to_scipy(np.stack([a, -b])))([0.25])
    assert quat.angle_between(quat.slerp(a, b, 0.25), from_scipy(ref)[0]) < 1e-9


def test_slerp_identical_inputs_are_stable():
    a = quat.from_rotvec([0.1, 0.2, 0.3])
    out = quat.slerp(a, a, np.linspace(0, 1, 5))
    assert np.isfinite(out).all()
    assert (quat.angle_between(out, a) < 1e-7).all()


def test_canonical_and_normalize():
    q = np.array([[-0.5, 0.5, 0.5, 0.5], [0.5, -0.5, 0.5, 0.5]])
    c = quat.canonical(q)
    assert (c[:, 0] >= 0).all()
    assert same_rotation(c, q)
    np.testing.assert_allclose(np.linalg.norm(quat.normalize(3 * q), axis=-1), 1.0)
