"""J2 (Eqs. 32-35): rates and velocity direction, the velocity at the trim speed.

``e2_i`` is Eq. 38's bilinear form with ``t = V_cam`` (:mod:`vgraph.frame.gram`); with
``V = V_trim * direction(alpha, beta)`` (body axes, so ``u > 0``) it uses the same Gram matrix as
J3. The cost is ``V_trim^2`` times a function of the direction alone, so the trim speed does not
move its minimiser (the scale ambiguity of Eqs. 34-35). A grid of body ``(alpha, beta)``
(:data:`AB_GRID`) starts LM in Gram form; LM on the residuals polishes it. Alpha and beta come
from its ``V``.
"""
import numpy as np

from vgraph.factors.foe_residual import foe_residual
from vgraph.results import Status

from .directions import (orient_forward, wind_angle_grid, wind_direction,
                         wind_grid_directions)
from .gram import foe_rows, gram_normal, reduced_costs
from .least_squares import levenberg_marquardt, levenberg_marquardt_normal
from .options import GRAM_LM
from .residuals import residual_function
from .solution import FrameSolution
from .uncertainty import linear_response

#: Body (alpha, beta) grid of J2 (and so of J1's first start), degrees.
AB_GRID_DEG = np.arange(-60.0, 60.1, 15.0)
#: Its ``(alpha, beta)`` pairs (K, 2), rad.
AB_GRID = wind_angle_grid(AB_GRID_DEG)


def j2_cost(flow, omega_cam, V_cam):
    """Eq. 33: ``sum_i e2_i^2`` (no 1/2), ``V_cam`` in m/s, paper camera axes."""
    e = foe_residual(flow.mu, flow.nu, flow.mu_dot, flow.nu_dot, omega_cam, V_cam)
    return float(e @ e)


def j2_gram_solution(S, R_body_paper):
    """J2's minimiser ``(omega, alpha, beta)`` to Gram-matrix precision: grid, then LM.

    ``S`` (12, 12): :func:`vgraph.frame.gram.foe_gram` of the frame; ``R_body_paper`` (3, 3).
    """
    T = wind_grid_directions(AB_GRID, R_body_paper)
    omega, cost = reduced_costs(S, T)
    k = int(np.argmin(cost))
    direction = wind_direction(R_body_paper)
    res = levenberg_marquardt_normal(lambda x, jac: gram_normal(S, x, jac, direction),
                                     np.concatenate([omega[k], AB_GRID[k]]), **GRAM_LM)
    return res.x


def solve_j2(flow, A, R_body_paper, trim_speed, options):
    """J2 on ``flow`` (finite, at least five features): its :class:`FrameSolution`.

    ``A`` (N, 2, 3): the rotational-flow matrix; ``trim_speed``: ``|V|``, m/s; ``options``:
    :class:`vgraph.frame.options.FrameOptions`.
    """
    mu, nu, md, nd = flow.mu, flow.nu, flow.mu_dot, flow.nu_dot
    rows = foe_rows(mu, nu, md, nd, A)
    x0 = j2_gram_solution(rows.T @ rows, R_body_paper)
    direction = wind_direction(R_body_paper, trim_speed)
    residual = residual_function(mu, nu, md, nd, direction, A=A, rows=rows)
    res = levenberg_marquardt(residual, x0, **options.lm())
    omega = res.x[:3]
    t = orient_forward(direction(res.x[3:], False)[0] / trim_speed, R_body_paper)
    sol = FrameSolution("j2", Status.OK if res.converged else Status.NOT_CONVERGED, len(mu),
                        omega_cam=omega, t_solver=t, t_cam=t, cost=res.cost,
                        converged=res.converged, n_iter=res.n_iter)
    sol.response = linear_response(residual, res.x, direction(res.x[3:], False)[0], mu, nu,
                                   whiten=False, dt_dp=direction(res.x[3:], True)[1])
    return sol
