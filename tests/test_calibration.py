"""Calibration readers: OpenCV FileStorage (YAML, XML), Kalibr camchain, camera.yaml; mounts."""
import cv2
import numpy as np
import pytest

from vgraph.datasets.calibration import MOUNTS, mount_rotation, read_calibration
from vgraph.datasets.camera import CameraModel
from vgraph.datasets.csv_tables import LogFormatError
from vgraph.datasets.flightlog import write_camera
from vgraph.factors import frames

K = np.array([[512.5, 0.0, 319.25], [0.0, 511.75, 241.5], [0.0, 0.0, 1.0]])
DIST = np.array([-0.21, 0.043, 0.0012, -0.0007, 0.0031])


def write_opencv(path, K=K, dist=DIST, width=640, height=480):
    """A calibration file as OpenCV's calibration sample writes it (cv2.FileStorage)."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", width)
    fs.write("image_height", height)
    fs.write("camera_matrix", np.asarray(K, dtype=float))
    fs.write("distortion_coefficients", np.asarray(dist, dtype=float).reshape(1, -1))
    fs.write("avg_reprojection_error", 0.21)
    fs.release()
    return path


KALIBR = """\
cam0:
  T_cam_imu:
  - [{r[0][0]!r}, {r[0][1]!r}, {r[0][2]!r}, 0.05]
  - [{r[1][0]!r}, {r[1][1]!r}, {r[1][2]!r}, -0.01]
  - [{r[2][0]!r}, {r[2][1]!r}, {r[2][2]!r}, 0.02]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: []
  camera_model: pinhole
  distortion_coeffs: [-0.21, 0.043, 0.0012, -0.0007]
  distortion_model: {model}
  intrinsics: [512.5, 511.75, 319.25, 241.5]
  resolution: [640, 480]
  rostopic: /cam0/image_raw
  timeshift_cam_imu: 0.0012
