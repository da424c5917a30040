"""Flow noise from the data: the sigma that weighs every feature factor against the priors.

A tracker's pixel noise ``sigma_px`` gives, by central differences, the flow noise
``sigma_flow = sigma_px / (f sqrt(2) dt)`` (1/s), the whitened residual's sigma. Estimated from
the log itself, the priors weigh against the data only as much as the data deserve: on
noise-free flow the smoother reduces to the per-frame solve, and with noise it smooths.
"""
import numpy as np

from vgraph.factors.foe_residual import foe_residual

from .initial import refined_guess
from .parameters import FALLBACK_PIXEL_NOISE_PX, MIN_PIXEL_NOISE_PX, NOISE_SAMPLE_FRAMES


def pixels_per_flow(focal_px, dt_s, flow_gain=None):
    """Pixels of track noise per unit (1/s) of flow noise: ``f sqrt(2) dt`` for 3-point
    central differences, ``f / flow_gain`` for flows that say their gain
    (:attr:`vgraph.flow.FrameFlow.flow_gain`, 1/s)."""
    return focal_px * np.sqrt(2.0) * dt_s if flow_gain is None else focal_px / flow_gain


def frame_noise_scale(frame_gain, log_gain, dt_s):
    """A frame's flow noise per unit of its log's: ``frame_gain / log_gain`` (1/s each,
    :attr:`vgraph.flow.FrameFlow.flow_gain`; None: the 3-point central difference's,
    ``1 / (sqrt(2) dt_s)``). Exactly 1 where the two are the same."""
    if frame_gain == log_gain:
        return 1.0
    central = 1.0 / (np.sqrt(2.0) * dt_s)
    return ((central if frame_gain is None else frame_gain)
            / (central if log_gain is None else log_gain))


def robust_sigma(residuals, dof):
    """Gaussian-equivalent sigma of residuals, ``1.4826 median |e|`` (unmoved by a few outlier
    tracks), inflated by ``sqrt(N / dof)`` for the fitted unknowns.

    Parameters
    ----------
    residuals : list of arrays
    dof : float
        Residuals less fitted unknowns (floored at 1).
    """
    e = np.concatenate(residuals)
    return 1.4826 * float(np.median(np.abs(e))) * np.sqrt(len(e) / max(dof, 1.0))


def estimated_flow_noise(frames, px_per_flow, params, scales=None):
    """Flow noise (1/s) from the data: the robust spread of the whitened Eq. 38 residuals at the
    per-frame J3 solutions of up to :data:`NOISE_SAMPLE_FRAMES` frames spread over ``frames``.

    :func:`robust_sigma` with five fitted unknowns per frame, floored at
    :data:`MIN_PIXEL_NOISE_PX`; then measured again after refitting those frames with the robust
    whitened cost at that sigma (J3's least squares is pulled by outlier tracks, which inflates
    its residuals). With no frame solved: :data:`FALLBACK_PIXEL_NOISE_PX`.

    Parameters
    ----------
    frames : sequence of vgraph.graph.prepare.PreparedFrame
    px_per_flow : float
        Pixels of track noise per unit (1/s) of flow noise (:func:`pixels_per_flow`).
    params : GraphParameters
    scales : sequence of float, optional
        Per frame, its flow noise per unit of the log's (:func:`frame_noise_scale`; default
        1): its residuals are divided by it.

    Returns
    -------
    float
        Flow noise, 1/s.
    """
    scales = [1.0] * len(frames) if scales is None else list(scales)
    usable = [(f, s) for f, s in zip(frames, scales) if f.ok and len(f.flow) > 10]
    pick = np.unique(np.linspace(0, len(usable) - 1, min(NOISE_SAMPLE_FRAMES, len(usable)))
                     .round().astype(int)) if usable else []
    residuals, solved, dof = [], [], 0.0
    for i in pick:
        frame, scale = usable[i]
        guess = frame.j3_guess
        if guess is None:
            continue
        f, R = frame.flow, frame.R_body_paper
        e = foe_residual(f.mu, f.nu, f.mu_dot, f.nu_dot, R.T @ guess[0], guess[1], whiten=True)
        residuals.append(e if scale == 1.0 else e / scale)
        solved.append((frame, guess, scale))
        dof += len(e) - 5.0
    if not residuals:
        return FALLBACK_PIXEL_NOISE_PX / px_per_flow
    floor = MIN_PIXEL_NOISE_PX / px_per_flow
    sigma = max(robust_sigma(residuals, dof), floor)
    residuals = []
    for (frame, guess, scale) in solved:
        omega, t = refined_guess(frame, sigma * scale, params, *guess)
        f, R = frame.flow, frame.R_body_paper
        e = foe_residual(f.mu, f.nu, f.mu_dot, f.nu_dot, R.T @ omega, t, whiten=True)
        residuals.append(e if scale == 1.0 else e / scale)
    return max(robust_sigma(residuals, dof), floor)


class CausalFlowNoise:
    """The flow noise a causal run may use at each frame, owned by that run.

    With ``pixel_noise_px`` given: that. Otherwise the log's fallback
    (:data:`FALLBACK_PIXEL_NOISE_PX`) until the frames of the first ``warmup_s`` seconds have
    arrived, then :func:`estimated_flow_noise` of those frames alone, kept for the rest of the run.

    Parameters
    ----------
    log : vgraph.graph.prepare.PreparedLog
        Prepared with ``causal=True``.
    warmup_s : float
    """

    def __init__(self, log, warmup_s):
        self.log = log
        self.warmup_s = warmup_s
        self.sigma_flow = log.sigma_flow
        self.pending = log.params.pixel_noise_px is None

    def at(self, k):
        """Flow noise (1/s) for frame ``k``, the frames being taken in order."""
        frames = self.log.frames
        if self.pending and frames[k].t_s - frames[0].t_s >= self.warmup_s:
            self.sigma_flow = self.estimated_until(k)
            self.pending = False
        return self.sigma_flow

    def estimated_until(self, k):
        """:func:`estimated_flow_noise` of frames ``0..k`` only, at their own median interval."""
        log = self.log
        t = np.array([f.t_s for f in log.frames[:k + 1]])
        dt = float(np.median(np.diff(t))) if k > 0 else float(log.dt_s[0])
        return estimated_flow_noise(log.frames[:k + 1],
                                    pixels_per_flow(log.focal_px, dt, log.flow_gain), log.params,
                                    scales=[log.noise_scale(j) for j in range(k + 1)])
