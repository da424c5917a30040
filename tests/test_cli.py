"""The command line: it writes what it says, and a user's mistake is one line on stderr, exit 2."""
import numpy as np
import pytest

from vgraph.datasets import flightlog
from vgraph.cli import main


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_estimate_then_evaluate(synthetic_log_dir, capsys, tmp_path):
    directory, log = synthetic_log_dir(n_frames=20, n_points=80)
    code, out, _ = _run(capsys, "estimate", directory, "--mode", "frame", "--quiet")
    assert code == 0 and "estimates.csv" in out
    est = flightlog.read_estimates(directory / "estimates.csv")
    assert len(est["t_s"]) == len(np.unique(log.tracks["frame"]))
    truth_p = np.interp(est["t_s"], log.truth["t_s"], log.truth["p_rad_s"])
    interior = slice(1, -1)  # end frames have one-sided flow only
    assert np.max(np.abs(est["p_rad_s"][interior] - truth_p[interior])) < 1e-2

    out_file = tmp_path / "smoothed.csv"
    code, out, _ = _run(capsys, "estimate", directory, "--out", out_file, "--quiet")
    assert code == 0 and out_file.exists()
    assert np.all(np.isfinite(flightlog.read_estimates(out_file)["sigma_p_rad_s"]))

    code, out, _ = _run(capsys, "evaluate", directory, out_file)
    assert code == 0
    assert "p [deg/s]" in out and "alpha [deg]" in out


@pytest.mark.parametrize("argv, message", [
    (["estimate", "{missing}"], "missing log directory"),
    (["estimate", "{log}", "--method", "j2"], "per-frame solve"),
    (["evaluate", "{log}", "{missing}"], "no such file"),
    (["simulate", "--scenario", "no-such-scenario", "--out", "{missing}"], "unknown scenario"),
])
def test_user_mistakes_are_one_line_without_traceback(synthetic_log_dir, capsys, tmp_path,
                                                      argv, message):
    directory, _ = synthetic_log_dir(n_frames=8, n_points=40)
    argv = [a.format(log=directory, missing=tmp_path / "missing") for a in argv]
    code, out, err = _run(capsys, *argv)
    assert code == 2
    assert err.startswith("vgraph: error: ") and message in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_malformed_log_names_file_and_line(synthetic_log_dir, capsys):
    directory, _ = synthetic_log_dir(n_frames=8, n_points=40)
    lines = (directory / "tracks.csv").read_text().splitlines()
    lines[3] = lines[3].replace(lines[3].split(",")[3], "abc")
    (directory / "tracks.csv").write_text("\n".join(lines) + "\n")
    code, _, err = _run(capsys, "estimate", directory, "--quiet")
    assert code == 2 and "tracks.csv, line 4" in err and "non-numeric" in err


def test_bad_option_values_are_rejected_by_the_parser(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["estimate", "x", "--lag", "-1"])
    assert exc.value.code == 2
    assert "must be positive" in capsys.readouterr().err


def test_scenarios_lists_the_shipped_ones(capsys):
    code, out, _ = _run(capsys, "scenarios")
    assert code == 0
    names = [line.split()[0] for line in out.splitlines()]
    assert {"paper", "cruise", "low-slow"} <= set(names)


def test_track_writes_tracks_from_frames(tmp_path, capsys):
    import cv2
    from vgraph.datasets.camera import CameraModel

    rng = np.random.default_rng(0)
    texture = cv2.GaussianBlur((rng.random((300, 400)) * 255).astype(np.uint8), (0, 0), 2.0)
    (tmp_path / "frames").mkdir()
    rows = []
    for k in range(4):  # the scene slides 2 px right per frame
        image = texture[20:260, 40 - 2 * k:360 - 2 * k]
        cv2.imwrite(str(tmp_path / "frames" / f"{k:06d}.png"), image)
        rows.append((k, k / 30.0, f"frames/{k:06d}.png"))
    flightlog.write_frames(tmp_path / "frames.csv", {"frame": np.array([r[0] for r in rows]),
                                                     "t_s": np.array([r[1] for r in rows]),
                                                     "file": np.array([r[2] for r in rows])})
    flightlog.write_camera(tmp_path / "camera.yaml", CameraModel.from_fov(320, 240))
    code, out, err = _run(capsys, "track", tmp_path, "--max-features", "50", "--quiet")
    assert code == 0, err
    assert "tracks.csv" in out
    tracks = flightlog.read_tracks(tmp_path / "tracks.csv")
    first = tracks["frame"] == 0
    last = tracks["frame"] == 3
    common = np.intersect1d(tracks["track_id"][first], tracks["track_id"][last])
    assert len(common) >= 20
    x0 = dict(zip(tracks["track_id"][first], tracks["x_px"][first]))
    x3 = dict(zip(tracks["track_id"][last], tracks["x_px"][last]))
    assert np.median([x3[i] - x0[i] for i in common]) == pytest.approx(6.0, abs=0.2)


def test_chord_lag_selects_the_long_baseline(synthetic_log_dir, capsys, tmp_path):
    directory, _ = synthetic_log_dir(n_frames=40, n_points=120, noise_px=0.5)
    outs = {}
    for lag in ("0", "0.5"):
        outs[lag] = tmp_path / f"chords_{lag}.csv"
        code, _, err = _run(capsys, "estimate", directory, "--chord-lag", lag, "--out",
                            outs[lag], "--quiet")
        assert code == 0, err
    a0, a1 = (flightlog.read_estimates(outs[k])["alpha_rad"] for k in ("0", "0.5"))
    assert not np.array_equal(a0, a1, equal_nan=True)  # the option reaches the estimator
    with pytest.raises(SystemExit):
        main(["estimate", "x", "--chord-lag", "-1"])
    assert "zero or positive" in capsys.readouterr().err
