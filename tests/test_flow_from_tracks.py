"""Flow from tracks: exact on polynomial tracks, O(dt^2) against the flow model on synthetic truth.

Tolerances reached against ``vgraph.factors.flow_model.optical_flow`` at the synthetic truth (30 fps,
~100 m/s, rates up to 1 rad/s, depths 30-300 m): with ``s = (|V|/d + |omega|)(1 + mu^2 + nu^2)``
the feature's own rate scale (1/s), central differences are within ``0.5 dt^2 s^3`` (Taylor
remainder ``dt^2/6 f'''``; 0.31 seen) and one-sided ones within ``1.0 dt s^2`` (``dt/2 f''``; 0.54
seen), for nose, tilted and distorted cameras and pure rotation. At 30 fps that is a median
central error about 1e-3 of the median flow; halving dt divides central errors by ~4.
"""
import numpy as np
import pytest

from vgraph.datasets.camera import CameraModel
from vgraph.datasets.synthetic import camera_mount
from vgraph.factors import flow_model as fm
from vgraph.factors import frames
from vgraph.flow import FrameFlow, flows_from_tracks, log_flows, mismatched_observations

DISTORTED = CameraModel.from_fov(distortion=np.array([-0.25, 0.08, 0.001, -0.0015, -0.01]))


def _exact(log, k, ff):
    """Exact positions, flow and rate scale of the features of frame k at the synthetic truth."""
    R_bp = log.camera.R_body_paper
    mu, nu, d = fm.project(log.eta_paper(k, ff.track_id))
    omega, V = R_bp.T @ log.omega_body(ff.t_s), R_bp.T @ log.velocity_body(ff.t_s)
    mu_dot, nu_dot = fm.optical_flow(mu, nu, omega, V, d)
    scale = (np.linalg.norm(V) / d + np.linalg.norm(omega)) * (1 + mu**2 + nu**2)
    return mu, nu, mu_dot, nu_dot, scale


def _central_mask(flows, k, ff):
    """Features of frame k seen at both neighbouring frames."""
    if k == 0 or k == len(flows) - 1:
        return np.zeros(len(ff), dtype=bool)
    prev, nxt = flows[k - 1].track_id, flows[k + 1].track_id
    return np.isin(ff.track_id, prev) & np.isin(ff.track_id, nxt)


@pytest.mark.parametrize("name, kwargs", [
    ("nose", {}),
    ("tilted", {"R_body_camera": camera_mount(pitch_down_rad=0.6, yaw_right_rad=0.4,
                                              roll_rad=0.3)}),
    ("distorted", {"camera": DISTORTED}),
    ("pure rotation", {"velocity_body": np.zeros(3)}),
])
def test_flow_matches_model_at_truth(synthetic_log, name, kwargs):
    log = synthetic_log(**kwargs)
    flows = log_flows(log)
    dt = 1.0 / 30.0
    assert [f.frame for f in flows] == list(range(30))
    n_central = n_one_sided = 0
    for k, ff in enumerate(flows):
        mu, nu, mu_dot, nu_dot, s = _exact(log, k, ff)
        np.testing.assert_allclose(ff.mu, mu, atol=1e-9)
        np.testing.assert_allclose(ff.nu, nu, atol=1e-9)
        err = np.hypot(ff.mu_dot - mu_dot, ff.nu_dot - nu_dot)
        c = _central_mask(flows, k, ff)
        assert np.all(err[c] <= 0.5 * dt**2 * s[c] ** 3), name
        assert np.all(err[~c] <= 1.0 * dt * s[~c] ** 2), name
        n_central += c.sum()
        n_one_sided += (~c).sum()
    assert n_central > 10 * n_one_sided  # all but the first and last frames, mostly


