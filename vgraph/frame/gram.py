"""The bilinear form of Eq. 38: residual rows, Gram matrix, reduced costs, normal equations.

``e3_i`` (and J2's ``e2_i``) is bilinear in the direction ``t`` and the rates: with
``w = (1, -omega)``, ``e = R @ kron(t, w)``, ``R`` (N x 12) built from the data once
(:func:`foe_rows`). The cost ``sum e^2 = kron(t, w)^T S kron(t, w)`` then needs only the
12 x 12 Gram matrix ``S = R^T R`` (:func:`foe_gram`), and every later operation costs nothing per
feature: for a fixed direction the best rates are a 3 x 3 linear solve (:func:`reduced_costs`,
batched over a grid of directions), and LM runs on the normal equations of ``S``
(:func:`gram_normal`).
"""
import math

import numpy as np

from vgraph.factors.flow_model import rotational_flow_matrix

from .least_squares import solve_small


def foe_gram(mu, nu, mu_dot, nu_dot, A=None):
    """Gram matrix ``S`` with ``sum_i e_i(omega, t)^2 = kron(t, w)^T S kron(t, w)``.

    ``e_i`` is the homogeneous Eq. 38 residual of
    :func:`vgraph.factors.foe_residual.foe_residual` and ``w = (1, -omega)``. Built in one pass
    over the features; shape (12, 12). ``A`` (N, 2, 3): the rotational-flow matrix of the
    features, if already built.
    """
    R = foe_rows(mu, nu, mu_dot, nu_dot, A)
    return R.T @ R


def foe_rows(mu, nu, mu_dot, nu_dot, A=None):
    """``R`` (N, 12) with ``e = R @ kron(t, w)``, the Eq. 38 residuals (see :func:`foe_gram`).

    ``mu, nu, mu_dot, nu_dot`` (N,): features and flow, paper image axes; ``A`` (N, 2, 3) their
    rotational-flow matrix, if already built.
    """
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


def reduced_costs(S, T, TT=None):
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


def gram_normal(S, x, jac, direction):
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
    D = kron_jacobian(t, dt, w)
    return cost, D.T @ Sk, D.T @ (S @ D)


def kron_jacobian(t, dt, w):
    """``d kron(t, w) / d (omega, p)`` (12, 5) for ``w = (1, -omega)``, ``dt = dt/dp`` (3, 2)."""
    # d k / d omega_m = kron(t, -e_(m+1)); d k / d p_q = kron(dt[:, q], w)
    D = np.empty((3, 4, 5))
    D[:, :, :3] = np.multiply.outer(-t, _EYE34)
    D[:, :, 3:] = np.multiply.outer(dt, w).transpose(0, 2, 1)
    return D.reshape(12, 5)


def gram_normal_plane(S, x, jac):
    """:func:`gram_normal` for :func:`vgraph.frame.directions.plane_direction` (J3).

    The same arithmetic with the direction's constant Jacobian written in; kept for speed (it
    runs every Gram-form LM iteration of every J3 frame); test_gram_normal_plane_equals_generic
    pins the two together.
    """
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
