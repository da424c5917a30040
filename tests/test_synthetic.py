"""Synthetic logs: truth consistent with the integrated motion, tracks consistent with truth."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vgraph.datasets.camera import CameraModel
from vgraph.datasets.synthetic import camera_mount, make_synthetic_log
from vgraph.factors import frames

DISTORTED = CameraModel.from_fov(distortion=np.array([-0.25, 0.08, 0.001, -0.0015, -0.01]))


def _R_ned_body(truth):
    """Attitudes from the truth's Euler 3-2-1 angles, built independently with scipy."""
    return Rotation.from_euler(
        "ZYX", np.column_stack([truth["psi_rad"], truth["theta_rad"], truth["phi_rad"]])
    ).as_matrix()


def _position(truth):
    return np.column_stack([truth["north_m"], truth["east_m"], truth["down_m"]])


def test_truth_rates_and_velocity_match_finite_differences(synthetic_log):
    # 1000 frames per second: central differences are accurate to O(dt^2) ~ 1e-7 relative.
    log = synthetic_log(n_frames=21, fps=1000.0, n_points=5)
    tr, dt = log.truth, 1e-3
    R = _R_ned_body(tr)
    # Body rates: R_{k-1}^T R_{k+1} = exp(2 dt [omega_k]) + O(dt^3).
    omega_fd = Rotation.from_matrix(np.einsum("kji,kjl->kil", R[:-2], R[2:])).as_rotvec() / (2 * dt)
    omega = np.column_stack([tr["p_rad_s"], tr["q_rad_s"], tr["r_rad_s"]])[1:-1]
    np.testing.assert_allclose(omega_fd, omega, atol=1e-6)
    # Body velocity: R_k^T (p_{k+1} - p_{k-1}) / (2 dt).
    pos = _position(tr)
    v_fd = np.einsum("kji,kj->ki", R[1:-1], (pos[2:] - pos[:-2]) / (2 * dt))
    V = np.column_stack([tr["u_m_s"], tr["v_m_s"], tr["w_m_s"]])[1:-1]
    np.testing.assert_allclose(v_fd, V, atol=1e-4)  # of ~100 m/s


def test_constant_rates_match_closed_form_attitude(synthetic_log):
    omega = np.array([0.7, -0.3, 0.4])
    log = synthetic_log(n_frames=31, omega_body=omega, velocity_body=np.zeros(3), n_points=5,
                        euler0_rad=(0.1, 0.2, 0.3))
    R0 = log.R_ned_body[0]
    expected = R0 @ Rotation.from_rotvec(np.outer(log.frame_t_s, omega)).as_matrix()
    np.testing.assert_allclose(log.R_ned_body, expected, atol=1e-11)
    np.testing.assert_allclose(_R_ned_body(log.truth), log.R_ned_body, atol=1e-12)


@pytest.mark.parametrize("euler0", [(0.1, 0.2, 0.3), (3.0, 0.2, 0.1), (0.2, 1.2, 3.0),
                                    (3.1, -0.1, -1.6)])
def test_initial_attitude_is_the_given_euler_angles(euler0):
    """Every branch of the quaternion from the initial rotation (largest w, x, y or z)."""
    log = make_synthetic_log(n_frames=2, n_points=5, euler0_rad=euler0)
    np.testing.assert_allclose(log.R_ned_body[0], _R_ned_body(
        {"phi_rad": [euler0[0]], "theta_rad": [euler0[1]], "psi_rad": [euler0[2]]})[0],
        atol=1e-14)


def test_wind_angles_and_airspeed_follow_from_velocity(synthetic_log):
    tr = synthetic_log().truth
    V = np.column_stack([tr["u_m_s"], tr["v_m_s"], tr["w_m_s"]])
    alpha, beta = frames.wind_angles_from_velocity(V)
    np.testing.assert_allclose(tr["alpha_rad"], np.arctan2(V[:, 2], V[:, 0]), rtol=1e-15)
    np.testing.assert_allclose(tr["beta_rad"], beta, rtol=1e-14)
    np.testing.assert_allclose(tr["airspeed_m_s"], np.linalg.norm(V, axis=1), rtol=1e-15)
    # The default is a realistic flight: ~100 m/s, a few degrees of alpha and beta, rates 0.1-1.
    assert np.all((tr["airspeed_m_s"] > 90) & (tr["airspeed_m_s"] < 110))
    assert np.all((np.abs(tr["alpha_rad"]) > 0.01) & (np.abs(tr["beta_rad"]) > 0.01))
    rates = np.abs(np.column_stack([tr["p_rad_s"], tr["q_rad_s"], tr["r_rad_s"]]))
    assert rates.max() <= 1.0 and rates.max(axis=0).min() >= 0.1


