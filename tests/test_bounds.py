"""The per-frame Cramér-Rao bound (vgraph.bounds, vgraph.factors.fisher) against Monte Carlo,
its Jacobians against numerical derivatives, and the graph's posterior bound against the
per-frame one and on a synthetic log."""
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import numericalDerivative11

from frame_cases import MOUNTS
from vgraph import bounds
from vgraph.factors import fisher
from vgraph.factors import flow_model as fm
from vgraph.factors import frames
from vgraph.frame.parallax import tangent_basis
from vgraph.synthetic_flow import random_frame


def _frame(seed, n, mount="pitched25", noise=0.0, depth=(30.0, 400.0)):
    rng = np.random.default_rng(seed)
    R = frames.body_from_paper(MOUNTS[mount])
    omega_body = np.array([0.4, -0.2, 0.15])
    V_body = 120.0 * frames.velocity_direction_from_wind_angles(0.08, -0.05)
    flow, d = random_frame(rng, R, omega_body, V_body, n, depth_range_m=depth, flow_noise=noise)
    return flow, d, R, omega_body, V_body


def _direction(t0, B, delta):
    v = t0 + B @ delta
    return v / np.linalg.norm(v)


def _dt_ddelta(t0, B, delta):
    v = t0 + B @ delta
    nv = np.linalg.norm(v)
    t = v / nv
    return (np.eye(3) - np.outer(t, t)) @ B / nv


def test_position_jacobian_matches_numerical():
    """d f / d p (rotational and translational parts) against central differences, 1e-7."""
    rng = np.random.default_rng(3)
    omega, t = rng.normal(size=3), np.array([0.1, -0.2, 1.0]) / np.sqrt(1.05)
    lam = 2.5
    for mu, nu in rng.uniform(-0.5, 0.5, (4, 2)):
        def flow(p):
            f_R = np.array(fm.rotational_flow(np.array([p[0]]), np.array([p[1]]), omega))
            g = np.array([p[0] * t[2] - t[0], p[1] * t[2] - t[1]])
            return f_R[:, 0] + lam * g
        num = numericalDerivative11(flow, np.array([mu, nu]))
        D = fisher.flow_position_jacobian(np.array([mu]), np.array([nu]), omega, t,
                                          np.array([lam]))[0]
        np.testing.assert_allclose(D, num, atol=1e-7)


def test_information_matches_numerical_jacobian():
    """frame_information's Jacobian (rates, tangent direction) against numerical derivatives
    of the flow model: the information built from them agrees to 1e-6 relative."""
    flow, d, R, om_b, V_b = _frame(4, 12)
    omega, V = R.T @ om_b, R.T @ V_b
    speed = np.linalg.norm(V)
    t0 = V / speed
    B = tangent_basis(t0)
    lam = speed / d
    sf, sp = 0.02, 1e-3
    info = fisher.frame_information(flow.mu, flow.nu, omega, t0, lam, B, sf, sp)
    S = fisher.feature_flow_covariance(flow.mu, flow.nu, omega, t0, lam, sf, sp)
    expect = np.zeros((5, 5))
    for i in range(len(flow)):
        m, v = flow.mu[i:i + 1], flow.nu[i:i + 1]

        def model(x):
            t = _direction(t0, B, x[3:])
            return np.concatenate(fm.optical_flow(m, v, x[:3], speed * t, d[i:i + 1]))
        J = numericalDerivative11(model, np.concatenate([omega, np.zeros(2)]))
        g = np.array([m[0] * t0[2] - t0[0], v[0] * t0[2] - t0[1]])
        Si = np.linalg.inv(S[i])
        W = Si - np.outer(Si @ g, Si @ g) / (g @ Si @ g)
        expect += J.T @ W @ J
    np.testing.assert_allclose(info, expect, rtol=1e-6, atol=1e-9 * np.abs(expect).max())


def _gn_flow_only(flow_meas, mu, nu, x0, t0, lam0, sigma, iters=4):
    """Gauss-Newton on the full model, depths free: x = (omega (3), delta (2)), lam (N)."""
    B = tangent_basis(t0)
    x, lam = x0.copy(), lam0.copy()
    n = mu.size
    A = fm.rotational_flow_matrix(mu, nu)
    for _ in range(iters):
        t = _direction(t0, B, x[3:])
        dt = _dt_ddelta(t0, B, x[3:])
        g = np.stack([mu * t[2] - t[0], nu * t[2] - t[1]], axis=1)
        pred = np.einsum("nij,j->ni", A, x[:3]) + lam[:, None] * g
        r = (flow_meas - pred).ravel() / sigma
        J = np.zeros((2 * n, 5 + n))
        J[:, :3] = A.reshape(2 * n, 3)
        dg = np.zeros((n, 2, 3))
        dg[:, 0, 0] = dg[:, 1, 1] = -1.0
        dg[:, 0, 2], dg[:, 1, 2] = mu, nu
        J[:, 3:5] = (lam[:, None, None] * (dg @ dt)).reshape(2 * n, 2)
        J[np.arange(2 * n), 5 + np.repeat(np.arange(n), 2)] = g.ravel()
        J /= sigma
        step = np.linalg.solve(J.T @ J, J.T @ r)
        x += step[:5]
        lam += step[5:]
    return x


