"""Factor-graph estimators on synthetic flow with known truth (nose and tilted cameras)."""
import numpy as np
import pytest

from vgraph.datasets.camera import CameraModel
from vgraph.datasets.synthetic import camera_mount
from vgraph.factors import frames
from vgraph.factors import gtsam_factors as gf
from vgraph.frame import solve_j3_rates
from vgraph.graph import (DEFAULT_VALLEY_SEARCH_DEG, MIN_PIXEL_NOISE_PX, FixedLagEstimator,
                          GraphParameters, IncrementalEstimator, SmootherEstimator,
                          WindAngleStage, initial, prepare_log)
from vgraph.results import Status
from vgraph.synthetic_flow import manoeuvre_flows

FPS = 30.0


def _camera(pitch_down_deg=0.0):
    a = np.deg2rad(pitch_down_deg)
    Ry = np.array([[np.cos(a), 0, -np.sin(a)], [0, 1, 0], [np.sin(a), 0, np.cos(a)]])
    return CameraModel.from_fov(640, 480, np.deg2rad(60.0),
                                R_body_camera=Ry @ frames.R_BODY_CAMERA_NOSE)


def _truth(t):
    omega = np.array([0.9 * np.sin(1.5 * t), 0.3 + 0.2 * np.cos(2.0 * t), 0.1 * np.sin(t)])
    return omega, 0.06 + 0.03 * np.sin(t), 0.02 * np.cos(0.7 * t)


def _flows(camera, n_frames=30, n_features=40, sigma_px=0.0, outliers=0.0, seed=0, start=0,
           depth_m=(30.0, 300.0)):
    """Flows of :func:`_truth` at 100 m/s with Gaussian pixel noise of std ``sigma_px`` and a
    share ``outliers`` of flows off by 20 px of one position
    (:func:`vgraph.synthetic_flow.manoeuvre_flows`). Returns (flows, omega (F, 3), alpha (F,),
    beta (F,))."""
    flows, truth = manoeuvre_flows(camera, _truth, n_frames, n_features, speed_m_s=100.0,
                                   fps=FPS, noise_px=sigma_px, depth_range_m=depth_m,
                                   outlier_fraction=outliers, seed=seed, start=start)
    return flows, truth["omega"], truth["alpha"], truth["beta"]


def _arrays(estimates):
    return (np.array([e.omega for e in estimates]), np.array([e.alpha for e in estimates]),
            np.array([e.beta for e in estimates]))


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


ESTIMATORS = {
    "smoother": lambda **kw: SmootherEstimator(**kw),
    "isam2": lambda **kw: IncrementalEstimator(**kw),
    "fixed-lag": lambda **kw: FixedLagEstimator(lag_s=0.5, **kw),
}


@pytest.mark.parametrize("mode", list(ESTIMATORS))
@pytest.mark.parametrize("mount", ["nose", "pitched_30", "side_90"])
def test_noise_free_recovery(mode, mount):
    """Every mode recovers rates to 2e-4 rad/s and alpha, beta to 2e-4 rad (fixed-lag, causal and
    one iSAM2 step per frame: 5e-4), at every frame; for a nose camera, one
    pitched down 30 deg (FOE outside the image) and one looking out of the right wing (FOE at
    infinity, t3 = 0: only the Unit3 direction represents it)."""
    cam = {"nose": _camera(), "pitched_30": _camera(30.0),
           "side_90": CameraModel.from_fov(640, 480, np.deg2rad(60.0),
                                           R_body_camera=camera_mount(yaw_right_rad=np.pi / 2))
           }[mount]
    flows, omega, alpha, beta = _flows(cam)
    t = cam.R_body_paper.T @ frames.velocity_direction_from_wind_angles(alpha[0], beta[0])
    if mount == "pitched_30":
        assert abs(t[0] / t[2]) > 0.5 * cam.height / cam.fy  # vertical half field of view 22.5 deg
    if mount == "side_90":
        assert abs(t[2]) < 0.03
    # noise-free data: tell the estimator its pixel noise is tiny, so the priors cannot bias it
    est = ESTIMATORS[mode](pixel_noise_px=0.01).estimate(flows, cam)
    assert len(est) == len(flows) and all(e.status == "ok" for e in est)
    w, a, b = _arrays(est)
    tol = 2e-4 if mode != "fixed-lag" else 5e-4
    assert np.max(np.abs(w - omega)) < tol
    assert np.max(np.abs(a - alpha)) < tol and np.max(np.abs(b - beta)) < tol
    assert all(np.all(np.isfinite(e.sigma_omega) & (e.sigma_omega > 0)) for e in est)
    assert all(e.sigma_alpha > 0 and e.sigma_beta > 0 and e.n_features == 40 for e in est)


