"""GTSAM factors of the FOE constraint (Eq. 38) and its parallax step (Eqs. 29-30).

Two factor families, each in two layouts:

* **Rates and FOE** (stage one, Eq. 38): a feature's collinearity residual over the frame's body
  rates (``Vector3`` key, body axes, rad/s) and translation direction (``Unit3`` key, the paper's
  camera axes). The factor rotates the rates into camera axes with ``R_body_paper``. The direction
  lives on the sphere, so a FOE far outside the image or at infinity (``t3 -> 0``: a camera tilted
  away from the flight path, large sideslip) is an ordinary value, not a singularity.
* **Wind-axis angles** (stage two): the same constraint with the rates held at stage one's
  estimate, over a ``Vector2`` key ``(alpha, beta)``, body angles, rad, with
  ``t_cam = R_body_paper.T @ direction(alpha, beta)``.

Layouts: ``*_factor`` builds one ``gtsam.CustomFactor`` per feature (1-D residual, any noise model,
e.g. a robust one); ``*_frame_factor`` builds one ``CustomFactor`` for all of a frame's features,
evaluated in numpy, with the robust kernel applied per feature inside it the way GTSAM's
``noiseModel.Robust`` does it when it linearises (residual and Jacobian rows scaled by
``sqrt(weight)``), so both layouts linearise to the same system. The per-frame layout makes one
Python callback per frame instead of one per feature.

Residuals (see :mod:`vgraph.factors.foe_residual`): whitened, the translational flow's component
perpendicular to the ray from the FOE, 1/s, whose noise is the flow noise itself; raw, Eq. 38 in
homogeneous form, whose noise grows with the feature's distance from the FOE.
"""
from functools import partial

import gtsam
import numpy as np

from .foe_residual import foe_residual
from .frames import velocity_direction_from_wind_angles

#: Robust kernels understood by :func:`robust_weights`, :func:`robust_loss` and
#: :func:`noise_model`.
ROBUST_KERNELS = ("huber", "cauchy")


def _check_rotation(R_body_paper):
    R = np.asarray(R_body_paper, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f"R_body_paper must have shape (3, 3), got {R.shape}")
    return R


def _feature_arrays(mu, nu, mu_dot, nu_dot):
    arrays = [np.atleast_1d(np.asarray(a, dtype=float)) for a in (mu, nu, mu_dot, nu_dot)]
    n = arrays[0].shape
    if any(a.shape != n or a.ndim != 1 for a in arrays):
        raise ValueError("mu, nu, mu_dot, nu_dot must be 1-D arrays of one length")
    return arrays


def robust_weights(r, kernel, k):
    """IRLS weights of whitened residuals, as GTSAM's ``mEstimator`` kernels give them.

    Parameters
    ----------
    r : array, shape (N,)
        Whitened residuals (residual / sigma), dimensionless.
    kernel : {"huber", "cauchy"} or None
        None gives unit weights.
    k : float
        Kernel threshold, in sigmas.

    Returns
    -------
    w : array, shape (N,)
        Huber: ``1`` for ``|r| <= k`` else ``k/|r|``; Cauchy: ``1 / (1 + (r/k)^2)``.
    """
    r = np.abs(np.asarray(r, dtype=float))
    if kernel is None:
        return np.ones_like(r)
    if kernel == "huber":
        return np.where(r <= k, 1.0, k / np.maximum(r, 1e-300))
    if kernel == "cauchy":
        return 1.0 / (1.0 + (r / k) ** 2)
    raise ValueError(f"unknown robust kernel {kernel!r}; use one of {ROBUST_KERNELS} or None")


def noise_model(sigma, kernel=None, k=1.345):
    """One-dimensional isotropic noise model, optionally robust.

    Parameters
    ----------
    sigma : float
        Standard deviation of the residual, in the residual's units.
    kernel : {"huber", "cauchy"} or None
    k : float
        Kernel threshold, in sigmas.
    """
    if not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be positive and finite, got {sigma!r}")
    base = gtsam.noiseModel.Isotropic.Sigma(1, float(sigma))
    if kernel is None:
        return base
    if kernel == "huber":
        m = gtsam.noiseModel.mEstimator.Huber.Create(float(k))
    elif kernel == "cauchy":
        m = gtsam.noiseModel.mEstimator.Cauchy.Create(float(k))
    else:
        raise ValueError(f"unknown robust kernel {kernel!r}; use one of {ROBUST_KERNELS} or None")
    return gtsam.noiseModel.Robust.Create(m, base)


