"""The paper's per-frame estimators J1, J2 and J3 (Eqs. 25-41): every frame solved on its own.

All three work in the paper's camera axes of the camera (``omega_cam = R_body_paper.T @ omega``,
likewise ``V``) and report body rates and body wind-axis angles. Each is a global search on a
small grid followed by Levenberg-Marquardt with exact Jacobians to tight tolerances.

How each is solved (the minimisers are those of the paper's costs; only the algebra differs):

* **J3** (Eqs. 36-41). ``e3_i`` is bilinear in the rates and the FOE, so ``e = R @ kron(t, w)``
  with ``t = (mu_F, nu_F, 1)``, ``w = (1, -omega)`` and ``R`` (N x 12) built from the data once;
  the cost ``sum e3^2 = kron(t, w)^T S kron(t, w)`` then needs only the 12 x 12 Gram matrix
  ``S = R^T R``, and every later operation costs nothing per feature. For a fixed FOE the best
  rates are a 3 x 3 linear solve: the reduced cost is evaluated on a grid of 83 FOE candidates
  (rings up to 72 deg off the optical axis), the best starts LM over the five unknowns (Gram
  form, then polished on the residuals). Then the parallax step (:func:`vgraph.parallax.fit_foe`)
  on the translational flow of the rates gives the FOE, and alpha, beta; the sign of the
  direction comes from the expansion test (the mirror ``-t`` has the same FOE). The FOE-plane
  parametrisation needs ``t3 > 0`` clear of 0: checked noise-free for cameras pitched down up to
  75 deg; with noise its accuracy falls with tilt (the unwhitened cost weighs features by their
  distance to a far FOE).
* **J2** (Eqs. 32-35). ``e2_i`` is the same bilinear form with ``t = V_cam``; with
  ``V = V_trim * direction(alpha, beta)`` (body axes, so ``u > 0``) it uses the same Gram matrix.
  The cost is ``V_trim^2`` times a function of the direction alone, so the trim speed does not
  move its minimiser (the scale ambiguity of Eqs. 34-35). Alpha, beta come from its ``V``.
* **J1** (Eqs. 25-26). Given rates and velocity, each inverse depth enters its two residuals
  linearly; eliminating it exactly (variable projection) leaves per feature the flow component
  perpendicular to the line from the FOE, i.e. the *whitened* Eq. 38 residual
  (:func:`vgraph.factors.foe_residual.foe_residual` with ``whiten=True``). J1's minimiser over
  ``(omega, V, depths)`` is that of the reduced cost over ``(omega, alpha, beta)``, with the depths
  recovered in closed form; it needs no initial depth guess, and since ``V/d`` only appears as a
  ratio, neither the trim speed nor any average depth changes the rates or direction found (the
  depths scale with the trim speed). Alpha, beta then come from the parallax step, as the paper
  does. The whitened cost has narrow extra valleys (where the FOE crosses a feature), so LM
  starts from J2's (Gram-form) solution and also probes the lowest local minima of a 7.5 deg grid.

Uncertainty (every method, every frame with rates). The flow noise is taken independent per
feature and component, its variance estimated from the frame's own residuals (the whitened
Eq. 38 residual, flow perpendicular to the ray from the FOE, over ``N - 5`` degrees of freedom).
Rates: ``sigma^2 (J^T J)^-1`` of J1's whitened cost; for the unwhitened J2/J3 residuals, whose
noise grows with the distance from the FOE, its sandwich form ``sigma^2 G G^T`` (``G`` the
Gauss-Newton response of the solution to the flow); rotated to body axes. Alpha, beta: J2's
own direction unknowns; J1, J3: the parallax step's direction, which responds to the flow
directly and through the rates (``T = flow - A omega``), carried to alpha, beta with the
Jacobian of ``wind_angles_from_velocity``. That linearisation treats the measured translational
flow as if it were exact in the Jacobian; where it is mostly noise it claims information noise
does not carry (the claimed sigma then shrinks with the number of features even for pure
rotation). So the reported sigma is the larger of it and an information bound with that noise
bias removed (:func:`_wind_sigma_bound`), which is infinite when what is left is not clearly
(``NULL_INFO_Z`` standard deviations) above what noise alone gives. Checked against Monte-Carlo
runs (predicted within a factor 1.5 of the spread; measured 0.75-1.1). J2 and J3 (unwhitened
costs) are also biased by noise; the first-order bias is in ``FrameSolution.bias_wind``
(diagnostic only: it is neither removed nor used for the status).

Statuses (``FrameEstimate.status``): ``ok``; ``too_few_features`` (fewer than 5 usable
features); ``no_trim_speed`` (J1/J2 without a trim speed); ``collinear_features`` (all features
on one image line: the rates are then undetermined); ``no_parallax`` (rates and their sigmas
estimated, but the FOE is not placed: the predicted sigma of alpha or beta exceeds
``max_wind_sigma_rad`` (default :data:`MAX_WIND_SIGMA_RAD`), or the parallax step finds no
parallax above ``min_parallax`` or a direction with body ``u <= 0``; alpha and beta NaN, their
sigmas kept); ``not_converged`` (LM hit its iteration limit: values kept, not to be trusted).
"""
import math
import sys
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from vgraph.factors.foe_residual import foe_residual, translational_flow_estimate
from vgraph.factors.frames import (is_rotation, velocity_direction_from_wind_angles,
                            wind_angles_from_velocity)
from vgraph.factors.flow_model import rotational_flow_matrix

from .feature_selection import select_features
from .flow import FrameFlow
from .least_squares import levenberg_marquardt, levenberg_marquardt_normal, solve_small
from .parallax import fit_foe, foe_sensitivity, symmetric_eig2, tangent_basis
from .results import FrameEstimate, Status

METHODS = ("j1", "j2", "j3")
#: Five unknowns (three rates, two direction parameters): at least five features.
MIN_FEATURES = 5
#: A frame's alpha and beta are reported only if their predicted standard deviations are at most
#: this, rad (else status ``no_parallax``, rates kept). 3.5 deg, by measurement: pure rotation
#: with 0.5 px noise came out at >= 4.2 deg (or inf) for 30-1500 features, while the weakest
#: real-parallax test frames (40 features, depths 30-1500 m, 0.5 px) reach 3.1 deg; on the
#: simulated paper flight the frames kept have a median sigma of 0.35 deg.
MAX_WIND_SIGMA_RAD = float(np.deg2rad(3.5))
#: Direction information is counted only beyond this many standard deviations of what flow
#: noise alone would show (see :func:`_wind_sigma_bound`).
NULL_INFO_Z = 2.0
#: Features closer than this to the FOE (normalised image units, ~6 deg) count less in the
#: information bound (see :func:`_wind_sigma_bound`).
BOUND_FOE_RADIUS = 0.1

