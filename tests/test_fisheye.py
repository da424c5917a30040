"""Equidistant (fisheye) lenses: the camera model against cv2.fisheye, camera.yaml, calibration
files, flow from tracks, the simulator and renderer, and a fisheye flight estimated end to end."""
import cv2
import numpy as np
import pytest
import yaml

from vgraph.datasets.calibration import read_calibration
from vgraph.datasets.camera import CameraModel
from vgraph.datasets.csv_tables import LogFormatError
from vgraph.datasets.flightlog import read_camera, write_camera
from vgraph.factors import flow_model as fm

K4 = np.array([0.031, -0.0062, 0.0011, -0.00017])
#: 640 x 480, 120 deg horizontal field of the ideal equidistant lens: corners 72 deg off axis.
FISHEYE = CameraModel.from_fov(640, 480, np.deg2rad(120.0), lens="equidistant", distortion=K4)
#: TUM-VI's cam0 (512 x 512, 195 deg lens): its corners see beyond 90 deg.
TUMVI = CameraModel(width=512, height=512, fx=190.97847715128717, fy=190.9733070521226,
                    cx=254.93170605935475, cy=256.8974428996504, lens="equidistant",
                    distortion=[0.0034823894022493434, 0.0007150348452162257,
                                -0.0020532361418706202, 0.00020293673591811182])


def _random_rays(rng, n, max_angle_rad):
    """Points (n, 3) in front of the camera at random angles up to ``max_angle_rad`` off axis."""
    theta = rng.uniform(0.0, max_angle_rad, n)
    phi = rng.uniform(-np.pi, np.pi, n)
    z = rng.uniform(0.5, 80.0, n)
    return np.column_stack([np.tan(theta) * np.cos(phi), np.tan(theta) * np.sin(phi),
                            np.ones(n)]) * z[:, None]


@pytest.mark.parametrize("camera", [FISHEYE, TUMVI], ids=["fisheye120", "tumvi"])
def test_project_and_normalise_agree_with_cv2_fisheye(camera):
    rng = np.random.default_rng(0)
    p = _random_rays(rng, 2000, np.deg2rad(85.0))
    px = camera.project(p)
    ref, _ = cv2.fisheye.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                       camera.K, camera.distortion)
    np.testing.assert_allclose(px, ref.reshape(-1, 2), atol=1e-9)
    xn, yn = camera.normalise(px)
    # Round trip: the ray of the projected pixel is the point's.
    np.testing.assert_allclose(xn, p[:, 0] / p[:, 2], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(yn, p[:, 1] / p[:, 2], rtol=1e-9, atol=1e-12)
    und = cv2.fisheye.undistortPoints(
        px.reshape(-1, 1, 2), camera.K, camera.distortion,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)).reshape(-1, 2)
    np.testing.assert_allclose(np.column_stack([xn, yn]), und, rtol=1e-8, atol=1e-10)
    back = cv2.fisheye.distortPoints(np.column_stack([xn, yn]).reshape(-1, 1, 2), camera.K,
                                     camera.distortion).reshape(-1, 2)
    np.testing.assert_allclose(back, px, atol=1e-8)


def test_rays_beyond_the_model_are_nan_not_folded():
    # Pixels 100 deg off the axis (TUM-VI's corners) have no x/z coordinates.
    xn, yn = TUMVI.normalise([[TUMVI.cx + TUMVI.fx * np.deg2rad(100.0), TUMVI.cy],
                              [TUMVI.cx, TUMVI.cy], [np.nan, 3.0]])
    assert np.isnan(xn[0]) and np.isnan(yn[0]) and xn[1] == 0.0 and yn[1] == 0.0
    assert np.isnan(xn[2])
    assert 100.0 < np.rad2deg(TUMVI.image_ray_angle_rad()) < 120.0
    # A lens whose theta_d turns back at 60 deg images nothing beyond it.
    bent = CameraModel(width=100, height=100, fx=50.0, fy=50.0, cx=50.0, cy=50.0,
                       lens="equidistant", distortion=[-0.3, 0.0, 0.0, 0.0])
    limit = bent.max_ray_angle_rad()
    np.testing.assert_allclose(limit, np.sqrt(1.0 / 0.9), rtol=1e-12)  # 1 - 0.9 theta^2 = 0
    p = np.array([[np.tan(limit - 0.01), 0.0, 1.0], [np.tan(limit + 0.01), 0.0, 1.0]])
    px = bent.project(p)
    assert np.all(np.isfinite(px[0])) and np.all(np.isnan(px[1]))
    # Behind the camera, an equidistant lens still maps a ray (105 deg off axis) ...
    behind = TUMVI.project([[1.0, 0.0, -np.tan(np.deg2rad(15.0))]])
    theta = np.deg2rad(105.0)
    theta_d = theta * (1 + sum(k * theta ** (2 * i + 2) for i, k in enumerate(TUMVI.distortion)))
    np.testing.assert_allclose(behind[0], [TUMVI.cx + TUMVI.fx * theta_d, TUMVI.cy],
                               rtol=1e-12)
    assert FISHEYE.has_distortion and FISHEYE.is_fisheye


