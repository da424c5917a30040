"""vgraph's Python-driven Levenberg-Marquardt (vgraph.graph.backends) against GTSAM's own."""
from functools import partial

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import R, X

from vgraph.graph import GraphParameters
from vgraph.graph.backends import levenberg_marquardt


def _range_error(target, this, values, H):
    """|x - target| - 1: a ring of unit radius about ``target``, nonlinear in x."""
    x = values.atVector(this.keys()[0])
    d = x - target
    n = np.linalg.norm(d)
    if H is not None:
        H[0] = (d / n).reshape(1, 3)
    return np.array([n - 1.0])


def _graph(rng):
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    truth = rng.normal(size=3)
    for k in range(12):
        target = truth + rng.normal(size=3) * 2.0
        d = truth - target
        noise = gtsam.noiseModel.Isotropic.Sigma(1, 0.01)
        graph.add(gtsam.CustomFactor(noise, [X(0)], partial(_range_error,
                                                              truth - d / np.linalg.norm(d))))
    values.insert(X(0), truth + rng.normal(size=3) * 0.2)
    # a rotation chain: priors and betweens, to exercise the manifold retraction
    for k in range(5):
        values.insert(R(k), gtsam.Rot3.Expmap(rng.normal(size=3) * 0.3))
        if k:
            graph.add(gtsam.BetweenFactorRot3(R(k - 1), R(k), gtsam.Rot3.Rz(0.1),
                                              gtsam.noiseModel.Isotropic.Sigma(3, 0.01)))
    graph.add(gtsam.PriorFactorRot3(R(0), gtsam.Rot3(), gtsam.noiseModel.Isotropic.Sigma(3, 0.01)))
    return graph, values


def test_the_python_driver_reaches_gtsams_minimum():
    rng = np.random.default_rng(0)
    params = GraphParameters(max_iterations=100)
    for _ in range(5):
        graph, values = _graph(rng)
        ours = levenberg_marquardt(graph, values, params, free_dims=1)
        lm = gtsam.LevenbergMarquardtParams()
        lm.setMaxIterations(100)
        lm.setRelativeErrorTol(1e-12)
        lm.setAbsoluteErrorTol(1e-12)
        theirs = gtsam.LevenbergMarquardtOptimizer(graph, values, lm).optimize()
        assert graph.error(ours) <= graph.error(theirs) + 1e-6
        np.testing.assert_allclose(ours.atVector(X(0)), theirs.atVector(X(0)), atol=1e-6)
        for k in range(5):
            d = gtsam.Rot3.Logmap(ours.atRot3(R(k)).between(theirs.atRot3(R(k))))
            assert np.linalg.norm(d) < 1e-6
        assert graph.error(ours) < 0.01 * graph.error(values)


def test_the_stopping_gain_counts_the_free_dimensions():
    # the whole-graph gain (0.1 per dimension of 3 + 15) stops early; one dimension's does not
    rng = np.random.default_rng(1)
    graph, values = _graph(rng)
    params = GraphParameters(max_iterations=100)
    loose = levenberg_marquardt(graph, values, params, free_dims=10**6)
    tight = levenberg_marquardt(graph, values, params, free_dims=1)
    assert graph.error(tight) <= graph.error(loose)
    assert graph.error(values) > graph.error(loose)


def test_dense_marginals_match_gtsam_and_refuse_a_singular_graph():
    """DenseMarginals == gtsam.Marginals key by key (vector and rotation keys); a graph that
    leaves a key free raises as GTSAM does, which the backend turns into NaN covariances."""
    from vgraph.graph.backends import BatchBackend, DenseMarginals

    graph, values = _graph(np.random.default_rng(3))
    result = levenberg_marquardt(graph, values, GraphParameters())
    linear = graph.linearize(result)
    ours, theirs = DenseMarginals(linear, result), gtsam.Marginals(linear, result)
    for key in [X(0)] + [R(k) for k in range(5)]:
        np.testing.assert_allclose(ours.marginalCovariance(key), theirs.marginalCovariance(key),
                                   rtol=1e-9, atol=1e-15)
    # a key one range factor touches (rank 1 of 3): singular, as GTSAM finds it
    singular = gtsam.NonlinearFactorGraph(graph)
    singular.add(gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(1, 0.01), [X(1)],
                                    partial(_range_error, np.zeros(3))))
    loose = gtsam.Values(result)
    loose.insert(X(1), np.array([0.0, 0.0, 2.0]))
    with pytest.raises(RuntimeError):
        gtsam.Marginals(singular.linearize(loose), loose).marginalCovariance(X(0))
    with pytest.raises(RuntimeError):
        DenseMarginals(singular.linearize(loose), loose).marginalCovariance(X(0))
    backend = BatchBackend(GraphParameters(max_iterations=1))
    backend.add(singular, loose, [], 0.0)
    assert np.all(np.isnan(backend.marginal(X(0), 3)))
    # a key no factor touches: GTSAM's marginals of the others, as before
    free = gtsam.Values(result)
    free.insert(X(1), np.zeros(3))
    np.testing.assert_allclose(DenseMarginals(linear, free).marginalCovariance(X(0)),
                               theirs.marginalCovariance(X(0)), rtol=1e-9)


