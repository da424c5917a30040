"""Long-baseline chords (vgraph.graph.chords) against simulated truth."""
import gtsam
import numpy as np
import pytest

from vgraph.datasets.synthetic import make_synthetic_log
from vgraph.evaluate import evaluate
from vgraph.factors import track_factors
from vgraph.flow import log_flows
from vgraph.graph import FixedLagEstimator, GraphParameters, SmootherEstimator
from vgraph.graph.chords import attitude_chain, pair_chord
from vgraph.results import estimates_to_columns


@pytest.fixture(scope="module")
def exact_log():
    return make_synthetic_log(n_frames=31, n_points=150)


def test_attitude_chain_follows_the_flown_attitude(exact_log):
    log = exact_log
    omegas = np.array([log.omega_body(t) for t in log.frame_t_s])
    R = attitude_chain(omegas, log.frame_t_s)
    R_true = np.einsum("ji,mjk->mik", log.R_ned_body[0], log.R_ned_body)  # relative to frame 0
    err = [np.linalg.norm(gtsam.Rot3.Logmap(gtsam.Rot3(a.T @ b))) for a, b in zip(R, R_true)]
    # 30 steps, each within the third-order bound of 4e-6 rad (test_track_factors)
    assert max(err) < 30 * 4e-6


def _rays(log, frame, ids):
    """Unit rays, paper camera axes, of points ``ids`` at ``frame`` (exact projections)."""
    eta = log.eta_paper(frame, ids)
    return eta / np.linalg.norm(eta, axis=1)[:, None]


def test_pair_chord_recovers_the_chord_and_corrects_the_rotation(exact_log):
    log = exact_log
    i, j = 0, 30
    ids = np.intersect1d(log.tracks["track_id"][log.tracks["frame"] == i],
                         log.tracks["track_id"][log.tracks["frame"] == j])
    R_bp = log.camera.R_body_paper
    Rc_i, Rc_j = log.R_ned_body[i] @ R_bp, log.R_ned_body[j] @ R_bp
    Q_true = Rc_i.T @ Rc_j
    chord = Rc_i.T @ (log.position_ned[j] - log.position_ned[i])
    chord /= np.linalg.norm(chord)
    # start 0.5 deg off in rotation and 5 deg off in the chord
    Q0 = Q_true @ gtsam.Rot3.Expmap(np.deg2rad([0.3, -0.4, 0.1])).matrix()
    c0 = gtsam.Rot3.Expmap(np.deg2rad([3.0, 4.0, 0.0])).matrix() @ chord
    c, cov, delta, _ = pair_chord(_rays(log, i, ids), _rays(log, j, ids), Q0, c0, 1e-4, None, 2.0)
    assert np.degrees(np.arccos(min(1.0, c @ chord))) < 1e-4
    Q = Q0 @ gtsam.Rot3.Expmap(delta).matrix()
    assert np.linalg.norm(gtsam.Rot3.Logmap(gtsam.Rot3(Q_true.T @ Q))) < 1e-7
    assert cov.shape == (2, 2) and np.all(np.linalg.eigvalsh(cov) > 0)


def test_chords_give_wind_angles_where_a_frame_has_no_parallax():
    # a scene 1.5-5 km away at 100 m/s, 0.5 px: a frame's own flow barely places the FOE
    log = make_synthetic_log(n_frames=61, n_points=250, depth_range_m=(1500.0, 5000.0),
                             far_fraction=0.0, noise_px=0.5, seed=3)
    flows = log_flows(log)
    results = {}
    for lag in (0.0, 1.0):
        est = SmootherEstimator(GraphParameters(chord_lag_s=lag)).estimate(flows, log.camera)
        cols = estimates_to_columns(est)
        err = evaluate(cols, log.truth)
        fin = np.isfinite(cols["alpha_rad"])
        z = ((cols["alpha_rad"][fin]
              - np.interp(cols["t_s"][fin], log.truth["t_s"], log.truth["alpha_rad"]))
             / cols["sigma_alpha_rad"][fin])
        results[lag] = (fin.mean(), np.rad2deg(err["alpha"]["rms"]),
                        np.rad2deg(err["beta"]["rms"]), np.mean(np.abs(z) < 3))
    frac0, *_ = results[0.0]
    frac1, alpha1, beta1, within = results[1.0]
    # measured: 3% of frames without chords, all 61 with them at 0.39 / 0.44 deg, all in 3 sigma
    assert frac0 < 0.5 and frac1 > 0.95
    assert alpha1 < 0.8 and beta1 < 0.8  # deg, over every frame
    assert within >= 0.95


