"""The per-frame maximum-likelihood solve (vgraph.frame.mle, ``--method mle``) on frames and a
log with known truth, against the per-frame Cramér-Rao bound."""
import numpy as np
from gtsam.utils.numerical_derivative import numericalDerivative11

from frame_cases import MOUNTS, NOISE_05PX, make_frame
from vgraph import bounds
from vgraph import frame as fs
from vgraph.cli import main
from vgraph.datasets import flightlog
from vgraph.datasets.synthetic import make_synthetic_log
from vgraph.evaluate import associate, evaluate
from vgraph.factors.foe_residual import foe_residual
from vgraph.flow import log_flows
from vgraph.frame import mle
from vgraph.frame.solve import _solve_frame_details
from vgraph.results import estimates_to_columns


def test_noise_free_recovers_every_mount():
    """Noise-free, 100 features, three mounts x two wind-angle pairs: rates 1e-8 rad/s, alpha
    and beta 1e-8 rad, status ok, no trim speed needed."""
    rng = np.random.default_rng(0)
    for mount in MOUNTS:
        for alpha, beta in [(0.1, -0.05), (-0.15, 0.2)]:
            flow, R, truth = make_frame(rng, MOUNTS[mount], alpha=alpha, beta=beta)
            est = fs.solve_frame(flow, R, "mle")
            assert est.status == "ok"
            np.testing.assert_allclose(est.omega, truth["omega_body"], atol=1e-8)
            assert abs(est.alpha - alpha) < 1e-8 and abs(est.beta - beta) < 1e-8


def test_noisy_global_minimum_from_any_warm_start():
    """0.5 px flow noise, 60 features, three mounts: the cost at the estimate (whitened Eq. 38,
    flow noise only) is at most the cost at the truth, and a warm start 40 deg off in
    direction and 0.5 rad/s off in the rates ends at the same minimum (1e-6)."""
    rng = np.random.default_rng(1)
    for mount in MOUNTS:
        for _ in range(2):
            flow, R, truth = make_frame(rng, MOUNTS[mount], n=60, noise=NOISE_05PX,
                                        alpha=rng.uniform(-0.2, 0.3), beta=rng.uniform(-0.3, 0.3))
            sol = fs.solve_frame_details(flow, R, "mle")
            assert sol.converged
            t_true = truth["V_cam"] / np.linalg.norm(truth["V_cam"])
            e = foe_residual(flow.mu, flow.nu, flow.mu_dot, flow.nu_dot, truth["omega_cam"],
                             t_true, whiten=True)
            assert sol.cost <= e @ e
            off = np.array([np.sin(0.7), 0.0, np.cos(0.7)])
            warm = _solve_frame_details(flow, R, "mle", warm=(truth["omega_cam"] + 0.5, off))
            np.testing.assert_allclose(warm.omega_body, sol.omega_body, atol=1e-6)
            assert abs(warm.alpha - sol.alpha) < 1e-6 or np.isnan(sol.alpha)


def test_sphere_direction_jacobian_matches_numerical():
    """The LM's direction parametrisation: its Jacobian against numerical derivatives, 1e-8."""
    t0 = np.array([0.3, -0.2, 0.9])
    t0 /= np.linalg.norm(t0)
    direction = mle._sphere_direction(t0)
    for p in (np.zeros(2), np.array([0.2, -0.4])):
        num = numericalDerivative11(lambda x: direction(x, False)[0], p)
        np.testing.assert_allclose(direction(p, True)[1], num, atol=1e-8)


def test_feature_weights_flow_noise_alone_without_interval():
    """Without a frame interval every feature weighs the same; with one, fast rotation and
    near features weigh less (their position noise adds to the flow's)."""
    rng = np.random.default_rng(2)
    flow, R, truth = make_frame(rng, MOUNTS["nose"], n=30, depth_range=(20.0, 60.0),
                                omega_body=np.array([1.5, -1.0, 0.5]))
    A = fs.solve.rotational_flow_matrix(flow.mu, flow.nu)
    t = truth["V_cam"] / np.linalg.norm(truth["V_cam"])
    args = (flow.mu, flow.nu, flow.mu_dot, flow.nu_dot, truth["omega_cam"], t, A)
    assert np.all(mle.feature_weights(*args, 0.0) == 1.0)
    w = mle.feature_weights(*args, np.sqrt(2) / 30)
    assert np.all(w < 1.0) and np.all(w > 0.5)


