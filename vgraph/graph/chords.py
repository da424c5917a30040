"""Long-baseline evidence for the wind-axis angles: the chord of the flight path between frames.

A track seen at frames ``i`` and ``j = i + L`` gives two rays that are coplanar with the chord
of the path between them (:func:`vgraph.factors.track_factors.coplanarity_residual`), whatever
the point's depth. Over a baseline of a second or two the chord is well determined even where a
frame's instantaneous parallax is below the noise (a scene kilometres away). Per pair of frames:

1. the relative rotation from stage one's rates (third-order increments), then
2. a Gauss-Newton solve of every common track's coplanarity over a correction of that rotation
   (3) and the chord's direction (2), robust per track; the chord's 2x2 covariance with the
   rotation marginalised out;
3. a factor over stage two's angle keys ``A(i..j)``: the chord the angles predict (the
   trapezoid sum of the body velocity directions, turned by the attitudes between) against the
   measured one; and the same over stage one's directions ``T(i..j)``
   (:func:`direction_chord_factor`, in its attitude pass), which a frame's flow alone leaves
   trading with the pitch and yaw rates.

Speed is taken constant over a pair (its changes only reweigh the sum slightly). Each track
observation serves two pairs (as ``i`` and as ``j``), so each chord's covariance is doubled.
"""
from dataclasses import dataclass
from functools import partial

import gtsam
import numpy as np
from gtsam.symbol_shorthand import A, T

from vgraph.factors import track_factors as tf
from vgraph.factors.gtsam_factors import robust_weights

#: Each observation enters two pairs: the chord covariance is scaled by this.
REUSE_INFLATION = 2.0
#: Fewer common tracks than this: no chord for the pair.
MIN_CHORD_TRACKS = 8
#: Gauss-Newton iterations of a pair's solve at most (it starts near the answer).
PAIR_ITERATIONS = 6
#: Tracks used per pair at most (spread over the common ones; more cost time, not accuracy).
MAX_CHORD_TRACKS = 200


def attitude_chain(omegas, t_s):
    """Attitudes (world from body) integrated from body rates, the first the identity.

    Parameters
    ----------
    omegas : array, shape (K, 3)
        Body rates, rad/s.
    t_s : array, shape (K,)
        Times, s.

    Returns
    -------
    array, shape (K, 3, 3)
    """
    return attitude_chains(np.asarray(omegas, dtype=float)[None],
                           np.asarray(t_s, dtype=float)[None])[0]


def attitude_chains(omegas, t_s):
    """:func:`attitude_chain` of several stretches of the same length at once: omegas (P, K, 3)
    rad/s, t_s (P, K) s -> (P, K, 3, 3); each stretch's the same bytes as alone (the same
    products in the same order, over the stretches together)."""
    w = np.asarray(omegas, dtype=float)
    P, K = w.shape[:2]
    dt = np.diff(np.asarray(t_s, dtype=float), axis=1)[..., None]
    # tf.rotation_increment of every step at once
    theta = 0.5 * dt * (w[:, :-1] + w[:, 1:]) + dt * dt / 12.0 * np.cross(w[:, :-1], w[:, 1:])
    steps = _expmaps(theta.reshape(-1, 3)).reshape(P, K - 1, 3, 3)
    R = np.empty((P, K, 3, 3))
    R[:, 0] = np.eye(3)
    for m in range(1, K):
        R[:, m] = R[:, m - 1] @ steps[:, m - 1]
    return R


def tangent_basis(c):
    """Two unit vectors (3, 2) completing unit ``c`` to a right-handed basis."""
    x, y, z = float(c[0]), float(c[1]), float(c[2])
    # c x (1, 0, 0) or c x (0, 1, 0), written out (np.cross's overhead dominates at this size)
    b1 = np.array([0.0, z, -y]) if abs(x) < 0.9 else np.array([-z, 0.0, x])
    b1 /= np.sqrt(b1 @ b1)
    b2 = np.array([y * b1[2] - z * b1[1], z * b1[0] - x * b1[2], x * b1[1] - y * b1[0]])
    return np.column_stack([b1, b2])


