"""The flow model (Eqs. 12, 15, 19-24) against finite differences of simulated projections, and
the axis conventions of :mod:`vgraph.factors.frames`."""
import numpy as np
import pytest

from vgraph.factors import flow_model as fm
from vgraph.factors import frames


def _rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _expm_so3(phi):
    theta = np.linalg.norm(phi)
    K = np.array([[0, -phi[2], phi[1]], [phi[2], 0, -phi[0]], [-phi[1], phi[0], 0]])
    if theta < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(theta) / theta * K + (1 - np.cos(theta)) / theta**2 * K @ K


@pytest.mark.parametrize("seed", range(5))
def test_optical_flow_matches_finite_differences_of_projection(seed):
    rng = np.random.default_rng(seed)
    R_body_camera = _rotation(rng)
    R_bp = frames.body_from_paper(R_body_camera)
    omega_b = rng.normal(scale=1.0, size=3)
    V_b = rng.normal(scale=50.0, size=3)
    # Static world points placed in front of the camera at time 0.
    eta0 = np.column_stack([rng.uniform(-1, 1, 50), rng.uniform(-1, 1, 50), np.ones(50)])
    eta0 *= rng.uniform(20, 200, size=(50, 1))
    world = eta0 @ R_bp.T  # body frame at t=0 taken as the world frame

    def observe(t):
        # Body at time t: position V_b t (constant body velocity is fine to first order only,
        # so use constant world velocity and constant body rate; central differences agree
        # to O(h^2)).
        R_wb = _expm_so3(omega_b * t)
        p_w = V_b * t
        eta_b = (world - p_w) @ R_wb  # R_wb^T (x - p)
        return fm.project(eta_b @ R_bp)

    h = 1e-5
    mu0, nu0, d0 = observe(0.0)
    mup, nup, _ = observe(h)
    mum, num, _ = observe(-h)
    fd_mu, fd_nu = (mup - mum) / (2 * h), (nup - num) / (2 * h)
    mu_dot, nu_dot = fm.optical_flow(mu0, nu0, R_bp.T @ omega_b, R_bp.T @ V_b, d0)
    np.testing.assert_allclose(mu_dot, fd_mu, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(nu_dot, fd_nu, rtol=1e-6, atol=1e-7)


def test_nose_camera_reduces_to_eq15():
    rng = np.random.default_rng(0)
    p, q, r = rng.normal(size=3)
    u, v, w = 80.0, 3.0, 7.0
    mu, nu, d = rng.uniform(-0.5, 0.5, 10), rng.uniform(-0.5, 0.5, 10), rng.uniform(10, 90, 10)
    R_bp = frames.body_from_paper(frames.R_BODY_CAMERA_NOSE)
    np.testing.assert_allclose(R_bp.T @ [p, q, r], [-r, q, p])
    np.testing.assert_allclose(R_bp.T @ [u, v, w], [-w, v, u])
    mu_dot, nu_dot = fm.optical_flow(mu, nu, R_bp.T @ [p, q, r], R_bp.T @ [u, v, w], d)
    eq15a = mu * u / d + w / d + nu * p - (1 + mu**2) * q - mu * nu * r
    eq15b = nu * u / d - v / d - mu * p - mu * nu * q - (1 + nu**2) * r
    np.testing.assert_allclose(mu_dot, eq15a)
    np.testing.assert_allclose(nu_dot, eq15b)


def test_translational_flow_radiates_from_foe_and_wind_angles():
    rng = np.random.default_rng(1)
    u, v, w = 100.0, -8.0, 12.0
    R_bp = frames.body_from_paper(frames.R_BODY_CAMERA_NOSE)
    V_c = R_bp.T @ [u, v, w]
    mu, nu, d = rng.uniform(-0.5, 0.5, 20), rng.uniform(-0.5, 0.5, 20), rng.uniform(10, 90, 20)
    mu_T, nu_T = fm.translational_flow(mu, nu, V_c, d)
    mu_F, nu_F = frames.foe_from_direction(V_c)
    np.testing.assert_allclose([mu_F, nu_F], [-w / u, v / u])  # Eq. 22
    np.testing.assert_allclose(mu_T, u / d * (mu - mu_F))  # Eq. 23
    np.testing.assert_allclose(nu_T, u / d * (nu - nu_F))
    alpha, beta = frames.wind_angles_from_velocity([u, v, w])
    np.testing.assert_allclose(frames.wind_angles_from_foe(mu_F, nu_F), [alpha, beta])  # Eq. 24
    H = [None]
    d_b = frames.velocity_direction_from_wind_angles(alpha, beta, H)
    np.testing.assert_allclose(d_b, np.array([u, v, w]) / np.linalg.norm([u, v, w]))
    eps = 1e-7
    num = np.column_stack([
        (frames.velocity_direction_from_wind_angles(alpha + eps, beta)
         - frames.velocity_direction_from_wind_angles(alpha - eps, beta)) / (2 * eps),
        (frames.velocity_direction_from_wind_angles(alpha, beta + eps)
         - frames.velocity_direction_from_wind_angles(alpha, beta - eps)) / (2 * eps)])
    np.testing.assert_allclose(H[0], num, atol=1e-8)


def test_nearest_rotation_rounds_printed_matrices_to_rotations(rng):
    R = _rotation(rng)
    np.testing.assert_allclose(frames.nearest_rotation(np.round(R, 4)), R, atol=1e-4)
    assert frames.is_rotation(frames.nearest_rotation(np.round(R, 4)), tol=1e-12)
    np.testing.assert_allclose(frames.nearest_rotation(R), R, atol=1e-14)


def test_is_rotation_rejects_reflections_and_scales():
    assert frames.is_rotation(frames.R_BODY_CAMERA_NOSE)
    assert not frames.is_rotation(np.diag([1.0, 1.0, -1.0]))
    assert not frames.is_rotation(2 * np.eye(3))
    assert not frames.is_rotation(np.eye(2))


def test_euler_321_rotation():
    psi = 0.3
    R = frames.rotation_ned_from_body(0.0, 0.0, psi)
    np.testing.assert_allclose(R @ [1, 0, 0], [np.cos(psi), np.sin(psi), 0], atol=1e-12)
    # Pitch up: the nose points up, i.e. negative down.
    assert (frames.rotation_ned_from_body(0.0, 0.2, 0.0) @ [1, 0, 0])[2] < 0
    # Roll right: the right wing points down.
    assert (frames.rotation_ned_from_body(0.2, 0.0, 0.0) @ [0, 1, 0])[2] > 0
    R = frames.rotation_ned_from_body(0.1, -0.2, 0.7)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)


def test_rotation_is_euler_321():
    rng = np.random.default_rng(0)
    phi, theta, psi = rng.uniform(-3, 3), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)
    def rx(a): return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    def ry(a): return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    def rz(a): return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    np.testing.assert_allclose(frames.rotation_ned_from_body(phi, theta, psi),
                               rz(psi) @ ry(theta) @ rx(phi), atol=1e-12)


def test_euler_321_matches_scipy_and_inverts():
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(1)
    phi, psi = rng.uniform(-np.pi, np.pi, (2, 50))
    theta = rng.uniform(-np.pi / 2, np.pi / 2, 50)
    R = frames.rotation_ned_from_body(phi, theta, psi)
    assert R.shape == (50, 3, 3)
    expected = Rotation.from_euler("ZYX", np.column_stack([psi, theta, phi])).as_matrix()
    np.testing.assert_allclose(R, expected, atol=1e-12)
    np.testing.assert_allclose(frames.rotation_ned_from_body(phi[0], theta[0], psi[0]), R[0])
    back = frames.euler_from_rotation_ned_body(R)
    np.testing.assert_allclose(np.column_stack(back), np.column_stack([phi, theta, psi]),
                               atol=1e-12)
