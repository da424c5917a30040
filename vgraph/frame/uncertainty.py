"""Per-frame uncertainty: the solution's linear response to the flow, rate and wind sigmas.

The flow noise is taken independent per feature and component, its variance estimated from the
frame's own residuals (the whitened Eq. 38 residual, flow perpendicular to the ray from the FOE,
over ``N - 5`` degrees of freedom). Rates: ``sigma^2 (J^T J)^-1`` of J1's whitened cost; for the
unwhitened J2/J3 residuals, whose noise grows with the distance from the FOE, its sandwich form
``sigma^2 G G^T`` (``G`` the Gauss-Newton response of the solution to the flow,
:func:`linear_response`); rotated to body axes. Alpha, beta: J2's own direction unknowns; J1,
J3: the parallax step's direction, which responds to the flow directly and through the rates
(``T = flow - A omega``), carried to alpha, beta with the Jacobian of
``wind_angles_from_velocity`` (:func:`wind_angle_jacobian`).

That linearisation treats the measured translational flow as if it were exact in the Jacobian;
where it is mostly noise it claims information noise does not carry (the claimed sigma then
shrinks with the number of features even for pure rotation). So the reported sigma is the
larger of it and an information bound with that noise bias removed (:func:`wind_sigma_bound`),
which is infinite when what is left is not clearly (:data:`NULL_INFO_Z` standard deviations)
above what noise alone gives. How well the sigmas predict the spread:
docs/tuning.md#per-frame-solvers.
J2 and J3 (unwhitened costs) are also biased by noise; the first-order bias is in
``FrameSolution.bias_wind`` (diagnostic only: it is neither removed nor used for the status).
"""
import math

import numpy as np

from vgraph.factors.flow_model import rotational_flow_matrix

from .least_squares import solve_small
from .parallax import foe_sensitivity, symmetric_eig2, tangent_basis

#: Direction information is counted only beyond this many standard deviations of what flow
#: noise alone would show (see :func:`wind_sigma_bound`).
NULL_INFO_Z = 2.0
#: Features closer than this to the FOE (normalised image units, ~6 deg) count less in the
#: information bound (see :func:`wind_sigma_bound`).
BOUND_FOE_RADIUS = 0.1


def linear_response(residual, x, t, mu, nu, whiten, dt_dp=None):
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


def wind_angle_jacobian(d):
    """Jacobian (2, 3) of :func:`vgraph.factors.frames.wind_angles_from_velocity` at the unit
    body-axis direction ``d`` (3,): rows alpha, beta (rad per unit of ``d``)."""
    u, v, w = (float(c) for c in d)
    uw2 = u * u + w * w
    s = math.sqrt(uw2)
    return np.array([[-w / uw2, 0.0, u / uw2], [-(v * u) / s, (1.0 - v * v) / s, -(v * w) / s]])


def add_uncertainty(sol, R, mu, nu, mu_T, nu_T, A):
    """Fill ``sol``'s (a :class:`vgraph.frame.solution.FrameSolution`) sigmas and covariances:
    rates always, alpha/beta where ``sol.t_cam`` is set. ``R`` (3, 3): ``R_body_paper``;
    ``mu_T, nu_T`` (N,): the translational flow at ``sol.omega_cam``.

    The flow noise is taken independent per feature and component with the variance estimated
    from the frame's own residuals (:func:`linear_response`); every covariance is that
    variance times ``K K^T``, ``K`` the first-order response of the quantity to the flow. For
    the rates this is ``sigma^2 (J^T J)^-1`` of the whitened cost (J1) or its heteroscedastic
    (sandwich) form for the unwhitened Eq. 38 residuals (J2, J3). J1 and J3 take alpha, beta
    from the parallax step: its direction responds to the flow directly and through the rates
    (``T = flow - A omega``, Eqs. 27-28), both included. ``A`` (N, 2, 3): the features'
    rotational-flow matrix.
    """
    resp = sol.response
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
    """Alpha/beta part of :func:`add_uncertainty`."""
    resp = sol.response
    if sol.method == "j2":
        K = G[3:]  # its unknowns are alpha, beta themselves
        bias = resp["bias"][3:]
    else:
        B, K_mu, K_nu, b_par = foe_sensitivity(mu, nu, mu_T, nu_T, sol.t_cam, sol.foe_info,
                                               sigma_flow=math.sqrt(s2))
        K_om = -(K_mu @ A[:, 0, :] + K_nu @ A[:, 1, :])
        K = np.hstack([K_mu, K_nu]) + K_om @ G[:3]
        Jw = wind_angle_jacobian(R @ sol.t_cam) @ R @ B
        K = Jw @ K
        bias = Jw @ (b_par + K_om @ resp["bias"][:3])
    sol.bias_wind = bias
    cov = s2 * (K @ K.T)
    sol.cov_wind = cov
    sig = np.sqrt(np.clip(cov.diagonal(), 0, None))
    # the bound at both of the method's direction estimates (its own and the parallax
    # step's), the larger kept: where the two disagree the frame does not fix the direction
    if sol.method != "j2" and np.isfinite(sol.t_solver).all():
        bound = wind_sigma_bound(mu, nu, mu_T, nu_T, sol.omega_cam,
                                  np.stack([sol.t_cam, sol.t_solver]), R, s2, A).max(axis=0)
    else:
        bound = wind_sigma_bound(mu, nu, mu_T, nu_T, sol.omega_cam, sol.t_cam, R, s2, A)
    sig = np.maximum(sig, bound)
    sig[~np.isfinite(sig)] = np.inf
    sol.sigma_alpha, sol.sigma_beta = (float(x) for x in sig)


def wind_sigma_bound(mu, nu, mu_T, nu_T, omega, t, R, s2, A=None):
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
        Jw = np.array([wind_angle_jacobian(d) for d in T @ R.T]) @ R @ B
        JV = Jw @ evecs
        var = s2 * (JV * JV / evals[:, None, :]).sum(axis=2)
    ok = (evals > NULL_INFO_Z * null_sd).all(axis=1)
    out = np.where(ok[:, None], np.sqrt(np.maximum(var, 0.0)), np.inf)
    return out[0] if single else out
