"""Attitude in stage one (vgraph.graph.attitude): the chords' relative rotations against truth."""
import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import R as RKEY

from vgraph.datasets.synthetic import make_synthetic_log
from vgraph.evaluate import evaluate
from vgraph.flow import log_flows
from vgraph.graph import GraphParameters, SmootherEstimator
from vgraph.graph.attitude import (relative_rotation_factor, step_sigma, unexplained_frames)
from vgraph.graph.chords import Chord, attitude_chain
from vgraph.results import estimates_to_columns


def _rates_wandering(t):
    """Body rates with a slow wander (rad/s): what a weak-parallax valley lets the flow drift in."""
    return np.array([0.05 * np.sin(1.3 * t), 0.08 + 0.04 * np.sin(0.9 * t), 0.02 * np.cos(t)])


@pytest.fixture(scope="module")
def far_log():
    # a scene 1.5-5 km away, 0.5 px: each frame's flow barely separates pitch rate from the FOE
    return make_synthetic_log(n_frames=91, n_points=250, omega_body=_rates_wandering,
                              depth_range_m=(1500.0, 5000.0), far_fraction=0.0, noise_px=0.5,
                              seed=4)


def _chord(log, i, j, cov_Q):
    """A Chord with the true relative rotation of frames ``i``, ``j`` (camera i from camera j)."""
    Rb = log.camera.R_body_paper
    Q = Rb.T @ log.R_ned_body[i].T @ log.R_ned_body[j] @ Rb
    z3 = np.zeros(3)
    return Chord(i, j, z3, np.zeros((3, 2)), np.eye(2), np.zeros((j - i + 1, 3, 3)), Q, 1e-3,
                 cov_Q)


def test_relative_rotation_factor_vanishes_at_the_flown_attitudes(far_log):
    log = far_log
    chord = _chord(log, 10, 55, 1e-8 * np.eye(3))
    factor = relative_rotation_factor(chord, log.camera.R_body_paper)
    values = gtsam.Values()
    for k in (10, 55):
        values.insert(RKEY(k), gtsam.Rot3(log.R_ned_body[k]))
    assert factor.error(values) < 1e-12
    # a 0.01 rad pitch error at the later frame is 0.01 / 1e-4 = 100 sigma: 5000 cost units
    values.update(RKEY(55), gtsam.Rot3(log.R_ned_body[55] @ gtsam.Rot3.Ry(0.01).matrix()))
    assert factor.error(values) == pytest.approx(0.5 * (0.01 / 1e-4) ** 2, rel=1e-3)


def test_step_sigma_is_the_brownian_integral():
    # the integral of a Brownian rate about its linear interpolation: var = psd dt^3 / 12
    rng = np.random.default_rng(0)
    psd, dt, n = 3e-3, 1.0 / 30.0, 400
    h = dt / n
    steps = rng.normal(0.0, np.sqrt(psd * h), size=(4000, n))
    w = np.concatenate([np.zeros((4000, 1)), np.cumsum(steps, axis=1)], axis=1)
    integral = h * (0.5 * w[:, 0] + w[:, 1:-1].sum(axis=1) + 0.5 * w[:, -1])
    residual = integral - 0.5 * dt * (w[:, 0] + w[:, -1])
    assert np.std(residual) == pytest.approx(step_sigma(psd, dt), rel=0.05)


def test_unexplained_frames_are_those_the_rates_miss(far_log):
    log = far_log
    t = log.frame_t_s
    omegas = np.array([log.omega_body(s) for s in t])
    chords = [_chord(log, i, i + 30, (2e-4) ** 2 * np.eye(3)) for i in (0, 30, 60)]
    assert unexplained_frames(chords, omegas, t, log.camera.R_body_paper) == set()
    biased = omegas.copy()
    biased[35:50, 1] += 0.01  # rad/s over 0.5 s: 0.005 rad, 25 sigma
    assert unexplained_frames(chords, biased, t, log.camera.R_body_paper) == set(range(30, 61))
    # the chain the test builds on: the flown attitudes within the third-order bound
    R = attitude_chain(omegas[:31], t[:31])
    R_true = log.R_ned_body[0].T @ log.R_ned_body[30]
    assert np.linalg.norm(gtsam.Rot3.Logmap(gtsam.Rot3(R[-1].T @ R_true))) < 30 * 4e-6


def test_chord_rotations_tighten_the_rates_on_a_far_scene(far_log):
    log = far_log
    flows = log_flows(log)
    result = {}
    for rotations in (False, True):
        params = GraphParameters(chord_lag_s=1.0, chord_rotations=rotations,
                                 chord_directions=False)  # the rotations alone
        est = SmootherEstimator(params).estimate(flows, log.camera)
        result[rotations] = evaluate(estimates_to_columns(est), log.truth)
    off, on = result[False], result[True]
    rms = {k: np.rad2deg([r[q]["rms"] for q in "pqr"]) for k, r in result.items()}
    # measured on seeds 4, 5, 6: q 0.136 -> 0.109, 0.147 -> 0.129, 0.214 -> 0.155 deg/s; p
    # 1.23x, 1.05x, 0.98x; r within 8%; q's share within 3 sigma 0.74 -> 0.85, 0.76 -> 0.81,
    # 0.52 -> 0.80 (docs/tuning.md#attitude-in-stage-one)
    assert rms[True][1] < 0.9 * rms[False][1], rms
    assert rms[True][0] < 1.3 * rms[False][0] and rms[True][2] < 1.1 * rms[False][2], rms
    assert on["q"]["within_3sigma"] > off["q"]["within_3sigma"]
    assert off["n_frames"] == on["n_frames"] == 91


