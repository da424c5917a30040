"""The rates' slope prior's spectral density per axis, from the log's own per-frame rates.

How fast the rates bend differs by orders of magnitude between axes and flights (the 20 s
flights' truth: p 0.07-1.6, r 1e-4-7e-3 rad^2/s^5), so no one value serves: each axis's
``rate_acceleration_psd`` is the one that maximises the marginal likelihood of the frames'
own (per-frame J3) rates under the stage-one prior (the walk and the slope prior of
:mod:`vgraph.graph.priors`) and white measurement noise, empirical Bayes on a grid. A
linear-Gaussian model of one axis at a time, so the banded normal equations give the
likelihood exactly, at O(frames) cost.
"""
import warnings

import numpy as np

#: The slope prior's spectral densities tried, rad^2/s^5 (half-decade steps).
ACCELERATION_PSD_GRID = 10.0 ** np.arange(-6.0, 2.01, 0.5)
#: Measurements further than this many noise sigmas from their :func:`running_line` over
#: :data:`MEDIAN_FRAMES` frames are pulled in to it: a per-frame solve in the wrong valley is
#: an outlier, not the rates bending.
WINSOR_SIGMAS = 3.0
MEDIAN_FRAMES = 5


def _windows(y, frames):
    """``y``'s centred windows of ``frames`` values, NaN past its ends: shape (n, frames)."""
    half = frames // 2
    padded = np.concatenate([np.full(half, np.nan), y, np.full(half, np.nan)])
    return np.lib.stride_tricks.sliding_window_view(padded, frames)


def _nanmedian(x):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # all-NaN windows: NaN
        return np.nanmedian(x, axis=1)


def running_line(t_s, y, frames):
    """Each value's robust local line, evaluated at it: the median over its ``frames``
    neighbours of their values carried to it along the median of their slopes. A median of
    the values alone would follow a spike on a steep ramp (a roll's rates change by up to
    10 deg/s per frame, a wrong valley's spike by a few)."""
    slope = np.diff(y) / np.diff(t_s)
    slopes = _nanmedian(_windows(np.concatenate([slope, [np.nan]]), frames))
    carried = _windows(y, frames) - slopes[:, None] * (_windows(t_s, frames) - t_s[:, None])
    return _nanmedian(carried)


def _prior_bands(dt, walk_psd, acceleration_psd, first_sigma):
    """The prior's information matrix (pentadiagonal) per lane: diagonals ``(d0, d1, d2)`` of
    shapes (L, n), (L, n-1), (L, n-2), for ``acceleration_psd`` (L,) and one walk psd."""
    n, lanes = len(dt), len(acceleration_psd)
    d0, d1, d2 = np.zeros((lanes, n)), np.zeros((lanes, n - 1)), np.zeros((lanes, max(n - 2, 0)))
    d0[:, 0] += 1.0 / first_sigma ** 2
    w = 1.0 / (walk_psd * dt[1:])                       # walk rows: W(k) - W(k-1)
    d0[:, 1:] += w
    d0[:, :-1] += w
    d1 -= w
    if n >= 3:                                           # slope rows, as priors.rate_acceleration
        a, b = dt[1:-1], dt[2:]
        c = np.stack([1.0 / a, -(1.0 / a + 1.0 / b), 1.0 / b])          # (3, n-2)
        v = 1.0 / (acceleration_psd[:, None] * (a + b)[None, :] / 3.0)  # (L, n-2)
        bands = (d0, d1, d2)
        for i in range(3):                # row k-2+i of each slope row, with column k-2+j
            for j in range(i, 3):
                bands[j - i][:, i:i + n - 2] += v * (c[i] * c[j])[None, :]
    return d0, d1, d2


def _banded_cholesky(d0, d1, d2):
    """Lower Cholesky factor of pentadiagonal matrices (lanes first): its diagonals
    ``(g0, g1, g2)`` (g1[:, i] = G[i, i-1], g2[:, i] = G[i, i-2])."""
    lanes, n = d0.shape
    g0, g1, g2 = np.zeros((lanes, n)), np.zeros((lanes, n)), np.zeros((lanes, n))
    for i in range(n):
        if i >= 2:
            g2[:, i] = d2[:, i - 2] / g0[:, i - 2]
        if i >= 1:
            g1[:, i] = (d1[:, i - 1] - g2[:, i] * g1[:, i - 1]) / g0[:, i - 1]
        g0[:, i] = np.sqrt(d0[:, i] - g1[:, i] ** 2 - g2[:, i] ** 2)
    return g0, g1, g2