# --------------------------------------------------------------------------- stage one: rates, FOE

def _rates_foe_residual(meas, R_body_paper, whiten, omega_body, unit, want_h):
    """Residuals and Jacobians of features ``meas = (mu, nu, mu_dot, nu_dot)``; Unit3 tangent."""
    Hd = np.zeros((3, 2), order="F") if want_h else None
    t = unit.point3(Hd) if want_h else unit.point3()
    omega_cam = R_body_paper.T @ omega_body
    H = [None, None] if want_h else None
    e = foe_residual(*meas, omega_cam, t, H=H, whiten=whiten)
    if not want_h:
        return e, None, None
    return e, H[0] @ R_body_paper.T, H[1] @ Hd


def _stencil_rates(values, keys, coefficients):
    """``sum_i c_i omega_i`` of the rate keys ``keys`` (``coefficients`` None: the one key's)."""
    if coefficients is None:
        return values.atVector(keys[0])
    return sum(c * values.atVector(key) for c, key in zip(coefficients, keys))


def _rate_keys(key_rates, rate_coefficients):
    """``(rate keys (list), coefficients (array) or None)``, checked."""
    if rate_coefficients is None:
        return [int(key_rates)], None
    keys = [int(k) for k in key_rates]
    c = np.asarray(rate_coefficients, dtype=float)
    if c.shape != (len(keys),) or not np.all(np.isfinite(c)) or len(set(keys)) != len(keys):
        raise ValueError("rate_coefficients need one finite coefficient per distinct rate key")
    return keys, c


def _rates_foe_error(meas, R_body_paper, whiten, coefficients, this, values, H):
    keys = this.keys()
    omega = _stencil_rates(values, keys, coefficients)
    unit = values.atUnit3(keys[-1])
    e, J_w, J_t = _rates_foe_residual(meas, R_body_paper, whiten, omega, unit, H is not None)
    if H is not None:
        J_w = J_w.reshape(1, 3)
        if coefficients is None:
            H[0] = np.asfortranarray(J_w)
        else:
            for i, c in enumerate(coefficients):
                H[i] = np.asfortranarray(c * J_w)
        H[len(keys) - 1] = np.asfortranarray(J_t.reshape(1, 2))
    return e.reshape(1)


def rates_foe_factor(key_rates, key_direction, mu, nu, mu_dot, nu_dot, R_body_paper, noise,
                     whiten=True, rate_coefficients=None):
    """One feature's Eq. 38 factor over body rates and translation direction.

    Parameters
    ----------
    key_rates : int or sequence of int
        ``Vector3`` key: body rates (p, q, r), body axes, rad/s; with ``rate_coefficients``, the
        rate keys of the frames the flow's difference spans.
    key_direction : int
        ``Unit3`` key: translation direction, the paper's camera axes.
    mu, nu, mu_dot, nu_dot : float
        The feature's position and measured flow (1/s), paper image axes.
    R_body_paper : array, shape (3, 3)
        Paper camera axes in body axes.
    noise : gtsam.noiseModel.Base
        One-dimensional noise model (see :func:`noise_model`).
    whiten : bool
        Whitened residual (1/s) or raw Eq. 38.
    rate_coefficients : array, shape (M,), optional
        The residual is evaluated at the rates ``sum_i c_i omega(key_rates[i])``, what the
        flow's difference measures (:func:`vgraph.factors.stencils.stencil_rate_coefficients`);
        its Jacobian on each rate key ``c_i dE/domega``. None: at ``key_rates`` alone.

    Returns
    -------
    gtsam.CustomFactor
        Over the rate key(s), then ``key_direction``.
    """
    meas = tuple(np.array([float(x)]) for x in (mu, nu, mu_dot, nu_dot))
    R = _check_rotation(R_body_paper)
    keys, c = _rate_keys(key_rates, rate_coefficients)
    return gtsam.CustomFactor(noise, keys + [key_direction],
                              partial(_rates_foe_error, meas, R, bool(whiten), c))