def test_smoother_beats_per_frame_j3_and_sigmas_are_consistent():
    """0.5 px noise: smoother RMS below the per-frame J3's (and a per-frame graph's), by 1.5x;
    its marginal sigmas match its errors (RMS of error / sigma within 0.5-2)."""
    cam = _camera()
    flows, omega, alpha, beta = _flows(cam, n_frames=40, sigma_px=0.5, seed=1)
    params = GraphParameters(pixel_noise_px=0.5)
    est = SmootherEstimator(params).estimate(flows, cam)
    w, a, b = _arrays(est)
    # per-frame references: each frame alone (no smoothness prior), and the paper's J3
    alone = SmootherEstimator(params, rate_psd=1e8, wind_angle_psd=1e8,
                                 direction_psd=1e8).estimate(flows, cam)
    w1, a1, b1 = _arrays(alone)
    assert _rms(w - omega) * 1.5 < _rms(w1 - omega)
    assert _rms(a - alpha) * 1.5 < _rms(a1 - alpha)
    wj = np.array([cam.R_body_paper @ solve_j3_rates(f)[0] for f in flows])
    assert _rms(w - omega) * 1.5 < _rms(wj - omega)
    z = (w - omega) / np.array([e.sigma_omega for e in est])
    assert 0.5 < _rms(z) < 2.0


def test_fixed_lag_is_causal():
    """Fixed-lag estimates up to frame k0 do not change when frames after k0 change."""
    cam = _camera()
    flows, *_ = _flows(cam, n_frames=30, sigma_px=0.5, seed=2)
    later, *_ = _flows(cam, n_frames=15, sigma_px=2.0, seed=3, start=15)
    altered = flows[:15] + later
    fl = FixedLagEstimator(lag_s=0.3)
    w, a, b = _arrays(fl.estimate(flows, cam))
    w2, a2, b2 = _arrays(fl.estimate(altered, cam))
    np.testing.assert_array_equal(w[:15], w2[:15])
    np.testing.assert_array_equal(a[:15], a2[:15])
    assert np.max(np.abs(w[15:] - w2[15:])) > 1e-6
    # the smoother, by contrast, is not causal: later frames move earlier estimates
    ws, _, _ = _arrays(SmootherEstimator().estimate(flows, cam))
    ws2, _, _ = _arrays(SmootherEstimator().estimate(altered, cam))
    assert np.max(np.abs(ws[10:15] - ws2[10:15])) > 1e-6


@pytest.mark.parametrize("kernel", ["huber", "cauchy"])
def test_robust_kernel_resists_outliers(kernel):
    """5% of flows off by 20 px: the robust smoother's rate RMS stays within 2x of clean data and
    below half the non-robust one's."""
    cam = _camera()
    clean, omega, alpha, _ = _flows(cam, sigma_px=0.3, seed=4)
    dirty, *_ = _flows(cam, sigma_px=0.3, seed=4, outliers=0.05)
    w_clean, _, _ = _arrays(SmootherEstimator(robust_kernel=kernel).estimate(clean, cam))
    w_rob, a_rob, _ = _arrays(SmootherEstimator(robust_kernel=kernel).estimate(dirty, cam))
    w_ls, a_ls, _ = _arrays(SmootherEstimator(robust_kernel=None).estimate(dirty, cam))
    assert _rms(w_rob - omega) < 2.0 * _rms(w_clean - omega)
    assert _rms(w_rob - omega) < 0.5 * _rms(w_ls - omega)
    assert _rms(a_rob - alpha) < 0.5 * _rms(a_ls - alpha)


def test_frame_layout_matches_per_feature_layout():
    """One vectorised factor per frame gives the per-feature factors' answers (to 1e-9)."""
    cam = _camera(20.0)
    flows, *_ = _flows(cam, n_frames=8, n_features=15, sigma_px=0.5, outliers=0.1, seed=5)
    for mode in ("smoother", "fixed-lag"):
        fast = _arrays(ESTIMATORS[mode](layout="frame").estimate(flows, cam))
        slow = _arrays(ESTIMATORS[mode](layout="feature").estimate(flows, cam))
        for x, y in zip(fast, slow):
            np.testing.assert_allclose(x, y, atol=1e-9)


@pytest.mark.parametrize("mode", list(ESTIMATORS))
def test_frames_with_too_few_features_keep_the_chain(mode):
    """Frames 10-12 keep 3 features: status prior_only, estimates carried by the priors (within
    0.05 rad/s of the truth when smoothing across the gap, 0.15 rad/s when only extrapolating
    causally: p changes by ~0.13 rad/s over the gap)."""
    cam = _camera()
    flows, omega, alpha, _ = _flows(cam)
    for k in (10, 11, 12):
        flows[k] = flows[k].subset(np.arange(3))
    flows[13] = flows[13].subset(np.arange(40) % 2 == 0)  # and one frame with NaN-free half
    flows[14].mu_dot[:5] = np.nan  # unusable features are dropped
    est = ESTIMATORS[mode]().estimate(flows, cam)
    status = [e.status for e in est]
    assert status[10:13] == [Status.PRIOR_ONLY] * 3 and status.count("ok") == 27
    assert [est[k].n_features for k in (10, 13, 14)] == [0, 20, 35]
    w, a, _ = _arrays(est)
    assert np.all(np.isfinite(w)) and np.all(np.isfinite(a))
    assert np.max(np.abs(w[10:13] - omega[10:13])) < (0.15 if mode == "fixed-lag" else 0.05)
    assert np.max(np.abs(a[10:13] - alpha[10:13])) < 0.01
    # the sigma grows where there are no measurements
    assert est[11].sigma_omega[0] > 2 * est[5].sigma_omega[0]


