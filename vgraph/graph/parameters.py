"""Parameters of the factor-graph estimators, and the fixed numbers behind them.

Every default was chosen by measurement on the simulated flights and synthetic logs; the figures
and the commands that give them are in docs/tuning.md#factor-graph.
"""
from dataclasses import dataclass

import numpy as np

from vgraph.factors.gtsam_factors import ROBUST_KERNELS
from vgraph.frame import MAX_WIND_SIGMA_RAD

#: Factor layouts: one numpy-vectorised factor per frame, or one ``CustomFactor`` per feature.
LAYOUTS = ("frame", "feature")

#: A frame's initial guess is refined alone when the median robust loss of its features exceeds
#: this (about 0.23 at the optimum): a median, so a few outlier tracks do not trigger it.
REFINE_MEDIAN_LOSS = 2.0
#: Frames, spread over the log, whose per-frame J3 residuals give the flow noise when
#: ``pixel_noise_px`` is None.
NOISE_SAMPLE_FRAMES = 40
#: Floor of the estimated track noise, px: noise-free flow still carries the central
#: differences' truncation error, and a zero sigma would make the priors irrelevant.
MIN_PIXEL_NOISE_PX = 0.01
#: Track noise assumed where it cannot be estimated (no frame solved; the causal fixed-lag
#: smoother before its warm-up ends), px.
FALLBACK_PIXEL_NOISE_PX = 0.3
#: The fixed-lag smoother's noise warm-up, s: with ``pixel_noise_px`` None it estimates the
#: noise from the frames of its first this many seconds, once they have arrived, then keeps it.
NOISE_WARMUP_S = 1.0
#: Levenberg-Marquardt stops when the cost changes by less than this fraction (far below the
#: noise; tighter tolerances only add damped retries).
LM_RELATIVE_ERROR_TOL = 1e-6
#: ... or by less than this many cost units (half chi^2) per tangent dimension of the unknowns:
#: below what fitting the noise gives. See docs/tuning.md#lm_cost_decrease_per_dim.
LM_COST_DECREASE_PER_DIM = 0.1
#: The valley search runs on frames whose median translational flow is below this many flow
#: sigmas (weak parallax). See docs/tuning.md#valley_search_max_snr.
VALLEY_SEARCH_MAX_SNR = 6.0
#: ``valley_search_deg`` of the offline estimators when None (the fixed-lag smoother: 0).
DEFAULT_VALLEY_SEARCH_DEG = 12.0
#: ``chord_lag_s`` of the offline estimators when None, s: longer baselines see more parallax
#: but add model error (speed taken constant, attitudes from the rates over the pair)
#: (docs/tuning.md#long-baseline-chords).
DEFAULT_CHORD_LAG_S = 1.5
#: ``rate_walk_huber`` of the fixed-lag smoother when None, step sigmas: a causal estimate cannot
#: see a manoeuvre's far side, and with a Gaussian walk it lagged the end of the paper flight's
#: 200 deg/s^2 roll, by up to 13 sigma where the screening had left out 40% of the tracks
#: (docs/tuning.md#fixed-lag-under-drifting-tracks).
CAUSAL_RATE_WALK_HUBER = 3.0
#: Offline, stage one is solved again without the tracks inconsistent with its estimate
#: (:mod:`vgraph.graph.screening`) at most this many times, until the set of them settles.
SCREENING_PASSES = 2
#: ... and stops once the set changes by at most this share of its tracks.
SCREENING_SETTLED = 0.02
#: Extra iSAM2 updates on the first frame, which starts from the nominal guess.
FIRST_FRAME_EXTRA_UPDATES = 5