def robust_loss(r, kernel, k):
    """Loss of whitened residuals, as GTSAM's ``mEstimator`` kernels define it.

    Parameters as :func:`robust_weights`. Returns ``rho``, shape (N,): ``r^2 / 2`` without a
    kernel; Huber ``r^2/2`` for ``|r| <= k`` else ``k |r| - k^2/2``; Cauchy
    ``k^2/2 log(1 + (r/k)^2)``.
    """
    r = np.abs(np.asarray(r, dtype=float))
    if kernel is None:
        return 0.5 * r * r
    if kernel == "huber":
        return np.where(r <= k, 0.5 * r * r, k * r - 0.5 * k * k)
    if kernel == "cauchy":
        return 0.5 * k * k * np.log1p((r / k) ** 2)
    raise ValueError(f"unknown robust kernel {kernel!r}; use one of {ROBUST_KERNELS} or None")


def _frame_error(residual_fn, sigma, kernel, k, this, values, H):
    """Rows ``sqrt(w_i) r_i`` (Jacobian rows ``sqrt(w_i) dr_i``), as ``noiseModel.Robust``
    linearises, plus one constant row (zero Jacobian) that makes the factor's error the kernels'
    total loss ``sum rho(r_i)``: Levenberg-Marquardt then judges steps by the same cost as with
    per-feature robust factors and converges to the same point."""
    want_h = H is not None
    e, jacobians = residual_fn(values, this.keys(), want_h)
    rows, jacobians = robust_rows(e, jacobians if want_h else None, sigma, kernel, k)
    if want_h:
        for i, J in enumerate(jacobians):  # one per key
            H[i] = np.asfortranarray(J)
    return rows


def robust_rows(e, jacobians, sigma, kernel, k):
    """The rows of :func:`_frame_error`: ``sqrt(w_i) e_i / sigma_i`` and the constant loss row.

    Parameters
    ----------
    e : array, shape (N,)
        Residuals, in the units of ``sigma``.
    jacobians : sequence of arrays, shape (N, d_j), or None
        ``d e / d x_j`` per key.
    sigma : float or array, shape (N,)
    kernel, k
        As :func:`robust_weights`.

    Returns
    -------
    rows : array, shape (N + 1,)
        Half their squared norm is the kernels' total loss ``sum rho(e_i / sigma_i)``.
    jacobians : list of arrays, shape (N + 1, d_j), or None
        The rows' Jacobians as ``noiseModel.Robust`` linearises (the loss row's is zero).
    """
    r = e / sigma
    w = robust_weights(r, kernel, k)
    s = np.sqrt(w) / sigma
    excess = np.sum(2.0 * robust_loss(r, kernel, k) - w * r * r)
    rows = np.concatenate([e * s, [np.sqrt(max(excess, 0.0))]])
    if jacobians is None:
        return rows, None
    return rows, [np.vstack([J * s[:, None], np.zeros((1, J.shape[1]))]) for J in jacobians]


def _frame_factor(keys, residual_fn, arrays, R_body_paper, whiten, sigma, kernel, k):
    """A per-frame ``CustomFactor`` over ``keys``: checks the features ``arrays``, the sigmas
    (float or shape (N,)), the kernel and the rotation, then wraps ``residual_fn(meas, R,
    whiten, values, keys, want_h)`` in :func:`_frame_error`."""
    meas = tuple(_feature_arrays(*arrays))
    n = meas[0].size
    sig = np.broadcast_to(np.asarray(sigma, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(sig) & (sig > 0)):
        raise ValueError("sigma must be positive and finite")
    robust_weights(np.zeros(1), kernel, k)  # validates the kernel name early
    R = _check_rotation(R_body_paper)
    fn = partial(residual_fn, meas, R, bool(whiten))
    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(n + 1), list(keys),
                              partial(_frame_error, fn, sig, kernel, float(k)))


def _rates_foe_frame_residual(meas, R_body_paper, whiten, values, keys, want_h,
                              coefficients=None):
    omega = _stencil_rates(values, keys, coefficients)
    unit = values.atUnit3(keys[-1])
    e, J_w, J_t = _rates_foe_residual(meas, R_body_paper, whiten, omega, unit, want_h)
    if coefficients is None or not want_h:
        return e, (J_w, J_t)
    return e, tuple(c * J_w for c in coefficients) + (J_t,)


