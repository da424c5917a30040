"""The per-frame estimators J1, J2, J3 on flow with known truth (frames: tests/frame_cases.py).

End to end through the public entry points: recovery, the minimum reached, signs, sigmas,
statuses, options and logs.
"""
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import numericalDerivative11

from frame_cases import MOUNTS, NOISE_05PX, SPEED, make_frame
from vgraph import frame as fs
from vgraph.datasets.camera import CameraModel
from vgraph.datasets.synthetic import camera_mount, make_synthetic_log
from vgraph.factors import flow_model as fm
from vgraph.factors import frames
from vgraph.factors.foe_residual import expansion, foe_residual, translational_flow_estimate
from vgraph.flow import FrameFlow, log_flows
from vgraph.frame import FrameOptions
from vgraph.frame.parallax import fit_foe


# ------------------------------------------------------------------ noise-free recovery

@pytest.mark.parametrize("mount", MOUNTS)
@pytest.mark.parametrize("method", fs.METHODS)
def test_noise_free_recovers_rates_and_angles(method, mount):
    """Tolerances: rates 1e-8 rad/s, alpha and beta 1e-8 rad, over three frames."""
    rng = np.random.default_rng(0)
    for alpha, beta in [(0.1, -0.05), (-0.15, 0.2), (0.3, 0.0)]:
        flow, R, truth = make_frame(rng, MOUNTS[mount], alpha=alpha, beta=beta)
        est = fs.solve_frame(flow, R, method, trim_speed_m_s=SPEED)
        assert est.status == "ok"
        assert est.n_features == len(flow) and est.t_s == flow.t_s
        np.testing.assert_allclose(est.omega, truth["omega_body"], atol=1e-8)
        assert abs(est.alpha - alpha) < 1e-8 and abs(est.beta - beta) < 1e-8


@pytest.mark.parametrize("method", ["j1", "j2"])
def test_wrong_trim_speed_changes_nothing_but_depth(method):
    """The V/d scale ambiguity: J2's cost scales by (V'/V)^2 and J1's depths absorb |V|, so a
    trim speed 40 % low or 50 % high gives the same rates and angles (to 1e-9, noise-free and
    0.5 px noise); J1's inverse depths scale by V/V'."""
    rng = np.random.default_rng(1)
    for noise in (0.0, NOISE_05PX):
        flow, R, truth = make_frame(rng, MOUNTS["pitched25"], noise=noise)
        right = fs.solve_frame_details(flow, R, method, SPEED)
        for k in (0.6, 1.5):
            wrong = fs.solve_frame_details(flow, R, method, k * SPEED)
            assert wrong.status == "ok"
            np.testing.assert_allclose(wrong.omega_body, right.omega_body, atol=1e-9)
            np.testing.assert_allclose([wrong.alpha, wrong.beta], [right.alpha, right.beta],
                                       atol=1e-9)
            if method == "j1":
                np.testing.assert_allclose(wrong.inv_depth, right.inv_depth / k, rtol=1e-6)
                np.testing.assert_allclose(wrong.cost, right.cost, rtol=1e-6)
            else:
                np.testing.assert_allclose(wrong.cost, right.cost * k * k, rtol=1e-6, atol=1e-20)
        if noise == 0.0:
            np.testing.assert_allclose(right.inv_depth if method == "j1" else truth["inv_depth"],
                                       truth["inv_depth"], rtol=1e-6)


# ------------------------------------------------------------------ noisy: the minimum is reached

