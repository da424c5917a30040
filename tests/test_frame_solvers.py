"""The per-frame estimators J1, J2, J3 on flow with known truth.

Frames are built from :mod:`vgraph.factors.flow_model`: random features (60 deg x 47 deg field), depths
30-1500 m, known body rates and velocity, for a nose camera and cameras turned 25 deg (pitched
down) and 20 deg (yawed right, rolled). "0.5 px" flow noise is Gaussian with std
``0.5 px / 554 px * 30 /s = 0.027 /s`` on each flow component (0.5 px position noise at 30 fps,
focal length 554 px: a 640 px wide 60 deg camera).
"""
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import numericalDerivative11

from vgraph.datasets.camera import CameraModel
from vgraph.datasets.synthetic import camera_mount, make_synthetic_log
from vgraph.factors import flow_model as fm
from vgraph.factors import frames
from vgraph.factors.foe_residual import expansion, foe_residual, translational_flow_estimate
from vgraph import frame_solvers as fs
from vgraph import least_squares
from vgraph.flow import FrameFlow, log_flows
from vgraph.least_squares import levenberg_marquardt, solve_small
from vgraph.parallax import fit_foe, tangent_basis

NOISE_05PX = 0.5 / 554.0 * 30.0
SPEED = 150.0
MOUNTS = {
    "nose": frames.R_BODY_CAMERA_NOSE,
    "pitched25": camera_mount(pitch_down_rad=np.deg2rad(25.0)),
    "yawed20rolled": camera_mount(yaw_right_rad=np.deg2rad(20.0), roll_rad=np.deg2rad(15.0)),
}


def _frame(rng, R_body_camera, n=100, alpha=0.1, beta=-0.05, speed=SPEED, noise=0.0,
           omega_body=None, depth_range=(30.0, 1500.0)):
    """A FrameFlow with truth (camera axes: omega, V, inverse depths; body: omega, alpha, beta)."""
    R = frames.body_from_paper(R_body_camera)
    omega_body = rng.normal(scale=0.3, size=3) if omega_body is None else np.asarray(omega_body)
    V_body = speed * frames.velocity_direction_from_wind_angles(alpha, beta)
    omega, V = R.T @ omega_body, R.T @ V_body
    mu, nu = rng.uniform(-0.39, 0.39, n), rng.uniform(-0.58, 0.58, n)
    depth = rng.uniform(*depth_range, n)
    md, nd = fm.optical_flow(mu, nu, omega, V, depth)
    md = md + rng.normal(scale=noise, size=n) if noise else md
    nd = nd + rng.normal(scale=noise, size=n) if noise else nd
    flow = FrameFlow(7, 0.25, np.arange(n), mu, nu, md, nd)
    truth = dict(omega_cam=omega, V_cam=V, inv_depth=1.0 / depth, omega_body=omega_body,
                 alpha=alpha, beta=beta)
    return flow, R, truth


# ------------------------------------------------------------------ noise-free recovery