def rates_foe_frame_factor(key_rates, key_direction, mu, nu, mu_dot, nu_dot, R_body_paper, sigma,
                           kernel=None, k=1.345, whiten=True, rate_coefficients=None):
    """All of a frame's Eq. 38 residuals in one factor, robust kernel applied per feature.

    Parameters
    ----------
    key_rates, key_direction : int (key_rates: or sequence of int)
        As :func:`rates_foe_factor`.
    mu, nu, mu_dot, nu_dot : array, shape (N,)
        Feature positions and measured flow (1/s), paper image axes.
    R_body_paper : array, shape (3, 3)
    sigma : float or array, shape (N,)
        Standard deviation of each residual.
    kernel : {"huber", "cauchy"} or None
    k : float
        Kernel threshold, in sigmas.
    whiten : bool
    rate_coefficients : array, shape (M,), optional
        As :func:`rates_foe_factor`.

    Returns
    -------
    gtsam.CustomFactor
        (N+1)-dimensional residual with a unit noise model: ``sqrt(w_i) * e_i / sigma_i`` and a
        constant row; it linearises exactly as N per-feature factors with
        ``Robust(kernel, Isotropic(sigma_i))`` and its error is theirs, ``sum rho(e_i/sigma_i)``.
    """
    keys, c = _rate_keys(key_rates, rate_coefficients)
    return _frame_factor(keys + [key_direction],
                         partial(_rates_foe_frame_residual, coefficients=c),
                         (mu, nu, mu_dot, nu_dot), R_body_paper, whiten, sigma, kernel, k)


# --------------------------------------------------------------------------- stage two: wind angles

def _wind_residual(meas, R_body_paper, whiten, angles, want_h):
    """``meas = (mu, nu, mu_T, nu_T)``: translational flow, rates already removed.

    Returns the residuals and, if ``want_h`` (else None), their Jacobians with respect to
    ``(alpha, beta)``, shape (N, 2), and to the removed rates in paper camera axes, (N, 3)."""
    Hd = [None] if want_h else None
    d_body = velocity_direction_from_wind_angles(angles[0], angles[1], H=Hd)
    t = R_body_paper.T @ d_body
    H = [None, None] if want_h else None
    e = foe_residual(*meas, np.zeros(3), t, H=H, whiten=whiten)
    if not want_h:
        return e, None, None
    return e, H[1] @ (R_body_paper.T @ Hd[0]), H[0]


def _wind_error(meas, R_body_paper, whiten, this, values, H):
    angles = values.atVector(this.keys()[0])
    e, J, _ = _wind_residual(meas, R_body_paper, whiten, angles, H is not None)
    if H is not None:
        H[0] = np.asfortranarray(J.reshape(1, 2))
    return e.reshape(1)


def wind_angle_factor(key_angles, mu, nu, mu_T, nu_T, R_body_paper, noise, whiten=True):
    """One feature's flow-line factor over the wind-axis angles (the parallax step, Eqs. 29-30).

    Parameters
    ----------
    key_angles : int
        ``Vector2`` key: (alpha, beta), body angles, rad.
    mu, nu : float
        Feature position, paper image axes.
    mu_T, nu_T : float
        Its translational flow (measured flow minus the rotational flow of the estimated rates),
        1/s.
    R_body_paper : array, shape (3, 3)
    noise : gtsam.noiseModel.Base
        One-dimensional noise model. Whitened, the residual is the distance from the FOE to the
        feature's flow line times its parallax ``|flow_T| / |feature - FOE|``: with the flow
        noise as sigma, features weigh by parallax squared, the likelihood's own weighting.
    whiten : bool

    Returns
    -------
    gtsam.CustomFactor
    """
    meas = tuple(np.array([float(x)]) for x in (mu, nu, mu_T, nu_T))
    R = _check_rotation(R_body_paper)
    return gtsam.CustomFactor(noise, [key_angles], partial(_wind_error, meas, R, bool(whiten)))


def _wind_frame_residual(meas, R_body_paper, whiten, values, keys, want_h):
    e, J, _ = _wind_residual(meas, R_body_paper, whiten, values.atVector(keys[0]), want_h)
    return e, (J,)


def wind_angle_frame_factor(key_angles, mu, nu, mu_T, nu_T, R_body_paper, sigma, kernel=None,
                            k=1.345, whiten=True):
    """All of a frame's flow-line residuals over (alpha, beta) in one factor.

    Parameters as :func:`wind_angle_factor`, with arrays of shape (N,) and ``sigma`` (float or
    shape (N,)), ``kernel`` and ``k`` as :func:`rates_foe_frame_factor`.
    """
    return _frame_factor([key_angles], _wind_frame_residual, (mu, nu, mu_T, nu_T),
                         R_body_paper, whiten, sigma, kernel, k)