@pytest.mark.parametrize("mount", MOUNTS)
@pytest.mark.parametrize("method", fs.METHODS)
def test_noisy_cost_at_estimate_not_above_truth(method, mount):
    """0.5 px noise, 40 and 100 features, four frames: the method's own cost at its estimate is
    at most its cost at the truth (J1: true rates, velocity and depths; J2: true rates and
    velocity; J3: true rates and FOE), and the reported cost is that cost. Estimates are also
    near the truth: rates within 0.1 rad/s, alpha and beta within 10 deg."""
    rng = np.random.default_rng(2)
    for n in (40, 100, 40, 100):
        flow, R, truth = make_frame(rng, MOUNTS[mount], n=n, noise=NOISE_05PX,
                                alpha=rng.uniform(-0.2, 0.3), beta=rng.uniform(-0.3, 0.3))
        sol = fs.solve_frame_details(flow, R, method, SPEED)
        assert sol.status == "ok" and sol.converged
        om, V = truth["omega_cam"], truth["V_cam"]
        if method == "j1":
            at_truth = fs.j1_cost(flow, om, V, truth["inv_depth"])
            at_est = fs.j1_cost(flow, sol.omega_cam, SPEED * sol.t_solver, sol.inv_depth)
        elif method == "j2":
            at_truth = fs.j2_cost(flow, om, V)
            at_est = fs.j2_cost(flow, sol.omega_cam, SPEED * sol.t_solver)
        else:
            at_truth = fs.j3_cost(flow, om, V[0] / V[2], V[1] / V[2])
            t = sol.t_solver
            at_est = fs.j3_cost(flow, sol.omega_cam, t[0] / t[2], t[1] / t[2])
        np.testing.assert_allclose(sol.cost, at_est, rtol=1e-9)
        assert at_est <= at_truth * (1 + 1e-12)
        assert np.max(np.abs(sol.omega_body - truth["omega_body"])) < 0.1
        assert abs(sol.alpha - truth["alpha"]) < np.deg2rad(10)
        assert abs(sol.beta - truth["beta"]) < np.deg2rad(10)


@pytest.mark.parametrize("method", fs.METHODS)
def test_solution_is_a_stationary_point(method):
    """At the estimate a Gauss-Newton step of the method's reduced cost, built from GTSAM's
    numerical Jacobian of the residuals, is below 1e-7 (rad/s, rad): no better point nearby."""
    rng = np.random.default_rng(3)
    flow, R, truth = make_frame(rng, MOUNTS["nose"], n=60, noise=NOISE_05PX)
    sol = fs.solve_frame_details(flow, R, method, SPEED)
    a, b = frames.wind_angles_from_velocity(R @ sol.t_solver)

    def residual(x):
        if method == "j3":
            t = np.array([x[3], x[4], 1.0])
        else:
            t = R.T @ frames.velocity_direction_from_wind_angles(x[3], x[4])
        return foe_residual(flow.mu, flow.nu, flow.mu_dot, flow.nu_dot, x[:3], t,
                            whiten=(method == "j1"))

    t = sol.t_solver
    x = np.r_[sol.omega_cam, (t[0] / t[2], t[1] / t[2]) if method == "j3" else (a, b)]
    J = numericalDerivative11(residual, x)
    step = np.linalg.solve(J.T @ J, J.T @ residual(x))
    assert np.max(np.abs(step)) < 1e-7


# ------------------------------------------------------------------ mirror, mounts, sign

@pytest.mark.parametrize("method", fs.METHODS)
@pytest.mark.parametrize("alpha, beta", [(-0.15, 0.45), (0.25, -0.45)])
def test_large_sideslip_signs_right(method, alpha, beta):
    """Sideslip of +-26 deg and alpha of either sign: the mirror solution (``-t``, same FOE
    collinearity cost) is rejected; angles to 1e-8 rad noise-free, 3 deg with 0.5 px noise."""
    rng = np.random.default_rng(4)
    for noise, tol in ((0.0, 1e-8), (NOISE_05PX, np.deg2rad(3.0))):
        flow, R, truth = make_frame(rng, MOUNTS["nose"], alpha=alpha, beta=beta, noise=noise)
        sol = fs.solve_frame_details(flow, R, method, SPEED)
        assert abs(sol.alpha - alpha) < tol and abs(sol.beta - beta) < tol
        assert np.all(expansion(flow.mu, flow.nu, flow.mu_dot, flow.nu_dot, truth["omega_cam"],
                                sol.t_cam) > 0) or noise
        assert sol.t_cam @ truth["V_cam"] > 0


def test_j3_rates_api_and_cost():
    rng = np.random.default_rng(5)
    flow, R, truth = make_frame(rng, MOUNTS["pitched25"], noise=NOISE_05PX)
    omega, t, cost = fs.solve_j3_rates(flow)
    assert omega.shape == (3,) and t.shape == (3,)
    np.testing.assert_allclose(np.linalg.norm(t), 1.0)
    assert t @ truth["V_cam"] > 0  # signed along the motion
    np.testing.assert_allclose(cost, fs.j3_cost(flow, omega, t[0] / t[2], t[1] / t[2]),
                               rtol=1e-12)
    np.testing.assert_allclose(omega, truth["omega_cam"], atol=0.05)


