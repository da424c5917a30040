"""The flight-log format: exact round trips, and one clear error for every kind of broken file."""
import dataclasses
import os
import stat

import numpy as np
import pytest

from vgraph.datasets import flightlog as fl
from vgraph.datasets.camera import CameraModel
from vgraph.datasets.synthetic import camera_mount
from vgraph.results import FrameEstimate, estimates_to_columns

TRACKS_HEADER = "frame,t_s,track_id,x_px,y_px\n"
TRUTH_HEADER = "t_s,p_rad_s,q_rad_s,r_rad_s,alpha_rad,beta_rad\n"
EST_HEADER = "t_s,p_rad_s,q_rad_s,r_rad_s,alpha_rad,beta_rad,n_features,status\n"


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def _assert_tables_equal(a, b):
    assert list(a) == list(b)
    for c in a:
        assert np.asarray(a[c]).dtype.kind == np.asarray(b[c]).dtype.kind, c
        if np.asarray(a[c]).dtype.kind == "f":
            np.testing.assert_array_equal(a[c], b[c], err_msg=c)  # exact, NaN == NaN
        else:
            assert list(a[c]) == list(b[c]), c


def _camera(rng, **kwargs):
    return CameraModel.from_fov(
        800, 600, 1.1, R_body_camera=camera_mount(rng.uniform(0, 1), rng.uniform(-1, 1),
                                                  rng.uniform(-1, 1)),
        distortion=rng.normal(scale=0.05, size=5), **kwargs)


# ---------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("trim", [None, 87.123456789012345])
def test_camera_round_trip_is_exact(tmp_path, rng, trim):
    cam = _camera(rng, trim_speed_m_s=trim)
    cam = dataclasses.replace(cam, fx=cam.fx * (1 + 1e-13), cy=cam.cy + np.pi)
    fl.write_camera(tmp_path / "camera.yaml", cam)
    back = fl.read_camera(tmp_path / "camera.yaml")
    for f in dataclasses.fields(CameraModel):
        np.testing.assert_array_equal(getattr(back, f.name), getattr(cam, f.name), f.name)
    assert isinstance(back.width, int) and back.trim_speed_m_s == trim


def test_camera_file_holds_its_keys_in_order():
    from vgraph.datasets.camera_yaml import CAMERA_KEYS, CAMERA_REQUIRED_KEYS
    assert tuple(fl.camera_to_dict(CameraModel.from_fov(trim_speed_m_s=90.0))) == CAMERA_KEYS
    assert set(CAMERA_REQUIRED_KEYS) == set(CAMERA_KEYS) - {"distortion", "trim_speed_m_s"}


def test_camera_defaults_when_optional_keys_absent(tmp_path):
    path = _write(tmp_path, "camera.yaml", "width: 640\nheight: 480\nfx: 500\nfy: 500\n"
                  "cx: 320\ncy: 240\nR_body_camera: [[0, 0, 1], [1, 0, 0], [0, 1, 0]]\n")
    cam = fl.read_camera(path)
    np.testing.assert_array_equal(cam.distortion, np.zeros(5))
    assert cam.trim_speed_m_s is None and not cam.has_distortion


def test_tracks_round_trip_is_exact(tmp_path, rng):
    n = 50
    frame = np.repeat(np.arange(10), 5)
    tracks = {"frame": frame, "t_s": frame / 29.97 + 0.1, "track_id": rng.permutation(n),
              "x_px": rng.uniform(-0.5, 639.5, n), "y_px": rng.uniform(-0.5, 479.5, n),
              "quality": rng.random(n)}
    fl.write_tracks(tmp_path / "tracks.csv", tracks)
    back = fl.read_tracks(tmp_path / "tracks.csv")
    _assert_tables_equal(back, tracks)
    assert back["frame"].dtype == np.int64 and back["track_id"].dtype == np.int64