def test_causal_chords_start_once_a_baseline_has_passed():
    log = make_synthetic_log(n_frames=61, n_points=250, depth_range_m=(1500.0, 5000.0),
                             far_fraction=0.0, noise_px=0.5, seed=3)
    flows = log_flows(log)
    with pytest.raises(ValueError, match="window longer"):
        FixedLagEstimator(lag_s=1.0, chord_lag_s=1.0).estimate(flows, log.camera)
    est = FixedLagEstimator(lag_s=1.5, chord_lag_s=1.0).estimate(flows, log.camera)
    cols = estimates_to_columns(est)
    fin = np.isfinite(cols["alpha_rad"])
    # measured: angles from frame 30 (the first pair's end) on, 1.03 / 1.11 deg RMS
    assert fin[30:].mean() > 0.95
    err = evaluate(cols, log.truth)
    assert np.rad2deg(err["alpha"]["rms"]) < 2.0 and np.rad2deg(err["beta"]["rms"]) < 2.0
    # causal: the estimate of a frame does not change when later frames change
    cut = FixedLagEstimator(lag_s=1.5, chord_lag_s=1.0).estimate(flows[:45], log.camera)
    assert all(a.alpha == b.alpha or (np.isnan(a.alpha) and np.isnan(b.alpha))
               for a, b in zip(est[:45], cut))


def test_attitude_chain_composes_the_third_order_increments():
    rng = np.random.default_rng(0)
    w, t = rng.normal(size=(6, 3)), np.cumsum(rng.uniform(0.02, 0.04, 6))
    R = attitude_chain(w, t)
    for k in range(5):
        theta, _, _ = track_factors.rotation_increment(w[k], w[k + 1], t[k + 1] - t[k])
        np.testing.assert_allclose(R[k].T @ R[k + 1], gtsam.Rot3.Expmap(theta).matrix(),
                                   atol=1e-14)


def test_chords_solved_together_match_each_solved_alone():
    """measure_chords (the pairs' solves vectorised) == measure_chord pair by pair, and
    chords_residuals == chord_residuals chord by chord, on a noisy log with uneven track
    counts (frames without common tracks give None)."""
    from vgraph.graph.chords import (chord_residuals, chords_residuals, measure_chord,
                                     measure_chords)
    from vgraph.graph.prepare import prepare_log

    log = make_synthetic_log(n_frames=41, n_points=120, noise_px=0.5, seed=4)
    prepared = prepare_log(log_flows(log), log.camera, GraphParameters())
    frames, R = prepared.frames, prepared.R_body_paper
    omegas = np.array([log.omega_body(t) for t in log.frame_t_s])
    rng = np.random.default_rng(0)
    omegas = omegas + rng.normal(scale=0.01, size=omegas.shape)  # rates a little off
    pairs = [(i, i + lag) for lag in (5, 20) for i in range(0, 41 - lag, 3)]
    args = (2e-4, "huber", 2.0)
    together = measure_chords(frames, R, [omegas[i:j + 1] for i, j in pairs], pairs, *args,
                              [None] * len(pairs))
    assert sum(c is not None for c in together) >= len(pairs) // 2
    for (i, j), chord in zip(pairs, together):
        alone = measure_chord(frames, R, omegas[i:j + 1], i, j, *args)
        assert (chord is None) == (alone is None)
        if alone is not None:
            for name in ("c", "cov", "Q", "cov_Q", "M"):
                np.testing.assert_allclose(getattr(chord, name), getattr(alone, name),
                                           rtol=1e-6, atol=1e-12)
    chords = [c for c in together if c is not None]
    flows = prepared.flows
    for chord, (ids, z) in zip(chords, chords_residuals(chords, flows)):
        ids_1, z_1 = chord_residuals(chord, flows[chord.i], flows[chord.j])
        np.testing.assert_array_equal(ids, ids_1)
        np.testing.assert_allclose(z, z_1, rtol=1e-9, atol=1e-12)


def _random_chord(Chord, rng, start, n):
    """A chord over frames ``start .. start + n - 1`` with a random direction, basis and
    per-frame matrices (a Jacobian test's, not a flight's)."""
    basis = np.linalg.qr(rng.normal(size=(3, 3)))[0][:, :2]
    return Chord(start, start + n - 1, np.cross(basis[:, 0], basis[:, 1]), basis,
                 np.array([[2e-4, 5e-5], [5e-5, 1e-4]]), rng.normal(size=(n, 3, 3)), np.eye(3),
                 1e-3, np.eye(3))


