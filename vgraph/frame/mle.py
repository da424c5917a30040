"""The per-frame maximum-likelihood solve (``--mode frame --method mle``).

Not one of the paper's costs: the baseline a factor graph is compared with. Per frame it
minimises, over the directions an aircraft flies (within :data:`MAX_OFF_NOSE_RAD` of the body
x axis), the whitened Eq. 38 (each feature's flow across the ray from the FOE, the depths
eliminated exactly: :mod:`vgraph.frame.j1`'s reduced cost) with each feature weighed by its own
noise: the flow's (``sigma_flow``) plus the position's (``sigma_position = sqrt(2) dt
sigma_flow`` for central differences), which enters through the rotational flow and the
translational flow's geometry (:func:`vgraph.factors.fisher.whitened_residual_variance`, errors
in variables to first order). Only the ratio of the two noises matters for the minimiser, and
it is fixed by the frame interval; the overall level is estimated from the residuals.

The whitened cost has narrow valleys where the FOE crosses a feature. The global minimum is
searched from the previous frame's solution (``warm``) and from the local minima of a coarse
grid of directions over that cone (:data:`MLE_GRID`, the rates solved linearly for
each: Eq. 38 is linear in them), the grid's cost computed with every feature's distance to the
FOE floored smoothly at :data:`GRID_SOFT_RADIUS` so that no grid point falls into a valley;
Levenberg-Marquardt on the exact cost from each start, the lowest kept. Sigmas: the inverse
Hessian (Gauss-Newton) times the residuals' variance, with the frame's direction information
corrected for noise as the other solvers do (:func:`vgraph.frame.uncertainty.wind_sigma_bound`),
and no smaller than the difference to another start's end whose cost is within
:data:`AMBIGUITY_CHI2` of the minimum's (two equally likely solutions: the frame does not
choose between them).
"""
import math

import numpy as np

from vgraph.factors.fisher import whitened_residual_variance
from vgraph.factors.foe_residual import translational_flow_estimate
from vgraph.factors.frames import wind_angles_from_velocity
from vgraph.results import Status

from .directions import sign_by_expansion
from .j1 import rates_given_directions
from .least_squares import levenberg_marquardt
from .parallax import tangent_basis
from .residuals import residual_function
from .solution import FrameSolution
from .uncertainty import wind_angle_jacobian, wind_sigma_bound

#: Largest angle between the translation direction and the body x axis (either sign), rad:
#: the MLE is that of the directions an aircraft flies (|alpha|, |beta| up to 30 deg together
#: reach 41 deg). Outside it, with a narrow field of view, a direction across the view lets
#: the features' free depths absorb the rotational flow of a rate (the rate-translation
#: ambiguity): without parallax that is where the unconstrained minimum lies.
MAX_OFF_NOSE_RAD = float(np.deg2rad(45.0))
#: The cone's wall: a residual row of the angle beyond it over this (rad), against the flow
#: residuals' 1/s: far steeper than any valley of the cost.
CONE_WALL_RAD = 1e-3
#: Directions of the coarse grid over the cone (body axes): a Fibonacci spiral, ~5 deg apart.
MLE_GRID_SIZE = 240
#: Grid starts (its lowest local minima) besides the warm start.
MLE_STARTS = 3
#: Distance to the FOE, normalised image units (~3 deg), below which the grid's cost stops
#: amplifying a feature's residual.
GRID_SOFT_RADIUS = 0.05
#: Weightings of the features' noise: at the best start, then at the solution found.
MLE_PASSES = 2
#: Iterations a grid start is probed for before it must beat the best so far.
MLE_PROBE_ITER = 20
#: A start ending within this many units of chi-square (cost / sigma_flow^2) of the best is
#: an equally likely solution: the difference between the two counts into the sigmas.
AMBIGUITY_CHI2 = 4.0


def _cap(n, max_angle):
    """``n`` unit vectors spread evenly over the cap within ``max_angle`` of body x."""
    i = np.arange(n) + 0.5
    c = 1.0 - (1.0 - math.cos(max_angle)) * i / n
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    r = np.sqrt(1.0 - c * c)
    return np.column_stack([c, r * np.cos(phi), r * np.sin(phi)])