#: FOE-plane grid for J3: rings at these angles off the optical axis, azimuth counts.
_J3_RING_DEG = (0.0, 12.0, 24.0, 36.0, 48.0, 60.0, 72.0)
_J3_RING_COUNT = (1, 6, 10, 14, 16, 18, 18)
#: Body (alpha, beta) grid for J1 and J2, degrees.
_AB_GRID_DEG = np.arange(-60.0, 60.1, 15.0)


def _ring_grid():
    pts = []
    for th, n in zip(_J3_RING_DEG, _J3_RING_COUNT):
        r = np.tan(np.deg2rad(th))
        az = 2 * np.pi * (np.arange(n) + 0.5 * (len(pts) % 2)) / n
        pts.append(np.column_stack([r * np.cos(az), r * np.sin(az)]))
    return np.vstack(pts)


_J3_GRID = _ring_grid()
_AB_GRID = np.array(np.meshgrid(np.deg2rad(_AB_GRID_DEG), np.deg2rad(_AB_GRID_DEG),
                                indexing="ij")).reshape(2, -1).T


@dataclass
class FrameSolution:
    """A per-frame solution in full, camera and body axes.

    Attributes
    ----------
    method : str
    status : str
        As :class:`vgraph.results.FrameEstimate.status`.
    n_features : int
        Features used.
    omega_cam : array, shape (3,)
        Rates, paper camera axes, rad/s.
    t_solver : array, shape (3,)
        The solver's own translation direction, unit, paper camera axes (J1, J2: ``V``; J3: the
        step-one FOE ``(mu_F, nu_F, 1)`` normalised), signed along the motion.
    t_cam : array, shape (3,)
        The direction alpha and beta come from (J1, J3: the parallax step; J2: ``t_solver``).
    cost : float
        The method's cost at the solution: J1 Eq. 26 (with the eliminated depths), J2 Eq. 33
        (``sum e2^2`` with ``|V| = V_trim``), J3 Eq. 41 (``sum e3^2``); sums of squares, no 1/2.
    converged : bool
    n_iter : int
    omega_body : array, shape (3,)
        Body rates (p, q, r), rad/s.
    alpha, beta : float
        Body wind-axis angles, rad.
    sigma_omega : array, shape (3,)
        Standard deviations of the body rates, rad/s (see the module docstring).
    sigma_alpha, sigma_beta : float
        Predicted standard deviations of alpha, beta, rad; inf where the frame holds no
        direction information, NaN where no direction was fitted.
    sigma_flow : float
        Flow noise estimated from the frame's residuals, 1/s.
    cov_omega_cam : array, shape (3, 3) or None
        Covariance of ``omega_cam``, (rad/s)^2.
    cov_wind : array, shape (2, 2) or None
        Linearised covariance of (alpha, beta), rad^2 (before the information bound).
    bias_wind : array, shape (2,)
        First-order noise bias of (alpha, beta), rad (diagnostic; NaN where not computed).
    inv_depth : array, shape (N,) or None
        J1 only: each feature's inverse depth ``1/d`` at ``|V| = V_trim``, 1/m.
    foe_info : dict or None
        The parallax step's ``info`` (J1, J3).
    """

    method: str
    status: str
    n_features: int
    omega_cam: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    t_solver: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    t_cam: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    cost: float = np.nan
    converged: bool = False
    n_iter: int = 0
    omega_body: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    alpha: float = np.nan
    beta: float = np.nan
    sigma_omega: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    inv_depth: np.ndarray | None = None
    foe_info: dict | None = None
    sigma_alpha: float = np.nan
    sigma_beta: float = np.nan
    sigma_flow: float = np.nan
    cov_omega_cam: np.ndarray | None = None
    cov_wind: np.ndarray | None = None
    bias_wind: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    _response: dict | None = field(default=None, repr=False)

    def to_estimate(self, t_s):
        """The :class:`FrameEstimate` of this solution at time ``t_s``."""
        return FrameEstimate(t_s=float(t_s), omega=np.array(self.omega_body, dtype=float),
                             alpha=float(self.alpha), beta=float(self.beta),
                             sigma_omega=np.array(self.sigma_omega, dtype=float),
                             sigma_alpha=float(self.sigma_alpha),
                             sigma_beta=float(self.sigma_beta),
                             n_features=int(self.n_features), status=self.status)


# ---------------------------------------------------------------- costs (the paper's equations)

def _arrays(flow):
    return (np.asarray(flow.mu, dtype=float), np.asarray(flow.nu, dtype=float),
            np.asarray(flow.mu_dot, dtype=float), np.asarray(flow.nu_dot, dtype=float))


def j1_cost(flow, omega_cam, V_cam, inv_depth):
    """Eq. 26: ``sum_i |Eq. 15 - measured flow|^2`` (no 1/2).

    Parameters
    ----------
    flow : FrameFlow
    omega_cam, V_cam : array, shape (3,)
        Rates (rad/s) and velocity (m/s), paper camera axes.
    inv_depth : array, shape (N,)
        ``1/d`` per feature, 1/m.
    """
    mu, nu, md, nd = _arrays(flow)
    A = rotational_flow_matrix(mu, nu) @ np.asarray(omega_cam, dtype=float)
    v1, v2, v3 = np.asarray(V_cam, dtype=float)
    rho = np.asarray(inv_depth, dtype=float)
    r1 = A[:, 0] + rho * (mu * v3 - v1) - md
    r2 = A[:, 1] + rho * (nu * v3 - v2) - nd
    return float(np.sum(r1 * r1 + r2 * r2))


def j2_cost(flow, omega_cam, V_cam):
    """Eq. 33: ``sum_i e2_i^2`` (no 1/2), ``V_cam`` in m/s, paper camera axes."""
    e = foe_residual(*_arrays(flow), omega_cam, V_cam)
    return float(e @ e)


def j3_cost(flow, omega_cam, mu_F, nu_F):
    """Eqs. 40-41: ``sum_i e3_i^2`` (no 1/2) for rates ``omega_cam`` and FOE ``(mu_F, nu_F)``."""
    e = foe_residual(*_arrays(flow), omega_cam, [mu_F, nu_F, 1.0])
    return float(e @ e)


# ---------------------------------------------------------------- the bilinear form of Eq. 38

def foe_gram(mu, nu, mu_dot, nu_dot, A=None):
    """Gram matrix ``S`` with ``sum_i e_i(omega, t)^2 = kron(t, w)^T S kron(t, w)``.

    ``e_i`` is the homogeneous Eq. 38 residual of :func:`vgraph.factors.foe_residual.foe_residual` and
    ``w = (1, -omega)``. Built in one pass over the features; shape (12, 12). ``A`` (N, 2, 3):
    the rotational-flow matrix of the features, if already built.
    """
    R = _foe_rows(mu, nu, mu_dot, nu_dot, A)
    return R.T @ R