def test_bad_input_is_reported():
    cam = _camera()
    flows, *_ = _flows(cam, n_frames=3)
    with pytest.raises(ValueError, match="no flows"):
        SmootherEstimator().estimate([], cam)
    with pytest.raises(ValueError, match="strictly increasing"):
        SmootherEstimator().estimate([flows[1], flows[0]], cam)
    with pytest.raises(TypeError, match="FrameFlow"):
        SmootherEstimator().estimate([1, 2], cam)
    with pytest.raises(ValueError, match="rate_psd"):
        GraphParameters(rate_psd=0.0)
    with pytest.raises(ValueError, match="robust_kernel"):
        GraphParameters(robust_kernel="tukey")
    with pytest.raises(ValueError, match="min_features"):
        GraphParameters(min_features=3)
    with pytest.raises(ValueError, match="lag_s"):
        FixedLagEstimator(lag_s=-1.0)
    with pytest.raises(ValueError, match="must exceed"):
        FixedLagEstimator(lag_s=0.01).estimate(flows, cam)
    with pytest.raises(TypeError, match="GraphParameters"):
        SmootherEstimator(params={"rate_psd": 1.0})
    with pytest.raises(ValueError, match="max_wind_sigma_rad"):
        GraphParameters(max_wind_sigma_rad=0.0)
    with pytest.raises(ValueError, match="min_parallax_snr"):
        GraphParameters(min_parallax_snr=-1.0)
    with pytest.raises(ValueError, match="valley_search_deg"):
        GraphParameters(valley_search_deg=60.0)
    with pytest.raises(ValueError, match="noise_warmup_s"):
        FixedLagEstimator(noise_warmup_s=np.inf)


@pytest.mark.parametrize("mode", list(ESTIMATORS))
def test_recovery_without_the_per_frame_solver(mode):
    """Initial values from the previous frame only (and the first frame solved alone from level
    flight): the same 2e-4 (fixed-lag 5e-4) recovery on a camera pitched down 30 deg."""
    cam = _camera(30.0)
    flows, omega, alpha, beta = _flows(cam, n_frames=20)
    est = ESTIMATORS[mode](pixel_noise_px=0.01, use_frame_solver=False).estimate(flows, cam)
    w, a, b = _arrays(est)
    tol = 5e-4 if mode == "fixed-lag" else 2e-4
    assert np.max(np.abs(w - omega)) < tol
    assert np.max(np.abs(a - alpha)) < tol and np.max(np.abs(b - beta)) < tol


@pytest.mark.parametrize("sigma_px", [0.0, 0.5])
def test_pixel_noise_is_estimated_from_the_data(sigma_px):
    """With ``pixel_noise_px=None`` the flow noise comes from the frames solved alone: Gaussian
    0.5 px gives 0.4-0.65 px; noise-free flow gives the floor ``MIN_PIXEL_NOISE_PX``."""
    cam = _camera()
    flows, *_ = _flows(cam, n_frames=30, n_features=100, sigma_px=sigma_px, seed=5)
    setup = prepare_log(flows, cam, GraphParameters())
    px = setup.sigma_flow * cam.fx * np.sqrt(2.0) / FPS
    if sigma_px == 0.0:
        assert px == pytest.approx(MIN_PIXEL_NOISE_PX)
    else:
        assert 0.4 < px < 0.65
    with pytest.raises(ValueError, match="pixel_noise_px"):
        GraphParameters(pixel_noise_px=0.0)


@pytest.mark.parametrize("mode", list(ESTIMATORS))
def test_frames_without_parallax_are_flagged(mode):
    """Frames 10-19 see only points 20-40 km away (0.5 px noise): status no_parallax, alpha and
    beta NaN, rates finite; the frames with parallax keep status ok and finite angles. With
    ``max_wind_sigma_rad`` tiny every frame is flagged (its sigma exceeds it)."""
    cam = _camera()
    flows, omega, *_ = _flows(cam, sigma_px=0.5, seed=6)
    far, *_ = _flows(cam, sigma_px=0.5, seed=6, depth_m=(2e4, 4e4))
    flows[10:20] = far[10:20]
    est = ESTIMATORS[mode](pixel_noise_px=0.5).estimate(flows, cam)
    status = np.array([e.status for e in est])
    w, a, b = _arrays(est)
    assert np.all(status[10:20] == Status.NO_PARALLAX)
    assert np.all(np.isnan(a[10:20]) & np.isnan(b[10:20]))
    assert np.all(status[:8] == "ok") and np.all(status[22:] == "ok")
    assert np.all(np.isfinite(a[:8])) and np.all(np.isfinite(w))
    tiny = ESTIMATORS[mode](pixel_noise_px=0.5, max_wind_sigma_rad=1e-6).estimate(flows, cam)
    assert all(e.status == Status.NO_PARALLAX and np.isnan(e.alpha) for e in tiny)