def test_empty_tracks_round_trip(tmp_path):
    empty = {"frame": np.zeros(0, int), "t_s": np.zeros(0), "track_id": np.zeros(0, int),
             "x_px": np.zeros(0), "y_px": np.zeros(0)}
    fl.write_tracks(tmp_path / "tracks.csv", empty)
    _assert_tables_equal(fl.read_tracks(tmp_path / "tracks.csv"), empty)


def test_truth_round_trip_keeps_extra_columns(tmp_path, rng):
    t = np.cumsum(rng.uniform(0.001, 0.1, 20))
    truth = {c: rng.normal(size=20) for c in fl.TRUTH_COLUMNS + fl.TRUTH_WIND_COLUMNS}
    truth["t_s"] = t
    truth["north_m"] = rng.normal(scale=1e4, size=20)
    truth["phase"] = np.array(["climb"] * 10 + ["roll"] * 10, dtype=object)
    fl.write_truth(tmp_path / "truth.csv", truth)
    _assert_tables_equal(fl.read_truth(tmp_path / "truth.csv"), truth)


def test_gyro_only_truth_round_trips_without_wind_angles(tmp_path, rng):
    truth = {c: rng.normal(size=5) for c in fl.TRUTH_COLUMNS}
    truth["t_s"] = np.arange(5.0)
    fl.write_truth(tmp_path / "truth.csv", truth)
    assert (tmp_path / "truth.csv").read_text().splitlines()[0] == "t_s,p_rad_s,q_rad_s,r_rad_s"
    back = fl.read_truth(tmp_path / "truth.csv")
    assert "alpha_rad" not in back
    _assert_tables_equal(back, truth)


def test_estimates_round_trip_with_nan_for_failed_frames(tmp_path, rng):
    est = [FrameEstimate(t_s=0.1 * k, omega=rng.normal(size=3), alpha=0.05, beta=-0.02,
                         sigma_omega=np.abs(rng.normal(size=3)), sigma_alpha=0.01,
                         n_features=200 + k) for k in range(5)]
    est[2] = FrameEstimate(t_s=0.2, n_features=3, status="too_few_features")
    est[3].sigma_beta = np.nan  # a method without a beta sigma
    table = estimates_to_columns(est)
    fl.write_estimates(tmp_path / "estimates.csv", table)
    back = fl.read_estimates(tmp_path / "estimates.csv")
    _assert_tables_equal(back, table)
    assert list(back["status"]) == ["ok", "ok", "too_few_features", "ok", "ok"]


def test_estimates_accept_empty_values_when_status_not_ok(tmp_path):
    path = _write(tmp_path, "estimates.csv", EST_HEADER + "0.0,0.1,0.2,0.3,0.04,0.05,100,ok\n"
                  "0.1,,,,,,2,too_few_features\n0.2,nan,inf,,,,0,no_image\n")
    back = fl.read_estimates(path)
    assert np.all(np.isnan([back[c][1] for c in fl.ESTIMATE_VALUE_COLUMNS]))
    assert back["p_rad_s"][0] == 0.1 and back["n_features"].tolist() == [100, 2, 0]


def test_log_round_trip(synthetic_log, tmp_path):
    log = synthetic_log(n_frames=5, n_points=40)
    fl.write_log(tmp_path / "log", log)
    back = fl.read_log(tmp_path / "log")
    assert back.path == str(tmp_path / "log")
    _assert_tables_equal(back.tracks, log.tracks)
    _assert_tables_equal(back.truth, log.truth)
    assert back.camera.fx == log.camera.fx
    np.testing.assert_array_equal(back.camera.R_body_camera, log.camera.R_body_camera)


def test_log_without_truth(synthetic_log, tmp_path):
    log = synthetic_log(n_frames=3, n_points=10)
    fl.write_log(tmp_path / "log", log.camera, log.tracks)
    assert fl.read_log(tmp_path / "log").truth is None


