"""The graph estimators on logs with bad tracks, against the same log clean (known truth).

Synthetic logs (:func:`vgraph.datasets.synthetic.make_synthetic_log`: 60 frames, 200 points at
100-3000 m, 0.5 px uniform noise) contaminated by :mod:`vgraph.datasets.contamination`. The
issue's targets are on the paper flight (benchmarks/bench_outliers.py); these tolerances are
looser but fail if the screening breaks: without it the smoother's errors grow several-fold.
"""
import numpy as np
import pytest

from vgraph.datasets.contamination import drift_tracks, gross_observations
from vgraph.datasets.flightlog import FlightLog
from vgraph.evaluate import evaluate
from vgraph.flow import log_flows
from vgraph.graph import GraphParameters, SmootherEstimator
from vgraph.results import Status, estimates_to_columns

QUANTITIES = ("p", "q", "r", "alpha", "beta")
LOG = dict(n_frames=60, n_points=200, depth_range_m=(100.0, 3000.0), noise_px=0.5, seed=1)


@pytest.fixture(scope="module")
def clean_run():
    from vgraph.datasets.synthetic import make_synthetic_log

    log = make_synthetic_log(**LOG)
    return log, _estimate(log, log.tracks)


def _estimate(log, tracks):
    est = SmootherEstimator().estimate(log_flows(FlightLog(None, log.camera, tracks, log.truth)),
                                       log.camera)
    cols = estimates_to_columns(est)
    return cols, evaluate(cols, log.truth)


def test_drifting_tracks_cost_little(clean_run):
    """20% of the tracks drifting at 10-50 px/s: every RMS within 1.5x of the clean log's
    (a floor of 0.05 deg/s and 0.1 deg for the clean log's luckiest quantities), and at least
    90% of errors within 3 sigma."""
    log, (_, clean) = clean_run
    tracks, _ = drift_tracks(log.tracks, 0.2, seed=2,
                             image_size=(log.camera.width, log.camera.height))
    cols, ev = _estimate(log, tracks)
    for q in QUANTITIES:
        floor = np.deg2rad(0.05 if q in "pqr" else 0.1)
        assert ev[q]["rms"] <= 1.5 * max(clean[q]["rms"], floor), q
        assert ev[q]["within_3sigma"] >= 0.9, q
    assert np.all(np.isin(cols["status"], [Status.OK, Status.CONTAMINATED]))


def test_one_gross_observation_moves_nothing_beyond_its_noise(clean_run):
    """One observation at the first frame 390 px off: no frame's estimate moves by more than
    3 sigma, and the translation direction never flips (alpha stays within 90 deg)."""
    log, (clean_cols, _) = clean_run
    frame, tid = log.tracks["frame"], log.tracks["track_id"]
    first = frame == frame.min()
    ids = [i for i in np.unique(tid[first]) if np.sum((tid == i) & (frame <= frame.min() + 3)) == 4]
    rows = np.flatnonzero(first & (tid == ids[0]))
    tracks, _ = gross_observations(log.tracks, 1, offset_px=(390.0, 390.0), rows=rows)
    cols, _ = _estimate(log, tracks)
    for col in ("p_rad_s", "q_rad_s", "r_rad_s", "alpha_rad", "beta_rad"):
        change = np.abs(cols[col] - clean_cols[col])
        assert np.nanmax(change / clean_cols["sigma_" + col]) <= 3.0, col
    assert np.nanmax(np.abs(cols["alpha_rad"] - clean_cols["alpha_rad"])) < np.pi / 2


def test_a_frame_cannot_be_thinned_below_its_unknowns():
    with pytest.raises(ValueError, match="max_features .* must be at least min_features"):
        GraphParameters(max_features=1)


def _retracked(log, frame_offset, share_every=2):
    """``log``'s tracks with every ``share_every``-th track given a new id from
    ``frame_offset`` frames on: a tracker that re-detects half of its features mid-flight, so
    new tracks (some of them drifting) arrive among tested ones."""
    tracks = dict(log.tracks)
    late = tracks["frame"] >= tracks["frame"].min() + frame_offset
    tracks["track_id"] = tracks["track_id"] + 100000 * (late & (tracks["track_id"] % share_every == 0))
    return tracks


def test_fixed_lag_keeps_new_tracks_on_probation():
    """Causal screening: once a chord has tested some tracks, a frame's stage one uses only
    tested ones (when at least ``min_features`` are), stage two likewise; before any chord,
    every track not left out."""
    from vgraph.datasets.synthetic import make_synthetic_log
    from vgraph.graph.prepare import prepare_log
    from vgraph.graph.screening import CausalScreening

    log = make_synthetic_log(n_frames=12, n_points=60, noise_px=0.5, seed=3)
    flows = log_flows(log)
    prepared = prepare_log(flows, log.camera, GraphParameters(max_features=400), causal=True)
    screening = CausalScreening(prepared)
    ids = prepared.flows[5].track_id
    screening.screen(5)
    assert np.array_equal(prepared.frames[5].flow.track_id, ids)  # nothing tested yet
    tested, rejected = ids[: len(ids) // 2], ids[:3]
    screening.chord_ledger.add(tested, np.zeros(len(tested)))  # as a chord's residuals would
    screening.rejected |= set(rejected.tolist())
    screening.screen(6)
    used = prepared.frames[6].flow.track_id
    assert set(used.tolist()) == set(tested.tolist()) - set(rejected.tolist())
    assert prepared.left_out[6] == 3
    mask = screening.tested(prepared.flows[6].track_id)
    assert set(prepared.flows[6].track_id[mask].tolist()) == set(used.tolist())
    # too few tested tracks for a frame's five unknowns: every track not left out
    screening.chord_ledger = type(screening.chord_ledger)()
    screening.chord_ledger.add(ids[3:5], np.zeros(2))
    screening.screen(7)
    assert set(prepared.frames[7].flow.track_id.tolist()) == (
        set(prepared.flows[7].track_id.tolist()) - set(rejected.tolist()))


def test_fixed_lag_rates_under_drifting_new_tracks(clean_run):
    """The fixed-lag smoother on a log whose tracker re-detects half its features mid-flight,
    20% of all tracks drifting at 10-50 px/s: rates within 1.5x of the clean log's RMS (a
    floor of 0.05 deg/s). Not asserted: 90% within 3 sigma, which the causal q and the angles
    miss on this log even clean (docs/tuning.md#fixed-lag-under-drifting-tracks)."""
    from vgraph.graph import FixedLagEstimator

    log = clean_run[0]
    tracks = _retracked(log, 30)
    size = (log.camera.width, log.camera.height)
    runs = []
    for t in (tracks, drift_tracks(tracks, 0.2, seed=2, image_size=size)[0]):
        flows = log_flows(FlightLog(None, log.camera, t, log.truth))
        cols = estimates_to_columns(FixedLagEstimator(lag_s=1.0).estimate(flows, log.camera))
        runs.append(evaluate(cols, log.truth))
    clean, drift = runs
    for q in ("p", "q", "r"):
        assert drift[q]["rms"] <= 1.5 * max(clean[q]["rms"], np.deg2rad(0.05)), q
