"""A small dense Levenberg-Marquardt for problems with a few unknowns (numpy only).

The core works on the normal equations: the caller returns the cost ``sum r^2``, the gradient
half ``g = J^T r`` and the Gauss-Newton matrix ``H = J^T J``. That lets a caller who has reduced
its data to a small Gram matrix (the per-frame FOE solvers do) run every iteration at a cost
independent of the number of features. :func:`levenberg_marquardt` wraps the usual residual +
Jacobian form. :func:`solve_small` and :func:`eigh_small` are ``np.linalg.solve`` and
``np.linalg.eigh`` for the many tiny systems of a frame, without their per-call overhead.
"""
import math
from dataclasses import dataclass

import numpy as np


@dataclass
class LMResult:
    """Outcome of a Levenberg-Marquardt run.

    Attributes
    ----------
    x : array, shape (n,)
        Final unknowns.
    cost : float
        ``sum r^2`` at ``x``.
    H : array, shape (n, n)
        ``J^T J`` at ``x`` (Gauss-Newton information, unscaled).
    g : array, shape (n,)
        ``J^T r`` at ``x``.
    n_iter : int
        Iterations (Jacobian evaluations).
    converged : bool
        A tolerance was met (False: the iteration limit was reached).
    reason : str
        Which test stopped the run.
    """

    x: np.ndarray
    cost: float
    H: np.ndarray
    g: np.ndarray
    n_iter: int
    converged: bool
    reason: str


def _gradient_small(cost, g, H, gtol):
    """MINPACK-style test: every Jacobian column nearly orthogonal to the residual."""
    if cost <= 0.0:
        return True
    scale = np.sqrt(np.maximum(H.diagonal(), 1e-300) * cost)
    return bool((np.abs(g) / scale).max() <= gtol)


try:
    # the gufuncs behind np.linalg.solve and eigh: their Python wrappers' checks cost most of a
    # tiny solve (docs/tuning.md#per-frame-solvers), and LM solves two or more per iteration.
    # numpy-private, hence probed here (test_least_squares_without_numpy_gufuncs,
    # test_solve_small_matches_numpy_solve)
    from numpy.linalg._umath_linalg import eigh_lo as _eigh_lo, solve as _solve, solve1 as _solve1
    _solve1(np.eye(2), np.ones(2), signature="dd->d")
    _solve(np.eye(2), np.ones((2, 1)), signature="dd->d")
    _eigh_lo(np.eye(2), signature="d->dd")
    #: True when numpy's linalg gufuncs were found and :func:`solve_small`, :func:`eigh_small`
    #: call them; False: plain ``np.linalg`` (set it False to use that path anyway).
    USE_GUFUNCS = True
except (ImportError, AttributeError, TypeError):  # pragma: no cover - other numpy versions
    USE_GUFUNCS = False


def solve_small(a, b):
    """``np.linalg.solve(a, b)`` for small systems, NaN where ``a`` is singular.

    Same LAPACK routine and result as :func:`numpy.linalg.solve` (``a`` (..., n, n); ``b``
    (n,) a vector, else (..., n, k)), without its per-call checks; a singular system
    gives NaNs (that system only, in a stack; the whole stack where numpy lacks the gufuncs)
    instead of ``LinAlgError``: call it inside ``np.errstate(invalid="ignore")`` to keep that
    quiet.
    """
    if USE_GUFUNCS:
        if np.ndim(b) == 1:
            return _solve1(a, b, signature="dd->d")
        return _solve(a, b, signature="dd->d")
    try:
        return np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        sa, sb = np.shape(a), np.shape(b)
        shape = (np.broadcast_shapes(sa[:-2], ()) + sa[-1:] if len(sb) == 1
                 else np.broadcast_shapes(sa[:-2], sb[:-2]) + sb[-2:])
        return np.full(shape, np.nan)


def eigh_small(a):
    """``np.linalg.eigh(a)`` (lower triangle; ascending eigenvalues, eigenvectors in columns)
    for small symmetric ``a`` (..., n, n), without its per-call checks; NaN where
    LAPACK does not converge (call it inside ``np.errstate(invalid="ignore")`` to keep that
    quiet) instead of ``LinAlgError``."""
    if USE_GUFUNCS:
        return _eigh_lo(a, signature="d->dd")
    try:
        return np.linalg.eigh(a)
    except np.linalg.LinAlgError:  # pragma: no cover
        return np.full(np.shape(a)[:-1], np.nan), np.full(np.shape(a), np.nan)


