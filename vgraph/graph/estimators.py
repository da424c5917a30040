"""The three factor-graph estimators: one two-stage skeleton over three backends.

Stage one (rates, :mod:`vgraph.graph.rates`) -> its estimate and marginals -> stage two
(wind-axis angles, :mod:`vgraph.graph.wind_angles`) -> one FrameEstimate per flow. The
estimators differ only in their backend (:mod:`vgraph.graph.backends`) and in when they report:

* :class:`SmootherEstimator`: batch Levenberg-Marquardt over the whole log (offline; every
  estimate uses all data).
* :class:`IncrementalEstimator`: ``gtsam.ISAM2`` fed frame by frame; reports the final estimates.
* :class:`FixedLagEstimator`: ``gtsam.IncrementalFixedLagSmoother``, both stages per frame;
  reports at each frame what was known at that frame (causal).
"""
import sys
from dataclasses import replace

import numpy as np
from gtsam.symbol_shorthand import A, T, W
from tqdm import tqdm

from vgraph.results import FrameEstimate, Status

from .backends import BatchBackend, FixedLagBackend, ISAM2Backend
from .attitude import chord_motion_factor, relative_rotation_factor, unexplained_frames
from .chords import (chord_factor, direction_chord_factor, measure_chord, measure_chords,
                     unexplained_directions)
from .consistency import frame_disagreement, largest, offline_disagreement, widened
from .noise import CausalFlowNoise
from .parameters import (NOISE_WARMUP_S, SCREENING_PASSES, SCREENING_SETTLED,
                         GraphParameters)
from .prepare import prepare_log
from .screening import (SCREENING_CHORD_LAG_S, CausalScreening, causal_screening_lag_s,
                        contaminated, inconsistent_tracks, untouched_frames)
from .rates import RateStage
from .wind_angles import WindAngleStage


def progress_steps(total, stage, progress):
    """``range(total)``, reporting progress: a tqdm bar on stderr if ``progress`` is True, or
    ``progress(stage, done, total)`` after each step (and once with ``done = 0``) if callable."""
    if callable(progress):
        progress(stage, 0, total)
        for k in range(total):
            yield k
            progress(stage, k + 1, total)
    else:
        yield from tqdm(range(total), desc=stage, disable=not progress, file=sys.stderr,
                        leave=False)


def sigma_of(cov):
    """Standard deviations of a covariance matrix (negative diagonal entries clipped to 0)."""
    return np.sqrt(np.clip(np.diag(cov), 0.0, None))


def frame_estimate(frame, omega, cov_omega, angles, cov_angles, params, parallax=True):
    """One FrameEstimate from a frame's rates and angles and their covariances.

    Status ``prior_only`` without features; ``no_parallax`` (angles NaN, their sigmas kept)
    where the frame had too few parallax features for stage two (``parallax`` False: its
    angles would be the walk's alone) or alpha's or beta's sigma exceeds
    ``params.max_wind_sigma_rad``.
    """
    sig_omega, sig_angles = sigma_of(cov_omega), sigma_of(cov_angles)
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