def test_lenient_but_unambiguous_input_is_read(tmp_path):
    # CRLF line ends, spaces, a blank line, an integral float frame, a trailing blank line.
    text = ("frame, t_s ,track_id,x_px,y_px\r\n0,0.0,1,10.5,20.25\r\n\r\n"
            "1.0,0.5, 1 ,11,21\r\n\r\n")
    back = fl.read_tracks(_write(tmp_path, "tracks.csv", text))
    assert back["frame"].tolist() == [0, 1] and back["track_id"].tolist() == [1, 1]
    assert back["x_px"].tolist() == [10.5, 11.0]


# ---------------------------------------------------------------------------- broken files

ROW = "0,0.0,1,10.0,20.0\n"
BROKEN_TRACKS = {
    "missing column": (TRACKS_HEADER.replace(",y_px", ""), r"line 1: missing column\(s\) y_px"),
    "non-numeric": (TRACKS_HEADER + ROW + "0,0.0,2,abc,20.0\n",
                    r"line 3: non-numeric value 'abc' in column x_px"),
    "nan": (TRACKS_HEADER + ROW + "0,0.0,2,nan,20.0\n",
        r"line 3: non-finite value nan in column x_px"),
    "inf": (TRACKS_HEADER + ROW + "0,0.0,2,1.0,-inf\n",
        r"line 3: non-finite value -inf in column y_px"),
    "time backwards": (TRACKS_HEADER + ROW + "1,0.5,1,1,1\n2,0.4,1,1,1\n",
                       r"line 4: time going backwards"),
    "repeated time": (TRACKS_HEADER + ROW + "1,0.0,1,1,1\n", r"line 3: repeated time"),
    "two times in a frame": (TRACKS_HEADER + ROW + "0,0.1,2,1,1\n",
        r"line 3: frame 0 has two times"),
    "frames not sorted": (TRACKS_HEADER + "1,0.1,1,1,1\n" + ROW, r"line 3: frames not sorted"),
    "negative frame": (TRACKS_HEADER + "-1,0.0,1,1,1\n", r"line 2: negative frame -1"),
    "non-integer track_id": (TRACKS_HEADER + ROW + "0,0.0,2.5,1,1\n",
                             r"line 3: non-integer track_id 2.5"),
    "non-integer frame": (TRACKS_HEADER + ROW + "0.5,0.1,2,1,1\n", r"line 3: non-integer frame 0.5"),
    "negative track_id": (TRACKS_HEADER + ROW + "0,0.0,-2,1,1\n", r"line 3: negative track_id -2"),
    "duplicate": (TRACKS_HEADER + ROW + "0,0.0,2,1,1\n" + ROW,
                  r"line 4: duplicate observation of track_id 1 in frame 0"),
    "wrong field count": (TRACKS_HEADER + ROW + "0,0.0,2,1\n", r"line 3: 4 fields, expected 5"),
    "empty": ("", r"line 1: empty file"),
    "duplicate column": ("frame,t_s,track_id,x_px,x_px\n", r"line 1: duplicate column 'x_px'"),
    # After a blank line the slow path still names the true line.
    "line number after blank line": (TRACKS_HEADER + ROW + "\n0,0.0,2,nan,1\n",
                                     r"line 4: non-finite value nan"),
}


@pytest.mark.parametrize("kind", sorted(BROKEN_TRACKS))
def test_broken_tracks_are_rejected(tmp_path, kind):
    text, message = BROKEN_TRACKS[kind]
    path = _write(tmp_path, "tracks.csv", text)
    with pytest.raises(fl.LogFormatError, match=r"tracks\.csv, " + message):
        fl.read_tracks(path)


@pytest.mark.parametrize("reader, name", [(fl.read_tracks, "tracks.csv"),
                                          (fl.read_truth, "truth.csv"),
                                          (fl.read_estimates, "estimates.csv"),
                                          (fl.read_camera, "camera.yaml")])
def test_missing_file_is_rejected(tmp_path, reader, name):
    with pytest.raises(fl.LogFormatError, match=rf"{name}: missing file"):
        reader(tmp_path / name)


def test_missing_log_directory_is_rejected(tmp_path):
    with pytest.raises(fl.LogFormatError, match="missing log directory"):
        fl.read_log(tmp_path / "nope")


