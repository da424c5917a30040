"""The rates a difference stencil measures: the coefficients (exact on polynomial rates, the
known central and one-sided ones), the stencils the flows say, the multi-key Eq. 38 factor
(Jacobians against GTSAM's numerical derivatives, the three layouts alike), and the graph's
use of them (offline only; a chunk's inner ends and a causal run keep the instantaneous rates).
"""
import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import T, W
from gtsam.utils.numerical_derivative import (numericalDerivative41, numericalDerivative42,
                                              numericalDerivative43, numericalDerivative44)

from vgraph.datasets.camera import CameraModel
from vgraph.factors import flow_model as fm
from vgraph.factors import frames
from vgraph.factors import gtsam_factors as gf
from vgraph.factors.stencils import stencil_rate_coefficients
from vgraph.flow import FrameFlow, flows_from_tracks, least_squares_weights, one_sided_weights
from vgraph.graph import SmootherEstimator
from vgraph.graph.chunked import sub_log
from vgraph.graph.parameters import GraphParameters
from vgraph.graph.prepare import prepare_log

R_NOSE = frames.body_from_paper(frames.R_BODY_CAMERA_NOSE)
DT = 1.0 / 30.0


def test_known_stencils():
    h = 0.5 / DT
    np.testing.assert_allclose(stencil_rate_coefficients([-DT, 0, DT], [-h, 0, h]),
                               np.array([1, 4, 1]) / 6, atol=1e-12)
    w = one_sided_weights(np.array([DT]), np.array([DT]))[0]
    np.testing.assert_allclose(stencil_rate_coefficients([0, DT, 2 * DT], w),
                               np.array([2, 2, -1]) / 3, atol=1e-12)
    w = one_sided_weights(np.array([-DT]), np.array([-DT]))[0]   # the last frame's, backward
    np.testing.assert_allclose(stencil_rate_coefficients([0, -DT, -2 * DT], w),
                               np.array([2, 2, -1]) / 3, atol=1e-12)
    np.testing.assert_allclose(stencil_rate_coefficients([0, DT], [-1 / DT, 1 / DT]),
                               [0.5, 0.5], atol=1e-12)


@pytest.mark.parametrize("m", [2, 3, 5, 7])
def test_exact_on_polynomial_rates_with_uneven_steps(m):
    """sum_i c_i omega(tau_i) == sum_j w_j integral_0^tau_j omega, the integrals by Gauss-
    Legendre quadrature, for random polynomials of degree m - 1, uneven times, any weights."""
    rng = np.random.default_rng(0)
    x, g = np.polynomial.legendre.leggauss(12)
    for _ in range(5):
        tau = np.sort(rng.uniform(-0.1, 0.1, m))
        tau[np.argmin(np.abs(tau))] = 0.0
        w = rng.normal(size=m) * 30.0
        omega = np.polynomial.Polynomial(rng.normal(size=m))
        integrals = [0.5 * t * np.sum(g * omega(0.5 * t * (x + 1.0))) for t in tau]
        c = stencil_rate_coefficients(tau, w)
        np.testing.assert_allclose(c @ omega(tau), w @ integrals, rtol=1e-9, atol=1e-9)
    # a derivative exact on lines: the coefficients sum to 1
    tau = np.array([-3, -2, -1, 0, 1, 2, 3]) * DT
    c = stencil_rate_coefficients(tau, least_squares_weights(tau[None, :])[0])
    assert abs(c.sum() - 1.0) < 1e-9


def test_bad_stencils_are_rejected():
    with pytest.raises(ValueError, match="distinct"):
        stencil_rate_coefficients([0.0, 0.0, 0.1], [1.0, -2.0, 1.0])
    with pytest.raises(ValueError, match="one length"):
        stencil_rate_coefficients([0.0, 0.1], [1.0])
    with pytest.raises(ValueError, match="go together"):
        FrameFlow(0, 0.0, [0], [0.0], [0.0], [0.0], [0.0], stencil_offsets=(0, 1))


def _rate_tracks(t, tracks=6):
    """Pinhole tracks whose normalised x is the integral of a quadratic rate: pixels, and that
    rate, 1/s (the flow's truth at every instant)."""
    rate = np.polynomial.Polynomial([0.3, -2.0, 40.0])
    x_of = rate.integ()
    cam = CameraModel(fx=500.0, fy=500.0, cx=320.0, cy=240.0, width=640, height=480)
    rows = {c: [] for c in ("frame", "t_s", "track_id", "x_px", "y_px")}
    for i in range(tracks):
        for k, tk in enumerate(t):
            rows["frame"].append(k)
            rows["t_s"].append(tk)
            rows["track_id"].append(i)
            rows["x_px"].append(cam.cx + cam.fx * (0.01 * i + x_of(tk)))
            rows["y_px"].append(cam.cy + 10.0 * i)
    return {c: np.asarray(v) for c, v in rows.items()}, cam, rate