def _forward(g, b):
    """``G^-1 b`` for the banded lower factor ``g`` (lanes first)."""
    g0, g1, g2 = g
    z = np.zeros_like(b)
    for i in range(b.shape[1]):
        z[:, i] = b[:, i]
        if i >= 1:
            z[:, i] -= g1[:, i] * z[:, i - 1]
        if i >= 2:
            z[:, i] -= g2[:, i] * z[:, i - 2]
        z[:, i] /= g0[:, i]
    return z


def _backward(g, z):
    """``G^-T z``."""
    g0, g1, g2 = g
    n = z.shape[1]
    x = np.zeros_like(z)
    for i in range(n - 1, -1, -1):
        x[:, i] = z[:, i]
        if i + 1 < n:
            x[:, i] -= g1[:, i + 1] * x[:, i + 1]
        if i + 2 < n:
            x[:, i] -= g2[:, i + 2] * x[:, i + 2]
        x[:, i] /= g0[:, i]
    return x


def log_likelihoods(t_s, y, sigma, walk_psd, acceleration_psd, first_sigma=3.0):
    """Marginal log-likelihood (up to a constant) of one axis's measured rates per lane, and
    the lanes' smoothed rates.

    Parameters
    ----------
    t_s : array, shape (n,)
        Frame times, s (increasing).
    y : array, shape (L, n)
        Measured rates per lane, rad/s (any value where ``sigma`` is inf).
    sigma : array, shape (L, n)
        Their noise, rad/s; ``inf`` where a frame has no measurement.
    walk_psd : float
        The walk's spectral density, rad^2/s^3.
    acceleration_psd : array, shape (L,)
        The slope prior's, rad^2/s^5.
    first_sigma : float
        The chain's first key's prior sigma, rad/s.

    Returns
    -------
    ll : array, shape (L,)
    x : array, shape (L, n)
        The posterior mean (the smoothed rates), rad/s.
    """
    dt = np.diff(np.asarray(t_s, float), prepend=t_s[0])
    d0, d1, d2 = _prior_bands(dt, walk_psd, np.asarray(acceleration_psd, float), first_sigma)
    measured = np.isfinite(sigma)
    info = np.where(measured, 1.0 / sigma ** 2, 0.0)
    y = np.where(measured, y, 0.0)
    prior = _banded_cholesky(d0, d1, d2)
    post = _banded_cholesky(d0 + info, d1, d2)
    z = _forward(post, info * y)
    x = _backward(post, z)
    quad = np.sum(info * y ** 2, axis=1) - np.sum(z * z, axis=1)
    logdet = 2.0 * (np.sum(np.log(post[0]), axis=1) - np.sum(np.log(prior[0]), axis=1))
    return -0.5 * (quad + logdet) + np.sum(np.log(np.where(measured, info, 1.0)), axis=1) / 2, x


def acceleration_psd(t_s, omega, scale, walk_psd, grid=ACCELERATION_PSD_GRID):
    """Per axis, the slope prior's spectral density (rad^2/s^5) of greatest marginal
    likelihood for per-frame rate measurements.

    Parameters
    ----------
    t_s : array, shape (n,)
        Frame times, s.
    omega : array, shape (n, 3)
        Per-frame rates, body axes, rad/s; NaN where a frame has none.
    scale : array, shape (n,)
        Each frame's noise relative to the log's (1 at a central frame).
    walk_psd : float
        The walk's spectral density as the graph has it, rad^2/s^3.
    grid : array
        Spectral densities tried, rad^2/s^5.

    Returns
    -------
    psd : array, shape (3,)
        NaN on an axis with fewer than 8 measured frames.

    Notes
    -----
    Each axis's noise is ``1.4826 median |third difference| / sqrt(20)`` of its measured
    rates: a third difference of white noise has 20 times its variance, and of a piecewise
    linear signal is zero but next to a corner, so the median sees the noise alone.
    """
    omega = np.asarray(omega, float)
    t_s = np.asarray(t_s, float)
    scale = np.asarray(scale, float)
    out = np.full(3, np.nan)
    for axis in range(3):
        y = omega[:, axis]
        ok = np.isfinite(y)
        if ok.sum() < 8:
            continue
        d3 = np.diff(y[ok], 3)
        noise = max(1.4826 * float(np.median(np.abs(d3))) / np.sqrt(20.0), 1e-9)
        sigma = np.where(ok, noise * scale, np.inf)
        lanes, bound = len(grid), WINSOR_SIGMAS * sigma
        # pulled in to their robust local line: a fit would follow the outliers it should cut
        line = running_line(t_s, y, MEDIAN_FRAMES)
        line = np.where(np.isfinite(line), line, y)
        yy = np.where(ok, np.clip(y, line - bound, line + bound), 0.0)
        ll, _ = log_likelihoods(t_s, np.tile(yy, (lanes, 1)), np.tile(sigma, (lanes, 1)),
                                walk_psd, grid)
        out[axis] = float(grid[int(np.argmax(ll))])
    return out