def test_crlb_matches_monte_carlo_flow_noise():
    """Flow noise only (0.02 /s, 40 features 30-400 m, a 25-deg pitched camera): over 400
    seeded draws the sample standard deviations of the efficient solve (Gauss-Newton on the
    full model with every inverse depth free, started at the truth) match the bound's p, q, r,
    alpha, beta within 20 %."""
    sigma = 0.02
    flow, d, R, om_b, V_b = _frame(5, 40)
    omega, V = R.T @ om_b, R.T @ V_b
    speed = np.linalg.norm(V)
    t0 = V / speed
    bound, _ = bounds.frame_crlb(flow.mu, flow.nu, 1.0 / d, om_b, V_b, R, sigma)
    true = np.stack([flow.mu_dot, flow.nu_dot], axis=1)
    rng = np.random.default_rng(6)
    B = tangent_basis(t0)
    out = []
    for _ in range(400):
        meas = true + rng.normal(scale=sigma, size=true.shape)
        x = _gn_flow_only(meas, flow.mu, flow.nu, np.concatenate([omega, np.zeros(2)]), t0,
                          speed / d, sigma)
        t = _direction(t0, B, x[3:])
        out.append(np.concatenate([R @ x[:3], frames.wind_angles_from_velocity(R @ t)]))
    spread = np.std(np.array(out), axis=0, ddof=1)
    np.testing.assert_allclose(spread / bound, 1.0, atol=0.2)


def _gn_eiv(flow_meas, pos_meas, x0, t0, lam0, pos0, sf, sp, iters=4):
    """Gauss-Newton on the errors-in-variables model: rates, direction, inverse depths and the
    true positions all free; measurements flow (noise sf) and positions (noise sp)."""
    B = tangent_basis(t0)
    x, lam, pos = x0.copy(), lam0.copy(), pos0.copy()
    n = len(lam)
    for _ in range(iters):
        mu, nu = pos[:, 0], pos[:, 1]
        A = fm.rotational_flow_matrix(mu, nu)
        t = _direction(t0, B, x[3:])
        dt = _dt_ddelta(t0, B, x[3:])
        g = np.stack([mu * t[2] - t[0], nu * t[2] - t[1]], axis=1)
        pred = np.einsum("nij,j->ni", A, x[:3]) + lam[:, None] * g
        r = np.concatenate([(flow_meas - pred).ravel() / sf, (pos_meas - pos).ravel() / sp])
        J = np.zeros((4 * n, 5 + 3 * n))
        J[:2 * n, :3] = A.reshape(2 * n, 3) / sf
        dg = np.zeros((n, 2, 3))
        dg[:, 0, 0] = dg[:, 1, 1] = -1.0
        dg[:, 0, 2], dg[:, 1, 2] = mu, nu
        J[:2 * n, 3:5] = (lam[:, None, None] * (dg @ dt)).reshape(2 * n, 2) / sf
        rows = np.arange(2 * n)
        J[rows, 5 + np.repeat(np.arange(n), 2)] = g.ravel() / sf
        D = fisher.flow_position_jacobian(mu, nu, x[:3], t, lam)     # (n, 2, 2)
        for i in range(n):
            J[2 * i:2 * i + 2, 5 + n + 2 * i:5 + n + 2 * i + 2] = D[i] / sf
        J[2 * n + rows, 5 + n + rows] = 1.0 / sp
        step = np.linalg.solve(J.T @ J, J.T @ r)
        x += step[:5]
        lam += step[5:5 + n]
        pos += step[5 + n:].reshape(n, 2)
    return x


def test_crlb_errors_in_variables_matches_monte_carlo():
    """Position noise as large as the flow noise's (sigma_position = sigma_flow = 0.01, fast
    rates 1.5 rad/s and near features, so it matters: the errors-in-variables bound is above
    the flow-only one by more than 20 % in some quantity). 300 seeded draws of both noises; the
    efficient solve of the full model (positions free too, started at the truth) spreads as the
    errors-in-variables bound within 20 %."""
    sf = sp = 0.01
    rng = np.random.default_rng(7)
    R = frames.body_from_paper(MOUNTS["nose"])
    om_b = np.array([1.5, -1.0, 0.8])
    V_b = 100.0 * frames.velocity_direction_from_wind_angles(0.1, 0.05)
    flow, d = random_frame(rng, R, om_b, V_b, 30, depth_range_m=(20.0, 80.0))
    omega, V = R.T @ om_b, R.T @ V_b
    speed = np.linalg.norm(V)
    t0 = V / speed
    eiv, _ = bounds.frame_crlb(flow.mu, flow.nu, 1.0 / d, om_b, V_b, R, sf, sp)
    plain, _ = bounds.frame_crlb(flow.mu, flow.nu, 1.0 / d, om_b, V_b, R, sf, 0.0)
    assert np.max(eiv / plain) > 1.2
    true_f = np.stack([flow.mu_dot, flow.nu_dot], axis=1)
    true_p = np.stack([flow.mu, flow.nu], axis=1)
    B = tangent_basis(t0)
    out = []
    for _ in range(300):
        f = true_f + rng.normal(scale=sf, size=true_f.shape)
        p = true_p + rng.normal(scale=sp, size=true_p.shape)
        x = _gn_eiv(f, p, np.concatenate([omega, np.zeros(2)]), t0, speed / d, true_p.copy(),
                    sf, sp)
        t = _direction(t0, B, x[3:])
        out.append(np.concatenate([R @ x[:3], frames.wind_angles_from_velocity(R @ t)]))
    spread = np.std(np.array(out), axis=0, ddof=1)
    np.testing.assert_allclose(spread / eiv, 1.0, atol=0.2)