@pytest.mark.parametrize("window", [3, 7])
def test_flows_say_their_stencil_and_measure_its_rate_average(window):
    """Every frame's flow (uneven steps, ends one-sided) equals sum c_i rate(t_{k+o_i}) of its
    stencil, where the instantaneous rate at t_k is off by the stencil's error."""
    rng = np.random.default_rng(0)
    t = np.cumsum(np.concatenate([[0.0], rng.uniform(0.8, 1.2, 11) * DT]))
    tracks, cam, rate = _rate_tracks(t)
    flows = flows_from_tracks(tracks, cam, window=window)
    stencils = [f.stencil_offsets for f in flows]
    assert stencils[0] == (0, 1, 2) and stencils[-1] == (-2, -1, 0)
    assert stencils[1] == (-1, 0, 1)
    if window == 7:
        assert stencils[5] == (-3, -2, -1, 0, 1, 2, 3)
    log = prepare_log(flows, cam, GraphParameters(pixel_noise_px=0.5, stencil_rates=True))
    worst_instant = 0.0
    for k, f in enumerate(flows):
        offsets, c = log.rate_stencil(k)
        assert offsets == f.stencil_offsets
        measured = c @ rate(t[[k + o for o in offsets]])
        # nu is the normalised x (paper right)
        np.testing.assert_allclose(f.nu_dot, measured, rtol=1e-7, atol=1e-7)
        worst_instant = max(worst_instant, np.max(np.abs(f.nu_dot - rate(t[k]))))
    assert worst_instant > 1e-3   # the instantaneous model is off by far more
    # a causal run and the switch off keep the rates at the frame alone
    for log_off in (prepare_log(flows, cam, GraphParameters(stencil_rates=False)),
                    prepare_log(flows, cam, GraphParameters(), causal=True)):
        assert all(log_off.rate_stencil(k) is None for k in range(len(flows)))
    # a chunk's inner ends: a stencil reaching outside the chunk is not used there
    chunk = sub_log(log, 3, 8)
    assert chunk.rate_stencil(0) is None and chunk.rate_stencil(4) is None
    assert chunk.rate_stencil(2) is not None or window == 7


def _three_values(omegas, t):
    v = gtsam.Values()
    for i, w in enumerate(omegas):
        v.insert(W(i), np.asarray(w, float))
    v.insert(T(1), gtsam.Unit3(t))
    return v


def _stencil_features(rng, R, n):
    """Features whose flow is made at Simpson's average of three rates."""
    mu, nu = rng.uniform(-0.4, 0.4, n), rng.uniform(-0.5, 0.5, n)
    depth = rng.uniform(20, 300, n)
    omegas = [rng.normal(scale=0.6, size=3) for _ in range(3)]
    c = np.array([1.0, 4.0, 1.0]) / 6.0
    average = sum(ci * w for ci, w in zip(c, omegas))
    d_body = frames.velocity_direction_from_wind_angles(0.08, -0.05)
    mu_dot, nu_dot = fm.optical_flow(mu, nu, R.T @ average, R.T @ (100 * d_body), depth)
    return (mu, nu, mu_dot, nu_dot), omegas, c, R.T @ d_body


@pytest.mark.parametrize("whiten", [True, False])
def test_stencil_factor_zero_at_truth_and_jacobians(whiten):
    rng = np.random.default_rng(0)
    meas, omegas, c, t = _stencil_features(rng, R_NOSE, 6)
    keys = [W(0), W(1), W(2)]
    for i in range(3):
        m = [x[i] for x in meas]
        f = gf.rates_foe_factor(keys, T(1), *m, R_NOSE, gtsam.noiseModel.Unit.Create(1), whiten,
                                rate_coefficients=c)
        assert abs(f.unwhitenedError(_three_values(omegas, t))[0]) < 1e-10
        w1 = [w + rng.normal(scale=0.05, size=3) for w in omegas]
        u1 = gtsam.Unit3(t).retract(rng.normal(scale=0.05, size=2))

        def err(a, b, d, u):
            return f.unwhitenedError(_three_values([a, b, d], u.point3()))

        args = (*w1, u1)
        J = f.linearize(_three_values(w1, u1.point3())).jacobian()[0]
        assert J.shape == (1, 11)
        for col, num in ((slice(0, 3), numericalDerivative41), (slice(3, 6), numericalDerivative42),
                         (slice(6, 9), numericalDerivative43), (slice(9, 11), numericalDerivative44)):
            np.testing.assert_allclose(J[:, col], num(err, *args), atol=1e-7)


