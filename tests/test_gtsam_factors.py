"""GTSAM factors of Eq. 38: zero at the truth, Jacobians vs GTSAM's numerical derivatives, the
per-frame (vectorised, robust inside) layout against the per-feature factors, FOE at infinity."""
import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import A, T, W
from gtsam.utils.numerical_derivative import (numericalDerivative11, numericalDerivative21,
                                              numericalDerivative22)

from vgraph.factors import flow_model as fm
from vgraph.factors import frames
from vgraph.factors import gtsam_factors as gf

R_NOSE = frames.body_from_paper(frames.R_BODY_CAMERA_NOSE)


def _tilted(pitch_down_deg):
    """R_body_paper of a camera pitched down from the nose by ``pitch_down_deg``."""
    a = np.deg2rad(pitch_down_deg)
    Ry = np.array([[np.cos(a), 0, -np.sin(a)], [0, 1, 0], [np.sin(a), 0, np.cos(a)]])
    return Ry @ R_NOSE


def _features(rng, R, n=20, alpha=0.08, beta=-0.05, noise=0.0):
    """Features of one frame (paper image axes) with their truth, body axes."""
    mu, nu = rng.uniform(-0.4, 0.4, n), rng.uniform(-0.5, 0.5, n)
    depth = rng.uniform(20, 300, n)
    omega = rng.normal(scale=0.6, size=3)
    d_body = frames.velocity_direction_from_wind_angles(alpha, beta)
    mu_dot, nu_dot = fm.optical_flow(mu, nu, R.T @ omega, R.T @ (100 * d_body), depth)
    mu_dot = mu_dot + rng.normal(scale=noise, size=n)
    nu_dot = nu_dot + rng.normal(scale=noise, size=n)
    return (mu, nu, mu_dot, nu_dot), omega, R.T @ d_body


def _jacobian(factor, values):
    """(A, b) of a factor linearised at ``values`` (with a unit-sigma model, A is the Jacobian)."""
    return factor.linearize(values).jacobian()


def _values(omega, t):
    v = gtsam.Values()
    v.insert(W(0), omega)
    v.insert(T(0), gtsam.Unit3(t))
    return v


@pytest.mark.parametrize("whiten", [True, False])
@pytest.mark.parametrize("pitch_deg", [0.0, 25.0, 90.0])
def test_rates_foe_factor_zero_at_truth_and_jacobians(whiten, pitch_deg):
    rng = np.random.default_rng(0)
    R = _tilted(pitch_deg)
    meas, omega, t = _features(rng, R, n=6)
    unit = gtsam.Unit3(t)
    for i in range(6):
        m = [x[i] for x in meas]
        f = gf.rates_foe_factor(W(0), T(0), *m, R, gtsam.noiseModel.Unit.Create(1), whiten)
        assert abs(f.unwhitenedError(_values(omega, t))[0]) < 1e-10
        # away from the truth, check the Jacobians
        w1 = omega + rng.normal(scale=0.05, size=3)
        u1 = unit.retract(rng.normal(scale=0.05, size=2))

        def err(w, u):
            return f.unwhitenedError(_values(w, u.point3()))

        Hw, Hu = numericalDerivative21(err, w1, u1), numericalDerivative22(err, w1, u1)
        J, _ = _jacobian(f, _values(w1, u1.point3()))
        assert J.shape == (1, 5)
        np.testing.assert_allclose(J[:, :3], Hw, atol=1e-7)
        np.testing.assert_allclose(J[:, 3:], Hu, atol=1e-7)


def test_foe_at_infinity_is_ordinary_on_the_sphere():
    """A side-looking camera (FOE at infinity, t3 = 0): finite residuals, full-rank Jacobian."""
    rng = np.random.default_rng(1)
    R = _tilted(90.0)
    meas, omega, t = _features(rng, R, n=30, alpha=0.0, beta=0.0)
    assert abs(t[2]) < 1e-12
    f = gf.rates_foe_frame_factor(W(0), T(0), *meas, R, 1.0, whiten=True)
    v = _values(omega, t)
    np.testing.assert_allclose(f.unwhitenedError(v), 0.0, atol=1e-10)
    J, _ = _jacobian(f, v)
    assert np.all(np.isfinite(J)) and np.linalg.matrix_rank(J) == 5