def test_parallax_step_with_all_features_reproduces_step_one_foe():
    """At fixed rates Eq. 41 is the division-free Eq. 30 with weight p^2: keeping every feature,
    the parallax step returns J3's step-one FOE (to 1e-8)."""
    rng = np.random.default_rng(12)
    flow, R, truth = make_frame(rng, MOUNTS["yawed20rolled"], noise=NOISE_05PX)
    omega, t1, _ = fs.solve_j3_rates(flow)
    mu_T, nu_T, _ = translational_flow_estimate(flow.mu, flow.nu, flow.mu_dot, flow.nu_dot,
                                                omega)
    t2, info = fit_foe(flow.mu, flow.nu, mu_T, nu_T, keep=None, weight="parallax2")
    np.testing.assert_allclose(t2, t1, atol=1e-8)


def test_every_method_gives_sigmas():
    """Rates and wind-angle standard deviations are finite, positive and of the size 0.5 px
    noise allows (below 0.05 rad/s and 2 deg) for every method, and reach the FrameEstimate."""
    rng = np.random.default_rng(6)
    flow, R, truth = make_frame(rng, MOUNTS["nose"], noise=NOISE_05PX)
    for method in fs.METHODS:
        e = fs.solve_frame(flow, R, method, SPEED)
        assert e.status == "ok"
        assert np.all(np.isfinite(e.sigma_omega)) and np.all(e.sigma_omega > 0)
        assert np.all(e.sigma_omega < 0.05)
        assert 0 < e.sigma_alpha < np.deg2rad(2) and 0 < e.sigma_beta < np.deg2rad(2)


def _monte_carlo(method, mount, n_trials, n=60, seed=20, **kw):
    """Estimates and predicted sigmas over noisy copies of one frame (same features, new noise).

    Returns errors (T, 5) and sigmas (T, 5): p, q, r (rad/s), alpha, beta (rad); statuses."""
    rng = np.random.default_rng(seed)
    flow0, R, truth = make_frame(np.random.default_rng(seed), MOUNTS[mount], n=n,
                             omega_body=[0.2, -0.1, 0.15], **kw)
    err, sig, status = [], [], []
    for _ in range(n_trials):
        f = flow0.subset(np.arange(n))
        f.mu_dot = f.mu_dot + rng.normal(scale=NOISE_05PX, size=n)
        f.nu_dot = f.nu_dot + rng.normal(scale=NOISE_05PX, size=n)
        s = fs.solve_frame_details(f, R, method, SPEED, max_wind_sigma_rad=np.inf)
        a, b = frames.wind_angles_from_velocity(R @ s.t_cam)
        err.append(np.r_[s.omega_body - truth["omega_body"], a - truth["alpha"],
                         b - truth["beta"]])
        sig.append(np.r_[s.sigma_omega, s.sigma_alpha, s.sigma_beta])
        status.append(s.status)
    return np.array(err), np.array(sig), status


@pytest.mark.parametrize("method", fs.METHODS)
@pytest.mark.parametrize("mount", ["pitched25", "yawed20rolled"])
def test_predicted_sigmas_match_monte_carlo(method, mount):
    """Over 60 noisy copies of a frame (60 features, 0.5 px), the RMS predicted standard
    deviation of each of p, q, r, alpha, beta is within a factor 1.5 of the empirical spread
    (standard deviation about the mean: J2/J3 are slightly biased at this noise, which a
    standard deviation does not describe). Measured ratios 0.75-1.1 (150 trials)."""
    err, sig, status = _monte_carlo(method, mount, 60)
    assert set(status) == {"ok"}
    ratio = np.sqrt(np.mean(sig ** 2, axis=0)) / np.std(err, axis=0)
    assert np.all(ratio > 1 / 1.5) and np.all(ratio < 1.5), ratio