@pytest.mark.parametrize("mount, camera", [
    (None, None),
    (camera_mount(pitch_down_rad=0.5, yaw_right_rad=0.3, roll_rad=0.2), None),
    (None, DISTORTED),
])
def test_projected_truth_reproduces_tracks(synthetic_log, mount, camera):
    log = synthetic_log(R_body_camera=mount, camera=camera)
    cam, tr, tracks = log.camera, log.truth, log.tracks
    R_nc = _R_ned_body(tr) @ cam.R_body_camera
    pos = _position(tr)
    for k in range(len(tr["t_s"])):
        rows = tracks["frame"] == k
        ids = tracks["track_id"][rows]
        assert np.all(tracks["t_s"][rows] == tr["t_s"][k])
        p_cam = (log.points_ned - pos[k]) @ R_nc[k]
        px = cam.project(p_cam[ids])
        np.testing.assert_allclose(tracks["x_px"][rows], px[:, 0], atol=1e-6)
        np.testing.assert_allclose(tracks["y_px"][rows], px[:, 1], atol=1e-6)
        # Every point well inside the view is observed; every observation is in view.
        assert np.all(p_cam[ids, 2] > 0) and np.all(cam.in_image(px))
        front = p_cam[:, 2] > 1.0
        inner = np.zeros(len(p_cam), dtype=bool)
        inner[front] = cam.in_image(cam.project(p_cam[front]))
        assert set(np.flatnonzero(inner)) == set(ids.tolist())


@pytest.mark.parametrize("mount", [None, camera_mount(pitch_down_rad=0.6, yaw_right_rad=-0.4)])
def test_most_points_stay_in_view(synthetic_log, mount):
    log = synthetic_log(R_body_camera=mount)
    seen = np.bincount(log.tracks["track_id"], minlength=300)
    assert len(log.points_ned) == 300
    assert np.mean(seen == 30) > 0.8 and np.mean(seen >= 27) == 1.0


@pytest.mark.parametrize("noise", ["uniform", "gaussian"])
def test_noise_is_within_its_bound(synthetic_log, noise):
    clean = synthetic_log(n_frames=10)
    noisy = synthetic_log(n_frames=10, noise_px=0.5, noise=noise)
    np.testing.assert_array_equal(clean.points_ned, noisy.points_ned)
    key = lambda t: t["frame"] * 1000 + t["track_id"]  # noqa: E731
    common, ic, jn = np.intersect1d(key(clean.tracks), key(noisy.tracks), return_indices=True)
    assert len(common) > 0.95 * len(clean.tracks["frame"])
    err = np.concatenate([noisy.tracks["x_px"][jn] - clean.tracks["x_px"][ic],
                          noisy.tracks["y_px"][jn] - clean.tracks["y_px"][ic]])
    n = len(err)
    if noise == "uniform":
        assert np.abs(err).max() <= 0.5 and np.abs(err).max() > 0.49
        expected_std = 0.5 / np.sqrt(3.0)
    else:
        expected_std = 0.5
    assert abs(err.std() - expected_std) < 5 * expected_std / np.sqrt(2 * n)
    assert abs(err.mean()) < 5 * expected_std / np.sqrt(n)
    assert np.all(noisy.camera.in_image(np.column_stack([noisy.tracks["x_px"],
                                                         noisy.tracks["y_px"]])))


def test_pure_rotation_and_few_points(synthetic_log):
    log = synthetic_log(velocity_body=np.zeros(3), n_points=6)
    tr = log.truth
    np.testing.assert_array_equal(_position(tr), np.tile(_position(tr)[0], (30, 1)))
    assert np.all(tr["alpha_rad"] == 0) and np.all(tr["beta_rad"] == 0)
    assert log.camera.trim_speed_m_s is None
    assert set(log.tracks["track_id"].tolist()) == set(range(6))


def test_trim_speed_is_initial_airspeed_and_camera_mount_applied(synthetic_log):
    mount = camera_mount(pitch_down_rad=0.3)
    log = synthetic_log(R_body_camera=mount, camera=DISTORTED)
    assert log.camera.trim_speed_m_s == log.truth["airspeed_m_s"][0]
    np.testing.assert_array_equal(log.camera.R_body_camera, mount)
    np.testing.assert_array_equal(log.camera.distortion, DISTORTED.distortion)
    # The mount pitches the optical axis down (body +z) by 0.3 rad.
    np.testing.assert_allclose(mount[:, 2], [np.cos(0.3), 0.0, np.sin(0.3)], atol=1e-15)
    assert frames.is_rotation(mount)


def test_seed_changes_the_scene_and_tracks_are_sorted(synthetic_log):
    a, b = synthetic_log(seed=0), synthetic_log(seed=1)
    assert not np.allclose(a.points_ned, b.points_ned)
    f, tid = a.tracks["frame"], a.tracks["track_id"]
    assert np.all((np.diff(f) > 0) | ((np.diff(f) == 0) & (np.diff(tid) > 0)))


@pytest.mark.parametrize("kwargs, message", [
    ({"noise": "laplace"}, "noise must be"),
    ({"noise_px": -1.0}, "noise_px must be"),
    ({"R_body_camera": np.eye(3) * 2}, "not a rotation"),
    ({"omega_body": lambda t: np.zeros(2)}, r"omega_body\(0.0\) must return 3"),
    ({"velocity_body": [1.0, 2.0]}, "velocity_body must be"),
    ({"n_frames": 0}, "need n_frames >= 1"),
])
def test_bad_arguments_are_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_synthetic_log(n_points=5, **kwargs)
