"""Smoothness priors: the random walks that chain each stage's keys over time.

A walk's step between frames ``dt`` apart has ``sigma = sqrt(psd * dt)``: ``rate_psd`` for the
rates ``W``, ``direction_psd`` for stage one's directions ``T``, ``wind_angle_psd`` for the
angles ``A``. A chain's first key has a weak prior instead.
"""
import gtsam
import numpy as np
from gtsam.symbol_shorthand import A, T, W

from vgraph.factors import gtsam_factors as gf


def chain_start(key, x0, sigma):
    """Weak prior at ``x0`` (isotropic ``sigma``) on a chain's first vector key."""
    return gtsam.PriorFactorVector(key, x0, gtsam.noiseModel.Isotropic.Sigma(len(x0), sigma))


def rate_walk(k, log):
    """``W(k) - W(k-1) ~ N(0, rate_psd dt_k)``, rad/s; with a finite ``log.rate_walk_huber``
    a Huber kernel at that many sigmas, so that a manoeuvre's steps outweigh the walk less."""
    sigma = np.sqrt(log.params.rate_psd * log.dt_s[k])
    noise = gtsam.noiseModel.Isotropic.Sigma(3, sigma)
    if np.isfinite(log.rate_walk_huber):
        noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(log.rate_walk_huber), noise)
    return gtsam.BetweenFactorVector(W(k - 1), W(k), np.zeros(3), noise)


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