BROKEN_TRUTH = {
    "missing column": (TRUTH_HEADER.replace(",q_rad_s", ""),
        r"line 1: missing column\(s\) q_rad_s"),
    "nan wind angle": (TRUTH_HEADER + "0,0,0,0,0,0\n0.1,0,0,0,0,nan\n",
        r"line 3: non-finite value nan in column beta_rad"),
    "nan": (TRUTH_HEADER + "0,0,0,0,0,0\n0.1,0,0,nan,0,0\n",
        r"line 3: non-finite value nan in column r_rad_s"),
    "time backwards": (TRUTH_HEADER + "0.2,0,0,0,0,0\n0.1,0,0,0,0,0\n",
        r"line 3: time going backwards"),
    "repeated time": (TRUTH_HEADER + "0.1,0,0,0,0,0\n0.1,0,0,0,0,0\n", r"line 3: repeated time"),
    "non-numeric": (TRUTH_HEADER + "0.1,0,0,0,x,0\n",
        r"line 2: non-numeric value 'x' in column alpha_rad"),
}


@pytest.mark.parametrize("kind", sorted(BROKEN_TRUTH))
def test_broken_truth_is_rejected(tmp_path, kind):
    text, message = BROKEN_TRUTH[kind]
    with pytest.raises(fl.LogFormatError, match=r"truth\.csv, " + message):
        fl.read_truth(_write(tmp_path, "truth.csv", text))


OK_EST = "0.0,0.1,0.2,0.3,0.04,0.05,100,ok\n"
BROKEN_ESTIMATES = {
    "empty value in ok frame": (EST_HEADER + OK_EST + "0.1,,0,0,0,0,9,ok\n",
                                r"line 3: non-finite value nan in column p_rad_s"),
    "inf in ok frame": (EST_HEADER + "0.1,0,0,0,0,inf,9,ok\n",
                        r"line 2: non-finite value inf in column beta_rad"),
    "status not a word": (EST_HEADER + "0.1,0,0,0,0,0,9,not ok\n",
        r"line 2: status 'not ok' is not a word"),
    "missing status": (EST_HEADER.replace(",status", ""), r"line 1: missing column\(s\) status"),
    "time backwards": (EST_HEADER + "0.2" + OK_EST[3:] + OK_EST, r"line 3: time going backwards"),
    "negative n_features": (EST_HEADER + "0.1,0,0,0,0,0,-9,ok\n", r"line 2: negative n_features"),
}


@pytest.mark.parametrize("kind", sorted(BROKEN_ESTIMATES))
def test_broken_estimates_are_rejected(tmp_path, kind):
    text, message = BROKEN_ESTIMATES[kind]
    with pytest.raises(fl.LogFormatError, match=r"estimates\.csv, " + message):
        fl.read_estimates(_write(tmp_path, "estimates.csv", text))


def test_infinite_sigma_round_trips_but_not_minus_infinity(tmp_path):
    est = estimates_to_columns([FrameEstimate(t_s=0.0, omega=np.zeros(3), sigma_alpha=np.inf,
                                              sigma_beta=np.inf, n_features=9,
                                              status="no_parallax")])
    fl.write_estimates(tmp_path / "estimates.csv", est)
    back = fl.read_estimates(tmp_path / "estimates.csv")
    assert back["sigma_alpha_rad"][0] == np.inf and np.isnan(back["sigma_p_rad_s"][0])
    text = ("t_s,p_rad_s,q_rad_s,r_rad_s,alpha_rad,beta_rad,sigma_p_rad_s,status\n"
            "0.0,0,0,0,0,0,-inf,ok\n")
    with pytest.raises(fl.LogFormatError, match=r"line 2: non-finite value -inf"):
        fl.read_estimates(_write(tmp_path, "estimates.csv", text))


def test_negative_sigma_is_rejected(tmp_path):
    text = ("t_s,p_rad_s,q_rad_s,r_rad_s,alpha_rad,beta_rad,sigma_p_rad_s,status\n"
            "0.0,0,0,0,0,0,,ok\n0.1,0,0,0,0,0,-1,ok\n")
    with pytest.raises(fl.LogFormatError, match=r"estimates\.csv, line 3: negative sigma_p_rad_s"):
        fl.read_estimates(_write(tmp_path, "estimates.csv", text))


