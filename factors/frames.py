"""Camera, body and NED axes, the attitude's Euler angles, and the wind-axis angles.

Attitude: Euler angles 3-2-1 (yaw ``psi``, pitch ``theta``, roll ``phi``) from NED to body axes
(x nose, y right wing, z down), Eq. 2; :func:`rotation_ned_from_body` is the one place they
become a rotation. Two camera conventions meet here:

* OpenCV's (files, users): x right, y down, z along the optical axis.
* The paper's (Eq. 11, internal): c1 up, c2 right, c3 along the optical axis, with normalised
  image coordinates ``mu = eta1/eta3`` (up) and ``nu = eta2/eta3`` (right).

A camera mounted with ``R_body_camera`` (columns: OpenCV camera axes in body axes) has the paper
frame ``R_body_paper = R_body_camera @ CV_FROM_PAPER``. Every estimator works in the paper frame
of its camera and reports body quantities through this module.
"""
import numpy as np

#: ``eta_cv = CV_FROM_PAPER @ eta_paper``: paper up is OpenCV -y, paper right is OpenCV +x.
CV_FROM_PAPER = np.array([[0.0, 1.0, 0.0],
                          [-1.0, 0.0, 0.0],
                          [0.0, 0.0, 1.0]])

#: ``R_body_camera`` of a camera looking out of the nose (OpenCV axes), as in the paper.
R_BODY_CAMERA_NOSE = np.array([[0.0, 0.0, 1.0],
                               [1.0, 0.0, 0.0],
                               [0.0, 1.0, 0.0]])


def is_rotation(R, tol=1e-6):
    """True if ``R`` is a proper rotation matrix.

    Parameters
    ----------
    R : array, shape (3, 3)
    tol : float
        Tolerance on ``R^T R - I`` and on ``det R - 1``.
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        return False
    return bool(np.allclose(R.T @ R, np.eye(3), atol=tol) and abs(np.linalg.det(R) - 1.0) < tol)


def nearest_rotation(R):
    """The rotation matrix nearest to ``R`` (Frobenius norm): ``U @ Vt`` of its SVD.

    For matrices already near a rotation (e.g. printed with a few digits), shape (3, 3).
    """
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


def rotation_ned_from_body(phi, theta, psi):
    """Direction cosines from body to NED axes for Euler angles 3-2-1 (Eq. 2).

    Parameters
    ----------
    phi, theta, psi : float or array, broadcastable shapes
        Roll, pitch, yaw, rad (the 3-2-1 sequence from NED to body).

    Returns
    -------
    R_ned_body : array, shape (..., 3, 3)
        ``Rz(psi) @ Ry(theta) @ Rx(phi)``: ``v_ned = R_ned_body @ v_body``; shape (3, 3) for
        scalar angles.
    """
    phi, theta, psi = np.broadcast_arrays(*(np.asarray(a, dtype=float)
                                            for a in (phi, theta, psi)))
    cf, sf, ct, st, cp, sp = (np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta),
                              np.cos(psi), np.sin(psi))
    R = np.empty(phi.shape + (3, 3))
    R[..., 0, 0] = ct * cp
    R[..., 0, 1] = sf * st * cp - cf * sp
    R[..., 0, 2] = cf * st * cp + sf * sp
    R[..., 1, 0] = ct * sp
    R[..., 1, 1] = sf * st * sp + cf * cp
    R[..., 1, 2] = cf * st * sp - sf * cp
    R[..., 2, 0] = -st
    R[..., 2, 1] = sf * ct
    R[..., 2, 2] = cf * ct
    return R


def euler_from_rotation_ned_body(R_ned_body):
    """Euler angles 3-2-1 of a body-to-NED rotation; inverse of :func:`rotation_ned_from_body`.

    Parameters
    ----------
    R_ned_body : array, shape (..., 3, 3)

    Returns
    -------
    phi, theta, psi : array, shape (...)
        Roll and yaw in [-pi, pi], pitch in [-pi/2, pi/2], rad.
    """
    R = np.asarray(R_ned_body, dtype=float)
    phi = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    theta = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    psi = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return phi, theta, psi


def body_from_paper(R_body_camera):
    """Rotation from the paper's camera axes to body axes.

    Parameters
    ----------
    R_body_camera : array, shape (3, 3)
        Columns are the OpenCV camera axes (x right, y down, z optical) in body axes.

    Returns
    -------
    R_body_paper : array, shape (3, 3)
        Columns are the paper's camera axes (up, right, optical) in body axes.
    """
    return np.asarray(R_body_camera, dtype=float) @ CV_FROM_PAPER


def paper_from_normalised_cv(xn, yn):
    """Paper image coordinates from undistorted normalised OpenCV coordinates.

    Parameters
    ----------
    xn, yn : array, shape (N,)
        Normalised OpenCV coordinates (x right, y down), focal length 1.

    Returns
    -------
    mu, nu : array, shape (N,)
        Paper coordinates: ``mu`` up, ``nu`` right.
    """
    return -np.asarray(yn, dtype=float), np.asarray(xn, dtype=float)


def normalised_cv_from_paper(mu, nu):
    """Inverse of :func:`paper_from_normalised_cv`: returns ``(xn, yn)``."""
    return np.asarray(nu, dtype=float), -np.asarray(mu, dtype=float)


def wind_angles_from_velocity(V_body):
    """Angle of attack and sideslip from a body-axis velocity.

    Parameters
    ----------
    V_body : array, shape (3,) or (N, 3)
        Body velocity (u, v, w), any positive scale.

    Returns
    -------
    alpha, beta : float or array, shape (N,)
        ``alpha = atan2(w, u)``, ``beta = asin(v / |V|)``, rad.
    """
    V = np.asarray(V_body, dtype=float)
    u, v, w = V[..., 0], V[..., 1], V[..., 2]
    speed = np.linalg.norm(V, axis=-1)
    return np.arctan2(w, u), np.arcsin(np.clip(v / speed, -1.0, 1.0))


def velocity_direction_from_wind_angles(alpha, beta, H=None):
    """Unit body-axis velocity direction from the wind-axis angles.

    Parameters
    ----------
    alpha, beta : float
        Angle of attack and sideslip, rad.
    H : list, optional
        If given, ``H[0]`` is set to the Jacobian, shape (3, 2), w.r.t. ``(alpha, beta)``.

    Returns
    -------
    d : array, shape (3,)
        ``(cos a cos b, sin b, sin a cos b)``, body axes.
    """
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    d = np.array([ca * cb, sb, sa * cb])
    if H is not None:
        H[0] = np.array([[-sa * cb, -ca * sb],
                         [0.0, cb],
                         [ca * cb, -sa * sb]])
    return d


def foe_from_direction(t):
    """Focus of expansion ``(mu_F, nu_F)`` of a translation direction in paper camera axes (Eq. 22).

    Parameters
    ----------
    t : array, shape (3,) or (N, 3)
        Translation direction, paper camera axes. ``t[..., 2]`` must be non-zero.
    """
    t = np.asarray(t, dtype=float)
    return t[..., 0] / t[..., 2], t[..., 1] / t[..., 2]


def wind_angles_from_foe(mu_F, nu_F):
    """Wind-axis angles from the FOE of a nose-mounted camera (Eq. 31).

    ``alpha = -atan(mu_F)``, ``beta = atan(nu_F / sqrt(1 + mu_F^2))``, rad.
    """
    return -np.arctan(mu_F), np.arctan(nu_F / np.sqrt(1.0 + np.square(mu_F)))
