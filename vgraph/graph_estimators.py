"""Factor-graph estimators of body rates and wind-axis angles over a whole log (Eq. 38 in time).

Two stages, as the paper's Method 3, each a chain over the frames:

1. **Rates.** Per frame ``k`` a ``Vector3`` key ``W(k)`` (body rates p, q, r, rad/s) and a
   ``Unit3`` key ``T(k)`` (translation direction, the paper's camera axes). Every selected feature
   gives an Eq. 38 factor over both (:mod:`vgraph.factors.gtsam_factors`). Rates are chained by a random
   walk ``W(k+1) - W(k) ~ N(0, rate_psd * dt)`` with ``rate_psd`` the angular-acceleration
   spectral density, rad^2/s^3; directions by ``T(k) -> T(k+1) ~ N(0, direction_psd * dt)`` (its
   own density: it also sets how far the direction may be traded against the rates where
   parallax is weak).
2. **Wind-axis angles.** Per frame a ``Vector2`` key ``A(k) = (alpha, beta)`` (rad). The rates of
   stage one are held fixed and their rotational flow removed; the features with the largest
   translational flow (the paper's parallax step, Eqs. 27-30), and at least
   ``min_parallax_snr`` times its sigma, give flow-line factors. Angles are chained by
   ``A(k+1) - A(k) ~ N(0, wind_angle_psd * dt)``, ``wind_angle_psd`` in rad^2/s. Each feature's
   sigma includes stage one's rate uncertainty (``sigma_flow^2 + h_i C_omega h_i^T``,
   ``C_omega`` the rates' marginal covariance); that error is common to a frame's features, so
   the reported angle covariance adds ``G C_omega G^T`` (``G``: how the frame's fit moves with
   the rates) to the graph's marginal.

Per-feature noise is physical: a tracker's pixel noise ``sigma_px`` gives, by central differences,
flow noise ``sigma_flow = sigma_px / f / (sqrt(2) dt)`` (1/s), the whitened residual's sigma.
Unless given, ``sigma_flow`` is estimated from the log itself (frames solved alone): the priors
weigh against the data only as much as the data deserve, so on noise-free flow the smoother
reduces to the per-frame solve, and with noise it smooths.

Levenberg-Marquardt stops once a step gains less than :data:`LM_COST_DECREASE_PER_DIM` per
unknown (below what fitting the noise gives): past that point it only crawls along the
weak-parallax frames' valleys where the rates trade against the direction.

Three estimators share :class:`GraphParameters`:

* :class:`SmootherEstimator`: batch Levenberg-Marquardt over the whole log (offline; every
  estimate uses all data).
* :class:`IncrementalEstimator`: ``gtsam.ISAM2`` fed frame by frame; reports the final estimates.
* :class:`FixedLagEstimator`: ``gtsam.IncrementalFixedLagSmoother``; reports at each frame what was
  known at that frame (causal).

Frames with fewer than ``min_features`` usable features keep their keys: the random walks carry
rates and angles across them, their status is ``prior_only``. Frames with rates but fewer than
``min_wind_features`` parallax features, or an alpha or beta sigma above ``max_wind_sigma_rad``
(the per-frame solver's threshold), get status ``no_parallax``: rates and all sigmas kept, alpha
and beta NaN, in every mode. Standard deviations come from the marginal covariances (plus the
rate term above for the angles).

Weak parallax has a second valley (pitch rate traded against alpha): the offline estimators
also solve such frames alone from the direction pitched by +-``valley_search_deg`` and start
from the lower robust cost (:func:`_valley_candidates`).

The fixed-lag smoother, if ``pixel_noise_px`` is None, uses :data:`FALLBACK_PIXEL_NOISE_PX`
until the frames of its first ``noise_warmup_s`` (default :data:`NOISE_WARMUP_S`) have
arrived, then estimates the noise from those frames only and keeps it: causal.
"""
import sys
from dataclasses import dataclass, field, replace

import gtsam
import numpy as np
from gtsam.symbol_shorthand import A, T, W
from tqdm import tqdm

from vgraph.factors import gtsam_factors as gf
from vgraph.factors.foe_residual import expansion, foe_residual, translational_flow_estimate
from vgraph.factors.frames import velocity_direction_from_wind_angles, wind_angles_from_velocity
from vgraph.feature_selection import select_features
from vgraph.flow import FrameFlow
from vgraph.frame_solvers import MAX_WIND_SIGMA_RAD, solve_j3_rates
from vgraph.parallax import fit_foe
from vgraph.results import FrameEstimate, Status

LAYOUTS = ("frame", "feature")
#: A frame's initial guess is refined alone when the median robust loss of its features exceeds
#: this (about 0.23 at the optimum; 2 means half the residuals beyond 2 sigma). A median, so
#: a few outlier tracks do not trigger it.
REFINE_MEDIAN_LOSS = 2.0
#: Frames whose per-frame J3 residuals give the flow noise when ``pixel_noise_px`` is None.
NOISE_SAMPLE_FRAMES = 40
#: Floor of the estimated track noise, px: noise-free simulated flow still carries the
#: central differences' truncation error, and a zero sigma would make the priors irrelevant.
MIN_PIXEL_NOISE_PX = 0.01
#: Track noise assumed when it cannot be estimated (no frame solved; the causal fixed-lag
#: smoother before its warm-up ends), px.
FALLBACK_PIXEL_NOISE_PX = 0.3
#: The fixed-lag smoother estimates the pixel noise (when not given) from the frames of its
#: first this many seconds, once they have all arrived, then keeps it: causal.
NOISE_WARMUP_S = 1.0
#: Levenberg-Marquardt stops when the cost changes by less than this fraction.
LM_RELATIVE_ERROR_TOL = 1e-6
#: ... or by less than this many cost units (half chi^2) per tangent dimension of the unknowns.
#: On the paper flight with 0.5 px noise, the tail of LM past that point (47 of 50 iterations,
#: 40 s) crawled along the weak-parallax frames' ambiguity valleys (rates traded against the
#: direction) and made every RMS worse: p, q, r 0.211, 0.247, 0.128 deg/s after 3 iterations,
#: 0.225, 0.291, 0.160 after 50.
LM_COST_DECREASE_PER_DIM = 0.1
#: The valley search (``GraphParameters.valley_search_deg``) runs on frames whose median
#: translational flow is below this many flow sigmas (weak parallax, where the second valley
#: lives): the paper flight's frames have 1.1-4.2, the synthetic tests' (depths 30-300 m at
#: 100 m/s, 0.3 px) 15-25; there, with 5% outlier tracks, far minima of a frame alone were
#: the outliers' and raised the rate RMS by 8%.
VALLEY_SEARCH_MAX_SNR = 6.0
#: ``valley_search_deg`` of the offline estimators when None (the fixed-lag smoother: 0).
DEFAULT_VALLEY_SEARCH_DEG = 12.0
#: Extra iSAM2 iterations on the first frame, which starts from the nominal guess.
FIRST_FRAME_EXTRA_UPDATES = 5