def _unit_rays(flow, index):
    m = np.column_stack([flow.mu[index], flow.nu[index], np.ones(len(index))])
    return m / np.linalg.norm(m, axis=1)[:, None]


def pair_chord(m_i, m_j, Q, c0, sigma_bearing, kernel, k):
    """Chord direction between two frames from their common tracks' rays.

    Parameters
    ----------
    m_i, m_j : array, shape (N, 3)
        Unit rays of the N tracks, camera axes of frames i and j.
    Q : array, shape (3, 3)
        Camera i from camera j, from the rates (corrected here).
    c0 : array, shape (3,)
        Starting chord direction, camera i axes, signed along the motion.
    sigma_bearing : float
        Ray noise, rad.
    kernel, k
        Robust kernel per track (:func:`vgraph.factors.gtsam_factors.robust_weights`).

    Returns
    -------
    c : array, shape (3,)
        Unit chord, camera i axes.
    cov : array, shape (2, 2)
        Its covariance in ``tangent_basis(c)``, rotation correction marginalised, rad^2.
    delta : array, shape (3,)
        The rotation correction, ``Q Exp(delta)``, rad.
    cov_delta : array, shape (3, 3)
        Its covariance with the chord marginalised out (camera j axes), rad^2: the pair's
        relative rotation as a measurement free of the rates.
    """
    return pair_chords([m_i], [m_j], [Q], [c0], sigma_bearing, kernel, k)[0][:4]


def _expmaps(v):
    """``Rot3.Expmap`` of each row of ``v`` (P, 3), shape (P, 3, 3) (Rodrigues' formula)."""
    angle = np.sqrt(np.einsum("pi,pi->p", v, v))
    small = angle < 1e-8
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0, np.sin(angle) / safe)
    b = np.where(small, 0.5, (1.0 - np.cos(angle)) / (safe * safe))
    S = tf.skews(v)
    return np.eye(3) + a[:, None, None] * S + b[:, None, None] * (S @ S)


def _tangent_bases(c):
    """:func:`tangent_basis` of each row of unit ``c`` (P, 3), shape (P, 3, 2)."""
    x, y, z = c[:, 0], c[:, 1], c[:, 2]
    zero = np.zeros_like(x)
    near_x = np.abs(x) >= 0.9
    b1 = np.where(near_x[:, None], np.stack([-z, zero, x], 1), np.stack([zero, z, -y], 1))
    b1 /= np.sqrt(np.einsum("pi,pi->p", b1, b1))[:, None]
    return np.stack([b1, tf.cross_rows(c, b1)], axis=2)


def _solve_or_nan(a, b):
    try:
        return -np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        return np.full(len(b), np.nan)