#: The grid (K, 3), unit directions, body axes (camera axes: ``MLE_GRID @ R_body_paper``).
MLE_GRID = _cap(MLE_GRID_SIZE, MAX_OFF_NOSE_RAD)
#: Each grid direction's 6 nearest, for its local minima.
_NEIGHBOURS = np.argsort(-(MLE_GRID @ MLE_GRID.T), axis=1)[:, 1:7]


def grid_costs(mu, nu, md, nd, A, T, weights=None, soft=GRID_SOFT_RADIUS):
    """Best rates and softened whitened cost for each direction of ``T`` (K, 3).

    ``weights`` (N,): ``1 / sigma_i`` relative (default 1). Returns ``omega`` (K, 3), rad/s,
    camera axes, and ``cost`` (K,).
    """
    g1 = mu[None, :] * T[:, 2:3] - T[:, 0:1]
    g2 = nu[None, :] * T[:, 2:3] - T[:, 1:2]
    s = np.sqrt(g1 * g1 + g2 * g2 + soft * soft)
    if weights is not None:
        s = s / weights[None, :]
    return rates_given_directions(md, nd, A, g1, g2, s)


def grid_spread(omega, cost, T, s2, R_body_paper):
    """Spread of the rates and wind angles over the grid's directions, by their likelihood.

    Where parallax is weak the cost is nearly flat across the cone, and the local Hessian at
    the minimum sees only its own valley: the spread of every direction's best rates (and
    angles), each weighed by ``exp(-chi^2 / 2)`` with ``chi^2 = (cost - min cost) / s2``, is
    what the frame cannot tell apart. Where the minimum is sharper than the grid's spacing one
    direction takes all the weight and the spread is zero (the local sigmas stand).

    Parameters
    ----------
    omega : array, shape (K, 3)
        Each direction's best rates, paper camera axes, rad/s (:func:`grid_costs`).
    cost : array, shape (K,)
        Their costs, in the units of ``s2``.
    T : array, shape (K, 3)
        The directions, paper camera axes.
    s2 : float
        Variance of one residual.
    R_body_paper : array, shape (3, 3)

    Returns
    -------
    sigma_omega : array, shape (3,)
        Body axes, rad/s.
    sigma_angles : array, shape (2,)
        alpha, beta, rad.
    """
    chi2 = (cost - np.min(cost)) / s2
    w = np.exp(-0.5 * chi2)
    w /= w.sum()
    wb = omega @ R_body_paper.T
    d = wb - w @ wb
    ang = np.column_stack(wind_angles_from_velocity(T @ R_body_paper.T))
    da = ang - w @ ang
    return np.sqrt(w @ (d * d)), np.sqrt(w @ (da * da))


def _grid_starts(cost, count):
    """Indices of the ``count`` lowest local minima of the grid's costs."""
    is_min = np.all(cost[:, None] <= cost[_NEIGHBOURS], axis=1)
    idx = np.flatnonzero(is_min)
    return idx[np.argsort(cost[idx])][:count]


def _sphere_direction(t0):
    """``delta -> normalise(t0 + B delta)`` and its Jacobian (3, 2), ``B`` a tangent basis at
    the unit ``t0``."""
    B = tangent_basis(t0)

    def direction(p, jac):
        v = t0 + B @ p
        nv = math.sqrt(float(v @ v))
        t = v / nv
        return t, (B - np.outer(t, t @ B)) / nv
    return direction


