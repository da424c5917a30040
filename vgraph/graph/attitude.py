"""Attitude in stage one: the chords' relative rotations constrain the integrated rates.

A pair's chord solve (:func:`vgraph.graph.chords.pair_chord`) measures the rotation between
its two frames from every common track, with the chord marginalised out. Over a second or two
that rotation is known far better than the rates' integral: on the noisy paper flight, 0.04 deg
RMS against 0.24 deg for pitch over 1.5 s (docs/tuning.md#attitude-in-stage-one). The flow
alone leaves the rates with errors that persist for seconds; the rotations remove them.

Keys: ``R(k)``, ``Rot3``, a world frame from body ``k`` (the first frame's fixes the gauge).
Factors:

* :func:`attitude_step`: ``R(k-1)``, ``R(k)``, ``W(k-1)``, ``W(k)`` tied by the third-order
  rotation increment (:func:`vgraph.factors.track_factors.rotation_increment`);
* :func:`relative_rotation_factor`: ``R(i)^T R(j)`` against a chord's measured rotation
  (``gtsam.BetweenFactorRot3``, in C++).
"""
from functools import partial

import gtsam
import numpy as np
from gtsam.symbol_shorthand import R as RKEY
from gtsam.symbol_shorthand import T, W

from vgraph.factors import track_factors as tf

from .chords import attitude_chains, directions_chord

#: Sigma of the first attitude's prior, rad: it only fixes the gauge (nothing else sees it).
GAUGE_SIGMA_RAD = 1e-3


def step_sigma(rate_psd, dt):
    """Sigma (rad) of a step's rotation increment under the rates' random walk: the integral
    of a Brownian rate about its linear interpolation, ``sqrt(rate_psd dt^3 / 12)``."""
    return float(np.sqrt(rate_psd * dt ** 3 / 12.0))


def attitude_step(k, dt, rate_psd, stacked=None):
    """Kinematics factor of the step from frame ``k - 1`` to ``k`` (``dt`` s apart); made by
    ``stacked`` (a :class:`~vgraph.factors.track_factors.StackedAttitudeKinematics`, for a
    batch solve) if given."""
    make = tf.attitude_kinematics_factor if stacked is None else stacked.factor
    return make(RKEY(k - 1), RKEY(k), W(k - 1), W(k), dt, step_sigma(rate_psd, dt))


def gauge_prior(k):
    """Prior at the identity on ``R(k)``, the first attitude: fixes the free world frame."""
    return gtsam.PriorFactorRot3(RKEY(k), gtsam.Rot3(),
                                 gtsam.noiseModel.Isotropic.Sigma(3, GAUGE_SIGMA_RAD))


def relative_rotation_factor(chord, R_body_paper):
    """``R(i)^T R(j)`` (body) against ``chord.Q`` (camera i from camera j) with ``chord.cov_Q``.

    Parameters
    ----------
    chord : vgraph.graph.chords.Chord
    R_body_paper : array, shape (3, 3)
        Body from paper camera axes.

    Returns
    -------
    gtsam.BetweenFactorRot3
    """
    Rb = np.asarray(R_body_paper, float)
    measured = gtsam.Rot3(Rb @ chord.Q @ Rb.T)
    cov = Rb @ chord.cov_Q @ Rb.T  # right perturbation: camera j axes -> body j axes
    return gtsam.BetweenFactorRot3(RKEY(chord.i), RKEY(chord.j), measured,
                                   gtsam.noiseModel.Gaussian.Covariance(0.5 * (cov + cov.T)))


def _chord_motion_error(chord, keys, Rb, measured_T, this, values, H):
    rel = values.atRot3(keys[0]).between(values.atRot3(keys[1])).matrix()
    H_log = np.zeros((3, 3), order="F")
    e_rot = gtsam.Rot3.Logmap(gtsam.Rot3(measured_T @ rel), H_log)
    e_dir, J = directions_chord(chord, values, keys[2:], Rb, H is not None)
    if H is not None:
        # right perturbations: R_j's enters through Logmap's derivative, R_i's turned into R_j's
        H[0] = np.vstack([-H_log @ rel.T, np.zeros((2, 3))])
        H[1] = np.vstack([H_log, np.zeros((2, 3))])
        for m in range(len(keys) - 2):
            H[2 + m] = np.vstack([np.zeros((3, 2)), J[m]])
    return np.concatenate([e_rot, e_dir])