def _foe_rows(mu, nu, mu_dot, nu_dot, A=None):
    """``R`` (N, 12) with ``e = R @ kron(t, w)``, the Eq. 38 residuals (see :func:`foe_gram`)."""
    A = rotational_flow_matrix(mu, nu) if A is None else A
    # rows (Pb, -Pa, nu Pa - mu Pb), Pa = (mu_dot, A[:, 0]) (mu_T = Pa @ w), Pb likewise
    R = np.empty((len(mu), 12))
    R[:, 0], R[:, 1:4] = nu_dot, A[:, 1, :]
    R[:, 4], R[:, 5:8] = -mu_dot, -A[:, 0, :]
    R[:, 8] = nu * mu_dot - mu * nu_dot
    R[:, 9:12] = nu[:, None] * A[:, 0, :] - mu[:, None] * A[:, 1, :]
    return R


_EYE3 = np.eye(3)
_TINY_EYE3 = 1e-300 * _EYE3
#: ``-d w / d omega`` (4, 3) of ``w = (1, -omega)``
_EYE34 = np.vstack([np.zeros(3), _EYE3])


def _reduced_costs(S, T, TT=None):
    """Best rates and cost for each of many fixed directions ``T`` (K, 3), one batched solve.

    ``TT`` (K, 9): the products ``T_ka T_kb``, if precomputed. Returns ``omega`` (K, 3) and
    ``cost`` (K,), cost of the homogeneous ``t`` as given.
    """
    # G_k = sum_ab T_ka T_kb S[a-block, b-block]: quadratic form in w = (1, -omega)
    S4 = S.reshape(3, 4, 3, 4).transpose(0, 2, 1, 3).reshape(9, 16)
    if TT is None:
        TT = (T[:, :, None] * T[:, None, :]).reshape(-1, 9)
    G = (TT @ S4).reshape(-1, 4, 4)
    Gww = G[:, 1:, 1:] + _TINY_EYE3
    Gw0 = G[:, 1:, 0]
    with np.errstate(invalid="ignore"):
        omega = solve_small(Gww, Gw0[:, :, None])[:, :, 0]
    bad = np.flatnonzero(~np.isfinite(omega).all(axis=1))
    for i in bad:  # exactly singular: least squares
        omega[i] = np.linalg.lstsq(Gww[i], Gw0[i], rcond=None)[0]
    cost = G[:, 0, 0] - (Gw0 * omega).sum(axis=1)
    return omega, cost


def _gram_normal(S, x, jac, direction):
    """Normal equations of ``kron(t, w)^T S kron(t, w)`` over ``x = (omega, p1, p2)``.

    ``direction(p, jac) -> (t, dt/dp)`` maps the two direction unknowns to ``t`` (3,) and its
    Jacobian (3, 2).
    """
    t, dt = direction(x[3:], jac)
    if not np.isfinite(t).all():
        return np.inf, None, None
    w = np.array([1.0, -x[0], -x[1], -x[2]])
    k = np.multiply.outer(t, w).ravel()
    Sk = S @ k
    cost = float(k @ Sk)
    if not jac:
        return cost, None, None
    D = _kron_jacobian(t, dt, w)
    return cost, D.T @ Sk, D.T @ (S @ D)


def _kron_jacobian(t, dt, w):
    """``d kron(t, w) / d (omega, p)`` (12, 5) for ``w = (1, -omega)``, ``dt = dt/dp`` (3, 2)."""
    # d k / d omega_m = kron(t, -e_(m+1)); d k / d p_q = kron(dt[:, q], w)
    D = np.empty((3, 4, 5))
    D[:, :, :3] = np.multiply.outer(-t, _EYE34)
    D[:, :, 3:] = np.multiply.outer(dt, w).transpose(0, 2, 1)
    return D.reshape(12, 5)


_PLANE_DT = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])


def _gram_normal_plane(S, x, jac):
    """:func:`_gram_normal` for :func:`_plane_direction` (J3), the same arithmetic with the
    direction's constant Jacobian written in; kept for speed (it runs every Gram-form LM
    iteration of every J3 frame), test_gram_normal_plane_equals_generic pins the two together."""
    p1, p2 = float(x[3]), float(x[4])
    if not (math.isfinite(p1) and math.isfinite(p2)):
        return np.inf, None, None
    t = np.array([p1, p2, 1.0])
    w = np.array([1.0, -x[0], -x[1], -x[2]])
    k = np.multiply.outer(t, w).ravel()
    Sk = S @ k
    cost = float(k @ Sk)
    if not jac:
        return cost, None, None
    D = np.zeros((3, 4, 5))
    D[:, :, :3] = np.multiply.outer(-t, _EYE34)
    D[0, :, 3] = w
    D[1, :, 4] = w
    D = D.reshape(12, 5)
    return cost, D.T @ Sk, D.T @ (S @ D)


def _plane_direction(p, jac):
    """``(mu_F, nu_F) -> t = (mu_F, nu_F, 1)`` and its Jacobian (3, 2) (not to be modified)."""
    return np.array([p[0], p[1], 1.0]), _PLANE_DT


def _wind_direction(R_body_paper, scale=1.0):
    """``(alpha, beta) -> scale * R^T direction(alpha, beta)`` and its Jacobian."""
    def direction(p, jac):
        H = [None]
        d = velocity_direction_from_wind_angles(p[0], p[1], H=H)
        return scale * (R_body_paper.T @ d), scale * (R_body_paper.T @ H[0])
    return direction


def _residual_function(mu, nu, mu_dot, nu_dot, direction, whiten=False, A=None, rows=None):
    """Eq. 38 residuals over ``x = (omega, p1, p2)``, ``t = direction(p)``, and their Jacobian.

    :func:`vgraph.factors.foe_residual.foe_residual` written out with the rotational-flow matrix ``A``
    (N, 2, 3) built once (given, or from ``mu, nu``); unwhitened, the Jacobian is one product
    with ``rows`` (N, 12) of :func:`_foe_rows` (given, or built). The last evaluation with the
    Jacobian is kept: asked again at the same ``x`` (as :func:`_linear_response` does at the
    solution) it is returned, not recomputed.

    Returns ``residual(x, jac) -> (e (N,), de/dx (N, 5) or None)``.
    """
    A = rotational_flow_matrix(mu, nu) if A is None else A
    A0, A1, A2 = A[:, 0, :], A[:, 1, :], A.reshape(-1, 3)
    if rows is None and not whiten:
        rows = _foe_rows(mu, nu, mu_dot, nu_dot, A)
    last = {}

    def residual(x, jac):
        x = np.asarray(x, dtype=float)
        key = x.tobytes()
        if jac and last.get("x") == key:
            return last["e"], last["J"]
        t, dt = direction(x[3:], jac)
        # foe_residual's arithmetic (its round-off on noise-free flow, too)
        t1, t2, t3 = t
        rot = (A2 @ x[:3]).reshape(-1, 2)
        a, b = mu_dot - rot[:, 0], nu_dot - rot[:, 1]
        g1, g2 = mu * t3 - t1, nu * t3 - t2
        if not whiten:
            e = a * g2 - b * g1
            if not jac:
                return e, None
            # e is bilinear, e = rows @ kron(t, w) with w = (1, -omega): one product gives
            # de/dx = rows @ d kron(t, w) / dx
            J = rows @ _kron_jacobian(t, dt, np.array([1.0, -x[0], -x[1], -x[2]]))
            last.update(x=key, e=e, J=J)
            return e, J
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.maximum(np.sqrt(g1 * g1 + g2 * g2), 1e-300)
            e = (a * g2 - b * g1) / s
            if not jac:
                return e, None
            J_om = (-A0 * g2[:, None] + A1 * g1[:, None]) / s[:, None]
            de_dt = np.column_stack([b, -a, a * nu - b * mu])
            ds_dt = np.column_stack([-g1, -g2, g1 * mu + g2 * nu]) / s[:, None]
            de_dt = de_dt / s[:, None] - (e / s)[:, None] * ds_dt
            J = np.concatenate([J_om, de_dt @ dt], axis=1)
        last.update(x=key, e=e, J=J)
        return e, J
    return residual


