"""import-bag: small ROS 1 and ROS 2 bags written with rosbags' own writers (a few 64 x 48
frames, an IMU, a CameraInfo); images, times, calibration and gyro axes recovered; bad input."""
import cv2
import numpy as np
import pytest

from vgraph.cli import main
from vgraph.datasets.calibration import MOUNTS
from vgraph.datasets.csv_tables import LogFormatError
from vgraph.datasets.flightlog import read_camera, read_frames, read_truth
from vgraph.datasets.rosbag import import_bag

W, H, N_FRAMES = 64, 48, 5
FRAME_DT_NS, IMU_DT_NS = 50_000_000, 5_000_000
T0_NS = 1_700_000_000 * 1_000_000_000 + 123_456_789        # the first image's stamp
K = [52.0, 0.0, 31.5, 0.0, 51.0, 23.0, 0.0, 0.0, 1.0]
# A REP-103 IMU (x forward, y left, z up): body = FLU turned 180 deg about x.
R_BODY_IMU = np.diag([1.0, -1.0, -1.0])


def picture(k):
    """Frame k: an RGB pattern whose grey version is known, (H, W, 3) uint8."""
    y, x = np.mgrid[0:H, 0:W]
    return np.dstack([(x * 4 + 10 * k) % 256, (y * 5) % 256, ((x + y) * 3) % 256]
                     ).astype(np.uint8)


def rates_imu(t_s):
    """Gyro in the IMU's axes at t_s (from the first image), rad/s, (3,)."""
    return np.array([0.2 * np.sin(3.0 * t_s), 0.1 + 0.05 * t_s, -0.3 * np.cos(2.0 * t_s)])


