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
  (:func:`factors.foe_residual.foe_residual` with ``whiten=True``). J1's minimiser over
  ``(omega, V, depths)`` is that of the reduced cost over ``(omega, alpha, beta)``, with the depths
  recovered in closed form; it needs no initial depth guess, and since ``V/d`` only appears as a
  ratio, neither the trim speed nor any average depth changes the rates or direction found (the
  depths scale with the trim speed). Alpha, beta then come from the parallax step, as the paper
  does. The whitened cost has narrow extra valleys (where the FOE crosses a feature), so LM
  starts from J2's solution and also probes the lowest local minima of a 7.5 deg grid.

Statuses (``FrameEstimate.status``): ``ok``; ``too_few_features`` (fewer than 5 usable
features); ``no_trim_speed`` (J1/J2 without a trim speed); ``collinear_features`` (all features
on one image line: the rates are then undetermined); ``no_parallax`` (rates estimated, but the
translational flow left by them is too small to place the FOE: rates kept, alpha and beta NaN);
``not_converged`` (LM hit its iteration limit: values kept, not to be trusted).
"""
import sys
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from factors.foe_residual import expansion, foe_residual, translational_flow_estimate
from factors.frames import (is_rotation, velocity_direction_from_wind_angles,
                            wind_angles_from_velocity)
from factors.flow_model import rotational_flow_matrix

from .feature_selection import select_features
from .flow import FrameFlow
from .least_squares import levenberg_marquardt, levenberg_marquardt_normal
from .parallax import fit_foe
from .results import FrameEstimate

METHODS = ("j1", "j2", "j3")
#: Five unknowns (three rates, two direction parameters): at least five features.
MIN_FEATURES = 5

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
        J1 only (its residuals are whitened): Gauss-Newton standard deviations of the body rates
        with the noise variance estimated from the residuals, rad/s; NaN otherwise.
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

    def to_estimate(self, t_s):
        """The :class:`FrameEstimate` of this solution at time ``t_s``."""
        return FrameEstimate(t_s=float(t_s), omega=np.array(self.omega_body, dtype=float),
                             alpha=float(self.alpha), beta=float(self.beta),
                             sigma_omega=np.array(self.sigma_omega, dtype=float),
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

def foe_gram(mu, nu, mu_dot, nu_dot):
    """Gram matrix ``S`` with ``sum_i e_i(omega, t)^2 = kron(t, w)^T S kron(t, w)``.

    ``e_i`` is the homogeneous Eq. 38 residual of :func:`factors.foe_residual.foe_residual` and
    ``w = (1, -omega)``. Built in one pass over the features; shape (12, 12).
    """
    A = rotational_flow_matrix(mu, nu)
    Pa = np.column_stack([mu_dot, A[:, 0, :]])  # mu_T = Pa @ w
    Pb = np.column_stack([nu_dot, A[:, 1, :]])  # nu_T = Pb @ w
    R = np.hstack([Pb, -Pa, nu[:, None] * Pa - mu[:, None] * Pb])
    return R.T @ R


_EYE3 = np.eye(3)


def _reduced_costs(S, T):
    """Best rates and cost for each of many fixed directions ``T`` (K, 3), one batched solve.

    Returns ``omega`` (K, 3) and ``cost`` (K,), cost of the homogeneous ``t`` as given.
    """
    # G_k = sum_ab T_ka T_kb S[a-block, b-block]: quadratic form in w = (1, -omega)
    S4 = S.reshape(3, 4, 3, 4).transpose(0, 2, 1, 3).reshape(9, 16)
    TT = (T[:, :, None] * T[:, None, :]).reshape(-1, 9)
    G = (TT @ S4).reshape(-1, 4, 4)
    Gww = G[:, 1:, 1:] + 1e-300 * np.eye(3)
    try:
        omega = np.linalg.solve(Gww, G[:, 1:, 0:1])[:, :, 0]
    except np.linalg.LinAlgError:
        omega = np.stack([np.linalg.lstsq(g, h, rcond=None)[0] for g, h in zip(Gww, G[:, 1:, 0])])
    cost = G[:, 0, 0] - np.einsum("ki,ki->k", G[:, 1:, 0], omega)
    return omega, cost


def _gram_normal(S, x, jac, direction):
    """Normal equations of ``kron(t, w)^T S kron(t, w)`` over ``x = (omega, p1, p2)``.

    ``direction(p, jac) -> (t, dt/dp)`` maps the two direction unknowns to ``t`` (3,) and its
    Jacobian (3, 2).
    """
    w = np.concatenate([[1.0], -x[:3]])
    t, dt = direction(x[3:], jac)
    if not np.all(np.isfinite(t)):
        return np.inf, None, None
    k = (t[:, None] * w[None, :]).reshape(12)
    Sk = S @ k
    cost = float(k @ Sk)
    if not jac:
        return cost, None, None
    # d k / d omega_m = kron(t, -e_(m+1)); d k / d p_q = kron(dt[:, q], w)
    D = np.empty((3, 4, 5))
    D[:, 0, :3] = 0.0
    D[:, 1:, :3] = -t[:, None, None] * _EYE3
    D[:, :, 3:] = dt[:, None, :] * w[None, :, None]
    D = D.reshape(12, 5)
    return cost, D.T @ Sk, D.T @ (S @ D)


def _plane_direction(p, jac):
    return np.array([p[0], p[1], 1.0]), np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])


def _wind_direction(R_body_paper, scale=1.0):
    """``(alpha, beta) -> scale * R^T direction(alpha, beta)`` and its Jacobian."""
    def direction(p, jac):
        H = [None]
        d = velocity_direction_from_wind_angles(p[0], p[1], H=H)
        return scale * (R_body_paper.T @ d), scale * (R_body_paper.T @ H[0])
    return direction


def _residual_function(mu, nu, mu_dot, nu_dot, direction, whiten=False):
    """Eq. 38 residuals over ``x = (omega, p1, p2)``, ``t = direction(p)``, and their Jacobian.

    Returns ``residual(x, jac) -> (e (N,), de/dx (N, 5) or None)``.
    """
    def residual(x, jac):
        t, dt = direction(x[3:], jac)
        H = [None, None] if jac else None
        with np.errstate(divide="ignore", invalid="ignore"):
            e = foe_residual(mu, nu, mu_dot, nu_dot, x[:3], t, H=H, whiten=whiten)
        return (e, None) if not jac else (e, np.hstack([H[0], H[1] @ dt]))
    return residual


def _orient_forward(t, R_body_paper):
    """Sign ``t`` so the body velocity has ``u >= 0`` (Eq. 34)."""
    return -t if (R_body_paper @ t)[0] < 0 else t


def _sign_by_expansion(mu, nu, mu_dot, nu_dot, omega, t):
    """Sign ``t`` so translational flow expands away from the FOE (rejects the mirror)."""
    return -t if np.sum(expansion(mu, nu, mu_dot, nu_dot, omega, t)) < 0 else t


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


# ---------------------------------------------------------------- J3

def _solve_j3_step1(mu, nu, mu_dot, nu_dot, **lm):
    S = foe_gram(mu, nu, mu_dot, nu_dot)
    T = np.column_stack([_J3_GRID, np.ones(len(_J3_GRID))])
    omega, cost = _reduced_costs(S, T)
    k = int(np.argmin(cost))
    x0 = np.concatenate([omega[k], _J3_GRID[k]])
    res = levenberg_marquardt_normal(lambda x, jac: _gram_normal(S, x, jac, _plane_direction),
                                     x0, **_GRAM_LM)
    # polish on the residuals themselves: the Gram form squares the conditioning
    res2 = levenberg_marquardt(_residual_function(mu, nu, mu_dot, nu_dot, _plane_direction),
                               res.x, **lm)
    res2.n_iter += res.n_iter
    return res2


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


def _j3(flow, **options):
    mu, nu, md, nd = _arrays(flow)
    res = _solve_j3_step1(mu, nu, md, nd, **_lm_options(options))
    omega = res.x[:3]
    t = np.array([res.x[3], res.x[4], 1.0])
    t = _sign_by_expansion(mu, nu, md, nd, omega, t / np.linalg.norm(t))
    return FrameSolution("j3", "ok" if res.converged else "not_converged", len(mu),
                         omega_cam=omega, t_solver=t, cost=res.cost, converged=res.converged,
                         n_iter=res.n_iter)


# ---------------------------------------------------------------- J2

def _j2_gram_solution(S, R_body_paper):
    """J2's minimiser ``(omega, alpha, beta)`` to Gram-matrix precision: grid, then LM."""
    T = np.stack([velocity_direction_from_wind_angles(a, b) for a, b in _AB_GRID]) @ R_body_paper
    omega, cost = _reduced_costs(S, T)
    k = int(np.argmin(cost))
    direction = _wind_direction(R_body_paper)
    res = levenberg_marquardt_normal(lambda x, jac: _gram_normal(S, x, jac, direction),
                                     np.concatenate([omega[k], _AB_GRID[k]]), **_GRAM_LM)
    return res.x


