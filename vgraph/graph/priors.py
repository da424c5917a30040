"""Smoothness priors: the random walks that chain each stage's keys over time.

A walk's step between frames ``dt`` apart has ``sigma = sqrt(psd * dt)``: ``rate_psd`` for the
rates ``W``, ``direction_psd`` for stage one's directions ``T``, ``wind_angle_psd`` for the
angles ``A``. A chain's first key has a weak prior instead.

With ``rate_acceleration_psd`` the rates are taken as piecewise linear instead: a simulated
F-16's rates (JSBSim) are linear over most steps, their second differences sparse (kurtosis
16-21 of the steps; median-based scale 1e-9 to 1e-4 of the mean square), so a Huber-kernel
prior on each three frames' change of slope (:func:`rate_acceleration`) smooths where the rates
are linear and gives way at a manoeuvre's corners, as L1 trend filtering does; the walk then
only keeps every key determined (:data:`ACCELERATION_WALK_LOOSENING`).

At a log's ends the rates' walk alone would pull the end frame to its neighbour's rates, off
by the angular acceleration times ``dt`` where the end frame's own flow (a one-sided
difference, 3.6 times a central frame's noise) weighs little; there a second-difference prior
(:func:`rate_slope_change`) carries the neighbours' trend to it instead.
"""
from functools import partial

import gtsam
import numpy as np
from gtsam.symbol_shorthand import A, T, W

from vgraph.factors import gtsam_factors as gf


def chain_start(key, x0, sigma):
    """Weak prior at ``x0`` (isotropic ``sigma``) on a chain's first vector key."""
    return gtsam.PriorFactorVector(key, x0, gtsam.noiseModel.Isotropic.Sigma(len(x0), sigma))


#: At a log's end steps the rates' walk is this many times looser (its sigma): the slope
#: prior (:func:`rate_slope_change`) ties the end frame instead, and an incremental solver
#: still has every rate key determined before the next frame arrives.
END_WALK_LOOSENING = 10.0


#: With the slope prior (``rate_acceleration_psd``) the walk's sigma is this many times looser:
#: the slope prior carries the smoothness, the walk only ties keys it leaves free.
ACCELERATION_WALK_LOOSENING = 10.0


def rate_walk(k, log, loose=False):
    """``W(k) - W(k-1) ~ N(0, rate_psd dt_k)``, rad/s; with a finite ``log.rate_walk_huber``
    a Huber kernel at that many sigmas, so that a manoeuvre's steps outweigh the walk less;
    ``loose``: the sigma times :data:`END_WALK_LOOSENING` (a log's end step); with
    ``rate_acceleration_psd``, times :data:`ACCELERATION_WALK_LOOSENING`."""
    sigma = np.sqrt(log.params.rate_psd * log.dt_s[k])
    if loose:
        sigma *= END_WALK_LOOSENING
    if log.acceleration_psd is not None:
        sigma *= ACCELERATION_WALK_LOOSENING
    noise = gtsam.noiseModel.Isotropic.Sigma(3, sigma)
    if np.isfinite(log.rate_walk_huber):
        noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(log.rate_walk_huber), noise)
    return gtsam.BetweenFactorVector(W(k - 1), W(k), np.zeros(3), noise)


def _slope_change_error(dt_a, dt_b, this, values, H):
    """Residual of :func:`rate_slope_change` (3,), rad/s^2."""
    ka, kb, kc = this.keys()
    wa, wb, wc = (values.atVector(key) for key in (ka, kb, kc))
    if H is not None:
        H[0] = np.eye(3) / dt_a
        H[1] = -np.eye(3) * (1.0 / dt_a + 1.0 / dt_b)
        H[2] = np.eye(3) / dt_b
    return (wc - wb) / dt_b - (wb - wa) / dt_a


def _slope_factor(k, log, noise):
    """The change of the rates' slope over ``W(k-2), W(k-1), W(k)`` (:func:`_slope_change_error`)
    under ``noise``."""
    dt_a, dt_b = float(log.dt_s[k - 1]), float(log.dt_s[k])
    return gtsam.CustomFactor(noise, [W(k - 2), W(k - 1), W(k)],
                              partial(_slope_change_error, dt_a, dt_b))


def rate_slope_change(k, log):
    """``(W(k) - W(k-1)) / dt_k - (W(k-1) - W(k-2)) / dt_{k-1}`` ~ ``N(0, rate_psd (1 / dt_k +
    1 / dt_{k-1}))``, rad/s^2: the change of the rates' slope over three frames, which the walk
    gives that variance. At a log's end it extrapolates the neighbours' trend to the end frame
    (error ``dt^2`` times the rates' second derivative) where the walk holds it at its
    neighbour's rates (error ``dt`` times the first)."""
    dt_a, dt_b = float(log.dt_s[k - 1]), float(log.dt_s[k])
    sigma = np.sqrt(log.params.rate_psd * (1.0 / dt_a + 1.0 / dt_b))
    return _slope_factor(k, log, gtsam.noiseModel.Isotropic.Sigma(3, sigma))


def rate_acceleration(k, log):
    """The slope prior: ``(W(k) - W(k-1)) / dt_k - (W(k-1) - W(k-2)) / dt_{k-1}`` (rad/s^2)
    with the sigma of an angular acceleration that walks at ``log.acceleration_psd`` (3,),
    rad^2/s^5, per axis (the change between two steps' mean accelerations: ``psd (dt_{k-1} +
    dt_k) / 3``), under a Huber kernel at ``rate_acceleration_huber`` sigmas (``inf``:
    Gaussian)."""
    dt_a, dt_b = float(log.dt_s[k - 1]), float(log.dt_s[k])
    p = log.params
    noise = gtsam.noiseModel.Diagonal.Sigmas(
        np.sqrt(np.asarray(log.acceleration_psd, float) * (dt_a + dt_b) / 3.0))
    if np.isfinite(p.rate_acceleration_huber):
        noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(p.rate_acceleration_huber), noise)
    return _slope_factor(k, log, noise)


def angle_walk(k, log):
    """``A(k) - A(k-1) ~ N(0, wind_angle_psd dt_k)``, rad."""
    sigma = np.sqrt(log.params.wind_angle_psd * log.dt_s[k])
    return gtsam.BetweenFactorVector(A(k - 1), A(k), np.zeros(2),
                                     gtsam.noiseModel.Isotropic.Sigma(2, sigma))


def direction_walk(k_prev, k, log):
    """``T(k_prev) -> T(k)`` with the ``direction_psd`` walk over the time between them (the
    directions of frames without features are absent: the walk spans the gap)."""
    t_prev, t_k = log.frames[k_prev].t_s, log.frames[k].t_s
    return gf.direction_between_factor(T(k_prev), T(k),
                                       np.sqrt(log.params.direction_psd * (t_k - t_prev)))