def test_wind_angle_sigmas_include_the_rate_uncertainty():
    """0.5 px noise: the smoother's alpha, beta sigmas match their errors (RMS of error / sigma
    0.5-2) and exceed the graph's sigmas without stage one's rate uncertainty."""
    cam = _camera()
    flows, omega, alpha, beta = _flows(cam, n_frames=40, sigma_px=0.5, seed=1)
    est = SmootherEstimator(pixel_noise_px=0.5).estimate(flows, cam)
    _, a, b = _arrays(est)
    for x, truth, name in ((a, alpha, "sigma_alpha"), (b, beta, "sigma_beta")):
        s = np.array([getattr(e, name) for e in est])
        assert 0.5 < _rms((x - truth) / s) < 2.0, name
    # the same graph with the rates taken as exact gives smaller sigmas
    setup = prepare_log(flows, cam, GraphParameters(pixel_noise_px=0.5))
    two = WindAngleStage(setup)
    k = 20
    w = est[k].omega
    t = cam.R_body_paper.T @ frames.velocity_direction_from_wind_angles(est[k].alpha, est[k].beta)
    two.frame(k, setup.sigma_flow, w, t, np.diag(np.square(est[k].sigma_omega)))
    angles = [est[k].alpha, est[k].beta]
    full = two.rate_term(k, angles)
    assert np.all(np.diag(full) > 0)
    # the graph's angles move by the flow-line fit's share of their information: all of it
    # where the frame alone places them, a quarter of the covariance (1/16 of the term) where
    # other evidence holds three times as much
    features, sigma, _ = two.fits[k]
    p = setup.params
    _, info = gf.wind_angle_rate_sensitivity(*features, cam.R_body_paper, angles, sigma,
                                             p.robust_kernel, p.robust_threshold,
                                             return_information=True)
    np.testing.assert_allclose(two.rate_term(k, angles, np.linalg.inv(info)), full, rtol=1e-9)
    np.testing.assert_allclose(two.rate_term(k, angles, np.linalg.inv(info) / 4.0), full / 16.0,
                               rtol=1e-9)


def test_fixed_lag_noise_estimate_is_causal():
    """Pixel noise not given: estimated from the first ``noise_warmup_s`` of frames once they have
    arrived (the fallback before), so estimates up to frame k0 do not change when later frames
    do, even with the warm-up ending before k0; a given ``pixel_noise_px`` is used as is."""
    cam = _camera()
    flows, omega, *_ = _flows(cam, n_frames=30, n_features=100, sigma_px=0.5, seed=2)
    later, *_ = _flows(cam, n_frames=15, n_features=100, sigma_px=2.0, seed=3, start=15)
    altered = flows[:15] + later
    fl = FixedLagEstimator(lag_s=0.3, noise_warmup_s=0.2)
    w, a, _ = _arrays(fl.estimate(flows, cam))
    w2, a2, _ = _arrays(fl.estimate(altered, cam))
    np.testing.assert_array_equal(w[:15], w2[:15])
    np.testing.assert_array_equal(a[:15], a2[:15])
    # the warm-up changes the estimates after it (a noise estimate differing from the fallback)
    w3, _, _ = _arrays(FixedLagEstimator(lag_s=0.3, noise_warmup_s=10.0).estimate(flows, cam))
    np.testing.assert_array_equal(w[:6], w3[:6])
    assert np.max(np.abs(w[6:] - w3[6:])) > 1e-9
    # a given pixel noise is authoritative: no warm-up estimate
    given = [_arrays(FixedLagEstimator(lag_s=0.3, noise_warmup_s=s, pixel_noise_px=0.5)
                     .estimate(flows, cam))[0] for s in (0.2, 10.0)]
    np.testing.assert_array_equal(given[0], given[1])


