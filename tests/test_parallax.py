"""The parallax-weighted FOE step: exact on noise-free flow for any FOE (also far, behind, at
infinity), the expansion sign, feature keeping, weights, and degenerate input."""
import numpy as np
import pytest

from factors import flow_model as fm
from vgraph.parallax import fit_foe, foe_sensitivity, tangent_basis


def _translational(rng, t, n=60, noise=0.0):
    """Translational flow of random features for camera velocity along ``t`` (paper axes)."""
    mu, nu = rng.uniform(-0.4, 0.4, n), rng.uniform(-0.5, 0.5, n)
    depth = rng.uniform(20.0, 400.0, n)
    mu_T, nu_T = fm.translational_flow(mu, nu, 100.0 * np.asarray(t, dtype=float), depth)
    return mu, nu, mu_T + rng.normal(scale=noise, size=n), nu_T + rng.normal(scale=noise, size=n)


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("t_true", [
    [0.05, -0.1, 1.0],     # FOE in the image
    [0.9, 0.6, 1.0],       # FOE well outside (a tilted camera)
    [1.0, 0.5, 0.03],      # FOE far out, t3 small: the homogeneous form
    [0.6, -0.8, 0.0],      # FOE at infinity
    [0.1, 0.2, -1.0],      # moving backwards: flow converges, t3 < 0
])
@pytest.mark.parametrize("weight", ["parallax2", "inverse_variance", "parallax", "uniform",
                                    lambda p: np.sqrt(p)])
def test_noise_free_direction_is_exact_and_signed(t_true, weight):
    rng = np.random.default_rng(0)
    t_true = _unit(t_true)
    mu, nu, mu_T, nu_T = _translational(rng, t_true)
    t, info = fit_foe(mu, nu, mu_T, nu_T, weight=weight)
    assert info["status"] == "ok"
    np.testing.assert_allclose(t, t_true, atol=1e-9)
    assert info["form"] == ("plane" if abs(t_true[2]) >= 0.05 else "homogeneous")
    assert info["cost"] < 1e-20


def test_mirror_flow_gives_opposite_direction():
    rng = np.random.default_rng(1)
    t_true = _unit([0.2, -0.3, 1.0])
    mu, nu, mu_T, nu_T = _translational(rng, t_true)
    t, _ = fit_foe(mu, nu, mu_T, nu_T)
    t_mirror, _ = fit_foe(mu, nu, -mu_T, -nu_T)
    np.testing.assert_allclose(t_mirror, -t, atol=1e-12)


def test_keeps_the_largest_parallax():
    rng = np.random.default_rng(2)
    mu, nu, mu_T, nu_T = _translational(rng, _unit([0.1, 0.1, 1.0]), n=40)
    p = np.hypot(mu_T, nu_T)
    _, info = fit_foe(mu, nu, mu_T, nu_T, keep=0.25)
    assert info["index"].size == 10
    assert set(info["index"]) == set(np.argsort(-p)[:10])
    _, info = fit_foe(mu, nu, mu_T, nu_T, keep=7)
    assert set(info["index"]) == set(np.argsort(-p)[:7])
    _, info = fit_foe(mu, nu, mu_T, nu_T, keep=2)  # never fewer than five
    assert info["index"].size == 5
    _, info = fit_foe(mu, nu, mu_T, nu_T, keep=None)
    assert info["index"].size == 40
    np.testing.assert_allclose(info["weights"], p[info["index"]] ** 2)


def test_weighting_by_parallax_helps_with_noise():
    """Small-parallax (distant) features carry mostly noise: weighting them less places the FOE
    better on average over frames (20 seeded frames, 0.01 1/s noise, all features kept)."""
    err = {"uniform": [], "parallax2": [], "inverse_variance": []}
    t_true = _unit([0.1, -0.05, 1.0])
    for seed in range(20):
        rng = np.random.default_rng(seed)
        mu, nu, mu_T, nu_T = _translational(rng, t_true, n=80, noise=0.01)
        for w in err:
            t, _ = fit_foe(mu, nu, mu_T, nu_T, keep=None, weight=w)
            err[w].append(np.arccos(np.clip(t @ t_true, -1, 1)))
    med = {w: np.median(e) for w, e in err.items()}
    assert med["parallax2"] < med["uniform"]
    assert med["inverse_variance"] < med["uniform"]
    assert med["parallax2"] < np.deg2rad(3.0)


def test_no_parallax():
    rng = np.random.default_rng(3)
    mu, nu = rng.uniform(-0.4, 0.4, 30), rng.uniform(-0.5, 0.5, 30)
    zero = np.zeros(30)
    t, info = fit_foe(mu, nu, zero, zero + 1e-9)
    assert info["status"] == "no_parallax" and np.all(np.isnan(t))
    # all flow lines one line: the FOE anywhere on it
    nu_line = 0.3 * mu
    t, info = fit_foe(mu, nu_line, mu, 0.3 * mu)
    assert info["status"] == "no_parallax" and np.all(np.isnan(t))
    t, info = fit_foe(mu[:1], nu[:1], mu[:1], nu[:1])
    assert info["status"] == "no_parallax"