def test_crlb_degenerate_frames():
    """Fewer than five features: NaN; pure rotation (no translational flow): the angles' bound
    is inf while the rates' stays finite."""
    flow, d, R, om_b, V_b = _frame(8, 4)
    assert np.isnan(bounds.frame_crlb(flow.mu, flow.nu, 1 / d, om_b, V_b, R, 0.02)[0]).all()
    flow, d, R, om_b, V_b = _frame(8, 30)
    sig, _ = bounds.frame_crlb(flow.mu, flow.nu, np.zeros(30), om_b, V_b, R, 0.02)
    assert np.isinf(sig[3:]).all() and np.isfinite(sig[:3]).all() and (sig[:3] > 0).all()


def test_noise_conversions():
    """0.5 px uniform half-width is 0.289 px std; 0.3 px at 600 px focal and 30 fps is
    position 5e-4 and flow 5e-4 * 30 / sqrt(2) per component."""
    assert bounds.pixel_noise_std(0.5, "uniform") == pytest.approx(0.5 / np.sqrt(3))
    assert bounds.pixel_noise_std(0.5, "gaussian") == 0.5
    sf, sp = bounds.normalised_noise(0.3, 600.0, 1 / 30)
    assert sp == pytest.approx(5e-4) and sf == pytest.approx(5e-4 * 30 / np.sqrt(2))


def _log_truths(n_frames=12, n_points=60, seed=1):
    from vgraph.datasets.synthetic import make_synthetic_log
    from vgraph.flow import log_flows

    log = make_synthetic_log(n_frames=n_frames, n_points=n_points, seed=seed)
    flows = log_flows(log)
    return log, bounds.frame_truths(flows, bounds.scene_table_of_synthetic(log), log.truth)


def test_frame_truths_from_the_scene():
    """The scene table's positions are the noise-free tracks' (undistorted, paper axes) to
    1e-9, its depths positive; every flow feature is found; interior frames central."""
    from vgraph.factors.frames import paper_from_normalised_cv

    log, truths = _log_truths()
    tr = log.tracks
    mu, nu = paper_from_normalised_cv(*log.camera.normalise(np.column_stack([tr["x_px"],
                                                                              tr["y_px"]])))
    table = bounds.scene_table_of_synthetic(log)
    order = np.lexsort((tr["track_id"], tr["frame"]))
    np.testing.assert_allclose(table["mu"], mu[order], atol=1e-9)
    np.testing.assert_allclose(table["nu"], nu[order], atol=1e-9)
    assert np.all(table["depth_m"] > 0)
    assert all(len(ft.mu) == 60 for ft in truths)
    assert [ft.central for ft in truths] == [False] + [True] * 10 + [False]


def test_posterior_bound_without_priors_is_the_frame_bound():
    """With walks too loose to matter (spectral densities 1e4), the graph's marginals at the
    truth are the per-frame bounds (1e-3 relative, every frame and quantity); with the
    smoother's own walks every sigma is at most the per-frame one and the rates' are lower on
    average."""
    from vgraph.graph import GraphParameters

    log, truths = _log_truths()
    loose = GraphParameters(rate_psd=1e4, direction_psd=1e4, initial_rate_sigma=1e3)
    frame = bounds.log_crlb(truths, log.camera, 0.3)
    post = bounds.posterior_bound(truths, log.camera, 0.3, params=loose)
    np.testing.assert_allclose(post["sigma"], frame["sigma"], rtol=1e-3)
    own = bounds.posterior_bound(truths, log.camera, 0.3)
    assert np.all(own["sigma"] <= frame["sigma"] * (1 + 1e-9))
    assert np.all(np.mean(own["sigma"][:, :3] / frame["sigma"][:, :3], axis=0) < 0.9)


def test_bound_over_frames_takes_the_nearest_frames():
    """RMS over the frames nearest the given times, non-finite bounds left out."""
    b = {"t_s": np.array([0.0, 1.0, 2.0]),
         "sigma": np.array([[1.0] * 5, [2.0] * 5, [np.inf] * 5])}
    out = bounds.bound_over_frames(b, [np.array([0.1, 0.9])] * 3 + [np.array([1.9, 0.0])]
                                   + [np.array([])])
    np.testing.assert_allclose(out[:4], [np.sqrt(2.5)] * 3 + [1.0])
    assert np.isnan(out[4])
