"""EuRoC / TUM-VI extras: the ground truth's gyro bias and body velocity direction, fisheye
(equidistant) cameras, the importer's CLI options and malformed input, on small recordings
written here in EuRoC's layout."""
import numpy as np
import pytest
from test_euroc import CAM0_YAML, T0_NS, H, W, _gyro, _recording

from vgraph.cli import main
from vgraph.datasets import euroc
from vgraph.datasets.csv_tables import LogFormatError
from vgraph.datasets.flightlog import read_camera, read_truth

GT_HEADER = ("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], "
             "q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], "
             "b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], "
             "b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]")
AXIS = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


def _R_RS(t):
    """Known attitude of S in R: about AXIS by 0.4 + 1.2 t rad, shape (N, 3, 3)."""
    a = 0.4 + 1.2 * np.asarray(t)
    K = np.array([[0, -AXIS[2], AXIS[1]], [AXIS[2], 0, -AXIS[0]], [-AXIS[1], AXIS[0], 0]])
    return (np.eye(3) + np.sin(a)[:, None, None] * K
            + (1 - np.cos(a))[:, None, None] * (K @ K))


def _v_R(t, scale=1.0):
    t = np.asarray(t)
    return scale * np.column_stack([1.5 * np.cos(t), 0.8 + 0.5 * t, np.full_like(t, -0.3)])


def _bias(t):
    """Gyro bias, IMU axes, rad/s: linear in time (interpolation is exact)."""
    t = np.asarray(t)
    return np.column_stack([0.01 + 0.02 * t, np.full_like(t, -0.005), 0.003 - 0.01 * t])


def _write_groundtruth(root, start_s=-0.01, end_s=0.5, speed_scale=lambda t: 1.0,
                       header=GT_HEADER, flip_sign=True):
    """``mav0/state_groundtruth_estimate0/data.csv`` at 200 Hz from the known functions."""
    t = np.arange(start_s, end_s, 0.005)
    a = 0.4 + 1.2 * t
    q = np.column_stack([np.cos(a / 2), np.sin(a / 2)[:, None] * AXIS])
    if flip_sign:
        q[1::2] *= -1.0            # q and -q are one rotation; the reader must cope
    v = _v_R(t) * np.array([speed_scale(x) for x in t])[:, None]
    b = _bias(t)
    lines = [header]
    for k, tk in enumerate(t):
        vals = [0.1 * k, 2.0, -1.0, *q[k], *v[k], *b[k], 0.0, 0.0, 0.0]
        lines.append(f"{T0_NS + int(round(tk * 1e9))}," + ",".join(repr(float(x)) for x in vals))
    d = root / "mav0" / euroc.GROUNDTRUTH
    d.mkdir(parents=True, exist_ok=True)
    (d / "data.csv").write_text("\n".join(lines) + "\n")
    return d / "data.csv"


def _imu_R():
    c, s = np.cos(0.4), np.sin(0.4)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_bias_subtracted_and_body_velocity_direction(tmp_path):
    R_BS = _imu_R()
    _recording(tmp_path / "rec", n_frames=8, imu_R=R_BS)
    _write_groundtruth(tmp_path / "rec", start_s=0.06,    # starts after the first two frames
                       speed_scale=lambda t: 0.05 if t > 0.27 else 1.0)  # slow from frame 6
    result = euroc.import_euroc(tmp_path / "rec", tmp_path / "log", min_speed_m_s=0.2)
    assert result.bias_subtracted and result.n_direction == 4
    t = 0.05 * np.arange(8)                 # frame times since T0 (the IMU starts 20 ms before)
    truth = read_truth(tmp_path / "log" / "truth.csv")
    assert list(truth) == ["t_s", "p_rad_s", "q_rad_s", "r_rad_s", "speed_m_s",
                           *euroc.TRUTH_DIRECTION_COLUMNS]
    got = np.column_stack([truth["p_rad_s"], truth["q_rad_s"], truth["r_rad_s"]])
    # Before the ground truth starts its first bias is held (it drifts slowly).
    want = (_gyro(t) - _bias(np.maximum(t, 0.06))) @ R_BS.T
    np.testing.assert_allclose(got, want, atol=2e-4)
    assert np.max(np.abs(got - _gyro(t) @ R_BS.T)) > 0.009       # the bias really went
    # Direction: v_B = R_BS R_RS^T v_R, unit; none before the ground truth or when slow.
    v_B = np.einsum("fji,fj->fi", _R_RS(t), _v_R(t)) @ R_BS.T
    d = np.column_stack([truth[c] for c in euroc.TRUTH_DIRECTION_COLUMNS])
    known = np.isfinite(d[:, 0])
    np.testing.assert_array_equal(known, [False, False, True, True, True, True, False, False])
    np.testing.assert_allclose(d[known], v_B[known] / np.linalg.norm(v_B[known], axis=1)[:, None],
                               atol=1e-5)
    np.testing.assert_allclose(truth["speed_m_s"][2:6], np.linalg.norm(v_B[2:6], axis=1),
                               rtol=1e-5)
    assert np.all(np.isnan(truth["speed_m_s"][:2])) and np.all(truth["speed_m_s"][6:] < 0.2)