def test_valley_search_only_on_weak_parallax(monkeypatch):
    """The valley search solves a frame alone from the direction pitched by +-step only where the
    translational flow is weak (points 1-4 km away: each start kept lies between half and twice
    the step from the frame's direction); never on strong parallax, nor with step 0 or in the
    fixed-lag smoother by default."""
    cam = _camera()
    near, *_ = _flows(cam, n_frames=3, n_features=60, sigma_px=0.5, seed=7)
    far, *_ = _flows(cam, n_frames=3, n_features=60, sigma_px=0.5, seed=7, depth_m=(1e3, 4e3))
    calls = []
    refine = initial.refined_guesses
    monkeypatch.setattr(initial, "refined_guesses",
                        lambda *a: calls.extend(a[-1]) or refine(*a))  # one per start
    for flows, weak in ((near, False), (far, True)):
        setup = prepare_log(flows, cam, GraphParameters(pixel_noise_px=0.5))
        assert setup.valley_search_deg == DEFAULT_VALLEY_SEARCH_DEG
        frame = setup.frames[1]
        omega, t = frame.j3_guess
        calls.clear()
        found = initial.valley_candidates(frame, setup, setup.sigma_flow, omega, t)
        assert len(calls) == (2 if weak else 0)
        step = np.deg2rad(setup.valley_search_deg)
        for _, t_alt in found:
            assert np.cos(2 * step) - 1e-12 <= np.dot(t_alt, t) <= np.cos(0.5 * step) + 1e-12
    off = prepare_log(far, cam, GraphParameters(pixel_noise_px=0.5, valley_search_deg=0.0))
    assert initial.valley_candidates(off.frames[1], off, off.sigma_flow, omega, t) == []
    assert prepare_log(far, cam, GraphParameters(), causal=True).valley_search_deg == 0.0


def test_valley_searches_done_together_are_those_of_one_frame_at_a_time(monkeypatch):
    """initial.search_valleys_from_j3 (every frame's two solves run together) leaves in each
    frame's ``valleys`` the bytes valley_candidates gives frame by frame from its J3 solve, and
    valley_candidates then looks them up without a solve; any other start is solved."""
    cam = _camera()
    far, *_ = _flows(cam, n_frames=8, n_features=60, sigma_px=0.5, seed=3, depth_m=(1e3, 4e3))
    params = GraphParameters(pixel_noise_px=0.5)
    together, alone = prepare_log(far, cam, params), prepare_log(far, cam, params)
    monkeypatch.setattr(initial, "VALLEY_BATCH_FRAMES", 3)  # batches, the last one short
    initial.search_valleys_from_j3(together, together.frames, together.sigma_flow)
    calls = []
    refine = initial.refined_guesses
    monkeypatch.setattr(initial, "refined_guesses", lambda *a: calls.append(1) or refine(*a))
    found = 0
    for a, b in zip(together.frames, alone.frames):
        expect = initial.valley_candidates(b, alone, alone.sigma_flow, *b.j3_guess)
        before = len(calls)
        got = initial.valley_candidates(a, together, together.sigma_flow, *a.j3_guess)
        assert len(calls) == before  # looked up
        assert len(got) == len(expect)
        for (w, t), (w2, t2) in zip(got, expect):
            assert w.tobytes() == w2.tobytes() and t.tobytes() == t2.tobytes()
        found += len(got)
    assert found > 0 and len(calls) >= 2  # some frames searched (weak parallax) and kept
    frame = together.frames[3]
    before = len(calls)
    initial.valley_candidates(frame, together, together.sigma_flow, frame.j3_guess[0] + 1e-3,
                              frame.j3_guess[1])
    assert len(calls) == before + 1


def test_the_fixed_lag_rate_walk_is_huber():
    """Resolved per mode: Huber at CAUSAL_RATE_WALK_HUBER sigmas in a causal run (a 10-sigma
    step costs k |x| - k^2 / 2, not x^2 / 2), Gaussian offline; a bad threshold is refused."""
    import gtsam
    from gtsam.symbol_shorthand import W

    from vgraph.graph.parameters import CAUSAL_RATE_WALK_HUBER
    from vgraph.graph.priors import rate_walk

    cam = _camera()
    flows, *_ = _flows(cam, n_frames=3, n_features=60, sigma_px=0.5, seed=7)
    params = GraphParameters(pixel_noise_px=0.5)
    causal = prepare_log(flows, cam, params, causal=True)
    offline = prepare_log(flows, cam, params)
    assert causal.rate_walk_huber == CAUSAL_RATE_WALK_HUBER
    assert offline.rate_walk_huber == np.inf
    sigma = np.sqrt(params.rate_psd * causal.dt_s[1])
    values = gtsam.Values()
    values.insert(W(0), np.zeros(3))
    values.insert(W(1), np.array([10.0 * sigma, 0.0, 0.0]))
    k = CAUSAL_RATE_WALK_HUBER
    assert rate_walk(1, offline).error(values) == pytest.approx(0.5 * 10.0 ** 2)
    assert rate_walk(1, causal).error(values) == pytest.approx(k * 10.0 - 0.5 * k ** 2)
    with pytest.raises(ValueError, match="rate_walk_huber"):
        GraphParameters(rate_walk_huber=0.0)


