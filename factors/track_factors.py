"""Long-baseline factors: attitude and path kinematics, and the coplanarity of a track's rays.

Groundwork for the track-level estimator (the issue "Wind angles over the whole flight"): a
feature's bearings at two frames ``i`` and ``j`` and the chord of the flight path between them
lie in one plane (the epipolar constraint), free of the point's depth. Over a long baseline the
chord is well determined even where a frame's instantaneous parallax is below the noise, and
the chord ties to the per-frame velocity directions (alpha, beta) through the path kinematics.

Keys and frames (world: any inertial frame, fixed by a prior on the first attitude):

* attitude ``Rot3``, world from body; rates ``Vector3``, body axes, rad/s;
* position ``Point3``, world, m (up to the scale the speed sets);
* translation direction ``Unit3``, the paper's camera axes (as stage one's ``T(k)``);
* speed ``Vector1``, m/s.

Rotations are perturbed on the right (``R Exp(d)``), as GTSAM's ``Rot3``.
"""
from functools import partial

import gtsam
import numpy as np

from .gtsam_factors import _frame_error


def cross_rows(a, b):
    """Row-wise ``a x b`` of arrays (N, 3) or (3,) broadcast against (N, 3); ``np.cross``
    without its per-call axis handling, which dominates at these sizes."""
    a, b = np.asarray(a), np.asarray(b)
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


_I3 = np.eye(3)