def pair_chords(m_i, m_j, Q, c0, sigma_bearing, kernel, k):
    """:func:`pair_chord` of many pairs at once: the same Gauss-Newton steps, vectorised over
    the pairs (each pair stops where :func:`pair_chord` alone would).

    Parameters
    ----------
    m_i, m_j : sequence of arrays, shape (N_p, 3)
        Per pair, the unit rays of its tracks (N_p >= 1).
    Q : sequence of arrays, shape (3, 3)
    c0 : sequence of arrays, shape (3,)
    sigma_bearing, kernel, k
        As :func:`pair_chord`, common to the pairs.

    Returns
    -------
    list of (c, cov, delta, cov_delta, cov_cross)
        Per pair, as :func:`pair_chord`, and the covariance of the rotation correction (3)
        with the chord (2), shape (3, 2).
    """
    P = len(m_i)
    if P == 0:
        return []
    n_max = max(len(m) for m in m_i)
    # pad each pair to n_max tracks with copies of its first (finite, weight zero)
    ui, uj = np.empty((P, n_max, 3)), np.empty((P, n_max, 3))
    mask = np.zeros((P, n_max))
    for p in range(P):
        n = len(m_i[p])
        ui[p], uj[p] = m_i[p][0], m_j[p][0]
        ui[p, :n], uj[p, :n] = m_i[p], m_j[p]
        mask[p, :n] = 1.0
    Q = np.array(Q, dtype=float)
    c = np.array(c0, dtype=float)
    c /= np.linalg.norm(c, axis=1)[:, None]
    delta = np.zeros((P, 3))
    H = np.zeros((P, 5, 5))
    sig = np.ones((P, n_max))
    active = np.ones(P, dtype=bool)
    floor = 1e-3 * sigma_bearing
    for it in range(PAIR_ITERATIONS):
        Qd = Q @ _expmaps(delta)
        # coplanarity_residual with R_i = I, p_i = 0, R_j = Qd, p_j = c, each pair at once
        b_j = np.einsum("pnj,pij->pni", uj, Qd)
        n = tf.cross_rows(c[:, None, :], ui)
        n_len = np.maximum(np.sqrt(np.einsum("pni,pni->pn", n, n)), 1e-300)
        n_hat = n / n_len[..., None]
        e = np.einsum("pni,pni->pn", b_j, n_hat)
        g = (b_j - e[..., None] * n_hat) / n_len[..., None]  # d e / d n
        if it < 2:  # each track's sigma (coplanarity_sigma), at the start and once more
            d_i = tf.cross_rows(g, c[:, None, :])
            d_i -= np.einsum("pni,pni->pn", d_i, ui)[..., None] * ui
            d_j = n_hat - np.einsum("pni,pni->pn", n_hat, b_j)[..., None] * b_j
            new_sig = np.maximum(sigma_bearing * np.sqrt(np.einsum("pni,pni->pn", d_i, d_i)
                                                         + np.einsum("pni,pni->pn", d_j, d_j)),
                                 floor)
            sig = np.where(active[:, None], new_sig, sig)
        de_dc = tf.cross_rows(ui, g)
        J_Rj = tf.cross_rows(uj, np.einsum("pni,pij->pnj", n_hat, Qd))
        r = e / sig
        w = robust_weights(r, kernel, k) * mask
        B = _tangent_bases(c)
        Jx = np.concatenate([J_Rj, np.einsum("pni,pij->pnj", de_dc, B)], axis=2) / sig[..., None]
        Jw = Jx * w[..., None]
        H_new = np.einsum("pni,pnj->pij", Jw, Jx)
        grad = np.einsum("pni,pn->pi", Jw, r)
        trace = np.einsum("pii->p", H_new)
        damped = H_new + 1e-12 * trace[:, None, None] * np.eye(5)
        try:
            dx = -np.linalg.solve(damped, grad[..., None])[..., 0]
        except np.linalg.LinAlgError:  # a singular pair (no weight): NaN, no chord for it
            dx = np.array([_solve_or_nan(a, b) for a, b in zip(damped, grad)])
        dx[~active] = 0.0
        H[active] = H_new[active]
        delta = delta + dx[:, :3]
        c = c + np.einsum("pij,pj->pi", B, dx[:, 3:])
        c /= np.linalg.norm(c, axis=1)[:, None]
        active &= ~(np.linalg.norm(dx, axis=1) < 1e-7 * sigma_bearing)
        if not active.any():
            break
    out = []
    for p in range(P):
        try:
            C = np.linalg.inv(H[p])
        except np.linalg.LinAlgError:
            C = np.full((5, 5), np.nan)
        # the last step moved c: express the covariance in the basis at c (first order: the same)
        out.append((c[p], C[3:, 3:], delta[p], C[:3, :3], C[:3, 3:]))
    return out