def write_bag(path, ros, encoding="rgb8", compressed=None, stamp_zero=False, info=True,
              imu=True, step_pad=4):
    """A bag of N_FRAMES images on /cam0/image_raw (or .../compressed), Imu on /imu0 at
    200 Hz from 0.1 s before the first image to after the last, CameraInfo on
    /cam0/camera_info."""
    from rosbags.typesys import Stores, get_typestore

    if ros == 1:
        from rosbags.rosbag1 import Writer
        store = get_typestore(Stores.ROS1_NOETIC)
        writer, ser = Writer(path), store.serialize_ros1
    else:
        from rosbags.rosbag2 import Writer
        store = get_typestore(Stores.ROS2_HUMBLE)
        writer, ser = Writer(path, version=9), store.serialize_cdr
    T = store.types
    Time = T["builtin_interfaces/msg/Time"]

    def header(ns, frame_id):
        kw = {"seq": 0} if ros == 1 else {}
        return T["std_msgs/msg/Header"](**kw, stamp=Time(sec=ns // 10 ** 9,
                                                         nanosec=ns % 10 ** 9),
                                        frame_id=frame_id)

    events = []
    for k in range(N_FRAMES):
        events.append((T0_NS + k * FRAME_DT_NS, "image", k))
    if imu:
        for ns in range(T0_NS - 100_000_000, T0_NS + N_FRAMES * FRAME_DT_NS, IMU_DT_NS):
            events.append((ns, "imu", ns))
    if info:
        events.append((T0_NS - 1, "info", 0))
    with writer:
        img_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
        topic = "/cam0/image_raw" + ("/compressed" if compressed else "")
        conns = {"image": writer.add_connection(topic, img_type, typestore=store)}
        if imu:
            conns["imu"] = writer.add_connection("/imu0", "sensor_msgs/msg/Imu", typestore=store)
        if info:
            conns["info"] = writer.add_connection("/cam0/camera_info",
                                                  "sensor_msgs/msg/CameraInfo", typestore=store)
        for ns, kind, arg in sorted(events):
            bag_ns = ns + 2_000_000         # received 2 ms after the stamp
            if kind == "image":
                rgb = picture(arg)
                hdr = header(0 if stamp_zero else ns, "cam0")
                if compressed:
                    ok, buf = cv2.imencode("." + compressed, cv2.cvtColor(rgb,
                                                                          cv2.COLOR_RGB2BGR))
                    msg = T[img_type](header=hdr, format=compressed,
                                      data=np.frombuffer(buf.tobytes(), np.uint8))
                else:
                    img = {"rgb8": rgb, "bgr8": rgb[:, :, ::-1],
                           "mono8": cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)[:, :, None],
                           "mono16": np.zeros((H, W, 2), np.uint8)}[encoding]
                    ch = img.shape[2]
                    step = W * ch + step_pad            # padded rows, as some drivers send
                    rows = np.zeros((H, step), np.uint8)
                    rows[:, :W * ch] = img.reshape(H, W * ch)
                    msg = T[img_type](header=hdr, height=H, width=W, encoding=encoding,
                                      is_bigendian=0, step=step, data=rows.ravel())
            elif kind == "imu":
                V = T["geometry_msgs/msg/Vector3"]
                w = rates_imu((arg - T0_NS) * 1e-9)
                msg = T["sensor_msgs/msg/Imu"](
                    header=header(arg, "imu0"),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=np.zeros(9), angular_velocity=V(x=w[0], y=w[1],
                                                                           z=w[2]),
                    angular_velocity_covariance=np.zeros(9),
                    linear_acceleration=V(x=0.0, y=0.0, z=9.81),
                    linear_acceleration_covariance=np.zeros(9))
            else:
                Roi = T["sensor_msgs/msg/RegionOfInterest"]
                names = ("D", "K", "R", "P") if ros == 1 else ("d", "k", "r", "p")
                mats = dict(zip(names, (np.array([0.01, -0.002, 0.0, 0.0, 0.0]), np.array(K),
                                        np.eye(3).ravel(), np.zeros(12))))
                msg = T["sensor_msgs/msg/CameraInfo"](
                    header=header(ns, "cam0"), height=H, width=W,
                    distortion_model="plumb_bob", **mats, binning_x=0, binning_y=0,
                    roi=Roi(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
            conn = conns[kind]
            writer.write(conn, bag_ns, ser(msg, conn.msgtype))
    return path


def grey(k, compressed=None):
    """Frame k as the log should hold it: the picture's grey, or for JPEG (lossy) the grey of
    what the JPEG decodes to."""
    bgr = cv2.cvtColor(picture(k), cv2.COLOR_RGB2BGR)
    if compressed == "jpg":
        bgr = cv2.imdecode(cv2.imencode(".jpg", bgr)[1], cv2.IMREAD_UNCHANGED)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)


def _check_frames(log, compressed=None):
    frames = read_frames(log / "frames.csv")
    np.testing.assert_allclose(frames["t_s"], np.arange(N_FRAMES) * FRAME_DT_NS * 1e-9,
                               atol=1e-12)
    for k, f in enumerate(frames["file"]):
        img = cv2.imread(str(log / f), cv2.IMREAD_UNCHANGED)
        assert img.shape == (H, W) and img.dtype == np.uint8
        np.testing.assert_array_equal(img, grey(k, compressed))


def _check_gyro(log, R=np.eye(3)):
    truth = read_truth(log / "truth.csv")
    assert truth["t_s"][0] == pytest.approx(-0.1, abs=1e-12)
    assert len(truth["t_s"]) == (100_000_000 + N_FRAMES * FRAME_DT_NS) // IMU_DT_NS
    w = np.column_stack([truth[c] for c in ("p_rad_s", "q_rad_s", "r_rad_s")])
    expected = np.array([R @ rates_imu(t) for t in truth["t_s"]])
    np.testing.assert_allclose(w, expected, atol=1e-12)


@pytest.mark.parametrize("ros", [1, 2])
def test_raw_images_camera_info_and_gyro(tmp_path, ros, capsys):
    bag = write_bag(tmp_path / ("flight.bag" if ros == 1 else "flight"), ros)
    log = tmp_path / "log"
    assert main(["import-bag", str(bag), "--image-topic", "/cam0/image_raw", "--imu-topic",
                 "/imu0", "--out", str(log), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert f"ROS {ros} bag: {N_FRAMES} frames" in out and "camera_info /cam0/camera_info" in out
    assert "the IMU's axes taken as the body's" in out
    _check_frames(log)
    _check_gyro(log)                # no Kalibr extrinsic: the IMU's axes are the body's
    cam = read_camera(log / "camera.yaml")
    assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (W, H, 52.0, 51.0, 31.5,
                                                                       23.0)
    np.testing.assert_array_equal(cam.distortion, [0.01, -0.002, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(cam.R_body_camera, MOUNTS["nose"])


@pytest.mark.parametrize("ros,encoding,compressed", [(1, "mono8", None), (2, "bgr8", None),
                                                     (1, None, "png"), (2, None, "jpg")])
def test_encodings_and_kalibr_extrinsic(tmp_path, ros, encoding, compressed):
    bag = write_bag(tmp_path / ("f.bag" if ros == 1 else "f"), ros, encoding=encoding,
                    compressed=compressed, info=False)
    # Kalibr: the camera looks out of the nose; the IMU is REP-103 (FLU)
    R_cam_imu = MOUNTS["nose"].T @ R_BODY_IMU
    chain = tmp_path / "camchain.yaml"
    chain.write_text("cam0:\n  T_cam_imu:\n" + "".join(
        f"  - [{float(r[0])!r}, {float(r[1])!r}, {float(r[2])!r}, 0.0]\n" for r in R_cam_imu)
        + "  - [0.0, 0.0, 0.0, 1.0]\n  camera_model: pinhole\n  distortion_coeffs: [0, 0, 0, 0]\n"
        f"  distortion_model: radtan\n  intrinsics: [50.0, 50.0, 31.5, 23.5]\n"
        f"  resolution: [{W}, {H}]\n")
    topic = "/cam0/image_raw" + ("/compressed" if compressed else "")
    # with the mount given, the gyro turns into the body axes through T_cam_imu
    r = import_bag(bag, topic, tmp_path / "nose", imu_topic="/imu0", calib=chain, mount="nose")
    assert r.imu_axes == "kalibr T_cam_imu" and r.mount == "option"
    assert r.image_type.endswith("CompressedImage" if compressed else "/Image")
    _check_frames(tmp_path / "nose", compressed)
    _check_gyro(tmp_path / "nose", R_BODY_IMU)
    # Kalibr's own mount makes the IMU's axes the body's: the gyro is kept as it is
    r = import_bag(bag, topic, tmp_path / "kalibr", imu_topic="/imu0", calib=chain)
    assert r.mount == "calibration"
    np.testing.assert_allclose(r.camera.R_body_camera, R_cam_imu.T, atol=1e-15)
    _check_gyro(tmp_path / "kalibr")


def test_imu_axes_option_turns_a_rep103_gyro_into_body_axes(tmp_path, capsys):
    bag = write_bag(tmp_path / "f.bag", 1)
    base = ["import-bag", str(bag), "--image-topic", "/cam0/image_raw", "--imu-topic", "/imu0",
            "--quiet"]
    assert main(base + ["--R-body-imu", "flu", "--out", str(tmp_path / "flu")]) == 0
    assert "rotated from ROS REP 103 axes" in capsys.readouterr().out
    _check_gyro(tmp_path / "flu", np.diag([1.0, -1.0, -1.0]))   # q and r change sign
    R = MOUNTS["right"] @ MOUNTS["nose"].T                      # any rotation, as 9 numbers
    text = ",".join(f"{x:.17g}" for x in R.ravel())
    assert main(base + ["--R-body-imu", text, "--out", str(tmp_path / "m")]) == 0
    _check_gyro(tmp_path / "m", R)
    for bad, message in (("up", "IMU axes must be frd or flu or R_body_imu"),
                         ("1,0,0,0,1,0,0,0,2", "forming a rotation")):
        err = _one_line_error(capsys, base + ["--R-body-imu", bad, "--out", str(tmp_path / "x")])
        assert message in err
        assert not (tmp_path / "x").exists()


def test_imu_axes_refused_beside_a_kalibr_extrinsic(tmp_path):
    bag = write_bag(tmp_path / "f.bag", 1, info=False)
    chain = tmp_path / "camchain.yaml"
    chain.write_text("cam0:\n  T_cam_imu:\n" + "".join(
        f"  - [{float(r[0])!r}, {float(r[1])!r}, {float(r[2])!r}, 0.0]\n"
        for r in MOUNTS["nose"].T) + "  - [0.0, 0.0, 0.0, 1.0]\n  camera_model: pinhole\n"
        "  distortion_coeffs: [0, 0, 0, 0]\n  distortion_model: radtan\n"
        f"  intrinsics: [50.0, 50.0, 31.5, 23.5]\n  resolution: [{W}, {H}]\n")
    with pytest.raises(ValueError, match="T_cam_imu already relates the IMU"):
        import_bag(bag, "/cam0/image_raw", tmp_path / "log", imu_topic="/imu0", calib=chain,
                   imu_axes="flu")
    assert not (tmp_path / "log").exists()


def test_zero_stamps_fall_back_to_bag_times(tmp_path):
    bag = write_bag(tmp_path / "z.bag", 1, stamp_zero=True, imu=False)
    r = import_bag(bag, "/cam0/image_raw", tmp_path / "log")
    assert r.time_source == "bag" and r.truth is None
    assert sorted(p.name for p in (tmp_path / "log").iterdir()) == ["camera.yaml", "frames",
                                                                    "frames.csv"]
    _check_frames(tmp_path / "log")


def _one_line_error(capsys, argv):
    assert main(argv + ["--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vgraph: error: ") and err.count("\n") == 1, err
    return err


def test_bad_bags_and_topics(tmp_path, capsys):
    bag = write_bag(tmp_path / "f.bag", 1)
    out = tmp_path / "log"
    base = ["import-bag", str(bag), "--out", str(out)]
    err = _one_line_error(capsys, base + ["--image-topic", "/cam1/image_raw"])
    assert "f.bag: no topic '/cam1/image_raw' (images)" in err and "/cam0/image_raw" in err
    err = _one_line_error(capsys, base + ["--image-topic", "/imu0"])
    assert "topic /imu0 holds sensor_msgs/msg/Imu" in err
    err = _one_line_error(capsys, base + ["--image-topic", "/cam0/image_raw", "--imu-topic",
                                          "/cam0/camera_info"])
    assert "CameraInfo, not sensor_msgs/msg/Imu (gyro)" in err
    # a calibration for another image size
    calib = tmp_path / "calib.yaml"
    calib.write_text("image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, "
                     "data: [500, 0, 319.5, 0, 500, 239.5, 0, 0, 1]}\n"
                     "distortion_coefficients: {rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}\n")
    err = _one_line_error(capsys, base + ["--image-topic", "/cam0/image_raw", "--calib",
                                          str(calib)])
    assert "calib.yaml: calibration is for 640 x 480 images but /cam0/image_raw message 1 is " \
           "64 x 48" in err
    # an encoding vgraph does not read
    mono16 = write_bag(tmp_path / "m.bag", 1, encoding="mono16")
    err = _one_line_error(capsys, ["import-bag", str(mono16), "--image-topic",
                                   "/cam0/image_raw", "--out", str(out)])
    assert "m.bag (/cam0/image_raw, message 1): image encoding 'mono16' is not supported" in err
    # no calibration anywhere
    noinfo = write_bag(tmp_path / "n.bag", 1, info=False)
    err = _one_line_error(capsys, ["import-bag", str(noinfo), "--image-topic",
                                   "/cam0/image_raw", "--out", str(out)])
    assert "n.bag: no calibration for /cam0/image_raw: give --calib FILE" in err
    # not a bag, a missing bag, a ROS 1 bag without its suffix, a truncated bag
    junk = tmp_path / "junk.bag"
    junk.write_text("not a bag\n")
    err = _one_line_error(capsys, ["import-bag", str(junk), "--image-topic", "/x", "--out",
                                   str(out)])
    assert "junk.bag: " in err
    err = _one_line_error(capsys, ["import-bag", str(tmp_path / "gone.bag"), "--image-topic",
                                   "/x", "--out", str(out)])
    assert "gone.bag: no such ROS bag" in err
    renamed = tmp_path / "flight.dat"
    renamed.write_bytes(bag.read_bytes())
    err = _one_line_error(capsys, ["import-bag", str(renamed), "--image-topic", "/x", "--out",
                                   str(out)])
    assert "flight.dat: is a ROS 1 bag but not named *.bag" in err
    cut = tmp_path / "cut.bag"
    cut.write_bytes(bag.read_bytes()[:len(bag.read_bytes()) // 2])
    err = _one_line_error(capsys, ["import-bag", str(cut), "--image-topic", "/cam0/image_raw",
                                   "--out", str(out)])
    assert "cut.bag: " in err
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_failed_import_leaves_an_old_log_as_it_was(tmp_path, capsys):
    good = write_bag(tmp_path / "g", 2)
    out = tmp_path / "log"
    import_bag(good, "/cam0/image_raw", out, imu_topic="/imu0")
    before = {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    bad = write_bag(tmp_path / "b", 2, encoding="mono16")
    with pytest.raises(LogFormatError, match="mono16"):
        import_bag(bad, "/cam0/image_raw", out, imu_topic="/imu0", force=True)
    assert {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