def test_log_rms_and_efficiency_against_the_crlb():
    """A synthetic log (30 frames at 30 fps, 150 points, 0.5 px gaussian noise, rates 0.3,
    0.1, -0.05 rad/s, seeds 2 and 3), its 28 interior frames (the end frames' one-sided flow
    carries an acceleration error no noise bound holds), the per-frame bound with errors in
    variables:

    - RMS errors: rates below 0.7 deg/s, alpha and beta below 1.5 deg;
    - efficiency RMS / CRLB: 1.3 at most averaged over the five quantities and both seeds
      (the target; 1.17 when written, 1.10 over seeds 2-7), 1.8 at most for any quantity of a
      seed (28 frames: one log's RMS scatters by ~15 %; 0.80-1.50 when written);
    - sigmas: RMS(error / sigma) within [0.7, 1.9] for every quantity (0.79-1.80 when
      written: r's reported sigma is ~10 % under the bound's, its errors ~1.5x it)."""
    eff = []
    for seed in (2, 3):
        log = make_synthetic_log(n_frames=30, n_points=150, noise_px=0.5, noise="gaussian",
                                 seed=seed, omega_body=np.array([0.3, 0.1, -0.05]))
        flows = log_flows(log)[1:-1]
        truths = bounds.frame_truths(flows, bounds.scene_table_of_synthetic(log), log.truth)
        bound = bounds.log_crlb(truths, log.camera, 0.5)
        est = estimates_to_columns(fs.solve_log(flows, log.camera, "mle"))
        ev = evaluate(est, log.truth)
        pairs = associate(est, log.truth)
        crlb = bounds.bound_over_frames(bound, [pairs[q]["t_s"] for q in bounds.QUANTITIES])
        rms = np.array([ev[q]["rms"] for q in bounds.QUANTITIES])
        assert np.all(np.rad2deg(rms[:3]) < 0.7) and np.all(np.rad2deg(rms[3:]) < 1.5)
        assert all(ev[q]["n"] == 28 for q in bounds.QUANTITIES)
        assert all(0.7 <= ev[q]["z_rms"] <= 1.9 for q in bounds.QUANTITIES)
        eff.append(rms / crlb)
    eff = np.array(eff)
    assert eff.mean() <= 1.3 and eff.max() <= 1.8


def test_cli_estimate_frame_mle(synthetic_log_dir, capsys):
    """``vgraph estimate LOG --mode frame --method mle`` writes every frame's estimate (interior
    frames' p within 1e-2 rad/s noise-free); ``--method mle`` with a graph mode is refused in
    one line, exit 2."""
    directory, log = synthetic_log_dir(n_frames=12, n_points=60)
    assert main(["estimate", str(directory), "--mode", "frame", "--method", "mle",
                 "--quiet"]) == 0
    est = flightlog.read_estimates(directory / "estimates.csv")
    assert len(est["t_s"]) == 12
    truth_p = np.interp(est["t_s"], log.truth["t_s"], log.truth["p_rad_s"])
    assert np.max(np.abs(est["p_rad_s"][1:-1] - truth_p[1:-1])) < 1e-2
    capsys.readouterr()
    assert main(["estimate", str(directory), "--method", "mle", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "per-frame solve" in err and len(err.strip().splitlines()) == 1


def test_grid_spread_follows_the_likelihood_over_the_grid():
    """A flat cost spreads the rates and angles as the grid's own spread; one direction far
    below the rest (by 200 chi-square units) takes all the weight: no spread."""
    rng = np.random.default_rng(4)
    R = np.eye(3)
    T = mle.MLE_GRID
    omega = rng.normal(0.0, 0.01, (len(T), 3))
    flat = np.zeros(len(T))
    s_w, s_a = mle.grid_spread(omega, flat, T, 1.0, R)
    np.testing.assert_allclose(s_w, omega.std(axis=0), rtol=1e-12)
    angles = np.column_stack([np.arctan2(T[:, 2], T[:, 0]), np.arcsin(T[:, 1])])
    np.testing.assert_allclose(s_a, angles.std(axis=0), rtol=1e-9)
    sharp = np.full(len(T), 200.0)
    sharp[17] = 0.0
    s_w, s_a = mle.grid_spread(omega, sharp, T, 1.0, R)
    assert np.all(s_w < 1e-12) and np.all(s_a < 1e-12)