def test_without_ground_truth_or_bias_correction(tmp_path):
    _recording(tmp_path / "rec", n_frames=5)
    _write_groundtruth(tmp_path / "rec")
    t = 0.05 * np.arange(5)
    raw = euroc.import_euroc(tmp_path / "rec", tmp_path / "a", subtract_gyro_bias=False)
    assert not raw.bias_subtracted and raw.n_direction == 5
    np.testing.assert_allclose(raw.truth["p_rad_s"], _gyro(t)[:, 0], atol=1e-12)
    none = euroc.import_euroc(tmp_path / "rec", tmp_path / "b", groundtruth=None)
    assert list(none.truth) == ["t_s", "p_rad_s", "q_rad_s", "r_rad_s"]
    # A recording without the folder imports as before (gyro truth only).
    (tmp_path / "rec2").mkdir()
    _recording(tmp_path / "rec2", n_frames=5)
    plain = euroc.import_euroc(tmp_path / "rec2", tmp_path / "c")
    assert list(plain.truth) == ["t_s", "p_rad_s", "q_rad_s", "r_rad_s"]
    assert not plain.bias_subtracted


def test_tum_vi_equidistant_camera(tmp_path):
    _recording(tmp_path / "rec", n_frames=4, model="equidistant")
    result = euroc.import_euroc(tmp_path / "rec", tmp_path / "log")
    cam = read_camera(tmp_path / "log" / "camera.yaml")
    assert result.camera.lens == cam.lens == "equidistant"
    np.testing.assert_array_equal(cam.distortion,
                                  [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05])
    assert "lens: equidistant" in (tmp_path / "log" / "camera.yaml").read_text()


def _cli(capsys, *args):
    try:
        code = main([str(a) for a in args])
    except SystemExit as exc:            # argparse's own errors
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_options(tmp_path, capsys):
    _recording(tmp_path / "rec", n_frames=6)
    _write_groundtruth(tmp_path / "rec")
    code, out, err = _cli(capsys, "import-euroc", tmp_path / "rec", "--out", tmp_path / "a",
                          "--quiet", "--gyro-window", "0.01", "--min-speed", "0.1", "--link")
    assert code == 0, err
    assert out.strip() == (f"wrote {tmp_path / 'a'}: 6 frames (pinhole-radtan camera); truth: "
                           "gyro (ground truth's bias subtracted), velocity direction at 6 of "
                           "6 frames")
    assert (tmp_path / "a" / "frames" / "000000.png").is_symlink()
    code, out, err = _cli(capsys, "import-euroc", tmp_path / "rec", "--out", tmp_path / "b",
                          "--quiet", "--no-groundtruth")
    assert code == 0 and out.strip().endswith("truth: gyro"), (out, err)
    code, out, err = _cli(capsys, "import-euroc", tmp_path / "rec", "--out", tmp_path / "c",
                          "--quiet", "--keep-gyro-bias")
    assert code == 0 and "bias" not in out, (out, err)
    truth = read_truth(tmp_path / "c" / "truth.csv")
    np.testing.assert_allclose(truth["p_rad_s"], _gyro(truth["t_s"])[:, 0], atol=1e-12)
    # Bad folders: one line, exit 2; bad options: argparse's usage and one error line, exit
    # 2; nothing written.
    for args, words, usage in (
            (["--camera", "cam1"], ["vgraph: error: ", "cam1", "sensor.yaml: no such file"],
             False),
            (["--groundtruth", "nope", "--imu", "imu7"], ["vgraph: error: ", "imu7"], False),
            (["--min-speed", "-1"], ["--min-speed", "must be zero or positive"], True),
            (["--no-groundtruth", "--groundtruth", "x"], ["not allowed"], True)):
        code, out, err = _cli(capsys, "import-euroc", tmp_path / "rec", "--out",
                              tmp_path / "bad", "--quiet", *args)
        lines = err.strip().splitlines()
        assert code == 2 and (usage or len(lines) == 1), (args, err)
        assert all(w in lines[-1] for w in words), (args, err)
        assert not (tmp_path / "bad").exists()


