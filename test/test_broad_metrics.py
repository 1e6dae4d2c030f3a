"""BROAD's metrics in ukf_orientation.core.data.evaluation (broad_errors, broad_metrics,
inclination_nees) against hand-computed cases."""
import numpy as np
import pytest

from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.data.evaluation import (broad_errors, broad_metrics,
                                                  inclination_nees)


def _about(axis, deg):
    return quat.from_rotvec(np.radians(deg) * np.asarray(axis, dtype=float))


def _truth(n=50, seed=1):
    return quat.normalize(np.random.default_rng(seed).normal(size=(n, 4)))


def test_a_pure_heading_offset_is_no_inclination_error():
    q_true = _truth()
    q_est = quat.multiply(_about([0, 0, 1], 30.0), q_true)       # world-side yaw
    incl, heading, total = broad_errors(q_est, q_true)
    np.testing.assert_allclose(incl, 0.0, atol=1e-6)
    np.testing.assert_allclose(np.degrees(heading), 30.0, atol=1e-9)
    np.testing.assert_allclose(np.degrees(total), 30.0, atol=1e-9)
    m = broad_metrics(q_est, q_true)
    assert m.inclination < 1e-4 and abs(m.heading - 30.0) < 1e-9 and m.samples == 50


def test_a_known_tilt_gives_that_tilt_whatever_the_heading():
    q_true = _truth()
    tilt = _about([1, 0, 0], 5.0)
    for yaw in (0.0, 40.0, 170.0):
        q_est = quat.multiply(quat.multiply(_about([0, 0, 1], yaw), tilt), q_true)
        incl, _, _ = broad_errors(q_est, q_true)
        np.testing.assert_allclose(np.degrees(incl), 5.0, atol=1e-9)
    q_est = quat.multiply(tilt, q_true)
    _, heading, total = broad_errors(q_est, q_true)
    np.testing.assert_allclose(heading, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.degrees(total), 5.0, atol=1e-9)
    # the sign of q does not matter
    incl, _, _ = broad_errors(-q_est, q_true)
    np.testing.assert_allclose(np.degrees(incl), 5.0, atol=1e-9)


def test_the_rmse_skips_lost_truth_and_uses_the_mask_only():
    q_true = _truth(10)
    q_est = q_true.copy()
    q_est[:4] = quat.multiply(_about([0, 1, 0], 3.0), q_true[:4])     # 3° on samples 0-3
    q_est[4:6] = quat.multiply(_about([0, 1, 0], 50.0), q_true[4:6])  # 50° where truth lost
    q_true[4:6] = np.nan
    mask = np.zeros(10, bool)
    mask[:8] = True                               # samples 8, 9 (0° error) not scored
    m = broad_metrics(q_est, q_true, mask)
    assert m.samples == 6                          # 8 masked in, 2 without truth
    assert abs(m.inclination - np.sqrt(4 * 9.0 / 6)) < 1e-6
    with pytest.raises(ValueError, match="no sample to score"):
        broad_metrics(q_est, q_true, np.zeros(10, bool))
    with pytest.raises(ValueError, match="mask must have shape"):
        broad_metrics(q_est, q_true, np.ones(3, bool))
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        broad_errors(q_est[:, :3], q_true)


def test_inclination_nees_by_hand_and_blind_to_heading():
    q_true = _truth(4)
    sx, sy = np.radians(1.0), np.radians(2.0)
    cov = np.tile(np.diag([sx ** 2, sy ** 2, 1e4]), (4, 1, 1))     # heading: no idea
    cov[:, 0, 2] = cov[:, 2, 0] = 0.5 * sx * 100.0                 # a tilt-heading coupling
    theta = np.radians(3.0)
    for yaw in (0.0, 60.0):
        # the estimate's world frame turned by `yaw` about z, and 3° of tilt about x:
        # in the estimate's world axes the tilt error is 3° about Rz(yaw)·x
        q_est = quat.multiply(_about([0, 0, 1], yaw),
                              quat.multiply(_about([1, 0, 0], 3.0), q_true))
        nees = inclination_nees(q_est, cov, q_true)
        axis = np.array([np.cos(np.radians(yaw)), np.sin(np.radians(yaw))])
        d = theta * axis
        want = d @ np.linalg.inv(cov[0, :2, :2]) @ d
        np.testing.assert_allclose(nees, want, rtol=1e-9)
    # a pure heading error costs nothing
    q_est = quat.multiply(_about([0, 0, 1], 90.0), q_true)
    np.testing.assert_allclose(inclination_nees(q_est, cov, q_true), 0.0, atol=1e-12)
    q_true[1] = np.nan
    assert np.isnan(inclination_nees(q_est, cov, q_true)[1])
    with pytest.raises(ValueError, match="cov must have shape"):
        inclination_nees(q_est, cov[:2], q_true)