def test_non_finite_features_are_ignored():
    rng = np.random.default_rng(4)
    t_true = _unit([0.1, 0.2, 1.0])
    mu, nu, mu_T, nu_T = _translational(rng, t_true)
    mu_T[3], nu[5] = np.nan, np.inf
    t, info = fit_foe(mu, nu, mu_T, nu_T, keep=None)
    np.testing.assert_allclose(t, t_true, atol=1e-9)
    assert 3 not in info["index"] and 5 not in info["index"]


def test_bad_input():
    x = np.zeros(5)
    with pytest.raises(ValueError, match="1-D arrays of one length"):
        fit_foe(x, x, x, np.zeros(4))
    rng = np.random.default_rng(5)
    mu, nu, mu_T, nu_T = _translational(rng, _unit([0, 0, 1.0]))
    with pytest.raises(ValueError, match="fraction"):
        fit_foe(mu, nu, mu_T, nu_T, keep=1.5)
    with pytest.raises(ValueError, match="count"):
        fit_foe(mu, nu, mu_T, nu_T, keep=0)
    with pytest.raises(ValueError, match="weight must be one of"):
        fit_foe(mu, nu, mu_T, nu_T, weight="huber")
    with pytest.raises(ValueError, match="non-negative weights"):
        fit_foe(mu, nu, mu_T, nu_T, weight=lambda p: -p)


@pytest.mark.parametrize("t_true", [[0.1, -0.2, 1.0], [1.0, 0.5, 0.03]])
@pytest.mark.parametrize("weight", ["parallax2", "inverse_variance"])
def test_foe_sensitivity_matches_numerical_derivative(t_true, weight):
    """``dt = B (K_mu dmu_T + K_nu dnu_T)`` against GTSAM's numerical derivative of fit_foe's
    direction (noise-free lines, where holding weights and the kept set fixed is exact to
    first order), in the plane and the homogeneous form."""
    from gtsam.utils.numerical_derivative import numericalDerivative11

    rng = np.random.default_rng(6)
    t_true = _unit(t_true)
    mu, nu, mu_T, nu_T = _translational(rng, t_true, n=30)
    t, info = fit_foe(mu, nu, mu_T, nu_T, keep=0.5, weight=weight)
    B, K_mu, K_nu = foe_sensitivity(mu, nu, mu_T, nu_T, t, info)
    np.testing.assert_allclose(B.T @ B, np.eye(2), atol=1e-12)
    np.testing.assert_allclose(B.T @ t, 0.0, atol=1e-12)
    n = mu.size
    num = numericalDerivative11(
        lambda z: fit_foe(mu, nu, z[:n], z[n:], keep=0.5, weight=weight)[0],
        np.r_[mu_T, nu_T], 1e-7)
    np.testing.assert_allclose(B @ np.hstack([K_mu, K_nu]), num, atol=1e-5 * np.abs(num).max())


def test_foe_bias_matches_monte_carlo():
    """With noisy flow the line fit is pulled towards the features; the predicted first-order
    shift of the direction matches the mean over 300 noisy copies (noise 0.2 x the median
    parallax, every feature kept) within a quarter of the shift (measured: 9 %); the shift is
    at least half the spread, so a zero prediction would fail."""
    rng = np.random.default_rng(7)
    t_true = _unit([0.6, 0.3, 1.0])
    mu, nu, a0, b0 = _translational(rng, t_true, n=40)
    noise = 0.2 * np.median(np.hypot(a0, b0))
    B = tangent_basis(t_true)
    shifts, pred = [], []
    for _ in range(300):
        a, b = a0 + rng.normal(scale=noise, size=40), b0 + rng.normal(scale=noise, size=40)
        t, info = fit_foe(mu, nu, a, b, keep=None)
        shifts.append(B.T @ t)
        pred.append(foe_sensitivity(mu, nu, a, b, t, info, sigma_flow=noise)[3])
    shift, spread = np.mean(shifts, axis=0), np.std(shifts, axis=0)
    predicted = np.mean(pred, axis=0)
    assert np.linalg.norm(shift) > 0.5 * np.linalg.norm(spread)
    assert np.linalg.norm(predicted - shift) < 0.25 * np.linalg.norm(shift)


@pytest.mark.parametrize("seed", range(4))
def test_tangent_basis_is_orthonormal_and_perpendicular(seed):
    rng = np.random.default_rng(seed)
    for t in [rng.normal(size=3), np.array([1.0, 0, 0]), np.array([0, 0, -1.0]),
              np.array([0, 1e-9, 1.0])]:
        t = t / np.linalg.norm(t)
        B = tangent_basis(t)
        assert B.shape == (3, 2)
        np.testing.assert_allclose(B.T @ B, np.eye(2), atol=1e-12)
        np.testing.assert_allclose(t @ B, 0.0, atol=1e-12)
        assert np.linalg.det(np.column_stack([B, t])) == pytest.approx(1.0)
