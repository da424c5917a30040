"""J1 (Eqs. 25-26): rates, velocity direction and every feature's depth from the flow itself.

Given rates and velocity, each inverse depth enters its two residuals linearly; eliminating it
exactly (variable projection) leaves per feature the flow component perpendicular to the line
from the FOE, i.e. the *whitened* Eq. 38 residual
(:func:`vgraph.factors.foe_residual.foe_residual` with ``whiten=True``). J1's minimiser over
``(omega, V, depths)`` is that of the reduced cost over ``(omega, alpha, beta)``, with the depths
recovered in closed form; it needs no initial depth guess, and since ``V/d`` only appears as a
ratio, neither the trim speed nor any average depth changes the rates or direction found (the
depths scale with the trim speed). Alpha, beta then come from the parallax step, as the paper
does.

The whitened cost has more local minima than J2's or J3's (narrow valleys where the FOE crosses
a feature): LM starts from J2's (Gram-form) solution, and also from up to :data:`J1_STARTS` of
the lowest local minima of a finer grid (:data:`J1_GRID_DEG`), each probed for
:data:`J1_PROBE_ITER` iterations and kept going only if it does better.
"""
import numpy as np

from vgraph.factors.flow_model import rotational_flow_matrix
from vgraph.factors.foe_residual import translational_flow_estimate
from vgraph.results import Status

from .directions import orient_forward, wind_angle_grid, wind_direction, wind_grid_directions
from .gram import foe_gram
from .j2 import j2_gram_solution
from .least_squares import levenberg_marquardt
from .residuals import residual_function
from .solution import FrameSolution
from .uncertainty import linear_response

#: Starts from the finer grid's local minima besides J2's solution.
J1_STARTS = 4
#: Iterations a start is probed for before it must beat the best so far.
J1_PROBE_ITER = 20
#: The finer body (alpha, beta) grid, degrees, and its pairs (K, 2), rad.
J1_GRID_DEG = np.arange(-60.0, 60.1, 7.5)
J1_GRID = wind_angle_grid(J1_GRID_DEG)
#: J1's residual-form LM iteration limit where ``FrameOptions.max_iter`` is None (larger than
#: J2's and J3's: docs/tuning.md#per-frame-solvers).
J1_MAX_ITER = 1000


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
    mu, nu, md, nd = flow.mu, flow.nu, flow.mu_dot, flow.nu_dot
    A = rotational_flow_matrix(mu, nu) @ np.asarray(omega_cam, dtype=float)
    v1, v2, v3 = np.asarray(V_cam, dtype=float)
    rho = np.asarray(inv_depth, dtype=float)
    r1 = A[:, 0] + rho * (mu * v3 - v1) - md
    r2 = A[:, 1] + rho * (nu * v3 - v2) - nd
    return float(np.sum(r1 * r1 + r2 * r2))


def j1_grid(mu, nu, md, nd, T, A):
    """Best rates and reduced (whitened) J1 cost for each direction of ``T`` (K, 3).

    ``mu, nu, md, nd`` (N,): features and flow; ``A`` (N, 2, 3): their rotational-flow matrix.
    Returns ``omega`` (K, 3), rad/s, and ``cost`` (K,).
    """
    g1 = mu[None, :] * T[:, 2:3] - T[:, 0:1]  # (K, N)
    g2 = nu[None, :] * T[:, 2:3] - T[:, 1:2]
    s2 = g1 * g1 + g2 * g2
    s2 = np.maximum(s2, 1e-18 * np.max(s2, axis=1, keepdims=True))
    # e = e0 + B @ omega (foe_residual's form), then divided by s
    return rates_given_directions(md, nd, A, g1, g2, np.sqrt(s2))


