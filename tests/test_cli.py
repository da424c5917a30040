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
    (["evaluate", "{log}", "{missing}", "--estimates", "{missing}"], "give the estimates once"),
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
    with pytest.raises(SystemExit) as exc:
        main(["estimate", "x", "--flow-window", "5"])
    assert exc.value.code == 2
    assert "invalid choice: 5 (choose from 3, 7)" in capsys.readouterr().err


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


# --------------------------------------------------------------------------------------------
# vgraph evaluate: the reports


def _estimated_log(synthetic_log_dir, capsys):
    directory, log = synthetic_log_dir(n_frames=20, n_points=80, noise_px=0.5)
    code, _, err = _run(capsys, "estimate", directory, "--mode", "frame", "--quiet")
    assert code == 0, err
    return directory, log


def _scored_by_hand(directory, name, t_offset_s=0.0):
    """Errors (display units), their z, from the files, with numpy only: the independent
    scorer the reports must agree with."""
    est = flightlog.read_estimates(directory / "estimates.csv")
    truth = flightlog.read_truth(directory / "truth.csv")
    col = {"p": "p_rad_s", "alpha": "alpha_rad"}[name]
    t = est["t_s"] + t_offset_s
    use = np.isin(est["status"], ["ok", "no_parallax", "prior_only"]) & np.isfinite(est[col])
    use &= (t >= truth["t_s"][0]) & (t <= truth["t_s"][-1])
    e = np.rad2deg(est[col][use] - np.interp(t[use], truth["t_s"], truth[col]))
    z = e / np.rad2deg(est["sigma_" + col][use])
    return e, z


def test_evaluate_json_agrees_with_an_independent_scorer(synthetic_log_dir, capsys):
    import json

    directory, _ = _estimated_log(synthetic_log_dir, capsys)
    code, out, err = _run(capsys, "evaluate", directory, "--json")
    assert code == 0, err
    report = json.loads(out)
    assert set(report) == {"p", "q", "r", "alpha", "beta"}
    for name in ("p", "alpha"):
        e, z = _scored_by_hand(directory, name)
        got = report[name]
        assert got["unit"] == ("deg/s" if name == "p" else "deg") and got["n"] == len(e) > 10
        assert got["rms"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-9)
        assert got["mean"] == pytest.approx(np.mean(e), rel=1e-9)
        assert got["std"] == pytest.approx(np.std(e), rel=1e-9)
        assert got["median_abs"] == pytest.approx(np.median(np.abs(e)), rel=1e-9)
        assert got["p95_abs"] == pytest.approx(np.percentile(np.abs(e), 95), rel=1e-9)
        assert got["max_abs"] == pytest.approx(np.max(np.abs(e)), rel=1e-9)
        assert got["z_rms"] == pytest.approx(np.sqrt(np.mean(z**2)), rel=1e-9)
        assert got["within_1sigma"] == pytest.approx(np.mean(np.abs(z) <= 1))
        assert got["within_3sigma"] == pytest.approx(np.mean(np.abs(z) <= 3))
    # the table shows the same numbers
    code, out, _ = _run(capsys, "evaluate", directory)
    row = next(line.split() for line in out.splitlines() if line.startswith("p [deg/s]"))
    assert float(row[3]) == pytest.approx(report["p"]["rms"], abs=5e-5)
    assert float(row[4]) == pytest.approx(report["p"]["mean"], abs=5e-5)


