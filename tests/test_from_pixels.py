"""End to end from pixels: render a short flight, track the images, estimate the rates.

The flight is a small scenario written here: the paper's F-16 at 120 m and 180 m/s over its
city, 0.3 s level, then a roll at -60 deg/s (reached within a few frames) with 10 deg/s of
pitch rate, 1.5 s in all (46 frames) through a 320 x 240 nose camera at 30 fps. It goes
through the user's path: ``simulate(..., render=True)`` writes the log and its frames,
``track_log`` tracks them into ``tracks.csv`` (the exact tracks kept in ``tracks_exact.csv``),
``read_log`` reads it back and ``estimate_log`` runs per-frame J3 and the J3 smoother.

The tolerances below were set from measurements on this flight: docs/tuning.md#from-pixels.
"""
import numpy as np
import pytest
import yaml

from vgraph.datasets.city import build_city
from vgraph.datasets.flightlog import read_log, read_tracks
from vgraph.datasets.scenario import load_scenario
from vgraph.datasets.simulate import simulate
from vgraph.evaluate import evaluate
from vgraph.pipeline import estimate_log
from vgraph.results import estimates_to_columns
from vgraph.tracker import EXACT_TRACKS_FILE, track_log

# The tracking report is a benchmark (benchmarks/ is on pytest's pythonpath).
import report_tracking as report
import tracked_flight as tr

SCENARIO = {
    "name": "short-roll",
    "summary": "1.5 s of the paper's F-16 rolling over its city, small camera (tests)",
    "aircraft": "f16",
    "initial": {"altitude_m": 120.0, "airspeed_m_s": 180.0, "heading_deg": 0.0},
    "maneuver": [{"until_s": 0.3, "altitude_m": 120.0, "phi_deg": 0.0},
                 {"until_s": 1.5, "q_deg_s": 10.0, "p_deg_s": -60.0, "p_max_deg_s": 120.0}],
    "camera": {"width_px": 320, "height_px": 240, "hfov_deg": 60.0, "fps": 30.0,
               "R_body_camera": [[0, 0, 1], [1, 0, 0], [0, 1, 0]]},
    "environment": {"seed": 0},
}
MAX_FEATURES = 150

#: Tolerances (about 1.5-3 times the measured values in the module docstring).
TRACK_ERROR_MEDIAN_PX = 1.0
TRACK_ERROR_P95_PX = 15.0
ONE_FRAME_ERROR_MEDIAN_PX = 0.3
RATE_RMS_RAD_S = 0.02               # each of p, q, r; 1.1 deg/s
WIND_RMS_DEG = {"frame": 2.5, "smoother": 1.5}
MIN_OK_FRACTION = 0.75              # of the 46 frames with status ok (evaluated)


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    root = tmp_path_factory.mktemp("from_pixels")
    path = root / "short-roll.yaml"
    path.write_text(yaml.safe_dump(SCENARIO))
    scenario = load_scenario(path)
    log_dir = root / "log"
    exact = simulate(scenario, out_dir=log_dir, render=True)
    track_log(log_dir, max_features=MAX_FEATURES)
    tracked = read_log(log_dir)
    city = build_city(scenario, tracked.truth)
    return {"scenario": scenario, "dir": log_dir, "exact": exact, "tracked": tracked,
            "city": city}


def test_the_log_holds_frames_and_both_sets_of_tracks(flight):
    tracked, n = flight["tracked"], len(flight["tracked"].truth["t_s"])
    assert n == 46
    assert len(list((flight["dir"] / "frames").glob("*.png"))) == n
    exact = read_tracks(flight["dir"] / EXACT_TRACKS_FILE)
    np.testing.assert_array_equal(exact["x_px"], flight["exact"].tracks["x_px"])
    per_frame = np.bincount(tracked.tracks["frame"], minlength=n)
    assert per_frame.min() >= 0.6 * MAX_FEATURES and per_frame.max() <= MAX_FEATURES


def test_matching_is_exact_for_the_simulator_tracks(flight):
    """The simulator's exact tracks sit on city points: matching must find them to rounding."""
    log = flight["exact"]
    world = tr.track_world_points(log.tracks, log.camera, flight["city"], log.truth)
    err = tr.track_errors(log.tracks, log.camera, log.truth, world)
    assert np.all(world["kind"] != tr.SKY)
    assert np.all(np.isfinite(err["error_px"]))
    assert np.max(err["error_px"]) < 1e-6