def test_stiff_graph_gets_its_marginals_where_gtsam_calls_it_indeterminate():
    """A nearly rigid chain (links of sigma 1e-6 beside priors of sigma 1: a diagonal over 12
    orders of magnitude, as the attitude pass's kinematics factors beside unit directions) is
    well posed, but GTSAM's elimination refuses it; the backend's marginals must still be the
    chain's: every key is the mean of n priors, covariance I / n."""
    from vgraph.graph.backends import (DENSE_MARGINALS_MAX_DIM, BatchBackend, stiff_marginals)

    n = DENSE_MARGINALS_MAX_DIM // 3 + 10  # above the plain dense path: gtsam.Marginals first
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    rng = np.random.default_rng(0)
    for k in range(n):
        values.insert(X(k), rng.normal(size=3))
        graph.add(gtsam.PriorFactorVector(X(k), np.zeros(3),
                                          gtsam.noiseModel.Isotropic.Sigma(3, 1.0)))
        if k:
            graph.add(gtsam.BetweenFactorVector(X(k - 1), X(k), np.zeros(3),
                                                gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    linear = graph.linearize(values)
    with pytest.raises(RuntimeError, match="Indeterminate"):
        gtsam.Marginals(linear, values)
    backend = BatchBackend(GraphParameters())
    backend.add(graph, values, [], 0.0)
    # the chain's rigid mode keeps a condition number ~1e11 after scaling: ~1e-4 relative
    for k in (0, n // 2, n - 1):
        np.testing.assert_allclose(backend.marginal(X(k), 3), np.eye(3) / n, rtol=1e-3, atol=1e-12)
    # a singular graph is still refused (NaN covariances), not given a made-up inverse
    free = gtsam.Values(values)
    free.insert(X(n), np.array([0.0, 0.0, 2.0]))
    loose = gtsam.NonlinearFactorGraph(graph)
    loose.add(gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(1, 0.01), [X(n)],
                                 partial(_range_error, np.zeros(3))))
    assert stiff_marginals(loose.linearize(free), free) is False


def test_frame_solved_alone_in_numpy_matches_the_gtsam_graph():
    """initial.refined_guess (dense_levenberg_marquardt_many in numpy) == levenberg_marquardt on
    its GTSAM graph (the frame's factor and the rate prior), outliers and all."""
    from types import SimpleNamespace

    from gtsam.symbol_shorthand import T, W

    from vgraph.factors import flow_model as fm
    from vgraph.factors import frames
    from vgraph.factors import gtsam_factors as gf
    from vgraph.graph import initial

    rng = np.random.default_rng(7)
    R_bp = frames.body_from_paper(frames.R_BODY_CAMERA_NOSE)
    n = 150
    mu, nu = rng.uniform(-0.4, 0.4, n), rng.uniform(-0.5, 0.5, n)
    omega = np.array([0.2, -0.1, 0.05])
    d_body = frames.velocity_direction_from_wind_angles(0.08, -0.03)
    mu_dot, nu_dot = fm.optical_flow(mu, nu, R_bp.T @ omega, R_bp.T @ (60 * d_body),
                                     rng.uniform(30, 400, n))
    mu_dot = mu_dot + rng.normal(scale=0.003, size=n) + np.where(np.arange(n) < 8, 0.2, 0.0)
    nu_dot = nu_dot + rng.normal(scale=0.003, size=n)
    flow = type("Flow", (), {"__len__": lambda self: n, "mu": mu, "nu": nu,
                             "mu_dot": mu_dot, "nu_dot": nu_dot})()
    frame = SimpleNamespace(flow=flow, R_body_paper=R_bp)
    params = GraphParameters()
    omega0 = omega + np.array([0.05, -0.04, 0.03])
    t0 = R_bp.T @ frames.velocity_direction_from_wind_angles(0.2, 0.05)
    ours_w, ours_t = initial.refined_guess(frame, 0.003, params, omega0, t0)
    # the solves of several starts run together: each the same bytes as alone
    starts = [t0, R_bp.T @ frames.velocity_direction_from_wind_angles(-0.1, 0.0),
              R_bp.T @ frames.velocity_direction_from_wind_angles(0.4, 0.2)]
    together = initial.refined_guesses(frame, 0.003, params, omega0, starts)
    for start, (w, t) in zip(starts, together):
        alone_w, alone_t = initial.refined_guess(frame, 0.003, params, omega0, start)
        assert w.tobytes() == alone_w.tobytes() and t.tobytes() == alone_t.tobytes()
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(gf.rates_foe_frame_factor(W(0), T(0), mu, nu, mu_dot, nu_dot, R_bp, 0.003,
                                        params.robust_kernel, params.robust_threshold))
    graph.add(gtsam.PriorFactorVector(W(0), omega0, gtsam.noiseModel.Isotropic.Sigma(
        3, params.initial_rate_sigma)))
    values.insert(W(0), omega0)
    values.insert(T(0), gtsam.Unit3(t0))
    result = levenberg_marquardt(graph, values, params)
    theirs_t = result.atUnit3(T(0)).point3()
    np.testing.assert_allclose(ours_w, result.atVector(W(0)), atol=1e-10)
    np.testing.assert_allclose(ours_t, theirs_t if ours_t @ theirs_t > 0 else -theirs_t,
                               atol=1e-10)
    assert np.linalg.norm(ours_w - omega) < 0.01  # and it did solve the frame


def test_stage_ones_fast_cost_is_its_graphs_error():
    """RateStage.cost (the stacked factors' one pass each, the rest by GTSAM) == graph.error
    of every factor the stage made, with attitude keys, at its start and elsewhere; the LM
    driver given it stops at the same values."""
    from vgraph.datasets.synthetic import make_synthetic_log
    from vgraph.flow import log_flows
    from vgraph.graph.prepare import prepare_log
    from vgraph.graph.rates import RateStage

    log = make_synthetic_log(n_frames=12, n_points=60, noise_px=0.5, seed=3)
    prepared = prepare_log(log_flows(log), log.camera, GraphParameters())
    stage = RateStage(prepared, rotations={}, stacked=True)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for k in range(len(prepared.frames)):
        g, v, _ = stage.frame(k, prepared.sigma_flow)
        graph.push_back(g)
        values.insert(v)
    rng = np.random.default_rng(0)
    delta = gtsam.VectorValues()
    for key in values.keys():
        delta.insert(key, rng.normal(scale=1e-3, size=len(values.zeroVectors().at(key))))
    for v in (values, values.retract(delta)):
        np.testing.assert_allclose(stage.cost(v), graph.error(v), rtol=1e-12)
    params = GraphParameters()
    plain = levenberg_marquardt(graph, values, params)
    fast = levenberg_marquardt(graph, values, params, cost=stage.cost)
    np.testing.assert_allclose(graph.error(fast), graph.error(plain), rtol=1e-12)


def _stiff_ring(rng):
    """Three stiff range factors and a loose prior on one point: Gauss-Newton steps overshoot
    the rings, and damping harder leaves a rejected step as it is for many decades."""
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for _ in range(3):
        graph.add(gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(1, 1e-3), [X(0)],
                                     partial(_range_error, rng.normal(size=3) * 3)))
    graph.add(gtsam.PriorFactorVector(X(0), np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, 1e3)))
    values.insert(X(0), rng.normal(size=3) * 2)
    return graph, values