def raw_residual_sigma(mu, nu, t_cam, sigma_flow):
    """One sigma for a frame's raw (homogeneous) Eq. 38 residuals, either factor family.

    A raw residual's noise is ``sigma_flow * |t3| * distance to the FOE``; one noise model per
    frame takes its RMS over the features.

    Parameters
    ----------
    mu, nu : array, shape (N,)
        Feature positions, paper image axes.
    t_cam : array, shape (3,)
        Translation direction at which the distances are taken, paper camera axes.
    sigma_flow : float
        Flow noise per axis, 1/s.

    Returns
    -------
    float
        Sigma of the raw residuals.
    """
    g = np.hypot(mu * t_cam[2] - t_cam[0], nu * t_cam[2] - t_cam[1])
    return sigma_flow * float(np.sqrt(np.mean(g * g)))


def wind_feature_sigmas(mu, nu, mu_T, nu_T, t_cam, sigma_flow, rate_covariance_cam):
    """Standard deviation of each whitened flow-line residual, rate uncertainty included.

    The translational flow of stage two is measured flow minus ``A_i omega_hat``, so its noise
    is ``sigma_flow^2 I + A_i C A_i^T`` (``C``: the covariance of ``omega_hat``); the whitened
    residual ``e_i = n_i . flow_T`` (``n_i`` the unit normal of the ray from the FOE) has
    variance ``sigma_flow^2 + h_i C h_i^T``, ``h_i = d e_i / d omega = -n_i^T A_i``.

    Parameters
    ----------
    mu, nu, mu_T, nu_T : array, shape (N,)
        Feature positions and translational flow (1/s), paper image axes.
    t_cam : array, shape (3,)
        Translation direction at which the normals are taken, paper camera axes.
    sigma_flow : float
        Flow noise per axis, 1/s.
    rate_covariance_cam : array, shape (3, 3)
        Covariance of the removed rates, paper camera axes, rad^2/s^2.

    Returns
    -------
    array, shape (N,)
        Per-feature sigma, 1/s.
    """
    meas = _feature_arrays(mu, nu, mu_T, nu_T)
    C = np.asarray(rate_covariance_cam, dtype=float)
    if C.shape != (3, 3) or not np.all(np.isfinite(C)):
        raise ValueError("rate_covariance_cam must be a finite array of shape (3, 3)")
    if not (np.isfinite(sigma_flow) and sigma_flow > 0):
        raise ValueError(f"sigma_flow must be positive and finite, got {sigma_flow!r}")
    H = [None, None]
    foe_residual(*meas, np.zeros(3), np.asarray(t_cam, dtype=float), H=H, whiten=True)
    h = H[0]  # d e / d omega_cam, shape (N, 3)
    extra = np.einsum("ni,ij,nj->n", h, 0.5 * (C + C.T), h)
    return np.sqrt(sigma_flow ** 2 + np.clip(extra, 0.0, None))


def wind_angle_rate_sensitivity(mu, nu, mu_T, nu_T, R_body_paper, angles, sigma, kernel=None,
                                k=1.345, return_information=False):
    """How a frame's flow-line fit of (alpha, beta) moves with an error in the removed rates.

    An error ``d`` in stage one's body rates shifts every feature's translational flow by
    ``-A_i R^T d`` at once (common to the frame's features, so it does not average out over
    them). At the weighted least-squares optimum of the frame's residuals (IRLS weights of the
    kernel at the current residuals), the angles move by ``G d`` with
    ``G = -(J_a^T W J_a)^-1 J_a^T W J_w``; ``G C G^T`` is then the angles' covariance due to a
    rate covariance ``C``.

    Parameters
    ----------
    mu, nu, mu_T, nu_T : array, shape (N,)
        Feature positions and translational flow (1/s), paper image axes.
    R_body_paper : array, shape (3, 3)
    angles : array, shape (2,)
        (alpha, beta), rad, where the residuals are linearised.
    sigma : float or array, shape (N,)
        Per-feature residual sigma, 1/s.
    kernel : {"huber", "cauchy"} or None
    k : float
    return_information : bool
        Also return the fit's information on the angles, ``J_a^T W J_a``.

    Returns
    -------
    G : array, shape (2, 3)
        ``d(alpha, beta) / d(omega_body)``, s; NaN if the frame does not determine the angles.
    information : array, shape (2, 2)
        1/rad^2; only with ``return_information``.
    """
    meas = tuple(_feature_arrays(mu, nu, mu_T, nu_T))
    R = _check_rotation(R_body_paper)
    angles = np.asarray(angles, dtype=float)
    e, J_a, J_w_cam = _wind_residual(meas, R, True, angles, True)
    J_w = J_w_cam @ R.T  # d e / d omega_body
    sig = np.broadcast_to(np.asarray(sigma, dtype=float), e.shape)
    w = robust_weights(e / sig, kernel, k) / sig ** 2
    info = J_a.T @ (w[:, None] * J_a)
    try:
        G = -np.linalg.solve(info, J_a.T @ (w[:, None] * J_w))
    except np.linalg.LinAlgError:
        G = np.full((2, 3), np.nan)
    return (G, info) if return_information else G