def _hessian(factors, keys, values):
    graph = gtsam.NonlinearFactorGraph()
    for f in factors:
        graph.add(f)
    ordering = gtsam.Ordering()
    for k in keys:
        ordering.push_back(k)
    H = graph.linearize(values).augmentedHessian(ordering)
    H[-1, -1] = 0.0
    return H, graph.error(values)


@pytest.mark.parametrize("kernel", [None, "huber"])
def test_stencil_factor_layouts_agree(kernel):
    """Per feature, per frame and stacked (with an instantaneous frame beside it): the same
    information matrix, gradient and error."""
    rng = np.random.default_rng(3)
    meas, omegas, c, t = _stencil_features(rng, R_NOSE, 30)
    meas = list(meas)
    meas[2] = meas[2] + rng.normal(scale=0.01, size=30) + np.where(np.arange(30) < 3, 0.5, 0.0)
    sigma = 0.01
    keys = [W(0), W(1), W(2)]
    v = _three_values([w + 0.02 for w in omegas], t)
    noise = gf.noise_model(sigma, kernel, 1.345)
    per_feature = [gf.rates_foe_factor(keys, T(1), *[x[i] for x in meas], R_NOSE, noise, True, c)
                   for i in range(30)]
    frame = gf.rates_foe_frame_factor(keys, T(1), *meas, R_NOSE, sigma, kernel, 1.345, True, c)
    stacked = gf.StackedRatesFoe(R_NOSE, kernel, 1.345, True)
    ours = stacked.factor(keys, T(1), *meas, sigma, c)
    # a second, instantaneous frame over W(2) and T(2)
    meas2 = [x[::-1].copy() for x in meas]
    v.insert(T(2), gtsam.Unit3(t + 0.01))
    lone = gf.rates_foe_frame_factor(W(2), T(2), *meas2, R_NOSE, sigma, kernel, 1.345, True)
    ours2 = stacked.factor(W(2), T(2), *meas2, sigma)
    order = keys + [T(1), T(2)]
    H_frame, e_frame = _hessian([frame, lone], order, v)
    for factors in (per_feature + [lone], [ours, ours2]):
        H, e = _hessian(factors, order, v)
        np.testing.assert_allclose(H, H_frame, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(e, e_frame, rtol=1e-12)
    np.testing.assert_allclose(stacked.cost(v), e_frame, rtol=1e-12)
    moved = gtsam.Values(v)
    moved.update(W(0), v.atVector(W(0)) + 0.01)   # a neighbour's key moved: the cache is stale
    np.testing.assert_allclose(_hessian([ours, ours2], order, moved)[0],
                               _hessian([frame, lone], order, moved)[0], rtol=1e-9, atol=1e-9)


def test_offline_estimators_model_the_stencil_and_a_causal_run_does_not():
    """On a noise-free hard roll (p' up to 94 deg/s^2) the 3-point difference's own error, the
    stencil's average against the rates at the frame, is most of the rates' error: with the
    stencil modelled the smoother's and iSAM2's interior p errors fall to under 0.7 of the
    instantaneous model's (0.024 against 0.044 deg/s for the smoother when written); the
    fixed-lag smoother, causal, keeps the instantaneous model (the same estimates)."""
    from vgraph.datasets.synthetic import make_synthetic_log
    from vgraph.flow import log_flows
    from vgraph.graph import FixedLagEstimator, IncrementalEstimator
    from vgraph.results import estimates_to_columns

    def omega(t):
        return np.deg2rad([20.0 + 30.0 * np.sin(np.pi * t), 8.0 + 8.0 * np.cos(np.pi * t), -3.0])

    log = make_synthetic_log(n_frames=61, noise_px=0.0, seed=2, omega_body=omega)
    flows = log_flows(log)
    p = np.asarray(log.truth["p_rad_s"])

    def interior_rms(cls, on):
        est = estimates_to_columns(cls(stencil_rates=on).estimate(flows, log.camera))
        return est, float(np.sqrt(np.mean((est["p_rad_s"] - p)[1:-1] ** 2)))

    for cls in (SmootherEstimator, IncrementalEstimator):
        _, off = interior_rms(cls, False)
        _, on = interior_rms(cls, True)
        assert on < 0.7 * off, cls.__name__
    (a, _), (b, _) = interior_rms(FixedLagEstimator, False), interior_rms(FixedLagEstimator, True)
    np.testing.assert_array_equal(a["p_rad_s"], b["p_rad_s"])