def test_rejected_steps_that_damping_leaves_alone_are_not_solved_again(monkeypatch):
    """The driver's skip of tries whose step is the rejected one's (backends.FLAT_STEP_TOL)
    ends every solve at the same bytes as trying each lambda, with fewer eliminations."""
    from vgraph.graph import backends

    solves = [0]
    optimize = gtsam.GaussianFactorGraph.optimize

    def counted(self, *args):
        solves[0] += 1
        return optimize(self, *args)

    monkeypatch.setattr(gtsam.GaussianFactorGraph, "optimize", counted)
    params = GraphParameters(max_iterations=100)
    counts = {"skip": 0, "every lambda": 0}
    tols = (("skip", backends.FLAT_STEP_TOL), ("every lambda", -1.0))
    for seed in range(10):
        graph, values = _stiff_ring(np.random.default_rng(seed))
        results = {}
        for name, tol in tols:
            monkeypatch.setattr(backends, "FLAT_STEP_TOL", tol)
            solves[0] = 0
            results[name] = levenberg_marquardt(graph, values, params, free_dims=1)
            counts[name] += solves[0]
        assert (results["skip"].atVector(X(0)).tobytes()
                == results["every lambda"].atVector(X(0)).tobytes())
    assert counts["skip"] < 0.85 * counts["every lambda"], counts