def _orient_forward(t, R_body_paper):
    """Sign ``t`` so the body velocity has ``u >= 0`` (Eq. 34)."""
    return -t if (R_body_paper @ t)[0] < 0 else t


def _sign_by_expansion(mu, nu, mu_dot, nu_dot, omega, t, A):
    """Sign ``t`` so translational flow expands away from the FOE (rejects the mirror).

    :func:`vgraph.factors.foe_residual.expansion` summed, written out with the rotational-flow matrix
    ``A`` (N, 2, 3) at hand (test_sign_by_expansion_matches_expansion pins the two together).
    """
    rot = (A.reshape(-1, 3) @ np.asarray(omega, dtype=float)).reshape(-1, 2)
    t1, t2, t3 = t
    ex = (mu_dot - rot[:, 0]) * (mu * t3 - t1) + (nu_dot - rot[:, 1]) * (nu * t3 - t2)
    return -t if ex.sum() < 0 else t


#: The Gram-matrix LM only brings the solution near the minimum; the residual form finishes.
_GRAM_LM = {"gtol": 1e-7, "ftol": 1e-10, "max_iter": 100}


#: Defaults of the residual-form LM. Gauss-Newton converges only linearly on large-residual
#: frames: J1's whitened cost, with a curved flat valley, has taken over 300 iterations (1 frame
#: in 600 at 0.5 px), hence its larger limit.
_LM_DEFAULTS = {"max_iter": 300, "gtol": 1e-10, "xtol": 1e-12}
_J1_MAX_ITER = 1000


def _lm_options(options, max_iter=None):
    lm = {k: options.get(k, v) for k, v in _LM_DEFAULTS.items()}
    if max_iter is not None and "max_iter" not in options:
        lm["max_iter"] = max_iter
    return lm


# ---------------------------------------------------------------- uncertainty

def _linear_response(residual, x, t, mu, nu, whiten, dt_dp=None):
    """How the least-squares solution ``x`` (5,) moves with the measured flow, to first order.

    With ``e(x, z)`` the Eq. 38 residuals and ``z = (mu_dot, nu_dot)`` (2N), the minimiser moves
    by ``dx = G dz``, ``G = -(J^T J)^-1 J^T de/dz`` (Gauss-Newton). ``de_i/d mu_dot_i = g2_i``,
    ``de_i/d nu_dot_i = -g1_i`` (``g = (mu t3 - t1, nu t3 - t2)``; divided by ``|g|`` when
    whitened). Also the flow-noise variance, 1/s^2, from the whitened residuals (``e / |g|``,
    the flow perpendicular to the ray from the FOE) over ``N - 5`` degrees of freedom.

    The unwhitened residual's noise variance, ``sigma^2 |g_i|^2``, depends on the direction:
    the expected cost gains ``sigma^2 sum |g_i|^2``, which pulls the minimiser by
    ``-(J^T J)^-1 grad(sigma^2 sum |g_i|^2) / 2`` (first order, ``bias`` (5,), needs ``dt_dp``
    (3, 2), the direction's Jacobian; zero when whitened: the whitened noise is ``sigma^2``
    wherever the FOE is).

    Returns a dict: ``G`` (5, 2N), ``H`` (5, 5) ``J^T J``, ``cost``, ``sigma2_flow``, ``dof``,
    ``bias`` (5,).
    """
    e, J = residual(x, True)
    g1, g2 = mu * t[2] - t[0], nu * t[2] - t[1]
    gn = np.maximum(np.hypot(g1, g2), 1e-300)
    if whiten:
        d_md, d_nd, ew = g2 / gn, -g1 / gn, e
    else:
        d_md, d_nd, ew = g2, -g1, e / gn
    H = J.T @ J
    dof = e.size - x.size
    out = {"G": None, "H": H, "cost": float(e @ e), "dof": dof, "sigma2_flow": np.nan}
    if dof <= 0 or not np.isfinite(J).all():
        return out
    with np.errstate(invalid="ignore"):  # singular H: NaN, no response
        G = -solve_small(H, np.concatenate([J.T * d_md, J.T * d_nd], axis=1))
    if not np.isfinite(G).all():
        return out
    s2 = float(ew @ ew) / dof
    bias = np.zeros(x.size)
    if not whiten and dt_dp is not None:
        # d|g_i|^2/dt = 2 (-g1, -g2, g1 mu + g2 nu)
        dN = 2.0 * s2 * np.array([-g1.sum(), -g2.sum(), (g1 * mu + g2 * nu).sum()]) @ dt_dp
        bias[x.size - 2:] = dN
        bias = -0.5 * solve_small(H, bias)
    out.update(G=G, sigma2_flow=s2, bias=bias)
    return out


def _wind_angle_jacobian(d):
    """Jacobian (2, 3) of :func:`vgraph.factors.frames.wind_angles_from_velocity` at body ``d`` (unit)."""
    u, v, w = (float(c) for c in d)
    uw2 = u * u + w * w
    s = math.sqrt(uw2)
    return np.array([[-w / uw2, 0.0, u / uw2], [-(v * u) / s, (1.0 - v * v) / s, -(v * w) / s]])


def _add_uncertainty(sol, R, mu, nu, mu_T, nu_T, A):
    """Fill ``sol``'s covariances: rates always, alpha/beta where ``sol.t_cam`` is set.

    The flow noise is taken independent per feature and component with the variance estimated
    from the frame's own residuals (:func:`_linear_response`); every covariance is that
    variance times ``K K^T``, ``K`` the first-order response of the quantity to the flow. For
    the rates this is ``sigma^2 (J^T J)^-1`` of the whitened cost (J1) or its heteroscedastic
    (sandwich) form for the unwhitened Eq. 38 residuals (J2, J3). J1 and J3 take alpha, beta
    from the parallax step: its direction responds to the flow directly and through the rates
    (``T = flow - A omega``, Eqs. 27-28), both included. ``A`` (N, 2, 3): the features'
    rotational-flow matrix.
    """
    resp = sol._response
    if resp is None or resp["G"] is None:
        return
    G, s2 = resp["G"], resp["sigma2_flow"]
    sol.sigma_flow = math.sqrt(s2)
    C = s2 * (G[:3] @ G[:3].T)
    sol.cov_omega_cam = C
    sol.sigma_omega = np.sqrt(np.clip((R @ C @ R.T).diagonal(), 0.0, None))
    if not np.isfinite(sol.t_cam).all():
        return
    try:
        with np.errstate(divide="ignore", invalid="ignore"):
            _add_wind_uncertainty(sol, R, mu, nu, mu_T, nu_T, G, s2, A)
    except np.linalg.LinAlgError:  # a singular line fit: no direction information
        sol.sigma_alpha = sol.sigma_beta = np.inf