def skew(v):
    """``[v]x``, shape (3, 3): ``skew(v) @ x == cross(v, x)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotation_increment(omega_a, omega_b, dt):
    """Body rotation vector over a step whose rates change linearly from ``omega_a`` to ``omega_b``.

    ``theta = dt/2 (w_a + w_b) + dt^2/12 w_a x w_b``: the Magnus expansion of ``R' = R [w]x``
    to third order (exact to ``O(dt^5)`` for linear rates; the trapezoid alone leaves the
    ``dt^3`` commutator term).

    Parameters
    ----------
    omega_a, omega_b : array, shape (3,)
        Body rates at the step's ends, rad/s.
    dt : float
        Step, s.

    Returns
    -------
    theta : array, shape (3,)
        ``Log(R_a^T R_b)``, rad.
    J_a, J_b : array, shape (3, 3)
        ``d theta / d omega_a``, ``d theta / d omega_b``, s.
    """
    wa, wb = np.asarray(omega_a, float), np.asarray(omega_b, float)
    c = dt * dt / 12.0
    # the cross product and skew matrices written out: np.cross's axis handling dominates a
    # call this small, and the kinematics factor calls this every linearisation of every step
    cross = np.array([wa[1] * wb[2] - wa[2] * wb[1], wa[2] * wb[0] - wa[0] * wb[2],
                      wa[0] * wb[1] - wa[1] * wb[0]])
    theta = 0.5 * dt * (wa + wb) + c * cross
    half = 0.5 * dt * _I3
    J_a = half - c * skew(wb)
    J_b = half + c * skew(wa)
    return theta, J_a, J_b


def _attitude_error(dt, this, values, H):
    ka, kb, kwa, kwb = this.keys()
    E = values.atRot3(ka).between(values.atRot3(kb))
    H_log = np.zeros((3, 3), order="F")
    phi = gtsam.Rot3.Logmap(E, H_log)
    theta, J_a, J_b = rotation_increment(values.atVector(kwa), values.atVector(kwb), dt)
    if H is not None:
        H[0] = np.asfortranarray(-H_log @ E.matrix().T)
        H[1] = np.asfortranarray(H_log)
        H[2] = np.asfortranarray(-J_a)
        H[3] = np.asfortranarray(-J_b)
    return phi - theta


def attitude_kinematics_factor(key_Ra, key_Rb, key_wa, key_wb, dt, sigma):
    """``Log(R_a^T R_b) - rotation_increment(w_a, w_b, dt)`` (3,), rad, over four keys.

    ``sigma`` (rad): what the rates' own random walk leaves between samples, e.g.
    ``sqrt(rate_psd dt^3 / 12)`` (the integral's error for Brownian rates).
    """
    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(3, float(sigma)),
                              [key_Ra, key_Rb, key_wa, key_wb], partial(_attitude_error, dt))


def skews(v):
    """``[v]x`` of each row of ``v`` (..., 3), shape (..., 3, 3): :func:`skew` of many."""
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return S


#: Largest step rotation (rad) the stacked kinematics take in numpy; a larger one (never a
#: step between frames) is computed by GTSAM's ``Logmap``, robust up to pi.
_STACKED_MAX_ANGLE = 3.0


class StackedAttitudeKinematics:
    """Many :func:`attitude_kinematics_factor` s, evaluated together in one numpy pass.

    As :class:`vgraph.factors.gtsam_factors.StackedRatesFoe` does for the flow factors: each
    step is an ordinary ``CustomFactor`` over its four keys with the same error and Jacobians
    as :func:`attitude_kinematics_factor`, whose callback reads a cache that the first callback
    at new values fills for every step at once (``Logmap`` and its derivative, the rotation
    increment). A step whose keys a ``Values`` lacks is computed alone. For batch solves.
    """

    def __init__(self):
        self._steps = []  # (keys, dt)
        self._sigmas = []  # each step's noise sigma, rad
        self._state = None  # per step: the bytes of the values its cached rows are at
        self._rows = None

    def factor(self, key_Ra, key_Rb, key_wa, key_wb, dt, sigma):
        """One step's factor (arguments as :func:`attitude_kinematics_factor`)."""
        index = len(self._steps)
        self._steps.append(((key_Ra, key_Rb, key_wa, key_wb), float(dt)))
        self._sigmas.append(float(sigma))
        self._state = self._rows = None
        return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(3, float(sigma)),
                                  [key_Ra, key_Rb, key_wa, key_wb], partial(self._error, index))

    @staticmethod
    def _read(values, keys):
        ka, kb, kwa, kwb = keys
        return (values.atRot3(ka).matrix(), values.atRot3(kb).matrix(), values.atVector(kwa),
                values.atVector(kwb))

    def _error(self, index, this, values, H):
        keys, dt = self._steps[index]
        state = b"".join(x.tobytes() for x in self._read(values, keys))
        if self._state is None or self._state[index] != state:
            if not self._compute_all(values):
                return _attitude_error(dt, this, values, H)
        e, J = self._rows
        if H is not None:
            for i in range(4):
                H[i] = J[i][index]  # GTSAM copies each into a column-major matrix
        return e[index].copy()

    def cost(self, values):
        """The steps' factors' summed error at ``values``, as ``graph.error`` sums it (to
        rounding), their rows cached for a linearisation at ``values``; None where
        :meth:`_compute_all` cannot run."""
        if not self._steps:
            return 0.0
        if not self._compute_all(values):
            return None
        e = self._rows[0] / np.array(self._sigmas)[:, None]
        return 0.5 * float(np.sum(e * e))

    def _compute_all(self, values):
        """Every step's error and Jacobians at ``values`` into the cache; False if a key is
        missing or a step turns by more than :data:`_STACKED_MAX_ANGLE`."""
        try:
            read = [self._read(values, keys) for keys, _ in self._steps]
        except RuntimeError:  # a key not in these values (a solver holding a subset)
            return False
        Ra, Rb, wa, wb = (np.array([r[i] for r in read]) for i in range(4))
        dt = np.array([d for _, d in self._steps])[:, None]
        E = np.einsum("kji,kjl->kil", Ra, Rb)  # Ra^T Rb
        # Logmap: angle from the trace, axis from the skew part (no step is near pi)
        v = np.stack([E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0],
                      E[:, 1, 0] - E[:, 0, 1]], axis=1)
        cos = np.clip(0.5 * (np.einsum("kii->k", E) - 1.0), -1.0, 1.0)
        angle = np.arccos(cos)
        if np.any(angle > _STACKED_MAX_ANGLE):
            return False
        small = angle < 1e-4
        sin = np.sin(angle)
        half_over_sinc = np.where(small, 0.5 + angle ** 2 / 12.0,
                                  0.5 * angle / np.where(small, 1.0, sin))
        phi = half_over_sinc[:, None] * v
        # its derivative, the inverse right Jacobian: I + [phi]/2 + c [phi]^2
        th2 = np.where(small, 1.0, angle ** 2)
        c = np.where(small, 1.0 / 12.0 + angle ** 2 / 720.0,
                     1.0 / th2 - (1.0 + cos) / (2.0 * np.where(small, 1.0, angle * sin)))
        S = skews(phi)
        H_log = np.eye(3) + 0.5 * S + c[:, None, None] * (S @ S)
        # rotation_increment of every step
        q = dt * dt / 12.0
        theta = 0.5 * dt * (wa + wb) + q * cross_rows(wa, wb)
        half = 0.5 * dt[:, :, None] * np.eye(3)
        J_a = half - q[:, :, None] * skews(wb)
        J_b = half + q[:, :, None] * skews(wa)
        J = (-H_log @ np.transpose(E, (0, 2, 1)), H_log, -J_a, -J_b)
        self._rows = (phi - theta, J)
        self._state = [b"".join(x.tobytes() for x in r) for r in read]
        return True