@pytest.mark.parametrize("whiten", [True, False])
def test_wind_angle_factor_jacobian(whiten):
    rng = np.random.default_rng(2)
    R = _tilted(20.0)
    (mu, nu, mu_dot, nu_dot), omega, t = _features(rng, R, n=5)
    mu_R, nu_R = fm.rotational_flow(mu, nu, R.T @ omega)
    mu_T, nu_T = mu_dot - mu_R, nu_dot - nu_R
    for i in range(5):
        f = gf.wind_angle_factor(A(0), mu[i], nu[i], mu_T[i], nu_T[i], R,
                                 gtsam.noiseModel.Unit.Create(1), whiten)

        def err(ab):
            v = gtsam.Values()
            v.insert(A(0), ab)
            return f.unwhitenedError(v)

        assert abs(err(np.array([0.08, -0.05]))[0]) < 1e-10
        ab1 = np.array([0.08, -0.05]) + rng.normal(scale=0.1, size=2)
        v = gtsam.Values()
        v.insert(A(0), ab1)
        J, _ = _jacobian(f, v)
        assert J.shape == (1, 2)
        np.testing.assert_allclose(J, numericalDerivative11(err, ab1), atol=1e-7)


def test_direction_between_factor_jacobians():
    p = gtsam.Unit3(np.array([0.1, -0.2, 1.0]))
    q = p.retract(np.array([0.03, -0.02]))
    f = gf.direction_between_factor(T(0), T(1), 1.0)

    def err(a, b):
        v = gtsam.Values()
        v.insert(T(0), a)
        v.insert(T(1), b)
        return f.unwhitenedError(v)

    v = gtsam.Values()
    v.insert(T(0), p)
    v.insert(T(1), q)
    J, _ = _jacobian(f, v)
    np.testing.assert_allclose(J[:, :2], numericalDerivative21(err, p, q), atol=1e-7)
    np.testing.assert_allclose(J[:, 2:], numericalDerivative22(err, p, q), atol=1e-7)
    assert np.allclose(err(p, p), 0.0)
    assert np.linalg.norm(err(p, q)) > 0.01


@pytest.mark.parametrize("kernel", ["huber", "cauchy"])
def test_robust_weights_match_gtsam_kernels(kernel):
    r = np.linspace(-8, 8, 33)
    m = (gtsam.noiseModel.mEstimator.Huber if kernel == "huber"
         else gtsam.noiseModel.mEstimator.Cauchy).Create(1.5)
    np.testing.assert_allclose(gf.robust_weights(r, kernel, 1.5), [m.weight(x) for x in r],
                               rtol=1e-12)
    np.testing.assert_allclose(gf.robust_loss(r, kernel, 1.5), [m.loss(x) for x in r], rtol=1e-12)


def _graph(factors):
    graph = gtsam.NonlinearFactorGraph()
    for f in factors:
        graph.add(f)
    return graph


def _hessian(factors, keys, values):
    """Information matrix and gradient (the augmented Hessian without its constant corner)."""
    ordering = gtsam.Ordering()
    for k in keys:
        ordering.push_back(k)
    H = _graph(factors).linearize(values).augmentedHessian(ordering)
    H[-1, -1] = 0.0
    return H