def test_chord_factor_jacobians_match_numerical_derivatives():
    """The chord factor's analytic Jacobian with respect to each frame's (alpha, beta) equals
    gtsam's numerical derivative of its whitened error; its unwhitened error is the chord the
    angles predict, in the measured chord's basis."""
    from gtsam.symbol_shorthand import A
    from gtsam.utils.numerical_derivative import numericalDerivative11

    from vgraph.graph.chords import Chord, chord_factor

    rng = np.random.default_rng(0)
    n = 6
    chord = _random_chord(Chord, rng, 3, n)
    basis = chord.basis
    factor = chord_factor(chord)
    values = gtsam.Values()
    angles = rng.normal(scale=0.2, size=(n, 2))
    for m in range(n):
        values.insert(A(3 + m), angles[m])
    J, _ = factor.linearize(values).jacobian()  # whitened, the keys' blocks in order
    for m in range(n):
        def whitened(x, m=m):
            v = gtsam.Values(values)
            v.update(A(3 + m), x)
            return factor.whitenedError(v)

        numerical = numericalDerivative11(whitened, angles[m].copy())
        np.testing.assert_allclose(J[:, 2 * m:2 * m + 2], numerical, rtol=1e-6, atol=1e-8)
    d = np.column_stack([np.cos(angles[:, 0]) * np.cos(angles[:, 1]), np.sin(angles[:, 1]),
                         np.sin(angles[:, 0]) * np.cos(angles[:, 1])])
    S = np.einsum("mij,mj->i", chord.M, d)
    np.testing.assert_allclose(factor.unwhitenedError(values), basis.T @ (S / np.linalg.norm(S)),
                               rtol=1e-12, atol=1e-15)


def test_direction_chord_factor_jacobians_match_numerical_derivatives():
    """Stage one's chord factor over the directions T(i..j) (Unit3, paper camera axes): its
    Jacobian with respect to each direction's tangent equals gtsam's numerical derivative of the
    whitened error, and its error is the chord the body directions R t predict."""
    from gtsam.symbol_shorthand import T
    from gtsam.utils.numerical_derivative import numericalDerivative11

    from vgraph.graph.chords import Chord, direction_chord_factor

    rng = np.random.default_rng(0)
    n = 5
    chord = _random_chord(Chord, rng, 2, n)
    basis = chord.basis
    Rb = gtsam.Rot3.RzRyRx(0.1, -0.4, 0.3).matrix()  # a camera mount
    factor = direction_chord_factor(chord, Rb)
    values = gtsam.Values()
    t = np.array([0.2, 0.1, 1.0]) + rng.normal(scale=0.2, size=(n, 3))
    for m in range(n):
        values.insert(T(2 + m), gtsam.Unit3(t[m]))
    J, _ = factor.linearize(values).jacobian()
    for m in range(n):
        def whitened(u, m=m):
            v = gtsam.Values(values)
            v.update(T(2 + m), u)
            return factor.whitenedError(v)

        numerical = numericalDerivative11(whitened, gtsam.Unit3(t[m]))
        np.testing.assert_allclose(J[:, 2 * m:2 * m + 2], numerical, rtol=1e-6, atol=1e-8)
    d = (t / np.linalg.norm(t, axis=1, keepdims=True)) @ Rb.T
    S = np.einsum("mij,mj->i", chord.M, d)
    np.testing.assert_allclose(factor.unwhitenedError(values), basis.T @ (S / np.linalg.norm(S)),
                               rtol=1e-12, atol=1e-15)


def test_unit3_bases_are_gtsams():
    """The tangent bases computed in numpy equal ``gtsam.Unit3.basis()`` bit for bit, ties of the
    smallest component included: the direction chord factor's Jacobians rely on it."""
    from vgraph.graph.chords import unit3_bases

    rng = np.random.default_rng(0)
    p = np.vstack([rng.normal(size=(500, 3)), [[1, 1, 1], [0, 0, 1], [1, 0, 0], [0, 1, 0],
                                                [1, 1, 0], [0, -1, 1], [-1, 0, 1]]])
    units = [gtsam.Unit3(x) for x in p]
    ours = unit3_bases(np.array([u.point3() for u in units]))
    np.testing.assert_array_equal(ours, np.array([u.basis() for u in units]))