@dataclass(frozen=True)
class Chord:
    """One pair's measured chord and what the angle keys need to predict it.

    ``c`` (3,) unit chord and ``basis`` (3, 2) its tangent basis, camera axes of frame ``i``;
    ``cov`` (2, 2) covariance in that basis, rad^2; ``M`` (j - i + 1, 3, 3): frame ``m``'s body
    velocity direction times ``M[m - i]`` is its trapezoid share of the chord, camera i axes;
    ``Q`` (3, 3): camera i from camera j, corrected by the solve, and ``cov_Q`` (3, 3) its
    covariance (right perturbation, camera j axes, rad^2; inflated as ``cov``);
    ``sigma_bearing``: ray noise, rad. ``Q`` and ``sigma_bearing`` let a track's rays be tested
    against the chord (:func:`chord_residuals`); ``Q`` and ``cov_Q`` constrain stage one's rates
    (:func:`vgraph.graph.attitude.relative_rotation_factor`); ``cov_cross`` (3, 2), the
    covariance of that rotation (as ``cov_Q``) with the chord (as ``cov``), or None: at weak
    parallax the two are strongly correlated (a pitch of the rotation passes for a tilt of
    the chord), and stage one takes them together
    (:func:`vgraph.graph.attitude.chord_motion_factor`).
    """

    i: int
    j: int
    c: np.ndarray
    basis: np.ndarray
    cov: np.ndarray
    M: np.ndarray
    Q: np.ndarray
    sigma_bearing: float
    cov_Q: np.ndarray
    cov_cross: np.ndarray = None


def measure_chord(frames, R_body_paper, omegas, i, j, sigma_bearing, kernel, k,
                  direction_mid=None):
    """The chord of frames ``i`` and ``j`` from their common tracks, or None (too few tracks,
    a frame without features, or no solution).

    Parameters
    ----------
    frames : sequence of PreparedFrame
    R_body_paper : array, shape (3, 3)
    omegas : array, shape (j - i + 1, 3)
        Stage one's body rates at frames ``i .. j``, rad/s.
    i, j : int
    sigma_bearing : float
        Ray noise, rad.
    kernel, k
        Robust kernel per track.
    direction_mid : array, shape (3,), optional
        Stage one's translation direction at the middle frame (paper camera axes): the sign of
        the chord. Default: the body x axis.

    Returns
    -------
    Chord or None
    """
    return measure_chords(frames, R_body_paper, [omegas], [(i, j)], sigma_bearing, kernel, k,
                          [direction_mid])[0]


def measure_chords(frames, R_body_paper, omegas, pairs, sigma_bearing, kernel, k,
                   directions_mid):
    """:func:`measure_chord` of many pairs, their solves vectorised together
    (:func:`pair_chords`).

    Parameters
    ----------
    frames, R_body_paper, sigma_bearing, kernel, k
        As :func:`measure_chord`.
    omegas : sequence of arrays, shape (j - i + 1, 3)
        Per pair, stage one's body rates at its frames ``i .. j``, rad/s.
    pairs : sequence of (i, j)
    directions_mid : sequence of array (3,) or None
        Per pair, as ``direction_mid``.

    Returns
    -------
    list of Chord or None
        One per pair, in order.
    """
    R = R_body_paper
    times = [np.array([f.t_s for f in frames[i:j + 1]]) for i, j in pairs]
    chains = [None] * len(pairs)
    by_length = {}  # the pairs' attitude chains integrated together, pairs of a length at once
    for p, (i, j) in enumerate(pairs):
        by_length.setdefault(j - i + 1, []).append(p)
    for group in by_length.values():
        integrated = attitude_chains(np.array([np.asarray(omegas[p], float) for p in group]),
                                     np.array([times[p] for p in group]))
        for p, chain in zip(group, integrated):
            chains[p] = chain
    setups = [_chord_setup(frames, R, chain, i, j, d, t)
              for chain, (i, j), d, t in zip(chains, pairs, directions_mid, times)]
    solvable = [x for x in setups if x is not None]
    solved = iter(pair_chords([x[0] for x in solvable], [x[1] for x in solvable],
                              [x[2][-1] for x in solvable], [x[3] for x in solvable],
                              sigma_bearing, kernel, k))
    out = []
    for (i, j), setup in zip(pairs, setups):
        if setup is None:
            out.append(None)
            continue
        c, cov, delta, cov_delta, cov_cross = next(solved)
        if not (np.all(np.isfinite(cov)) and np.all(np.isfinite(cov_delta))):
            out.append(None)
            continue
        Q, t = setup[2], setup[4]
        # share the rotation correction along the pair, in proportion to time
        frac = (t - t[0]) / (t[-1] - t[0])
        Q = Q @ _expmaps(frac[:, None] * delta)
        dts = np.diff(t)
        w = np.concatenate([[0.5 * dts[0]], 0.5 * (dts[:-1] + dts[1:]), [0.5 * dts[-1]]])
        out.append(Chord(i, j, c, tangent_basis(c), REUSE_INFLATION * cov,
                         w[:, None, None] * (Q @ R.T), Q[-1], float(sigma_bearing),
                         REUSE_INFLATION * cov_delta, REUSE_INFLATION * cov_cross))
    return out