@dataclass(frozen=True)
class GraphParameters:
    """Parameters shared by the factor-graph estimators (SI units, radians).

    Defaults were chosen on the simulated flights (``benchmarks/bench_estimators.py --flights
    --flight-sweep``; ``paper``: the F-16 manoeuvre of the paper, 20 s, roll rate changing at up
    to 5.5 rad/s^2, alpha swinging 10 deg within 1 s, 6-9 s seeing only clutter 5-12 km away;
    ``cruise``, ``low-slow``: gentler), noise-free and with the paper's +-0.5 px noise. Paper
    flight, RMS p, q, r deg/s | alpha, beta deg (rates over all frames, angles where finite):

    ======================  ===================================  ==================================
    estimator               noise-free                           +-0.5 px
    ======================  ===================================  ==================================
    per-frame J3            0.072 0.026 0.008 | 0.024 0.047      0.242 0.351 0.182 | 2.52 1.82 [1]_
    smoother, defaults      0.072 0.026 0.008 | 0.03 0.03        0.195 0.197 0.126 | 0.69 1.24 [2]_
    fixed-lag 1 s           0.072 0.026 0.008 | 0.15 0.07        0.279 0.263 0.153 | 3.49 1.50 [3]_
    ======================  ===================================  ==================================

    .. [1] J3 reports alpha, beta on 127 of 601 frames (``no_parallax`` elsewhere).
    .. [2] On its 258 ``ok`` frames (343 ``no_parallax``); on J3's 127 frames 0.50 0.59 deg.
       RMS of error / sigma p q r alpha beta: 1.14 4.05 1.29 1.25 1.54; the 3-sigma band covers
       the alpha, beta error on 98%, 95% of those frames (before the rate uncertainty, the
       parallax gate and the valley search: 1.46 5.3 1.44 26 4.3 over all frames, at 7.39 1.99
       deg).
    .. [3] On its 247 ``ok`` frames; pixel noise estimated from its first second.

    The q sigma stays ~4x small: 10-11 s, where the chain enters the second valley before the
    valley search catches it (error/sigma ~15 there), and 3-5 s (a biased q carried into the
    clutter); elsewhere q's error/sigma is 0.9-1.9.

    Attributes
    ----------
    pixel_noise_px : float or None
        Standard deviation of a tracked feature's position, pixels (each axis). The paper's noisy
        case, uniform +-0.5 px, has 0.29 px. Default None: estimated from the data (robust
        spread of the whitened residuals of 40 frames solved alone, see
        :data:`NOISE_SAMPLE_FRAMES`, floored at :data:`MIN_PIXEL_NOISE_PX`; the causal
        fixed-lag smoother uses :data:`FALLBACK_PIXEL_NOISE_PX` until its first
        ``noise_warmup_s`` of frames have arrived, then estimates it from those alone: better
        give it the tracker's noise).
        Measured 0.32 px on the three flights' 0.5 px logs and the 0.01 px floor on noise-free
        ones. A fixed 0.3 px on the noise-free paper log tells the graph its data are 900 times
        less informative than they are: the priors then lag (the old defaults' noise-free
        deficit: p, q 0.127, 0.116 deg/s,
        alpha 4.6 deg), and priors loose enough not to lag there (``direction_psd`` ~ 1) give
        up the smoothing at 0.5 px (p, q, r 0.223 0.292 0.184 deg/s).
    rate_psd : float
        Spectral density of the body angular acceleration, rad^2/s^3: the rates' random walk has
        ``sigma = sqrt(rate_psd * dt)`` per step. Default 3e-3. Physical scale on the paper
        flight, ``mean(d omega^2)/dt``: 0.027, 0.0024, 0.00013 for p, q, r (cruise, low-slow:
        1e-3, 6e-4 for p); one isotropic value near q's, roll's larger changes carried by the
        data. Paper at 0.5 px, p at 3e-4/3e-3/3e-2/0.3: 0.984 (lag)/0.209/0.223/0.228 deg/s;
        noise-free no effect (p 0.072 throughout).
    wind_angle_psd : float
        Spectral density of the wind-axis angle rates, rad^2/s (stage two's ``(alpha, beta)``
        walk, ``sigma = sqrt(wind_angle_psd * dt)`` per step). Default 1e-3, three times the
        paper flight's ``mean(d alpha^2)/dt`` (3e-4; beta 6e-5). Paper, noise-free alpha
        0.05/0.03/0.03 deg at 1e-4/1e-3/1e-2; at 0.5 px alpha over all frames 6.99/7.39/7.79
        deg, on the frames where per-frame J3 reports it 2.60/2.47/2.40 (J3: 2.52): 1e-4 lags.
    direction_psd : float
        Spectral density of the change of stage one's translation direction ``T(k)`` (paper
        camera axes), rad^2/s. Physically alpha and beta again, but its own parameter because it
        also sets how far stage one may trade the direction against the rates, which is what a
        weak-parallax frame is unsure of. Default 3e-3 (0.57 deg per frame at 30 Hz). Paper:
        noise-free alpha 0.25/0.05/0.03/0.02 deg at 1e-4/1e-3/3e-3/1e-2 (the old defaults tied
        it to ``wind_angle_psd`` = 1e-4: lag); at 0.5 px p, q, r 0.221 0.245 0.128 / 0.211 0.248
        0.132 / 0.209 0.256 0.135 / 0.211 0.264 0.143 / 0.220 0.280 0.165 deg/s at 1e-4 / 1e-3 /
        3e-3 / 1e-2 / 1e-1. On the synthetic 5%-outlier test (``tests/test_graph_estimators.py``)
        the robust/clean rate-RMS ratio is 1.58/1.89/2.36 at 1e-3/3e-3/1e-2 (must stay below 2).
    robust_kernel : {"huber", "cauchy"} or None
        Kernel on every feature's residual. Default Huber: on clean data it matches least
        squares within 2% RMS; with 5% of tracks 20 px off it keeps the rates at 0.0023-0.0027
        rad/s RMS where least squares gives 0.017-0.020 (Cauchy: worse on clean data).
    robust_threshold : float
        Kernel threshold, in sigmas of the residual. Default 2.0: 1.345 costs 7% alpha RMS on
        clean data, 3.0 lets outliers add 20-40%. Paper flight: no effect noise-free; at 0.5 px
        p 0.217/0.209/0.208 deg/s at 1.345/2/3.
    whitened : bool
        Whitened residual (perpendicular translational flow, 1/s) or the raw Eq. 38. Default
        True: 5-20% lower RMS than raw on nose and 25-degree-tilted cameras.
    max_features : int
        Features used per frame in stage one (``vgraph.feature_selection``: spread over the
        image). Default 400: on 2000-feature frames, 25/100/400 features give q RMS
        0.034/0.0064/0.0024 rad/s and alpha RMS 0.46/0.10/0.045 deg for 0.61/0.54/0.63 s per
        150 frames (the per-frame factor's cost hardly grows with its rows).
        Paper flight (up to 1800 features per frame in the first 3 s): noise-free no effect
        (100/400/2000: p 0.072); at 0.5 px p, q, r 0.288 0.239 0.167 / 0.209 0.256 0.135 /
        0.186 0.326 0.127 deg/s for 1.4/1.6/1.8 s noise-free CPU.
    max_wind_features : int
        Features with the largest translational flow used per frame in stage two (default 200,
        half of ``max_features``).
    min_features : int
        Below this many usable features a frame has no feature factors (``prior_only``).
    layout : {"frame", "feature"}
        One numpy-vectorised factor per frame, or one ``CustomFactor`` per feature (slower; the
        same linearisation).
    initial_rate_sigma : float
        Weak prior on the first frame's rates (and on a frame solved alone), rad/s.
    initial_angle_sigma : float
        Weak prior on the first frame's wind-axis angles, rad.
    max_iterations : int
        Levenberg-Marquardt iterations of the smoother (and of a frame solved alone).
    relinearize_threshold : float
        iSAM2's relinearisation threshold (tangent-space units of every key).
    isam2_iterations : int
        iSAM2 updates per frame (the extra ones relinearise and iterate further).
    use_frame_solver : bool
        Offer the per-frame J3 solve (``vgraph.frame_solvers``) as a candidate
        initial value of each frame (the candidate of least robust cost wins). The noise
        estimate uses J3 either way.
    max_wind_sigma_rad : float
        Frames whose alpha or beta sigma exceeds this get status ``no_parallax`` (angles NaN).
        Default ``vgraph.frame_solvers.MAX_WIND_SIGMA_RAD`` (3.5 deg), the per-frame solver's;
        ``inf``: never for uncertainty.
    min_parallax_snr : float
        Stage two keeps a feature only if its translational flow is at least this many of its
        residual sigmas. Default 4: a flow line whose flow is comparable to its noise has a random
        direction, and a frame of such features pulls the FOE by tenths of a degree of cost where
        the truth lies tens of degrees off. Paper, 0.5 px, alpha beta RMS (error / sigma) over
        the frames kept: 7.37 (26) / 6.60 (11) / 7.14 (9.0) / 5.09 (3.6) deg at 0 / 2 / 3 / 4
        before the valley search; noise-free no effect (the estimated sigma is tiny).
    min_wind_features : int
        Fewer parallax features than this: no flow-line factors, status ``no_parallax``.
    valley_search_deg : float or None
        Pitch offset of the valley search's starts (0: off), on frames whose median translational
        flow is below :data:`VALLEY_SEARCH_MAX_SNR` flow sigmas. Default None: 12 deg offline
        (:data:`DEFAULT_VALLEY_SEARCH_DEG`), 0 for the fixed-lag smoother (a frame-alone jump
        there cannot be smoothed afterwards: p RMS 0.28 -> 0.60 deg/s on the noisy paper flight
        at 20 deg). Paper 0.5 px smoother, p q r deg/s at 0/12/15/20/25/30 deg: 0.190 0.277
        0.136 / 0.195 0.197 0.126 / 0.200 0.207 0.143 / 0.198 0.216 0.152 / 0.212 0.225 0.145 /
        0.261 0.432 0.253; alpha, beta 3.30 1.41 / 0.69 1.24 / - / 0.77 1.28 deg (seed 1: 3.00
        1.25 / 1.19 0.99 / - / 1.42 1.02), for 2.6 / 4.7 / - / 5.3 s CPU. No effect on cruise,
        low-slow.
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
        if not (self.max_wind_sigma_rad > 0):  # inf allowed: never no_parallax
            raise ValueError(f"GraphParameters.max_wind_sigma_rad must be positive, "
                             f"got {self.max_wind_sigma_rad!r}")
        for name in ("rate_psd", "wind_angle_psd", "direction_psd",
                     "robust_threshold",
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
        if self.robust_kernel not in (None,) + gf.ROBUST_KERNELS:
            raise ValueError(f"GraphParameters.robust_kernel must be one of {gf.ROBUST_KERNELS} "
                             f"or None, got {self.robust_kernel!r}")
        if self.layout not in LAYOUTS:
            raise ValueError(f"GraphParameters.layout must be one of {LAYOUTS}, "
                             f"got {self.layout!r}")


# --------------------------------------------------------------------------- optional helpers

# --------------------------------------------------------------------------- preparation

#: ``_Frame.j3_guess`` before the frame's J3 solve has run (None is a result: no solution).
_NOT_SOLVED = object()


@dataclass
class _Frame:
    """One flow, cleaned and thinned: the features the graph uses."""

    k: int
    t_s: float
    flow: FrameFlow
    ok: bool
    #: :func:`_frame_solver_guess`'s result, kept: the noise estimate and the initial guess
    #: both need it.
    j3_guess: object = field(default=_NOT_SOLVED, repr=False, compare=False)


@dataclass
class _Setup:
    frames: list
    R: np.ndarray           # R_body_paper
    sigma_flow: float       # 1/s
    dt: np.ndarray          # (K,), interval to the previous flow; dt[0] = nominal
    params: GraphParameters
    focal: float = float("nan")  # px
    valley_search_deg: float = 0.0  # params.valley_search_deg resolved for the mode


def _validate(flows, camera):
    flows = list(flows)
    if not flows:
        raise ValueError("no flows to estimate from")
    if not all(isinstance(f, FrameFlow) for f in flows):
        raise TypeError("flows must be a sequence of vgraph.flow.FrameFlow")
    for name in ("fx", "fy", "R_body_paper"):
        if not hasattr(camera, name):
            raise TypeError(f"camera must be a vgraph.datasets.camera.CameraModel (no {name!r})")
    t = np.array([f.t_s for f in flows], dtype=float)
    if not np.all(np.isfinite(t)):
        raise ValueError("flow times t_s must be finite")
    if len(t) > 1 and not np.all(np.diff(t) > 0):
        raise ValueError("flow times t_s must be strictly increasing")
    return flows, t


def _prepare(flows, camera, params, causal=False):
    flows, t = _validate(flows, camera)
    # The tracker's frame interval: flows normally come one per frame.
    dt_nominal = float(np.median(np.diff(t))) if len(t) > 1 else 1.0 / 30.0
    focal = 0.5 * (float(camera.fx) + float(camera.fy))
    dt = np.concatenate([[dt_nominal], np.diff(t)])
    frames = []
    for k, flow in enumerate(flows):
        finite = (np.isfinite(flow.mu) & np.isfinite(flow.nu) & np.isfinite(flow.mu_dot)
                  & np.isfinite(flow.nu_dot))
        usable = flow.subset(np.flatnonzero(finite))
        ok = len(usable) >= params.min_features
        if ok:
            usable = usable.subset(select_features(usable, params.max_features))
        frames.append(_Frame(k, float(flow.t_s), usable, ok))
    R = camera.R_body_paper
    if params.pixel_noise_px is None and causal:
        # the whole log is not known yet: a fallback until the warm-up's frames have arrived
        # (FixedLagEstimator); the first frame alone would not do: its flow is a one-sided
        # difference, twice as noisy (0.72 px measured on the 0.5 px paper log)
        sigma_flow = FALLBACK_PIXEL_NOISE_PX / (focal * np.sqrt(2.0) * dt_nominal)
    elif params.pixel_noise_px is None:
        sigma_flow = _estimated_flow_noise(frames, R, focal * np.sqrt(2.0) * dt_nominal, params)
    else:
        sigma_flow = params.pixel_noise_px / (focal * np.sqrt(2.0) * dt_nominal)
    search = params.valley_search_deg
    if search is None:
        search = 0.0 if causal else DEFAULT_VALLEY_SEARCH_DEG
    return _Setup(frames, R, sigma_flow, dt, params, focal, float(search))


def _estimated_flow_noise(frames, R, px_per_flow, params):
    """Flow noise (1/s) from the data: the robust spread of the whitened Eq. 38 residuals at the
    per-frame J3 solutions of up to :data:`NOISE_SAMPLE_FRAMES` frames spread over the log.

    ``1.4826 * median |e|`` (the standard deviation of Gaussian noise, unmoved by a few outlier
    tracks), inflated by ``sqrt(N / (N - 5))`` for the five fitted unknowns per frame, floored at
    :data:`MIN_PIXEL_NOISE_PX`; then measured again after refitting those frames with the robust
    whitened cost at that sigma. Without ``vgraph.frame_solvers`` in the tree, or with no frame
    solved: :data:`FALLBACK_PIXEL_NOISE_PX`.

    Parameters
    ----------
    frames : list of _Frame
    R : array, shape (3, 3)
        ``R_body_paper``.
    px_per_flow : float
        Pixels of track noise per unit (1/s) of flow noise, ``f sqrt(2) dt``.
    params : GraphParameters

    Returns
    -------
    float
        Flow noise, 1/s.
    """
    usable = [f for f in frames if f.ok and len(f.flow) > 10]
    pick = np.unique(np.linspace(0, len(usable) - 1, min(NOISE_SAMPLE_FRAMES, len(usable)))
                     .round().astype(int)) if usable else []
    residuals, solved, dof = [], [], 0.0
    for i in pick:
        frame = usable[i]
        guess = _frame_solver_guess(frame, R)
        if guess is None:
            continue
        f = frame.flow
        e = foe_residual(f.mu, f.nu, f.mu_dot, f.nu_dot, R.T @ guess[0], guess[1], whiten=True)
        residuals.append(e)
        solved.append((frame, guess))
        dof += len(e) - 5.0
    if not residuals:
        return FALLBACK_PIXEL_NOISE_PX / px_per_flow
    floor = MIN_PIXEL_NOISE_PX / px_per_flow
    sigma = max(_robust_sigma(residuals, dof), floor)
    # J3's least squares is pulled by outlier tracks, which inflates its residuals: refit the
    # frames with the robust whitened cost at that sigma and measure again.
    setup = _Setup(usable, R, sigma, None, params)
    residuals = []
    for (frame, guess) in solved:
        omega, t = _refined_guess(frame, setup, *guess)
        f = frame.flow
        residuals.append(foe_residual(f.mu, f.nu, f.mu_dot, f.nu_dot, R.T @ omega, t,
                                      whiten=True))
    return max(_robust_sigma(residuals, dof), floor)


def _robust_sigma(residuals, dof):
    e = np.concatenate(residuals)
    return 1.4826 * float(np.median(np.abs(e))) * np.sqrt(len(e) / max(dof, 1.0))


# --------------------------------------------------------------------------- initial values

def _nominal_direction(R):
    """Camera-axis direction of the body x axis (flight at alpha = beta = 0)."""
    return R.T @ np.array([1.0, 0.0, 0.0])


def _frame_solver_guess(frame, R):
    """(omega_body, t_cam) from the per-frame J3 solve, or None; solved once per frame (``R``,
    the setup's ``R_body_paper``, is the same on every call)."""
    if frame.j3_guess is _NOT_SOLVED:
        frame.j3_guess = _solve_frame(frame, R)
    return frame.j3_guess


def _solve_frame(frame, R):
    if not frame.ok:
        return None
    try:
        omega_cam, t_cam, _ = solve_j3_rates(frame.flow)
    except (ValueError, np.linalg.LinAlgError, RuntimeError):
        return None
    omega_cam, t_cam = np.asarray(omega_cam, float), np.asarray(t_cam, float)
    if not (np.all(np.isfinite(omega_cam)) and np.all(np.isfinite(t_cam))
            and np.linalg.norm(t_cam) > 0):
        return None
    f = frame.flow
    if np.sum(expansion(f.mu, f.nu, f.mu_dot, f.nu_dot, omega_cam, t_cam)) < 0:
        t_cam = -t_cam  # the mirror solution of Eq. 38: flow must stream away from the FOE
    return R @ omega_cam, t_cam / np.linalg.norm(t_cam)


def _frame_losses(frame, setup, omega_body, t_cam):
    """Stage one's robust loss of every feature of a frame at (omega_body, t_cam), shape (N,)."""
    f, p = frame.flow, setup.params
    e = foe_residual(f.mu, f.nu, f.mu_dot, f.nu_dot, setup.R.T @ omega_body, t_cam, whiten=True)
    return gf.robust_loss(e / setup.sigma_flow, p.robust_kernel, p.robust_threshold)


def _refined_guess(frame, setup, omega0, t0):
    """(omega_body, t_cam) of the frame alone, by Levenberg-Marquardt from (omega0, t0)."""
    p = setup.params
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    f = frame.flow
    graph.add(gf.rates_foe_frame_factor(W(0), T(0), f.mu, f.nu, f.mu_dot, f.nu_dot, setup.R,
                                        setup.sigma_flow, p.robust_kernel, p.robust_threshold))
    graph.add(gtsam.PriorFactorVector(W(0), omega0,
                                      gtsam.noiseModel.Isotropic.Sigma(3, p.initial_rate_sigma)))
    values.insert(W(0), omega0)
    values.insert(T(0), gtsam.Unit3(t0))
    try:
        result = _lm(graph, values, p)
    except RuntimeError:
        return omega0, t0
    omega, t = result.atVector(W(0)), result.atUnit3(T(0)).point3()
    if np.sum(expansion(f.mu, f.nu, f.mu_dot, f.nu_dot, setup.R.T @ omega, t)) < 0:
        t = -t  # the mirror solution of Eq. 38
    return omega, t


def _valley_candidates(frame, setup, omega, t):
    """The frame solved alone from ``t`` pitched by +-``valley_search_deg`` (alpha changed).

    Where parallax is weak Eq. 38 has a second valley: pitch rate traded against alpha (paper
    flight 10-12.5 s, 0.5 px: J3 and the chain sat there with q 0.9 deg/s and alpha ~20 deg
    off, at a robust cost above the truth's). Kept: solutions between half and twice the
    step from ``t``; nearer ones are ``t``'s own valley (taking them would swap the chain's
    start for the frame's noisier robust optimum: the synthetic outlier test's rate RMS rose
    2.5x), farther ones are the frame's degenerate far-off-image FOEs.
    """
    step = np.deg2rad(setup.valley_search_deg)
    if step == 0 or not frame.ok:
        return []
    f = frame.flow
    mu_T, nu_T, _ = translational_flow_estimate(f.mu, f.nu, f.mu_dot, f.nu_dot, setup.R.T @ omega)
    if np.median(np.hypot(mu_T, nu_T)) >= VALLEY_SEARCH_MAX_SNR * setup.sigma_flow:
        return []  # strong parallax: one valley; a frame's far minima are outliers' doing
    R, out = setup.R, []
    alpha, beta = _angles_of_direction(t, R)
    for sign in (1.0, -1.0):
        start = R.T @ _direction((alpha + sign * step, beta))
        w, t_alt = _refined_guess(frame, setup, omega, start)
        if np.cos(2.0 * step) <= np.dot(t_alt, t) <= np.cos(0.5 * step):
            out.append((w, t_alt))
    return out


def _initial_guess(frame, setup, previous, first=False):
    """(omega_body, t_cam) to start frame ``frame`` from.

    Candidates: the per-frame J3 solve (if enabled) and ``previous`` (the previous
    frame's estimate or guess); on the ``first`` frame with features also the frame solved alone
    from the nominal guess (level flight along the body x axis), since there is no previous
    estimate. The candidate of least robust cost wins: J3's FOE-plane solve can fail where the
    FOE is at infinity (a side-looking camera), the sphere does not.
    """
    if not frame.ok:
        return previous  # no features to judge candidates by (nor a J3 solve)
    candidates = [previous]
    if setup.params.use_frame_solver:
        guess = _frame_solver_guess(frame, setup.R)
        if guess is not None:
            candidates.append(guess)
    if first:
        candidates.append(_refined_guess(frame, setup, *previous))
    losses = [_frame_losses(frame, setup, w, t) for w, t in candidates]
    costs = [float(np.sum(x)) for x in losses]
    best = int(np.argmin(costs))
    omega, t = candidates[best]
    for w, t_alt in _valley_candidates(frame, setup, omega, t):
        loss = _frame_losses(frame, setup, w, t_alt)
        if float(np.sum(loss)) < costs[best]:
            omega, t, costs[best], losses[best] = w, t_alt, float(np.sum(loss)), loss
    if np.median(losses[best]) > REFINE_MEDIAN_LOSS:
        # no candidate explains most features: solve the frame alone from the best one
        refined = _refined_guess(frame, setup, omega, t)
        if float(np.sum(_frame_losses(frame, setup, *refined))) < costs[best]:
            omega, t = refined
    # Eq. 38 cannot tell t from -t. After the first frame, continuity decides (the direction
    # moves little between frames; expansion needs good rates and fails as t3 -> 0).
    if not first and np.dot(t, previous[1]) < 0:
        t = -t
    return omega, t


# --------------------------------------------------------------------------- factors

def _raw_sigma(mu, nu, t_ref, sigma_flow):
    """One sigma for a frame's raw Eq. 38 residuals (either stage): their noise is
    ``sigma_flow * |t3| * distance to the FOE``, here its RMS over the features at ``t_ref``."""
    g = np.hypot(mu * t_ref[2] - t_ref[0], nu * t_ref[2] - t_ref[1])
    return sigma_flow * float(np.sqrt(np.mean(g * g)))


def _rates_factors(frame, setup, t_ref):
    """Stage-one feature factors of one frame (list)."""
    p, f, R = setup.params, frame.flow, setup.R
    sigma = (setup.sigma_flow if p.whitened
             else _raw_sigma(f.mu, f.nu, t_ref, setup.sigma_flow))
    if p.layout == "frame":
        return [gf.rates_foe_frame_factor(W(frame.k), T(frame.k), f.mu, f.nu, f.mu_dot, f.nu_dot,
                                          R, sigma, p.robust_kernel, p.robust_threshold,
                                          p.whitened)]
    noise = gf.noise_model(sigma, p.robust_kernel, p.robust_threshold)
    return [gf.rates_foe_factor(W(frame.k), T(frame.k), f.mu[i], f.nu[i], f.mu_dot[i],
                                f.nu_dot[i], R, noise, p.whitened) for i in range(len(f))]


def _wind_features(frame, setup, omega_body):
    """Stage two's features and a linear direction fit from them.

    Returns
    -------
    (mu, nu, mu_T, nu_T) : arrays, shape (M,)
        The ``max_wind_features`` features of largest translational flow (parallax), with the
        rotational flow of ``omega_body`` removed.
    t_fit : array, shape (3,) or None
        ``vgraph.parallax.fit_foe``'s inverse-variance direction (paper camera axes), if the
        fit succeeds.
    """
    f = frame.flow
    mu_T, nu_T, _ = translational_flow_estimate(f.mu, f.nu, f.mu_dot, f.nu_dot,
                                                setup.R.T @ omega_body)
    keep = setup.params.max_wind_features
    t_fit, info = fit_foe(f.mu, f.nu, mu_T, nu_T, keep=min(keep, len(f)),
                          weight="inverse_variance")
    order = info["index"]
    if info["status"] != Status.OK:
        t_fit = None
    if len(order) == 0:
        order = np.argsort(-np.hypot(mu_T, nu_T), kind="stable")[:keep]
        t_fit = None
    return (f.mu[order], f.nu[order], mu_T[order], nu_T[order]), t_fit


def _wind_sigmas(setup, features, t_ref, rate_cov):
    """Per-feature sigma of stage two's whitened residuals (float without a rate covariance)."""
    if rate_cov is not None and np.all(np.isfinite(rate_cov)):
        R = setup.R
        return gf.wind_feature_sigmas(*features, t_ref, setup.sigma_flow, R.T @ rate_cov @ R)
    return setup.sigma_flow


def _parallax_features(setup, features, t_ref, rate_cov):
    """The features whose translational flow exceeds ``min_parallax_snr`` times its sigma, and
    their sigmas (:func:`_wind_sigmas`; a float without a rate covariance)."""
    sigma = _wind_sigmas(setup, features, t_ref, rate_cov)
    keep = np.hypot(features[2], features[3]) >= setup.params.min_parallax_snr * sigma
    return tuple(x[keep] for x in features), (sigma[keep] if np.ndim(sigma) else sigma)


def _wind_factors(frame, setup, features, t_ref, whitened_sigma):
    """Stage-two feature factors of one frame (list).

    ``whitened_sigma``: the whitened residuals' sigma (:func:`_wind_sigmas`: with stage one's
    rate covariance, each feature's includes what the removed rotational flow's error adds to
    its residual); the raw residual uses one sigma per frame at ``t_ref`` instead.
    """
    p, R = setup.params, setup.R
    mu, nu, mu_T, nu_T = features
    sigma = (whitened_sigma if p.whitened
             else _raw_sigma(mu, nu, t_ref, setup.sigma_flow))
    if p.layout == "frame":
        return [gf.wind_angle_frame_factor(A(frame.k), mu, nu, mu_T, nu_T, R, sigma,
                                           p.robust_kernel, p.robust_threshold, p.whitened)]
    sigma = np.broadcast_to(sigma, mu.shape)
    return [gf.wind_angle_factor(A(frame.k), mu[i], nu[i], mu_T[i], nu_T[i], R,
                                 gf.noise_model(float(sigma[i]), p.robust_kernel,
                                                p.robust_threshold), p.whitened)
            for i in range(len(mu))]


def _rate_walk(k, setup):
    sigma = np.sqrt(setup.params.rate_psd * setup.dt[k])
    return gtsam.BetweenFactorVector(W(k - 1), W(k), np.zeros(3),
                                     gtsam.noiseModel.Isotropic.Sigma(3, sigma))


def _angle_walk(k, setup):
    sigma = np.sqrt(setup.params.wind_angle_psd * setup.dt[k])
    return gtsam.BetweenFactorVector(A(k - 1), A(k), np.zeros(2),
                                     gtsam.noiseModel.Isotropic.Sigma(2, sigma))


def _direction_walk(k_prev, k, setup):
    t_prev, t_k = setup.frames[k_prev].t_s, setup.frames[k].t_s
    return gf.direction_between_factor(T(k_prev), T(k),
                                       np.sqrt(setup.params.direction_psd * (t_k - t_prev)))


def _angles_of_direction(t_cam, R):
    alpha, beta = wind_angles_from_velocity(R @ np.asarray(t_cam, dtype=float))
    return np.array([float(alpha), float(beta)])


def _chain_start_or_walk(k, key, x0, initial_sigma, walk, setup):
    """A weak prior at ``x0`` on the chain's first key, else the random walk from ``k - 1``."""
    if k == 0:
        return gtsam.PriorFactorVector(key(0), x0,
                                       gtsam.noiseModel.Isotropic.Sigma(len(x0), initial_sigma))
    return walk(k, setup)


class _StageOne:
    """Builds stage one's factors and initial values frame by frame (shared by all modes)."""

    def __init__(self, setup):
        self.setup = setup
        self.previous = (np.zeros(3), _nominal_direction(setup.R))
        self.last_direction_k = None

    def frame(self, k, max_direction_gap_s=np.inf):
        """(graph, values, keys) adding frame ``k``."""
        setup, frame = self.setup, self.setup.frames[k]
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        omega0, t0 = _initial_guess(frame, setup, self.previous,
                                    first=self.last_direction_k is None)
        values.insert(W(k), omega0)
        keys = [W(k)]
        graph.add(_chain_start_or_walk(k, W, omega0, setup.params.initial_rate_sigma,
                                       _rate_walk, setup))
        if frame.ok:
            values.insert(T(k), gtsam.Unit3(t0))
            keys.append(T(k))
            for factor in _rates_factors(frame, setup, t0):
                graph.add(factor)
            j = self.last_direction_k
            if j is not None and frame.t_s - setup.frames[j].t_s < max_direction_gap_s:
                graph.add(_direction_walk(j, k, setup))
            self.last_direction_k = k
        self.previous = (omega0, t0)
        return graph, values, keys

    def update_previous(self, omega_body, t_cam):
        """Next frame's fallback initial values: the latest estimate."""
        self.previous = (np.asarray(omega_body, float), np.asarray(t_cam, float))


class _StageTwo:
    """Builds stage two's factors and initial values frame by frame."""

    def __init__(self, setup):
        self.setup = setup
        self.previous = _angles_of_direction(_nominal_direction(setup.R), setup.R)
        self.fits = {}  # k -> (features, per-feature sigma, rate covariance): see rate_term
        self.parallax = set()  # frames with flow-line factors

    def frame(self, k, omega_body, t_cam, rate_cov=None):
        """(graph, values, keys) adding frame ``k`` with stage one's rates and direction.

        ``rate_cov``: the rates' marginal covariance (3x3, body axes), or None to ignore it.

        The initial angles come from the parallax step's linear fit if there is one, else from
        stage one's direction ``t_cam`` (None for a prior-only frame: the previous angles).
        """
        setup, frame = self.setup, self.setup.frames[k]
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        features, t_fit = (_wind_features(frame, setup, omega_body) if frame.ok
                           else (None, None))
        if t_fit is not None and t_cam is not None and np.dot(t_fit, t_cam) < 0.9:
            t_fit = None  # a poor linear fit (e.g. an outlier line): keep stage one's direction
        t0 = t_fit if t_fit is not None else t_cam
        a0 = _angles_of_direction(t0, setup.R) if t0 is not None else self.previous
        values.insert(A(k), a0)
        graph.add(_chain_start_or_walk(k, A, a0, setup.params.initial_angle_sigma,
                                       _angle_walk, setup))
        if frame.ok:
            t_ref = t0 if t0 is not None else setup.R.T @ _direction(a0)
            features, sigma = _parallax_features(setup, features, t_ref, rate_cov)
        if frame.ok and len(features[0]) >= setup.params.min_wind_features:
            self.parallax.add(k)
            for factor in _wind_factors(frame, setup, features, t_ref, sigma):
                graph.add(factor)
            if rate_cov is not None and np.all(np.isfinite(rate_cov)):
                self.fits[k] = (features, sigma, rate_cov)
        self.previous = a0
        return graph, values, [A(k)]

    def update_previous(self, angles):
        self.previous = np.asarray(angles, float)

    def rate_term(self, k, angles):
        """Covariance (2x2, rad^2) the error of stage one's rates adds to frame ``k``'s angles.

        The rates' error is common to all of a frame's features (their per-feature sigmas only
        count its share of each residual, as if independent): it shifts the frame's flow-line
        fit by ``G d`` (:func:`vgraph.factors.gtsam_factors.wind_angle_rate_sensitivity`), hence
        ``G C_omega G^T``. Stage one's errors are correlated over neighbouring frames (its
        random walk), so the angle walk does not average them away: the term is added to the
        graph's marginal as it stands. Zero for frames without features or covariance.
        """
        if k not in self.fits:
            return np.zeros((2, 2))
        features, sigma, cov = self.fits[k]
        p = self.setup.params
        G = gf.wind_angle_rate_sensitivity(*features, self.setup.R, angles, sigma,
                                           p.robust_kernel, p.robust_threshold)
        return G @ cov @ G.T

    def estimate(self, k, omega, cov_omega, angles, cov_angles):
        """Frame ``k``'s FrameEstimate from stage one's rates and their covariance (body axes)
        and the angles with the graph's marginal covariance (:meth:`rate_term` added here)."""
        return _estimate(self.setup.frames[k], omega, _sigma_of(cov_omega), angles,
                         _sigma_of(cov_angles + self.rate_term(k, angles)), self.setup.params,
                         k in self.parallax)


def _direction(angles):
    return velocity_direction_from_wind_angles(angles[0], angles[1])


# --------------------------------------------------------------------------- output

def _covariance(cov_fn, key, n):
    """Marginal covariance of ``key`` (n x n), NaN if GTSAM cannot give it."""
    if cov_fn is None:
        return np.full((n, n), np.nan)
    try:
        return np.asarray(cov_fn(key), dtype=float)
    except RuntimeError:
        return np.full((n, n), np.nan)


def _sigma_of(cov):
    return np.sqrt(np.clip(np.diag(cov), 0.0, None))


def _estimate(frame, omega, sig_omega, angles, sig_angles, params, parallax=True):
    """One FrameEstimate. Status ``prior_only`` without features; ``no_parallax`` (angles NaN,
    their sigmas kept) where the frame had too few parallax features for stage two
    (``parallax`` False: its angles would be the walk's alone) or alpha's or beta's sigma
    exceeds ``params.max_wind_sigma_rad``."""
    status = Status.OK if frame.ok else Status.PRIOR_ONLY
    alpha, beta = float(angles[0]), float(angles[1])
    if status == Status.OK and (not parallax  # NaN sigma: unknown, kept
                           or np.max(sig_angles) > params.max_wind_sigma_rad):
        status, alpha, beta = Status.NO_PARALLAX, np.nan, np.nan
    return FrameEstimate(t_s=frame.t_s, omega=np.asarray(omega, float).copy(),
                         alpha=alpha, beta=beta,
                         sigma_omega=np.asarray(sig_omega, float).copy(),
                         sigma_alpha=float(sig_angles[0]), sigma_beta=float(sig_angles[1]),
                         n_features=len(frame.flow) if frame.ok else 0,
                         status=status)


def _progress(iterable, progress, desc, total=None):
    return tqdm(iterable, desc=desc, total=total, disable=not progress, file=sys.stderr,
                leave=False)


def _merge(graph, values, parts):
    for g, v, _ in parts:
        graph.push_back(g)
        values.insert(v)


def _lm(graph, values, params):
    lm = gtsam.LevenbergMarquardtParams()
    lm.setMaxIterations(int(params.max_iterations))
    # 1e-6 of the cost is far below the noise; tighter tolerances only add damped retries.
    lm.setRelativeErrorTol(LM_RELATIVE_ERROR_TOL)
    # Stop once a step gains less than LM_COST_DECREASE_PER_DIM per unknown: such gains are
    # below what fitting the noise alone gives (chi^2 drops by ~1/2 per freed unknown).
    lm.setAbsoluteErrorTol(LM_COST_DECREASE_PER_DIM * float(values.dim()))
    return gtsam.LevenbergMarquardtOptimizer(graph, values, lm).optimize()


def _marginals(graph, result):
    try:
        return gtsam.Marginals(graph, result)
    except RuntimeError:
        return None


class _GraphEstimator:
    """Common interface: ``estimate(flows, camera, progress=False) -> list[FrameEstimate]``."""

    #: A causal estimator may not estimate the pixel noise from the whole log.
    _causal = False

    def __init__(self, params=None, **overrides):
        params = GraphParameters() if params is None else params
        if not isinstance(params, GraphParameters):
            raise TypeError("params must be a GraphParameters")
        self.params = replace(params, **overrides) if overrides else params

    def estimate(self, flows, camera, progress=False):
        """Rates and wind-axis angles at every flow.

        Parameters
        ----------
        flows : sequence of FrameFlow
            One per frame, times strictly increasing.
        camera : vgraph.datasets.camera.CameraModel
            Focal length (for the noise) and mount.
        progress : bool
            Progress bar on stderr.

        Returns
        -------
        list of FrameEstimate
            One per flow, in order; body axes. Status ``ok``, ``prior_only`` or
            ``no_parallax``.
        """
        setup = _prepare(flows, camera, self.params, causal=self._causal)
        return self._run(setup, progress)


class SmootherEstimator(_GraphEstimator):
    """Offline smoother: batch Levenberg-Marquardt over the whole log, both stages."""

    def _run(self, setup, progress):
        K = len(setup.frames)
        one = _StageOne(setup)
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        _merge(graph, values, (one.frame(k) for k in _progress(range(K), progress, "rates graph")))
        result = _lm(graph, values, setup.params)
        marg = _marginals(graph, result)
        omegas = [result.atVector(W(k)) for k in range(K)]
        dirs = [result.atUnit3(T(k)).point3() if setup.frames[k].ok else None for k in range(K)]
        covs = [_covariance(marg.marginalCovariance if marg else None, W(k), 3)
                for k in range(K)]
        two = _StageTwo(setup)
        graph2, values2 = gtsam.NonlinearFactorGraph(), gtsam.Values()
        _merge(graph2, values2, (two.frame(k, omegas[k], dirs[k], covs[k])
                                 for k in _progress(range(K), progress, "wind-angle graph")))
        result2 = _lm(graph2, values2, setup.params)
        marg2 = _marginals(graph2, result2)
        return [two.estimate(k, omegas[k], covs[k], result2.atVector(A(k)),
                             _covariance(marg2.marginalCovariance if marg2 else None, A(k), 2))
                for k in range(K)]


def _isam2_params(params):
    p = gtsam.ISAM2Params()
    p.setRelinearizeThreshold(float(params.relinearize_threshold))
    p.relinearizeSkip = 1
    return p


def _extra_updates(k, params):
    """Extra iSAM2 iterations after adding frame ``k``: more at the start, whose initial values
    are only the nominal guess (each update is one Gauss-Newton step on the affected keys)."""
    return params.isam2_iterations - 1 + (FIRST_FRAME_EXTRA_UPDATES if k == 0 else 0)


class IncrementalEstimator(_GraphEstimator):
    """``gtsam.ISAM2`` fed one frame at a time; returns the final (smoothed) estimates."""

    def _run(self, setup, progress):
        K, p = len(setup.frames), setup.params
        isam = gtsam.ISAM2(_isam2_params(p))
        one = _StageOne(setup)
        for k in _progress(range(K), progress, "iSAM2 rates"):
            graph, values, _ = one.frame(k)
            isam.update(graph, values)
            for _ in range(_extra_updates(k, p)):
                isam.update()
            est = isam.calculateEstimate()
            t_k = est.atUnit3(T(k)).point3() if setup.frames[k].ok else one.previous[1]
            one.update_previous(est.atVector(W(k)), t_k)
        result = isam.calculateEstimate()
        omegas = [result.atVector(W(k)) for k in range(K)]
        dirs = [result.atUnit3(T(k)).point3() if setup.frames[k].ok else None for k in range(K)]
        isam2 = gtsam.ISAM2(_isam2_params(p))
        two = _StageTwo(setup)
        covs = [_covariance(isam.marginalCovariance, W(k), 3) for k in range(K)]
        for k in _progress(range(K), progress, "iSAM2 wind angles"):
            graph, values, _ = two.frame(k, omegas[k], dirs[k], covs[k])
            isam2.update(graph, values)
            for _ in range(_extra_updates(k, p)):
                isam2.update()
        result2 = isam2.calculateEstimate()
        return [two.estimate(k, omegas[k], covs[k], result2.atVector(A(k)),
                             _covariance(isam2.marginalCovariance, A(k), 2))
                for k in range(K)]


class FixedLagEstimator(_GraphEstimator):
    """Causal sliding-window smoother (``gtsam.IncrementalFixedLagSmoother``).

    The estimate reported at frame ``k`` is the window's estimate of frame ``k`` right after
    frame ``k`` was added: it never uses later frames.

    Parameters
    ----------
    lag_s : float
        Window length, s; variables older than this are marginalised out.
    params : GraphParameters, optional
    noise_warmup_s : float
        With ``pixel_noise_px`` None: the pixel noise is estimated from the frames of the first
        this many seconds once they have arrived (:data:`FALLBACK_PIXEL_NOISE_PX` before).
    **overrides
        Fields of :class:`GraphParameters` to change.
    """

    _causal = True

    def __init__(self, lag_s=1.0, params=None, noise_warmup_s=NOISE_WARMUP_S, **overrides):
        super().__init__(params, **overrides)
        if not (np.isfinite(lag_s) and lag_s > 0):
            raise ValueError(f"lag_s must be positive and finite, got {lag_s!r}")
        if not (np.isfinite(noise_warmup_s) and noise_warmup_s >= 0):
            raise ValueError(f"noise_warmup_s must be non-negative and finite, "
                             f"got {noise_warmup_s!r}")
        self.lag_s = float(lag_s)
        self.noise_warmup_s = float(noise_warmup_s)

    def _causal_noise(self, setup, k):
        """Flow noise (1/s) from frames ``0..k`` only (the ones seen so far): as
        :func:`_estimated_flow_noise`, with their own median frame interval."""
        t = np.array([f.t_s for f in setup.frames[:k + 1]])
        dt = float(np.median(np.diff(t))) if k > 0 else float(setup.dt[0])
        return _estimated_flow_noise(setup.frames[:k + 1], setup.R,
                                     setup.focal * np.sqrt(2.0) * dt, setup.params)

    def _run(self, setup, progress):
        K, p = len(setup.frames), setup.params
        if K > 1 and self.lag_s <= float(np.max(setup.dt[1:])):
            raise ValueError(f"lag_s = {self.lag_s} s must exceed the largest interval between "
                             f"flows ({float(np.max(setup.dt[1:])):.3g} s)")
        s1 = gtsam.IncrementalFixedLagSmoother(self.lag_s, _isam2_params(p))
        s2 = gtsam.IncrementalFixedLagSmoother(self.lag_s, _isam2_params(p))
        one, two = _StageOne(setup), _StageTwo(setup)
        # Pixel noise not given: FALLBACK_PIXEL_NOISE_PX until the frames of the first
        # noise_warmup_s have arrived, then estimated from those frames and frozen.
        noise_pending = p.pixel_noise_px is None
        out = []
        for k in _progress(range(K), progress, "fixed-lag"):
            frame = setup.frames[k]
            if noise_pending and frame.t_s - setup.frames[0].t_s >= self.noise_warmup_s:
                setup.sigma_flow = self._causal_noise(setup, k)
                noise_pending = False
            # Only link directions still inside the window (older ones are marginalised).
            graph, values, keys = one.frame(k, max_direction_gap_s=0.5 * self.lag_s)
            s1.update(graph, values, {key: frame.t_s for key in keys})
            for _ in range(_extra_updates(k, p)):
                s1.update()
            est = s1.calculateEstimate()
            omega = est.atVector(W(k))
            t_k = est.atUnit3(T(k)).point3() if frame.ok else None
            one.update_previous(omega, t_k if t_k is not None else one.previous[1])
            cov_w = _covariance(s1.marginalCovariance, W(k), 3)
            graph2, values2, keys2 = two.frame(k, omega, t_k, cov_w)
            s2.update(graph2, values2, {key: frame.t_s for key in keys2})
            for _ in range(_extra_updates(k, p)):
                s2.update()
            angles = s2.calculateEstimate().atVector(A(k))
            two.update_previous(angles)
            out.append(two.estimate(k, omega, cov_w, angles,
                                    _covariance(s2.marginalCovariance, A(k), 2)))
            two.fits.pop(k, None)  # only the newest frame's is needed
        return out


#: Estimator class of each mode name used by the pipeline and the CLI.
ESTIMATORS = {"smoother": SmootherEstimator, "isam2": IncrementalEstimator,
              "fixed-lag": FixedLagEstimator}
