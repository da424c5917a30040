"""Long-baseline factors: kinematics and track coplanarity against simulated truth and
numerical derivatives."""
import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import numericalDerivative11

from vgraph.datasets.synthetic import make_synthetic_log
from vgraph.factors import frames
from vgraph.factors import track_factors as tf


def _values(pairs):
    v = gtsam.Values()
    for key, x in pairs:
        v.insert(key, x)
    return v


def _check_factor_jacobians(factor, xs, atol=1e-7):
    """Every block of ``factor``'s linearisation at ``xs`` against central differences."""
    keys = list(range(1, len(xs) + 1))
    A = factor.linearize(_values(zip(keys, xs))).jacobian()[0]
    col = 0
    for i, x0 in enumerate(xs):
        def f(x, i=i):
            ys = list(xs)
            ys[i] = x
            return factor.unwhitenedError(_values(zip(keys, ys)))
        N = numericalDerivative11(f, x0)
        np.testing.assert_allclose(A[:, col:col + N.shape[1]], N, atol=atol)
        col += N.shape[1]
    assert col == A.shape[1]


def test_rotation_increment_integrates_linear_rates_to_third_order():
    rng = np.random.default_rng(0)
    wa, wb, dt = rng.normal(size=3), rng.normal(size=3), 0.05
    R, n = np.eye(3), 4000
    for m in range(n):  # midpoint rule of R' = R [w]x, w linear in time
        R = R @ gtsam.Rot3.Expmap((wa + (wb - wa) * (m + 0.5) / n) * dt / n).matrix()
    exact = gtsam.Rot3.Logmap(gtsam.Rot3(R))
    theta, _, _ = tf.rotation_increment(wa, wb, dt)
    trapezoid = 0.5 * dt * (wa + wb)
    assert np.linalg.norm(theta - exact) < 1e-6
    assert np.linalg.norm(trapezoid - exact) > 100 * np.linalg.norm(theta - exact)


def test_kinematics_jacobians_match_numerical_derivatives():
    rng = np.random.default_rng(1)
    Ra, Rb = gtsam.Rot3.Expmap(rng.normal(size=3)), gtsam.Rot3.Expmap(rng.normal(size=3))
    wa, wb = rng.normal(size=3), rng.normal(size=3)
    _check_factor_jacobians(tf.attitude_kinematics_factor(1, 2, 3, 4, 0.05, 1.0),
                            [Ra, Rb, wa, wb])
    R_bp = gtsam.Rot3.Expmap(rng.normal(size=3)).matrix()
    xs = [rng.normal(size=3), rng.normal(size=3), Ra, Rb, gtsam.Unit3(rng.normal(size=3)),
          gtsam.Unit3(rng.normal(size=3)), np.array([120.0]), np.array([95.0])]
    _check_factor_jacobians(tf.position_kinematics_factor(*range(1, 9), 0.05, R_bp, 1.0), xs,
                            atol=1e-6)


def test_stacked_kinematics_match_the_factor_and_numerical_derivatives():
    """StackedAttitudeKinematics' steps == attitude_kinematics_factor's (error and every
    Jacobian block), at tiny, ordinary and large step rotations, fresh and cached; each block
    against central differences; a Values without every step's keys still works."""
    rng = np.random.default_rng(2)
    stacked = tf.StackedAttitudeKinematics()
    values, plain, ours = gtsam.Values(), [], []
    R = gtsam.Rot3.Expmap(rng.normal(size=3))
    values.insert(100, R)
    values.insert(200, rng.normal(size=3))
    for m, angle in enumerate([1e-9, 1e-5, 0.02, 0.7, 2.5]):
        axis = rng.normal(size=3)
        R = R.compose(gtsam.Rot3.Expmap(angle * axis / np.linalg.norm(axis)))
        values.insert(101 + m, R)
        values.insert(201 + m, rng.normal(size=3))
        keys = (100 + m, 101 + m, 200 + m, 201 + m)
        dt, sigma = 0.03 + 0.01 * m, 0.1 + m
        plain.append(tf.attitude_kinematics_factor(*keys, dt, sigma))
        ours.append(stacked.factor(*keys, dt, sigma))
    for _ in range(2):  # computed, then read from the cache
        for a, b in zip(plain, ours):
            np.testing.assert_allclose(b.unwhitenedError(values), a.unwhitenedError(values),
                                       rtol=1e-9, atol=1e-12)
            Ja, Jb = a.linearize(values).jacobian()[0], b.linearize(values).jacobian()[0]
            np.testing.assert_allclose(Jb, Ja, rtol=1e-8, atol=1e-9)
    # the summed error without the callbacks, as the factors' graph sums it
    plain_graph = gtsam.NonlinearFactorGraph()
    for a in plain:
        plain_graph.add(a)
    np.testing.assert_allclose(stacked.cost(values), plain_graph.error(values), rtol=1e-9)
    m = 2
    xs = [values.atRot3(100 + m), values.atRot3(101 + m), values.atVector(200 + m),
          values.atVector(201 + m)]
    subset = _values(zip((100 + m, 101 + m, 200 + m, 201 + m), xs))  # the other steps' absent
    np.testing.assert_allclose(ours[m].unwhitenedError(subset),
                               plain[m].unwhitenedError(subset), rtol=1e-12)
    single = tf.StackedAttitudeKinematics()
    _check_factor_jacobians(single.factor(1, 2, 3, 4, 0.05, 1.0), xs)


