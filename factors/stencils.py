"""What a finite-difference flow measures of time-varying rates (the stencil's rate average).

A feature's flow at frame ``k`` is a difference of its track positions, ``sum_j w_j x(tau_j)``
with ``sum_j w_j = 0`` (times ``tau_j`` relative to ``t_k``), so it equals
``sum_j w_j * integral_0^tau_j xdot(s) ds``: a weighted average of the instantaneous flow over
the stencil, not the flow at ``t_k``. To first order in the flow's dependence on the rates the
rates it measures are the same average of ``omega(s)``. With ``omega`` the Lagrange polynomial
through its values at the stencil's own times that average is ``sum_i c_i omega(tau_i)``
(:func:`stencil_rate_coefficients`): Simpson's ``(1, 4, 1) / 6`` for the 3-point central
difference, ``(2, 2, -1) / 3`` for the one-sided ``(-3, 4, -1) / (2 dt)``.
"""
import numpy as np


def stencil_rate_coefficients(tau, weights):
    """Coefficients on the rates at a stencil's times of the rates its difference measures.

    Parameters
    ----------
    tau : array, shape (M,)
        The stencil's sample times relative to the frame's, s; distinct, uneven steps allowed.
    weights : array, shape (M,)
        The difference's weights on the positions at those times, 1/s (they sum to zero for a
        derivative).

    Returns
    -------
    c : array, shape (M,)
        ``sum_i c_i omega(tau_i) = sum_j w_j * integral_0^tau_j omega(s) ds`` for every
        polynomial ``omega`` of degree ``M - 1`` (the Lagrange polynomial through the knots
        ``tau``), dimensionless; they sum to ``sum_j w_j tau_j`` (1 for a derivative exact on
        lines).
    """
    tau = np.asarray(tau, dtype=float)
    w = np.asarray(weights, dtype=float)
    if tau.ndim != 1 or tau.shape != w.shape or tau.size < 1:
        raise ValueError("tau and weights must be 1-D arrays of one length")
    if not (np.all(np.isfinite(tau)) and np.all(np.isfinite(w))):
        raise ValueError("tau and weights must be finite")
    if len(np.unique(tau)) != tau.size:
        raise ValueError("a stencil's times must be distinct")
    scale = float(np.max(np.abs(tau))) or 1.0   # conditioning: powers of tau / scale
    u = tau / scale
    m = np.arange(tau.size)
    # L_i(s) = sum_m A[m, i] (s / scale)^m, A the inverse of the Vandermonde matrix V[i, m] = u_i^m
    A = np.linalg.inv(u[:, None] ** m[None, :])
    # integral_0^tau_j (s / scale)^m ds = scale * u_j^(m + 1) / (m + 1)
    integrals = scale * u[:, None] ** (m + 1)[None, :] / (m + 1)[None, :]   # (j, m)
    return (w @ integrals) @ A
