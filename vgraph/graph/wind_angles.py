"""Stage two: angle of attack and sideslip per frame, with stage one's rates held fixed.

Per frame a ``Vector2`` key ``A(k) = (alpha, beta)``, rad. Stage one's rotational flow is
removed; the features of largest translational flow (the paper's parallax step, Eqs. 27-30),
and at least ``min_parallax_snr`` times its sigma, give flow-line factors. Each feature's sigma
includes stage one's rate uncertainty (``sigma_flow^2 + h_i C_omega h_i^T``, ``C_omega`` the
rates' marginal covariance); that error is common to a frame's features, so the reported angle
covariance adds its effect on the angles (:meth:`WindAngleStage.rate_term`) to the graph's
marginal.
"""
from dataclasses import replace

import gtsam
import numpy as np
from gtsam.symbol_shorthand import A

from vgraph.factors import gtsam_factors as gf
from vgraph.factors.foe_residual import translational_flow_estimate
from vgraph.frame import fit_foe
from vgraph.results import Status

from .initial import direction_of_wind_angles, nominal_direction, wind_angles_of_direction
from .priors import angle_walk, chain_start


def wind_features(frame, params, omega_body):
    """Stage two's features and a linear direction fit from them.

    Returns
    -------
    (mu, nu, mu_T, nu_T) : arrays, shape (M,)
        The ``max_wind_features`` features of largest translational flow (parallax), with the
        rotational flow of ``omega_body`` removed.
    t_fit : array, shape (3,) or None
        ``vgraph.frame.parallax.fit_foe``'s inverse-variance direction (paper camera axes), if the
        fit succeeds.
    """
    f = frame.flow
    mu_T, nu_T, _ = translational_flow_estimate(f.mu, f.nu, f.mu_dot, f.nu_dot,
                                                frame.R_body_paper.T @ omega_body)
    keep = params.max_wind_features
    t_fit, info = fit_foe(f.mu, f.nu, mu_T, nu_T, keep=min(keep, len(f)),
                          weight="inverse_variance")
    order = info["index"]
    if info["status"] != Status.OK:
        t_fit = None
    if len(order) == 0:
        order = np.argsort(-np.hypot(mu_T, nu_T), kind="stable")[:keep]
        t_fit = None
    return (f.mu[order], f.nu[order], mu_T[order], nu_T[order]), t_fit


def wind_sigmas(R_body_paper, sigma_flow, features, t_ref, rate_cov):
    """Per-feature sigma of stage two's whitened residuals, 1/s (``sigma_flow`` itself without
    a finite rate covariance ``rate_cov``, 3x3 body axes)."""
    if rate_cov is not None and np.all(np.isfinite(rate_cov)):
        R = R_body_paper
        return gf.wind_feature_sigmas(*features, t_ref, sigma_flow, R.T @ rate_cov @ R)
    return sigma_flow


def parallax_features(R_body_paper, params, sigma_flow, features, t_ref, rate_cov):
    """The features whose translational flow exceeds ``min_parallax_snr`` times its sigma, and
    their sigmas (:func:`wind_sigmas`; a float without a rate covariance)."""
    sigma = wind_sigmas(R_body_paper, sigma_flow, features, t_ref, rate_cov)
    keep = np.hypot(features[2], features[3]) >= params.min_parallax_snr * sigma
    return tuple(x[keep] for x in features), (sigma[keep] if np.ndim(sigma) else sigma)


def wind_factors(frame, params, sigma_flow, features, t_ref, whitened_sigma):
    """Stage-two feature factors of one frame (list).

    ``whitened_sigma``: the whitened residuals' sigma (:func:`wind_sigmas`: with stage one's
    rate covariance, each feature's includes what the removed rotational flow's error adds to
    its residual); the raw residual uses one sigma per frame at ``t_ref`` instead.
    """
    R = frame.R_body_paper
    mu, nu, mu_T, nu_T = features
    sigma = (whitened_sigma if params.whitened
             else gf.raw_residual_sigma(mu, nu, t_ref, sigma_flow))
    if params.layout == "frame":
        return [gf.wind_angle_frame_factor(A(frame.k), mu, nu, mu_T, nu_T, R, sigma,
                                           params.robust_kernel, params.robust_threshold,
                                           params.whitened)]
    sigma = np.broadcast_to(sigma, mu.shape)
    return [gf.wind_angle_factor(A(frame.k), mu[i], nu[i], mu_T[i], nu_T[i], R,
                                 gf.noise_model(float(sigma[i]), params.robust_kernel,
                                                params.robust_threshold), params.whitened)
            for i in range(len(mu))]