# --------------------------------------------------------------------------- direction smoothness

def _direction_between_error(this, values, H):
    p = values.atUnit3(this.keys()[0])
    q = values.atUnit3(this.keys()[1])
    if H is None:
        return np.asarray(p.errorVector(q)).reshape(2)
    Hp = np.zeros((2, 2), order="F")
    Hq = np.zeros((2, 2), order="F")
    e = np.asarray(p.errorVector(q, Hp, Hq)).reshape(2)
    H[0] = Hp
    H[1] = Hq
    return e


def direction_between_factor(key1, key2, sigma):
    """Random-walk smoothness between two translation directions (``Unit3`` keys).

    Parameters
    ----------
    key1, key2 : int
        ``Unit3`` keys of consecutive frames.
    sigma : float
        Standard deviation of the change, rad (small-angle tangent error).
    """
    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(2, float(sigma)), [key1, key2],
                              _direction_between_error)


# --------------------------------------------------------------------------- many frames at once

class StackedRatesFoe:
    """Many frames' :func:`rates_foe_frame_factor` s, evaluated together in one numpy pass.

    Each frame's factor is an ordinary ``CustomFactor`` over its own keys, with the same
    residual rows, Jacobians and error as :func:`rates_foe_frame_factor` gives it. Its callback
    looks up the frame's rows in a cache: when the frame's values differ from the cached ones,
    the rows of *every* frame are computed again in one vectorised pass over all their
    features from the ``Values`` GTSAM handed it (a batch linearisation hands every factor the
    same ``Values``, so the first callback computes and the other frames' read). Per frame this
    costs a cache lookup instead of some thirty small numpy calls, whose per-call overhead
    dominates at a few hundred features. A frame whose keys a ``Values`` lacks is computed
    alone, as :func:`rates_foe_frame_factor` computes it.

    Meant for a batch solve (every factor linearised at one ``Values``): an incremental solver
    relinearising a few factors at a time would recompute every frame for each.

    Parameters
    ----------
    R_body_paper : array, shape (3, 3)
        Paper camera axes in body axes (the same for every frame).
    kernel : {"huber", "cauchy"} or None
    k : float
        Kernel threshold, in sigmas.
    whiten : bool
    """

    def __init__(self, R_body_paper, kernel=None, k=1.345, whiten=True):
        self.R = _check_rotation(R_body_paper)
        robust_weights(np.zeros(1), kernel, k)  # validates the kernel name early
        self.kernel, self.k, self.whiten = kernel, float(k), bool(whiten)
        self._frames = []  # (rate keys, coefficients or None, key_direction, meas, sigma)
        self._stacked = None  # the features of every frame, concatenated (built on first use)
        self._state = None  # per frame: the bytes of the (omega, t) the cached rows are at
        self._rows = None  # cached residual rows, Jacobians and the loss row, per frame

    def factor(self, key_rates, key_direction, mu, nu, mu_dot, nu_dot, sigma,
               rate_coefficients=None):
        """One frame's factor (arguments as :func:`rates_foe_frame_factor`); a ``CustomFactor``
        over the rate key(s) and ``key_direction``, with an (N+1)-dimensional unit noise
        model."""
        meas = tuple(_feature_arrays(mu, nu, mu_dot, nu_dot))
        n = meas[0].size
        sig = np.broadcast_to(np.asarray(sigma, dtype=float), (n,)).copy()
        if not np.all(np.isfinite(sig) & (sig > 0)):
            raise ValueError("sigma must be positive and finite")
        keys, c = _rate_keys(key_rates, rate_coefficients)
        index = len(self._frames)
        self._frames.append((keys, c, key_direction, meas, sig))
        self._stacked = self._state = self._rows = None
        return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(n + 1), keys + [key_direction],
                                  partial(self._error, index))

    def _build(self):
        self._stacked = stacked_features([f[3] for f in self._frames],
                                         [f[4] for f in self._frames])

    def _error(self, index, this, values, H):
        keys_w, c, key_t = self._frames[index][:3]
        # the frame's values, bytes for bytes (cheaper than comparing arrays)
        state = (b"".join(values.atVector(key).tobytes() for key in keys_w)
                 + values.atUnit3(key_t).point3().tobytes())
        if self._state is None or self._state[index] != state:
            if not self._compute_all(values):
                return self._alone(index, values, H)
        e, J_w, J_t = self._rows
        a = self._stacked["starts"][index]
        b = a + self._stacked["counts"][index] + 1
        if H is not None:
            if c is None:
                H[0] = J_w[a:b]  # GTSAM copies each into a column-major matrix
            else:
                for i, ci in enumerate(c):
                    H[i] = ci * J_w[a:b]
            H[len(keys_w)] = J_t[a:b]
        return e[a:b].copy()

    def _alone(self, index, values, H):
        """Frame ``index`` computed by itself (its keys' values, not the stacked pass)."""
        keys_w, c, key_t, meas, sig = self._frames[index]
        fn = partial(_rates_foe_frame_residual, meas, self.R, self.whiten, coefficients=c)
        return _frame_error(fn, sig, self.kernel, self.k, _Keys(list(keys_w) + [key_t]), values,
                            H)

    def cost(self, values):
        """The frames' factors' summed error at ``values``, as ``graph.error`` sums it (to
        rounding: one sum over every row), their rows and Jacobians cached for the
        linearisation at ``values`` that may follow; None if a key is missing."""
        if not self._frames:
            return 0.0
        if not self._compute_all(values):
            return None
        rows = self._rows[0]
        return 0.5 * float(rows @ rows)

    def _compute_all(self, values):
        """Every frame's rows at ``values`` into the cache; False if a key is missing."""
        if self._stacked is None:
            self._build()
        K = len(self._frames)
        state = np.empty((K, 6))
        basis = np.empty((K, 3, 2))
        raw = []  # per frame, the bytes of its keys' values (the cache's test)
        try:
            for m, (keys_w, c, key_t, _, _) in enumerate(self._frames):
                omegas = [values.atVector(key) for key in keys_w]
                state[m, :3] = omegas[0] if c is None else sum(ci * w for ci, w in zip(c, omegas))
                Hd = np.zeros((3, 2), order="F")
                state[m, 3:] = values.atUnit3(key_t).point3(Hd)
                basis[m] = Hd
                raw.append(b"".join(w.tobytes() for w in omegas) + state[m, 3:].tobytes())
        except RuntimeError:  # a key not in these values (a solver holding a subset)
            return False
        s_ = self._stacked
        # per row, as contiguous arrays (a third faster downstream than gathered columns)
        reps = s_["counts"] + 1
        w_cam = state[:, :3] @ self.R  # R^T omega, paper camera axes
        w = [np.repeat(w_cam[:, i], reps) for i in range(3)]
        t = [np.repeat(state[:, 3 + i], reps) for i in range(3)]
        basis = basis.reshape(K, 6)  # each frame's Unit3 basis, (3, 2) row-major
        B = [np.repeat(basis[:, i], reps) for i in range(6)]
        rows, row_w, row_t = stacked_rows(s_, self.R, self.whiten, self.kernel, self.k, w, t, B,
                                          True)
        self._rows = (rows, row_w, row_t)
        self._state = raw
        return True


