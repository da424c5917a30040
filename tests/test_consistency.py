"""The fixed-lag window's answer checked against the frame alone (vgraph.graph.consistency)."""
import numpy as np

from vgraph.factors.frames import velocity_direction_from_wind_angles
from vgraph.flow import log_flows
from vgraph.graph import GraphParameters
from vgraph.graph.consistency import (DISAGREEMENT_CHI2, frame_disagreement, largest,
                                      offline_disagreement, widened)
from vgraph.graph.initial import wind_angles_of_direction
from vgraph.graph.prepare import prepare_log
from vgraph.results import FrameEstimate


def _frame(synthetic_log, k=10):
    log = synthetic_log(n_frames=21, n_points=200, noise_px=0.5, seed=3)
    params = GraphParameters()
    prepared = prepare_log(log_flows(log), log.camera, params)
    t = prepared.frames[k].flow.t_s
    omega = log.omega_body(t)
    v = log.velocity_body(t)
    t_cam = log.camera.R_body_paper.T @ (v / np.linalg.norm(v))
    return prepared, prepared.frames[k], params, omega, t_cam


def test_the_truth_agrees_with_its_frame(synthetic_log):
    prepared, frame, params, omega, t_cam = _frame(synthetic_log)
    assert frame_disagreement(frame, prepared.sigma_flow, params, omega, t_cam) is None


def test_a_window_off_by_a_rate_is_told_how_far(synthetic_log):
    prepared, frame, params, omega, t_cam = _frame(synthetic_log)
    off = omega + np.array([0.0, 0.05, 0.0])   # 2.9 deg/s in q: far beyond the frame's noise
    d_omega, d_angles = frame_disagreement(frame, prepared.sigma_flow, params, off, t_cam)
    np.testing.assert_allclose(d_omega, [0.0, -0.05, 0.0], atol=0.01)
    assert np.all(np.abs(d_angles) < np.deg2rad(3.0))
    assert DISAGREEMENT_CHI2 > 20.0


def test_widening_is_in_quadrature_by_the_largest():
    est = FrameEstimate(t_s=0.0, omega=np.zeros(3), alpha=0.0, beta=0.0,
                        sigma_omega=np.array([0.03, 0.04, 0.0]), sigma_alpha=0.3,
                        sigma_beta=np.nan)
    d = largest([(np.array([0.04, -0.03, 0.0]), np.array([-0.4, 0.1])),
                 (np.array([0.0, 0.01, 0.02]), np.array([0.1, 0.2]))])
    np.testing.assert_allclose(d[0], [0.04, 0.03, 0.02])
    np.testing.assert_allclose(d[1], [0.4, 0.2])
    w = widened(est, d)
    np.testing.assert_allclose(w.sigma_omega, [0.05, 0.05, 0.02])
    assert np.isclose(w.sigma_alpha, 0.5) and np.isnan(w.sigma_beta)
    assert w.omega is est.omega and w.status == est.status


def test_an_offline_direction_the_frame_rejects_is_told_how_far(synthetic_log):
    """Reported angles 20 deg off in alpha at the true rates and stage-one direction (as a bent
    chord would leave them): the frame alone puts alpha back to within a few degrees of the
    truth, so the difference is about -20 deg in alpha; the truth itself passes, and so does a
    frame without reported angles."""
    prepared, frame, params, omega, t_cam = _frame(synthetic_log)
    truth = wind_angles_of_direction(t_cam, frame.R_body_paper)
    sigma = prepared.sigma_flow
    assert offline_disagreement(frame, sigma, params, omega, t_cam, truth) is None
    assert offline_disagreement(frame, sigma, params, omega, t_cam, (np.nan, np.nan)) is None
    assert offline_disagreement(frame, sigma, params, omega, None, truth) is None
    bent = (truth[0] + np.deg2rad(20.0), truth[1])
    d_omega, d_angles = offline_disagreement(frame, sigma, params, omega, t_cam, bent)
    assert abs(d_angles[0] + np.deg2rad(20.0)) < np.deg2rad(3.0)
    assert abs(d_angles[1]) < np.deg2rad(3.0)
    assert np.all(np.abs(d_omega) < 0.01)