def _position_error(dt, R_body_paper, this, values, H):
    kpa, kpb, kRa, kRb, kta, ktb, ksa, ksb = this.keys()
    RA, RB = values.atRot3(kRa).matrix(), values.atRot3(kRb).matrix()
    Hda, Hdb = np.zeros((3, 2), order="F"), np.zeros((3, 2), order="F")
    va = R_body_paper @ values.atUnit3(kta).point3(Hda)
    vb = R_body_paper @ values.atUnit3(ktb).point3(Hdb)
    sa, sb = float(values.atVector(ksa)[0]), float(values.atVector(ksb)[0])
    wa, wb = RA @ va, RB @ vb  # world velocity directions
    e = values.atPoint3(kpb) - values.atPoint3(kpa) - 0.5 * dt * (sa * wa + sb * wb)
    if H is not None:
        H[0] = np.asfortranarray(-np.eye(3))
        H[1] = np.asfortranarray(np.eye(3))
        H[2] = np.asfortranarray(0.5 * dt * sa * RA @ skew(va))
        H[3] = np.asfortranarray(0.5 * dt * sb * RB @ skew(vb))
        H[4] = np.asfortranarray(-0.5 * dt * sa * RA @ R_body_paper @ Hda)
        H[5] = np.asfortranarray(-0.5 * dt * sb * RB @ R_body_paper @ Hdb)
        H[6] = np.asfortranarray((-0.5 * dt * wa).reshape(3, 1))
        H[7] = np.asfortranarray((-0.5 * dt * wb).reshape(3, 1))
    return e


def position_kinematics_factor(key_pa, key_pb, key_Ra, key_Rb, key_ta, key_tb, key_sa, key_sb,
                               dt, R_body_paper, sigma):
    """Trapezoid path step ``p_b - p_a - dt/2 (s_a R_a R t_a + s_b R_b R t_b)`` (3,), m.

    ``R = R_body_paper``; ``t`` the translation directions (paper camera axes), ``s`` the speeds
    (m/s). ``sigma`` (m): the trapezoid's error for the path's curvature, e.g.
    ``sqrt(q dt^3 / 12)`` with ``q`` the world acceleration's spectral density.
    """
    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(3, float(sigma)),
                              [key_pa, key_pb, key_Ra, key_Rb, key_ta, key_tb, key_sa, key_sb],
                              partial(_position_error, dt, np.asarray(R_body_paper, float)))


def _coplanarity_geometry(R_i, p_i, R_j, p_j, u_i, u_j):
    """World rays ``b_i, b_j``, chord ``c``, unit plane normal ``n_hat`` and ``|n|`` of
    ``n = c x b_i``, and the residual ``e = b_j . n_hat`` (see :func:`coplanarity_residual`)."""
    b_i, b_j = u_i @ R_i.T, u_j @ R_j.T
    c = p_j - p_i
    n = cross_rows(c, b_i)
    n_len = np.maximum(np.linalg.norm(n, axis=1), 1e-300)
    n_hat = n / n_len[:, None]
    return b_i, b_j, c, n_hat, n_len, np.einsum("ij,ij->i", b_j, n_hat)