def test_tracks_stay_on_their_world_points(flight):
    log = flight["tracked"]
    world = tr.track_world_points(log.tracks, log.camera, flight["city"], log.truth)
    err = tr.track_errors(log.tracks, log.camera, log.truth, world)
    # On a surface the start is exact by construction; clutter points are matched within 2 px.
    start = (err["age"] == 0) & (err["kind"] != tr.CLUTTER) & np.isfinite(err["error_px"])
    assert start.sum() > 0.8 * (err["age"] == 0).sum()
    assert np.all(err["error_px"][start] < 1e-6)
    later = (err["age"] > 0) & np.isfinite(err["error_px"])
    assert later.sum() > 0.9 * (err["age"] > 0).sum()             # almost all have a point
    e = err["error_px"][later]
    median, p95 = np.median(e), np.percentile(e, 95)
    one = np.median(err["error_px"][(err["age"] == 1) & np.isfinite(err["error_px"])])
    summary = f"track error median {median:.3f} px, 95th pct {p95:.3f} px, one frame {one:.3f}"
    assert median < TRACK_ERROR_MEDIAN_PX, summary
    assert p95 < TRACK_ERROR_P95_PX, summary
    assert one < ONE_FRAME_ERROR_MEDIAN_PX, summary
    assert np.sum(world["kind"] >= 0) > 0 and np.sum(world["kind"] == tr.GROUND) > 0


@pytest.mark.parametrize("mode", ["frame", "smoother"])
def test_rates_are_recovered_from_tracked_pixels(flight, mode):
    log = flight["tracked"]
    est = estimates_to_columns(estimate_log(log, method="j3", mode=mode))
    ev = evaluate(est, log.truth)
    # Per-frame J3 may flag a frame (e.g. no_parallax) and leave it out; most must be ok.
    assert ev["n_ok"] >= MIN_OK_FRACTION * len(log.truth["t_s"]), ev["skipped_by_status"]
    rms = {q: ev[q]["rms"] for q in ("p", "q", "r")}
    assert np.ptp(log.truth["p_rad_s"]) > 1.0                     # a real manoeuvre
    for q in ("p", "q", "r"):
        assert rms[q] < RATE_RMS_RAD_S, (mode, rms)
    wind = {q: np.rad2deg(ev[q]["rms"]) for q in ("alpha", "beta")}
    for q in ("alpha", "beta"):
        assert wind[q] < WIND_RMS_DEG[mode], (mode, wind)


def test_report_runs_on_a_short_cut(tmp_path, flight):
    """The report's library: simulate, cut to 0.5 s, render, track, one estimator, format."""
    short = tr.simulate_tracked_flight(flight["scenario"], tmp_path / "log", max_features=60,
                                       seconds=0.5)
    assert len(short.truth["t_s"]) == 16
    assert short.exact.tracks["frame"].max() == 15
    result = report.tracking_report(short, 60, estimators=(("J3", "j3", "frame"),))
    stats = result.tracked_stats
    assert stats["per_frame"].sum() == len(short.tracked.tracks["frame"])
    assert np.all(stats["lifetime_frames"] >= 2)                  # single sightings dropped
    text = report.format_tracking_report(result)
    for needle in ("tracks per frame: median", "track lifetime, 90th pct [s]", "95th pct",
                   "J3 ", "exact noise-free features | tracked features"):
        assert needle in text


def test_bad_input_is_rejected(flight):
    log = flight["tracked"]
    with pytest.raises(ValueError, match="need at least 3"):
        tr.first_seconds(log.truth, log.tracks, 0.04)
    with pytest.raises(ValueError, match="positive"):
        tr.first_seconds(log.truth, log.tracks, -1.0)
    with pytest.raises(ValueError, match="match no truth row"):
        tr.frame_rows(log.truth, [0.5 / 30])
    with pytest.raises(ValueError, match="max_features"):
        tr.simulate_tracked_flight(flight["scenario"], "unused", max_features=0)


def test_report_command_line_takes_positive_numbers(capsys):
    args = report.build_parser().parse_args(["--max-features", "40", "--seconds", "0.5"])
    assert (args.max_features, args.seconds, args.scenario) == (40, 0.5, "paper")
    for bad, message in ((["--max-features", "0"], "must be positive: '0'"),
                         (["--max-features", "2.5"], "not a whole number: '2.5'"),
                         (["--seconds", "soon"], "not a number: 'soon'")):
        with pytest.raises(SystemExit):
            report.build_parser().parse_args(bad)
        assert message in capsys.readouterr().err