def feature_weights(mu, nu, md, nd, omega, t, A, position_ratio):
    """``sigma_flow / sigma_i`` of each feature's whitened residual at ``(omega, t)``.

    ``position_ratio = sigma_position / sigma_flow`` (``sqrt(2) dt``); each feature's scaled
    inverse depth from its translational flow, ``lam = g . flow_T / |g|^2``.
    """
    if not position_ratio:
        return np.ones(mu.size)
    a, b, _ = translational_flow_estimate(mu, nu, md, nd, omega, A)
    g1, g2 = mu * t[2] - t[0], nu * t[2] - t[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (g1 * a + g2 * b) / (g1 * g1 + g2 * g2)
    lam = np.where(np.isfinite(lam), lam, 0.0)
    var = whitened_residual_variance(mu, nu, omega, t, lam, 1.0, position_ratio)
    return 1.0 / np.sqrt(var)


def _weighted(residual, w):
    def fn(x, jac):
        e, J = residual(x, jac)
        return e * w, (J * w[:, None] if jac else None)
    return fn


def off_nose(t, R):
    """Angle (rad) between the camera-axis direction ``t`` (either sign) and body x."""
    c = abs(float(R[0] @ t)) / math.sqrt(float(t @ t))
    return math.acos(min(c, 1.0))


def _with_cone(residual, direction, R):
    """``residual`` and one more row: the wall of the cone :data:`MAX_OFF_NOSE_RAD`, zero
    inside it, ``(angle - max) / CONE_WALL_RAD`` beyond."""
    x_body = R[0]

    def fn(x, jac):
        e, J = residual(x, jac)
        t, dt = direction(x[3:], jac)
        c = float(x_body @ t)
        angle = math.acos(min(abs(c), 1.0))
        excess = max(angle - MAX_OFF_NOSE_RAD, 0.0)
        e = np.append(e, excess / CONE_WALL_RAD)
        if not jac:
            return e, None
        row = np.zeros(x.size)
        if excess > 0.0:
            row[3:] = -math.copysign(1.0, c) * (x_body @ dt) / (
                math.sqrt(max(1.0 - c * c, 1e-300)) * CONE_WALL_RAD)
        return e, np.vstack([J, row])
    return fn


def _lm_from(mu, nu, md, nd, A, omega0, t0, w, lm, R):
    """LM on the weighted whitened cost, walled in by the cone, from ``(omega0, t0)`` with
    fixed weights ``w``: ``(omega, t, res, residual, direction)``."""
    t0 = np.asarray(t0, float) / np.linalg.norm(t0)
    direction = _sphere_direction(t0)
    residual = _with_cone(_weighted(residual_function(mu, nu, md, nd, direction, whiten=True,
                                                      A=A), w), direction, R)
    with np.errstate(divide="ignore", invalid="ignore"):
        res = levenberg_marquardt(residual, np.concatenate([np.asarray(omega0, float),
                                                            np.zeros(2)]), **lm)
    return res.x[:3], direction(res.x[3:], False)[0], res, residual, direction


def solve_mle(flow, A, R_body_paper, options, dt_s=None, warm=None):
    """The MLE of one frame: a complete :class:`FrameSolution` (status, angles, sigmas).

    Parameters
    ----------
    flow : FrameFlow
        Finite, at least five non-collinear features.
    A : array, shape (N, 2, 3)
        The features' rotational-flow matrix.
    R_body_paper : array, shape (3, 3)
    options : vgraph.frame.options.FrameOptions
        Uses the LM tolerances and ``max_wind_sigma_rad``.
    dt_s : float, optional
        The frame interval, s: sets the position noise's weight (``sqrt(2) dt`` times the
        flow's); None: flow noise only.
    warm : (omega_cam, t_cam), optional
        The previous frame's solution, paper camera axes: one more start.
    """
    mu, nu, md, nd = flow.mu, flow.nu, flow.mu_dot, flow.nu_dot
    R = np.asarray(R_body_paper, dtype=float)
    ratio = math.sqrt(2.0) * float(dt_s) if dt_s else 0.0
    lm = options.lm()
    T = MLE_GRID @ R
    omega_g, cost_g = grid_costs(mu, nu, md, nd, A, T)
    starts = [(omega_g[k], T[k]) for k in _grid_starts(cost_g, MLE_STARTS)]
    if warm is not None and np.isfinite(np.concatenate([warm[0], warm[1]])).all():
        starts.insert(0, (np.asarray(warm[0], float), np.asarray(warm[1], float)))
    # a start is probed for MLE_PROBE_ITER iterations and kept going only if it does better
    # than the best so far: grid starts in the valleys' floors creep along them slowly
    w = feature_weights(mu, nu, md, nd, *starts[0], A, ratio)
    probe = {**lm, "max_iter": min(MLE_PROBE_ITER, lm["max_iter"])}
    best, n_iter, ends = None, 0, []
    for i, (omega0, t0) in enumerate(starts):
        out = _lm_from(mu, nu, md, nd, A, omega0, t0, w, lm if i == 0 else probe, R)
        n_iter += out[2].n_iter
        if i and not out[2].converged and out[2].cost < best[2].cost:
            out = _lm_from(mu, nu, md, nd, A, out[0], out[1], w, lm, R)
            n_iter += out[2].n_iter
        ends.append(out)
        if best is None or (out[2].converged, -out[2].cost) > (best[2].converged,
                                                               -best[2].cost):
            best, best_i = out, i
    best_cost = best[2].cost
    # each feature's noise depends on the solution: reweighted there, solved again
    for _ in range(MLE_PASSES - 1 if ratio else 0):
        w = feature_weights(mu, nu, md, nd, best[0], best[1], A, ratio)
        best = _lm_from(mu, nu, md, nd, A, best[0], best[1], w, lm, R)
        n_iter += best[2].n_iter
    omega, t, res, residual, direction = best
    res.n_iter = n_iter
    n = mu.size
    t = sign_by_expansion(mu, nu, md, nd, omega, t, A)
    sign = 1.0 if t @ direction(res.x[3:], False)[0] > 0 else -1.0
    sol = FrameSolution("mle", Status.OK if res.converged else Status.NOT_CONVERGED, n,
                        omega_cam=omega, t_solver=t, t_cam=t, cost=res.cost,
                        converged=res.converged, n_iter=res.n_iter, omega_body=R @ omega)
    e, J = residual(res.x, True)
    e = e[:-1]                                       # the cone's wall row: not a residual
    dof = n - 5
    s2 = float(e @ e) / dof if dof > 0 else np.nan   # sigma_flow^2 (weights are relative)
    sol.sigma_flow = math.sqrt(s2) if np.isfinite(s2) else np.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        try:
            C = s2 * np.linalg.inv(J.T @ J)
        except np.linalg.LinAlgError:
            C = np.full((5, 5), np.inf)
    sol.cov_omega_cam = C[:3, :3]
    sol.sigma_omega = np.sqrt(np.clip((R @ C[:3, :3] @ R.T).diagonal(), 0.0, None))
    if not np.isfinite(s2):
        sol.status = Status.NO_PARALLAX if sol.status == Status.OK else sol.status
        return sol
    spread_omega, spread_angles = grid_spread(omega_g, cost_g, T, s2, R)
    sol.sigma_omega = np.maximum(sol.sigma_omega, spread_omega)
    dt_dp = sign * direction(res.x[3:], True)[1]
    Jw = wind_angle_jacobian(R @ t) @ R @ dt_dp
    cov = Jw @ C[3:, 3:] @ Jw.T
    sol.cov_wind = cov
    sig = np.sqrt(np.clip(cov.diagonal(), 0.0, None))
    # another start that ended within AMBIGUITY_CHI2 of the minimum's cost (its cost at most
    # that of its own minimum) is as likely: the spread between them is part of the error
    angles = np.array(wind_angles_from_velocity(R @ t))
    for i, other in enumerate(ends):
        if i == best_i or not other[2].cost - best_cost <= AMBIGUITY_CHI2 * s2:
            continue
        t_o = sign_by_expansion(mu, nu, md, nd, other[0], other[1], A)
        d = np.array(wind_angles_from_velocity(R @ t_o)) - angles
        sig = np.maximum(sig, np.abs((d + np.pi) % (2.0 * np.pi) - np.pi))
        sol.sigma_omega = np.maximum(sol.sigma_omega, np.abs(R @ (other[0] - omega)))
    mu_T, nu_T, _ = translational_flow_estimate(mu, nu, md, nd, omega, A)
    # the Hessian counts the noise in the translational flow as direction information: the
    # noise-corrected information bound backs it (infinite where parallax is noise alone)
    with np.errstate(divide="ignore", invalid="ignore"):
        sig = np.maximum(sig, wind_sigma_bound(mu, nu, mu_T, nu_T, omega, t, R, s2, A))
    sig = np.maximum(sig, spread_angles)
    sig[~np.isfinite(sig)] = np.inf
    sol.sigma_alpha, sol.sigma_beta = (float(x) for x in sig)
    # a minimum on the cone's wall is held there by the wall, not by the data
    on_wall = off_nose(t, R) > MAX_OFF_NOSE_RAD + 0.1 * CONE_WALL_RAD
    if on_wall:
        sol.sigma_alpha = sol.sigma_beta = np.inf
    placed = max(sol.sigma_alpha, sol.sigma_beta) <= options.max_wind_sigma_rad
    if not (placed and (R @ t)[0] > 0):
        sol.status = Status.NO_PARALLAX if sol.status == Status.OK else sol.status
        return sol
    sol.alpha, sol.beta = (float(x) for x in wind_angles_from_velocity(R @ t))
    return sol
