"""The Eq. 38 residuals the per-frame Levenberg-Marquardt runs on, with their Jacobian.

The unknowns are ``x = (omega, p1, p2)``: the rates (paper camera axes, rad/s) and two direction
parameters mapped to ``t`` by a direction function (:mod:`vgraph.frame.directions`). The
residuals are :func:`vgraph.factors.foe_residual.foe_residual`'s, given the frame's
rotational-flow matrix once; unwhitened (J2, J3) their Jacobian is one product with the
bilinear form's rows (:func:`vgraph.frame.gram.foe_rows`), whitened (J1) it is
``foe_residual``'s own.
"""
import numpy as np

from vgraph.factors.flow_model import rotational_flow_matrix
from vgraph.factors.foe_residual import foe_residual

from .gram import foe_rows, kron_jacobian


def residual_function(mu, nu, mu_dot, nu_dot, direction, whiten=False, A=None, rows=None):
    """Eq. 38 residuals over ``x = (omega, p1, p2)``, ``t = direction(p)``, and their Jacobian.

    Parameters
    ----------
    mu, nu, mu_dot, nu_dot : array, shape (N,)
        Features and flow, paper image axes.
    direction : callable
        ``direction(p, jac) -> (t (3,), dt/dp (3, 2))``.
    whiten : bool
        The whitened residual (J1) instead of the homogeneous one (J2, J3).
    A : array, shape (N, 2, 3), optional
        The rotational-flow matrix (built from ``mu, nu`` if not given).
    rows : array, shape (N, 12), optional
        :func:`vgraph.frame.gram.foe_rows` of the frame (unwhitened only; built if not given).

    Returns
    -------
    residual : callable
        ``residual(x, jac) -> (e (N,), de/dx (N, 5) or None)``. The last evaluation with the
        Jacobian is kept: asked again at the same ``x`` (as
        :func:`vgraph.frame.uncertainty.linear_response` does at the solution) it is returned,
        not recomputed.
    """
    A = rotational_flow_matrix(mu, nu) if A is None else A
    if rows is None and not whiten:
        rows = foe_rows(mu, nu, mu_dot, nu_dot, A)
    last = {}

    def residual(x, jac):
        x = np.asarray(x, dtype=float)
        key = x.tobytes()
        if jac and last.get("x") == key:
            return last["e"], last["J"]
        t, dt = direction(x[3:], jac)
        if not whiten:
            e = foe_residual(mu, nu, mu_dot, nu_dot, x[:3], t, A=A)
            if not jac:
                return e, None
            # e is bilinear, e = rows @ kron(t, w) with w = (1, -omega): one product gives
            # de/dx = rows @ d kron(t, w) / dx
            J = rows @ kron_jacobian(t, dt, np.array([1.0, -x[0], -x[1], -x[2]]))
        else:
            H = [None, None] if jac else None
            with np.errstate(divide="ignore", invalid="ignore"):
                e = foe_residual(mu, nu, mu_dot, nu_dot, x[:3], t, H=H, whiten=True, A=A)
            if not jac:
                return e, None
            J = np.concatenate([H[0], H[1] @ dt], axis=1)
        last.update(x=key, e=e, J=J)
        return e, J
    return residual