@pytest.mark.parametrize("method", fs.METHODS)
def test_linear_response_matches_resolving(method):
    """The first-order response of the solution to the measured flow (which every sigma is
    built from) matches re-solving the frame with each flow component perturbed (GTSAM's
    numerical derivative; a noise-free frame of 12 features, where Gauss-Newton's response is
    exact)."""
    rng = np.random.default_rng(13)
    flow, R, _ = make_frame(rng, MOUNTS["yawed20rolled"], n=12)
    n = len(flow)
    sol = fs.solve_frame_details(flow, R, method, SPEED)

    def solve(z):
        f = FrameFlow(0, 0.0, np.arange(n), flow.mu, flow.nu, z[:n], z[n:])
        s = fs.solve_frame_details(f, R, method, SPEED, gtol=1e-14, xtol=1e-15,
                                   max_wind_sigma_rad=np.inf)
        t = s.t_solver
        d = (t[0] / t[2], t[1] / t[2]) if method == "j3" else \
            frames.wind_angles_from_velocity(R @ t)
        return np.r_[s.omega_cam, d]

    G = sol.response["G"]
    num = numericalDerivative11(solve, np.r_[flow.mu_dot, flow.nu_dot], 1e-6)
    np.testing.assert_allclose(G, num, atol=2e-4 * np.abs(num).max())


@pytest.mark.parametrize("method", fs.METHODS)
@pytest.mark.parametrize("n", [30, 100, 1000])
def test_pure_rotation_with_noise_is_no_parallax(method, n):
    """No translation, 0.5 px noise: the translational flow is noise alone. However many
    features (the apparent information of noise grows with their number), every frame is
    ``no_parallax`` with alpha, beta NaN, and the rates kept (within 5 predicted sigmas)."""
    rng = np.random.default_rng(14)
    for _ in range(3):
        flow, R, truth = make_frame(rng, MOUNTS["nose"], n=n, speed=0.0, noise=NOISE_05PX)
        e = fs.solve_frame(flow, R, method, SPEED)
        assert e.status == "no_parallax" and np.isnan(e.alpha) and np.isnan(e.beta)
        assert np.all(np.abs(e.omega - truth["omega_body"]) < 5 * e.sigma_omega)


@pytest.mark.parametrize("method", fs.METHODS)
def test_far_scene_is_no_parallax_near_scene_ok(method):
    """The paper flight's climb: only background 5-12 km away at 150 m/s (u/d ~ 0.02 /s, below
    the 0.027 /s flow noise): ``no_parallax``. The same frame with depths 30-1500 m is ``ok``."""
    rng = np.random.default_rng(15)
    for _ in range(3):
        flow, R, truth = make_frame(rng, MOUNTS["nose"], n=60, noise=NOISE_05PX,
                                depth_range=(5000.0, 12000.0))
        e = fs.solve_frame(flow, R, method, SPEED)
        assert e.status == "no_parallax" and np.isnan(e.alpha)
        assert np.all(np.isfinite(e.omega)) and np.all(np.isfinite(e.sigma_omega))
        flow, R, truth = make_frame(rng, MOUNTS["nose"], n=60, noise=NOISE_05PX)
        assert fs.solve_frame(flow, R, method, SPEED).status == "ok"


def test_max_wind_sigma_decides_no_parallax():
    """A frame whose predicted alpha/beta sigma is s: ok when the limit is above s, no_parallax
    (same rates and sigmas, alpha and beta NaN) when it is below."""
    rng = np.random.default_rng(16)
    flow, R, _ = make_frame(rng, MOUNTS["pitched25"], n=40, noise=NOISE_05PX)
    for method in fs.METHODS:
        ok = fs.solve_frame(flow, R, method, SPEED, max_wind_sigma_rad=np.inf)
        s = max(ok.sigma_alpha, ok.sigma_beta)
        assert ok.status == "ok" and np.isfinite(s)
        assert fs.solve_frame(flow, R, method, SPEED,
                              max_wind_sigma_rad=1.01 * s).status == "ok"
        no = fs.solve_frame(flow, R, method, SPEED, max_wind_sigma_rad=0.99 * s)
        assert no.status == "no_parallax" and np.isnan(no.alpha) and np.isnan(no.beta)
        np.testing.assert_array_equal(no.omega, ok.omega)
        np.testing.assert_array_equal(no.sigma_omega, ok.sigma_omega)
    for bad in (0.0, -1.0, np.nan, "x"):
        with pytest.raises(ValueError, match="max_wind_sigma_rad"):
            fs.solve_frame(flow, R, "j3", max_wind_sigma_rad=bad)