def _convergence_errors(log, flows_of, use):
    """Flow errors at the synthetic truth of a 120 fps log subsampled to 60 and 30 fps (same
    points, same truth): ``{step: {(frame, track_id): error}}`` for steps 1, 2, 4, over the
    features ``use(flows, j, ff)`` selects in each frame (a mask, or None to skip it)."""
    errs = {}
    for step in (1, 2, 4):
        keep = log.tracks["frame"] % step == 0
        flows = flows_of({c: v[keep] for c, v in log.tracks.items()})
        e = {}
        for j, ff in enumerate(flows):
            mask = use(flows, j, ff)
            if mask is None or not np.any(mask):
                continue
            sub = ff.subset(mask)
            _, _, mu_dot, nu_dot, _ = _exact(log, sub.frame, sub)
            for tid, ei in zip(sub.track_id, np.hypot(sub.mu_dot - mu_dot, sub.nu_dot - nu_dot)):
                e[(sub.frame, tid)] = ei
        errs[step] = e
    return errs


def _common(errs, at_least):
    """The keys every step has (at least ``at_least``), and the errors (e1, e2, e4) there."""
    common = sorted(set(errs[1]) & set(errs[2]) & set(errs[4]))
    assert len(common) > at_least
    return common, [np.array([errs[s][key] for key in common]) for s in (1, 2, 4)]


def _interior(lo, hi, every=8, sides=0):
    """``use`` for :func:`_convergence_errors`: every feature of frames ``lo .. hi`` that are
    multiples of ``every`` and ``sides`` frames inside the log."""
    def use(flows, j, ff):
        ok = sides <= j < len(flows) - sides and ff.frame % every == 0 and lo <= ff.frame <= hi
        return np.ones(len(ff), bool) if ok else None
    return use


def test_central_differences_converge_at_second_order(synthetic_log):
    log = synthetic_log(n_frames=121, fps=120.0, n_points=100)
    errs = _convergence_errors(
        log, lambda tracks: flows_from_tracks(tracks, log.camera),
        lambda flows, j, ff: None if ff.frame % 4 else _central_mask(flows, j, ff))
    _, (e1, e2, e4) = _common(errs, 500)
    assert 3.5 < np.median(e2 / e1) < 4.5 and 3.5 < np.median(e4 / e2) < 4.5


def test_end_frames_one_sided_differences_converge_at_second_order(synthetic_log):
    # The log's first and last frames have only one-sided differences: over three frames they
    # lose a factor ~4 per halving of dt like the central ones (the two-frame difference, the
    # flow half a frame away, lost only ~2), at about twice the central one's error.
    log = synthetic_log(n_frames=121, fps=120.0, n_points=100)
    ends = lambda flows, j, ff: (np.ones(len(ff), bool)  # noqa: E731
                                 if j in (0, len(flows) - 1) else None)
    errs = _convergence_errors(log, lambda t: flows_from_tracks(t, log.camera), ends)
    _, (e1, e2, e4) = _common(errs, 100)
    assert 3.5 < np.median(e2 / e1) < 4.5 and 3.5 < np.median(e4 / e2) < 4.5


def test_fourth_order_differences_converge_at_fourth_order(synthetic_log):
    # As above, with order=4: interior features (two neighbours each side) lose a factor ~16
    # per halving of dt, and are far closer to the truth than the 3-point differences.
    log = synthetic_log(n_frames=121, fps=120.0, n_points=100)
    use = _interior(16, 104, sides=2)
    errs = _convergence_errors(log, lambda t: flows_from_tracks(t, log.camera, order=4), use)
    common, (e1, e2, e4) = _common(errs, 500)
    assert 12.0 < np.median(e2 / e1) < 20.0 and 12.0 < np.median(e4 / e2) < 20.0
    second = _convergence_errors(log, lambda t: flows_from_tracks(t, log.camera), use)[4]
    assert np.median(np.array([second[key] for key in common]) / e4) > 10.0