def test_camera_model_checks_its_lens():
    with pytest.raises(ValueError, match="unknown lens model 'kb4'"):
        CameraModel(width=10, height=10, fx=1.0, fy=1.0, cx=5.0, cy=5.0, lens="kb4")
    with pytest.raises(ValueError, match="equidistant lens takes 4 .*got 5"):
        CameraModel(width=10, height=10, fx=1.0, fy=1.0, cx=5.0, cy=5.0, lens="equidistant",
                    distortion=np.zeros(5))
    cam = CameraModel(width=10, height=10, fx=1.0, fy=1.0, cx=5.0, cy=5.0, lens="equidistant")
    assert cam.distortion.shape == (4,) and cam.has_distortion
    assert CameraModel(width=10, height=10, fx=1.0, fy=1.0, cx=5.0, cy=5.0).distortion.shape \
        == (5,)
    # from_fov's field of view is the equidistant lens's own: width / 2 = f hfov / 2.
    np.testing.assert_allclose(FISHEYE.fx, 320.0 / np.deg2rad(60.0))


def test_camera_yaml_round_trip_and_old_files(tmp_path):
    path = tmp_path / "camera.yaml"
    write_camera(path, FISHEYE)
    text = path.read_text()
    assert "lens: equidistant" in text
    cam = read_camera(path)
    assert cam.lens == "equidistant"
    np.testing.assert_array_equal(cam.distortion, K4)
    np.testing.assert_array_equal(cam.K, FISHEYE.K)
    # A pinhole camera's file has no lens key (as before lenses had names) and reads as radtan.
    write_camera(path, CameraModel.from_fov())
    assert "lens" not in path.read_text()
    assert read_camera(path).lens == "pinhole-radtan"