def _add_wind_uncertainty(sol, R, mu, nu, mu_T, nu_T, G, s2, A):
    """Alpha/beta part of :func:`_add_uncertainty`."""
    resp = sol._response
    if sol.method == "j2":
        K = G[3:]  # its unknowns are alpha, beta themselves
        bias = resp["bias"][3:]
    else:
        B, K_mu, K_nu, b_par = foe_sensitivity(mu, nu, mu_T, nu_T, sol.t_cam, sol.foe_info,
                                               sigma_flow=math.sqrt(s2))
        K_om = -(K_mu @ A[:, 0, :] + K_nu @ A[:, 1, :])
        K = np.hstack([K_mu, K_nu]) + K_om @ G[:3]
        Jw = _wind_angle_jacobian(R @ sol.t_cam) @ R @ B
        K = Jw @ K
        bias = Jw @ (b_par + K_om @ resp["bias"][:3])
    sol.bias_wind = bias
    cov = s2 * (K @ K.T)
    sol.cov_wind = cov
    sig = np.sqrt(np.clip(cov.diagonal(), 0, None))
    # the bound at both of the method's direction estimates (its own and the parallax
    # step's), the larger kept: where the two disagree the frame does not fix the direction
    if sol.method != "j2" and np.isfinite(sol.t_solver).all():
        bound = _wind_sigma_bound(mu, nu, mu_T, nu_T, sol.omega_cam,
                                  np.stack([sol.t_cam, sol.t_solver]), R, s2, A).max(axis=0)
    else:
        bound = _wind_sigma_bound(mu, nu, mu_T, nu_T, sol.omega_cam, sol.t_cam, R, s2, A)
    sig = np.maximum(sig, bound)
    sig[~np.isfinite(sig)] = np.inf
    sol.sigma_alpha, sol.sigma_beta = (float(x) for x in sig)


def _wind_sigma_bound(mu, nu, mu_T, nu_T, omega, t, R, s2, A=None):
    """Standard deviations of alpha, beta that the frame's information allows at best, rad.

    The information matrix of ``(omega, direction)`` of the whitened Eq. 38 residuals (J1's
    reduced cost, every feature, ML weighting) is ``J^T J / sigma^2``; its direction block is
    made of the translational flow along the rays from the FOE, whose square is inflated by the
    noise: ``E[T_rad^2] = T_rad_true^2 + sigma^2``. That bias is removed (errors in variables),
    so a frame whose translational flow is noise alone has no direction information (infinite
    bound) however many features it has; without the correction its apparent information grows
    with their number. Returns ``inf`` when the corrected information is not positive definite.

    ``t`` is one unit direction (3,) (returns shape (2,)) or several, (K, 3), evaluated in one
    vectorised pass (returns (K, 2)); ``A`` (N, 2, 3) the rotational-flow matrix if at hand.
    """
    T = np.asarray(t, dtype=float)
    single = T.ndim == 1
    T = T.reshape(-1, 3)
    A = rotational_flow_matrix(mu, nu) if A is None else A
    B = np.array([tangent_basis(tk) for tk in T])                   # (K, 3, 2)
    g1, g2 = mu * T[:, 2:3] - T[:, 0:1], nu * T[:, 2:3] - T[:, 1:2]  # (K, N)
    gn = np.maximum(np.hypot(g1, g2), 1e-300)
    igc = (1.0 / gn)[:, None, :]
    u1, u2 = (g1 / gn)[:, None, :], (g2 / gn)[:, None, :]           # unit ray from the FOE
    # whitened e = (a g2 - b g1) / |g| = the translational flow (a, b) across the ray. Its
    # Jacobian along a tangent basis vector b is r_T k_b: r_T the flow along the ray, k_b the
    # same Jacobian for unit radial flow, (u1 be - u2 al) / |g| with al = mu b3 - b1,
    # be = nu b3 - b2 (the part of it across the ray cancels against d|g|/dt)
    al = mu * B[:, 2, :, None] - B[:, 0, :, None]                    # (K, 2, N)
    be = nu * B[:, 2, :, None] - B[:, 1, :, None]
    k = (u1 * be - u2 * al) * igc
    r_T = mu_T * u1 + nu_T * u2
    # features near the FOE (|g| small) carry little direction information but much noise in
    # its estimate (|k| ~ 1/|g|): weights w <= 1 keep them from swamping it, and only lower
    # the information (every feature's true share is >= 0), so the bound stays a bound
    w = np.minimum(1.0, gn / BOUND_FOE_RADIUS)[:, None, :]
    # rows: de/d omega (3), de/d direction (2), and k, what sigma^2 adds to E[J_t^T J_t]
    # (K, 7, N), weighted
    M = np.concatenate([A[:, 1, :].T * u1 - A[:, 0, :].T * u2, r_T * k, k], axis=1) * w
    Gm = M @ np.swapaxes(M, 1, 2)                                   # (K, 7, 7)
    info = Gm[:, :5, :5]
    info[:, 3:, 3:] -= s2 * Gm[:, 5:, 5:]
    # direction information after the rates are eliminated (Schur complement), tangent plane;
    # a singular rate block gives NaN, hence no bound
    with np.errstate(invalid="ignore", divide="ignore"):
        D = info[:, 3:, 3:] - info[:, 3:, :3] @ solve_small(info[:, :3, :3], info[:, :3, 3:])
        # eigh of the 2 x 2 blocks in closed form (lower triangle, as np.linalg.eigh)
        evals, evecs = symmetric_eig2(D[:, 0, 0], D[:, 1, 0], D[:, 1, 1])
        # count it only beyond NULL_INFO_Z standard deviations of what noise alone would show
        # along each eigen-direction u: var of sum (T_rad^2 - sigma^2) (u.k)^2 is
        # 2 sigma^4 sum (u.k)^4
        uk = np.swapaxes(evecs, 1, 2) @ M[:, 5:, :]
        uk *= uk
        null_sd = s2 * np.sqrt(2.0 * (uk * uk).sum(axis=2))               # (K, 2)
        # alpha, beta variances: diag(Jw V diag(1 / evals) V^T Jw^T) s2, Jw (K, 2, 2)
        Jw = np.array([_wind_angle_jacobian(d) for d in T @ R.T]) @ R @ B
        JV = Jw @ evecs
        var = s2 * (JV * JV / evals[:, None, :]).sum(axis=2)
    ok = (evals > NULL_INFO_Z * null_sd).all(axis=1)
    out = np.where(ok[:, None], np.sqrt(np.maximum(var, 0.0)), np.inf)
    return out[0] if single else out