def test_evaluate_csv_segments_and_plot(synthetic_log_dir, capsys, tmp_path):
    import json

    from vgraph.datasets.csv_tables import read_csv

    directory, _ = _estimated_log(synthetic_log_dir, capsys)
    csv_path, png = tmp_path / "report.csv", tmp_path / "errors.png"
    code, out, err = _run(capsys, "evaluate", directory, "--segments", "0.25", "--csv", csv_path,
                          "--plot", png, "--json")
    assert code == 0, err
    report = json.loads(out)                        # stdout stays one JSON object
    assert f"wrote {csv_path}" in err and png.read_bytes()[:4] == b"\x89PNG"
    header, cols, _ = read_csv(str(csv_path), fast=False)
    assert header[:5] == ["segment", "t_start_s", "t_end_s", "quantity", "unit"]
    segments = sorted(set(cols["segment"]) - {"all"}, key=int)
    assert len(segments) == 3                        # 20 frames at 30 fps: 0.63 s
    assert len(cols["segment"]) == 5 * (1 + len(segments))
    whole_p = [i for i, (s, q) in enumerate(zip(cols["segment"], cols["quantity"]))
               if s == "all" and q == "p"][0]
    assert float(cols["rms"][whole_p]) == pytest.approx(report["p"]["rms"], rel=1e-12)
    # the segments' frames add up to the whole, and their statistics are their frames' own
    e, _ = _scored_by_hand(directory, "p")
    seg_p = report["p"]["segments"]
    assert sum(s["n"] for s in seg_p) == report["p"]["n"] == len(e)
    first = e[:seg_p[0]["n"]]
    assert seg_p[0]["t_start_s"] == 0.0 and seg_p[0]["t_end_s"] == 0.25
    assert seg_p[0]["rms"] == pytest.approx(np.sqrt(np.mean(first**2)), rel=1e-9)


def test_evaluate_time_options_reach_the_evaluation(synthetic_log_dir, capsys):
    import json

    directory, _ = _estimated_log(synthetic_log_dir, capsys)
    code, out, _ = _run(capsys, "evaluate", directory, "--json", "--t-offset", "-0.1")
    e, _ = _scored_by_hand(directory, "p", t_offset_s=-0.1)
    report = json.loads(out)
    assert code == 0 and report["p"]["n"] == len(e) == 17     # 3 frames before the truth
    assert report["p"]["rms"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-9)
    code, out, _ = _run(capsys, "evaluate", directory, "--t-offset", "-0.1",
                        "--time-tolerance", "0.04")
    assert code == 0 and "2 outside the truth" in out        # -0.1 + 1/30 is within 0.04 s