def test_seven_frame_flows_carry_their_noise_into_the_graph():
    """Flows of a 7-frame window say their noise per unit position noise: the prepared log maps
    a given pixel noise to flow noise, and the flow noise back to the chords' ray noise, with
    that gain instead of the 3-point difference's ``1 / (sqrt(2) dt)`` (stage two keeps the
    3-point difference's flow noise, ``PreparedLog.wind_flow_noise``); the smoother on them
    recovers a noisy synthetic flight's rates to 0.35 deg/s and its angles to 0.5 deg RMS
    (0.5 px uniform noise, 60 frames; the 3-point flows give 0.22 / 0.26 deg), with at least
    90% of every quantity's errors within 3 sigma."""
    from vgraph.datasets.synthetic import make_synthetic_log
    from vgraph.evaluate import evaluate
    from vgraph.flow import log_flows
    from vgraph.results import estimates_to_columns

    log = make_synthetic_log(n_frames=60, noise_px=0.5, seed=1)
    cam = log.camera
    params = GraphParameters(pixel_noise_px=0.3)
    three = prepare_log(log_flows(log), cam, params)
    seven = prepare_log(log_flows(log, 7), cam, params)
    dt = 1.0 / 30.0
    assert three.flow_gain is None
    assert seven.flow_gain == pytest.approx(0.7247 / (np.sqrt(2.0) * dt), rel=1e-3)
    assert seven.sigma_flow == pytest.approx(0.7247 * three.sigma_flow, rel=1e-3)
    for prepared in (three, seven):    # both say the same position noise, rad
        assert prepared.position_noise(prepared.sigma_flow) == pytest.approx(
            0.3 / prepared.focal_px, rel=1e-3)
    # stage two weighs both at the 3-point difference's flow noise
    assert three.wind_flow_noise(three.sigma_flow) == three.sigma_flow
    assert seven.wind_flow_noise(seven.sigma_flow) == pytest.approx(three.sigma_flow, rel=1e-3)
    ev = evaluate(estimates_to_columns(SmootherEstimator().estimate(log_flows(log, 7), cam)),
                  log.truth)
    for q in ("p", "q", "r"):
        assert np.rad2deg(ev[q]["rms"]) < 0.35, q
    for q in ("alpha", "beta"):
        assert np.rad2deg(ev[q]["rms"]) < 0.5, q
    assert all(ev[q]["within_3sigma"] >= 0.9 for q in ("p", "q", "r", "alpha", "beta"))


def test_the_logs_end_frames_carry_their_noise_and_no_acceleration_bias():
    """The first and last frames' flows are one-sided differences over three frames: the
    prepared log weighs them at their own noise (sqrt(13) = 3.6 times a central frame's), and
    the smoother's rates there are off by far less than the two-frame difference's
    acceleration error (``p' dt / 2``, here 1.6 deg/s at both ends: most of the rate error of
    a 2 s log in a hard roll), within 3 sigma (0.12 and 0.23 deg/s at sigmas of 0.29 and 0.11
    when written; with the two-frame differences and the walk alone, 1.5 and 2.1 deg/s at
    0.10 and 0.04)."""
    from vgraph.datasets.synthetic import make_synthetic_log
    from vgraph.flow import log_flows
    from vgraph.results import estimates_to_columns

    def omega(t):   # a hard, smooth roll: p' up to 94 deg/s^2
        return np.deg2rad([20.0 + 30.0 * np.sin(np.pi * t), 8.0 + 8.0 * np.cos(np.pi * t), -3.0])

    log = make_synthetic_log(n_frames=61, noise_px=0.1, noise="gaussian", seed=2,
                             omega_body=omega)
    flows = log_flows(log)
    prepared = prepare_log(flows, log.camera, GraphParameters())
    last = len(flows) - 1
    assert prepared.noise_scale(0) == pytest.approx(np.sqrt(13.0))
    assert prepared.noise_scale(last) == pytest.approx(np.sqrt(13.0))
    assert all(prepared.noise_scale(k) == 1.0 for k in range(1, last))
    est = estimates_to_columns(SmootherEstimator().estimate(flows, log.camera))
    t = log.truth["t_s"]
    p = np.asarray(log.truth["p_rad_s"])
    for k in (0, last):
        bias_two_frame = abs(np.gradient(p, t)[k]) * (t[1] - t[0]) / 2
        err = abs(est["p_rad_s"][k] - p[k])
        assert np.rad2deg(bias_two_frame) > 1.0
        assert err < bias_two_frame / 5, k
        assert err < 3 * est["sigma_p_rad_s"][k], k


