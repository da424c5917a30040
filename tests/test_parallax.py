"""The parallax-weighted FOE step: exact on noise-free flow for any FOE (also far, behind, at
infinity), the expansion sign, feature keeping, weights, and degenerate input."""
import numpy as np
import pytest

from vgraph.factors import flow_model as fm
from vgraph.frame.parallax import fit_foe, foe_sensitivity, symmetric_eig2, tangent_basis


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


# ------------------------------------------------------------------ closed forms vs numpy

def _reference_foe_sensitivity_bias_plane(mu, nu, mu_T, nu_T, t, info, sigma_flow):
    """The plane-form noise bias as first written (np.linalg.solve, np.linalg.eigvalsh)."""
    idx = info["index"]
    m, v, a, b = mu[idx], nu[idx], mu_T[idx], nu_T[idx]
    s = np.sqrt(info["weights"]) / np.hypot(a, b)
    c = np.column_stack([b, -a, a * v - b * m])
    s2 = s * s
    h = np.array([t[0] / t[2], t[1] / t[2], 1.0])
    grad_F = -2.0 * sigma_flow ** 2 * np.array([(s2 * (m - h[0])).sum(), (s2 * (v - h[1])).sum()])
    JF = s[:, None] * c[:, :2]
    N = JF.T @ JF
    Nc = N - sigma_flow ** 2 * np.sum(s2) * np.eye(2)
    Nc = Nc if np.all(np.linalg.eigvalsh(Nc) > 0) else N
    bias_F = -0.5 * np.linalg.solve(Nc, grad_F)
    dt_dF = (np.eye(3) - np.outer(t, t))[:, :2] / np.linalg.norm(h) * np.sign(t[2])
    return tangent_basis(t).T @ dt_dF @ bias_F


@pytest.mark.parametrize("seed", range(3))
def test_symmetric_eig2_matches_eigh(seed):
    """The closed-form 2 x 2 eigen-decomposition against np.linalg.eigh on random symmetric
    matrices (definite, indefinite, diagonal, equal eigenvalues, nearly singular): eigenvalues
    to 1e-12 of the matrix scale, eigenvectors unit, orthogonal, ``M v = lambda v`` to 1e-12,
    and equal to eigh's up to sign where the eigenvalues are distinct."""
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(200, 2, 2))
    M = X + np.swapaxes(X, 1, 2)
    M[:20, 0, 1] = M[:20, 1, 0] = 0.0                 # diagonal
    M[20:30] = 3.0 * np.eye(2)                        # equal eigenvalues
    M[30:40] = np.einsum("ki,kj->kij", X[30:40, 0], X[30:40, 0]) + 1e-13 * np.eye(2)
    M *= 10.0 ** rng.uniform(-8, 8, size=(200, 1, 1))
    evals, evecs = symmetric_eig2(M[:, 0, 0], M[:, 1, 0], M[:, 1, 1])
    ref_vals, ref_vecs = np.linalg.eigh(M)
    scale = np.abs(M).max(axis=(1, 2))
    assert np.all(np.abs(evals - ref_vals) <= 1e-12 * scale[:, None])
    np.testing.assert_allclose(np.swapaxes(evecs, 1, 2) @ evecs, np.broadcast_to(np.eye(2),
                               M.shape), atol=1e-12)
    assert np.all(np.abs(M @ evecs - evecs * evals[:, None, :]) <= 1e-12 * scale[:, None, None])
    distinct = (ref_vals[:, 1] - ref_vals[:, 0]) > 1e-6 * scale
    overlap = np.abs(np.einsum("kij,kij->kj", evecs, ref_vecs))[distinct]
    np.testing.assert_allclose(overlap, 1.0, atol=1e-9)
    one_vals, one_vecs = symmetric_eig2(2.0, 1.0, 2.0)  # scalars: shapes (2,), (2, 2)
    np.testing.assert_allclose(one_vals, [1.0, 3.0], atol=1e-15)
    assert one_vecs.shape == (2, 2)


@pytest.mark.parametrize("t_true", [[0.05, -0.1, 1.0], [0.9, 0.6, 1.0]])
def test_foe_sensitivity_bias_matches_reference(t_true):
    """The plane-form noise bias (now with closed-form 2 x 2 pieces) equals the
    straightforward np.linalg version to 1e-12 relative, with and without the noise
    correction of the normal matrix taking effect."""
    rng = np.random.default_rng(21)
    for noise in (0.002, 0.05, 0.5):
        mu, nu, mu_T, nu_T = _translational(rng, _unit(t_true), noise=noise)
        t, info = fit_foe(mu, nu, mu_T, nu_T, keep=0.5)
        assert info["form"] == "plane"
        # a claimed noise of 10 /s exceeds the flow itself: the correction is dropped
        for sigma in (noise, 10.0):
            bias = foe_sensitivity(mu, nu, mu_T, nu_T, t, info, sigma_flow=sigma)[3]
            ref = _reference_foe_sensitivity_bias_plane(mu, nu, mu_T, nu_T, t, info, sigma)
            np.testing.assert_allclose(bias, ref, rtol=1e-12, atol=1e-15 * np.abs(ref).max())


def test_foe_sensitivity_singular_fit_raises():
    """All kept lines through one point along one direction: the fit is singular, and
    foe_sensitivity says so with LinAlgError (as np.linalg.solve would)."""
    mu = np.linspace(-0.3, 0.3, 8)
    nu = np.zeros(8)
    info = {"index": np.arange(8), "weights": np.ones(8), "form": "plane"}
    with pytest.raises(np.linalg.LinAlgError, match="Singular"):
        foe_sensitivity(mu, nu, np.ones(8), np.zeros(8), np.array([0.0, 0.0, 1.0]), info)
