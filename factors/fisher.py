"""Fisher information of one frame's flow: the per-frame Cramér-Rao bound's measurement maths.

The per-frame model, in the paper's camera axes and normalised image units: feature ``i`` at
its true position ``p_i = (mu_i, nu_i)`` moves with

    f_i = A(p_i) omega + lam_i g_i(t),      g_i = (mu_i t3 - t1, nu_i t3 - t2),

``omega`` the camera-axis rate (rad/s), ``t`` the unit translation direction and
``lam_i = |V| / d_i`` (1/s) the feature's scaled inverse depth (a nuisance). A tracker measures
the flow with noise ``sigma_flow`` per component (central differences of positions with noise
``sigma_position``: ``sigma_flow = sigma_position / (sqrt(2) dt)``) and the position itself with
noise ``sigma_position``, independent of the flow's for a central difference (the middle
sample does not enter it). An estimator evaluates the model at the measured, noisy position
(errors in variables): to first order the position noise then adds ``D_i n_p`` to the flow's,
``D_i = d f_i / d p_i``, so each feature's flow has covariance

    Sigma_i = sigma_flow^2 I + sigma_position^2 D_i D_i^T.

Eliminating ``lam_i`` (Schur complement; for ``Sigma_i = sigma^2 I`` it leaves the flow across
the ray from the FOE, the whitened Eq. 38 residual) gives feature ``i``'s information on
``(omega, direction)``; their sum is the frame's (:func:`frame_information`). The bound is that
of Gaussian noise of the same covariance (uniform pixel noise has no finite Fisher information;
least-squares estimators see only its variance, to first order).
"""
import numpy as np

from .flow_model import rotational_flow_matrix


def rotational_flow_position_jacobian(mu, nu, omega):
    """``d (A(p) omega) / d p`` per feature: how the rotational flow changes with position.

    Parameters
    ----------
    mu, nu : array, shape (N,)
        Paper image coordinates.
    omega : array, shape (3,)
        Angular rate, paper camera axes, rad/s.

    Returns
    -------
    array, shape (N, 2, 2)
        Rows ``(mu_R, nu_R)``, columns ``(mu, nu)``, 1/s.
    """
    w1, w2, w3 = np.asarray(omega, dtype=float)
    mu = np.asarray(mu, dtype=float)
    nu = np.asarray(nu, dtype=float)
    D = np.empty(mu.shape + (2, 2))
    D[..., 0, 0] = w1 * nu - 2.0 * w2 * mu
    D[..., 0, 1] = w1 * mu + w3
    D[..., 1, 0] = -w2 * nu - w3
    D[..., 1, 1] = 2.0 * w1 * nu - w2 * mu
    return D


def flow_position_jacobian(mu, nu, omega, t, lam):
    """``D_i = d f_i / d p_i``: the model flow's change with the feature's position.

    Rotational part :func:`rotational_flow_position_jacobian` plus the translational
    ``lam_i t3 I`` (``d g_i / d p_i = t3 I``).

    Parameters
    ----------
    mu, nu : array, shape (N,)
    omega : array, shape (3,)
        Paper camera axes, rad/s.
    t : array, shape (3,)
        Unit translation direction, paper camera axes.
    lam : array, shape (N,)
        ``|V| / d_i``, 1/s.

    Returns
    -------
    array, shape (N, 2, 2), 1/s.
    """
    D = rotational_flow_position_jacobian(mu, nu, omega)
    s = np.asarray(lam, dtype=float) * float(t[2])
    D[..., 0, 0] += s
    D[..., 1, 1] += s
    return D


def feature_flow_covariance(mu, nu, omega, t, lam, sigma_flow, sigma_position=0.0):
    """Each feature's effective flow covariance ``Sigma_i`` (see the module docstring).

    Returns
    -------
    array, shape (N, 2, 2), 1/s^2.
    """
    n = np.asarray(mu).shape[0]
    S = np.zeros((n, 2, 2))
    S[:, 0, 0] = S[:, 1, 1] = float(sigma_flow) ** 2
    if sigma_position:
        D = flow_position_jacobian(mu, nu, omega, t, lam)
        S += float(sigma_position) ** 2 * D @ np.swapaxes(D, 1, 2)
    return S