def _three_rate_factor_error(factor, rng, dt):
    """``error(a, b, c)`` of a factor over W(0), W(1), W(2), after checking that its analytic
    Jacobians equal gtsam's numerical derivatives and that it is zero on rates linear in time
    over the steps ``dt[1]``, ``dt[2]``."""
    import gtsam
    from gtsam.symbol_shorthand import W
    from gtsam.utils.numerical_derivative import (numericalDerivative31, numericalDerivative32,
                                                  numericalDerivative33)

    def error(a, b, c):
        v = gtsam.Values()
        for k, x in enumerate((a, b, c)):
            v.insert(W(k), x)
        return factor.unwhitenedError(v)

    w = rng.normal(size=(3, 3))
    values = gtsam.Values()
    for k in range(3):
        values.insert(W(k), w[k])
    H = factor.linearize(values).jacobian()[0] * factor.noiseModel().sigmas()[0]
    for j, nd in enumerate((numericalDerivative31, numericalDerivative32, numericalDerivative33)):
        np.testing.assert_allclose(H[:, 3 * j:3 * j + 3], nd(error, *w), rtol=1e-6, atol=1e-8)
    slope, t = rng.normal(size=3), np.array([0.0, dt[1], dt[1] + dt[2]])
    np.testing.assert_allclose(error(*(0.1 + np.outer(t, slope))), 0.0, atol=1e-12)
    return error


def test_rate_slope_change_jacobians_and_its_sigma_under_the_walk():
    """The log's-end slope prior: analytic Jacobians equal gtsam's numerical derivatives, its
    residual is zero on rates linear in time (uneven steps), and its sigma is the spread the
    rates' random walk gives the residual (a seeded Monte Carlo)."""
    from types import SimpleNamespace

    from vgraph.graph.priors import rate_slope_change

    rng = np.random.default_rng(0)
    dt = np.array([0.033, 0.030, 0.036])
    log = SimpleNamespace(dt_s=dt, params=SimpleNamespace(rate_psd=3e-3))
    factor = rate_slope_change(2, log)
    error = _three_rate_factor_error(factor, rng, dt)
    steps = rng.normal(size=(4000, 2, 3)) * np.sqrt(3e-3 * dt[1:])[None, :, None]
    walks = np.concatenate([np.zeros((4000, 1, 3)), np.cumsum(steps, axis=1)], axis=1)
    r = np.array([error(*x) for x in walks])
    assert np.std(r) == pytest.approx(factor.noiseModel().sigmas()[0], rel=0.05)


def test_rate_acceleration_jacobians_and_its_sigma_under_a_walking_acceleration():
    """The slope prior: analytic Jacobians equal gtsam's numerical derivatives, its residual
    is zero on rates linear in time (uneven steps), its sigma is the spread an angular
    acceleration walking at ``rate_acceleration_psd`` gives the residual (a seeded Monte
    Carlo of the rates integrated finely), and its Huber kernel is at the set threshold."""
    from types import SimpleNamespace

    import gtsam

    from vgraph.graph.priors import rate_acceleration

    rng = np.random.default_rng(0)
    dt = np.array([0.033, 0.030, 0.036])
    psd = 0.05
    log = SimpleNamespace(dt_s=dt, acceleration_psd=np.full(3, psd),
                          params=GraphParameters(rate_acceleration_huber=np.inf))
    factor = rate_acceleration(2, log)
    error = _three_rate_factor_error(factor, rng, dt)
    # rates whose acceleration walks: sub-steps of h over the two intervals, one axis
    n_sub, runs = 60, 3000
    h = np.concatenate([np.full(n_sub, dt[1] / n_sub), np.full(n_sub, dt[2] / n_sub)])
    accel = np.cumsum(rng.normal(size=(runs, 2 * n_sub)) * np.sqrt(psd * h), axis=1)
    accel += rng.normal(size=(runs, 1))          # any starting acceleration: no effect
    rates = np.concatenate([np.zeros((runs, 1)), np.cumsum(accel * h, axis=1)], axis=1)
    r = np.array([error(*(np.full(3, x) for x in row[[0, n_sub, 2 * n_sub]]))[0]
                  for row in rates])
    assert np.std(r) == pytest.approx(factor.noiseModel().sigmas()[0], rel=0.06)
    huber = rate_acceleration(2, SimpleNamespace(dt_s=dt, acceleration_psd=np.full(3, psd),
                                                 params=GraphParameters(
                                                     rate_acceleration_huber=1.5)))
    assert isinstance(huber.noiseModel(), gtsam.noiseModel.Robust)


@pytest.mark.parametrize("name, value", [("rate_acceleration_psd", 0.0),
                                         ("rate_acceleration_psd", np.inf),
                                         ("rate_acceleration_psd", "fast"),
                                         ("rate_acceleration_huber", 0.0),
                                         ("rate_acceleration_huber", -1.0)])
def test_rate_acceleration_settings_are_checked(name, value):
    with pytest.raises(ValueError, match=f"GraphParameters.{name} must be"):
        GraphParameters(**{name: value})