CAMERA_OK = ("width: 640\nheight: 480\nfx: 500.0\nfy: 500.0\ncx: 319.5\ncy: 239.5\n"
             "distortion: [0.1, 0.0, 0.0, 0.0, 0.0]\n"
             "R_body_camera: [[0, 0, 1], [1, 0, 0], [0, 1, 0]]\n")
BROKEN_CAMERA = {
    "not a mapping": ("- 1\n- 2\n", r"line 1: expected a YAML mapping"),
    "syntax error": ("width: 640\nheight: [480\nfx: 1\n", r"line \d+: YAML syntax error"),
    "missing key": (CAMERA_OK.replace("fy: 500.0\n", ""), r"line 1: missing key 'fy'"),
    "unknown key": (CAMERA_OK + "fov: 60\n", r"line 9: unknown key 'fov'"),
    "zero focal length": (CAMERA_OK.replace("fx: 500.0", "fx: 0.0"),
        r"line 3: fx must be positive"),
    "negative focal length": (CAMERA_OK.replace("fy: 500.0", "fy: -5"),
        r"line 4: fy must be positive"),
    "non-numeric focal length": (CAMERA_OK.replace("fx: 500.0", "fx: big"),
                                 r"line 3: fx must be a number"),
    "nan principal point": (CAMERA_OK.replace("cx: 319.5", "cx: .nan"),
        r"line 5: cx must be finite"),
    "non-integer width": (CAMERA_OK.replace("width: 640", "width: 640.5"),
                          r"line 1: width must be an integer"),
    "distortion length": (CAMERA_OK.replace("0.1, 0.0, 0.0, 0.0, 0.0", "0.1, 0.0, 0.0, 0.0"),
                          r"line 7: distortion must be a list of 5 numbers"),
    "non-rotation": (CAMERA_OK.replace("[0, 1, 0]]", "[0, 2, 0]]"),
        r"line 8: R_body_camera is not a rotation"),
    "reflection": (CAMERA_OK.replace("[0, 1, 0]]", "[0, -1, 0]]"),
        r"line 8: R_body_camera is not a rotation"),
    "R not 3x3": (CAMERA_OK.replace(", [0, 1, 0]]", "]"), r"line 8: R_body_camera must be a 3x3"),
    "non-positive trim speed": (CAMERA_OK + "trim_speed_m_s: 0\n",
        r"line 9: trim_speed_m_s must be positive"),
}


@pytest.mark.parametrize("kind", sorted(BROKEN_CAMERA))
def test_broken_camera_is_rejected(tmp_path, kind):
    text, message = BROKEN_CAMERA[kind]
    with pytest.raises(fl.LogFormatError, match=r"camera\.yaml, " + message):
        fl.read_camera(_write(tmp_path, "camera.yaml", text))


def test_good_camera_text_is_read(tmp_path):
    cam = fl.read_camera(_write(tmp_path, "camera.yaml", CAMERA_OK))
    assert cam.fx == 500.0 and cam.distortion[0] == 0.1


def test_log_format_error_is_a_value_error():
    assert issubclass(fl.LogFormatError, ValueError)


# ---------------------------------------------------------------------------- writers validate


def test_writer_rejects_unsorted_tracks(tmp_path):
    bad = {"frame": np.array([1, 0]), "t_s": np.array([0.1, 0.0]), "track_id": np.array([0, 0]),
           "x_px": np.zeros(2), "y_px": np.zeros(2)}
    message = r"tracks\.csv, row 1 \(line 3\): frames not sorted"
    with pytest.raises(fl.LogFormatError, match=message):
        fl.write_tracks(tmp_path / "tracks.csv", bad)
    assert not (tmp_path / "tracks.csv").exists()