"""


def write_kalibr(path, R_body_camera=MOUNTS["down"], model="radtan"):
    # T_cam_imu maps IMU (= body) coordinates to camera coordinates: R_cam_imu = R_body_camera^T.
    path.write_text(KALIBR.format(r=np.asarray(R_body_camera).T.tolist(), model=model))
    return path


@pytest.mark.parametrize("suffix", [".yaml", ".xml"])
def test_opencv_filestorage_file_gives_the_camera(tmp_path, suffix):
    cal = read_calibration(write_opencv(tmp_path / f"calib{suffix}"))
    cam = cal.camera
    assert cal.format == "opencv" and not cal.has_mount
    assert (cam.width, cam.height) == (640, 480)
    np.testing.assert_array_equal(cam.K, K)
    np.testing.assert_array_equal(cam.distortion, DIST)
    np.testing.assert_array_equal(cam.R_body_camera, frames.R_BODY_CAMERA_NOSE)


def test_opencv_four_and_eight_coefficients(tmp_path):
    cam = read_calibration(write_opencv(tmp_path / "a.yaml", dist=DIST[:4])).camera
    np.testing.assert_array_equal(cam.distortion, [*DIST[:4], 0.0])
    cam = read_calibration(write_opencv(tmp_path / "b.yaml", dist=[*DIST, 0, 0, 0])).camera
    np.testing.assert_array_equal(cam.distortion, DIST)
    with pytest.raises(LogFormatError, match=r"b2\.yaml: .*rational"):
        read_calibration(write_opencv(tmp_path / "b2.yaml", dist=[*DIST, 0.1, 0, 0]))


def test_opencv_3_header_and_ros_camera_info(tmp_path):
    old = tmp_path / "old.yml"
    old.write_text("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n"
                   "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
                   "   data: [ 512.5, 0., 319.25, 0., 511.75, 241.5, 0., 0., 1. ]\n"
                   "distortion_coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n"
                   "   dt: d\n   data: [ -0.21, 0.043, 0.0012, -0.0007, 0.0031 ]\n")
    ros = tmp_path / "ost.yaml"
    ros.write_text("image_width: 640\nimage_height: 480\ncamera_name: narrow_stereo\n"
                   "camera_matrix:\n  rows: 3\n  cols: 3\n"
                   "  data: [512.5, 0, 319.25, 0, 511.75, 241.5, 0, 0, 1]\n"
                   "distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n"
                   "  cols: 5\n  data: [-0.21, 0.043, 0.0012, -0.0007, 0.0031]\n")
    for path in (old, ros):
        cam = read_calibration(path).camera
        np.testing.assert_array_equal(cam.K, K)
        np.testing.assert_array_equal(cam.distortion, DIST)


def test_kalibr_camchain_gives_intrinsics_and_mount(tmp_path):
    R = frames.nearest_rotation(MOUNTS["down"] @ frames.rotation_ned_from_body(0.02, -0.03, 0.05))
    cal = read_calibration(write_kalibr(tmp_path / "camchain-imucam.yaml", R))
    cam = cal.camera
    assert cal.format == "kalibr" and cal.has_mount
    np.testing.assert_array_equal(cam.K, K)
    np.testing.assert_array_equal(cam.distortion, [*DIST[:4], 0.0])
    np.testing.assert_allclose(cam.R_body_camera, R, atol=1e-15)
    # The optical axis (camera z) of a down-looking camera points along body z (down).
    assert cam.R_body_camera[:, 2] @ [0, 0, 1] > 0.99


def test_kalibr_without_imu_has_no_mount_and_picks_cameras(tmp_path):
    path = tmp_path / "camchain.yaml"
    text = write_kalibr(path).read_text()
    no_T = "\n".join(ln for ln in text.splitlines() if "T_cam_imu" not in ln
                     and not ln.startswith("  - ["))
    path.write_text(no_T + "\n" + no_T.replace("cam0:", "cam1:").replace("512.5", "600.0") + "\n")
    cal = read_calibration(path)
    assert not cal.has_mount
    np.testing.assert_array_equal(cal.camera.R_body_camera, frames.R_BODY_CAMERA_NOSE)
    assert read_calibration(path, camera="cam1").camera.fx == 600.0
    with pytest.raises(LogFormatError, match=r"no camera 'cam2' .*cam0, cam1"):
        read_calibration(path, camera="cam2")


def test_vgraph_camera_yaml_is_read_with_its_mount(tmp_path):
    cam = CameraModel(width=320, height=240, fx=300.0, fy=301.0, cx=160.0, cy=120.0,
                      R_body_camera=MOUNTS["right"], distortion=DIST)
    write_camera(tmp_path / "camera.yaml", cam)
    cal = read_calibration(tmp_path / "camera.yaml")
    assert cal.format == "vgraph" and cal.has_mount
    np.testing.assert_array_equal(cal.camera.R_body_camera, MOUNTS["right"])


def test_other_lens_models_are_refused_clearly(tmp_path):
    # Fisheye (equidistant) files are read: tests/test_fisheye.py.
    with pytest.raises(LogFormatError, match=r"kal\.yaml: cam0: .*'fov'.*not supported"):
        read_calibration(write_kalibr(tmp_path / "kal.yaml", model="fov"))


@pytest.mark.parametrize("text, problem", [
    ("", "not a calibration file"),
    ("image_width: 640\ncamera_matrix: [1, 2\n", r"line \d+: .*YAML error"),
    ("<?xml version='1.0'?>\n<opencv_storage>\n<image_width>640</image_wid", r"line 3: .*XML"),
    ("<?xml version='1.0'?>\n<calib/>", "expected OpenCV's <opencv_storage>"),
    ("image_width: 640\nimage_height: 480\ncamera_matrix: [1, 0, 2, 0, 1, 3, 0, 0, 1]\n",
     "missing key 'distortion_coefficients'"),
    ("image_width: 640\nimage_height: 480\ncamera_matrix: [1, 0, 2, 0, 1]\n"
     "distortion_coefficients: [0, 0, 0, 0]\n", "camera_matrix must hold 9 numbers, got 5"),
    ("image_width: 640.5\nimage_height: 480\ncamera_matrix: [1, 0, 2, 0, 1, 3, 0, 0, 1]\n"
     "distortion_coefficients: [0, 0, 0, 0]\n", "width must be a positive integer"),
    ("image_width: 640\nimage_height: 480\ncamera_matrix: [-1, 0, 2, 0, 1, 3, 0, 0, 1]\n"
     "distortion_coefficients: [0, 0, 0, 0]\n", "focal lengths must be positive"),
    ("image_width: 640\nimage_height: 480\ncamera_matrix: [1, 0, 2, 0, 1, 3, 0, 0, 1]\n"
     "distortion_coefficients: [0, .nan, 0, 0]\n", "finite"),
    ("cam0:\n  camera_model: omni\n", "camera_model 'omni' is not supported"),
    ("cam0:\n  camera_model: pinhole\n  intrinsics: [1, 2, 3]\n", "intrinsics must hold 4"),
    ("cam0:\n  camera_model: pinhole\n  intrinsics: [500, 500, 320, 240]\n"
     "  distortion_model: none\n  resolution: [640, 480]\n  T_cam_imu: [[1, 0, 0, 0]]\n",
     "T_cam_imu must be 4 rows"),
    ("cam0:\n  camera_model: pinhole\n  intrinsics: [500, 500, 320, 240]\n"
     "  distortion_model: none\n  resolution: [640, 480]\n  T_cam_imu:\n"
     "  - [1, 0, 0, 0]\n  - [0, 2, 0, 0]\n  - [0, 0, 1, 0]\n  - [0, 0, 0, 1]\n",
     "not a rotation"),
    ("fx: 500\nwidth: 640\n", "missing key"),
    ("a: 1\n", "not a calibration file vgraph reads"),
])
def test_malformed_files_fail_with_one_line_naming_the_file(tmp_path, text, problem):
    path = tmp_path / "bad_calib.yaml"
    path.write_text(text)
    with pytest.raises(LogFormatError, match=problem) as info:
        read_calibration(path)
    message = str(info.value)
    assert message.startswith(str(path)) and "\n" not in message


def test_missing_file(tmp_path):
    with pytest.raises(LogFormatError, match="nope.yaml: no such calibration file"):
        read_calibration(tmp_path / "nope.yaml")


def test_mounts_are_rotations_looking_where_named():
    look = {"nose": [1, 0, 0], "tail": [-1, 0, 0], "right": [0, 1, 0], "left": [0, -1, 0],
            "down": [0, 0, 1]}
    for name, axis in look.items():
        R = mount_rotation(name)
        assert frames.is_rotation(R)
        np.testing.assert_array_equal(R[:, 2], axis)
        if name != "down":
            np.testing.assert_array_equal(R[:, 1], [0, 0, 1])   # image down = body down
    np.testing.assert_array_equal(mount_rotation("down")[:, 1], [-1, 0, 0])  # image top: nose
    with pytest.raises(ValueError, match="unknown mount 'up'.*nose"):
        mount_rotation("up")