def _ground_truth_text(tmp_path):
    path = _write_groundtruth(tmp_path / "rec")
    return path, path.read_text().splitlines()


def _set(line, fields):
    """A damage: fields {index: text} of data line ``line`` (0 is the header) replaced."""
    def damage(lines):
        parts = lines[line].split(",")
        for i, text in fields.items():
            parts[i] = text
        lines[line] = ",".join(parts)
    return damage


@pytest.mark.parametrize("damage, match", [
    (lambda lines: lines.__setitem__(0, GT_HEADER.replace(", v_RS_R_y [m s^-1]", ", vy")),
     "has v_RS_R_x, v_RS_R_z but not v_RS_R_y"),
    (_set(3, {12: "x"}), "line 4: b_w_RS_S_x, b_w_RS_S_y, b_w_RS_S_z must be numbers"),
    (lambda lines: lines.__setitem__(5, ",".join(lines[5].split(",")[:5])),
     "line 6: expected 17 fields, got 5"),
    (_set(4, {4: "2", 5: "0", 6: "0", 7: "0"}), "line 5: q_RS has length 2, not a unit "
                                                "quaternion"),
    (_set(6, {9: "nan"}), "line 7: non-finite v_RS_R value"),
    (lambda lines: _set(3, {0: lines[2].split(",")[0]})(lines),
     "line 4: timestamps must be strictly increasing"),
])
def test_malformed_ground_truth_is_one_clear_line_and_writes_nothing(tmp_path, damage, match):
    _recording(tmp_path / "rec", n_frames=4)
    path, lines = _ground_truth_text(tmp_path)
    damage(lines)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogFormatError, match=match) as info:
        euroc.import_euroc(tmp_path / "rec", tmp_path / "log")
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)
    assert not (tmp_path / "log").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["rec"]


def test_failed_copy_leaves_nothing_and_keeps_an_old_log(tmp_path, monkeypatch):
    _recording(tmp_path / "rec", n_frames=5)
    euroc.import_euroc(tmp_path / "rec", tmp_path / "log")
    before = {p.name: p.read_bytes() for p in (tmp_path / "log").iterdir() if p.is_file()}
    calls = []
    real = euroc.shutil.copyfile

    def failing(src, dst):
        calls.append(src)
        if len(calls) == 3:
            raise OSError(f"{dst}: No space left on device")
        return real(src, dst)

    monkeypatch.setattr(euroc.shutil, "copyfile", failing)
    with pytest.raises(OSError, match="No space left"):
        euroc.import_euroc(tmp_path / "rec", tmp_path / "log", force=True, gyro_window_s=0.01)
    after = {p.name: p.read_bytes() for p in (tmp_path / "log").iterdir() if p.is_file()}
    assert after == before and len(list((tmp_path / "log" / "frames").iterdir())) == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log", "rec"]   # no stage left


def test_ground_truth_reader_without_header_uses_euroc_order(tmp_path):
    path = _write_groundtruth(tmp_path, header="")
    gt = euroc.read_euroc_groundtruth(path.parent)
    assert gt["q_RS"].shape[1] == 4 and gt["v_R"].shape[1] == 3 and gt["b_w"].shape[1] == 3
    # Signs made continuous: neighbouring quaternions agree.
    assert np.all(np.sum(gt["q_RS"][1:] * gt["q_RS"][:-1], axis=1) > 0)
    np.testing.assert_allclose(gt["b_w"], _bias((gt["t_ns"] - T0_NS) * 1e-9), atol=1e-12)