def _j2(flow, R_body_paper, trim_speed, **options):
    mu, nu, md, nd = _arrays(flow)
    x0 = _j2_gram_solution(foe_gram(mu, nu, md, nd), R_body_paper)
    direction = _wind_direction(R_body_paper, trim_speed)
    res = levenberg_marquardt(_residual_function(mu, nu, md, nd, direction), x0,
                              **_lm_options(options))
    omega = res.x[:3]
    t = _orient_forward(direction(res.x[3:], False)[0] / trim_speed, R_body_paper)
    return FrameSolution("j2", "ok" if res.converged else "not_converged", len(mu),
                         omega_cam=omega, t_solver=t, t_cam=t, cost=res.cost,
                         converged=res.converged, n_iter=res.n_iter)


# ---------------------------------------------------------------- J1

def _j1_grid(mu, nu, md, nd, T):
    """Best rates and reduced (whitened) J1 cost for each direction of ``T`` (K, 3)."""
    A = rotational_flow_matrix(mu, nu)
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


def _j1(flow, R_body_paper, trim_speed, **options):
    mu, nu, md, nd = _arrays(flow)
    T = np.stack([velocity_direction_from_wind_angles(a, b) for a, b in _J1_GRID]) @ R_body_paper
    omega, cost = _j1_grid(mu, nu, md, nd, T)
    direction = _wind_direction(R_body_paper)
    residual = _residual_function(mu, nu, md, nd, direction, whiten=True)
    lm = _lm_options(options, _J1_MAX_ITER)
    # J2's minimiser is nearly always in J1's basin: solve from it first, then try the grid's
    # local minima, dropping a start still worse than the best after a few iterations
    res = levenberg_marquardt(residual, _j2_gram_solution(foe_gram(mu, nu, md, nd), R_body_paper),
                              **lm)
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
    sigma = np.full(3, np.nan)
    dof = len(mu) - 5
    if dof > 0 and res.converged:
        try:
            cov = np.linalg.inv(res.H) * (res.cost / dof)
            sigma = np.sqrt(np.clip(np.diag(R_body_paper @ cov[:3, :3] @ R_body_paper.T), 0, None))
        except np.linalg.LinAlgError:
            pass
    return FrameSolution("j1", "ok" if res.converged else "not_converged", len(mu),
                         omega_cam=omega, t_solver=t, cost=res.cost, converged=res.converged,
                         n_iter=res.n_iter, sigma_omega=sigma, inv_depth=rho)