@pytest.mark.parametrize("option, target, message", [
    ("--csv", "{log}/truth.csv", "is an input of the evaluation"),
    ("--csv", "{log}/estimates.csv", "is an input of the evaluation"),
    ("--csv", "{tmp}/notes.txt", "exists and is not an evaluation CSV"),
    ("--plot", "{tmp}/errors.pdf", "must end in .png"),
    ("--plot", "{log}/frames/000000.png", "holds the log's own files"),
    ("--plot", "{tmp}/no-such-dir/errors.png", "does not exist"),
])
def test_evaluate_refuses_bad_outputs_before_writing(synthetic_log_dir, capsys, tmp_path,
                                                     option, target, message):
    directory, _ = _estimated_log(synthetic_log_dir, capsys)
    (tmp_path / "notes.txt").write_text("mine\n")
    (directory / "frames").mkdir(exist_ok=True)      # an image the plot must not replace
    (directory / "frames" / "000000.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"image")
    files = [p for p in directory.rglob("*") if p.is_file()] + [tmp_path / "notes.txt"]
    before = {p: p.read_bytes() for p in files}
    code, out, err = _run(capsys, "evaluate", directory, option,
                          target.format(log=directory, tmp=tmp_path))
    assert code == 2 and out == "" and message in err and len(err.strip().splitlines()) == 1
    assert {p: p.read_bytes() for p in before} == before
    assert sorted(tmp_path.iterdir()) == [tmp_path / "notes.txt"]


def test_version_is_the_installed_distributions(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"vgraph {version('vgraph')}"


# --------------------------------------------------------------------------------------------
# vgraph compare


def test_five_point_peer_follows_the_conventions(synthetic_log):
    from vgraph.compare import five_point_estimates

    log = synthetic_log(n_frames=12, n_points=300)      # noise-free, rates 0.1-1 rad/s
    est = five_point_estimates(log.tracks, log.camera)
    assert len(est["t_s"]) == 11 and set(est["status"]) == {"ok"}
    # at the pair's middle time; a sign or axis mistake would be errors as large as the rates
    for col, tol in (("p_rad_s", 1e-3), ("q_rad_s", 1e-3), ("r_rad_s", 1e-3),
                     ("alpha_rad", 1e-2), ("beta_rad", 1e-2)):
        err = est[col] - np.interp(est["t_s"], log.truth["t_s"], log.truth[col])
        assert np.median(np.abs(err)) < tol, col
    assert np.all(np.isnan(est["sigma_p_rad_s"]))


def test_compare_prints_one_table_and_writes_the_figures(synthetic_log_dir, capsys, tmp_path):
    from vgraph.compare import compare
    from vgraph.evaluate import evaluate

    directory, log = synthetic_log_dir(n_frames=20, n_points=80, noise_px=0.5)
    out = tmp_path / "cmp"
    code, text, err = _run(capsys, "compare", directory, "--methods", "j3", "five-point",
                           "--out", out, "--quiet")
    assert code == 0, err
    rows = [line.split() for line in text.splitlines()]
    j3 = next(r for r in rows if r[:2] == ["J3", "p"])
    peer = next(r for r in rows if r[:3] == ["5-point", "RANSAC", "p"])
    ref = evaluate(compare(log, ("j3",))["j3"].estimates, log.truth)["p"]
    assert float(j3[3]) == pytest.approx(np.rad2deg(ref["rms"]), abs=5e-4)
    assert float(j3[4]) == pytest.approx(np.rad2deg(ref["mean"]), abs=5e-4)
    assert peer[6] == "-" and int(peer[7]) == 19        # no sigmas; 19 frame pairs
    assert sorted(p.name for p in out.iterdir()) == ["compare.csv", "compare_rates.png",
                                                     "compare_wind_angles.png"]
    # run again into the same directory: its own files are replaced
    code, _, err = _run(capsys, "compare", directory, "--methods", "j2", "--out", out, "--quiet")
    assert code == 0, err


def test_compare_runs_the_per_frame_mle(synthetic_log_dir, capsys):
    import vgraph

    with pytest.raises(SystemExit):
        main(["compare", "--help"])
    assert " mle " in " ".join(capsys.readouterr().out.split())
    directory, log = synthetic_log_dir(n_frames=20, n_points=80, noise_px=0.5)
    code, text, err = _run(capsys, "compare", directory, "--methods", "mle", "--quiet")
    assert code == 0, err
    rows = [line.split() for line in text.splitlines()]
    mle = next(r for r in rows if r[:2] == ["MLE", "p"])     # MLE p [deg/s] RMS bias z n s
    # the MLE the API gives on this log (the same solver, another path), scored on its truth
    ref = vgraph.evaluate(log, vgraph.estimate(log, mode="frame", method="mle"))
    assert ref["p"]["rms"] < 0.02 and ref["alpha"]["rms"] < 0.02   # 0.5 px: ~0.006 rad/s, rad
    assert float(mle[3]) == pytest.approx(np.rad2deg(ref["p"]["rms"]), abs=5e-4)
    assert int(mle[6]) == 20                                       # every frame estimated


@pytest.mark.parametrize("argv, message", [
    (["--methods", "j3", "nope"], "--methods: unknown nope"),
    (["--out", "{log}/cmp"], "is inside the log"),
    (["--out", "{tmp}/notes.txt"], "exists and is not a directory"),
    (["--out", "{tmp}/foreign"], "compare.csv: exists and is not a comparison CSV"),
    (["--out", "{tmp}/no/such"], "does not exist"),
])
def test_compare_mistakes_are_one_line_before_the_work(synthetic_log_dir, capsys, tmp_path,
                                                       argv, message):
    directory, _ = synthetic_log_dir(n_frames=8, n_points=40)
    (tmp_path / "notes.txt").write_text("mine\n")
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "compare.csv").write_text("mine\n")
    argv = [a.format(log=directory, tmp=tmp_path) for a in argv]
    code, out, err = _run(capsys, "compare", directory, "--quiet", *argv)
    assert code == 2 and out == "" and message in err and len(err.strip().splitlines()) == 1
    assert not (directory / "cmp").exists()


def test_compare_needs_truth(synthetic_log, capsys, tmp_path):
    log = synthetic_log(n_frames=8, n_points=40)
    flightlog.write_log(tmp_path / "log", log.camera, log.tracks)      # no truth.csv
    code, _, err = _run(capsys, "compare", tmp_path / "log", "--quiet")
    assert code == 2 and "no truth to compare against" in err