def test_sensor_yaml_with_unknown_distortion_names_both_models(tmp_path):
    p = tmp_path / "sensor.yaml"
    p.write_text(CAM0_YAML.format(w=W, h=H, model="omni"))
    with pytest.raises(LogFormatError, match="'omni' is not supported.*equidistant"):
        euroc.read_euroc_camera(p)


# --------------------------------------------------------------------------------------------
# vgraph evaluate scores the direction where the truth has one


def _estimates(t, alpha, beta, status=None):
    n = len(t)
    est = {"t_s": np.asarray(t, dtype=float), "p_rad_s": np.zeros(n), "q_rad_s": np.zeros(n),
           "r_rad_s": np.zeros(n), "alpha_rad": np.asarray(alpha, dtype=float),
           "beta_rad": np.asarray(beta, dtype=float),
           "status": np.array(status or ["ok"] * n, dtype=object)}
    return est


def test_direction_error_is_the_angle_between_the_directions():
    from vgraph.evaluate import DIRECTION, evaluate, evaluation_json, format_evaluation

    t = np.arange(6) * 0.1
    d = np.tile([1.0, 0.0, 0.0], (6, 1))
    d[3] = np.nan                                        # a hover: no direction
    truth = {"t_s": t, "p_rad_s": np.zeros(6), "q_rad_s": np.zeros(6), "r_rad_s": np.zeros(6),
             **dict(zip(euroc.TRUTH_DIRECTION_COLUMNS, d.T))}
    # Estimates between truth samples; 0.25 and 0.35 s border the gap and are not scored.
    t_est = np.array([0.0, 0.05, 0.15, 0.25, 0.35, 0.45, 0.5])
    alpha = np.array([0.1, -0.1, 0.0, 0.0, 0.0, 0.0, np.nan])
    beta = np.array([0.0, 0.0, 0.05, 0.0, 0.0, -0.02, 0.0])
    result = evaluate(_estimates(t_est, alpha, beta), truth)
    r = result[DIRECTION]
    assert r["present"] and r["n"] == 4 and r["n_skipped"] == 3
    np.testing.assert_allclose(r["rms"], np.sqrt(np.mean(np.square([0.1, 0.1, 0.05, 0.02]))),
                               rtol=1e-12)
    np.testing.assert_allclose(r["max_abs"], 0.1, rtol=1e-12)
    assert '"direction"' in evaluation_json(result)
    assert "dir [deg]" in format_evaluation(result)
    # Truth without the columns: no direction anywhere in the reports.
    plain = evaluate(_estimates(t_est, alpha, beta), {k: truth[k] for k in list(truth)[:4]})
    assert DIRECTION not in plain and '"direction"' not in evaluation_json(plain)
    assert "dir" not in format_evaluation(plain)


def test_imported_recording_evaluates_the_direction(tmp_path, capsys):
    """import-euroc, then an estimates file 0.02 rad off in beta: ``vgraph evaluate`` gives a
    direction RMS of 0.02 rad (1.146 deg) over the frames with a direction."""
    from vgraph.datasets.flightlog import write_estimates

    _recording(tmp_path / "rec", n_frames=8)
    _write_groundtruth(tmp_path / "rec", speed_scale=lambda t: 0.05 if t > 0.27 else 1.0)
    result = euroc.import_euroc(tmp_path / "rec", tmp_path / "log")
    d = np.column_stack([result.truth[c] for c in euroc.TRUTH_DIRECTION_COLUMNS])
    alpha, beta = np.arctan2(d[:, 2], d[:, 0]), np.arcsin(d[:, 1]) + 0.02
    est = _estimates(result.truth["t_s"], np.nan_to_num(alpha), np.nan_to_num(beta))
    for c in ("sigma_p_rad_s", "sigma_q_rad_s", "sigma_r_rad_s", "sigma_alpha_rad",
              "sigma_beta_rad"):
        est[c] = np.full(8, np.nan)
    est["n_features"] = np.full(8, 50)
    write_estimates(tmp_path / "log" / "estimates.csv", est)
    code, out, err = _cli(capsys, "evaluate", tmp_path / "log", "--json")
    assert code == 0, err
    import json
    direction = json.loads(out)["direction"]
    assert direction["n"] == result.n_direction == 6 and direction["unit"] == "deg"
    np.testing.assert_allclose(direction["rms"], np.rad2deg(0.02), rtol=1e-6)
