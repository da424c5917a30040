"""The J3 factor-graph smoother against the per-frame J3 solve on the paper's simulated F-16 flight.

One simulation (the ``paper`` scenario, 20 s, 601 frames) is shared by every test of the module;
its log is made noise-free and with the paper's uniform +-0.5 px pixel noise (seed 0).

RMS over frames, SI units inside (tolerances quoted in deg/s and deg for readability). Rates count
over every frame (the per-frame solve keeps its rates on ``no_parallax`` frames). Alpha and beta
count where an estimate is finite: every frame for the smoother; for the per-frame solve only its
frames with status ``ok`` (``no_parallax`` frames carry NaN angles), and with noise the smoother is
compared with it on exactly those frames.
"""
import numpy as np
import pytest

from vgraph.datasets.simulate import simulate_logs
from vgraph.flow import log_flows
from vgraph.frame import solve_log
from vgraph.graph import SmootherEstimator
from vgraph.results import estimates_to_columns

RATES = ("p_rad_s", "q_rad_s", "r_rad_s")
ANGLES = ("alpha_rad", "beta_rad")


@pytest.fixture(scope="module")
def flight():
    """{noise_px: (flows, camera, truth)} for noise-free and 0.5 px logs of one simulation."""
    _, logs = simulate_logs("paper", (0.0, 0.5), seed=0)
    return {noise: (log_flows(log), log.camera, log.truth)
            for noise, log in zip((0.0, 0.5), logs)}


@pytest.fixture(scope="module")
def estimates(flight):
    """{(noise_px, "j3" | "smoother"): estimate columns}, each computed once."""
    out = {}
    for noise, (flows, camera, _) in flight.items():
        out[noise, "j3"] = estimates_to_columns(solve_log(flows, camera, "j3"))
        out[noise, "smoother"] = estimates_to_columns(SmootherEstimator().estimate(flows, camera))
    return out


def _errors(columns, truth, name):
    return columns[name] - np.interp(columns["t_s"], truth["t_s"], truth[name])


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def _rms_deg(columns, truth, name, mask=None):
    e = _errors(columns, truth, name)
    use = np.isfinite(e) if mask is None else np.isfinite(e) & mask
    assert use.sum() > 0, f"no finite {name} estimate"
    return np.rad2deg(_rms(e[use]))


@pytest.mark.parametrize("method", ["j3", "smoother"])
def test_noise_free_recovery(flight, estimates, method):
    """Noise-free: both recover p, q, r to RMS 0.15, 0.06, 0.03 deg/s and alpha, beta to RMS
    0.1 deg (measured: 0.072, 0.026, 0.008 deg/s; J3 0.024, 0.047 deg, smoother 0.03, 0.03 deg);
    every frame has finite rates and every J3 frame has status ok."""
    _, _, truth = flight[0.0]
    c = estimates[0.0, method]
    assert np.all(np.isfinite(np.column_stack([c[n] for n in RATES])))
    if method == "j3":
        assert np.all(c["status"] == "ok")
    for name, tol in zip(RATES, (0.15, 0.06, 0.03)):
        assert _rms_deg(c, truth, name) < tol, name
    for name in ANGLES:
        assert _rms_deg(c, truth, name) < 0.1, name


def test_noise_free_smoother_as_accurate_as_per_frame(flight, estimates):
    """Noise-free, the smoother's rate RMS is within 5% of the per-frame J3's on each axis (its
    priors must not lag the manoeuvre; with the estimated pixel noise it reduces to the frames)."""
    _, _, truth = flight[0.0]
    for name in RATES:
        assert (_rms_deg(estimates[0.0, "smoother"], truth, name)
                <= 1.05 * _rms_deg(estimates[0.0, "j3"], truth, name)), name


def test_noisy_smoother_beats_per_frame(flight, estimates):
    """0.5 px noise: the smoother's RMS is below the per-frame J3's on p, q, r (every frame) and
    on alpha, beta over the frames where J3 reports them (status ok) and the smoother does too.
    Measured: rates 0.195, 0.197, 0.126 vs 0.242, 0.351, 0.182 deg/s; alpha, beta 0.50, 0.59 vs
    2.52, 1.83 deg."""
    _, _, truth = flight[0.5]
    j3, sm = estimates[0.5, "j3"], estimates[0.5, "smoother"]
    for name in RATES:
        assert _rms_deg(sm, truth, name) < _rms_deg(j3, truth, name), name
    reported = j3["status"] == "ok"
    assert reported.sum() >= 50  # enough frames for the comparison to mean something
    for name in ANGLES:
        assert (_rms_deg(sm, truth, name, reported)
                < _rms_deg(j3, truth, name, reported)), name


def test_noisy_rate_sigmas_cover_roll_and_yaw(flight, estimates):
    """0.5 px noise: the smoother's p and r sigmas are about right (RMS of error / sigma 0.5-2;
    measured 1.14, 1.29), and every sigma is finite and positive."""
    _, _, truth = flight[0.5]
    sm = estimates[0.5, "smoother"]
    for name, sig in (("p_rad_s", "sigma_p_rad_s"), ("r_rad_s", "sigma_r_rad_s")):
        s = sm[sig]
        assert np.all(np.isfinite(s) & (s > 0))
        assert 0.5 < _rms(_errors(sm, truth, name) / s) < 2.0, name


def test_noisy_wind_angle_sigmas_are_honest(flight, estimates):
    """0.5 px noise: with the long-baseline chords the smoother gives alpha and beta on nearly
    every frame, clutter-only stretches included (measured 597 of 601; the instantaneous graph
    alone: 258), flags the rest ``no_parallax`` (NaN angles, rates kept), and its alpha, beta
    sigmas match the errors (RMS of error / sigma 0.5-2.5, measured 1.22, 1.28; the 3-sigma band
    covers >= 85% of frames, measured 98%, 98%) and its RMS beats J3's on J3's own ok frames
    (measured 0.74, 0.83 deg over all frames vs 2.52, 1.83)."""
    _, _, truth = flight[0.5]
    j3, sm = estimates[0.5, "j3"], estimates[0.5, "smoother"]
    flagged = sm["status"] == "no_parallax"
    assert flagged.sum() <= 0.05 * len(flagged)
    assert np.all(np.isnan(sm["alpha_rad"][flagged])) and np.all(np.isfinite(sm["p_rad_s"]))
    assert np.all(estimates[0.0, "smoother"]["status"] == "ok")
    ok = sm["status"] == "ok"
    reported = j3["status"] == "ok"
    for name in ANGLES:
        z = _errors(sm, truth, name)[ok] / sm["sigma_" + name][ok]
        assert 0.5 < _rms(z) < 2.5, name
        assert np.mean(np.abs(z) < 3.0) >= 0.85, name
        assert _rms_deg(sm, truth, name, ok) < _rms_deg(j3, truth, name, reported), name