# ------------------------------------------------------------------ degenerate frames

@pytest.mark.parametrize("method", fs.METHODS)
def test_degenerate_frames_statuses(method):
    rng = np.random.default_rng(7)
    R = frames.body_from_paper(MOUNTS["nose"])
    flow, _, truth = make_frame(rng, MOUNTS["nose"], n=30)
    assert fs.solve_frame(flow.subset(np.arange(4)), R, method, SPEED).status == \
        "too_few_features"
    empty = fs.solve_frame(flow.subset(np.arange(0)), R, method, SPEED)
    assert empty.status == "too_few_features" and np.all(np.isnan(empty.omega))
    # non-finite features are dropped before counting
    bad = flow.subset(np.arange(6))
    bad.mu_dot[[0, 1]] = np.nan
    assert fs.solve_frame(bad, R, method, SPEED).status == "too_few_features"
    # zero translation: the rates are found, the FOE is not
    still, _, tr = make_frame(rng, MOUNTS["nose"], n=30, speed=0.0)
    est = fs.solve_frame(still, R, method, SPEED)
    assert est.status == "no_parallax" and np.isnan(est.alpha) and np.isnan(est.beta)
    np.testing.assert_allclose(est.omega, tr["omega_body"], atol=1e-8)
    # all features on one image line
    mu = np.linspace(-0.3, 0.3, 20)
    nu = 0.4 * mu - 0.1
    md, nd = fm.optical_flow(mu, nu, truth["omega_cam"], truth["V_cam"], np.full(20, 200.0))
    line = FrameFlow(0, 0.0, np.arange(20), mu, nu, md, nd)
    assert fs.solve_frame(line, R, method, SPEED).status == "collinear_features"
    if method != "j3":
        est = fs.solve_frame(flow, R, method)
        assert est.status == "no_trim_speed" and np.all(np.isnan(est.omega))


def test_bad_input():
    rng = np.random.default_rng(8)
    flow, R, _ = make_frame(rng, MOUNTS["nose"], n=10)
    with pytest.raises(ValueError, match="method must be one of"):
        fs.solve_frame(flow, R, "j4")
    with pytest.raises(ValueError, match="rotation"):
        fs.solve_frame(flow, 2 * R, "j3")
    with pytest.raises(ValueError, match="trim_speed_m_s"):
        fs.solve_frame(flow, R, "j2", trim_speed_m_s=-1.0)
    with pytest.raises(TypeError, match="unknown option"):
        fs.solve_frame(flow, R, "j3", keep_fraction=0.5)
    with pytest.raises(TypeError, match="FrameFlow"):
        fs.solve_frame({"mu": flow.mu}, R, "j3")


# ------------------------------------------------------------------ options