# ---------------------------------------------------------------- the public entry points

_OPTION_NAMES = {"max_iter", "gtol", "xtol", "keep", "weight", "min_parallax", "max_features",
                 "rng_seed"}


def _usable_flow(flow):
    if not isinstance(flow, FrameFlow):
        raise TypeError(f"flow must be a FrameFlow, got {type(flow).__name__}")
    mu, nu, md, nd = _arrays(flow)
    if not (mu.shape == nu.shape == md.shape == nd.shape) or mu.ndim != 1:
        raise ValueError("flow.mu, nu, mu_dot, nu_dot must be 1-D arrays of one length")
    ok = np.isfinite(mu) & np.isfinite(nu) & np.isfinite(md) & np.isfinite(nd)
    return flow if np.all(ok) else flow.subset(np.flatnonzero(ok))


def _collinear(mu, nu):
    P = np.column_stack([mu - mu.mean(), nu - nu.mean()])
    s = np.linalg.svd(P, compute_uv=False)
    return not s[-1] > 1e-9 * max(s[0], 1e-300)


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
    if not is_rotation(R):
        raise ValueError("R_body_paper must be a 3x3 rotation matrix")
    if trim_speed_m_s is not None:
        try:
            trim_ok = np.isfinite(float(trim_speed_m_s)) and float(trim_speed_m_s) > 0
        except (TypeError, ValueError):
            trim_ok = False
        if not trim_ok:
            raise ValueError(f"trim_speed_m_s must be positive and finite, got {trim_speed_m_s!r}")
    flow = _usable_flow(flow)
    if options.get("max_features") is not None:
        flow = flow.subset(select_features(flow, options["max_features"],
                                           rng_seed=options.get("rng_seed", 0)))
    n = len(flow)
    if method in ("j1", "j2") and trim_speed_m_s is None:
        return FrameSolution(method, "no_trim_speed", n)
    if n < MIN_FEATURES:
        return FrameSolution(method, "too_few_features", n)
    mu, nu, md, nd = _arrays(flow)
    if _collinear(mu, nu):
        return FrameSolution(method, "collinear_features", n)
    if method == "j3":
        sol = _j3(flow, **options)
    elif method == "j2":
        sol = _j2(flow, R, float(trim_speed_m_s), **options)
    else:
        sol = _j1(flow, R, float(trim_speed_m_s), **options)
    if not np.all(np.isfinite(sol.omega_cam)):
        sol.status = "not_converged"
        return sol
    sol.omega_body = R @ sol.omega_cam
    min_parallax = options.get("min_parallax", 1e-6)
    mu_T, nu_T, _ = translational_flow_estimate(mu, nu, md, nd, sol.omega_cam)
    if method in ("j1", "j3"):
        t, info = fit_foe(mu, nu, mu_T, nu_T, keep=options.get("keep", 0.25),
                          weight=options.get("weight", "parallax2"), min_parallax=min_parallax)
        sol.foe_info = info
        sol.t_cam = t
        if info["status"] != "ok":
            sol.status = "no_parallax" if sol.status == "ok" else sol.status
            return sol
    elif not np.max(np.hypot(mu_T, nu_T)) > min_parallax:
        sol.status = "no_parallax" if sol.status == "ok" else sol.status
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
        Paper camera axes in body axes (``factors.frames.body_from_paper(R_body_camera)``).
    method : {"j1", "j2", "j3"}
    trim_speed_m_s : float, optional
        The assumed ``|V|`` of J1 and J2 (Eq. 35), m/s; unused by J3.
    **options
        ``max_features`` (None: all; else :func:`vgraph.feature_selection.select_features`
        first, with ``rng_seed``), ``keep``, ``weight``, ``min_parallax`` (the parallax step,
        :func:`vgraph.parallax.fit_foe`; defaults 0.25, ``"parallax2"``, 1e-6 1/s; J2 uses
        ``min_parallax`` for its no-parallax test), ``max_iter``, ``gtol``, ``xtol`` (LM).

    Returns
    -------
    FrameEstimate
        Body rates and alpha, beta; ``sigma_omega`` from a Gauss-Newton covariance for J1, NaN
        for J2/J3 (unwhitened costs); ``n_features`` used; ``status`` as the module docstring.
        With ``no_parallax`` the rates are kept and alpha, beta are NaN.
    """
    sol = solve_frame_details(flow, R_body_paper, method, trim_speed_m_s, **options)
    return sol.to_estimate(flow.t_s)


def solve_log(flows, camera, method, max_features=None, progress=False, **options):
    """Solve every frame of a log independently.

    Parameters
    ----------
    flows : iterable of FrameFlow
    camera : datasets.camera.CameraModel
        Supplies ``R_body_paper`` and ``trim_speed_m_s``.
    method : {"j1", "j2", "j3"}
    max_features : int, optional
        Per-frame feature budget (:func:`vgraph.feature_selection.select_features`).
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
    flows = list(flows)
    R = camera.R_body_paper
    out = []
    for f in tqdm(flows, desc=f"{method} frames", disable=not progress, file=sys.stderr):
        out.append(solve_frame(f, R, method, camera.trim_speed_m_s, max_features=max_features,
                               **options))
    return out