def chord_motion_factor(chord, R_body_paper):
    """A chord's rotation and direction together: over ``R(i)``, ``R(j)`` and stage one's
    directions ``T(i) .. T(j)``, the error ``[Logmap(measured^T R(i)^T R(j)), the chord the
    directions predict in the measured chord's basis]`` (5,) with the pair solve's joint
    covariance (``cov_Q``, ``cov_cross``, ``cov``; the rotation part in body axes, as
    :func:`relative_rotation_factor`). At weak parallax a chord's rotation and direction
    errors are strongly correlated; two factors, each with its marginal, would let both pull
    the rates (docs/tuning.md#chord-directions-in-stage-one-session-11).

    Parameters
    ----------
    chord : vgraph.graph.chords.Chord
        With ``cov_cross``.
    R_body_paper : array, shape (3, 3)

    Returns
    -------
    gtsam.CustomFactor
    """
    Rb = np.asarray(R_body_paper, float)
    cov = np.zeros((5, 5))
    cov[:3, :3] = Rb @ chord.cov_Q @ Rb.T
    cov[:3, 3:] = Rb @ chord.cov_cross
    cov[3:, :3] = cov[:3, 3:].T
    cov[3:, 3:] = chord.cov
    measured_T = (Rb @ chord.Q @ Rb.T).T
    keys = [RKEY(chord.i), RKEY(chord.j)] + [T(m) for m in range(chord.i, chord.j + 1)]
    return gtsam.CustomFactor(gtsam.noiseModel.Gaussian.Covariance(0.5 * (cov + cov.T)), keys,
                              partial(_chord_motion_error, chord, keys, Rb, measured_T))


def next_attitude(R_prev, omega_prev, omega, dt):
    """``R_prev Exp(rotation_increment)``: where the next attitude starts, shape (3, 3)."""
    theta, _, _ = tf.rotation_increment(omega_prev, omega, dt)
    return np.asarray(R_prev) @ gtsam.Rot3.Expmap(theta).matrix()


#: A chord's rotation is unexplained by the rates when its chi^2 (3 dof) exceeds this (the
#: 0.999 quantile).
UNEXPLAINED_CHI2 = 16.27


def unexplained_frames(chords, omegas, t_s, R_body_paper):
    """Frames spanned by a chord whose measured rotation the rates' integral misses: where the
    rotations will move the rates (none: stage one need not be solved again).

    Parameters
    ----------
    chords : iterable of vgraph.graph.chords.Chord
    omegas : array, shape (K, 3)
        Body rates of every frame, rad/s.
    t_s : array, shape (K,)
    R_body_paper : array, shape (3, 3)

    Returns
    -------
    set of int
    """
    Rb = np.asarray(R_body_paper, float)
    chords = list(chords)
    ends = {}  # each chord's integrated rotation, the chords of a length integrated together
    for length in {c.j - c.i + 1 for c in chords}:
        group = [c for c in chords if c.j - c.i + 1 == length]
        chains = attitude_chains(np.array([omegas[c.i:c.j + 1] for c in group]),
                                 np.array([t_s[c.i:c.j + 1] for c in group]))
        ends.update((id(c), chain[-1]) for c, chain in zip(group, chains))
    out = set()
    for c in chords:
        predicted = Rb.T @ ends[id(c)] @ Rb  # camera i from camera j
        e = gtsam.Rot3.Logmap(gtsam.Rot3(predicted.T @ c.Q))
        if e @ np.linalg.solve(c.cov_Q, e) > UNEXPLAINED_CHI2:
            out.update(range(c.i, c.j + 1))
    return out