def _chord_setup(frames, R, chain, i, j, direction_mid, t):
    """(m_i, m_j, Q (j - i + 1, 3, 3), c0, t) of a pair's solve, or None (too few tracks or a
    frame without features): the common tracks' rays, camera i from each camera m from the
    rates' attitude ``chain`` (:func:`attitude_chain`), the starting chord and the frames'
    times ``t``."""
    fi, fj = frames[i], frames[j]
    if not (fi.ok and fj.ok):
        return None
    _, a, b = np.intersect1d(fi.flow.track_id, fj.flow.track_id, return_indices=True)
    if len(a) < MIN_CHORD_TRACKS:
        return None
    if len(a) > MAX_CHORD_TRACKS:
        keep = np.linspace(0, len(a) - 1, MAX_CHORD_TRACKS).round().astype(int)
        a, b = a[keep], b[keep]
    m_i, m_j = _unit_rays(fi.flow, a), _unit_rays(fj.flow, b)
    # camera i from camera m, for every m in i..j (attitudes relative to frame i)
    Q = np.einsum("ab,mbc,cd->mad", R.T, chain, R)
    forward = R.T @ np.array([1.0, 0.0, 0.0]) if direction_mid is None else direction_mid
    mid = Q[(j - i) // 2] @ forward
    n = tf.cross_rows(m_i, m_j @ Q[-1].T)
    c0 = np.linalg.eigh(n.T @ n)[1][:, 0]
    c0 = c0 if c0 @ mid >= 0 else -c0
    return m_i, m_j, Q, c0, t


def chord_residuals(chord, flow_i, flow_j):
    """Normalised coplanarity residuals of the tracks seen in both flows, against a chord.

    Parameters
    ----------
    chord : Chord
    flow_i, flow_j : FrameFlow
        Any features of frames ``chord.i`` and ``chord.j`` (not only those the chord used).

    Returns
    -------
    track_id : array, shape (N,), int
        Tracks seen in both.
    z : array, shape (N,)
        Each track's coplanarity residual over its sigma (:func:`vgraph.factors.track_factors.
        coplanarity_sigma`); about unit normal for a static point.
    """
    ids, a, b = np.intersect1d(flow_i.track_id, flow_j.track_id, return_indices=True)
    if len(ids) == 0:
        return ids, np.zeros(0)
    I3, zero = np.eye(3), np.zeros(3)
    m_i, m_j = _unit_rays(flow_i, a), _unit_rays(flow_j, b)
    e, _ = tf.coplanarity_residual(I3, zero, chord.Q, chord.c, m_i, m_j)
    sig = np.maximum(tf.coplanarity_sigma(I3, zero, chord.Q, chord.c, m_i, m_j,
                                          chord.sigma_bearing), 1e-3 * chord.sigma_bearing)
    return ids, e / sig


def chords_residuals(chords, flows):
    """:func:`chord_residuals` of many chords (each against ``flows[chord.i]`` and
    ``flows[chord.j]``), their arithmetic in one vectorised pass: a list of ``(track_id, z)``,
    one per chord, equal to :func:`chord_residuals`'s."""
    chords = list(chords)
    pieces = [np.intersect1d(flows[c.i].track_id, flows[c.j].track_id, return_indices=True)
              for c in chords]
    counts = np.array([len(ids) for ids, _, _ in pieces], dtype=int)
    if counts.sum() == 0:
        return [(ids, np.zeros(0)) for ids, _, _ in pieces]
    m_i = np.concatenate([_unit_rays(flows[c.i], a) for c, (_, a, _) in zip(chords, pieces)])
    m_j = np.concatenate([_unit_rays(flows[c.j], b) for c, (_, _, b) in zip(chords, pieces)])
    of = np.repeat(np.arange(len(chords)), counts)
    Q = np.array([c.Q for c in chords])[of]
    cvec = np.array([c.c for c in chords])[of]
    sb = np.array([c.sigma_bearing for c in chords])[of]
    # coplanarity_residual and coplanarity_sigma with R_i = I, p_i = 0, R_j = Q, p_j = c
    b_j = np.einsum("tij,tj->ti", Q, m_j)
    n = tf.cross_rows(cvec, m_i)
    n_len = np.maximum(np.sqrt(np.einsum("ti,ti->t", n, n)), 1e-300)
    n_hat = n / n_len[:, None]
    e = np.einsum("ti,ti->t", b_j, n_hat)
    d_i = tf.cross_rows((b_j - e[:, None] * n_hat) / n_len[:, None], cvec)
    d_i -= np.einsum("ti,ti->t", d_i, m_i)[:, None] * m_i
    d_j = n_hat - np.einsum("ti,ti->t", n_hat, b_j)[:, None] * b_j
    sig = np.maximum(sb * np.sqrt(np.einsum("ti,ti->t", d_i, d_i)
                                  + np.einsum("ti,ti->t", d_j, d_j)), 1e-3 * sb)
    z = np.split(e / sig, np.cumsum(counts)[:-1])
    return [(ids, zc) for (ids, _, _), zc in zip(pieces, z)]


def _predicted_chord(chord, d, Hd=None):
    """The chord that body velocity directions predict, against the measured one.

    ``d`` (j - i + 1, 3): each frame's unit body velocity direction; ``Hd`` (j - i + 1, 3, n) or
    None: their derivatives with respect to a frame's ``n`` tangent coordinates. Returns the
    predicted unit chord in the measured chord's tangent basis (2,) and its Jacobians
    (j - i + 1, 2, n) (None without ``Hd``)."""
    S = np.einsum("mij,mj->i", chord.M, d)
    s = np.linalg.norm(S)
    c = S / s
    J = None
    if Hd is not None:
        P = chord.basis.T @ (np.eye(3) - np.outer(c, c)) / s  # (2, 3)
        J = np.einsum("ai,mij,mjb->mab", P, chord.M, Hd)
    return chord.basis.T @ c, J


def _chord_error(chord, keys, this, values, H):
    ab = np.array([values.atVector(key) for key in keys])  # (n, 2)
    ca, sa, cb, sb = np.cos(ab[:, 0]), np.sin(ab[:, 0]), np.cos(ab[:, 1]), np.sin(ab[:, 1])
    n = len(keys)
    # velocity_direction_from_wind_angles, vectorised over the pair's frames (filled in place:
    # np.column_stack's checks cost more than the arithmetic at 46 frames)
    d = np.empty((n, 3))
    d[:, 0], d[:, 1], d[:, 2] = ca * cb, sb, sa * cb
    Hd = None
    if H is not None:
        Hd = np.zeros((n, 3, 2))  # d d / d (alpha, beta) per frame
        Hd[:, 0, 0], Hd[:, 2, 0] = -sa * cb, ca * cb
        Hd[:, 0, 1], Hd[:, 1, 1], Hd[:, 2, 1] = -ca * sb, cb, -sa * sb
    e, J = _predicted_chord(chord, d, Hd)
    if H is not None:
        for m in range(n):
            H[m] = J[m]  # GTSAM copies it into a column-major matrix
    return e


def chord_factor(chord):
    """Factor over ``A(i) .. A(j)``: the chord the angles predict, in the measured chord's
    tangent basis (2,), with the measured covariance."""
    keys = [A(m) for m in range(chord.i, chord.j + 1)]
    return gtsam.CustomFactor(gtsam.noiseModel.Gaussian.Covariance(chord.cov), keys,
                              partial(_chord_error, chord, keys))


def unit3_bases(p):
    """GTSAM's ``Unit3.basis()`` of many unit vectors ``p`` (n, 3) at once, shape (n, 3, 2): the
    first column ``p x axis`` normalised (``axis`` the unit axis of ``p``'s smallest
    magnitude, ties to the earlier), the second ``p`` cross the first. The tangent a ``Unit3``
    key retracts along: ``d point3 / d tangent``."""
    a = np.abs(p)
    x = (a[:, 0] <= a[:, 1]) & (a[:, 0] <= a[:, 2])
    y = ~x & (a[:, 1] <= a[:, 2])
    axis = np.zeros_like(p)
    axis[x, 0], axis[y, 1], axis[~x & ~y, 2] = 1.0, 1.0, 1.0
    b1 = np.cross(p, axis)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    return np.stack([b1, np.cross(p, b1)], axis=2)


def directions_chord(chord, values, keys, R_body_paper, jacobians=True):
    """The chord stage one's directions ``keys`` (``Unit3``, paper camera axes) predict, in the
    measured chord's tangent basis (2,), and its Jacobians with respect to each key's tangent
    (len(keys), 2, 2), None without ``jacobians``. One read per key and the tangent bases in
    numpy: a pair spans 46 keys, and GTSAM's ``point3(H)`` per key cost most of the factor."""
    t = np.array([values.atUnit3(key).point3() for key in keys])
    return _predicted_chord(chord, t @ R_body_paper.T,
                            np.matmul(R_body_paper, unit3_bases(t)) if jacobians else None)


def _direction_chord_error(chord, keys, R_body_paper, this, values, H):
    e, J = directions_chord(chord, values, keys, R_body_paper, H is not None)
    if H is not None:
        for m in range(len(keys)):
            H[m] = J[m]
    return e


def direction_chord_factor(chord, R_body_paper):
    """Factor over stage one's directions ``T(i) .. T(j)`` (``Unit3``, paper camera axes): the
    chord they predict (as :func:`chord_factor` from the angles), in the measured chord's
    tangent basis (2,), with the measured covariance. A chord sees the parallax of a second or
    more, which a frame's flow lacks; without it the directions wander by a degree over a
    second, and the rates with them (docs/tuning.md#chord-directions-in-stage-one-session-11)."""
    keys = [T(m) for m in range(chord.i, chord.j + 1)]
    return gtsam.CustomFactor(gtsam.noiseModel.Gaussian.Covariance(chord.cov), keys,
                              partial(_direction_chord_error, chord, keys,
                                      np.asarray(R_body_paper, dtype=float)))


#: A chord's measured direction is unexplained by stage one's directions when its chi^2 (2 dof)
#: exceeds this (the 0.999 quantile).
UNEXPLAINED_DIRECTION_CHI2 = 13.82


def unexplained_directions(chords, directions, R_body_paper):
    """Chords whose measured direction stage one's directions miss (chi^2 above
    :data:`UNEXPLAINED_DIRECTION_CHI2`): pairs where the chords' directions will move them.

    Parameters
    ----------
    chords : iterable of Chord
    directions : sequence of (3,) arrays or None
        Stage one's unit translation direction per frame, paper camera axes (None: no features).
    R_body_paper : array, shape (3, 3)

    Returns
    -------
    list of Chord
    """
    Rb = np.asarray(R_body_paper, dtype=float)
    out = []
    for c in chords:
        ts = directions[c.i:c.j + 1]
        if any(t is None for t in ts):
            continue
        e, _ = _predicted_chord(c, np.asarray(ts, dtype=float) @ Rb.T)
        if e @ np.linalg.solve(c.cov, e) > UNEXPLAINED_DIRECTION_CHI2:
            out.append(c)
    return out
