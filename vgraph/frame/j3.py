"""J3 (Eqs. 36-41): rates and FOE from the FOE collinearity residual alone, no trim speed.

``e3_i`` is bilinear in the rates and the FOE ``t = (mu_F, nu_F, 1)``
(:mod:`vgraph.frame.gram`): the reduced cost is evaluated on a grid of 83 FOE candidates (rings
up to 72 deg off the optical axis, :data:`J3_GRID`), the best starts LM over the five unknowns
in Gram form, and LM on the residuals polishes the result. The sign of the direction comes from
the expansion test (the mirror ``-t`` has the same FOE). Alpha and beta then come from the
parallax step (:func:`vgraph.frame.parallax.fit_foe`) on the translational flow of the rates.
The FOE-plane parametrisation needs ``t3 > 0`` clear of 0 (how far the camera may be tilted:
docs/tuning.md#per-frame-solvers); with noise its accuracy falls with tilt (the unwhitened cost
weighs features by their distance to a far FOE).
"""
import math

import numpy as np

from vgraph.factors.flow_model import rotational_flow_matrix
from vgraph.factors.foe_residual import foe_residual
from vgraph.results import Status

from .directions import PLANE_DT, plane_direction, sign_by_expansion
from .gram import foe_rows, gram_normal_plane, reduced_costs
from .least_squares import levenberg_marquardt, levenberg_marquardt_normal
from .options import GRAM_LM
from .residuals import residual_function
from .solution import FrameSolution
from .uncertainty import linear_response

#: FOE-plane grid for J3: rings at these angles off the optical axis, azimuth counts.
J3_RING_DEG = (0.0, 12.0, 24.0, 36.0, 48.0, 60.0, 72.0)
J3_RING_COUNT = (1, 6, 10, 14, 16, 18, 18)


def _ring_grid():
    pts = []
    for th, n in zip(J3_RING_DEG, J3_RING_COUNT):
        r = np.tan(np.deg2rad(th))
        az = 2 * np.pi * (np.arange(n) + 0.5 * (len(pts) % 2)) / n
        pts.append(np.column_stack([r * np.cos(az), r * np.sin(az)]))
    return np.vstack(pts)


#: The J3 grid of FOE candidates ``(mu_F, nu_F)`` (K, 2).
J3_GRID = _ring_grid()
#: The J3 grid as homogeneous directions and their products (see
#: :func:`vgraph.frame.gram.reduced_costs`).
_J3_T = np.column_stack([J3_GRID, np.ones(len(J3_GRID))])
_J3_TT = (_J3_T[:, :, None] * _J3_T[:, None, :]).reshape(-1, 9)


def j3_cost(flow, omega_cam, mu_F, nu_F):
    """Eqs. 40-41: ``sum_i e3_i^2`` (no 1/2) for rates ``omega_cam`` and FOE ``(mu_F, nu_F)``."""
    e = foe_residual(flow.mu, flow.nu, flow.mu_dot, flow.nu_dot, omega_cam, [mu_F, nu_F, 1.0])
    return float(e @ e)


def solve_j3_step1(mu, nu, mu_dot, nu_dot, A, **lm):
    """J3's rates and FOE: grid, Gram-form LM, then LM on the residuals.

    ``A`` (N, 2, 3): the rotational-flow matrix; ``lm``: the residual-form LM's options.
    Returns its :class:`vgraph.frame.least_squares.LMResult` (``x = (omega, mu_F, nu_F)``,
    iterations of both runs) and the residual function.
    """
    rows = foe_rows(mu, nu, mu_dot, nu_dot, A)
    S = rows.T @ rows  # foe_gram
    omega, cost = reduced_costs(S, _J3_T, _J3_TT)
    k = int(np.argmin(cost))
    x0 = np.concatenate([omega[k], J3_GRID[k]])
    res = levenberg_marquardt_normal(lambda x, jac: gram_normal_plane(S, x, jac), x0,
                                     **GRAM_LM)
    # polish on the residuals themselves: the Gram form squares the conditioning
    residual = residual_function(mu, nu, mu_dot, nu_dot, plane_direction, A=A, rows=rows)
    res2 = levenberg_marquardt(residual, res.x, **lm)
    res2.n_iter += res.n_iter
    return res2, residual


def solve_j3(flow, A, options):
    """J3 on ``flow`` (finite, at least five features): its :class:`FrameSolution` before the
    parallax step. ``A`` (N, 2, 3): the rotational-flow matrix or None;
    ``options``: :class:`vgraph.frame.options.FrameOptions`."""
    mu, nu, md, nd = flow.mu, flow.nu, flow.mu_dot, flow.nu_dot
    A = rotational_flow_matrix(mu, nu) if A is None else A
    res, residual = solve_j3_step1(mu, nu, md, nd, A, **options.lm())
    omega = res.x[:3]
    h = np.array([res.x[3], res.x[4], 1.0])
    t = sign_by_expansion(mu, nu, md, nd, omega, h / math.sqrt(h @ h), A)
    sol = FrameSolution("j3", Status.OK if res.converged else Status.NOT_CONVERGED, len(mu),
                        omega_cam=omega, t_solver=t, cost=res.cost, converged=res.converged,
                        n_iter=res.n_iter)
    sol.response = linear_response(residual, res.x, h, mu, nu, whiten=False, dt_dp=PLANE_DT)
    return sol