def whitened_residual_variance(mu, nu, omega, t, lam, sigma_flow, sigma_position=0.0):
    """Variance of each feature's whitened Eq. 38 residual (flow across the ray from the FOE).

    ``sigma_flow^2 + sigma_position^2 |n_i^T D_i|^2``, ``n_i`` the unit normal of the ray from
    the FOE, ``D_i`` :func:`flow_position_jacobian`: the weights of the maximum-likelihood
    per-frame cost (errors in variables to first order).

    Returns
    -------
    array, shape (N,), 1/s^2.
    """
    mu = np.asarray(mu, dtype=float)
    nu = np.asarray(nu, dtype=float)
    var = np.full(mu.shape, float(sigma_flow) ** 2)
    if not sigma_position:
        return var
    g1, g2 = mu * t[2] - t[0], nu * t[2] - t[1]
    gn = np.maximum(np.hypot(g1, g2), 1e-300)
    n1, n2 = g2 / gn, -g1 / gn
    D = flow_position_jacobian(mu, nu, omega, t, lam)
    h1 = n1 * D[:, 0, 0] + n2 * D[:, 1, 0]
    h2 = n1 * D[:, 0, 1] + n2 * D[:, 1, 1]
    return var + float(sigma_position) ** 2 * (h1 * h1 + h2 * h2)


def frame_information(mu, nu, omega, t, lam, B, sigma_flow, sigma_position=0.0):
    """Fisher information of one frame on ``(omega, direction)``, inverse depths eliminated.

    Parameters
    ----------
    mu, nu : array, shape (N,)
        True feature positions, paper image axes.
    omega : array, shape (3,)
        True angular rate, paper camera axes, rad/s.
    t : array, shape (3,)
        True unit translation direction, paper camera axes.
    lam : array, shape (N,)
        True ``|V| / d_i``, 1/s (``d_i`` the depth along the optical axis).
    B : array, shape (3, 2)
        Orthonormal tangent basis at ``t``: the direction's two coordinates,
        ``t' = normalise(t + B delta)``.
    sigma_flow : float
        Flow noise per component, 1/s.
    sigma_position : float
        Position noise per component, normalised image units (0: flow noise only).

    Returns
    -------
    array, shape (5, 5)
        Information on ``(omega (rad/s), delta (rad))``, summed over the features; each
        feature's ``J^T (Sigma^-1 - Sigma^-1 g g^T Sigma^-1 / g^T Sigma^-1 g) J``.
    """
    mu = np.asarray(mu, dtype=float)
    nu = np.asarray(nu, dtype=float)
    lam = np.asarray(lam, dtype=float)
    t = np.asarray(t, dtype=float)
    A = rotational_flow_matrix(mu, nu)                              # (N, 2, 3)
    n = mu.size
    dg = np.zeros((n, 2, 3))                                        # d g / d t
    dg[:, 0, 0] = dg[:, 1, 1] = -1.0
    dg[:, 0, 2], dg[:, 1, 2] = mu, nu
    J = np.concatenate([A, lam[:, None, None] * (dg @ B)], axis=2)  # (N, 2, 5)
    g = np.stack([mu * t[2] - t[0], nu * t[2] - t[1]], axis=1)      # (N, 2)
    S = feature_flow_covariance(mu, nu, omega, t, lam, sigma_flow, sigma_position)
    Si = np.linalg.inv(S)
    Sg = np.einsum("nij,nj->ni", Si, g)
    gSg = np.maximum(np.einsum("ni,ni->n", g, Sg), 1e-300)
    W = Si - Sg[:, :, None] * Sg[:, None, :] / gSg[:, None, None]
    return np.einsum("nai,nab,nbj->ij", J, W, J)
