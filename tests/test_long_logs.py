"""Long logs: the chunked tracks reader, the chunked smoother, progressive output."""
import tracemalloc

import numpy as np
import pytest

from vgraph.datasets import csv_tables, flightlog
from vgraph.datasets.flightlog import LogFormatError, read_tracks

HEADER = "frame,t_s,track_id,x_px,y_px"


def track_lines(n_frames=12, per_frame=6):
    return [f"{f},{f / 30.0!r},{j + f // 3},{100.5 + j + f!r},{200.25 - j!r}"
            for f in range(n_frames) for j in range(per_frame)]


def write(tmp_path, lines, header=HEADER, newline="\n", prefix=""):
    path = tmp_path / "tracks.csv"
    path.write_bytes((prefix + newline.join([header] + lines) + newline).encode())
    return path


def read_both(path, monkeypatch):
    """read_tracks in one chunk and in chunks of 40 bytes with 3-row check blocks: each a
    table or the error's text."""
    out = []
    for chunk, block in ((1 << 22, 1 << 18), (40, 3)):
        monkeypatch.setattr(csv_tables, "CHUNK_BYTES", chunk)
        monkeypatch.setattr(flightlog, "CHECK_BLOCK_ROWS", block)
        try:
            out.append(read_tracks(path))
        except LogFormatError as exc:
            out.append(str(exc))
    return out


def test_chunks_give_the_same_table(tmp_path, monkeypatch):
    lines = track_lines()
    lines.insert(20, "")            # a blank line: rows after it keep their line numbers
    lines[30] = lines[30].replace(",", " , ", 1)
    path = write(tmp_path, lines, newline="\r\n", prefix="\ufeff")
    whole, chunked = read_both(path, monkeypatch)
    assert set(whole) == set(chunked) == set(flightlog.TRACK_COLUMNS)
    for c in whole:
        assert whole[c].dtype == chunked[c].dtype and np.array_equal(whole[c], chunked[c])
    assert len(whole["frame"]) == 72 and whole["frame"].dtype == np.int64


@pytest.mark.parametrize("edit, message", [
    # a value error early loses to a field-count error late (the whole file is parsed first)
    ({5: "0,0.0,abc,1,2", 60: "10,0.3333,1,2"}, "line 62: 4 fields, expected 5"),
    # per column, the first bad value; t_s is converted before track_id
    ({5: "0,0.0,abc,1,2", 60: "10,x,1,2,3"}, "line 62: non-numeric value 'x' in column t_s"),
    ({5: "0,0.0,abc,1,2"}, "line 7: non-numeric value 'abc' in column track_id"),
    ({50: "8,0.26666666666666666,9007199254740993,1,2", 51: "8,0.26666666666666666,"
      "9007199254740993,1,2"}, "line 53: duplicate observation of track_id 9007199254740993"),
    ({40: "1,0.03333333333333333,0,1,2"}, "line 42: frames not sorted: frame 1 after 6"),
    ({47: "7,0.25,3,1,2"}, "line 49: frame 7 has two times"),
    ({66: "11,nan,3,1,2"}, "line 68: non-finite value nan in column t_s"),
    ({10: "1,0.0333,1,1e8,2"}, "line 12: x_px 100000000.0 outside the plausible range"),
])
def test_chunks_give_the_same_errors(tmp_path, monkeypatch, edit, message):
    lines = track_lines()
    for i, text in edit.items():
        lines[i] = text
    whole, chunked = read_both(write(tmp_path, lines), monkeypatch)
    assert isinstance(whole, str) and message in whole
    assert chunked == whole


def test_duplicate_across_a_chunk_boundary(tmp_path, monkeypatch):
    lines = track_lines(per_frame=7)
    lines[13] = lines[12]  # frame 1's last two rows: the same track
    whole, chunked = read_both(write(tmp_path, lines), monkeypatch)
    assert "line 15: duplicate observation of track_id" in whole and chunked == whole


