"""EuRoC / ASL import on a tiny recording laid out exactly like EuRoC's, built in tmp_path."""
import cv2
import numpy as np
import pytest

from vgraph.datasets.euroc import import_euroc, read_euroc_camera, read_sensor_yaml
from vgraph.datasets.flightlog import LogFormatError, read_camera
from vgraph.datasets.flightlog import read_frames

# cam0 of EuRoC's MH_01_easy, as shipped (OpenCV's YAML directive included).
CAM0_YAML = """%YAML:1.0
---
# General sensor definitions.
sensor_type: camera
comment: VI-Sensor cam0 (MT9M034)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,
         0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,
        -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949,
         0.0, 0.0, 0.0, 1.0]

# Camera specific definitions.
rate_hz: 20
resolution: [{w}, {h}]
camera_model: pinhole
intrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv
distortion_model: {model}
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
"""

IMU0_YAML = """#Default imu sensor yaml file
sensor_type: imu
comment: VI-Sensor IMU (ADIS16448)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [{r}, 0.0,
         0.0, 0.0, 0.0, 1.0]
rate_hz: 200

# inertial sensor noise model parameters (static)
gyroscope_noise_density: 1.6968e-04     # [ rad / s / sqrt(Hz) ]   ( gyro "white noise" )
"""

IMU_HEADER = ("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
              "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]")
T0_NS = 1403636579763555584
W, H = 96, 64


def _gyro(t_s):
    """Known smooth rates, rad/s, shape (N, 3)."""
    return np.column_stack([0.3 + 0.8 * t_s, -0.2 * t_s ** 2, np.sin(3.0 * t_s)])


def _recording(root, n_frames=6, imu_start_ns=T0_NS - 20_000_000, imu_end_s=None,
               model="radial-tangential", imu_R=None):
    """A EuRoC-layout recording: 20 Hz frames, 200 Hz IMU, CRLF line ends as in EuRoC."""
    cam = root / "mav0" / "cam0"
    imu = root / "mav0" / "imu0"
    (cam / "data").mkdir(parents=True)
    imu.mkdir(parents=True)
    (cam / "sensor.yaml").write_text(CAM0_YAML.format(w=W, h=H, model=model))
    rng = np.random.default_rng(0)
    base = rng.uniform(0, 255, (H, W + 40)).astype(np.uint8)
    stamps = T0_NS + 50_000_000 * np.arange(n_frames)
    lines = ["#timestamp [ns],filename"]
    for k, ts in enumerate(stamps):
        cv2.imwrite(str(cam / "data" / f"{ts}.png"), base[:, 2 * k:2 * k + W])
        lines.append(f"{ts},{ts}.png")
    (cam / "data.csv").write_bytes(("\r\n".join(lines) + "\r\n").encode())
    end_ns = stamps[-1] + 20_000_000 if imu_end_s is None else T0_NS + int(imu_end_s * 1e9)
    t_imu = np.arange(imu_start_ns, end_ns, 5_000_000)
    w = _gyro((t_imu - T0_NS) * 1e-9)
    rows = [IMU_HEADER] + [f"{ts},{a!r},{b!r},{c!r},9.81,0.1,-0.2" for ts, (a, b, c) in
                           zip(t_imu, w.tolist())]
    (imu / "data.csv").write_bytes(("\r\n".join(rows) + "\r\n").encode())
    R = (np.eye(3) if imu_R is None else imu_R).tolist()
    r = ", ".join(f"{R[i][0]!r}, {R[i][1]!r}, {R[i][2]!r}, 0.0" for i in range(3))
    (imu / "sensor.yaml").write_text(IMU0_YAML.format(r=r.rsplit(", 0.0", 1)[0]))
    return stamps


def test_sensor_yaml_with_opencv_directive_is_read(tmp_path):
    import yaml
    text = CAM0_YAML.format(w=W, h=H, model="radial-tangential")
    with pytest.raises(yaml.YAMLError):
        yaml.safe_load(text)                      # why the directive needs handling
    (tmp_path / "sensor.yaml").write_text(text)
    data = read_sensor_yaml(tmp_path / "sensor.yaml")
    assert data["rate_hz"] == 20 and data["T_BS"]["rows"] == 4


def test_import_writes_camera_frames_and_gyro_truth(tmp_path):
    stamps = _recording(tmp_path / "rec")
    out = tmp_path / "log"
    result = import_euroc(tmp_path / "rec", out)
    cam = read_camera(out / "camera.yaml")
    assert (cam.width, cam.height) == (W, H)
    np.testing.assert_array_equal([cam.fx, cam.fy, cam.cx, cam.cy],
                                  [458.654, 457.296, 367.215, 248.375])
    np.testing.assert_array_equal(cam.distortion,
                                  [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0])
    T = np.array([[0.0148655429818, -0.999880929698, 0.00414029679422],
                  [0.999557249008, 0.0149672133247, 0.025715529948],
                  [-0.0257744366974, 0.00375618835797, 0.999660727178]])
    np.testing.assert_allclose(cam.R_body_camera, T, atol=1e-9)
    np.testing.assert_allclose(cam.R_body_camera.T @ cam.R_body_camera, np.eye(3), atol=1e-12)

    frames = read_frames(out / "frames.csv")
    np.testing.assert_array_equal(frames["frame"], np.arange(len(stamps)))
    np.testing.assert_allclose(frames["t_s"], 0.05 * np.arange(len(stamps)), atol=1e-12)
    for f, ts in zip(frames["file"], stamps):
        src = tmp_path / "rec" / "mav0" / "cam0" / "data" / f"{ts}.png"
        assert (out / f).read_bytes() == src.read_bytes()

    lines = (out / "truth.csv").read_text().splitlines()
    assert lines[0] == "t_s,p_rad_s,q_rad_s,r_rad_s"
    table = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    np.testing.assert_array_equal(table[:, 0], frames["t_s"])
    # Linear interpolation of 200 Hz samples: exact for p, within the sampling error otherwise.
    want = _gyro(frames["t_s"])
    np.testing.assert_allclose(table[:, 1], want[:, 0], atol=1e-12)
    np.testing.assert_allclose(table[:, 2:], want[:, 1:], atol=2e-4)
    assert result.n_dropped == 0


