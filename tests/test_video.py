"""import-video: a rendered flight as MP4 and as an image folder, with OpenCV and Kalibr
calibration files, through import -> track -> estimate; malformed input."""
import shutil

import cv2
import numpy as np
import pytest

import vgraph
from vgraph.cli import main
from vgraph.datasets.calibration import MOUNTS
from vgraph.datasets.csv_tables import LogFormatError
from vgraph.datasets.flightlog import read_camera, read_frames
from vgraph.datasets.video import import_video, read_timestamps
from vgraph.tracker import track_log

# One second of the paper's pull-up into a roll, 320 x 240 (rendering is the slow part).
SCENARIO = """\
name: short
summary: one second of pull-up and roll for the import tests
aircraft: f16
initial: {altitude_m: 120.0, airspeed_m_s: 180.0, heading_deg: 0.0}
maneuver:
  - {until_s: 0.5, q_deg_s: 18.0, phi_deg: 0.0}
  - {until_s: 1.0, q_deg_s: 0.0, phi_deg: -30.0, p_max_deg_s: 120.0}
camera: {width_px: 320, height_px: 240, hfov_deg: 60.0, fps: 30.0}
environment: {seed: 0}
"""
FPS = 30.0


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """The rendered flight (a log with PNG frames and truth), its MP4 and calibration files."""
    from vgraph.datasets.simulate import simulate

    root = tmp_path_factory.mktemp("video")
    (root / "short.yaml").write_text(SCENARIO)
    simulate(root / "short.yaml", out_dir=root / "sim", render=True)
    frames = read_frames(root / "sim" / "frames.csv")
    paths = [root / "sim" / f for f in frames["file"]]
    cam = read_camera(root / "sim" / "camera.yaml")
    writer = cv2.VideoWriter(str(root / "flight.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), FPS,
                             (cam.width, cam.height))
    for p in paths:
        writer.write(cv2.cvtColor(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), cv2.COLOR_GRAY2BGR))
    writer.release()
    folder = root / "images"
    folder.mkdir()
    for k, p in enumerate(paths):      # natural order: img_2 before img_10
        shutil.copyfile(p, folder / f"img_{k + 1}.png")
    for name in ("calib.yaml", "calib.xml"):
        fs = cv2.FileStorage(str(root / name), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", cam.width)
        fs.write("image_height", cam.height)
        fs.write("camera_matrix", cam.K)
        fs.write("distortion_coefficients", np.zeros((1, 5)))
        fs.release()
    R = MOUNTS["nose"].T   # T_cam_imu: IMU (= body) coordinates to camera coordinates
    (root / "camchain.yaml").write_text(
        "cam0:\n  T_cam_imu:\n" + "".join(f"  - [{r[0]}, {r[1]}, {r[2]}, 0.0]\n" for r in R)
        + "  - [0.0, 0.0, 0.0, 1.0]\n  camera_model: pinhole\n  distortion_coeffs: [0, 0, 0, 0]\n"
        f"  distortion_model: radtan\n  intrinsics: [{cam.fx!r}, {cam.fy!r}, {cam.cx!r}, "
        f"{cam.cy!r}]\n  resolution: [{cam.width}, {cam.height}]\n")
    return {"root": root, "sim": root / "sim", "mp4": root / "flight.mp4", "folder": folder,
            "frames": frames, "paths": paths, "camera": cam}


def _rates_rms(log_dir):
    """Track, estimate (smoother) and the RMS of the p, q, r errors together, rad/s."""
    track_log(log_dir)
    result = vgraph.evaluate(log_dir, vgraph.estimate(log_dir))
    return float(np.sqrt(np.mean([result[q]["rms"] ** 2 for q in ("p", "q", "r")])))


def test_mp4_and_png_pipelines_recover_the_rates(rendered, tmp_path):
    """MP4 (mp4v) + OpenCV YAML calibration against the rendered PNG frames themselves."""
    log = tmp_path / "mp4log"
    assert main(["import-video", str(rendered["mp4"]), "--calib",
                 str(rendered["root"] / "calib.yaml"), "--out", str(log), "--quiet"]) == 0
    frames = read_frames(log / "frames.csv")
    n = len(rendered["frames"]["frame"])
    assert len(frames["frame"]) == n
    np.testing.assert_allclose(frames["t_s"], np.arange(n) / FPS)   # the container's rate
    np.testing.assert_array_equal(read_camera(log / "camera.yaml").K, rendered["camera"].K)
    # Decoded frames are the rendered ones up to the codec's loss.
    decoded = cv2.imread(str(log / frames["file"][10]), cv2.IMREAD_UNCHANGED)
    original = cv2.imread(str(rendered["paths"][10]), cv2.IMREAD_GRAYSCALE)
    assert decoded.shape == original.shape
    assert np.mean(np.abs(decoded.astype(float) - original)) < 5.0
    shutil.copyfile(rendered["sim"] / "truth.csv", log / "truth.csv")
    rms_mp4 = _rates_rms(log)

    png = tmp_path / "pnglog"
    shutil.copytree(rendered["sim"], png)
    (png / "tracks.csv").unlink()
    rms_png = _rates_rms(png)
    # Measured 0.45 deg/s both; the target for the paper flight is MP4 within 1.3x.
    assert rms_mp4 < np.deg2rad(0.8) and rms_png < np.deg2rad(0.8)
    assert rms_mp4 < 1.3 * rms_png


def test_frames_are_pgm_by_default_and_png_on_request(rendered, tmp_path):
    """Both formats are lossless: the stored frames are the decoded video's, pixel for pixel."""
    logs = {}
    for fmt in ("pgm", "png"):
        logs[fmt] = tmp_path / fmt
        extra = [] if fmt == "pgm" else ["--frame-format", "png"]
        assert main(["import-video", str(rendered["mp4"]), "--calib",
                     str(rendered["root"] / "calib.yaml"), "--out", str(logs[fmt]), "--quiet",
                     *extra]) == 0
    files = {fmt: read_frames(log / "frames.csv")["file"] for fmt, log in logs.items()}
    n = len(rendered["frames"]["frame"])
    assert list(files["pgm"]) == [f"frames/{k:06d}.pgm" for k in range(n)]
    assert list(files["png"]) == [f"frames/{k:06d}.png" for k in range(n)]
    cap = cv2.VideoCapture(str(rendered["mp4"]), cv2.CAP_FFMPEG)
    for k in range(n):
        ok, img = cap.read()
        assert ok
        grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        for fmt, log in logs.items():
            stored = cv2.imread(str(log / files[fmt][k]), cv2.IMREAD_UNCHANGED)
            np.testing.assert_array_equal(stored, grey)
    cap.release()
    with pytest.raises(ValueError, match="frame_format must be one of pgm, png"):
        import_video(rendered["mp4"], rendered["root"] / "calib.yaml", tmp_path / "x",
                     frame_format="jpg")


def test_image_folder_with_kalibr_calibration_and_timestamps(rendered, tmp_path):
    t = rendered["frames"]["t_s"] + 1000.0
    stamps = tmp_path / "times.txt"
    stamps.write_text("# seconds\n" + "".join(f"{x!r}\n" for x in t.tolist()))
    log = tmp_path / "log"
    result = import_video(rendered["folder"], rendered["root"] / "camchain.yaml", log,
                          timestamps=stamps)
    assert result.calibration_format == "kalibr" and result.mount == "calibration"
    frames = read_frames(log / "frames.csv")
    np.testing.assert_array_equal(frames["t_s"], t)          # seconds kept as given
    for k in (0, 1, 9, 10, len(t) - 1):                      # copied unchanged, in order
        assert (log / frames["file"][k]).read_bytes() == rendered["paths"][k].read_bytes()
    np.testing.assert_allclose(read_camera(log / "camera.yaml").R_body_camera, MOUNTS["nose"],
                               atol=1e-15)
    # --mount wins over the calibration's mount.
    result = import_video(rendered["folder"], rendered["root"] / "camchain.yaml", log,
                          fps=FPS, mount="down", force=True)
    assert result.mount == "option"
    np.testing.assert_array_equal(read_camera(log / "camera.yaml").R_body_camera,
                                  MOUNTS["down"])
    # Or R_body_camera itself, row by row.
    R = MOUNTS["down"] @ np.array([[1, 0, 0], [0, 0.8, -0.6], [0, 0.6, 0.8]])
    import_video(rendered["folder"], rendered["root"] / "calib.yaml", log, fps=FPS,
                 mount=",".join(repr(x) for x in R.ravel().tolist()), force=True)
    np.testing.assert_array_equal(read_camera(log / "camera.yaml").R_body_camera, R)


def test_euroc_style_timestamps_name_the_images(rendered, tmp_path):
    names = [f"img_{k}.png" for k in (3, 1, 2)]       # the file's order, not the names'
    stamps = tmp_path / "data.csv"
    stamps.write_text("#timestamp [ns],filename\n" + "".join(
        f"{1_500_000_000_000_000_000 + k * 33_333_333},{n}\n" for k, n in enumerate(names)))
    t, listed = read_timestamps(stamps)
    np.testing.assert_allclose(t, [0.0, 0.033333333, 0.066666666])
    log = tmp_path / "log"
    import_video(rendered["folder"], rendered["root"] / "calib.xml", log, timestamps=stamps)
    files = read_frames(log / "frames.csv")["file"]
    for f, n in zip(files, names):
        assert (log / f).read_bytes() == (rendered["folder"] / n).read_bytes()


def _nothing_written(log):
    """No log and no staging folder left beside it."""
    return not log.exists() and not list(log.parent.glob(f".{log.name}.import-*"))


@pytest.mark.parametrize("case, problem", [
    ("calib_size", r"calib640\.yaml: calibration is for 640 x 480 images but .* is 320 x 240"),
    ("few_stamps", r"times\.txt: 5 timestamps but .*flight\.mp4 has more frames"),
    ("many_stamps", r"times\.txt: 100 timestamps for the 31 frames"),
    ("bad_stamp", r"times\.txt: line 3: expected a time in seconds, got 'x'"),
    ("backwards", r"times\.txt: line 2: times must be strictly increasing"),
    ("not_video", r"notes\.txt: cannot open as a video"),
    ("no_images", r"empty: no images"),
    ("folder_no_times", r"images: an image folder needs its frame times"),
    ("missing", r"nothere\.mp4: no such video file or image folder"),
    ("bad_mount", r"unknown mount 'up'"),
    ("bad_matrix", r"mount must be a name or R_body_camera as 9 numbers"),
])
def test_malformed_input_one_line_and_nothing_written(rendered, tmp_path, capsys, case,
                                                      problem):
    root = rendered["root"]
    log = tmp_path / "log"
    path, extra = rendered["mp4"], []
    calib = root / "calib.yaml"
    if case == "calib_size":
        calib = tmp_path / "calib640.yaml"
        calib.write_text((root / "calib.yaml").read_text().replace("320", "640")
                         .replace("240", "480"))
    elif case in ("few_stamps", "many_stamps", "bad_stamp", "backwards"):
        lines = {"few_stamps": [str(k / 30) for k in range(5)],
                 "many_stamps": [str(k / 30) for k in range(100)],
                 "bad_stamp": ["0.0", "0.1", "x"], "backwards": ["0.1", "0.0"]}[case]
        (tmp_path / "times.txt").write_text("\n".join(lines) + "\n")
        extra = ["--timestamps", str(tmp_path / "times.txt")]
    elif case == "not_video":
        path = tmp_path / "notes.txt"
        path.write_text("not a video\n")
    elif case == "no_images":
        path = tmp_path / "empty"
        path.mkdir()
        extra = ["--fps", "30"]
    elif case == "folder_no_times":
        path = rendered["folder"]
    elif case == "missing":
        path = tmp_path / "nothere.mp4"
    elif case == "bad_mount":
        extra = ["--mount", "up"]
    elif case == "bad_matrix":
        extra = ["--mount", "1,0,0,0,1,0,0,0,2"]
    code = main(["import-video", str(path), "--calib", str(calib), "--out", str(log),
                 "--quiet", *extra])
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vgraph: error: ")
    assert __import__("re").search(problem, lines[0]), lines[0]
    assert _nothing_written(log)


def test_old_log_is_kept_until_an_import_succeeds(rendered, tmp_path, capsys):
    log = tmp_path / "log"
    args = ["import-video", str(rendered["folder"]), "--calib",
            str(rendered["root"] / "calib.yaml"), "--out", str(log), "--quiet"]
    assert main(args + ["--fps", "30"]) == 0
    (log / "tracks.csv").write_text("frame,t_s,track_id,x_px,y_px\n")
    before = sorted(p.name for p in (log / "frames").iterdir())
    assert main(args + ["--fps", "25"]) == 2                          # no --force
    assert "use --force" in capsys.readouterr().err
    (rendered["root"] / "short_stamps.txt").write_text("0.0\n0.1\n")
    assert main(args + ["--timestamps", str(rendered["root"] / "short_stamps.txt"),
                        "--force"]) == 2                              # fails: old log intact
    assert (log / "tracks.csv").exists()
    assert sorted(p.name for p in (log / "frames").iterdir()) == before
    assert main(args + ["--fps", "25", "--force"]) == 0               # replaces it
    assert not (log / "tracks.csv").exists()
    np.testing.assert_allclose(read_frames(log / "frames.csv")["t_s"][1], 1 / 25)
    assert not list(tmp_path.glob(".log.import-*"))


def test_fps_and_timestamps_are_exclusive(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["import-video", "x.mp4", "--calib", "c.yaml", "--fps", "30", "--timestamps",
              "t.txt", "--out", str(tmp_path / "log")])
    assert info.value.code == 2
    with pytest.raises(ValueError, match="not both"):
        import_video("x.mp4", "c.yaml", tmp_path / "log", fps=30, timestamps="t.txt")


def test_cli_help_names_every_mount():
    from vgraph.cli import build_parser

    sub = build_parser()._subparsers._group_actions[0].choices["import-video"]
    text = sub.format_help()
    assert all(name in text for name in MOUNTS)


def test_timestamps_file_errors(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("100,a.png\n0.5\n")
    with pytest.raises(LogFormatError, match=r"line 2: expected timestamp_ns,filename"):
        read_timestamps(path)
    path.write_text("# only a comment\n")
    with pytest.raises(LogFormatError, match="no timestamps"):
        read_timestamps(path)
    path.write_text("inf\n")
    with pytest.raises(LogFormatError, match="line 1: time must be finite"):
        read_timestamps(path)