def test_kinematics_vanish_on_a_simulated_flight():
    log = make_synthetic_log(n_frames=6, n_points=50)
    R_bp, dt = log.camera.R_body_paper, log.frame_t_s[1] - log.frame_t_s[0]
    R = [gtsam.Rot3(m) for m in log.R_ned_body]
    for k in range(5):
        wa, wb = log.omega_body(log.frame_t_s[k]), log.omega_body(log.frame_t_s[k + 1])
        theta, _, _ = tf.rotation_increment(wa, wb, dt)
        step = gtsam.Rot3.Logmap(R[k].between(R[k + 1]))
        # the rates are not linear within the step: the error is the trapezoid's
        # dt^3/12 |omega''|, at most 3.7e-6 rad on this flight (|p''| <= 1.2 rad/s^3)
        assert np.linalg.norm(step - theta) < 4e-6


def _tracks_at(log, frame):
    """Unit bearings (body axes) of the tracks seen at ``frame``, from their pixels."""
    tr = log.tracks
    at = np.asarray(tr["frame"]) == frame
    px = np.column_stack([np.asarray(tr["x_px"])[at], np.asarray(tr["y_px"])[at]])
    mu, nu = frames.paper_from_normalised_cv(*log.camera.normalise(px))
    m = np.column_stack([mu, nu, np.ones_like(mu)])
    u = (m / np.linalg.norm(m, axis=1)[:, None]) @ log.camera.R_body_paper.T
    return np.asarray(tr["track_id"])[at], u


@pytest.mark.parametrize("lag", [1, 20])
def test_coplanarity_vanishes_for_projected_static_points(lag):
    log = make_synthetic_log(n_frames=25, n_points=80)
    ids_i, u_i = _tracks_at(log, 2)
    ids_j, u_j = _tracks_at(log, 2 + lag)
    common, a, b = np.intersect1d(ids_i, ids_j, return_indices=True)
    assert len(common) > 30
    R_i, R_j = log.R_ned_body[2], log.R_ned_body[2 + lag]
    p_i, p_j = log.position_ned[2], log.position_ned[2 + lag]
    e, _ = tf.coplanarity_residual(R_i, p_i, R_j, p_j, u_i[a], u_j[b])
    np.testing.assert_allclose(e, 0.0, atol=1e-9)
    # a chord turned by 1 deg puts the rays off their planes
    turn = gtsam.Rot3.Expmap(np.deg2rad([0.0, 0.0, 1.0])).matrix()
    e_off, _ = tf.coplanarity_residual(R_i, p_i, R_j, p_i + turn @ (p_j - p_i), u_i[a], u_j[b])
    assert np.median(np.abs(e_off)) > 1e-4


def test_coplanarity_jacobians_match_numerical_derivatives():
    rng = np.random.default_rng(2)
    u_i = rng.normal(size=(6, 3))
    u_j = rng.normal(size=(6, 3))
    u_i /= np.linalg.norm(u_i, axis=1)[:, None]
    u_j /= np.linalg.norm(u_j, axis=1)[:, None]
    xs = [gtsam.Rot3.Expmap(rng.normal(size=3)), rng.normal(size=3),
          gtsam.Rot3.Expmap(rng.normal(size=3)), rng.normal(size=3)]
    e, J = tf.coplanarity_residual(xs[0].matrix(), xs[1], xs[2].matrix(), xs[3], u_i, u_j, True)

    def f(i):
        def g(x):
            ys = list(xs)
            ys[i] = x
            return tf.coplanarity_residual(ys[0].matrix(), ys[1], ys[2].matrix(), ys[3],
                                           u_i, u_j)[0]
        return g
    for i in range(4):
        np.testing.assert_allclose(J[i], numericalDerivative11(f(i), xs[i]), atol=1e-8)
    # the frame factor linearises to the same rows (no kernel: unit weights)
    _check_factor_jacobians(tf.coplanarity_frame_factor(1, 2, 3, 4, u_i, u_j, 1.0), xs)


def test_coplanarity_sigma_predicts_the_spread_under_bearing_noise():
    log = make_synthetic_log(n_frames=21, n_points=60)
    ids_i, u_i = _tracks_at(log, 0)
    ids_j, u_j = _tracks_at(log, 20)
    _, a, b = np.intersect1d(ids_i, ids_j, return_indices=True)
    u_i, u_j = u_i[a], u_j[b]
    args = (log.R_ned_body[0], log.position_ned[0], log.R_ned_body[20], log.position_ned[20])
    s_b = 1e-3
    predicted = tf.coplanarity_sigma(*args, u_i, u_j, s_b)
    rng = np.random.default_rng(3)

    def noisy(u):
        x = u + s_b * rng.normal(size=u.shape)
        return x / np.linalg.norm(x, axis=1)[:, None]
    samples = np.array([tf.coplanarity_residual(*args, noisy(u_i), noisy(u_j))[0]
                        for _ in range(2000)])
    # the noise is isotropic in 3-D, so perpendicular to each ray it has std s_b per axis
    np.testing.assert_allclose(samples.std(axis=0), predicted, rtol=0.1)


def test_coplanarity_frame_factor_rejects_bad_input():
    u = np.tile([0.0, 0.0, 1.0], (4, 1))
    with pytest.raises(ValueError, match="shape"):
        tf.coplanarity_frame_factor(1, 2, 3, 4, u, u[:3], 1.0)
    with pytest.raises(ValueError, match="sigma"):
        tf.coplanarity_frame_factor(1, 2, 3, 4, u, u, 0.0)


def test_cross_rows_is_the_cross_product():
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    np.testing.assert_allclose(tf.cross_rows(a, b), np.cross(a, b), rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(tf.cross_rows(a[0], b), np.cross(a[0], b), rtol=1e-15,
                               atol=1e-15)