def test_inclination_nees_of_honest_gaussian_errors_averages_two():
    rng = np.random.default_rng(3)
    n = 20000
    q_true = _truth(n, seed=4)
    L = np.radians([[1.0, 0.0, 0.0], [0.6, 0.8, 0.0], [0.3, -0.2, 2.0]])
    cov = np.tile(L @ L.T, (n, 1, 1))
    delta = rng.normal(size=(n, 3)) @ L.T
    # the estimate's world frame is the truth's turned by any heading, and in it the
    # truth is exp(δ) ⊗ q_est with δ ~ N(0, cov)
    q_est = quat.multiply(quat.from_rotvec(-delta),
                          quat.multiply(_about([0, 0, 1], 25.0), q_true))
    nees = inclination_nees(q_est, cov, q_true)
    assert abs(nees.mean() - 2.0) < 0.06


def test_two_sided_alignment_finds_both_constant_rotations():
    """An estimate off by a world rotation G (12°) and a body rotation M (0.8°) of a moving
    body, plus 0.05° of noise: both are found, and what is left is the noise."""
    from ukf_orientation.core.data.evaluation import two_sided_alignment

    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 20.0, 2000)
    truth = quat.from_rotvec(np.stack([0.6 * np.sin(0.7 * t), 0.4 * np.cos(0.5 * t),
                                       1.3 * t], axis=1))
    g = quat.from_rotvec([0.1, -0.15, 0.05])
    m = quat.from_rotvec(np.radians([0.5, -0.6, 0.2]))
    noise = quat.from_rotvec(rng.normal(0.0, np.radians(0.05) / np.sqrt(3), (t.size, 3)))
    est = quat.multiply(quat.multiply(quat.conjugate(g), quat.multiply(truth, noise)),
                        quat.conjugate(m))
    g_fit, m_fit, ang = two_sided_alignment(est, truth)
    assert np.degrees(quat.angle_between(g_fit, g)) < 0.01
    assert np.degrees(quat.angle_between(m_fit, m)) < 0.01
    assert np.degrees(np.sqrt(np.mean(ang ** 2))) < 0.06


def test_tilt_mounting_is_found_through_gravity_and_ignores_heading():
    """A tilting body whose estimate is off by a body rotation M (1.1°, the ESE650
    accelerometer–Vicon disagreement) and drifts in heading by 20° (a 6-D filter): the
    tilt fit finds M and leaves the tilt at the noise, though the heading error is large
    (the fit of the total angle would let the heading pull it)."""
    from ukf_orientation.core.data.evaluation import tilt_angle, tilt_mounting

    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 20.0, 2000)
    truth = quat.from_rotvec(np.stack([0.6 * np.sin(0.7 * t), 0.4 * np.cos(0.5 * t),
                                       1.3 * t], axis=1))
    m = quat.from_rotvec(np.radians([0.8, -0.7, 0.2]))
    drift = quat.from_rotvec(np.stack([0 * t, 0 * t, np.radians(1.0) * t], axis=1))
    noise = quat.from_rotvec(rng.normal(0.0, np.radians(0.05) / np.sqrt(3), (t.size, 3)))
    est = quat.multiply(quat.multiply(drift, quat.multiply(truth, noise)), quat.conjugate(m))
    assert np.degrees(np.sqrt(np.mean(tilt_angle(est, truth) ** 2))) > 0.9
    fit = tilt_mounting(est, truth)
    fixed = np.degrees(np.sqrt(np.mean(tilt_angle(quat.multiply(est, fit), truth) ** 2)))
    assert fixed < 0.06
    # the part of M about the body's mean up is not seen by gravity: compare the tilt parts
    up = np.array([0.0, 0.0, 1.0])
    assert np.degrees(np.arccos(np.clip(quat.rotate(fit, up) @ quat.rotate(m, up), -1, 1))) \
        < 0.02