class WindAngleStage:
    """Builds stage two's factors and initial values frame by frame, in frame order.

    Parameters
    ----------
    log : vgraph.graph.prepare.PreparedLog

    Attributes
    ----------
    previous : array, shape (2,)
        Initial angles of a frame without features: the last frame's initial angles, or its
        estimate once :meth:`update_previous` has been called.
    parallax : set of int
        Frames with flow-line factors.
    fits : dict
        ``k -> (features, per-feature sigma, rate covariance)`` of the frames with flow-line
        factors and a finite rate covariance, for :meth:`rate_term`.
    """

    def __init__(self, log):
        self.log = log
        R = log.R_body_paper
        self.previous = wind_angles_of_direction(nominal_direction(R), R)
        self.fits = {}
        self.parallax = set()

    def frame(self, k, sigma_flow, omega_body, t_cam, rate_cov=None, tracks=None):
        """(graph, values, keys) adding frame ``k`` with stage one's rates and direction.

        ``tracks``: if given, a function of the frame's track ids (N,) giving the mask of those
        stage two may use (the causal screening's tested tracks).

        ``sigma_flow``: flow noise, 1/s; ``rate_cov``: the rates' marginal covariance (3x3,
        body axes), or None to ignore it. The initial angles come from the parallax step's
        linear fit if there is one, else from stage one's direction ``t_cam`` (None for a
        prior-only frame: :attr:`previous`).
        """
        log, frame = self.log, self.log.frames[k]
        sigma_flow = sigma_flow * log.wind_noise_scale(k)
        if tracks is not None and frame.ok:
            frame = replace(frame, flow=frame.flow.subset(tracks(frame.flow.track_id)))
        p, R = log.params, log.R_body_paper
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        features, t_fit = wind_features(frame, p, omega_body) if frame.ok else (None, None)
        if t_fit is not None and t_cam is not None and np.dot(t_fit, t_cam) < 0.9:
            t_fit = None  # a poor linear fit (e.g. an outlier line): keep stage one's direction
        t0 = t_fit if t_fit is not None else t_cam
        a0 = wind_angles_of_direction(t0, R) if t0 is not None else self.previous
        values.insert(A(k), a0)
        graph.add(chain_start(A(k), a0, p.initial_angle_sigma) if k == 0
                  else angle_walk(k, log))
        if frame.ok:
            t_ref = t0 if t0 is not None else R.T @ direction_of_wind_angles(a0)
            features, sigma = parallax_features(R, p, sigma_flow, features, t_ref, rate_cov)
        if frame.ok and len(features[0]) >= p.min_wind_features:
            self.parallax.add(k)
            for factor in wind_factors(frame, p, sigma_flow, features, t_ref, sigma):
                graph.add(factor)
            if rate_cov is not None and np.all(np.isfinite(rate_cov)):
                self.fits[k] = (features, sigma, rate_cov)
        self.previous = a0
        return graph, values, [A(k)]

    def update_previous(self, angles):
        """Next prior-only frame's initial angles: the latest estimate."""
        self.previous = np.asarray(angles, float)

    def rate_term(self, k, angles, graph_cov=None):
        """Covariance (2x2, rad^2) the error of stage one's rates adds to frame ``k``'s angles.

        The rates' error ``d`` is common to all of a frame's features (their per-feature sigmas
        only count its share of each residual, as if independent): it shifts the frame's
        flow-line fit by ``G d`` (:func:`vgraph.factors.gtsam_factors.wind_angle_rate_sensitivity`).
        The graph's angles move by the fit's share of their information: ``S G d`` with
        ``S = graph_cov I_f`` (``I_f`` the frame's flow-line information, from the same
        function), hence ``S G C_omega G^T S^T``. Where the frame's own factors alone place
        its angles (``graph_cov = I_f^-1``) that is ``G C_omega G^T``; where chords and the
        angle walk carry them, less (the full term there made alpha and beta sigmas 1.5-2x
        their errors: docs/tuning.md, "The default smoother's sigmas on the suite").
        ``graph_cov`` None: the full term. Zero for frames without features or covariance.
        """
        if k not in self.fits:
            return np.zeros((2, 2))
        features, sigma, cov = self.fits[k]
        p, R = self.log.params, self.log.R_body_paper
        G, info = gf.wind_angle_rate_sensitivity(*features, R, angles, sigma, p.robust_kernel,
                                                 p.robust_threshold, return_information=True)
        if graph_cov is not None:
            G = graph_cov @ info @ G
        return G @ cov @ G.T

    def angle_covariance(self, k, angles, graph_cov):
        """Frame ``k``'s angle covariance (2x2, rad^2): the graph's marginal ``graph_cov`` plus
        :meth:`rate_term` at its share of the angles' information."""
        return graph_cov + self.rate_term(k, angles, graph_cov)

    def forget(self, k):
        """Drop frame ``k``'s stored fit (a causal run reports each frame once, then needs it no
        more)."""
        self.fits.pop(k, None)