@pytest.mark.parametrize("mount", MOUNTS)
@pytest.mark.parametrize("method", fs.METHODS)
def test_noise_free_recovers_rates_and_angles(method, mount):
    """Tolerances: rates 1e-8 rad/s, alpha and beta 1e-8 rad, over three frames."""
    rng = np.random.default_rng(0)
    for alpha, beta in [(0.1, -0.05), (-0.15, 0.2), (0.3, 0.0)]:
        flow, R, truth = _frame(rng, MOUNTS[mount], alpha=alpha, beta=beta)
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
        flow, R, truth = _frame(rng, MOUNTS["pitched25"], noise=noise)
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
        flow, R, truth = _frame(rng, MOUNTS[mount], n=n, noise=NOISE_05PX,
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
    flow, R, truth = _frame(rng, MOUNTS["nose"], n=60, noise=NOISE_05PX)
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
        flow, R, truth = _frame(rng, MOUNTS["nose"], alpha=alpha, beta=beta, noise=noise)
        sol = fs.solve_frame_details(flow, R, method, SPEED)
        assert abs(sol.alpha - alpha) < tol and abs(sol.beta - beta) < tol
        assert np.all(expansion(flow.mu, flow.nu, flow.mu_dot, flow.nu_dot, truth["omega_cam"],
                                sol.t_cam) > 0) or noise
        assert sol.t_cam @ truth["V_cam"] > 0


def test_j3_rates_api_and_cost():
    rng = np.random.default_rng(5)
    flow, R, truth = _frame(rng, MOUNTS["pitched25"], noise=NOISE_05PX)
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
    flow, R, truth = _frame(rng, MOUNTS["yawed20rolled"], noise=NOISE_05PX)
    omega, t1, _ = fs.solve_j3_rates(flow)
    mu_T, nu_T, _ = translational_flow_estimate(flow.mu, flow.nu, flow.mu_dot, flow.nu_dot,
                                                omega)
    t2, info = fit_foe(flow.mu, flow.nu, mu_T, nu_T, keep=None, weight="parallax2")
    np.testing.assert_allclose(t2, t1, atol=1e-8)


def test_every_method_gives_sigmas():
    """Rates and wind-angle standard deviations are finite, positive and of the size 0.5 px
    noise allows (below 0.05 rad/s and 2 deg) for every method, and reach the FrameEstimate."""
    rng = np.random.default_rng(6)
    flow, R, truth = _frame(rng, MOUNTS["nose"], noise=NOISE_05PX)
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
    flow0, R, truth = _frame(np.random.default_rng(seed), MOUNTS[mount], n=n,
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


def test_wind_angle_jacobian():
    for d in ([0.9, 0.1, 0.2], [0.5, -0.6, -0.3]):
        d = np.asarray(d) / np.linalg.norm(d)
        num = numericalDerivative11(lambda v: np.array(frames.wind_angles_from_velocity(v)), d)
        np.testing.assert_allclose(fs._wind_angle_jacobian(d), num, atol=1e-7)


@pytest.mark.parametrize("method", fs.METHODS)
def test_linear_response_matches_resolving(method):
    """The first-order response of the solution to the measured flow (which every sigma is
    built from) matches re-solving the frame with each flow component perturbed (GTSAM's
    numerical derivative; a noise-free frame of 12 features, where Gauss-Newton's response is
    exact)."""
    rng = np.random.default_rng(13)
    flow, R, _ = _frame(rng, MOUNTS["yawed20rolled"], n=12)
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

    G = sol._response["G"]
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
        flow, R, truth = _frame(rng, MOUNTS["nose"], n=n, speed=0.0, noise=NOISE_05PX)
        e = fs.solve_frame(flow, R, method, SPEED)
        assert e.status == "no_parallax" and np.isnan(e.alpha) and np.isnan(e.beta)
        assert np.all(np.abs(e.omega - truth["omega_body"]) < 5 * e.sigma_omega)


@pytest.mark.parametrize("method", fs.METHODS)
def test_far_scene_is_no_parallax_near_scene_ok(method):
    """The paper flight's climb: only background 5-12 km away at 150 m/s (u/d ~ 0.02 /s, below
    the 0.027 /s flow noise): ``no_parallax``. The same frame with depths 30-1500 m is ``ok``."""
    rng = np.random.default_rng(15)
    for _ in range(3):
        flow, R, truth = _frame(rng, MOUNTS["nose"], n=60, noise=NOISE_05PX,
                                depth_range=(5000.0, 12000.0))
        e = fs.solve_frame(flow, R, method, SPEED)
        assert e.status == "no_parallax" and np.isnan(e.alpha)
        assert np.all(np.isfinite(e.omega)) and np.all(np.isfinite(e.sigma_omega))
        flow, R, truth = _frame(rng, MOUNTS["nose"], n=60, noise=NOISE_05PX)
        assert fs.solve_frame(flow, R, method, SPEED).status == "ok"


def test_max_wind_sigma_decides_no_parallax():
    """A frame whose predicted alpha/beta sigma is s: ok when the limit is above s, no_parallax
    (same rates and sigmas, alpha and beta NaN) when it is below."""
    rng = np.random.default_rng(16)
    flow, R, _ = _frame(rng, MOUNTS["pitched25"], n=40, noise=NOISE_05PX)
    for method in fs.METHODS:
        ok = fs.solve_frame(flow, R, method, SPEED, max_wind_sigma_rad=np.inf)
        s = max(ok.sigma_alpha, ok.sigma_beta)
        assert ok.status == "ok" and np.isfinite(s)
        assert fs.solve_frame(flow, R, method, SPEED, max_wind_sigma_rad=1.01 * s).status == "ok"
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
    flow, _, truth = _frame(rng, MOUNTS["nose"], n=30)
    assert fs.solve_frame(flow.subset(np.arange(4)), R, method, SPEED).status == \
        "too_few_features"
    empty = fs.solve_frame(flow.subset(np.arange(0)), R, method, SPEED)
    assert empty.status == "too_few_features" and np.all(np.isnan(empty.omega))
    # non-finite features are dropped before counting
    bad = flow.subset(np.arange(6))
    bad.mu_dot[[0, 1]] = np.nan
    assert fs.solve_frame(bad, R, method, SPEED).status == "too_few_features"
    # zero translation: the rates are found, the FOE is not
    still, _, tr = _frame(rng, MOUNTS["nose"], n=30, speed=0.0)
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
    flow, R, _ = _frame(rng, MOUNTS["nose"], n=10)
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


# ------------------------------------------------------------------ Jacobians

def test_gram_form_equals_residual_form_with_its_jacobians():
    """The Gram-matrix normal equations (cost, J^T r, J^T J) used in J2/J3 match the residuals
    and their Jacobians from GTSAM's numerical derivative, for both parametrisations."""
    rng = np.random.default_rng(9)
    flow, R, truth = _frame(rng, MOUNTS["yawed20rolled"], n=25, noise=NOISE_05PX)
    mu, nu, md, nd = flow.mu, flow.nu, flow.mu_dot, flow.nu_dot
    S = fs.foe_gram(mu, nu, md, nd)
    for direction in (fs._plane_direction, fs._wind_direction(R, SPEED)):
        x = np.r_[truth["omega_cam"] + 0.01, 0.2, -0.1]

        def r(xx):
            return foe_residual(mu, nu, md, nd, xx[:3], direction(xx[3:], False)[0])

        J = numericalDerivative11(r, x)
        cost, g, H = fs._gram_normal(S, x, True, direction)
        np.testing.assert_allclose(cost, r(x) @ r(x), rtol=1e-10)
        np.testing.assert_allclose(g, J.T @ r(x), rtol=1e-6, atol=1e-8 * np.abs(g).max())
        np.testing.assert_allclose(H, J.T @ J, rtol=1e-6, atol=1e-8 * np.abs(H).max())


@pytest.mark.parametrize("whiten", [False, True])
def test_solver_residual_jacobians(whiten):
    """The residual functions LM runs on (J3: FOE plane; J2: unwhitened, J1: whitened, over
    wind angles) against GTSAM's numerical derivative."""
    rng = np.random.default_rng(11)
    flow, R, truth = _frame(rng, MOUNTS["pitched25"], n=15, noise=NOISE_05PX)
    args = (flow.mu, flow.nu, flow.mu_dot, flow.nu_dot)
    for direction, x in ((fs._plane_direction, np.r_[truth["omega_cam"], 0.3, -0.2]),
                         (fs._wind_direction(R, 2.0), np.r_[truth["omega_cam"], 0.1, -0.2])):
        residual = fs._residual_function(*args, direction, whiten=whiten)
        np.testing.assert_allclose(residual(x, True)[1],
                                   numericalDerivative11(lambda xx: residual(xx, False)[0], x),
                                   atol=1e-7)


def test_wind_direction_jacobian():
    R = frames.body_from_paper(MOUNTS["pitched25"])
    direction = fs._wind_direction(R, 3.0)
    p = np.array([0.2, -0.3])
    np.testing.assert_allclose(direction(p, True)[1],
                               numericalDerivative11(lambda q: direction(q, False)[0], p),
                               atol=1e-8)


def test_levenberg_marquardt_on_a_known_fit():
    """The small LM: an exponential fit from a poor start reaches the exact parameters (1e-10);
    with too few iterations it says it did not converge."""
    t = np.linspace(0.0, 2.0, 30)
    y = 2.0 * np.exp(-1.3 * t) + 0.5

    def residual(x, jac):
        e = np.exp(-x[1] * t)
        r = x[0] * e + x[2] - y
        return r, (np.column_stack([e, -x[0] * t * e, np.ones_like(t)]) if jac else None)

    res = levenberg_marquardt(residual, [0.1, 5.0, 0.0])
    assert res.converged and res.cost < 1e-20
    np.testing.assert_allclose(res.x, [2.0, 1.3, 0.5], atol=1e-10)
    assert not levenberg_marquardt(residual, [0.1, 5.0, 0.0], max_iter=2).converged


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
    flows = [_frame(rng, cam.R_body_camera)[0] for _ in range(2)]
    assert [e.status for e in fs.solve_log(flows, cam, "j2")] == ["no_trim_speed"] * 2
    assert [e.status for e in fs.solve_log(flows, cam, "j3")] == ["ok"] * 2


def test_solve_log_default_feature_budget():
    """``max_features=None`` applies DEFAULT_MAX_FEATURES per method (J1 a budget, J2/J3 all),
    ``"all"`` keeps every feature, an integer is used as given."""
    cam = CameraModel.from_fov(trim_speed_m_s=SPEED)
    rng = np.random.default_rng(17)
    n = 450
    flows = [_frame(rng, cam.R_body_camera, n=n, noise=NOISE_05PX)[0]]
    budget = fs.DEFAULT_MAX_FEATURES["j1"]
    assert budget is not None and budget < n
    assert fs.solve_log(flows, cam, "j1")[0].n_features == budget
    assert fs.solve_log(flows, cam, "j1", max_features="all")[0].n_features == n
    assert fs.solve_log(flows, cam, "j3")[0].n_features == n
    assert fs.solve_log(flows, cam, "j3", max_features=50)[0].n_features == 50
    with pytest.raises(ValueError, match="max_features"):
        fs.solve_log(flows, cam, "j3", max_features="most")


# ------------------------------------------------------------------ fast pieces vs references

def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _reference_wind_sigma_bound(mu, nu, mu_T, nu_T, t, R, s2):
    """The information bound as first written, one direction at a time (np.linalg.eigh)."""
    B = tangent_basis(t)
    g1, g2 = mu * t[2] - t[0], nu * t[2] - t[1]
    gn = np.maximum(np.hypot(g1, g2), 1e-300)
    A = fm.rotational_flow_matrix(mu, nu)
    J_om = (-A[:, 0, :] * g2[:, None] + A[:, 1, :] * g1[:, None]) / gn[:, None]
    ew = (mu_T * g2 - nu_T * g1) / gn
    c = np.column_stack([nu_T, -mu_T, mu_T * nu - nu_T * mu])
    ds_dt = np.column_stack([-g1, -g2, g1 * mu + g2 * nu]) / gn[:, None]
    J_t = (c / gn[:, None] - (ew / gn)[:, None] * ds_dt) @ B
    u1, u2 = g1 / gn, g2 / gn
    k = (np.column_stack([u2, -u1, u1 * nu - u2 * mu]) / gn[:, None]) @ B
    w = np.sqrt(np.minimum(1.0, (gn / fs.BOUND_FOE_RADIUS) ** 2))[:, None]
    J = np.hstack([J_om, J_t]) * w
    k = k * w
    info = J.T @ J
    info[3:, 3:] -= s2 * (k.T @ k)
    D = info[3:, 3:] - info[3:, :3] @ np.linalg.solve(info[:3, :3], info[:3, 3:])
    evals, evecs = np.linalg.eigh(D)
    null_sd = s2 * np.sqrt(2.0 * np.sum((k @ evecs) ** 4, axis=0))
    if not np.all(evals > fs.NULL_INFO_Z * null_sd):
        return np.full(2, np.inf)
    cov = s2 * (evecs / evals) @ evecs.T
    Jw = fs._wind_angle_jacobian(R @ t) @ R @ B
    return np.sqrt(np.clip(np.diag(Jw @ cov @ Jw.T), 0, None))


def test_wind_sigma_bound_matches_reference():
    """The vectorised bound (both directions in one pass) equals the straightforward
    one-direction version to 1e-9 relative, finite and infinite cases alike, on frames with
    parallax (0.5 px), far scenes and pure rotation, at the solver's and the parallax step's
    directions; one direction alone gives the same as in the pair (1e-12)."""
    rng = np.random.default_rng(30)
    n_inf = n_fin = 0
    for kw in ({}, {"depth_range": (5000.0, 12000.0)}, {"speed": 0.0}, {"n": 20}):
        for mount in ("nose", "pitched25"):
            flow, R, truth = _frame(rng, MOUNTS[mount], noise=NOISE_05PX, **kw)
            sol = fs.solve_frame_details(flow, R, "j3", max_wind_sigma_rad=np.inf)
            mu_T, nu_T, _ = translational_flow_estimate(flow.mu, flow.nu, flow.mu_dot,
                                                        flow.nu_dot, sol.omega_cam)
            s2 = sol.sigma_flow ** 2
            t_other = sol.t_cam if np.all(np.isfinite(sol.t_cam)) else _unit([0.1, -0.05, 1.0])
            T = np.stack([sol.t_solver, t_other])
            got = fs._wind_sigma_bound(flow.mu, flow.nu, mu_T, nu_T, sol.omega_cam, T, R, s2)
            assert got.shape == (2, 2)
            for tk, g in zip(T, got):
                ref = _reference_wind_sigma_bound(flow.mu, flow.nu, mu_T, nu_T, tk, R, s2)
                np.testing.assert_allclose(g, ref, rtol=1e-9)
                np.testing.assert_allclose(
                    fs._wind_sigma_bound(flow.mu, flow.nu, mu_T, nu_T, sol.omega_cam, tk, R,
                                         s2), g, rtol=1e-12)
                n_inf += int(np.all(np.isinf(ref)))
                n_fin += int(np.all(np.isfinite(ref)))
    assert n_inf >= 2 and n_fin >= 2


def test_collinear_matches_svd():
    """The closed-form collinearity test decides as the smallest singular value of the
    centred positions (<= 1e-9 of the largest) on exact lines, lines with offsets of 1e-13 to
    1e-3, and random scatter."""
    rng = np.random.default_rng(31)
    cases = 0
    for offset in (0.0, 1e-13, 1e-11, 1e-7, 1e-3, None):
        for _ in range(5):
            n = int(rng.integers(5, 200))
            x = rng.uniform(-0.5, 0.5, n)
            if offset is None:
                mu, nu = x, rng.uniform(-0.5, 0.5, n)
            else:
                ang = rng.uniform(0, np.pi)
                along, across = x, offset * rng.normal(size=n)
                mu = 0.1 + np.cos(ang) * along - np.sin(ang) * across
                nu = -0.2 + np.sin(ang) * along + np.cos(ang) * across
            s = np.linalg.svd(np.column_stack([mu - mu.mean(), nu - nu.mean()]),
                              compute_uv=False)
            assert fs._collinear(mu, nu) == (not s[-1] > 1e-9 * max(s[0], 1e-300))
            cases += fs._collinear(mu, nu)
    assert 10 <= cases < 30
    mu = np.linspace(-0.3, 0.3, 20)
    assert fs._collinear(mu, 0.4 * mu - 0.1) and fs._collinear(mu, np.zeros(20))
    assert fs._collinear(np.zeros(20), mu)


@pytest.mark.parametrize("fallback", [False, True])
def test_solve_small_matches_numpy_solve(fallback, monkeypatch):
    """least_squares.solve_small: np.linalg.solve's result (to 1e-13) for one system, stacks,
    and matrix right-hand sides; NaN for a singular system (only that one, in a stack); also
    through its fallback (plain np.linalg, for a numpy without the gufuncs). eigh_small:
    np.linalg.eigh's result."""
    if fallback:
        monkeypatch.setattr(least_squares, "_solve1", None)
    rng = np.random.default_rng(32)
    m = rng.normal(size=(4, 4))
    evals, evecs = least_squares.eigh_small(m + m.T)
    ref_vals, ref_vecs = np.linalg.eigh(m + m.T)
    np.testing.assert_allclose(evals, ref_vals, rtol=1e-13)
    np.testing.assert_allclose(np.abs(evecs.T @ ref_vecs), np.eye(4), atol=1e-12)
    a = rng.normal(size=(4, 5, 5))
    b = rng.normal(size=(4, 5, 3))
    np.testing.assert_allclose(solve_small(a[0], b[0, :, 0]),
                               np.linalg.solve(a[0], b[0, :, 0]), rtol=1e-13)
    np.testing.assert_allclose(solve_small(a, b), np.linalg.solve(a, b), rtol=1e-13)
    a[2] = 0.0
    with np.errstate(invalid="ignore"):
        assert np.all(np.isnan(solve_small(np.zeros((3, 3)), np.ones(3))))
        x = solve_small(a, b)
        assert x.shape == b.shape and np.all(np.isnan(x[2]))
        if not fallback:  # np.linalg.solve fails the whole stack
            assert np.all(np.isfinite(x[[0, 1, 3]]))


@pytest.mark.parametrize("whiten", [False, True])
def test_residual_function_matches_foe_residual(whiten):
    """The solver's residuals (rotational-flow matrix built once, last Jacobian kept) equal
    vgraph.factors.foe_residual.foe_residual and its Jacobians to 1e-14 relative, also when asked
    again at an earlier point."""
    rng = np.random.default_rng(33)
    flow, R, truth = _frame(rng, MOUNTS["pitched25"], n=30, noise=NOISE_05PX)
    args = (flow.mu, flow.nu, flow.mu_dot, flow.nu_dot)
    for direction in (fs._plane_direction, fs._wind_direction(R, 2.0)):
        residual = fs._residual_function(*args, direction, whiten=whiten)
        xs = [np.r_[truth["omega_cam"] + 0.01 * rng.normal(size=3), rng.normal(0, 0.3, 2)]
              for _ in range(3)]
        for x in xs + xs[::-1]:
            e, J = residual(x, True)
            t, dt = direction(x[3:], True)
            H = [None, None]
            e_ref = foe_residual(*args, x[:3], t, H=H, whiten=whiten)
            np.testing.assert_allclose(e, e_ref, rtol=1e-14, atol=1e-14 * np.abs(e_ref).max())
            np.testing.assert_allclose(residual(x, False)[0], e_ref, rtol=1e-14,
                                       atol=1e-14 * np.abs(e_ref).max())
            J_ref = np.hstack([H[0], H[1] @ dt])
            np.testing.assert_allclose(J, J_ref, rtol=1e-14, atol=1e-14 * np.abs(J_ref).max())


def test_reduced_costs_and_gram_match_direct_solves():
    """foe_gram (built in place) equals the Gram matrix of the stacked residual rows, and the
    batched reduced costs equal, per direction, the cost at the rates of a direct
    np.linalg.lstsq fit of Eq. 38 at that FOE (rates 1e-9, costs 1e-9 relative)."""
    rng = np.random.default_rng(34)
    flow, R, truth = _frame(rng, MOUNTS["yawed20rolled"], n=40, noise=NOISE_05PX)
    mu, nu, md, nd = flow.mu, flow.nu, flow.mu_dot, flow.nu_dot
    A = fm.rotational_flow_matrix(mu, nu)
    Pa = np.column_stack([md, A[:, 0, :]])
    Pb = np.column_stack([nd, A[:, 1, :]])
    Rows = np.hstack([Pb, -Pa, nu[:, None] * Pa - mu[:, None] * Pb])
    S = fs.foe_gram(mu, nu, md, nd)
    np.testing.assert_allclose(S, Rows.T @ Rows, rtol=1e-13, atol=1e-13 * np.abs(S).max())
    T = np.column_stack([rng.normal(0, 0.4, (6, 2)), np.ones(6)])
    omega, cost = fs._reduced_costs(S, T)
    for tk, om, c in zip(T, omega, cost):
        e0 = foe_residual(mu, nu, md, nd, np.zeros(3), tk)
        Jo = np.column_stack([foe_residual(mu, nu, md, nd, np.eye(3)[i], tk) - e0
                              for i in range(3)])
        ref = np.linalg.lstsq(Jo, -e0, rcond=None)[0]
        np.testing.assert_allclose(om, ref, atol=1e-9)
        np.testing.assert_allclose(c, fs.j3_cost(flow, ref, tk[0], tk[1]), rtol=1e-9)


def test_gram_normal_plane_equals_generic():
    """J3's specialised Gram normal equations equal the generic ones with the FOE-plane
    direction exactly (cost, J^T r, J^T J), and flag a non-finite FOE as infeasible."""
    rng = np.random.default_rng(35)
    flow, R, truth = _frame(rng, MOUNTS["nose"], n=25, noise=NOISE_05PX)
    S = fs.foe_gram(flow.mu, flow.nu, flow.mu_dot, flow.nu_dot)
    for _ in range(5):
        x = np.r_[truth["omega_cam"] + 0.05 * rng.normal(size=3), rng.normal(0, 0.5, 2)]
        for jac in (False, True):
            got = fs._gram_normal_plane(S, x, jac)
            ref = fs._gram_normal(S, x, jac, fs._plane_direction)
            assert got[0] == ref[0]
            if jac:
                np.testing.assert_array_equal(got[1], ref[1])
                np.testing.assert_array_equal(got[2], ref[2])
    assert fs._gram_normal_plane(S, np.r_[0.0, 0.0, 0.0, np.inf, 0.0], True)[0] == np.inf


def test_sign_by_expansion_matches_expansion():
    """J3's written-out expansion test (rotational-flow matrix at hand) signs t as
    vgraph.factors.foe_residual.expansion does, for both signs and random directions and rates."""
    rng = np.random.default_rng(36)
    flow, R, truth = _frame(rng, MOUNTS["pitched25"], n=40, noise=NOISE_05PX)
    A = fm.rotational_flow_matrix(flow.mu, flow.nu)
    for k in range(20):
        t = _unit(truth["V_cam"] if k == 0 else rng.normal(size=3))
        omega = truth["omega_cam"] + 0.02 * rng.normal(size=3)
        for s in (1.0, -1.0):
            got = fs._sign_by_expansion(flow.mu, flow.nu, flow.mu_dot, flow.nu_dot, omega,
                                        s * t, A)
            ex = expansion(flow.mu, flow.nu, flow.mu_dot, flow.nu_dot, omega, s * t).sum()
            np.testing.assert_array_equal(got, -s * t if ex < 0 else s * t)


@pytest.mark.parametrize("blocked", ["import", "attribute"])
def test_least_squares_without_numpy_gufuncs(blocked, monkeypatch):
    """A numpy lacking numpy.linalg._umath_linalg (ImportError) or one of its gufuncs
    (AttributeError/ImportError) still imports least_squares, which then falls back to
    np.linalg: the same solve and eigh results (to 1e-13), NaN for a singular system."""
    import importlib.util
    import sys
    import types

    if blocked == "import":
        monkeypatch.setitem(sys.modules, "numpy.linalg._umath_linalg", None)
    else:
        monkeypatch.setitem(sys.modules, "numpy.linalg._umath_linalg",
                            types.ModuleType("numpy.linalg._umath_linalg"))
    # a fresh copy of the module, so the one every other test uses is left alone
    spec = importlib.util.spec_from_file_location("_least_squares_fallback",
                                                  least_squares.__file__)
    ls = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ls)
    assert ls._solve1 is None
    rng = np.random.default_rng(37)
    a, b = rng.normal(size=(3, 4, 4)), rng.normal(size=(3, 4, 2))
    np.testing.assert_allclose(ls.solve_small(a, b), np.linalg.solve(a, b), rtol=1e-13)
    np.testing.assert_allclose(ls.solve_small(a[0], b[0, :, 0]),
                               np.linalg.solve(a[0], b[0, :, 0]), rtol=1e-13)
    m = a[0] + a[0].T
    np.testing.assert_allclose(ls.eigh_small(m)[0], np.linalg.eigh(m)[0], rtol=1e-13)
    with np.errstate(invalid="ignore"):
        assert np.all(np.isnan(ls.solve_small(np.zeros((3, 3)), np.ones(3))))