def stacked_features(meas, sigma):
    """The per-row constants of :func:`stacked_rows` for frames ``meas`` (each ``(mu, nu,
    mu_dot, nu_dot)``, arrays (N_m,)) with residual sigmas ``sigma`` (each (N_m,)).

    The frames' features are concatenated, each frame's followed by one row for its loss row
    (so that a frame's rows are one slice), with the rotational flow matrix's entries (``mu_R =
    A0 . omega``, ``nu_R = A1 . omega``), each row's frame and the loss rows' places.
    """
    counts = np.array([m[0].size for m in meas])
    pad = np.zeros(1)
    mu, nu, mu_dot, nu_dot = (np.concatenate([x for m in meas for x in (m[i], pad)])
                              for i in range(4))
    sig = np.concatenate([x for sg in sigma for x in (sg, np.ones(1))])
    frame_of = np.repeat(np.arange(len(counts)), counts + 1)
    loss_row = np.cumsum(counts + 1) - 1
    feature = np.ones(len(mu))
    feature[loss_row] = 0.0
    A0 = (mu * nu, -(1.0 + mu * mu), nu)
    A1 = (1.0 + nu * nu, -mu * nu, -mu)
    return dict(mu=mu, nu=nu, mu_dot=mu_dot, nu_dot=nu_dot, sig=sig, A0=A0, A1=A1,
                counts=counts, starts=loss_row - counts, frame_of=frame_of, loss_row=loss_row,
                feature=feature)