@dataclass(frozen=True)
class GraphParameters:
    """Parameters shared by the factor-graph estimators (SI units, radians).

    Sweeps behind every default, and the estimators' accuracy with them on the simulated
    flights: docs/tuning.md#factor-graph.

    Attributes
    ----------
    pixel_noise_px : float or None
        Std of a tracked feature's position, px per axis (uniform +-0.5 px: 0.29 px). Default
        None: estimated from the log (:mod:`vgraph.graph.noise`).
        docs/tuning.md#graphparameterspixel_noise_px
    rate_psd : float
        Body angular-acceleration spectral density, rad^2/s^3: the rates' random walk has
        ``sigma = sqrt(rate_psd * dt)`` per step. Default 3e-3.
        docs/tuning.md#graphparametersrate_psd
    wind_angle_psd : float
        Spectral density of the (alpha, beta) random walk of stage two, rad^2/s. Default 1e-3.
        docs/tuning.md#graphparameterswind_angle_psd
    direction_psd : float
        Spectral density of stage one's translation-direction walk, rad^2/s; also sets how far
        the direction trades against the rates at weak parallax. Default 3e-3.
        docs/tuning.md#graphparametersdirection_psd
    robust_kernel : {"huber", "cauchy"} or None
        Kernel on every feature's residual. Default "huber".
        docs/tuning.md#graphparametersrobust_kernel
    robust_threshold : float
        Kernel threshold, residual sigmas. Default 2.0.
        docs/tuning.md#graphparametersrobust_threshold
    whitened : bool
        Whitened residual (perpendicular translational flow, 1/s) or the raw Eq. 38. Default
        True. docs/tuning.md#graphparameterswhitened
    max_features : int
        Features per frame in stage one, spread over the image
        (:mod:`vgraph.feature_selection`). Default 400. docs/tuning.md#graphparametersmax_features
    max_wind_features : int
        Features of largest translational flow per frame in stage two. Default 200.
    min_features : int
        Below this many usable features a frame has no feature factors (``prior_only``).
        Default 5 (five unknowns per frame).
    layout : {"frame", "feature"}
        One vectorised factor per frame, or one ``CustomFactor`` per feature (slower; the same
        linearisation). Default "frame".
    initial_rate_sigma : float
        Weak prior on the first frame's rates (and on a frame solved alone), rad/s. Default 3.
    initial_angle_sigma : float
        Weak prior on the first frame's wind-axis angles, rad. Default 0.5.
    max_iterations : int
        Levenberg-Marquardt iterations of the smoother (and of a frame solved alone). Default 50.
    relinearize_threshold : float
        iSAM2's relinearisation threshold, tangent-space units of every key. Default 0.01.
    isam2_iterations : int
        iSAM2 updates per frame (the extra ones relinearise and iterate further). Default 1.
    use_frame_solver : bool
        Offer the per-frame J3 solve as a candidate initial value of each frame (the candidate
        of least robust cost wins); the noise estimate uses J3 either way. Default True.
    max_wind_sigma_rad : float
        Frames whose alpha or beta sigma exceeds this get status ``no_parallax`` (angles NaN).
        Default the per-frame solver's ``MAX_WIND_SIGMA_RAD`` (3.5 deg); ``inf``: never.
    min_parallax_snr : float
        Stage two keeps a feature only if its translational flow is at least this many of its
        residual sigmas. Default 4. docs/tuning.md#graphparametersmin_parallax_snr
    min_wind_features : int
        Fewer parallax features than this: no flow-line factors, status ``no_parallax``.
        Default 5.
    valley_search_deg : float or None
        Pitch offset of the valley search's starts, deg (0: off). Default None: 12 offline
        (:data:`DEFAULT_VALLEY_SEARCH_DEG`), 0 for the fixed-lag smoother.
        docs/tuning.md#graphparametersvalley_search_deg
    chord_lag_s : float or None
        Baseline of the long-baseline chord factors in stage two, s (0: off, the instantaneous
        graph alone; :mod:`vgraph.graph.chords`). Default None: :data:`DEFAULT_CHORD_LAG_S`
        offline, 0 for the fixed-lag smoother, whose window must be longer than the chords
        and whose time budget they do not yet fit. docs/tuning.md#long-baseline-chords
    rate_walk_huber : float or None
        Huber threshold on the rates' random walk, in step sigmas (``inf``: Gaussian). Default
        None: Gaussian offline, :data:`CAUSAL_RATE_WALK_HUBER` for the fixed-lag smoother.
        docs/tuning.md#fixed-lag-under-drifting-tracks
    chord_rotations : bool
        With chords: stage one is solved once more with attitude keys, each chord's measured
        relative rotation tying the rates' integral over the pair (:mod:`vgraph.graph.attitude`).
        Default True. docs/tuning.md#attitude-in-stage-one
    chord_directions : bool
        With chords: stage one's attitude pass (run with ``chord_rotations`` off too) also ties
        the directions ``T(i..j)`` to each chord's measured direction
        (:func:`vgraph.graph.chords.direction_chord_factor`; with ``chord_rotations``, one
        :func:`vgraph.graph.attitude.chord_motion_factor` with the joint covariance). A frame's
        flow barely tells the FOE from pitch and yaw rate: without them a slow FOE error of a
        degree carries q and r with it. Default False: on the 20 s flights it takes q's slow
        error from 0.05 to 0.01 deg/s (q, r 10-30% better, their sigmas honest), but with the
        rotations it costs the paper flight's alpha and beta 20-40%; with ``chord_rotations``
        off the angles hold (docs/tuning.md#chord-directions-in-stage-one-session-11).
    stencil_rates : bool
        Offline: a frame's Eq. 38 factor is evaluated at the rates its flow's difference
        measures, the stencil's average of the rate keys it spans
        (:func:`vgraph.factors.stencils.stencil_rate_coefficients`; Simpson's ``(1, 4, 1) / 6``
        of ``W(k-1), W(k), W(k+1)`` for a central difference), and stage two, the screening and
        the consistency checks remove that average; False: the instantaneous ``W(k)`` alone,
        as a causal run always does. Default False: it halves the noise-free floor and the
        agile entries' p error, but the deconvolution costs q and r 15-20% at 0.5 px.
        docs/tuning.md#the-rates-a-stencil-measures-session-10
    rate_acceleration_psd : float, "auto" or None
        The rates' slope prior, rad^2/s^5: each three frames' change of slope under a Huber
        kernel (:func:`vgraph.graph.priors.rate_acceleration`), and the walk ten times
        looser; ``auto``: per axis, of greatest marginal likelihood for the log's per-frame
        J3 rates (:mod:`vgraph.graph.slope_prior`; a causal run: the walk alone); None: the
        walk alone.
        docs/tuning.md#the-rates-slope-prior-session-11
    rate_acceleration_huber : float
        Its Huber threshold, sigmas (``inf``: Gaussian). Default 1.345.
    """

    pixel_noise_px: float | None = None
    rate_psd: float = 3e-3
    wind_angle_psd: float = 1e-3
    direction_psd: float = 3e-3
    robust_kernel: str | None = "huber"
    robust_threshold: float = 2.0
    whitened: bool = True
    max_features: int = 400
    max_wind_features: int = 200
    min_features: int = 5
    layout: str = "frame"
    initial_rate_sigma: float = 3.0
    initial_angle_sigma: float = 0.5
    max_iterations: int = 50
    relinearize_threshold: float = 0.01
    isam2_iterations: int = 1
    use_frame_solver: bool = True
    max_wind_sigma_rad: float = MAX_WIND_SIGMA_RAD
    min_parallax_snr: float = 4.0
    min_wind_features: int = 5
    valley_search_deg: float | None = None
    chord_lag_s: float | None = None
    rate_walk_huber: float | None = None
    chord_rotations: bool = True
    chord_directions: bool = False
    stencil_rates: bool = False
    rate_acceleration_psd: float | str | None = None
    rate_acceleration_huber: float = 1.345

    def __post_init__(self):
        if self.pixel_noise_px is not None and not (np.isfinite(self.pixel_noise_px)
                                                    and self.pixel_noise_px > 0):
            raise ValueError(f"GraphParameters.pixel_noise_px must be positive and finite or "
                             f"None, got {self.pixel_noise_px!r}")
        if not (np.isfinite(self.min_parallax_snr) and self.min_parallax_snr >= 0):
            raise ValueError(f"GraphParameters.min_parallax_snr must be non-negative and "
                             f"finite, got {self.min_parallax_snr!r}")
        if int(self.min_wind_features) != self.min_wind_features or self.min_wind_features < 2:
            raise ValueError(f"GraphParameters.min_wind_features must be an integer >= 2, "
                             f"got {self.min_wind_features!r}")
        if self.valley_search_deg is not None and not 0 <= self.valley_search_deg < 45:
            raise ValueError(f"GraphParameters.valley_search_deg must be None or in [0, 45) "
                             f"deg, got {self.valley_search_deg!r}")
        if self.chord_lag_s is not None and not (np.isfinite(self.chord_lag_s)
                                                 and self.chord_lag_s >= 0):
            raise ValueError(f"GraphParameters.chord_lag_s must be None or non-negative and "
                             f"finite, got {self.chord_lag_s!r}")
        if self.rate_walk_huber is not None and not self.rate_walk_huber > 0:  # inf: Gaussian
            raise ValueError(f"GraphParameters.rate_walk_huber must be None or positive, "
                             f"got {self.rate_walk_huber!r}")
        psd = self.rate_acceleration_psd
        if psd is not None and psd != "auto" and not (
                isinstance(psd, (int, float)) and np.isfinite(psd) and psd > 0):
            raise ValueError(f"GraphParameters.rate_acceleration_psd must be None, 'auto' or "
                             f"positive and finite, got {psd!r}")
        if not self.rate_acceleration_huber > 0:  # inf: Gaussian
            raise ValueError(f"GraphParameters.rate_acceleration_huber must be positive, "
                             f"got {self.rate_acceleration_huber!r}")
        if not (self.max_wind_sigma_rad > 0):  # inf allowed: never no_parallax
            raise ValueError(f"GraphParameters.max_wind_sigma_rad must be positive, "
                             f"got {self.max_wind_sigma_rad!r}")
        for name in ("rate_psd", "wind_angle_psd", "direction_psd", "robust_threshold",
                     "initial_rate_sigma", "initial_angle_sigma", "relinearize_threshold"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"GraphParameters.{name} must be positive and finite, "
                                 f"got {value!r}")
        for name in ("max_features", "max_wind_features", "max_iterations", "isam2_iterations"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"GraphParameters.{name} must be a positive integer, "
                                 f"got {value!r}")
        if int(self.min_features) != self.min_features or self.min_features < 5:
            raise ValueError(f"GraphParameters.min_features must be an integer >= 5 (five "
                             f"unknowns per frame), got {self.min_features!r}")
        if self.max_features < self.min_features:
            # a frame thinned below min_features would carry rates it cannot determine
            raise ValueError(f"GraphParameters.max_features ({self.max_features!r}) must be at "
                             f"least min_features ({self.min_features!r}): a frame's rates need "
                             f"{self.min_features} features")
        if self.robust_kernel not in (None,) + ROBUST_KERNELS:
            raise ValueError(f"GraphParameters.robust_kernel must be one of {ROBUST_KERNELS} "
                             f"or None, got {self.robust_kernel!r}")
        if self.layout not in LAYOUTS:
            raise ValueError(f"GraphParameters.layout must be one of {LAYOUTS}, "
                             f"got {self.layout!r}")
