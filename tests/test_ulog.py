"""import-ulog: ULog files written here per PX4's ULog specification (file header, definitions
section with flag bits, formats, info and parameter messages; data section with subscriptions,
data, logging and sync messages), read back through pyulog; truth, camera times, bad input."""
import struct

import cv2
import numpy as np
import pytest

from vgraph.cli import main
from vgraph.datasets.csv_tables import LogFormatError
from vgraph.datasets.flightlog import read_frames, read_truth
from vgraph.datasets.ulog import import_ulog, interpolate_with_gaps

START_US = 1_000_000          # the ULog header's start time, boot clock
_CODES = {"uint64_t": "Q", "int64_t": "q", "uint32_t": "I", "int32_t": "i", "uint16_t": "H",
          "int16_t": "h", "uint8_t": "B", "int8_t": "b", "bool": "?", "float": "f",
          "double": "d", "char": "c"}


class UlogWriter:
    """A ULog file, message by message (little-endian, as the specification says)."""

    def __init__(self, start_us=START_US):
        self.buf = bytearray(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", start_us))
        # flag bits: 8 compat, 8 incompat flags, 3 appended offsets (none)
        self._msg("B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
        self.formats, self.ids = {}, {}

    def _msg(self, kind, payload):
        self.buf += struct.pack("<HB", len(payload), ord(kind)) + payload

    def info(self, key, value):
        raw = value.encode()
        typed = f"char[{len(raw)}] {key}".encode()
        self._msg("I", bytes([len(typed)]) + typed + raw)

    def parameter(self, name, value):
        typed = f"float {name}".encode()
        self._msg("P", bytes([len(typed)]) + typed + struct.pack("<f", value))

    def format(self, name, fields):
        """``fields``: (type, name) pairs, arrays as ``float[3]``; padding as PX4 writes it."""
        self.formats[name] = fields
        self._msg("F", (name + ":" + "".join(f"{t} {n};" for t, n in fields)).encode())

    def subscribe(self, name, msg_id, multi_id=0):
        self.ids[msg_id] = name
        self._msg("A", struct.pack("<BH", multi_id, msg_id) + name.encode())

    def data(self, msg_id, **values):
        fields = list(self.formats[self.ids[msg_id]])
        while fields and fields[-1][1].startswith("_padding"):
            fields.pop()            # the spec: a trailing padding field is not logged
        out = bytearray(struct.pack("<H", msg_id))
        for t, n in fields:
            base, _, count = t.partition("[")
            k = int(count[:-1]) if count else 0
            v = values.get(n, [0] * k if k else 0)
            out += struct.pack("<" + _CODES[base] * max(k, 1), *(v if k else [v]))
        self._msg("D", bytes(out))

    def log_text(self, t_us, text):
        self._msg("L", bytes([ord("6")]) + struct.pack("<Q", t_us) + text.encode())

    def sync(self):
        self._msg("S", b"\x2f\x73\x13\x20\x25\x0c\xbb\x12")

    def save(self, path):
        path.write_bytes(bytes(self.buf))
        return path


FORMATS = {
    "vehicle_angular_velocity": [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
                                 ("float[3]", "xyz"), ("float[3]", "xyz_derivative")],
    "sensor_combined": [("uint64_t", "timestamp"), ("float[3]", "gyro_rad"),
                        ("uint32_t", "gyro_integral_dt"),
                        ("int32_t", "accelerometer_timestamp_relative"),
                        ("float[3]", "accelerometer_m_s2"),
                        ("uint32_t", "accelerometer_integral_dt"),
                        ("uint8_t", "accelerometer_clipping"), ("uint8_t", "gyro_clipping"),
                        ("uint8_t", "accel_calibration_count"),
                        ("uint8_t", "gyro_calibration_count")],
    "estimator_sensor_bias": [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
                              ("uint32_t", "gyro_device_id"), ("float[3]", "gyro_bias"),
                              ("float", "gyro_bias_limit"), ("float[3]", "gyro_bias_variance"),
                              ("bool", "gyro_bias_valid"), ("bool", "gyro_bias_stable"),
                              ("uint8_t[2]", "_padding0")],
    "airflow_aoa": [("uint64_t", "timestamp"), ("float", "aoa_rad"), ("bool", "valid"),
                    ("uint8_t[3]", "_padding0")],
    "airflow_slip": [("uint64_t", "timestamp"), ("float", "slip_rad"), ("bool", "valid"),
                     ("uint8_t[3]", "_padding0")],
    "camera_capture": [("uint64_t", "timestamp"), ("uint64_t", "timestamp_utc"),
                       ("double", "lat"), ("double", "lon"), ("float", "alt"),
                       ("float", "ground_distance"), ("float[4]", "q"), ("uint32_t", "seq"),
                       ("int8_t", "result"), ("uint8_t[3]", "_padding0")],
    "camera_trigger": [("uint64_t", "timestamp"), ("uint64_t", "timestamp_utc"),
                       ("uint32_t", "seq"), ("bool", "feedback"), ("uint8_t[3]", "_padding0")],
}


def rates(t):
    """The flight's body rates at times t (s), rad/s, shape (N, 3)."""
    t = np.asarray(t, dtype=float)
    return np.column_stack([0.3 * np.sin(np.pi * t), 0.1 * np.cos(2.0 * t), 0.05 * t - 0.02])


def alpha(t):
    return 0.05 + 0.01 * np.asarray(t)        # linear: interpolation reproduces it


def beta(t):
    return -0.02 + 0.004 * np.asarray(t)


def gyro_bias(t):
    t = np.asarray(t, dtype=float)
    return np.column_stack([0.01 + 0.001 * t, -0.02 + 0 * t, 0.005 - 0.0005 * t])


FIRST_SEQ, N_FRAMES, MISSING_SEQ, FAILED_SEQ = 7, 12, 10, 14
CAM_DT_US, CAM_START_US = 33_333, 1_300_000
T_END_US = 2_000_000


def camera_rows():
    """(seq, boot time us) of the captures taken; one missing from the log, one failed."""
    return [(FIRST_SEQ + k, CAM_START_US + k * CAM_DT_US) for k in range(N_FRAMES)]


def flight(path, rate_topic="vehicle_angular_velocity", vanes=True, camera="camera_capture",
           bias=True):
    """Write a 1 s ULog: rates at 250 Hz, vanes at 50 Hz (some invalid), camera at 30 Hz."""
    w = UlogWriter()
    topics = [rate_topic] + (["estimator_sensor_bias"] if bias and rate_topic ==
                             "sensor_combined" else []) \
        + (["airflow_aoa", "airflow_slip"] if vanes else []) + ([camera] if camera else [])
    for name in topics:
        w.format(name, FORMATS[name])
    w.info("sys_name", "PX4")
    w.parameter("SENS_BOARD_ROT", 0.0)
    for i, name in enumerate(topics):
        w.subscribe(name, i)
    ids = {name: i for i, name in enumerate(topics)}
    events = []
    for t_us in range(START_US, T_END_US, 4000):
        events.append((t_us, rate_topic))
    if vanes:
        for t_us in range(START_US, T_END_US, 20_000):
            events.append((t_us + 1, "airflow_aoa"))
            events.append((t_us + 2, "airflow_slip"))
    if bias and rate_topic == "sensor_combined":
        for t_us in range(START_US, T_END_US, 100_000):
            events.append((t_us + 3, "estimator_sensor_bias"))
    if camera:
        for seq, t_us in camera_rows():
            events.append((t_us, camera, seq))
    aoa_k = 0
    for ev in sorted(events, key=lambda e: e[0]):
        t_us, name = ev[0], ev[1]
        t = (t_us - START_US) * 1e-6
        if name == "vehicle_angular_velocity":
            ts = t_us - 500           # the sample is 0.5 ms older than the message
            w.data(ids[name], timestamp=t_us, timestamp_sample=ts,
                   xyz=rates((ts - START_US) * 1e-6)[0].tolist())
        elif name == "sensor_combined":
            g = rates(t)[0] + (gyro_bias(t)[0] if bias else 0.0)
            w.data(ids[name], timestamp=t_us, gyro_rad=g.tolist(), gyro_integral_dt=4000)
        elif name == "estimator_sensor_bias":
            valid = t < 0.9           # the last estimate is marked invalid, and is nonsense
            b = gyro_bias(t)[0] if valid else np.array([5.0, 5.0, 5.0])
            w.data(ids[name], timestamp=t_us, timestamp_sample=t_us, gyro_bias=b.tolist(),
                   gyro_bias_valid=valid, gyro_bias_stable=True)
        elif name == "airflow_aoa":
            aoa_k += 1
            valid = aoa_k % 7 != 0        # every 7th sample out of the vane's range
            w.data(ids[name], timestamp=t_us, aoa_rad=float(alpha(t)) if valid else 9.0,
                   valid=valid)
        elif name == "airflow_slip":
            w.data(ids[name], timestamp=t_us, slip_rad=float(beta(t)), valid=True)
        else:
            seq = ev[2]
            if seq == MISSING_SEQ:
                continue                    # a logger dropout lost this capture
            fields = {"timestamp": t_us, "timestamp_utc": 1_700_000_000_000_000 + t_us,
                      "seq": seq}
            if name == "camera_capture":
                # a failed capture took no image: it is no frame of the video
                fields["result"] = 0 if seq == FAILED_SEQ else 1
            w.data(ids[name], **fields)
        if t_us == 1_500_000:
            w.log_text(t_us, "mission started")
            w.sync()
    return w.save(path)


def _frame_times_expected(camera="camera_capture"):
    """Boot times of the video's frames, us: every seq from the first to the last but a failed
    capture's (a trigger has no result)."""
    return np.array([t for seq, t in camera_rows()
                     if camera != "camera_capture" or seq != FAILED_SEQ], dtype=float)


# ---------------------------------------------------------------------------------------------

def test_angular_velocity_vanes_and_camera_times(tmp_path):
    ulg = flight(tmp_path / "flight.ulg")
    out = tmp_path / "log"
    result = import_ulog(ulg, out)
    assert sorted(p.name for p in out.iterdir()) == ["truth.csv"]     # no video: truth only
    truth = read_truth(out / "truth.csv")
    t0 = CAM_START_US
    assert result.t0_us == t0 and result.camera_source == "camera_capture"
    assert result.rate_source == "vehicle_angular_velocity" and result.bias_source is None
    assert result.wind_sources == ("airflow_aoa", "airflow_slip")
    # rates at their sample times (timestamp_sample), on the first frame's clock
    t_boot = truth["t_s"] + (t0 - START_US) * 1e-6
    w = np.column_stack([truth[c] for c in ("p_rad_s", "q_rad_s", "r_rad_s")])
    np.testing.assert_allclose(w, rates(t_boot), atol=2e-7)            # float32 in the file
    np.testing.assert_allclose(np.diff(truth["t_s"]), 0.004, atol=1e-9)
    assert truth["t_s"][0] == pytest.approx((START_US + 3500 - t0) * 1e-6, abs=1e-9)
    np.testing.assert_allclose(truth["alpha_rad"], alpha(t_boot), atol=1e-6)
    np.testing.assert_allclose(truth["beta_rad"], beta(t_boot), atol=1e-6)
    # frame times: capture times from the first, the lost seq interpolated, the failed one out
    np.testing.assert_allclose(result.frame_times_s, (_frame_times_expected() - t0) * 1e-6,
                               atol=1e-9)
    assert result.n_seq_filled == 1 and len(result.frame_times_s) == N_FRAMES - 1
    assert result.utc_first_frame_us == 1_700_000_000_000_000 + t0


def test_sensor_combined_is_bias_corrected(tmp_path):
    ulg = flight(tmp_path / "gyro.ulg", rate_topic="sensor_combined", vanes=False,
                 camera="camera_trigger")
    result = import_ulog(ulg, tmp_path / "log")
    assert result.rate_source == "sensor_combined"
    assert result.bias_source == "estimator_sensor_bias" and result.camera_source == \
        "camera_trigger"
    truth = read_truth(tmp_path / "log" / "truth.csv")
    assert "alpha_rad" not in truth and "beta_rad" not in truth
    np.testing.assert_allclose(result.frame_times_s, (_frame_times_expected("camera_trigger")
                                                      - CAM_START_US) * 1e-6, atol=1e-9)
    assert result.n_seq_filled == 1
    t = truth["t_s"] + (CAM_START_US - START_US) * 1e-6     # since the log's start
    w = np.column_stack([truth[c] for c in ("p_rad_s", "q_rad_s", "r_rad_s")])
    # the bias is linear and sampled at 10 Hz: interpolation recovers it between samples, and
    # the invalid (5 rad/s) estimate at 0.9 s is ignored (held at 0.8 s's value after that)
    expected_bias = gyro_bias(np.minimum(t, 0.8))
    np.testing.assert_allclose(w, rates(t) + gyro_bias(t) - expected_bias, atol=1e-6)
    assert np.abs(w - rates(t)).max() < 2e-4        # the uncorrected gyro is 0.02 rad/s off
    # and without the bias topic the raw gyro is taken as it is
    raw = import_ulog(flight(tmp_path / "raw.ulg", rate_topic="sensor_combined", vanes=False,
                             bias=False), tmp_path / "raw")
    assert raw.bias_source is None


def test_video_frames_get_the_flight_computer_clock(tmp_path):
    ulg = flight(tmp_path / "flight.ulg")
    images = tmp_path / "images"
    images.mkdir()
    for k in range(N_FRAMES - 1):
        img = np.full((48, 64), 40 + 10 * k, np.uint8)
        cv2.imwrite(str(images / f"img{k}.png"), img)
    calib = write_calib(tmp_path / "calib.yaml")
    out = tmp_path / "log"
    assert main(["import-ulog", str(ulg), "--video", str(images), "--calib", str(calib),
                 "--out", str(out), "--quiet"]) == 0
    frames = read_frames(out / "frames.csv")
    np.testing.assert_allclose(frames["t_s"], (_frame_times_expected() - CAM_START_US) * 1e-6,
                               atol=1e-12)
    assert sorted(p.name for p in out.iterdir()) == ["camera.yaml", "frames", "frames.csv",
                                                     "truth.csv"]
    assert len(list((out / "frames").iterdir())) == N_FRAMES - 1
    # one image too few for the camera's frames: refused, naming the ULog's times
    (images / f"img{N_FRAMES - 2}.png").unlink()
    with pytest.raises(LogFormatError, match=r"flight\.ulg \(camera_capture times\)"):
        import_ulog(ulg, tmp_path / "short", video=images, calib=calib)
    assert not (tmp_path / "short").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def write_calib(path):
    """A ROS camera_info-style OpenCV calibration of a 64 x 48 camera."""
    path.write_text("image_width: 64\nimage_height: 48\ncamera_matrix: {rows: 3, cols: 3, "
                    "data: [50, 0, 31.5, 0, 50, 23.5, 0, 0, 1]}\ndistortion_model: plumb_bob\n"
                    "distortion_coefficients: {rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}\n")
    return path


def _one_line_error(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("vgraph: error: ") and err.count("\n") == 1, err
    return err


@pytest.mark.parametrize("cut", [10, 200, -3, -1])
def test_truncated_file_is_refused(tmp_path, capsys, cut):
    ulg = flight(tmp_path / "flight.ulg")
    data = ulg.read_bytes()
    ulg.write_bytes(data[:cut])
    out = tmp_path / "log"
    err = _one_line_error(capsys, ["import-ulog", str(ulg), "--out", str(out)])
    assert str(ulg) in err and "truncated" in err
    assert not out.exists() and list(tmp_path.iterdir()) == [ulg]


def test_bad_files_and_missing_topics(tmp_path, capsys):
    not_ulog = tmp_path / "notes.ulg"
    not_ulog.write_text("this is not a flight log at all\n")
    err = _one_line_error(capsys, ["import-ulog", str(not_ulog), "--out", str(tmp_path / "a")])
    assert "notes.ulg: not a ULog file" in err
    err = _one_line_error(capsys, ["import-ulog", str(tmp_path / "none.ulg"), "--out",
                                   str(tmp_path / "a")])
    assert "none.ulg: no such ULog file" in err
    # a log with vanes and camera but no rate topic
    w = UlogWriter()
    w.format("airflow_aoa", FORMATS["airflow_aoa"])
    w.subscribe("airflow_aoa", 0)
    w.data(0, timestamp=START_US, aoa_rad=0.1, valid=True)
    norate = w.save(tmp_path / "norate.ulg")
    err = _one_line_error(capsys, ["import-ulog", str(norate), "--out", str(tmp_path / "a")])
    assert "norate.ulg: no rate topic" in err and "vehicle_angular_velocity" in err
    # a rate topic without its field (an unexpected message definition)
    w = UlogWriter()
    w.format("vehicle_angular_velocity", [("uint64_t", "timestamp"), ("float", "rollspeed")])
    w.subscribe("vehicle_angular_velocity", 0)
    w.data(0, timestamp=START_US, rollspeed=0.1)
    old = w.save(tmp_path / "old.ulg")
    err = _one_line_error(capsys, ["import-ulog", str(old), "--out", str(tmp_path / "a")])
    assert "old.ulg: topic vehicle_angular_velocity has no field xyz[0]" in err
    # --video on a log without camera times
    nocam = flight(tmp_path / "nocam.ulg", camera=None)
    write_calib(tmp_path / "calib.yaml")
    err = _one_line_error(capsys, ["import-ulog", str(nocam), "--video", str(tmp_path),
                                   "--calib", str(tmp_path / "calib.yaml"), "--out",
                                   str(tmp_path / "a")])
    assert "nocam.ulg: has no camera times" in err
    err = _one_line_error(capsys, ["import-ulog", str(nocam), "--video", str(tmp_path),
                                   "--out", str(tmp_path / "a")])
    assert "--video and --calib go together" in err
    assert not (tmp_path / "a").exists()


def test_failed_import_leaves_an_old_log_as_it_was(tmp_path, capsys):
    out = tmp_path / "log"
    import_ulog(flight(tmp_path / "good.ulg"), out)
    before = (out / "truth.csv").read_bytes()
    bad = tmp_path / "bad.ulg"
    bad.write_bytes((tmp_path / "good.ulg").read_bytes()[:-5])
    _one_line_error(capsys, ["import-ulog", str(bad), "--out", str(out), "--force"])
    assert (out / "truth.csv").read_bytes() == before
    # without --force an existing log is not replaced, before any reading
    _one_line_error(capsys, ["import-ulog", str(tmp_path / "good.ulg"), "--out", str(out)])
    assert (out / "truth.csv").read_bytes() == before


def test_interpolation_does_not_bridge_gaps():
    t = np.array([0.0, 1.0, 2.0, 10.0, 11.0])
    x = 2.0 * t
    v, ok = interpolate_with_gaps([-1.0, 0.5, 2.0, 5.0, 10.5, 12.0], t, x, max_gap=1.5)
    assert ok.tolist() == [False, True, True, False, True, False]
    np.testing.assert_allclose(v[ok], [1.0, 4.0, 21.0])


def test_appended_data_section_is_followed(tmp_path):
    """A log whose first data section ends mid-message and goes on at an appended offset (the
    flag bits' DATA_APPENDED; each section subscribes to its own topics): read in full, not
    taken for a truncated file."""
    w = UlogWriter()
    w.format("vehicle_angular_velocity", FORMATS["vehicle_angular_velocity"])
    w.format("camera_trigger", FORMATS["camera_trigger"])
    w.subscribe("vehicle_angular_velocity", 0)
    times = list(range(START_US, START_US + 200_000, 4000))
    for t_us in times:
        w.data(0, timestamp=t_us, timestamp_sample=t_us, xyz=[0.1, 0.2, 0.3])
    w.buf += struct.pack("<HB", 60, ord("D")) + bytes(10)      # cut: 10 of its 60 bytes
    offset = len(w.buf)
    w.subscribe("camera_trigger", 1)
    for k in range(4):
        w.data(1, timestamp=START_US + 10_000 + 50_000 * k, seq=k)
    # the flag bits message (the first after the header): incompat bit 0, the offset
    w.buf[16 + 3:16 + 3 + 40] = bytes(8) + bytes([1]) + bytes(7) + struct.pack("<3Q", offset,
                                                                               0, 0)
    ulg = w.save(tmp_path / "appended.ulg")
    r = import_ulog(ulg, tmp_path / "log")
    np.testing.assert_allclose(r.truth["t_s"], (np.array(times) - START_US - 10_000) * 1e-6,
                               atol=1e-12)
    np.testing.assert_allclose(r.frame_times_s, [0.0, 0.05, 0.1, 0.15], atol=1e-12)
    # without the flag the same bytes are a damaged file
    w.buf[16 + 3:16 + 3 + 40] = bytes(40)
    with pytest.raises(LogFormatError, match="appended.ulg"):
        import_ulog(w.save(tmp_path / "appended.ulg"), tmp_path / "log2")