def test_reading_holds_about_the_arrays_only(tmp_path, monkeypatch):
    """Peak of Python and numpy allocations while reading, against the file's size: the five
    columns (40 bytes a row) and a chunk's temporaries, not the text and its parse."""
    rng = np.random.default_rng(0)
    n_frames, per_frame = 400, 100
    frame = np.repeat(np.arange(n_frames), per_frame)
    tracks = {"frame": frame, "t_s": frame / 30.0,
              "track_id": np.tile(np.arange(per_frame), n_frames) + frame // 10,
              "x_px": rng.uniform(0, 640, frame.size), "y_px": rng.uniform(0, 480, frame.size)}
    path = tmp_path / "tracks.csv"
    flightlog.write_tracks(path, tracks)
    size = path.stat().st_size
    # chunks and check blocks small against this file, as the defaults are against a big one
    monkeypatch.setattr(csv_tables, "CHUNK_BYTES", 1 << 15)
    monkeypatch.setattr(flightlog, "CHECK_BLOCK_ROWS", 1 << 12)
    tracemalloc.start()
    try:
        table = read_tracks(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert np.array_equal(table["x_px"], tracks["x_px"])
    assert peak < 1.0 * size, (peak, size)  # the columns: 40 of ~57 bytes per row


# --------------------------------------------------------------------------------------------
# The chunked smoother

from vgraph.datasets.camera import CameraModel  # noqa: E402
from vgraph.factors import frames as axes  # noqa: E402
from vgraph.flow import flows_from_tracks  # noqa: E402
from vgraph.graph import SmootherEstimator, prepare_log  # noqa: E402
from vgraph.graph import chunked  # noqa: E402
from vgraph.graph.chunked import ChunkedSmoother, chunk_bounds, thinned_flows  # noqa: E402
from vgraph.pipeline import estimate_flows  # noqa: E402
from vgraph.results import estimates_to_columns  # noqa: E402
from vgraph.synthetic_flow import manoeuvre_flows  # noqa: E402

QUANTITIES = ("p_rad_s", "q_rad_s", "r_rad_s", "alpha_rad", "beta_rad")


def _manoeuvre(t):
    omega = np.array([0.9 * np.sin(1.5 * t), 0.3 + 0.2 * np.cos(2.0 * t), 0.1 * np.sin(t)])
    return omega, 0.06 + 0.03 * np.sin(t), 0.02 * np.cos(0.7 * t)


@pytest.fixture(scope="module")
def noisy_log():
    """150 frames (5 s) of a rolling, pitching nose camera at 100 m/s, 30 features a frame,
    0.5 px uniform noise, with truth."""
    cam = CameraModel.from_fov(640, 480, np.deg2rad(60.0), R_body_camera=axes.R_BODY_CAMERA_NOSE)
    flows, truth = manoeuvre_flows(cam, _manoeuvre, 150, 30, speed_m_s=100.0, noise_px=0.5,
                                   noise="uniform", seed=4)
    return cam, flows, truth


@pytest.fixture(scope="module")
def whole_and_chunked(noisy_log):
    cam, flows, _ = noisy_log
    whole = estimates_to_columns(SmootherEstimator().estimate(flows, cam))
    calls = []
    est = ChunkedSmoother(chunk_frames=50, overlap_frames=15).estimate(
        flows, cam, progress=lambda *a: calls.append(a))
    return whole, estimates_to_columns(est), calls


def test_chunk_bounds_tile_the_log():
    for n, c, o in ((1, 300, 150), (299, 300, 150), (451, 300, 150), (1000, 300, 150),
                    (20000, 300, 150), (10, 3, 0)):
        b = chunk_bounds(n, c, o)
        kept = np.concatenate([np.arange(a, e) for _, a, e, _ in b])
        assert np.array_equal(kept, np.arange(n))
        for lo, a, e, hi in b:
            assert lo == max(0, a - o) and hi == min(n, e + o) and e - a <= c + c // 2


def test_chunked_agrees_with_the_whole_log_solve(whole_and_chunked, noisy_log):
    """Three chunks of 50 frames with 15 (0.5 s) either side against one solve of all 150:
    every estimate within 0.05 of its sigma, every sigma within 5%, the same statuses; and
    both within 3 sigma of the truth on at least 95% of frames."""
    whole, chunk, _ = whole_and_chunked
    _, _, truth = noisy_log
    assert list(chunk["status"]) == list(whole["status"]) and np.all(whole["status"] == "ok")
    true = dict(zip(QUANTITIES, [*truth["omega"].T, truth["alpha"], truth["beta"]]))
    for q in QUANTITIES:
        sigma = whole["sigma_" + q]
        assert np.all(np.abs(chunk[q] - whole[q]) < 0.05 * sigma), q
        assert np.allclose(chunk["sigma_" + q], sigma, rtol=0.05), q
        assert np.mean(np.abs(chunk[q] - true[q]) < 3 * chunk["sigma_" + q]) >= 0.95, q


def test_chunked_reports_progress_by_frames(whole_and_chunked):
    *_, calls = whole_and_chunked
    assert calls[0] == ("frames", 0, 150) and calls[-1] == ("frames", 150, 150)
    assert [c[1] for c in calls] == sorted(c[1] for c in calls) and len(calls) == 4


def test_long_logs_are_chunked_by_default(noisy_log, monkeypatch):
    cam, flows, _ = noisy_log
    used = []
    real = ChunkedSmoother._solve
    monkeypatch.setattr(ChunkedSmoother, "_solve",
                        lambda self, *a: used.append(a[1:]) or real(self, *a))
    monkeypatch.setattr(chunked, "CHUNK_FRAMES", 10)
    monkeypatch.setattr(chunked, "OVERLAP_FRAMES", 5)
    estimate_flows(flows[:30], cam)
    assert not used  # short: one solve
    monkeypatch.setattr(chunked, "CHUNKED_ABOVE_FRAMES", 20)
    saved = []
    est = estimate_flows(flows[:30], cam, checkpoint=lambda e: saved.append(list(e)))
    assert used == [(0, 10), (5, 15), (5, 15)] and len(est) == 30
    # checkpoints: prefixes of the result, doubling, never the whole (the caller writes that)
    assert [len(s) for s in saved] == [10, 20]
    assert all(s == est[:len(s)] for s in saved)


@pytest.mark.parametrize("window", [3, 7])
def test_thinned_flows_are_what_the_graph_uses(noisy_log, window):
    """Flows of a log with tracks, computed in blocks of 7 frames and thinned to 60 features,
    make the same prepared log as the flows of the whole table, with either flow window."""
    from vgraph.datasets.synthetic import make_synthetic_log
    from vgraph.graph import GraphParameters

    log = make_synthetic_log(n_frames=30, n_points=200, noise_px=0.5, seed=2)
    params = GraphParameters(max_features=60, pixel_noise_px=0.5)
    full = prepare_log(flows_from_tracks(log.tracks, log.camera, window=window), log.camera,
                       params)
    thin = prepare_log(thinned_flows(log.tracks, log.camera, params, block_frames=7,
                                     window=window), log.camera, params)
    assert len(full.frames) == len(thin.frames) == 30
    assert any(len(f.flow) == 60 for f in full.frames)
    assert full.flow_gain == thin.flow_gain and (full.flow_gain is None) == (window == 3)
    for a, b in zip(full.frames, thin.frames):
        assert a.ok == b.ok and a.t_s == b.t_s and a.flow.flow_gain == b.flow.flow_gain
        for name in ("track_id", "mu", "nu", "mu_dot", "nu_dot"):
            assert np.array_equal(getattr(a.flow, name), getattr(b.flow, name))


def test_cli_writes_a_long_run_progressively(tmp_path, monkeypatch, capsys):
    """``vgraph estimate`` on a log above the chunking length: each write is a whole estimates
    file (read back whole), the first ones prefixes of the last."""
    from vgraph.cli import main
    from vgraph.datasets.synthetic import make_synthetic_log

    flightlog.write_log(tmp_path / "log", make_synthetic_log(n_frames=30, n_points=150,
                                                             noise_px=0.5, seed=2))
    monkeypatch.setattr(chunked, "CHUNKED_ABOVE_FRAMES", 20)
    monkeypatch.setattr(chunked, "CHUNK_FRAMES", 10)
    monkeypatch.setattr(chunked, "OVERLAP_FRAMES", 5)
    written = []
    real = flightlog.write_estimates

    def recording(path, table):
        real(path, table)
        written.append(flightlog.read_estimates(path))

    monkeypatch.setattr(flightlog, "write_estimates", recording)
    assert main(["estimate", str(tmp_path / "log"), "--quiet"]) == 0
    assert [len(w["t_s"]) for w in written] == [10, 20, 30]
    for w in written[:-1]:
        n = len(w["t_s"])
        for c in ("t_s",) + QUANTITIES:
            assert np.array_equal(w[c], written[-1][c][:n], equal_nan=True)