def stacked_rows(s_, R, whiten, kernel, k, w, t, B, want_h):
    """:func:`_frame_error`'s rows of Eq. 38 for every row of :func:`stacked_features`.

    ``foe_residual`` written out per component over every row at once: a few dozen
    whole-array operations instead of a few dozen per frame.

    Parameters
    ----------
    s_ : dict
        :func:`stacked_features`.
    R : array, shape (3, 3)
        R_body_paper.
    whiten, kernel, k
        As :func:`rates_foe_frame_factor`.
    w : 3 arrays (M,) or floats
        Each row's rates in paper camera axes (``R^T omega``), rad/s.
    t : 3 arrays (M,) or floats
        Each row's translation direction (paper camera axes).
    B : 6 arrays (M,) or floats
        Each row's ``Unit3`` basis (3, 2), row-major.
    want_h : bool

    Returns
    -------
    rows : array, shape (M,)
    row_w, row_t : arrays, shape (M, 3) and (M, 2), or None
        The rows' Jacobians with respect to the body rates and the ``Unit3`` tangent.
    """
    mu, nu, A0, A1, f = s_["mu"], s_["nu"], s_["A0"], s_["A1"], s_["frame_of"]
    w0, w1, w2 = w
    t0, t1, t2 = t
    a = s_["mu_dot"] - (A0[0] * w0 + A0[1] * w1 + A0[2] * w2)
    b = s_["nu_dot"] - (A1[0] * w0 + A1[1] * w1 + A1[2] * w2)
    g1 = mu * t2 - t0
    g2 = nu * t2 - t1
    e = a * g2 - b * g1
    if whiten:  # as foe_residual(whiten=True)
        inv_s = 1.0 / np.maximum(np.sqrt(g1 * g1 + g2 * g2), 1e-300)
        e = e * inv_s
    # as _frame_error: rows sqrt(w) e / sigma, then each frame's loss row
    r = e / s_["sig"]
    wts = robust_weights(r, kernel, k)
    scale = np.sqrt(wts) / s_["sig"] * s_["feature"]  # zero on the loss rows
    excess = np.bincount(f, weights=(2.0 * robust_loss(r, kernel, k) - wts * r * r)
                         * s_["feature"], minlength=len(s_["counts"]))
    rows = e * scale
    rows[s_["loss_row"]] = np.sqrt(np.maximum(excess, 0.0))
    if not want_h:
        return rows, None, None
    de_dw = [A1[j] * g1 - A0[j] * g2 for j in range(3)]
    de_dt = [b, -a, a * nu - b * mu]
    if whiten:
        ds_dt = (-g1 * inv_s, -g2 * inv_s, (g1 * mu + g2 * nu) * inv_s)
        de_dw = [x * inv_s for x in de_dw]
        de_dt = [(x - e * d) * inv_s for x, d in zip(de_dt, ds_dt)]
    de_dw = [x * scale for x in de_dw]
    # to body axes, written out: a (M, 3) @ (3, 3) product is BLAS-threaded (columns filled
    # in place: np.column_stack's checks cost more than the arithmetic at a few hundred rows)
    row_w = np.empty((len(rows), 3))
    for i in range(3):
        row_w[:, i] = R[i, 0] * de_dw[0] + R[i, 1] * de_dw[1] + R[i, 2] * de_dw[2]
    de_dt = [x * scale for x in de_dt]
    row_t = np.empty((len(rows), 2))
    row_t[:, 0] = de_dt[0] * B[0] + de_dt[1] * B[2] + de_dt[2] * B[4]
    row_t[:, 1] = de_dt[0] * B[1] + de_dt[1] * B[3] + de_dt[2] * B[5]
    return rows, row_w, row_t


class _Keys:
    """Stands in for a factor's ``this`` where only ``keys()`` is asked."""

    def __init__(self, keys):
        self._keys = list(keys)

    def keys(self):
        return self._keys