def levenberg_marquardt_normal(normal, x0, *, max_iter=100, gtol=1e-10, xtol=1e-12,
                               ftol=1e-14, lambda0=1e-4, max_lambda=1e12):
    """Minimise ``sum r(x)^2`` given its normal equations.

    Parameters
    ----------
    normal : callable
        ``normal(x, jac) -> (cost, g, H)`` with ``cost = sum r^2``, ``g = J^T r`` (shape (n,)) and
        ``H = J^T J`` (shape (n, n)); when ``jac`` is False only ``cost`` is used (``g``, ``H`` may
        be None). A non-finite cost marks ``x`` as infeasible (the step is rejected).
    x0 : array, shape (n,)
        Starting point.
    max_iter : int
        Limit on iterations; each ends with an accepted step (the rejected, more damped trial
        steps within one are not counted).
    gtol : float
        Stop when ``max_j |g_j| / sqrt(H_jj * cost) <= gtol`` (cosine of residual and column j).
    xtol : float
        Stop when an accepted step satisfies ``|dx| <= xtol * (|x| + xtol)``.
    ftol : float
        Stop when the undamped Gauss-Newton step predicts a decrease below ``ftol * cost``:
        nothing is left to gain at machine precision (``reason`` ``"ftol"``).
    lambda0, max_lambda : float
        Initial and largest damping (relative to ``diag(H)``). Reaching ``max_lambda`` means no
        step reduces the cost: the run stops, not converged (``reason`` ``"no_decrease"``).

    Returns
    -------
    LMResult
    """
    x = np.array(x0, dtype=float)
    cost, g, H = normal(x, True)
    if not np.isfinite(cost):
        return LMResult(x, float(cost), H, g, 0, False, "infeasible_start")
    lam = lambda0
    eye = np.eye(x.size)
    # singular systems give NaN steps (rejected like infeasible ones), quietly
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for it in range(1, max_iter + 1):
            if _gradient_small(cost, g, H, gtol):
                return LMResult(x, cost, H, g, it - 1, True, "gtol")
            h = H.diagonal()
            d = np.maximum(h, 1e-12 * max(h.max(), 1e-300))
            minus_g = -g
            dx_gn = solve_small(H, minus_g)
            # cost(x + dx) ~ cost + 2 g.dx + dx' H dx for the Gauss-Newton model
            predicted = -(2.0 * float(g @ dx_gn) + float(dx_gn @ H @ dx_gn))
            if math.isfinite(predicted) and predicted <= ftol * cost:
                return LMResult(x, cost, H, g, it - 1, True, "ftol")
            D = d * eye
            while True:
                dx = solve_small(H + lam * D, minus_g)
                dx2 = float(dx @ dx)  # finite exactly when dx is (short of overflow)
                if math.isfinite(dx2):
                    x_new = x + dx
                    cost_new = normal(x_new, False)[0]
                    if math.isfinite(cost_new) and cost_new <= cost:
                        break
                lam *= 10.0
                if lam > max_lambda:
                    return LMResult(x, cost, H, g, it, False, "no_decrease")
            small_step = math.sqrt(dx2) <= xtol * (math.sqrt(x @ x) + xtol)
            x = x_new
            cost, g, H = normal(x, True)
            lam = max(lam * 0.1, 1e-12)
            if small_step:
                return LMResult(x, cost, H, g, it, True, "xtol")
    return LMResult(x, cost, H, g, max_iter, False, "max_iter")


def levenberg_marquardt(residual, x0, **kwargs):
    """Minimise ``sum r(x)^2`` given residuals and their Jacobian.

    Parameters
    ----------
    residual : callable
        ``residual(x, jac) -> (r, J)``, ``r`` shape (m,), ``J`` shape (m, n) (None if not ``jac``).
    x0 : array, shape (n,)
    **kwargs
        Passed to :func:`levenberg_marquardt_normal`.

    Returns
    -------
    LMResult
    """
    def normal(x, jac):
        r, J = residual(x, jac)
        cost = float(r @ r)
        if not jac:
            return cost, None, None
        return cost, J.T @ r, J.T @ J

    return levenberg_marquardt_normal(normal, x0, **kwargs)