def test_gyro_window_mean_and_imu_mount(tmp_path):
    """A rotated IMU is brought into the body frame; a window gives the rates' mean over it."""
    c, s = np.cos(0.4), np.sin(0.4)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    _recording(tmp_path / "rec", imu_R=R)
    result = import_euroc(tmp_path / "rec", tmp_path / "log", gyro_window_s=0.01)
    t = result.truth["t_s"]
    # Exact mean of the (smooth) rates over [t - 5 ms, t + 5 ms], rotated by the mount.
    u = np.linspace(-0.005, 0.005, 2001)
    mean = np.array([_gyro(tk + u).mean(axis=0) for tk in t]) @ R.T
    got = np.column_stack([result.truth["p_rad_s"], result.truth["q_rad_s"],
                           result.truth["r_rad_s"]])
    np.testing.assert_allclose(got, mean, atol=2e-5)
    raw = _gyro(t)
    assert np.max(np.abs(got - raw)) > 0.05        # the mount really was applied


def test_frames_outside_the_gyro_span_are_dropped(tmp_path):
    _recording(tmp_path / "rec", n_frames=6, imu_start_ns=T0_NS + 60_000_000)
    result = import_euroc(tmp_path / "rec", tmp_path / "log", link=True)
    assert result.n_dropped == 2
    frames = read_frames(tmp_path / "log" / "frames.csv")
    assert len(frames["frame"]) == 4 and frames["t_s"][0] == 0.0
    assert (tmp_path / "log" / frames["file"][0]).is_symlink()
    # Truth times count from the first kept frame (at 0.1 s of the recording).
    p = result.truth["p_rad_s"]
    np.testing.assert_allclose(p, _gyro(0.1 + frames["t_s"])[:, 0], atol=1e-12)


def test_imported_log_can_be_tracked(tmp_path):
    from vgraph.datasets.flightlog import read_tracks
    from vgraph.tracker import track_log

    _recording(tmp_path / "rec")
    import_euroc(tmp_path / "rec", tmp_path / "log")
    track_log(tmp_path / "log", max_features=30)
    tracks = read_tracks(tmp_path / "log" / "tracks.csv")
    assert len(np.unique(tracks["frame"])) == 6
    assert not (tmp_path / "log" / "tracks_exact.csv").exists()


@pytest.mark.parametrize("damage, match", [
    (lambda r: (r / "mav0/cam0/sensor.yaml").unlink(), "sensor.yaml: no such file"),
    (lambda r: (r / "mav0/cam0/sensor.yaml").write_text(
        CAM0_YAML.format(w=W, h=H, model="fov")), "'fov' is not supported"),
    (lambda r: (r / "mav0/cam0/sensor.yaml").write_text(
        CAM0_YAML.format(w=W, h=H, model="radial-tangential").replace(
            "[458.654, 457.296, 367.215, 248.375]", "[458.654, 457.296]")), "intrinsics"),
    (lambda r: (r / "mav0/cam0/sensor.yaml").write_text(
        CAM0_YAML.format(w=W + 1, h=H, model="radial-tangential")), "resolution 97 x 64"),
    (lambda r: (r / "mav0/cam0/sensor.yaml").write_text(
        CAM0_YAML.format(w=W, h=H, model="radial-tangential").replace("0.999660727178",
                                                                      "0.5")), "not a rotation"),
    (lambda r: (r / "mav0/cam0/sensor.yaml").write_text("T_BS: [1, 2\n"), "not valid YAML"),
    (lambda r: next((r / "mav0/cam0/data").glob("*.png")).unlink(), "missing"),
    (lambda r: (r / "mav0/imu0/data.csv").write_text(
        IMU_HEADER + "\n2,0,0,0,0,0,0\n1,0,0,0,0,0,0\n"), "strictly increasing"),
    (lambda r: (r / "mav0/imu0/data.csv").write_text(
        IMU_HEADER + "\n1,0,0\n"), "line 2: expected 4 fields"),
    (lambda r: (r / "mav0/imu0/data.csv").write_text(
        IMU_HEADER + "\n1,a,0,0\n2,0,0,0\n"), "numbers"),
    (lambda r: (r / "mav0/imu0/data.csv").write_text(
        IMU_HEADER + "\n1,0,0,0\n2,0,0,0\n"), "does not cover"),
])
def test_malformed_recordings_give_clear_errors(tmp_path, damage, match):
    _recording(tmp_path / "rec")
    damage(tmp_path / "rec")
    with pytest.raises(LogFormatError, match=match):
        import_euroc(tmp_path / "rec", tmp_path / "log")


def test_not_a_recording(tmp_path):
    with pytest.raises(LogFormatError, match="not a EuRoC recording"):
        import_euroc(tmp_path, tmp_path / "log")
    with pytest.raises(ValueError, match="gyro_window_s"):
        import_euroc(tmp_path, tmp_path / "log", gyro_window_s=-1.0)


def test_camera_reader_accepts_a_file_without_directive(tmp_path):
    p = tmp_path / "sensor.yaml"
    p.write_text(CAM0_YAML.format(w=752, h=480, model="radial-tangential").split("---\n", 1)[1])
    assert read_sensor_yaml(p)["rate_hz"] == 20
    assert read_euroc_camera(p).width == 752
