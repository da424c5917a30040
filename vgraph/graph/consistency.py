"""A graph's answer against the frame's own evidence.

The fixed-lag smoother carries its window's solution into each new frame. Where parallax was
weak it may carry the second valley of Eq. 38 (pitch rate traded against the direction) into
frames whose own features say otherwise: on the noisy paper flight q is 0.6 deg/s and alpha
7-9 deg off for 3 s after the city reappears, at 15 sigma. The window cannot jump back (its
older frames are marginalised at the old point), so the frame says how far its answer may be
off: where the frame solved alone (under stage one's robust cost, from the window's answer
pitched up and down by the valley step and from the per-frame J3 solve) explains its features
better by more than :data:`DISAGREEMENT_CHI2`, the difference between the two solutions is
added to the reported covariance (docs/tuning.md, "Fixed-lag valleys"). The offline modes
check their frames likewise where stage two's direction, drawn from the chords, scores worse on
the frame than stage one's (:func:`offline_disagreement`).
"""
from dataclasses import replace

import numpy as np

from .initial import (direction_of_wind_angles, frame_losses, refined_guess,
                      refined_guesses, wind_angles_of_direction)
from .parameters import DEFAULT_VALLEY_SEARCH_DEG

#: Chi-square (twice the robust loss) by which the frame alone must beat the window's answer
#: on the frame's own features: the 0.999 quantile of chi-square with 5 degrees of freedom
#: (the frame's rates and direction), so a consistent window is flagged once in 1,000 frames.
DISAGREEMENT_CHI2 = 20.52
#: The frame alone is solved from the window's answer pitched up and down by the offline
#: valley search's step (the second valley lies about there), and from its J3 solve.
VALLEY_STEP_RAD = float(np.deg2rad(DEFAULT_VALLEY_SEARCH_DEG))


def frame_disagreement(frame, sigma_flow, params, omega_body, t_cam):
    """How far the window's (omega_body, t_cam) lies from what the frame alone says, or None.

    Parameters
    ----------
    frame : vgraph.graph.prepare.PreparedFrame
    sigma_flow : float
        Flow noise, 1/s.
    params : vgraph.graph.GraphParameters
    omega_body : array, shape (3,)
        The window's rates, body axes, rad/s.
    t_cam : array, shape (3,)
        The window's translation direction, paper camera axes (unit).

    Returns
    -------
    None, or (d_omega, d_angles)
        ``d_omega`` (3,), rad/s, body axes, and ``d_angles`` (2,), rad (alpha, beta): the frame
        alone's solution minus the window's, where it beats the window's by more than
        :data:`DISAGREEMENT_CHI2` on the frame's features.
    """
    if not frame.ok:
        return None
    R = frame.R_body_paper
    alpha, beta = wind_angles_of_direction(t_cam, R)
    # the two pitched starts share the rates: solved together (the same bytes as one by one)
    solved = refined_guesses(frame, sigma_flow, params, omega_body,
                             [R.T @ direction_of_wind_angles((alpha + s, beta))
                              for s in (VALLEY_STEP_RAD, -VALLEY_STEP_RAD)])
    if frame.j3_guess is not None:
        solved.append(refined_guess(frame, sigma_flow, params, *frame.j3_guess))
    own = 2.0 * float(np.sum(frame_losses(frame, sigma_flow, params, omega_body, t_cam)))
    best = None
    for omega_f, t_f in solved:
        cost = 2.0 * float(np.sum(frame_losses(frame, sigma_flow, params, omega_f, t_f)))
        if best is None or cost < best[0]:
            best = (cost, omega_f, t_f)
    alone, omega_f, t_f = best
    if not own - alone > DISAGREEMENT_CHI2:
        return None
    if np.dot(t_f, t_cam) < 0:
        t_f = -t_f  # Eq. 38 cannot tell t from -t: compare like with like
    d_angles = wind_angles_of_direction(t_f, R) - wind_angles_of_direction(t_cam, R)
    return np.asarray(omega_f - omega_body, float), (d_angles + np.pi) % (2 * np.pi) - np.pi


def largest(disagreements):
    """Per component, the largest magnitude of several ``(d_omega, d_angles)``."""
    items = list(disagreements)
    return (np.max([np.abs(d[0]) for d in items], axis=0),
            np.max([np.abs(d[1]) for d in items], axis=0))


def widened(estimate, disagreement):
    """``estimate`` (a FrameEstimate) with each sigma widened by the disagreement, in
    quadrature: ``sqrt(sigma^2 + d^2)`` per rate and angle."""
    d_omega, d_angles = disagreement
    return replace(estimate,
                   sigma_omega=np.hypot(estimate.sigma_omega, d_omega),
                   sigma_alpha=float(np.hypot(estimate.sigma_alpha, d_angles[0])),
                   sigma_beta=float(np.hypot(estimate.sigma_beta, d_angles[1])))


def offline_disagreement(frame, sigma_flow, params, omega_body, t_stage_one, angles):
    """How far an offline answer lies from what the frame alone says, or None.

    Stage two's alpha and beta draw on the chords over 1.5 s, which can carry a direction the
    frame's own flow rejects (tracks that slide together bend a chord by 10 deg at a sigma below
    1 deg: docs/tuning.md, "The offline smoother against its frames"). The frame's features at
    stage one's rates are scored at the reported direction and at stage one's; only where the
    reported one is worse by more than :data:`DISAGREEMENT_CHI2` is the frame solved alone
    (:func:`frame_disagreement`, at the reported direction), so most frames cost two residual
    evaluations.

    Parameters
    ----------
    frame, sigma_flow, params
        As :func:`frame_disagreement`.
    omega_body : array, shape (3,)
        Stage one's rates, body axes, rad/s.
    t_stage_one : array, shape (3,) or None
        Stage one's translation direction, paper camera axes (unit).
    angles : (float, float)
        The reported alpha and beta, rad (NaN: none reported).

    Returns
    -------
    None, or (d_omega, d_angles)
        As :func:`frame_disagreement`.
    """
    if t_stage_one is None or not frame.ok or not np.all(np.isfinite(angles)):
        return None
    R = frame.R_body_paper
    t_reported = R.T @ direction_of_wind_angles(angles)
    if np.dot(t_reported, t_stage_one) < 0:
        t_reported = -t_reported  # Eq. 38 cannot tell t from -t
    gap = 2.0 * float(np.sum(frame_losses(frame, sigma_flow, params, omega_body, t_reported))
                      - np.sum(frame_losses(frame, sigma_flow, params, omega_body, t_stage_one)))
    if not gap > DISAGREEMENT_CHI2:
        return None
    return frame_disagreement(frame, sigma_flow, params, omega_body, t_reported)