def coplanarity_residual(R_i, p_i, R_j, p_j, u_i, u_j, want_jacobians=False):
    """Out-of-plane component of each track's second ray (the epipolar constraint, normalised).

    ``e = b_j . n / |n|`` with ``n = (p_j - p_i) x b_i`` and world bearings ``b = R u``: the sine
    of the angle between ray ``j`` and the plane of the chord and ray ``i``. Zero for a static
    point; independent of its depth and of the chord's length.

    Parameters
    ----------
    R_i, R_j : array, shape (3, 3)
        Attitudes (world from body) at frames ``i`` and ``j``.
    p_i, p_j : array, shape (3,)
        Positions, world.
    u_i, u_j : array, shape (N, 3)
        Unit bearings of the N tracks, body axes, at frames ``i`` and ``j``.
    want_jacobians : bool

    Returns
    -------
    e : array, shape (N,)
    jacobians : tuple of 4 arrays, shape (N, 3), or None
        With respect to ``R_i`` (right perturbation), ``p_i``, ``R_j``, ``p_j``.
    """
    b_i, b_j, c, n_hat, n_len, e = _coplanarity_geometry(R_i, p_i, R_j, p_j, u_i, u_j)
    if not want_jacobians:
        return e, None
    g = (b_j - e[:, None] * n_hat) / n_len[:, None]  # d e / d n
    de_dc = cross_rows(b_i, g)
    de_dbi = cross_rows(g, c)
    # x^T d(R u)/d(delta) = x^T (-R [u]x) = (u x R^T x)^T
    J_Ri = cross_rows(u_i, de_dbi @ R_i)
    J_Rj = cross_rows(u_j, n_hat @ R_j)
    return e, (J_Ri, -de_dc, J_Rj, de_dc)


def coplanarity_sigma(R_i, p_i, R_j, p_j, u_i, u_j, sigma_bearing):
    """Standard deviation of each :func:`coplanarity_residual` for isotropic bearing noise.

    ``sigma_bearing`` (rad, e.g. pixel noise / focal length) on each ray, perpendicular to it;
    first order in both rays. Shape (N,).
    """
    b_i, b_j, c, n_hat, n_len, e = _coplanarity_geometry(R_i, p_i, R_j, p_j, u_i, u_j)
    d_i = cross_rows((b_j - e[:, None] * n_hat) / n_len[:, None], c)
    d_i -= np.einsum("ij,ij->i", d_i, b_i)[:, None] * b_i
    d_j = n_hat - np.einsum("ij,ij->i", n_hat, b_j)[:, None] * b_j
    return sigma_bearing * np.sqrt(np.einsum("ij,ij->i", d_i, d_i)
                                   + np.einsum("ij,ij->i", d_j, d_j))


def _coplanarity_rows(u_i, u_j, values, keys, want_h):
    return coplanarity_residual(values.atRot3(keys[0]).matrix(), values.atPoint3(keys[1]),
                                values.atRot3(keys[2]).matrix(), values.atPoint3(keys[3]),
                                u_i, u_j, want_h)


def coplanarity_frame_factor(key_Ri, key_pi, key_Rj, key_pj, u_i, u_j, sigma, kernel=None,
                             k=1.345):
    """All tracks seen at frames ``i`` and ``j`` in one factor, robust kernel per track.

    Parameters as :func:`coplanarity_residual`; ``sigma`` float or shape (N,) (e.g. from
    :func:`coplanarity_sigma`); ``kernel``, ``k`` as
    :func:`vgraph.factors.gtsam_factors.rates_foe_frame_factor`, which it linearises like.
    """
    u_i, u_j = np.asarray(u_i, float), np.asarray(u_j, float)
    if u_i.shape != u_j.shape or u_i.ndim != 2 or u_i.shape[1] != 3:
        raise ValueError(f"u_i and u_j must both have shape (N, 3), got {u_i.shape}, {u_j.shape}")
    sig = np.broadcast_to(np.asarray(sigma, dtype=float), (len(u_i),)).copy()
    if not np.all(np.isfinite(sig) & (sig > 0)):
        raise ValueError("sigma must be positive and finite")
    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(len(u_i) + 1),
                              [key_Ri, key_pi, key_Rj, key_pj],
                              partial(_frame_error, partial(_coplanarity_rows, u_i, u_j), sig,
                                      kernel, float(k)))