def test_fourth_order_is_exact_on_quartic_tracks_with_uneven_steps():
    cam = CameraModel.from_fov(100, 80)
    times = np.array([0.0, 0.1, 0.25, 0.3, 0.5, 0.55, 0.7])
    xn = lambda t: 0.1 + 0.3 * t - 0.8 * t**2 + 0.6 * t**3 - 0.9 * t**4  # noqa: E731
    yn = lambda t: -0.05 + 0.2 * t + 0.5 * t**2 - 0.4 * t**3 + 0.7 * t**4  # noqa: E731
    dx = lambda t: 0.3 - 1.6 * t + 1.8 * t**2 - 3.6 * t**3  # noqa: E731
    dy = lambda t: 0.2 + 1.0 * t - 1.2 * t**2 + 2.8 * t**3  # noqa: E731
    rows = [(k, t, 7, cam.cx + cam.fx * xn(t), cam.cy + cam.fy * yn(t))
            for k, t in enumerate(times)]
    f4 = flows_from_tracks(_tracks(rows), cam, order=4)
    f2 = flows_from_tracks(_tracks(rows), cam, order=2)
    for k in range(2, len(times) - 2):   # 5-point: exact
        assert f4[k].nu_dot[0] == pytest.approx(dx(times[k]), abs=1e-10)
        assert f4[k].mu_dot[0] == pytest.approx(-dy(times[k]), abs=1e-10)
        assert abs(f2[k].nu_dot[0] - dx(times[k])) > 1e-3  # the 3-point is not
    for k in (1, len(times) - 2):       # one neighbour each side: the 3-point, as order=2
        assert f4[k].nu_dot[0] == f2[k].nu_dot[0] and f4[k].mu_dot[0] == f2[k].mu_dot[0]


def test_central_weights_and_order_checked():
    from vgraph.flow import central_weights

    dt = 1.0 / 30.0
    w = central_weights(np.array([[-2.0, -1.0, 0.0, 1.0, 2.0]]) * dt)
    np.testing.assert_allclose(w * 12 * dt, [[1, -8, 0, 8, -1]], atol=1e-12)
    with pytest.raises(ValueError, match="order must be one of"):
        flows_from_tracks(_tracks([(0, 0.0, 1, 1.0, 1.0)]), CameraModel.from_fov(100, 80),
                          order=3)


def _tracks(rows):
    frame, t, tid, x, y = (np.array(c) for c in zip(*rows))
    return {"frame": frame.astype(int), "t_s": t.astype(float), "track_id": tid.astype(int),
            "x_px": x.astype(float), "y_px": y.astype(float)}


def test_non_uniform_steps_gaps_and_empty_frames():
    cam = CameraModel.from_fov(100, 80)
    times = np.array([0.0, 0.1, 0.25, 0.3, 0.5])  # uneven steps
    # Track 7: quadratic in time at every frame, so central differences are exact.
    xn = lambda t: 0.1 + 0.3 * t - 0.8 * t**2  # noqa: E731
    yn = lambda t: -0.05 + 0.2 * t + 0.5 * t**2  # noqa: E731
    rows = [(k, t, 7, cam.cx + cam.fx * xn(t), cam.cy + cam.fy * yn(t))
            for k, t in enumerate(times)]
    # Track 3 seen at frames 0, 1, then 3: one-sided at 0 and 1, none at 3 (no neighbour).
    rows += [(0, 0.0, 3, 10.0, 20.0), (1, 0.1, 3, 12.0, 21.0), (3, 0.3, 3, 15.0, 25.0)]
    # Track 5 seen only at frame 2: no neighbour, no flow.
    rows += [(2, 0.25, 5, 30.0, 30.0)]
    rows.sort(key=lambda r: (r[0], r[2]))
    # Frame 9 (t = 0.9) sees only a new, lone track: present in the output with no features.
    rows += [(9, 0.9, 11, 40.0, 40.0)]
    flows = flows_from_tracks(_tracks(rows), cam)
    assert [f.frame for f in flows] == [0, 1, 2, 3, 4, 9]
    assert [f.track_id.tolist() for f in flows] == [[3, 7], [3, 7], [7], [7], [7], []]
    assert isinstance(flows[-1], FrameFlow) and len(flows[-1]) == 0
    assert flows[2].t_s == 0.25
    for k, ff in enumerate(flows[:5]):
        i = ff.track_id.tolist().index(7)
        t = times[k]
        mu, nu = frames.paper_from_normalised_cv(xn(t), yn(t))
        assert ff.mu[i] == pytest.approx(mu, abs=1e-14) and ff.nu[i] == pytest.approx(nu, abs=1e-14)
        # central, and one-sided over three frames at the ends: exact on a quadratic
        exp_x, exp_y = 0.3 - 1.6 * t, 0.2 + 1.0 * t
        # mu = -yn, nu = xn
        assert ff.nu_dot[i] == pytest.approx(exp_x, abs=1e-10)
        assert ff.mu_dot[i] == pytest.approx(-exp_y, abs=1e-10)
    # Track 3: frames 0 and 1 difference each other; at frame 3 it has no neighbour.
    slope_x = (12.0 - 10.0) / cam.fx / 0.1
    assert flows[0].nu_dot[0] == pytest.approx(slope_x)
    assert flows[1].nu_dot[0] == pytest.approx(slope_x)
    assert 3 not in flows[3].track_id
    # Frames of one-sided differences say their noise: the largest of their differences'
    # weights' norms (frame 0: track 3's two-frame one, sqrt(2) / 0.1, against track 7's
    # three-frame one over steps 0.1 and 0.15); frames of central differences say nothing.
    three = np.linalg.norm([-(2 * 0.1 + 0.15) / (0.1 * 0.25), 0.25 / (0.1 * 0.15),
                            -0.1 / (0.15 * 0.25)])
    assert flows[0].flow_gain == pytest.approx(max(three, np.sqrt(2.0) / 0.1))
    assert flows[4].flow_gain == pytest.approx(np.linalg.norm(
        [(2 * 0.2 + 0.05) / (0.2 * 0.25), -0.25 / (0.2 * 0.05), 0.2 / (0.05 * 0.25)]))
    # frames 2 and 3 have one central difference, too few: theirs is what they say
    for k in (2, 3):
        a, b = times[k] - times[k - 1], times[k + 1] - times[k]
        assert flows[k].flow_gain == pytest.approx(np.linalg.norm(
            [b / (a * (a + b)), (b - a) / (a * b), a / (b * (a + b))]))


