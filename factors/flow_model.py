"""The optical-flow model of a camera at the centre of gravity (Eqs. 12, 15, 19-24).

Everything here is in the paper's camera axes of one camera (see :mod:`vgraph.factors.frames`):
``omega`` and ``V`` are the camera-axis angular rate and velocity. For the paper's nose camera
``omega = (-r, q, p)`` and ``V = (-w, v, u)``, and the formulas below reduce to Eqs. 15a-15b.
"""
import numpy as np


def rotational_flow_matrix(mu, nu):
    """Per-feature matrix mapping the angular rate to rotational flow (Eqs. 20a-20b).

    Parameters
    ----------
    mu, nu : array, shape (N,)
        Paper image coordinates (up, right), focal length 1.

    Returns
    -------
    A : array, shape (N, 2, 3)
        ``[mu_R, nu_R] = A @ omega``, omega in paper camera axes, rad/s.
    """
    mu = np.asarray(mu, dtype=float)
    nu = np.asarray(nu, dtype=float)
    A = np.empty(mu.shape + (2, 3))
    A[..., 0, 0] = mu * nu
    A[..., 0, 1] = -(1.0 + mu * mu)
    A[..., 0, 2] = nu
    A[..., 1, 0] = 1.0 + nu * nu
    A[..., 1, 1] = -mu * nu
    A[..., 1, 2] = -mu
    return A


def rotational_flow(mu, nu, omega):
    """Rotational optical flow (Eqs. 20a-20b).

    Parameters
    ----------
    mu, nu : array, shape (N,)
        Paper image coordinates.
    omega : array, shape (3,)
        Angular rate, paper camera axes, rad/s.

    Returns
    -------
    mu_R, nu_R : array, shape (N,)
        Rotational flow, 1/s.
    """
    w1, w2, w3 = np.asarray(omega, dtype=float)
    mu = np.asarray(mu, dtype=float)
    nu = np.asarray(nu, dtype=float)
    mu_R = w1 * mu * nu - w2 * (1.0 + mu * mu) + w3 * nu
    nu_R = w1 * (1.0 + nu * nu) - w2 * mu * nu - w3 * mu
    return mu_R, nu_R


def translational_flow(mu, nu, V, depth):
    """Translational optical flow (Eqs. 19a-19b).

    Parameters
    ----------
    mu, nu : array, shape (N,)
        Paper image coordinates.
    V : array, shape (3,)
        Velocity, paper camera axes, m/s.
    depth : array, shape (N,)
        Depth along the optical axis ``d = eta3``, m.

    Returns
    -------
    mu_T, nu_T : array, shape (N,)
        Translational flow, 1/s: ``(V3/d) * (mu - mu_F, nu - nu_F)``.
    """
    v1, v2, v3 = np.asarray(V, dtype=float)
    return (mu * v3 - v1) / depth, (nu * v3 - v2) / depth


def optical_flow(mu, nu, omega, V, depth):
    """Total optical flow (Eqs. 15a-15b, 21a-21b), paper camera axes.

    Returns
    -------
    mu_dot, nu_dot : array, shape (N,)
        Image velocity, 1/s.
    """
    mu_T, nu_T = translational_flow(mu, nu, V, depth)
    mu_R, nu_R = rotational_flow(mu, nu, omega)
    return mu_T + mu_R, nu_T + nu_R


def project(eta):
    """Pinhole projection in paper camera axes (Eq. 4).

    Parameters
    ----------
    eta : array, shape (N, 3)
        Feature positions relative to the camera, paper axes, m.

    Returns
    -------
    mu, nu, depth : array, shape (N,)
    """
    eta = np.asarray(eta, dtype=float)
    return eta[:, 0] / eta[:, 2], eta[:, 1] / eta[:, 2], eta[:, 2]


def feature_velocity(eta, omega, V):
    """Rate of change of a static feature's camera-relative position (Eq. 12).

    Parameters
    ----------
    eta : array, shape (N, 3)
        Feature positions relative to the camera, paper axes, m.
    omega : array, shape (3,)
        Angular rate, paper camera axes, rad/s.
    V : array, shape (3,)
        Velocity, paper camera axes, m/s.

    Returns
    -------
    eta_dot : array, shape (N, 3)
        ``-V - omega x eta``, m/s.
    """
    return -np.asarray(V, dtype=float) - np.cross(np.asarray(omega, dtype=float), eta)