def test_the_slope_prior_smooths_piecewise_linear_rates():
    """Rates linear in time but for two corners (a roll's onset and its end, 90 deg/s^2 and
    back, the F-16's kind), 0.5 px uniform noise, 90 frames: with the slope prior
    (``rate_acceleration_psd``) the smoother's rates are at most 0.8 times the walk's alone
    RMS on every axis, and still within 3 sigma at 90% of the frames."""
    from vgraph.datasets.synthetic import make_synthetic_log
    from vgraph.evaluate import evaluate
    from vgraph.flow import log_flows
    from vgraph.results import estimates_to_columns

    def omega(t):
        roll = np.clip(t - 0.8, 0.0, 0.6) - np.clip(t - 2.0, 0.0, 0.6)   # s: 0 .. 0.6 .. 0
        return np.array([np.deg2rad(2.0) + np.deg2rad(90.0) * roll,
                         np.deg2rad(3.0) + np.deg2rad(4.0) * t, np.deg2rad(-1.0 + 0.5 * t)])

    log = make_synthetic_log(n_frames=90, noise_px=0.5, seed=3, omega_body=omega)
    flows = log_flows(log)
    rms, within = {}, {}
    for psd in (None, 0.045):
        est = SmootherEstimator(rate_acceleration_psd=psd).estimate(flows, log.camera)
        ev = evaluate(estimates_to_columns(est), log.truth)
        rms[psd] = np.array([ev[q]["rms"] for q in ("p", "q", "r")])
        within[psd] = np.array([ev[q]["within_3sigma"] for q in ("p", "q", "r")])
    print(np.rad2deg(rms[None]), np.rad2deg(rms[0.045]), within[0.045])
    assert np.all(rms[0.045] < 0.8 * rms[None])
    assert np.all(within[0.045] >= 0.9)


def test_stencil_bends_are_the_stencils_average_minus_the_rates():
    """Zero for rates linear in time (every stencil's average is then the rate at the frame),
    ``dt^2 / 6`` times the second derivative for a quadratic at central frames, and none with
    ``stencil_rates`` on (the model has the average)."""
    from vgraph.datasets.synthetic import make_synthetic_log
    from vgraph.flow import log_flows
    from vgraph.graph.estimators import stencil_bends

    log = make_synthetic_log(n_frames=12, n_points=60)
    flows = log_flows(log)
    prepared = prepare_log(flows, log.camera, GraphParameters(pixel_noise_px=0.3))
    t = np.array([f.t_s for f in flows])
    line = [(np.array([0.1, -0.2, 0.05]) + np.array([0.3, 0.1, -0.2]) * tk, None, None)
            for tk in t]
    np.testing.assert_allclose(stencil_bends(prepared, line), 0.0, atol=1e-15)
    a = np.array([2.0, -1.0, 0.5])     # rad/s^3
    quad = [(a * tk ** 2, None, None) for tk in t]
    bends = stencil_bends(prepared, quad)
    dt = t[1] - t[0]
    d = a * 2.0 * dt ** 2 / 6          # omega'' = 2 a
    for k in range(1, len(t) - 1):
        np.testing.assert_allclose(bends[k], np.outer(d, d), rtol=1e-6, atol=1e-18)
    assert np.all(bends[0].diagonal() > 0)      # one-sided: the average of a quadratic
    on = prepare_log(flows, log.camera, GraphParameters(pixel_noise_px=0.3, stencil_rates=True))
    assert np.all(stencil_bends(on, quad) == 0.0)


def test_rate_sigmas_cover_a_rolls_onset():
    """A roll that starts within a frame (p from 0 at 240 deg/s^2): the frame at its onset
    measures the rates' average over its stencil, 2 deg/s from the rate there, where the flow's
    noise alone gives a sigma of 0.05 deg/s (z 40). The bend term, from the estimates' own
    stencil average, brings it to z 3.1 when written (the smoothed estimates round the corner,
    so the term sees a third of it); the estimates are unchanged."""
    from vgraph.datasets.synthetic import make_synthetic_log
    from vgraph.flow import log_flows
    from vgraph.graph.estimators import stencil_bends
    from vgraph.results import estimates_to_columns

    def omega(t):
        return np.deg2rad([240.0 * max(t - 0.5, 0.0), 3.0, -2.0])

    log = make_synthetic_log(n_frames=31, noise_px=0.1, noise="gaussian", seed=3,
                             omega_body=omega, substeps=60)
    flows = log_flows(log)
    est = estimates_to_columns(SmootherEstimator().estimate(flows, log.camera))
    p = np.asarray(log.truth["p_rad_s"])
    err = np.abs(est["p_rad_s"] - p)
    k = int(np.argmax(err))
    assert abs(log.truth["t_s"][k] - 0.5) < 0.04 and np.rad2deg(err[k]) > 1.0   # the onset
    rates = [(np.array([est[f"{a}_rad_s"][j] for a in "pqr"]), None, None)
             for j in range(len(flows))]
    bend = stencil_bends(prepare_log(flows, log.camera, GraphParameters()), rates)[k, 0, 0]
    flow_only = np.sqrt(est["sigma_p_rad_s"][k] ** 2 - bend)
    assert err[k] / flow_only > 20.0
    assert err[k] / est["sigma_p_rad_s"][k] < 3.5