class TwoStageRun:
    """One estimation run: both stages' builders, each with its backend.

    The skeleton's steps, per frame ``k``: :meth:`add_rates`, :meth:`rates_of` (stage one's
    estimate and marginal), :meth:`add_angles`, :meth:`report`. An offline estimator takes each
    step over all frames before the next; the fixed-lag smoother takes all four per frame.
    """

    def __init__(self, log, rate_backend, angle_backend, warm=None, keep=None, rotations=None):
        self.log = log
        self.rates = RateStage(log, warm, keep, rotations,
                               stacked=not rate_backend.incremental,
                               incremental=rate_backend.incremental)
        if not rate_backend.incremental:
            rate_backend.cost = self.rates.cost  # the stacked factors without their callbacks
        self.angles = WindAngleStage(log)
        self.rate_backend, self.angle_backend = rate_backend, angle_backend
        #: Chords measured so far, by the pair's last frame.
        self.chords = {}

    def add_rates(self, k, sigma_flow, max_direction_gap_s=np.inf):
        """Stage one: frame ``k``'s factors into the rate backend; an incremental backend's
        estimate of frame ``k`` is where frame ``k + 1`` starts."""
        frame = self.log.frames[k]
        graph, values, keys = self.rates.frame(k, sigma_flow, max_direction_gap_s)
        self.rate_backend.add(graph, values, keys, frame.t_s)
        if self.rate_backend.incremental:
            est = self.rate_backend.estimate()
            t_k = est.atUnit3(T(k)).point3() if frame.ok else self.rates.previous[1]
            self.rates.update_previous(est.atVector(W(k)), t_k)

    def rates_of(self, k, marginal=True):
        """(omega_body, t_cam or None without features, rate covariance 3x3) of frame ``k``,
        from the rate backend's current estimate; the covariance None unless ``marginal``."""
        est = self.rate_backend.estimate()
        t_cam = est.atUnit3(T(k)).point3() if self.log.frames[k].ok else None
        cov = self.rate_backend.marginal(W(k), 3) if marginal else None
        return est.atVector(W(k)), t_cam, cov

    def add_angles(self, k, sigma_flow, omega_body, t_cam, rate_cov, extra=(), tracks=None):
        """Stage two: frame ``k``'s factors, given stage one's values, into the angle backend;
        ``extra``: more factors over this and earlier frames' angle keys (chords); ``tracks``:
        which features stage two may use (:meth:`vgraph.graph.wind_angles.WindAngleStage.frame`)."""
        graph, values, keys = self.angles.frame(k, self.log.wind_flow_noise(sigma_flow),
                                                omega_body, t_cam, rate_cov, tracks)
        for factor in extra:
            graph.add(factor)
        self.angle_backend.add(graph, values, keys, self.log.frames[k].t_s)

    def chord_lag_frames(self):
        """Frames between a chord's two ends (0: no chords)."""
        lag_s = self.log.chord_lag_s
        return max(1, int(round(lag_s / self.log.dt_s[0]))) if lag_s > 0 else 0

    def chord_between(self, i, j, omegas, t_mid, sigma_flow):
        """The :class:`~vgraph.graph.chords.Chord` of frames ``i`` and ``j`` or None, from the
        body rates ``omegas`` of frames ``i .. j`` and stage one's direction ``t_mid`` at the
        middle frame (None: the body x axis)."""
        log, p = self.log, self.log.params
        sigma_bearing = log.position_noise(sigma_flow)  # rad: pixel noise / focal
        return measure_chord(log.frames, log.R_body_paper, omegas, i, j, sigma_bearing,
                             p.robust_kernel, p.robust_threshold, t_mid)

    def chords_between(self, lag, rates, sigma_flow):
        """:meth:`chord_between` of every pair ``(j - lag, j)`` of the log, solved together
        (:func:`~vgraph.graph.chords.measure_chords`), from stage one's ``rates`` (as
        :meth:`rates_of` gives them): ``{j: Chord or None}``."""
        log, p = self.log, self.log.params
        sigma_bearing = log.position_noise(sigma_flow)  # rad: pixel noise / focal
        omegas = np.array([r[0] for r in rates])
        ends = range(lag, len(rates))
        chords = measure_chords(log.frames, log.R_body_paper,
                                [omegas[j - lag:j + 1] for j in ends],
                                [(j - lag, j) for j in ends], sigma_bearing, p.robust_kernel,
                                p.robust_threshold, [rates[(2 * j - lag) // 2][1] for j in ends])
        return dict(zip(ends, chords))

    def chord_factors(self, i, j, omegas, t_mid, sigma_flow, chord=False):
        """The chord factor of frames ``i`` and ``j`` (a list of at most one)
        (:meth:`chord_between`, unless ``chord``, already measured, is given). The frames it
        spans count as having wind-angle evidence."""
        if chord is False:
            chord = self.chord_between(i, j, omegas, t_mid, sigma_flow)
        if chord is None:
            return []
        self.chords[j] = chord
        self.angles.parallax.update(range(i, j + 1))
        return [chord_factor(chord)]

    def screening_chords(self, rates, sigma_flow):
        """Chords over :data:`~vgraph.graph.screening.SCREENING_CHORD_LAG_S`, for the track
        screening alone: a track too short for the factors' chords still spans these."""
        chords = self.chords_between(self.screening_lag_frames(), rates, sigma_flow)
        return [c for c in chords.values() if c is not None]

    def chord_ending_at(self, k, sigma_flow):
        """The chord factors of the pair ending at frame ``k``, from the rate backend's current
        estimates of frames ``k - lag .. k``: causal."""
        lag = self.chord_lag_frames()
        if lag == 0 or k - lag < 0:
            return []
        return self.chord_factors(k - lag, k, *self._window_rates(k - lag, k), sigma_flow)

    def screening_chord_ending_at(self, k, sigma_flow, lag_s=SCREENING_CHORD_LAG_S):
        """The screening's chord (:meth:`screening_chords`, over ``lag_s`` s) ending at frame
        ``k``, or None: causal."""
        lag = self.screening_lag_frames(lag_s)
        if k - lag < 0:
            return None
        return self.chord_between(k - lag, k, *self._window_rates(k - lag, k), sigma_flow)

    def _window_rates(self, i, k):
        """(body rates of frames ``i .. k`` (k - i + 1, 3), stage one's direction at the middle
        frame or None) from the rate backend's current estimate."""
        est = self.rate_backend.estimate()
        omegas = np.array([est.atVector(W(m)) for m in range(i, k + 1)])
        mid = (i + k) // 2
        return omegas, (est.atUnit3(T(mid)).point3() if self.log.frames[mid].ok else None)

    def screening_lag_frames(self, lag_s=SCREENING_CHORD_LAG_S):
        """Frames between a screening chord's two ends, ``lag_s`` s apart."""
        return max(2, int(round(lag_s / self.log.dt_s[0])))

    def chords_ending(self, rates, sigma_flow):
        """``{j: chord factors of the pair (j - lag, j)}`` from stage one's ``rates`` (as
        :meth:`rates_of` gives them), empty without chords."""
        lag = self.chord_lag_frames()
        if lag == 0:
            return {}
        return {j: self.chord_factors(j - lag, j, None, None, sigma_flow, chord)
                for j, chord in self.chords_between(lag, rates, sigma_flow).items()}

    def rotation_factors(self):
        """``{j: factors}`` of the chords measured so far, for stage one's attitude pass (each
        pair's relative rotation, :mod:`vgraph.graph.attitude`, with ``chord_rotations``; its
        direction over the pair's ``T`` keys, :func:`~vgraph.graph.chords.direction_chord_factor`,
        with ``chord_directions``, where every frame of the pair has one; with both, one
        :func:`~vgraph.graph.attitude.chord_motion_factor` with their joint covariance), or
        None if both are off or there are no chords."""
        p, log = self.log.params, self.log
        if not ((p.chord_rotations or p.chord_directions) and self.chords):
            return None
        out = {}
        for j, c in self.chords.items():
            directions = (p.chord_directions
                          and all(log.frames[m].ok for m in range(c.i, c.j + 1)))
            if directions and p.chord_rotations and c.cov_cross is not None:
                out[j] = [chord_motion_factor(c, log.R_body_paper)]  # correlated: together
            elif directions:
                out[j] = [direction_chord_factor(c, log.R_body_paper)]
            elif p.chord_rotations:
                out[j] = [relative_rotation_factor(c, log.R_body_paper)]
        return out

    def report(self, k, omega_body, rate_cov, t_cam, sigma_flow, omega_measured=None):
        """Frame ``k``'s FrameEstimate from the angle backend's current estimate; ``t_cam``,
        ``sigma_flow``: stage one's direction and the flow noise, for the contamination test,
        which removes ``omega_measured`` (the rates the frame's flow measures,
        :meth:`vgraph.graph.prepare.PreparedLog.measured_rates`; default ``omega_body``)."""
        angles = self.angle_backend.estimate().atVector(A(k))
        cov = self.angles.angle_covariance(k, angles, self.angle_backend.marginal(A(k), 2))
        est = frame_estimate(self.log.frames[k], omega_body, rate_cov, angles, cov,
                             self.log.params, k in self.angles.parallax)
        if omega_measured is None:
            omega_measured = omega_body
        if est.status == Status.OK and contaminated(self.log, k, omega_measured, t_cam,
                                                     sigma_flow):
            est = replace(est, status=Status.CONTAMINATED)
        return est


def stencil_bends(log, rates):
    """Per frame, the covariance (3, 3), (rad/s)^2, that the instantaneous model's error adds to
    its reported rates: ``d d^T``, ``d`` the stencil's average of the estimated rates
    (:func:`vgraph.factors.stencils.stencil_rate_coefficients`: what the frame's flow measured)
    minus the frame's own. Where the rates bend within a stencil (a roll's onset: p from 0 to
    8-15 deg/s within a frame) the flow measures their average, 1-3 deg/s from the rates at the
    frame, at sigmas of 0.05-0.1; where they are smooth ``d`` is small
    (docs/tuning.md#the-rates-sigma-where-they-bend-within-a-stencil-session-10). Zeros with
    ``stencil_rates`` (the model has the average) and where a frame's stencil is unknown or
    reaches outside the log. ``rates``: per frame ``(omega_body, t_cam, covariance)``."""
    if log.params.stencil_rates:
        return np.zeros((len(rates), 3, 3))
    omegas = np.array([r[0] for r in rates], dtype=float)
    d = log.stencil_average(omegas) - omegas
    return d[:, :, None] * d[:, None, :]


def measured(log, rates):
    """``rates`` (per frame ``(omega_body, t_cam, covariance)``, as
    :meth:`TwoStageRun.rates_of` gives them) with each frame's rates replaced by those its flow
    measures (:meth:`vgraph.graph.prepare.PreparedLog.measured_rates`); the covariance is the
    frame's own key's (the neighbours' rates are nearly as well known and tied to it by the
    walk)."""
    if not any(log.rate_stencil(k) is not None for k in range(len(rates))):
        return rates
    omegas = log.measured_rates(np.array([r[0] for r in rates]))
    return [(w, t, cov) for w, (_, t, cov) in zip(omegas, rates)]


class GraphEstimator:
    """Common interface: ``estimate(flows, camera, progress=False) -> list[FrameEstimate]``.

    Parameters
    ----------
    params : GraphParameters, optional
    **overrides
        Fields of :class:`GraphParameters` to change.
    """

    #: A causal estimator may not estimate the pixel noise from the whole log.
    causal = False

    def __init__(self, params=None, **overrides):
        params = GraphParameters() if params is None else params
        if not isinstance(params, GraphParameters):
            raise TypeError("params must be a GraphParameters")
        self.params = replace(params, **overrides) if overrides else params

    def backend(self):
        """A new backend for one stage of one run."""
        raise NotImplementedError

    def estimate(self, flows, camera, progress=False):
        """Rates and wind-axis angles at every flow.

        Parameters
        ----------
        flows : sequence of FrameFlow
            One per frame, times strictly increasing.
        camera : vgraph.datasets.camera.CameraModel
            Focal length (for the noise) and mount.
        progress : bool or callable
            True: progress bar on stderr; a callable is called as ``progress(stage, done,
            total)`` (stage ``"rates"`` then ``"wind angles"`` offline, ``"frames"`` causal).

        Returns
        -------
        list of FrameEstimate
            One per flow, in order; body axes. Status ``ok``, ``prior_only`` or
            ``no_parallax``.
        """
        log = prepare_log(flows, camera, self.params, causal=self.causal)
        return self._run(log, progress)

    def _run(self, log, progress, reported=None):
        """The offline skeleton: stage one over every frame; the track screening (stage one
        again without the inconsistent tracks, until the set of them settles); with chords,
        stage one again with their measured rotations (:mod:`vgraph.graph.attitude`) and
        directions; stage two. The FrameEstimates of the frames ``reported`` (a range; default
        all), in order: a chunk of a long log reports its middle alone
        (:mod:`vgraph.graph.chunked`)."""
        K, sigma = len(log.frames), log.sigma_flow
        run, rates = self._rates(log, progress, "rates")
        chords = run.chords_ending(rates, sigma)
        rejected = set()
        for _ in range(SCREENING_PASSES):
            found = inconsistent_tracks(
                log, measured(log, rates),
                list(run.chords.values()) + run.screening_chords(rates, sigma))
            if len(found ^ rejected) <= SCREENING_SETTLED * len(found):
                break  # settled: the tracks on the edge of the test change nothing measurable
            keep = untouched_frames(log, found ^ rejected)
            rejected = found
            log = log.without_tracks(rejected)
            run, rates = self._rates(log, progress, "rates (screened)",
                                     warm=[(r[0], r[1]) for r in rates], keep=keep)
            chords = run.chords_ending(rates, sigma)
        # The chords of the screened tracks: a drifting track would bend their rotations.
        rotations = run.rotation_factors()
        if rotations is not None and self._chords_unexplained(log, run, rates):
            # Stage one again with the chords' rotations and directions, every frame from where
            # it was. The rotations carry whole stretches out of a weak-parallax valley, slowly
            # (a few tens of cost units per step): the stopping gain asked is one frame's.
            run, rates = self._rates(log, progress, "rates (long baseline)",
                                     warm=[(r[0], r[1]) for r in rates], keep=[True] * K,
                                     rotations=rotations, moving=1)
            chords = run.chords_ending(rates, sigma)
        # the marginals of the last pass alone: the screening and the chords use the estimates
        rates = [(w, t, run.rate_backend.marginal(W(k), 3)) for k, (w, t, _) in enumerate(rates)]
        # What each frame's flow measured (the stencil's average of the rates) is what stage
        # two and the checks remove from it; the rates reported are the keys' own.
        seen = measured(log, rates)
        for k in progress_steps(K, "wind angles", progress):
            run.add_angles(k, sigma, *seen[k], extra=chords.get(k, ()))
        bends = stencil_bends(log, rates)
        out = []
        for k in range(K) if reported is None else reported:
            est = run.report(k, rates[k][0], rates[k][2] + bends[k], rates[k][1], sigma,
                             seen[k][0])
            # stage two's chords may carry a direction the frame's own flow rejects: say so
            off = offline_disagreement(log.frames[k], sigma * log.noise_scale(k), log.params,
                                       seen[k][0], rates[k][1], (est.alpha, est.beta))
            out.append(est if off is None else widened(est, off))
        return out

    @staticmethod
    def _chords_unexplained(log, run, rates):
        """Whether stage one's ``rates`` (per frame ``(omega_body, t_cam, ...)``) miss a chord's
        measured rotation or direction (whichever the attitude pass takes): whether that pass
        would move them."""
        p, chords = log.params, run.chords.values()
        if p.chord_rotations and unexplained_frames(
                chords, np.array([r[0] for r in rates]),
                np.array([f.t_s for f in log.frames]), log.R_body_paper):
            return True
        return bool(p.chord_directions and unexplained_directions(
            chords, [r[1] for r in rates], log.R_body_paper))

    def _rates(self, log, progress, stage, warm=None, keep=None, rotations=None, moving=None):
        """``(run, rates)``: a new run with stage one over every frame of ``log``, and each
        frame's stage-one values (:meth:`TwoStageRun.rates_of`); ``warm``, ``keep``: where an
        earlier pass left each frame, and which frames start there; ``rotations``: the
        chords' relative-rotation factors by later frame (:class:`vgraph.graph.rates.RateStage`);
        ``moving``: how many frames start away from their optimum (default: those not kept).
        The rates' covariances are None (:meth:`TwoStageRun.rates_of` without marginals).
        """
        run = TwoStageRun(log, self.backend(), self.backend(), warm, keep, rotations)
        if moving is None and keep is not None:
            moving = keep.count(False)
        if moving is not None:
            # five unknowns (rates, direction) per frame that starts away from its optimum
            run.rate_backend.free_dims = 5 * max(1, moving)
        if not run.rate_backend.incremental:
            run.rates.search_valleys(log.sigma_flow)
        for k in progress_steps(len(log.frames), stage, progress):
            run.add_rates(k, log.sigma_flow)
        return run, [run.rates_of(k, marginal=False) for k in range(len(log.frames))]


class SmootherEstimator(GraphEstimator):
    """Offline smoother: batch Levenberg-Marquardt over the whole log, both stages."""

    def backend(self):
        return BatchBackend(self.params)


class IncrementalEstimator(GraphEstimator):
    """``gtsam.ISAM2`` fed one frame at a time; returns the final (smoothed) estimates."""

    def backend(self):
        return ISAM2Backend(self.params)


class FixedLagEstimator(GraphEstimator):
    """Causal sliding-window smoother (``gtsam.IncrementalFixedLagSmoother``).

    The estimate reported at frame ``k`` is the window's estimate of frame ``k`` right after
    frame ``k`` was added: it never uses later frames. The valley search is off by default.
    The track screening runs causally (:class:`vgraph.graph.screening.CausalScreening`: a new
    track is used once a chord has tested it), and the rates' walk has a Huber kernel
    (``GraphParameters.rate_walk_huber``): a causal estimate cannot see a manoeuvre's far side.

    Parameters
    ----------
    lag_s : float
        Window length, s; variables older than this are marginalised out.
    params : GraphParameters, optional
    noise_warmup_s : float
        With ``pixel_noise_px`` None: the pixel noise is estimated from the frames of the first
        this many seconds once they have arrived (:class:`vgraph.graph.noise.CausalFlowNoise`).
    **overrides
        Fields of :class:`GraphParameters` to change.
    """

    causal = True

    def __init__(self, lag_s=1.0, params=None, noise_warmup_s=NOISE_WARMUP_S, **overrides):
        super().__init__(params, **overrides)
        if not (np.isfinite(lag_s) and lag_s > 0):
            raise ValueError(f"lag_s must be positive and finite, got {lag_s!r}")
        if not (np.isfinite(noise_warmup_s) and noise_warmup_s >= 0):
            raise ValueError(f"noise_warmup_s must be non-negative and finite, "
                             f"got {noise_warmup_s!r}")
        self.lag_s = float(lag_s)
        self.noise_warmup_s = float(noise_warmup_s)

    def backend(self):
        return FixedLagBackend(self.params, self.lag_s)

    def _run(self, log, progress):
        """The skeleton's four steps per frame, reported as each frame arrives."""
        K = len(log.frames)
        if K > 1 and self.lag_s <= float(np.max(log.dt_s[1:])):
            raise ValueError(f"lag_s = {self.lag_s} s must exceed the largest interval between "
                             f"flows ({float(np.max(log.dt_s[1:])):.3g} s)")
        if log.chord_lag_s > 0 and not log.chord_lag_s + float(np.max(log.dt_s)) < self.lag_s:
            raise ValueError(f"chord_lag_s = {log.chord_lag_s} s needs a fixed-lag window longer "
                             f"than itself by a frame interval (lag_s = {self.lag_s} s)")
        run = TwoStageRun(log, self.backend(), self.backend())
        noise = CausalFlowNoise(log, self.noise_warmup_s)
        screening = CausalScreening(log)
        screen_lag_s = causal_screening_lag_s(self.lag_s)
        out, recent = [], []
        for k in progress_steps(K, "frames", progress):
            sigma = noise.at(k)
            screening.screen(k)
            # Only link directions still inside the window (older ones are marginalised).
            run.add_rates(k, sigma, max_direction_gap_s=0.5 * self.lag_s)
            omega, t_cam, rate_cov = run.rates_of(k)
            chords = run.chord_ending_at(k, sigma)
            tested = [run.chords[k]] if chords else []
            screening.record(k, omega, t_cam, sigma,
                             tested + [run.screening_chord_ending_at(k, sigma, screen_lag_s)])
            run.add_angles(k, sigma, omega, t_cam, rate_cov, extra=chords,
                           tracks=screening.tested)
            est = run.report(k, omega, rate_cov, t_cam, sigma)
            # the window may carry a valley its frames no longer support: say how far off,
            # for as long as the contradicting frame is inside the window
            off = frame_disagreement(log.frames[k], sigma * log.noise_scale(k), log.params,
                                     omega, t_cam)
            if off is not None:
                recent.append((log.frames[k].t_s, off))
            recent = [(t, d) for t, d in recent if log.frames[k].t_s - t < self.lag_s]
            out.append(widened(est, largest(d for _, d in recent)) if recent else est)
            run.angles.update_previous(run.angle_backend.estimate().atVector(A(k)))
            run.angles.forget(k)
        return out


#: Estimator class of each mode name used by the pipeline and the CLI.
ESTIMATORS = {"smoother": SmootherEstimator, "isam2": IncrementalEstimator,
              "fixed-lag": FixedLagEstimator}