def rates_given_directions(md, nd, A, g1, g2, s):
    """For each of K directions, the rates minimising a whitened Eq. 38 cost, and that cost.

    Eq. 38 is linear in the rates for a fixed direction: per feature ``e = (e0 + B omega)``
    with ``e0 = (md g2 - nd g1) / s``, so each direction's best rates are one 3x3 solve.

    Parameters
    ----------
    md, nd : array, shape (N,)
        The features' flow, 1/s.
    A : array, shape (N, 2, 3)
        Their rotational-flow matrix.
    g1, g2 : array, shape (K, N)
        ``mu t3 - t1`` and ``nu t3 - t2`` of each direction ``t``.
    s : array, shape (K, N)
        Each residual's divisor (its whitening scale).

    Returns
    -------
    omega : array, shape (K, 3)
        Rates, camera axes, rad/s.
    cost : array, shape (K,)
        Sum of the squared residuals at those rates.
    """
    e0 = (md[None, :] * g2 - nd[None, :] * g1) / s
    B = (-A[None, :, 0, :] * g2[..., None] + A[None, :, 1, :] * g1[..., None]) / s[..., None]
    BtB = np.einsum("kni,knj->kij", B, B) + 1e-300 * np.eye(3)
    Bte = np.einsum("kni,kn->ki", B, e0)
    omega = -np.linalg.solve(BtB, Bte[..., None])[..., 0]
    cost = np.einsum("kn,kn->k", e0, e0) + np.einsum("ki,ki->k", Bte, omega)
    return omega, cost


def grid_local_minima(cost, shape, count):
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


def solve_j1(flow, A, R_body_paper, trim_speed, options):
    """J1 on ``flow`` (finite, at least five features): its :class:`FrameSolution` before the
    parallax step.

    ``A`` (N, 2, 3): the rotational-flow matrix; ``trim_speed``: ``|V|``, m/s (it scales only
    the inverse depths); ``options``: :class:`vgraph.frame.options.FrameOptions`.
    """
    mu, nu, md, nd = flow.mu, flow.nu, flow.mu_dot, flow.nu_dot
    T = wind_grid_directions(J1_GRID, R_body_paper)
    omega, cost = j1_grid(mu, nu, md, nd, T, A)
    direction = wind_direction(R_body_paper)
    residual = residual_function(mu, nu, md, nd, direction, whiten=True, A=A)
    lm = options.lm(J1_MAX_ITER)
    # J2's minimiser is nearly always in J1's basin: solve from it first, then try the grid's
    # local minima, dropping a start still worse than the best after a few iterations
    x0 = j2_gram_solution(foe_gram(mu, nu, md, nd, A), R_body_paper)
    res = levenberg_marquardt(residual, x0, **lm)
    n_iter = res.n_iter
    exact = res.cost <= 1e-24 * float(md @ md + nd @ nd)  # noise-free: nothing lower exists
    for k in grid_local_minima(cost, (J1_GRID_DEG.size,) * 2, 0 if exact else J1_STARTS):
        r = levenberg_marquardt(residual, np.concatenate([omega[k], J1_GRID[k]]),
                                **{**lm, "max_iter": min(J1_PROBE_ITER, lm["max_iter"])})
        n_iter += r.n_iter
        if not r.converged and r.cost < res.cost:
            r = levenberg_marquardt(residual, r.x, **lm)
            n_iter += r.n_iter
        if (r.converged, -r.cost) > (res.converged, -res.cost):
            res = r
    res.n_iter = n_iter
    omega = res.x[:3]
    t = orient_forward(direction(res.x[3:], False)[0], R_body_paper)
    # closed-form inverse depths at |V| = V_trim: rho = g . (f - A omega) / |g|^2
    V = trim_speed * t
    a, b, _ = translational_flow_estimate(mu, nu, md, nd, omega, A)
    g1, g2 = mu * V[2] - V[0], nu * V[2] - V[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = (g1 * a + g2 * b) / (g1 * g1 + g2 * g2)
    sol = FrameSolution("j1", Status.OK if res.converged else Status.NOT_CONVERGED, len(mu),
                        omega_cam=omega, t_solver=t, cost=res.cost, converged=res.converged,
                        n_iter=res.n_iter, inv_depth=rho)
    sol.response = linear_response(residual, res.x, direction(res.x[3:], False)[0], mu, nu,
                                   whiten=True)
    return sol