# ---------------------------------------------------------------- J3

#: The J3 grid as homogeneous directions and their products (see :func:`_reduced_costs`).
_J3_T = np.column_stack([_J3_GRID, np.ones(len(_J3_GRID))])
_J3_TT = (_J3_T[:, :, None] * _J3_T[:, None, :]).reshape(-1, 9)


def _solve_j3_step1(mu, nu, mu_dot, nu_dot, A, **lm):
    """J3's rates and FOE: grid, Gram-form LM, then LM on the residuals; ``A`` (N, 2, 3)."""
    rows = _foe_rows(mu, nu, mu_dot, nu_dot, A)
    S = rows.T @ rows  # foe_gram
    omega, cost = _reduced_costs(S, _J3_T, _J3_TT)
    k = int(np.argmin(cost))
    x0 = np.concatenate([omega[k], _J3_GRID[k]])
    res = levenberg_marquardt_normal(lambda x, jac: _gram_normal_plane(S, x, jac), x0,
                                     **_GRAM_LM)
    # polish on the residuals themselves: the Gram form squares the conditioning
    residual = _residual_function(mu, nu, mu_dot, nu_dot, _plane_direction, A=A, rows=rows)
    res2 = levenberg_marquardt(residual, res.x, **lm)
    res2.n_iter += res.n_iter
    return res2, residual


def solve_j3_rates(flow, **options):
    """J3's first step (Eq. 41): rates and FOE minimising ``sum e3_i^2``.

    Parameters
    ----------
    flow : FrameFlow
        At least five features with finite values (others are dropped).
    **options
        ``max_iter``, ``gtol``, ``xtol`` of the Levenberg-Marquardt run.

    Returns
    -------
    omega_cam : array, shape (3,)
        Rates, paper camera axes, rad/s.
    t_cam : array, shape (3,)
        Unit ``(mu_F, nu_F, 1)`` of the fitted FOE, signed so translational flow expands away
        from it (so it points along the camera velocity).
    cost : float
        ``sum e3_i^2`` at the solution.
    """
    sol = _j3(_usable_flow(flow), **options)
    return sol.omega_cam, sol.t_solver, sol.cost


def _j3(flow, A=None, **options):
    mu, nu, md, nd = _arrays(flow)
    A = rotational_flow_matrix(mu, nu) if A is None else A
    res, residual = _solve_j3_step1(mu, nu, md, nd, A, **_lm_options(options))
    omega = res.x[:3]
    h = np.array([res.x[3], res.x[4], 1.0])
    t = _sign_by_expansion(mu, nu, md, nd, omega, h / math.sqrt(h @ h), A)
    sol = FrameSolution("j3", Status.OK if res.converged else Status.NOT_CONVERGED, len(mu),
                        omega_cam=omega, t_solver=t, cost=res.cost, converged=res.converged,
                        n_iter=res.n_iter)
    sol._response = _linear_response(residual, res.x, h, mu, nu, whiten=False,
                                     dt_dp=_PLANE_DT)
    return sol


# ---------------------------------------------------------------- J2

_GRID_DIRECTIONS = {}


def _grid_directions(name, grid, R_body_paper):
    """Camera-axis directions (K, 3) of an (alpha, beta) grid (K, 2) for one mount, kept per
    mount (a log has one; ~3 us per grid point otherwise, every frame). Not to be modified."""
    key = (name, np.asarray(R_body_paper, dtype=float).tobytes())
    T = _GRID_DIRECTIONS.get(key)
    if T is None:
        if len(_GRID_DIRECTIONS) > 64:
            _GRID_DIRECTIONS.clear()
        T = _GRID_DIRECTIONS[key] = np.stack(
            [velocity_direction_from_wind_angles(a, b) for a, b in grid]) @ R_body_paper
    return T


def _j2_gram_solution(S, R_body_paper):
    """J2's minimiser ``(omega, alpha, beta)`` to Gram-matrix precision: grid, then LM."""
    T = _grid_directions("j2", _AB_GRID, R_body_paper)
    omega, cost = _reduced_costs(S, T)
    k = int(np.argmin(cost))
    direction = _wind_direction(R_body_paper)
    res = levenberg_marquardt_normal(lambda x, jac: _gram_normal(S, x, jac, direction),
                                     np.concatenate([omega[k], _AB_GRID[k]]), **_GRAM_LM)
    return res.x


def _j2(flow, A, R_body_paper, trim_speed, **options):
    """J2 on ``flow``; ``A`` (N, 2, 3) its rotational-flow matrix."""
    mu, nu, md, nd = _arrays(flow)
    rows = _foe_rows(mu, nu, md, nd, A)
    x0 = _j2_gram_solution(rows.T @ rows, R_body_paper)
    direction = _wind_direction(R_body_paper, trim_speed)
    residual = _residual_function(mu, nu, md, nd, direction, A=A, rows=rows)
    res = levenberg_marquardt(residual, x0, **_lm_options(options))
    omega = res.x[:3]
    t = _orient_forward(direction(res.x[3:], False)[0] / trim_speed, R_body_paper)
    sol = FrameSolution("j2", Status.OK if res.converged else Status.NOT_CONVERGED, len(mu),
                        omega_cam=omega, t_solver=t, t_cam=t, cost=res.cost,
                        converged=res.converged, n_iter=res.n_iter)
    sol._response = _linear_response(residual, res.x, direction(res.x[3:], False)[0], mu, nu,
                                     whiten=False, dt_dp=direction(res.x[3:], True)[1])
    return sol


# ---------------------------------------------------------------- J1

def _j1_grid(mu, nu, md, nd, T, A):
    """Best rates and reduced (whitened) J1 cost for each direction of ``T`` (K, 3); ``A``
    (N, 2, 3) the rotational-flow matrix."""
    g1 = mu[None, :] * T[:, 2:3] - T[:, 0:1]  # (K, N)
    g2 = nu[None, :] * T[:, 2:3] - T[:, 1:2]
    s2 = g1 * g1 + g2 * g2
    s2 = np.maximum(s2, 1e-18 * np.max(s2, axis=1, keepdims=True))
    # e = e0 + B @ omega (foe_residual's form), then divided by s
    s = np.sqrt(s2)
    e0 = (md[None, :] * g2 - nd[None, :] * g1) / s
    B = (-A[None, :, 0, :] * g2[..., None] + A[None, :, 1, :] * g1[..., None]) / s[..., None]
    BtB = np.einsum("kni,knj->kij", B, B) + 1e-300 * np.eye(3)
    Bte = np.einsum("kni,kn->ki", B, e0)
    omega = -np.linalg.solve(BtB, Bte[..., None])[..., 0]
    cost = np.einsum("kn,kn->k", e0, e0) + np.einsum("ki,ki->k", Bte, omega)
    return omega, cost