def test_the_run_of_unchanged_damped_steps_is_found():
    """_largest_same_step on a diagonal system (exact damped steps): every decade up to the
    lambda it gives keeps the step within FLAT_STEP_TOL, the decade above it (or the one after)
    does not, in a few eliminations (not one per decade)."""
    from vgraph.graph import backends

    rng = np.random.default_rng(2)
    for _ in range(20):
        h = 10.0 ** rng.uniform(-4, 6, size=8)  # curvatures
        g = rng.normal(size=8)
        solves = []

        def eliminate(lam):
            solves.append(lam)
            return type("Delta", (), {"vector": lambda self: -g / (h + lam)})()

        lam0 = 10.0 ** rng.integers(-40, -10)
        step = -g / (h + lam0 / 10.0)  # the rejected step, a decade less damped
        change = backends._step_change
        assert change(-g / (h + lam0), step) <= backends.FLAT_STEP_TOL
        top = backends._largest_same_step(eliminate, lam0, step)
        assert len(solves) <= 10 < np.log10(backends.LM_LAMBDA_MAX / lam0)
        k = 0
        while lam0 * 10.0 ** k <= top:
            assert change(-g / (h + lam0 * 10.0 ** k), step) <= backends.FLAT_STEP_TOL
            k += 1
        if lam0 * 10.0 ** (k + 1) <= backends.LM_LAMBDA_MAX:
            assert change(-g / (h + lam0 * 10.0 ** (k + 1)), step) > backends.FLAT_STEP_TOL


def test_banded_marginals_match_gtsam_on_a_chain_of_frames():
    """BandedMarginals == gtsam.Marginals key by key on a chain of 40 frames (a vector and a
    rotation key each; priors, steps, and factors over up to 5 frames as the chords'): the
    block-tridiagonal recursion over frame-ordered blocks is exact; a key no factor touches is
    refused (then the backend uses GTSAM)."""
    from gtsam.symbol_shorthand import W

    from vgraph.graph.backends import BandedMarginals

    rng = np.random.default_rng(0)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    K = 40
    for k in range(K):
        values.insert(W(k), rng.normal(size=3))
        values.insert(R(k), gtsam.Rot3.Expmap(rng.normal(size=3) * 0.3))
        graph.add(gtsam.PriorFactorVector(W(k), rng.normal(size=3),
                                          gtsam.noiseModel.Isotropic.Sigma(3, 2.0)))
        if k:
            graph.add(gtsam.BetweenFactorVector(W(k - 1), W(k), np.zeros(3),
                                                gtsam.noiseModel.Isotropic.Sigma(3, 0.1)))
            graph.add(gtsam.BetweenFactorRot3(R(k - 1), R(k), gtsam.Rot3.Rz(0.1),
                                              gtsam.noiseModel.Isotropic.Sigma(3, 1e-3)))
        if k >= 4:  # a long-baseline link, as a chord's rotation: frames k - 4 .. k
            graph.add(gtsam.BetweenFactorRot3(R(k - 4), R(k), gtsam.Rot3.Rz(0.4),
                                              gtsam.noiseModel.Isotropic.Sigma(3, 1e-4)))
    graph.add(gtsam.PriorFactorRot3(R(0), gtsam.Rot3(), gtsam.noiseModel.Isotropic.Sigma(3, 0.01)))
    linear = graph.linearize(values)
    ours, theirs = BandedMarginals(linear, values), gtsam.Marginals(linear, values)
    assert ours.positive_definite and len(ours._bounds) == 10  # blocks of 4 frames
    for k in range(K):
        for key in (W(k), R(k)):
            np.testing.assert_allclose(ours.marginalCovariance(key),
                                       theirs.marginalCovariance(key), rtol=1e-8, atol=1e-14)
    free = gtsam.Values(values)
    free.insert(X(0), np.zeros(3))
    assert not BandedMarginals(linear, free).positive_definite
