"""The slope prior's spectral density from the data (vgraph.graph.slope_prior)."""
import numpy as np
import pytest

from vgraph.graph import slope_prior as sp


def _dense_information(dt, walk_psd, acceleration_psd, first_sigma):
    n = len(dt)
    info = np.zeros((n, n))
    info[0, 0] = 1.0 / first_sigma ** 2
    for k in range(1, n):
        row = np.zeros(n)
        row[k], row[k - 1] = 1.0, -1.0
        info += np.outer(row, row) / (walk_psd * dt[k])
    for k in range(2, n):
        a, b = dt[k - 1], dt[k]
        row = np.zeros(n)
        row[k - 2], row[k - 1], row[k] = 1.0 / a, -(1.0 / a + 1.0 / b), 1.0 / b
        info += np.outer(row, row) / (acceleration_psd * (a + b) / 3.0)
    return info


def test_banded_likelihood_and_fit_equal_the_dense_ones():
    """The banded normal equations give the dense Gaussian's marginal log-likelihood and
    posterior mean (uneven steps, a frame without a measurement), lane by lane."""
    rng = np.random.default_rng(0)
    n = 40
    t = np.cumsum(rng.uniform(0.030, 0.036, n))
    dt = np.diff(t, prepend=t[0])
    acc = np.array([0.03, 1.0])
    y = rng.normal(size=(2, n))
    sigma = np.full((2, n), 0.5)
    sigma[:, 5] = np.inf
    ll, x = sp.log_likelihoods(t, y, sigma, 0.3, acc)
    for lane in range(2):
        prior = _dense_information(dt, 0.3, acc[lane], 3.0)
        m = np.isfinite(sigma[lane])
        info = np.where(m, 1.0 / sigma[lane] ** 2, 0.0)
        b = info * np.where(m, y[lane], 0.0)
        post = prior + np.diag(info)
        mean = np.linalg.solve(post, b)
        ref = (-0.5 * (np.sum(info * np.where(m, y[lane], 0.0) ** 2) - b @ mean)
               - 0.5 * (np.linalg.slogdet(post)[1] - np.linalg.slogdet(prior)[1])
               + 0.5 * np.sum(np.log(info[m])))
        np.testing.assert_allclose(x[lane], mean, atol=1e-8)
        assert ll[lane] == pytest.approx(ref, abs=1e-5)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_psd_of_greatest_likelihood_is_near_the_rates_own(seed):
    """Rates whose acceleration walks at a known psd per axis (1, 0.01, 1e-4 rad^2/s^5, the
    spread of the flights' axes), seen through white noise of 0.2 deg/s with a few outlier
    frames (a per-frame solve in the wrong valley): each axis's estimate is within a decade
    of its truth."""
    rng = np.random.default_rng(seed)
    n, dt = 600, 1.0 / 30.0
    t = np.arange(n) * dt
    truth = np.array([1.0, 1e-2, 1e-4])
    accel = np.cumsum(rng.normal(size=(n, 3)) * np.sqrt(truth * dt), axis=0)
    omega = np.cumsum(accel * dt, axis=0) + rng.normal(size=3) * 0.1
    y = omega + rng.normal(size=(n, 3)) * np.deg2rad(0.2)
    y[rng.choice(n, 6, replace=False)] += np.deg2rad(5.0)
    y[10] = np.nan
    psd = sp.acceleration_psd(t, y, np.ones(n), 0.3)
    assert np.all(np.abs(np.log10(psd / truth)) <= 1.0), psd


def test_too_few_frames_leave_an_axis_unestimated():
    t = np.arange(5) / 30.0
    omega = np.zeros((5, 3))
    assert np.all(np.isnan(sp.acceleration_psd(t, omega, np.ones(5), 0.3)))