def test_writer_rejects_missing_columns_and_unequal_lengths(tmp_path):
    with pytest.raises(fl.LogFormatError, match=r"lacks column\(s\) t_s"):
        fl.write_tracks(tmp_path / "tracks.csv", {"frame": [0], "track_id": [0], "x_px": [0.0],
                                                  "y_px": [0.0]})
    truth = {c: np.zeros(3) for c in fl.TRUTH_COLUMNS}
    truth["t_s"] = np.arange(4.0)
    with pytest.raises(fl.LogFormatError, match="different lengths"):
        fl.write_truth(tmp_path / "truth.csv", truth)


def test_writer_rejects_nan_estimate_of_ok_frame(tmp_path):
    table = estimates_to_columns([FrameEstimate(t_s=0.0, n_features=10)])  # NaN, status ok
    with pytest.raises(fl.LogFormatError, match=r"non-finite value nan in column p_rad_s"):
        fl.write_estimates(tmp_path / "estimates.csv", table)


def test_writer_rejects_non_rotation_camera(tmp_path):
    cam = CameraModel.from_fov(R_body_camera=np.eye(3) * 2)
    with pytest.raises(fl.LogFormatError, match=r"camera\.yaml, line \d+: R_body_camera is not"):
        fl.write_camera(tmp_path / "camera.yaml", cam)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------
# staged_log: the importers' one way of writing a log directory


def _umask_dir_mode():
    umask = os.umask(0)
    os.umask(umask)
    return 0o777 & ~umask


def _stage_a_log(log):
    (log / fl.FRAMES_DIR).mkdir()
    (log / fl.frame_file(0)).write_bytes(b"new image")
    (log / fl.FRAMES_FILE).write_text("new frames")


def test_staged_log_new_directory_gets_umask_mode_and_leaves_no_stage(tmp_path):
    out = tmp_path / "sub" / "log"                   # parent made too, as --out may name it
    with fl.staged_log(out) as log:
        assert log.parent.parent == out.parent       # beside out: the same file system
        _stage_a_log(log)
    assert sorted(p.name for p in out.iterdir()) == [fl.FRAMES_DIR, fl.FRAMES_FILE]
    assert (out / fl.frame_file(0)).read_bytes() == b"new image"
    assert stat.S_IMODE(out.stat().st_mode) == _umask_dir_mode()      # not mkdtemp's 0700
    assert [p.name for p in out.parent.iterdir()] == ["log"]


def test_staged_log_replaces_whole_old_log_keeping_its_directory(tmp_path):
    out = tmp_path / "log"
    (out / fl.FRAMES_DIR).mkdir(parents=True)
    for k in range(3):
        (out / fl.frame_file(k)).write_bytes(b"old image")
    (out / fl.TRACKS_FILE).write_text("old tracks")   # not rewritten: must not outlive them
    os.chmod(out, 0o750)
    with fl.staged_log(out) as log:
        _stage_a_log(log)
        assert (out / fl.TRACKS_FILE).exists()       # the old log goes only on success
    assert sorted(p.name for p in out.iterdir()) == [fl.FRAMES_DIR, fl.FRAMES_FILE]
    assert [p.name for p in (out / fl.FRAMES_DIR).iterdir()] == ["000000.png"]
    assert stat.S_IMODE(out.stat().st_mode) == 0o750
    assert [p.name for p in tmp_path.iterdir()] == ["log"]


@pytest.mark.parametrize("old", [False, True])
def test_staged_log_failure_leaves_out_dir_as_it_was(tmp_path, old):
    out = tmp_path / "log"
    if old:
        out.mkdir()
        (out / fl.TRACKS_FILE).write_text("old tracks")
    with pytest.raises(RuntimeError, match="half way"):
        with fl.staged_log(out) as log:
            _stage_a_log(log)
            raise RuntimeError("half way")
    assert [p.name for p in tmp_path.iterdir()] == (["log"] if old else [])
    if old:
        assert [p.name for p in out.iterdir()] == [fl.TRACKS_FILE]
        assert (out / fl.TRACKS_FILE).read_text() == "old tracks"