def test_options_object_equals_keyword_overrides():
    """``options=FrameOptions(...)`` and the same keyword overrides give identical estimates;
    an override replaces the object's field; an unknown name raises TypeError naming it; a bad
    value raises ValueError at construction, naming the field."""
    rng = np.random.default_rng(18)
    flow, R, _ = make_frame(rng, MOUNTS["pitched25"], n=60, noise=NOISE_05PX)
    opts = FrameOptions(keep=0.5, weight="inverse_variance", max_features=40, rng_seed=3)

    def values(e):
        return np.r_[e.omega, e.alpha, e.beta, e.sigma_omega, e.sigma_alpha, e.sigma_beta]

    for method in fs.METHODS:
        a = fs.solve_frame(flow, R, method, SPEED, options=opts)
        b = fs.solve_frame(flow, R, method, SPEED, keep=0.5, weight="inverse_variance",
                           max_features=40, rng_seed=3)
        assert a.status == b.status == "ok" and a.n_features == b.n_features == 40
        np.testing.assert_array_equal(values(a), values(b))
        assert fs.solve_frame(flow, R, method, SPEED, options=opts,
                              max_features=None).n_features == 60
    with pytest.raises(TypeError, match="keep_fraction"):
        fs.solve_frame(flow, R, "j3", options=opts, keep_fraction=0.5)
    with pytest.raises(TypeError, match="FrameOptions"):
        fs.solve_frame(flow, R, "j3", options={"keep": 0.5})
    for bad in ({"max_iter": 0}, {"gtol": -1.0}, {"xtol": np.nan}, {"keep": 0.0},
                {"weight": "square"}, {"min_parallax": "x"}, {"max_features": 0},
                {"rng_seed": -1}, {"max_wind_sigma_rad": 0.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            FrameOptions(**bad)


def test_solve_log_takes_options():
    """solve_log with ``options``: its ``max_features`` is the budget unless the call gives one
    (an integer or ``"all"``); the estimates are solve_frame's with those options."""
    cam = CameraModel.from_fov(trim_speed_m_s=SPEED)
    rng = np.random.default_rng(19)
    flows = [make_frame(rng, cam.R_body_camera, n=120, noise=NOISE_05PX)[0] for _ in range(2)]
    opts = FrameOptions(max_features=50, keep=0.5)
    est = fs.solve_log(flows, cam, "j3", options=opts)
    assert [e.n_features for e in est] == [50, 50]
    ref = fs.solve_frame(flows[1], cam.R_body_paper, "j3", options=opts)
    np.testing.assert_array_equal(est[1].omega, ref.omega)
    assert est[1].alpha == ref.alpha and est[1].beta == ref.beta
    assert fs.solve_log(flows, cam, "j3", 30, options=opts)[0].n_features == 30
    assert fs.solve_log(flows, cam, "j3", "all", options=opts)[0].n_features == 120


# ------------------------------------------------------------------ logs end to end

def test_solve_log_on_a_synthetic_log():
    """A synthetic log (pitched-down 25 deg camera, no pixel noise): every method recovers the
    truth to what central-difference flow allows at interior frames (3e-3 rad/s, 0.2 deg;
    measured: 1.4e-3 rad/s, 0.1 deg)."""
    log = make_synthetic_log(n_frames=5, n_points=120, seed=3,
                             R_body_camera=camera_mount(pitch_down_rad=np.deg2rad(25.0)))
    flows = log_flows(log)
    truth = log.truth
    for method in fs.METHODS:
        est = fs.solve_log(flows, log.camera, method, max_features=80)
        assert len(est) == len(flows)
        for e in est[1:-1]:  # end frames have one-sided differences
            k = int(np.argmin(np.abs(truth["t_s"] - e.t_s)))
            assert e.status == "ok" and e.n_features == 80
            np.testing.assert_allclose(
                e.omega, [truth["p_rad_s"][k], truth["q_rad_s"][k], truth["r_rad_s"][k]],
                atol=3e-3)
            assert abs(e.alpha - truth["alpha_rad"][k]) < np.deg2rad(0.2)
            assert abs(e.beta - truth["beta_rad"][k]) < np.deg2rad(0.2)
    with pytest.raises(ValueError, match="method"):
        fs.solve_log(flows, log.camera, "j5")


def test_solve_log_without_trim_speed():
    cam = CameraModel.from_fov()
    rng = np.random.default_rng(10)
    flows = [make_frame(rng, cam.R_body_camera)[0] for _ in range(2)]
    assert [e.status for e in fs.solve_log(flows, cam, "j2")] == ["no_trim_speed"] * 2
    assert [e.status for e in fs.solve_log(flows, cam, "j3")] == ["ok"] * 2


def test_solve_log_default_feature_budget():
    """``max_features=None`` applies DEFAULT_MAX_FEATURES per method (J1 a budget, J2/J3 all),
    ``"all"`` keeps every feature, an integer is used as given."""
    cam = CameraModel.from_fov(trim_speed_m_s=SPEED)
    rng = np.random.default_rng(17)
    n = 450
    flows = [make_frame(rng, cam.R_body_camera, n=n, noise=NOISE_05PX)[0]]
    budget = fs.DEFAULT_MAX_FEATURES["j1"]
    assert budget is not None and budget < n
    assert fs.solve_log(flows, cam, "j1")[0].n_features == budget
    assert fs.solve_log(flows, cam, "j1", max_features="all")[0].n_features == n
    assert fs.solve_log(flows, cam, "j3")[0].n_features == n
    assert fs.solve_log(flows, cam, "j3", max_features=50)[0].n_features == 50
    with pytest.raises(ValueError, match="max_features"):
        fs.solve_log(flows, cam, "j3", max_features="most")