def test_row_order_does_not_matter(synthetic_log, rng):
    log = synthetic_log(n_frames=6, n_points=50)
    perm = rng.permutation(len(log.tracks["frame"]))
    shuffled = {c: v[perm] for c, v in log.tracks.items()}
    for a, b in zip(log_flows(log), flows_from_tracks(shuffled, log.camera)):
        assert a.frame == b.frame and a.t_s == b.t_s
        for f in ("track_id", "mu", "nu", "mu_dot", "nu_dot"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def test_lone_observation_and_empty_tracks():
    lone = flows_from_tracks(_tracks([(0, 0.0, 0, 1.0, 1.0)]), CameraModel.from_fov())
    assert len(lone) == 1 and lone[0].mu.size == 0
    empty = {c: np.zeros(0) for c in ("frame", "t_s", "track_id", "x_px", "y_px")}
    assert flows_from_tracks(empty, CameraModel.from_fov()) == []


@pytest.mark.parametrize("rows, message", [
    ([(0, 0.0, 1, 1.0, 1.0), (0, 0.0, 1, 2.0, 2.0)], r"\(frame, track_id\) pair twice"),
    ([(0, 0.0, 1, 1.0, 1.0), (0, 0.1, 2, 2.0, 2.0)], "two different times"),
    ([(0, 0.1, 1, 1.0, 1.0), (1, 0.0, 1, 2.0, 2.0)], "do not increase"),
])
def test_bad_tracks_are_rejected(rows, message):
    with pytest.raises(ValueError, match=message):
        flows_from_tracks(_tracks(rows), CameraModel.from_fov())


def test_missing_column_is_rejected():
    with pytest.raises(ValueError, match="lack column"):
        flows_from_tracks({"frame": np.zeros(1)}, CameraModel.from_fov())


def test_one_sided_differences_only_where_central_ones_are_too_few():
    cam = CameraModel.from_fov(100, 80)
    rows = [(k, 0.1 * k, tid, 10.0 + tid + k, 20.0 + k) for k in range(3) for tid in range(6)]
    rows += [(1, 0.1, 99, 50.0, 50.0), (2, 0.2, 99, 51.0, 50.0)]  # one-sided at frames 1 and 2
    rows += [(1, 0.1, 98, 60.0, 50.0), (2, 0.2, 98, 61.0, 50.0)]
    rows += [(k, 0.1 * k, 97, 70.0 + k, 50.0) for k in (2, 3)]     # a frame 3 of four tracks
    rows += [(k, 0.1 * k, tid, 80.0 + tid + k, 50.0) for k in (2, 3) for tid in range(40, 43)]
    rows.sort(key=lambda r: (r[0], r[2]))
    tracks = _tracks(rows)
    by_rule = {rule: flows_from_tracks(tracks, cam, one_sided=rule)
               for rule in ("fallback", "always", "never")}
    # Frame 1 has six central differences: the one-sided track 99 is left out by default.
    assert 99 not in by_rule["fallback"][1].track_id
    assert 99 in by_rule["always"][1].track_id
    # Frames 0 and 2 have no central difference: their one-sided ones are all there is, over
    # three frames (tracks 0-5) where at least five features have them ...
    assert len(by_rule["fallback"][0]) == 6
    assert by_rule["fallback"][2].track_id.tolist() == list(range(6))
    assert by_rule["fallback"][0].flow_gain == pytest.approx(np.sqrt(26.0) / 2 / 0.1)
    # ... and over two frames where fewer do (frame 3: four tracks seen at frames 2 and 3)
    assert by_rule["fallback"][3].track_id.tolist() == [40, 41, 42, 97]
    assert by_rule["fallback"][3].flow_gain == pytest.approx(np.sqrt(2.0) / 0.1)
    assert len(by_rule["never"][0]) == 0 and len(by_rule["never"][1]) == 6
    with pytest.raises(ValueError, match="one_sided must be"):
        flows_from_tracks(tracks, cam, one_sided="sometimes")


def test_frame_flow_validates_shapes_at_construction():
    with pytest.raises(ValueError, match="1-D arrays of one length"):
        FrameFlow(0, 0.0, np.arange(3), np.zeros(3), np.zeros(2), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="1-D arrays of one length"):
        FrameFlow(0, 0.0, np.arange(4), *(np.zeros((2, 2)),) * 4)


def test_frame_flow_finite_drops_non_finite_features():
    rng = np.random.default_rng(0)
    mu, nu, md, nd = rng.normal(size=(4, 6))
    md[1], nu[4] = np.nan, np.inf
    flow = FrameFlow(3, 0.1, [10, 11, 12, 13, 14, 15], mu, nu, md, nd)
    clean = flow.finite()
    assert list(clean.track_id) == [10, 12, 13, 15]
    assert np.array_equal(clean.mu, mu[[0, 2, 3, 5]]) and clean.frame == 3
    assert clean.finite() is clean


@pytest.mark.parametrize("x_px", [2000.0, 1e5, 1e7, -500.0])
def test_an_observation_far_outside_the_image_is_a_mismatch(synthetic_log, x_px):
    """It and the differences that use it are not finite (left out by every estimator);
    the rest is as without it."""
    log = synthetic_log(n_frames=6, n_points=50)
    clean = flows_from_tracks(log.tracks, log.camera)
    tracks = {c: np.array(v, copy=True) for c, v in log.tracks.items()}
    tracks["x_px"] = tracks["x_px"].astype(float)
    row = np.flatnonzero(tracks["frame"] == tracks["frame"].min() + 2)[0]
    tid, frame = tracks["track_id"][row], tracks["frame"][row]
    tracks["x_px"][row] = x_px
    bad = [f.finite() for f in flows_from_tracks(tracks, log.camera)]
    for c, b in zip(clean, bad):
        # the log's end frames' one-sided differences reach two frames in
        reach = 2 if c.frame in (clean[0].frame, clean[-1].frame) else 1
        gone = {tid} if abs(c.frame - frame) <= reach else set()
        assert set(c.track_id.tolist()) - set(b.track_id.tolist()) == gone
        assert np.all(np.isfinite(b.mu_dot))
        keep = ~np.isin(c.track_id, list(gone))
        np.testing.assert_array_equal(c.mu_dot[keep], b.mu_dot)


@pytest.mark.parametrize("where", [0, 5, 11])  # a track's first, an interior, its last frame
def test_a_single_mismatch_is_found_and_a_smooth_track_is_not(where):
    """One observation 390 px off is a mismatch (its neighbours may go too); an accelerating
    track (steps growing 40% per frame, as a near point's do) and a still one are not."""
    t = np.arange(12)
    x = np.concatenate([100.0 + 10.0 * 1.4 ** t, 300.0 + 0.0 * t, 50.0 + 3.0 * t])
    y = np.concatenate([200.0 + 2.0 * t, 100.0 + 0.0 * t, 60.0 - 0.5 * t ** 2])
    tid = np.repeat([1, 2, 3], 12)
    fi = np.tile(t, 3)
    px = np.column_stack([x, y])
    assert not mismatched_observations(tid, fi, px).any()
    bad = px.copy()
    bad[24 + where, 0] += 390.0  # track 3
    found = mismatched_observations(tid, fi, bad)
    assert found[24 + where]
    assert not found[:24].any()
    assert found.sum() <= 3


# ---------------------------------------------------------------------------------------------
# The 7-frame derivative (window=7): a cubic fitted by least squares


def test_least_squares_weights_are_the_cubic_fits_slope():
    from vgraph.flow import least_squares_weights

    dt = 1.0 / 30.0
    w = least_squares_weights(np.arange(-3.0, 4.0)[None, :] * dt)
    np.testing.assert_allclose(w * 252 * dt, [[22, -67, -58, 0, 58, 67, -22]], atol=1e-9)
    # 0.72 times the 3-point difference's noise for independent position errors
    assert np.linalg.norm(w) / (1 / (np.sqrt(2) * dt)) == pytest.approx(0.7247, abs=1e-4)


def test_seven_frame_flow_is_exact_on_cubic_tracks_with_uneven_steps():
    cam = CameraModel.from_fov(100, 80)
    times = np.cumsum([0.0, 0.05, 0.03, 0.06, 0.04, 0.05, 0.02, 0.07, 0.05, 0.04])
    xn = lambda t, j: 0.1 + 0.01 * j + 0.3 * t - 0.8 * t**2 + 0.6 * t**3  # noqa: E731
    yn = lambda t, j: -0.05 + 0.2 * t + 0.5 * t**2 - 0.4 * t**3  # noqa: E731
    dx = lambda t: 0.3 - 1.6 * t + 1.8 * t**2  # noqa: E731
    dy = lambda t: 0.2 + 1.0 * t - 1.2 * t**2  # noqa: E731
    rows = [(k, t, j, cam.cx + cam.fx * xn(t, j), cam.cy + cam.fy * yn(t, j))
            for k, t in enumerate(times) for j in range(6)]
    f7 = flows_from_tracks(_tracks(rows), cam, window=7)
    f3 = flows_from_tracks(_tracks(rows), cam)
    for k in range(3, len(times) - 3):      # three linked frames either side: exact
        np.testing.assert_allclose(f7[k].nu_dot, dx(times[k]), atol=1e-9)
        np.testing.assert_allclose(f7[k].mu_dot, -dy(times[k]), atol=1e-9)
        assert np.all(np.abs(f3[k].nu_dot - dx(times[k])) > 1e-4)   # the 3-point is not
    for k in (0, 1, 2, len(times) - 3, len(times) - 2, len(times) - 1):
        # no frame with a full window: the 3-point (or one-sided) differences, as window 3
        np.testing.assert_array_equal(f7[k].nu_dot, f3[k].nu_dot)
        # window 3 says the noise of its end frames' one-sided differences only
        assert (f3[k].flow_gain is None) == (0 < k < len(times) - 1)
        if f3[k].flow_gain is not None:
            assert f7[k].flow_gain == f3[k].flow_gain
    # each frame's gain is the norm of its weights (uneven steps: each its own)
    from vgraph.flow import least_squares_weights
    w = least_squares_weights((times[1:8] - times[4])[None, :])
    assert f7[4].flow_gain == pytest.approx(np.linalg.norm(w))
    a, b = times[1] - times[0], times[2] - times[1]
    three = np.sqrt((b / (a * (a + b))) ** 2 + ((b - a) / (a * b)) ** 2 + (a / (b * (a + b))) ** 2)
    assert f7[1].flow_gain == pytest.approx(three)


def test_seven_frame_flow_leaves_out_features_without_the_window():
    cam = CameraModel.from_fov(100, 80)
    # Tracks 0-5 live at every one of 9 frames; track 9 only at frames 2-6 (one neighbour
    # short of a 7-frame window at frame 4).
    rows = [(k, 0.1 * k, j, 20.0 + 5 * j + k, 20.0 + 2 * k) for k in range(9) for j in range(6)]
    rows += [(k, 0.1 * k, 9, 60.0 + k, 60.0) for k in range(2, 7)]
    rows.sort(key=lambda r: (r[0], r[2]))
    f7 = flows_from_tracks(_tracks(rows), cam, window=7)
    f3 = flows_from_tracks(_tracks(rows), cam)
    for k in (3, 4, 5):        # full windows for tracks 0-5: track 9 is left out
        assert 9 in f3[k].track_id and 9 not in f7[k].track_id
        assert f7[k].track_id.tolist() == list(range(6))
        assert np.all(np.isfinite(f7[k].nu_dot))
    # frames 0-2 and 6-8 have no full windows: every feature keeps its 3-point difference
    for k in (0, 1, 2, 6, 7, 8):
        np.testing.assert_array_equal(f7[k].track_id, f3[k].track_id)
        np.testing.assert_array_equal(f7[k].nu_dot, f3[k].nu_dot)
    with pytest.raises(ValueError, match="window must be one of"):
        flows_from_tracks(_tracks(rows), cam, window=5)
    with pytest.raises(ValueError, match="needs order 2"):
        flows_from_tracks(_tracks(rows), cam, window=7, order=4)


def test_seven_frame_flow_noise_is_its_gain_times_the_position_noise():
    # Static points under independent position noise: the flows are pure noise, of standard
    # deviation flow_gain * sigma (normalised units) per axis.
    rng = np.random.default_rng(0)
    cam = CameraModel.from_fov()
    n_frames, n_tracks, sigma_px = 12, 400, 0.5
    base = rng.uniform([50, 50], [590, 430], size=(n_tracks, 2))
    rows = [(k, k / 30.0, j, *(base[j] + rng.normal(0.0, sigma_px, 2)))
            for k in range(n_frames) for j in range(n_tracks)]
    for window in (3, 7):
        flows = flows_from_tracks(_tracks(rows), cam, window=window)
        ff = flows[6]
        gain = ff.flow_gain if window == 7 else 1 / (np.sqrt(2) / 30.0)
        spread = np.std(np.concatenate([ff.mu_dot, ff.nu_dot]))
        assert spread == pytest.approx(gain * sigma_px / cam.fx, rel=0.06), window
    assert flows[6].flow_gain == pytest.approx(0.7247 * 30 / np.sqrt(2), rel=1e-3)
    # the end frames' one-sided differences over three frames: (-3, 4, -1) / (2 dt)
    for ff in (flows[0], flows[-1]):
        assert ff.flow_gain == pytest.approx(np.sqrt(26.0) / 2 * 30)
        spread = np.std(np.concatenate([ff.mu_dot, ff.nu_dot]))
        assert spread == pytest.approx(ff.flow_gain * sigma_px / cam.fx, rel=0.06)


def test_seven_frame_flow_converges_at_fourth_order(synthetic_log):
    # As the 5-point test above: interior features lose a factor ~16 per halving of dt.
    log = synthetic_log(n_frames=121, fps=120.0, n_points=100)
    errs = _convergence_errors(log, lambda t: flows_from_tracks(t, log.camera, window=7),
                               _interior(24, 96))
    _, (e1, e2, e4) = _common(errs, 300)
    assert 12.0 < np.median(e2 / e1) < 20.0 and 12.0 < np.median(e4 / e2) < 20.0