@pytest.mark.parametrize("edit, match", [
    (lambda d: d.update(lens="kannala"), r"camera\.yaml, line 7: lens must be one of "
                                         r"pinhole-radtan, equidistant, got 'kannala'"),
    (lambda d: d.update(distortion=[0.1, 0.0, 0.0, 0.0, 0.0]),
     r"distortion must be a list of 4 numbers \(k1 k2 k3 k4\) for an equidistant lens"),
    (lambda d: d.update(lens="pinhole-radtan"),
     r"distortion must be a list of 5 numbers \(k1 k2 p1 p2 k3\)"),
    (lambda d: d.update(lens=3), "lens must be one of"),
])
def test_bad_lens_in_camera_yaml_is_one_clear_line(tmp_path, edit, match):
    path = tmp_path / "camera.yaml"
    write_camera(path, FISHEYE)
    data = yaml.safe_load(path.read_text())
    edit(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(LogFormatError, match=match) as info:
        read_camera(path)
    assert "\n" not in str(info.value)


KALIBR_EQUI = """\
cam0:
  camera_model: pinhole
  distortion_coeffs: [0.0034823894022493434, 0.0007150348452162257, -0.0020532361418706202,
    0.00020293673591811182]
  distortion_model: equidistant
  intrinsics: [190.97847715128717, 190.9733070521226, 254.93170605935475, 256.8974428996504]
  resolution: [512, 512]
  T_cam_imu:
  - [-0.9995250378696743, 0.029615343885863205, -0.008522328211654736, 0.04727988224914392]
  - [0.0075019185074052044, -0.03439736061393144, -0.9993800792498829, -0.047443232143367084]
  - [-0.029892981525102, -0.9989693538140757, 0.034156649371670945, -0.0681999605212553]
  - [0.0, 0.0, 0.0, 1.0]
"""


def test_kalibr_equidistant_camchain_is_read_as_a_fisheye(tmp_path):
    path = tmp_path / "camchain.yaml"
    path.write_text(KALIBR_EQUI)
    cal = read_calibration(path)
    cam = cal.camera
    assert cal.format == "kalibr" and cal.has_mount and cam.lens == "equidistant"
    np.testing.assert_array_equal(cam.distortion, TUMVI.distortion)
    np.testing.assert_array_equal(cam.K, TUMVI.K)
    assert (cam.width, cam.height) == (512, 512)
    path.write_text(KALIBR_EQUI.replace("equidistant", "fov"))
    with pytest.raises(LogFormatError, match=r"cam0: distortion_model 'fov' is not supported"):
        read_calibration(path)


def _write_opencv_fisheye(path, dist, **extra):
    """A cv2.fisheye calibration as OpenCV's calibration sample writes it (fisheye_model 1)."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    for key, value in extra.items():
        fs.write(key, value)
    fs.write("camera_matrix", FISHEYE.K)
    fs.write("distortion_coefficients", np.asarray(dist, dtype=float).reshape(-1, 1))
    fs.release()
    return path


@pytest.mark.parametrize("suffix", [".yaml", ".xml"])
def test_opencv_fisheye_calibration_is_read_as_a_fisheye(tmp_path, suffix):
    cal = read_calibration(_write_opencv_fisheye(tmp_path / f"fe{suffix}", K4, fisheye_model=1))
    assert cal.format == "opencv" and cal.camera.lens == "equidistant"
    np.testing.assert_array_equal(cal.camera.distortion, K4)
    np.testing.assert_array_equal(cal.camera.K, FISHEYE.K)
    # A plain (pinhole) file with 4 coefficients stays radial-tangential k1 k2 p1 p2.
    cal = read_calibration(_write_opencv_fisheye(tmp_path / f"rt{suffix}", K4, fisheye_model=0))
    assert cal.camera.lens == "pinhole-radtan"
    np.testing.assert_array_equal(cal.camera.distortion, [*K4, 0.0])


def test_ros_camera_info_equidistant_and_bad_fisheye_files(tmp_path):
    info = tmp_path / "camera_info.yaml"
    info.write_text(
        "image_width: 640\nimage_height: 480\ncamera_name: fe\n"
        f"camera_matrix: {{rows: 3, cols: 3, data: {FISHEYE.K.ravel().tolist()}}}\n"
        "distortion_model: equidistant\n"
        f"distortion_coefficients: {{rows: 1, cols: 4, data: {K4.tolist()}}}\n")
    cam = read_calibration(info).camera
    assert cam.lens == "equidistant"
    np.testing.assert_array_equal(cam.distortion, K4)
    bad = _write_opencv_fisheye(tmp_path / "bad.yaml", [*K4, 0.0], fisheye_model=1)
    with pytest.raises(LogFormatError, match=r"bad\.yaml: distortion_coefficients of a fisheye "
                                             r"\(equidistant\) calibration must hold 4 numbers"):
        read_calibration(bad)
    bad = _write_opencv_fisheye(tmp_path / "bad2.yaml", K4, fisheye_model=7)
    with pytest.raises(LogFormatError, match="fisheye_model must be 0 or 1, got 7"):
        read_calibration(bad)


def test_flow_from_fisheye_tracks_matches_the_model(synthetic_log):
    """Flow undistorts through the fisheye: positions exact, central differences O(dt^2)."""
    from vgraph.flow import log_flows

    log = synthetic_log(camera=FISHEYE, n_frames=10)
    flows = log_flows(log)
    R_bp = log.camera.R_body_paper
    dt = 1.0 / 30.0
    n = 0
    for k, ff in enumerate(flows[1:-1], start=1):
        mu, nu, d = fm.project(log.eta_paper(k, ff.track_id))
        np.testing.assert_allclose(ff.mu, mu, atol=1e-9)
        np.testing.assert_allclose(ff.nu, nu, atol=1e-9)
        omega, V = R_bp.T @ log.omega_body(ff.t_s), R_bp.T @ log.velocity_body(ff.t_s)
        mu_dot, nu_dot = fm.optical_flow(mu, nu, omega, V, d)
        s = (np.linalg.norm(V) / d + np.linalg.norm(omega)) * (1 + mu**2 + nu**2)
        assert np.all(np.hypot(ff.mu_dot - mu_dot, ff.nu_dot - nu_dot) <= 0.5 * dt**2 * s**3)
        n += len(ff)
    # The tracks reach far beyond the 60 deg a pinhole of this width would see.
    assert n > 1000 and max(np.hypot(f.mu, f.nu).max() for f in flows) > np.tan(np.deg2rad(60))


def _rates_rms_deg_s(log, est):
    err = [np.interp(est["t_s"], log.truth["t_s"], log.truth[c]) - est[c]
           for c in ("p_rad_s", "q_rad_s", "r_rad_s")]
    return np.rad2deg(np.sqrt(np.nanmean(np.square(err), axis=1)))


def test_fisheye_flight_estimated_end_to_end(synthetic_log):
    """Noisy (0.5 px) tracks through the fisheye: the smoother's rates within the issue's
    0.5 deg/s RMS; the same tracks read as a pinhole of the same K are far off."""
    import vgraph
    from dataclasses import replace

    log = synthetic_log(camera=FISHEYE, n_frames=45, noise_px=0.5, seed=1)
    rms = _rates_rms_deg_s(log, vgraph.estimate(log, mode="smoother"))
    assert np.all(rms <= 0.5), rms        # 0.17-0.19 deg/s measured
    log.camera = replace(FISHEYE, lens="pinhole-radtan", distortion=np.zeros(5))
    wrong = _rates_rms_deg_s(log, vgraph.estimate(log, mode="smoother"))
    assert np.max(wrong) > 4 * np.max(rms), (wrong, rms)


def _scenario(camera_update):
    from vgraph.datasets.scenario import load_scenario, scenario_from_dict

    data = yaml.safe_load(open(load_scenario("paper").source))
    data["maneuver"] = [dict(data["maneuver"][0], until_s=1.0)]
    data["camera"].update(camera_update)
    return scenario_from_dict(data, source="fisheye.yaml")


def test_simulated_fisheye_scenario_and_its_render(tmp_path):
    """``camera: {lens: equidistant}`` in a scenario: the city seen through the fisheye, pixels
    exactly its projection of the city's points, and rendered frames that match."""
    from vgraph.datasets.city import build_city
    from vgraph.datasets.flight import simulate_flight
    from vgraph.datasets.observe import observe_flight, truth_poses
    from vgraph.datasets.render import CityRenderer

    sc = _scenario({"lens": "equidistant", "hfov_deg": 120.0, "distortion": K4.tolist()})
    cam = sc.camera
    assert cam.lens == "equidistant"
    np.testing.assert_array_equal(cam.distortion, K4)
    truth = simulate_flight(sc)
    city = build_city(sc, truth)
    obs = observe_flight(city, truth, cam)
    pos, R = truth_poses(truth)
    k = 15
    rows = obs["frame"] == k
    pc = (city.points[obs["point"][rows]] - pos[k]) @ (R[k] @ cam.R_body_camera)
    px = np.column_stack([obs["x_px"][rows], obs["y_px"][rows]])
    np.testing.assert_allclose(px, cam.project(pc), atol=1e-9)
    angle = np.rad2deg(np.arctan2(np.hypot(pc[:, 0], pc[:, 1]), pc[:, 2]))
    assert angle.max() > 55.0                    # beyond a 60 deg pinhole's 30-37 deg
    # The renderer's rays are the fisheye's: ground pixels' hits project back to them.
    kind, depth = CityRenderer(cam, None).cast(pos[k], R[k])
    ys, xs = np.nonzero(kind == -2)
    xn, yn = cam.normalise(np.column_stack([xs, ys]))
    p_cam = np.column_stack([xn, yn, np.ones_like(xn)]) * depth[ys, xs][:, None]
    back = cam.project(p_cam)
    assert len(xs) > 1000 and np.max(np.hypot(back[:, 0] - xs, back[:, 1] - ys)) < 1e-6


def test_simulated_fisheye_flight_estimated_and_written(tmp_path):
    import vgraph
    from vgraph.datasets.simulate import simulate

    sc = _scenario({"lens": "equidistant", "hfov_deg": 120.0, "distortion": K4.tolist()})
    log = simulate(sc, noise_px=0.5, seed=1, out_dir=tmp_path / "log")
    assert read_camera(tmp_path / "log" / "camera.yaml").lens == "equidistant"
    rms = _rates_rms_deg_s(log, vgraph.estimate(tmp_path / "log"))
    assert np.all(rms <= 0.5), rms


@pytest.mark.parametrize("update, match", [
    ({"lens": "fish"}, r"fisheye\.yaml: camera\.lens: must be one of pinhole-radtan, "
                       r"equidistant, got 'fish'"),
    ({"lens": "equidistant"}, r"camera\.distortion: must be 4 numbers k1 k2 k3 k4"),
    ({"lens": "equidistant", "distortion": [0, 0, 0, 0], "hfov_deg": 160.0},
     r"camera\.hfov_deg: the image corners are 100\.0 deg from the optical axis"),
])
def test_bad_scenario_lens_is_one_clear_error(update, match):
    from vgraph.datasets.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=match):
        _scenario(update)


def test_renderer_refuses_rays_beyond_90_degrees():
    from vgraph.datasets.render import CityRenderer

    with pytest.raises(ValueError, match="rays lie 90 deg or more from the optical axis"):
        CityRenderer(TUMVI, None)


def test_import_video_with_a_fisheye_calibration_writes_an_equidistant_camera(tmp_path):
    from vgraph.datasets.video import import_video

    folder = tmp_path / "imgs"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for k in range(3):
        cv2.imwrite(str(folder / f"img{k}.png"), rng.integers(0, 255, (480, 640), np.uint8))
    calib = _write_opencv_fisheye(tmp_path / "fe.yaml", K4, fisheye_model=1)
    result = import_video(folder, calib, tmp_path / "log", fps=30.0)
    cam = read_camera(tmp_path / "log" / "camera.yaml")
    assert result.camera.lens == cam.lens == "equidistant"
    np.testing.assert_array_equal(cam.distortion, K4)