def test_chord_motion_factor_jacobians_and_error():
    """The joint chord factor over R(i), R(j), T(i..j): its Jacobians equal gtsam's numerical
    derivatives of the whitened error, its rotation rows are BetweenFactorRot3's error and its
    direction rows the chord the directions predict; its covariance is the pair's joint one."""
    from gtsam.symbol_shorthand import T
    from gtsam.utils.numerical_derivative import numericalDerivative11

    from vgraph.graph.attitude import chord_motion_factor
    from vgraph.graph.chords import direction_chord_factor

    rng = np.random.default_rng(0)
    n, i = 4, 3
    basis = np.linalg.qr(rng.normal(size=(3, 3)))[0][:, :2]
    A = rng.normal(size=(5, 5)) * 1e-3
    C = A @ A.T + 1e-8 * np.eye(5)
    Rb = gtsam.Rot3.RzRyRx(0.1, -0.4, 0.3).matrix()
    Q = gtsam.Rot3.Expmap(rng.normal(size=3) * 0.2).matrix()
    chord = Chord(i, i + n - 1, np.cross(basis[:, 0], basis[:, 1]), basis, C[3:, 3:],
                  rng.normal(size=(n, 3, 3)), Q, 1e-3, C[:3, :3], C[:3, 3:])
    factor = chord_motion_factor(chord, Rb)
    values = gtsam.Values()
    values.insert(RKEY(i), gtsam.Rot3.Expmap(rng.normal(size=3)))
    values.insert(RKEY(i + n - 1), gtsam.Rot3.Expmap(rng.normal(size=3)))
    t = np.array([0.2, 0.1, 1.0]) + rng.normal(scale=0.2, size=(n, 3))
    for m in range(n):
        values.insert(T(i + m), gtsam.Unit3(t[m]))
    keys = [RKEY(i), RKEY(i + n - 1)] + [T(i + m) for m in range(n)]
    J, _ = factor.linearize(values).jacobian()
    col = 0
    for key in keys:
        is_rot = key in (RKEY(i), RKEY(i + n - 1))
        x0 = values.atRot3(key) if is_rot else values.atUnit3(key)

        def whitened(x, key=key):
            v = gtsam.Values(values)
            v.update(key, x)
            return factor.whitenedError(v)

        d = 3 if is_rot else 2
        np.testing.assert_allclose(J[:, col:col + d], numericalDerivative11(whitened, x0),
                                   rtol=1e-5, atol=1e-7)
        col += d
    between = relative_rotation_factor(chord, Rb)
    e = factor.unwhitenedError(values)
    np.testing.assert_allclose(e[:3], between.unwhitenedError(values), rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(e[3:], direction_chord_factor(chord, Rb).unwhitenedError(values),
                               rtol=1e-12, atol=1e-15)
    cov = np.linalg.inv(factor.noiseModel().R().T @ factor.noiseModel().R())
    np.testing.assert_allclose(cov[3:, 3:], C[3:, 3:], rtol=1e-8)
    np.testing.assert_allclose(cov[:3, 3:], Rb @ C[:3, 3:], rtol=1e-8, atol=1e-14)


def test_chord_directions_pin_the_far_scenes_foe_and_with_it_q(far_log):
    """On a far scene each frame's flow trades pitch rate against the FOE; the chords' directions
    in stage one pin the FOE, and q with it (the rotations alone leave the slow trade)."""
    log = far_log
    flows = log_flows(log)
    result = {}
    for directions in (False, True):
        params = GraphParameters(chord_lag_s=1.0, chord_directions=directions,
                                 chord_rotations=not directions)
        est = SmootherEstimator(params).estimate(flows, log.camera)
        result[directions] = evaluate(estimates_to_columns(est), log.truth)
    rms = {k: np.rad2deg([r[q]["rms"] for q in "pqr"]) for k, r in result.items()}
    # measured on seeds 4, 5, 6, rotations alone -> directions alone: q 0.120 -> 0.082,
    # 0.139 -> 0.083, 0.111 -> 0.087 deg/s; p and r within 1.03x; q within 3 sigma 0.89 -> 1.00,
    # 0.90 -> 0.97, 0.92 -> 0.98 (docs/tuning.md#chord-directions-in-stage-one-session-11)
    assert rms[True][1] < 0.8 * rms[False][1], rms
    assert rms[True][0] < 1.1 * rms[False][0] and rms[True][2] < 1.1 * rms[False][2], rms
    assert result[True]["q"]["within_3sigma"] >= 0.95 > result[False]["q"]["within_3sigma"]