@pytest.mark.parametrize("kernel", [None, "huber", "cauchy"])
@pytest.mark.parametrize("whiten", [True, False])
def test_frame_factor_linearises_as_per_feature_factors(kernel, whiten):
    """Vectorised factor == per-feature robust factors: same information matrix, gradient and
    error (the kernels' total loss)."""
    rng = np.random.default_rng(4)
    R = _tilted(25.0)
    meas, omega, t = _features(rng, R, n=25, noise=0.01)
    meas = list(meas)
    meas[2] = meas[2] + np.where(np.arange(25) < 3, 0.5, 0.0)  # three outliers
    sigma = 0.01
    v = _values(omega + 0.02, t)
    noise = gf.noise_model(sigma, kernel, 1.345)
    per_feature = [gf.rates_foe_factor(W(0), T(0), *[x[i] for x in meas], R, noise, whiten)
                   for i in range(25)]
    frame = gf.rates_foe_frame_factor(W(0), T(0), *meas, R, sigma, kernel, 1.345, whiten)
    np.testing.assert_allclose(_hessian([frame], [W(0), T(0)], v),
                               _hessian(per_feature, [W(0), T(0)], v), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(frame.error(v), _graph(per_feature).error(v), rtol=1e-12)
    # stage two
    mu_R, nu_R = fm.rotational_flow(meas[0], meas[1], R.T @ omega)
    mu_T, nu_T = meas[2] - mu_R, meas[3] - nu_R
    va = gtsam.Values()
    va.insert(A(0), np.array([0.1, -0.03]))
    per_feature = [gf.wind_angle_factor(A(0), meas[0][i], meas[1][i], mu_T[i], nu_T[i], R, noise,
                                        whiten) for i in range(25)]
    frame = gf.wind_angle_frame_factor(A(0), meas[0], meas[1], mu_T, nu_T, R, sigma, kernel,
                                       1.345, whiten)
    np.testing.assert_allclose(_hessian([frame], [A(0)], va), _hessian(per_feature, [A(0)], va),
                               rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(frame.error(va), _graph(per_feature).error(va), rtol=1e-12)


@pytest.mark.parametrize("kernel", [None, "huber", "cauchy"])
@pytest.mark.parametrize("whiten", [True, False])
def test_stacked_frames_linearise_as_frame_factors(kernel, whiten):
    """StackedRatesFoe's factors == one rates_foe_frame_factor per frame: same rows, Jacobians
    and error, whether the cache is fresh, reused (error then linearize at one Values), stale
    (some frames moved) or bypassed (a Values without every frame's keys)."""
    rng = np.random.default_rng(5)
    R = _tilted(25.0)
    stacked = gf.StackedRatesFoe(R, kernel, 1.345, whiten)
    alone, ours, values, keys = [], [], gtsam.Values(), []
    for m in range(4):
        n = 10 + 5 * m  # frames of different sizes
        meas, omega, t = _features(rng, R, n=n, noise=0.01)
        meas = list(meas)
        meas[2] = meas[2] + np.where(np.arange(n) < 2, 0.5, 0.0)  # outliers
        sigma = rng.uniform(0.005, 0.02, n)
        alone.append(gf.rates_foe_frame_factor(W(m), T(m), *meas, R, sigma, kernel, 1.345,
                                               whiten))
        keys += [W(m), T(m)]
        values.insert(W(m), omega + rng.normal(scale=0.02, size=3))
        values.insert(T(m), gtsam.Unit3(t + rng.normal(scale=0.05, size=3)))
        ours.append(stacked.factor(W(m), T(m), *meas, sigma))

    def check(v, keys_v):
        np.testing.assert_allclose(_graph(ours).error(v), _graph(alone).error(v), rtol=1e-12)
        np.testing.assert_allclose(_hessian(ours, keys_v, v), _hessian(alone, keys_v, v),
                                   rtol=1e-9, atol=1e-9)

    check(values, keys)
    check(values, keys)  # cached rows
    moved = gtsam.Values(values)
    moved.update(W(2), values.atVector(W(2)) + 0.01)  # one frame moved: the cache is stale
    check(moved, keys)
    # the summed error without the callbacks, then a linearisation from the rows it cached
    np.testing.assert_allclose(stacked.cost(values), _graph(alone).error(values), rtol=1e-12)
    np.testing.assert_allclose(_hessian(ours, keys, values), _hessian(alone, keys, values),
                               rtol=1e-9, atol=1e-9)
    # a Values holding frame 1 alone: that frame computed by itself
    one = gtsam.Values()
    one.insert(W(1), values.atVector(W(1)))
    one.insert(T(1), values.atUnit3(T(1)))
    np.testing.assert_allclose(ours[1].error(one), alone[1].error(one), rtol=1e-12)
    np.testing.assert_allclose(_hessian([ours[1]], [W(1), T(1)], one),
                               _hessian([alone[1]], [W(1), T(1)], one), rtol=1e-9, atol=1e-9)


def test_bad_input_is_reported():
    with pytest.raises(ValueError, match="robust kernel"):
        gf.noise_model(1.0, "tukey")
    with pytest.raises(ValueError, match="sigma"):
        gf.noise_model(-1.0)
    with pytest.raises(ValueError, match="one length"):
        gf.rates_foe_frame_factor(W(0), T(0), np.zeros(3), np.zeros(2), np.zeros(3), np.zeros(3),
                                  R_NOSE, 1.0)
    with pytest.raises(ValueError, match="R_body_paper"):
        gf.rates_foe_factor(W(0), T(0), 0.0, 0.0, 0.0, 0.0, np.eye(2), gf.noise_model(1.0))


def _translational(meas, omega_body, R):
    mu, nu, mu_dot, nu_dot = meas
    rot = fm.rotational_flow_matrix(mu, nu) @ (R.T @ omega_body)
    return mu, nu, mu_dot - rot[:, 0], nu_dot - rot[:, 1]


def test_wind_feature_sigmas_match_monte_carlo():
    """Per-feature sigma of the flow-line residual with rate uncertainty: the predicted sigma
    matches the spread of residuals over 4000 draws of flow noise and rate error within 5%."""
    rng = np.random.default_rng(0)
    R = _tilted(25.0)
    meas, omega, t = _features(rng, R, n=15)
    L = np.diag([0.02, 0.01, 0.015]) @ np.array([[1, 0.3, 0], [0, 1, 0.2], [0, 0, 1]])
    C_body = L @ L.T
    sigma_flow = 0.01
    pred = gf.wind_feature_sigmas(*_translational(meas, omega, R), t, sigma_flow, R.T @ C_body @ R)
    draws = []
    for _ in range(4000):
        d = L @ rng.normal(size=3)
        mu, nu, mu_T, nu_T = _translational(meas, omega + d, R)
        mu_T = mu_T + rng.normal(scale=sigma_flow, size=mu.size)
        nu_T = nu_T + rng.normal(scale=sigma_flow, size=mu.size)
        draws.append(gf.foe_residual(mu, nu, mu_T, nu_T, np.zeros(3), t, whiten=True))
    np.testing.assert_allclose(np.std(draws, axis=0), pred, rtol=0.05)
    assert np.all(pred > sigma_flow)  # the rate error adds to every feature
    with pytest.raises(ValueError, match="rate_covariance_cam"):
        gf.wind_feature_sigmas(*meas, t, sigma_flow, np.eye(2))


def test_raw_residual_sigma_matches_monte_carlo():
    """One sigma for a frame's raw Eq. 38 residuals: the RMS over the frame's features of the
    residual noise that flow noise gives (4000 draws), within 3%."""
    rng = np.random.default_rng(2)
    R = _tilted(25.0)
    (mu, nu, mu_dot, nu_dot), omega, t = _features(rng, R, n=15)
    sigma_flow = 0.01
    clean = gf.foe_residual(mu, nu, mu_dot, nu_dot, R.T @ omega, t)
    draws = [gf.foe_residual(mu, nu, mu_dot + rng.normal(scale=sigma_flow, size=mu.size),
                             nu_dot + rng.normal(scale=sigma_flow, size=mu.size), R.T @ omega, t)
             - clean for _ in range(4000)]
    rms = float(np.sqrt(np.mean(np.square(draws))))
    assert gf.raw_residual_sigma(mu, nu, t, sigma_flow) == pytest.approx(rms, rel=0.03)


def _fit_angles(features, R, sigma, angles0):
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gf.wind_angle_frame_factor(A(0), *features, R, sigma))
    v = gtsam.Values()
    v.insert(A(0), angles0)
    p = gtsam.LevenbergMarquardtParams()
    p.setRelativeErrorTol(1e-14)
    p.setAbsoluteErrorTol(1e-16)
    return gtsam.LevenbergMarquardtOptimizer(graph, v, p).optimize().atVector(A(0))


def test_wind_angle_fit_information_is_the_frame_factors_hessian():
    """J_a^T W J_a of the flow-line fit equals the Hessian GTSAM builds from the frame's
    factor (Huber kernel, a few features made outliers so the weights are not all 1)."""
    rng = np.random.default_rng(2)
    R = _tilted(10.0)
    meas, omega, t = _features(rng, R, n=40, noise=0.002)
    features = list(_translational(meas, omega, R))
    features[2] = features[2].copy()
    features[2][:4] += 0.05  # outliers: Huber weights below 1
    sigma = 0.002
    angles = np.array(frames.wind_angles_from_velocity(R @ t), dtype=float) + 0.01
    _, info = gf.wind_angle_rate_sensitivity(*features, R, angles, sigma, "huber", 1.345,
                                             return_information=True)
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gf.wind_angle_frame_factor(A(0), *features, R, sigma, "huber", 1.345))
    v = gtsam.Values()
    v.insert(A(0), angles)
    ordering = gtsam.Ordering()
    ordering.push_back(A(0))
    hessian, _ = graph.linearize(v).hessian(ordering)
    np.testing.assert_allclose(info, hessian, rtol=1e-9)
    _, plain = gf.wind_angle_rate_sensitivity(*features, R, angles, sigma,
                                              return_information=True)
    assert not np.allclose(plain, info, rtol=1e-3)  # the outliers' weights do count


def test_wind_angle_rate_sensitivity_matches_refit():
    """d(alpha, beta)/d(omega): refitting the frame's angles after a small rate error moves them
    by G d (central differences of the refit, 2% of the largest entry)."""
    rng = np.random.default_rng(1)
    R = _tilted(10.0)
    meas, omega, t = _features(rng, R, n=40, noise=0.002)
    sigma = 0.002
    angles0 = np.array(frames.wind_angles_from_velocity(R @ t), dtype=float)
    base = _fit_angles(_translational(meas, omega, R), R, sigma, angles0)
    G = gf.wind_angle_rate_sensitivity(*_translational(meas, omega, R), R, base, sigma)
    eps = 1e-5
    num = np.column_stack([
        (_fit_angles(_translational(meas, omega + eps * e, R), R, sigma, base)
         - _fit_angles(_translational(meas, omega - eps * e, R), R, sigma, base)) / (2 * eps)
        for e in np.eye(3)])
    assert np.max(np.abs(G)) > 0.1
    np.testing.assert_allclose(G, num, atol=0.02 * np.max(np.abs(num)))