def _grid_local_minima(cost, shape, count):
    """Indices of up to ``count`` lowest local minima (8-neighbourhood) of a grid of costs."""
    c = cost.reshape(shape)
    padded = np.pad(c, 1, constant_values=np.inf)
    is_min = np.ones(shape, dtype=bool)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di or dj:
                is_min &= c <= padded[1 + di:1 + di + shape[0], 1 + dj:1 + dj + shape[1]]
    idx = np.flatnonzero(is_min.ravel())
    return idx[np.argsort(cost[idx])][:count]


#: J1's whitened cost has more local minima than J2's or J3's (narrow valleys where the FOE
#: crosses a feature): besides J2's solution, LM also starts from this many of the lowest local
#: minima of a finer grid, each probed for a few iterations and kept going only if it does better.
_J1_STARTS = 4
_J1_PROBE_ITER = 20
_J1_GRID_DEG = np.arange(-60.0, 60.1, 7.5)
_J1_GRID = np.array(np.meshgrid(np.deg2rad(_J1_GRID_DEG), np.deg2rad(_J1_GRID_DEG),
                                indexing="ij")).reshape(2, -1).T


def _j1(flow, A, R_body_paper, trim_speed, **options):
    """J1 on ``flow``; ``A`` (N, 2, 3) its rotational-flow matrix."""
    mu, nu, md, nd = _arrays(flow)
    T = _grid_directions("j1", _J1_GRID, R_body_paper)
    omega, cost = _j1_grid(mu, nu, md, nd, T, A)
    direction = _wind_direction(R_body_paper)
    residual = _residual_function(mu, nu, md, nd, direction, whiten=True, A=A)
    lm = _lm_options(options, _J1_MAX_ITER)
    # J2's minimiser is nearly always in J1's basin: solve from it first, then try the grid's
    # local minima, dropping a start still worse than the best after a few iterations
    x0 = _j2_gram_solution(foe_gram(mu, nu, md, nd, A), R_body_paper)
    res = levenberg_marquardt(residual, x0, **lm)
    n_iter = res.n_iter
    exact = res.cost <= 1e-24 * float(md @ md + nd @ nd)  # noise-free: nothing lower exists
    for k in _grid_local_minima(cost, (_J1_GRID_DEG.size,) * 2, 0 if exact else _J1_STARTS):
        r = levenberg_marquardt(residual, np.concatenate([omega[k], _J1_GRID[k]]),
                                **{**lm, "max_iter": min(_J1_PROBE_ITER, lm["max_iter"])})
        n_iter += r.n_iter
        if not r.converged and r.cost < res.cost:
            r = levenberg_marquardt(residual, r.x, **lm)
            n_iter += r.n_iter
        if (r.converged, -r.cost) > (res.converged, -res.cost):
            res = r
    res.n_iter = n_iter
    omega = res.x[:3]
    t = _orient_forward(direction(res.x[3:], False)[0], R_body_paper)
    # closed-form inverse depths at |V| = V_trim: rho = g . (f - A omega) / |g|^2
    V = trim_speed * t
    a, b, _ = translational_flow_estimate(mu, nu, md, nd, omega)
    g1, g2 = mu * V[2] - V[0], nu * V[2] - V[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = (g1 * a + g2 * b) / (g1 * g1 + g2 * g2)
    sol = FrameSolution("j1", Status.OK if res.converged else Status.NOT_CONVERGED, len(mu),
                        omega_cam=omega, t_solver=t, cost=res.cost, converged=res.converged,
                        n_iter=res.n_iter, inv_depth=rho)
    sol._response = _linear_response(residual, res.x, direction(res.x[3:], False)[0], mu, nu,
                                     whiten=True)
    return sol


# ---------------------------------------------------------------- the public entry points

_OPTION_NAMES = {"max_iter", "gtol", "xtol", "keep", "weight", "min_parallax", "max_features",
                 "rng_seed", "max_wind_sigma_rad"}


def _usable_flow(flow):
    if not isinstance(flow, FrameFlow):
        raise TypeError(f"flow must be a FrameFlow, got {type(flow).__name__}")
    mu, nu, md, nd = _arrays(flow)
    if not (mu.shape == nu.shape == md.shape == nd.shape) or mu.ndim != 1:
        raise ValueError("flow.mu, nu, mu_dot, nu_dot must be 1-D arrays of one length")
    ok = np.isfinite(mu) & np.isfinite(nu) & np.isfinite(md) & np.isfinite(nd)
    return flow if np.all(ok) else flow.subset(np.flatnonzero(ok))


def _collinear(mu, nu):
    """True if the features lie on one image line: the singular values of the centred
    positions (N, 2), ``s_min <= 1e-9 s_max``. They are the spreads along and across the
    principal axis, whose angle comes from the 2 x 2 scatter matrix; measured on the features
    themselves, the spread across stays accurate to ~1e-16 ``s_max`` (an eigenvalue of the
    scatter matrix would resolve only ~1e-8)."""
    x, y = mu - mu.sum() / mu.size, nu - nu.sum() / nu.size
    th = 0.5 * math.atan2(2.0 * float(x @ y), float(x @ x) - float(y @ y))
    c, s = math.cos(th), math.sin(th)
    along, across = c * x + s * y, c * y - s * x
    return not math.sqrt(across @ across) > 1e-9 * max(math.sqrt(along @ along), 1e-300)


_ROTATION_CHECKED = {}


def _is_rotation_cached(R):
    """:func:`vgraph.factors.frames.is_rotation`, remembered per matrix (a log has one mount)."""
    if R.shape != (3, 3):
        return is_rotation(R)
    key = R.tobytes()
    ok = _ROTATION_CHECKED.get(key)
    if ok is None:
        if len(_ROTATION_CHECKED) > 64:
            _ROTATION_CHECKED.clear()
        ok = _ROTATION_CHECKED[key] = bool(is_rotation(R))
    return ok


def solve_frame_details(flow, R_body_paper, method, trim_speed_m_s=None, **options):
    """Solve one frame with J1, J2 or J3; the full :class:`FrameSolution`.

    Parameters and options as :func:`solve_frame`.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    unknown = set(options) - _OPTION_NAMES
    if unknown:
        raise TypeError(f"unknown option(s) {sorted(unknown)}; known: {sorted(_OPTION_NAMES)}")
    R = np.asarray(R_body_paper, dtype=float)
    if not _is_rotation_cached(R):
        raise ValueError("R_body_paper must be a 3x3 rotation matrix")
    if trim_speed_m_s is not None:
        try:
            trim_ok = np.isfinite(float(trim_speed_m_s)) and float(trim_speed_m_s) > 0
        except (TypeError, ValueError):
            trim_ok = False
        if not trim_ok:
            raise ValueError(f"trim_speed_m_s must be positive and finite, got {trim_speed_m_s!r}")
    max_sigma = options.get("max_wind_sigma_rad", MAX_WIND_SIGMA_RAD)
    try:
        sigma_ok = float(max_sigma) > 0  # inf allowed: never flag by uncertainty
    except (TypeError, ValueError):
        sigma_ok = False
    if not sigma_ok:
        raise ValueError(f"max_wind_sigma_rad must be a positive number, got {max_sigma!r}")
    flow = _usable_flow(flow)
    if options.get("max_features") is not None:
        flow = flow.subset(select_features(flow, options["max_features"],
                                           rng_seed=options.get("rng_seed", 0)))
    n = len(flow)
    if method in ("j1", "j2") and trim_speed_m_s is None:
        return FrameSolution(method, Status.NO_TRIM_SPEED, n)
    if n < MIN_FEATURES:
        return FrameSolution(method, Status.TOO_FEW_FEATURES, n)
    mu, nu, md, nd = _arrays(flow)
    if _collinear(mu, nu):
        return FrameSolution(method, Status.COLLINEAR_FEATURES, n)
    A = rotational_flow_matrix(mu, nu)
    if method == "j3":
        sol = _j3(flow, A, **options)
    elif method == "j2":
        sol = _j2(flow, A, R, float(trim_speed_m_s), **options)
    else:
        sol = _j1(flow, A, R, float(trim_speed_m_s), **options)
    if not np.isfinite(sol.omega_cam).all():
        sol.status = Status.NOT_CONVERGED
        return sol
    sol.omega_body = R @ sol.omega_cam
    min_parallax = options.get("min_parallax", 1e-6)
    # translational_flow_estimate with A at hand
    rot = (A.reshape(-1, 3) @ np.asarray(sol.omega_cam, dtype=float)).reshape(-1, 2)
    mu_T, nu_T = md - rot[:, 0], nd - rot[:, 1]
    if method in ("j1", "j3"):
        t, info = fit_foe(mu, nu, mu_T, nu_T, keep=options.get("keep", 0.25),
                          weight=options.get("weight", "parallax2"), min_parallax=min_parallax)
        sol.foe_info = info
        sol.t_cam = t
        placed = info["status"] == Status.OK
    else:
        placed = bool(np.max(np.hypot(mu_T, nu_T)) > min_parallax)
        if not placed:
            sol.t_cam = np.full(3, np.nan)
    _add_uncertainty(sol, R, mu, nu, mu_T, nu_T, A)
    # the FOE is placed only if it is known to within max_wind_sigma_rad: below that little
    # translational flow is left over the flow noise (far scenes, near-pure rotation)
    if placed and not max(sol.sigma_alpha, sol.sigma_beta) <= max_sigma:
        placed = False
    # an aircraft flies forwards (u > 0, Eq. 34): a parallax-step direction pointing backwards
    # is noise taken for contraction
    if placed and not (R @ sol.t_cam)[0] > 0:
        placed = False
    if not placed:
        sol.status = Status.NO_PARALLAX if sol.status == Status.OK else sol.status
        return sol
    sol.alpha, sol.beta = (float(x) for x in wind_angles_from_velocity(R @ sol.t_cam))
    return sol


def solve_frame(flow, R_body_paper, method, trim_speed_m_s=None, **options):
    """Estimate one frame's body rates and wind-axis angles with the paper's J1, J2 or J3.

    Parameters
    ----------
    flow : FrameFlow
        The frame's features and flow, paper image axes. Non-finite features are dropped.
    R_body_paper : array, shape (3, 3)
        Paper camera axes in body axes (``vgraph.factors.frames.body_from_paper(R_body_camera)``).
    method : {"j1", "j2", "j3"}
    trim_speed_m_s : float, optional
        The assumed ``|V|`` of J1 and J2 (Eq. 35), m/s; unused by J3.
    **options
        ``max_features`` (None: all; else :func:`vgraph.feature_selection.select_features`
        first, with ``rng_seed``), ``keep``, ``weight``, ``min_parallax`` (the parallax step,
        :func:`vgraph.parallax.fit_foe`; defaults 0.25, ``"parallax2"``, 1e-6 1/s; J2 uses
        ``min_parallax`` for its no-parallax test), ``max_wind_sigma_rad`` (largest predicted
        sigma of alpha or beta still reported, rad, default :data:`MAX_WIND_SIGMA_RAD`;
        ``inf``: never ``no_parallax`` for uncertainty), ``max_iter``, ``gtol``, ``xtol`` (LM).

    Returns
    -------
    FrameEstimate
        Body rates and alpha, beta with their standard deviations (``sigma_omega``,
        ``sigma_alpha``, ``sigma_beta``, module docstring); ``n_features`` used; ``status`` as
        the module docstring. With ``no_parallax`` the rates and all sigmas are kept and alpha,
        beta are NaN.
    """
    sol = solve_frame_details(flow, R_body_paper, method, trim_speed_m_s, **options)
    return sol.to_estimate(flow.t_s)


#: Per-frame feature budget :func:`solve_log` uses when the caller passes ``max_features=None``
#: (None here: every feature). J1 costs ~50 ms/frame on the paper flight's 1800-feature frames,
#: and 400 features cost it nothing measurable there (noise-free: alpha, beta, rate RMS equal
#: to 0.001 deg; 0.5 px: rates no worse) at about half the time. J2 and J3 take ~1-2 ms/frame
#: with every feature, so they keep them all. ``max_features="all"`` overrides the budget.
DEFAULT_MAX_FEATURES = {"j1": 400, "j2": None, "j3": None}


def solve_log(flows, camera, method, max_features=None, progress=False, **options):
    """Solve every frame of a log independently.

    Parameters
    ----------
    flows : iterable of FrameFlow
    camera : vgraph.datasets.camera.CameraModel
        Supplies ``R_body_paper`` and ``trim_speed_m_s``.
    method : {"j1", "j2", "j3"}
    max_features : int, "all" or None
        Per-frame feature budget (:func:`vgraph.feature_selection.select_features`); None:
        the method's default, :data:`DEFAULT_MAX_FEATURES`; ``"all"``: every feature.
    progress : bool
        Show a progress bar on stderr.
    **options
        As :func:`solve_frame`.

    Returns
    -------
    list of FrameEstimate
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if max_features is None:
        max_features = DEFAULT_MAX_FEATURES[method]
    elif isinstance(max_features, str):
        if max_features != "all":
            raise ValueError(f"max_features must be a positive integer, 'all' or None, "
                             f"got {max_features!r}")
        max_features = None
    flows = list(flows)
    R = camera.R_body_paper
    out = []
    for f in tqdm(flows, desc=f"{method} frames", disable=not progress, file=sys.stderr):
        out.append(solve_frame(f, R, method, camera.trim_speed_m_s, max_features=max_features,
                               **options))
    return out
