"""Stage one: body rates and translation direction per frame (Eq. 38 over the frames).

Per frame ``k`` a ``Vector3`` key ``W(k)`` (body rates p, q, r, rad/s) and, if the frame has
features, a ``Unit3`` key ``T(k)`` (translation direction, paper camera axes). Every selected
feature gives an Eq. 38 factor over both (:mod:`vgraph.factors.gtsam_factors`); the rates and
the directions are chained by random walks (:mod:`vgraph.graph.priors`). Given measured relative
rotations (the chords'), each frame also gets an attitude key tied to the rates
(:mod:`vgraph.graph.attitude`).
"""
import gtsam
import numpy as np
from gtsam.symbol_shorthand import R as RKEY
from gtsam.symbol_shorthand import T, W

from vgraph.factors import gtsam_factors as gf
from vgraph.factors import track_factors as tf

from .attitude import attitude_step, gauge_prior, next_attitude
from .initial import initial_guess, nominal_direction, search_valleys_from_j3
from .priors import chain_start, direction_walk, rate_acceleration, rate_slope_change, rate_walk


def rates_factors(frame, params, sigma_flow, t_ref, stacked=None, stencil=None):
    """Stage-one feature factors of one frame (list).

    ``sigma_flow``: flow noise, 1/s (the whitened residual's sigma); the raw residual uses one
    sigma per frame at the direction ``t_ref``
    (:func:`~vgraph.factors.gtsam_factors.raw_residual_sigma`). ``stacked``: a
    :class:`~vgraph.factors.gtsam_factors.StackedRatesFoe` of the frame's rotation and
    kernel, to make the per-frame factor from (a batch solve's: the same factor, evaluated
    with every other frame's at once). ``stencil``: ``(offsets, coefficients)`` of the rates
    the frame's flow measures (:meth:`vgraph.graph.prepare.PreparedLog.rate_stencil`): the
    factors span ``W(k + offsets)`` and are evaluated at their weighted sum; None: ``W(k)``.
    """
    f, R, k = frame.flow, frame.R_body_paper, frame.k
    sigma = (sigma_flow if params.whitened
             else gf.raw_residual_sigma(f.mu, f.nu, t_ref, sigma_flow))
    keys, c = (W(k), None) if stencil is None else ([W(k + o) for o in stencil[0]], stencil[1])
    if params.layout == "frame" and stacked is not None:
        return [stacked.factor(keys, T(k), f.mu, f.nu, f.mu_dot, f.nu_dot, sigma, c)]
    if params.layout == "frame":
        return [gf.rates_foe_frame_factor(keys, T(k), f.mu, f.nu, f.mu_dot, f.nu_dot, R, sigma,
                                          params.robust_kernel, params.robust_threshold,
                                          params.whitened, c)]
    noise = gf.noise_model(sigma, params.robust_kernel, params.robust_threshold)
    return [gf.rates_foe_factor(keys, T(k), f.mu[i], f.nu[i], f.mu_dot[i], f.nu_dot[i], R, noise,
                                params.whitened, c) for i in range(len(f))]


class RateStage:
    """Builds stage one's factors and initial values frame by frame, in frame order.

    Parameters
    ----------
    log : vgraph.graph.prepare.PreparedLog
    warm : list of (omega_body, t_cam or None), optional
        Per frame, an earlier solve of the same log (the screening's previous pass): one more
        candidate start (:func:`vgraph.graph.initial.initial_guess`).
    keep : list of bool, optional
        Per frame, whether its evidence is as in that solve (the screening left out nothing
        new): such a frame starts from its ``warm`` values alone, without the searches for
        other valleys, so that leaving out one track cannot move a frame it never touched.
    rotations : dict, optional
        ``{k: factors}``: relative-rotation factors whose later frame is ``k``
        (:func:`vgraph.graph.attitude.relative_rotation_factor`). Given (even empty), every
        frame gets an attitude key ``R(k)`` tied to its rates.
    stacked : bool
        Make the frames' factors from one
        :class:`~vgraph.factors.gtsam_factors.StackedRatesFoe` and the attitude steps' from one
        :class:`~vgraph.factors.track_factors.StackedAttitudeKinematics` (for a batch solve,
        which linearises every factor at one ``Values``; an incremental one relinearises a
        few).
    incremental : bool
        For an incremental solver, which cannot take a factor over a key it does not hold yet:
        a frame whose flow spans later frames' rates (:meth:`~vgraph.graph.prepare.PreparedLog.
        rate_stencil`) gets its factor with the last of them, and only where its direction is
        tied to an earlier one meanwhile (else it takes its own rates alone). A batch solve
        gets every frame's factor with its stencil's last frame too.

    Attributes
    ----------
    previous : (omega_body, t_cam)
        Where the next frame starts if no better candidate: the last frame's guess, or its
        estimate once :meth:`update_previous` has been called.
    """

    def __init__(self, log, warm=None, keep=None, rotations=None, stacked=False,
                 incremental=False):
        self.log = log
        self.incremental = incremental
        #: ``{k: [(frame, sigma_flow, t_ref, stencil)]}``: feature factors that wait for W(k).
        self._pending = {}
        p = log.params
        self.stacked = (gf.StackedRatesFoe(log.R_body_paper, p.robust_kernel,
                                           p.robust_threshold, p.whitened)
                        if stacked and p.layout == "frame" else None)
        self.stacked_steps = tf.StackedAttitudeKinematics() if stacked else None
        #: With ``stacked``, every factor made so far but the stacked ones (:meth:`cost`; an
        #: incremental solver's old factors are not kept).
        self.rest = gtsam.NonlinearFactorGraph() if stacked else None
        self.warm, self.keep = warm, keep
        self.rotations = rotations
        self._attitude = None  # (R, omega) of the last frame added, with attitude keys
        self.previous = (np.zeros(3), nominal_direction(log.R_body_paper))
        self.last_direction_k = None

    def frame(self, k, sigma_flow, max_direction_gap_s=np.inf):
        """(graph, values, keys) adding frame ``k`` with flow noise ``sigma_flow`` (1/s).

        The direction walk links ``T(k)`` to the last frame with features only if that frame
        is less than ``max_direction_gap_s`` earlier.
        """
        log, frame = self.log, self.log.frames[k]
        p = log.params
        sigma_flow = sigma_flow * log.noise_scale(k)   # the log's ends: one-sided differences
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        warm = None if self.warm is None or self.warm[k][1] is None else self.warm[k]
        if self._keeps_warm(k):
            omega0, t0 = (np.asarray(x, float) for x in warm)
        else:
            omega0, t0 = self._guess(frame, sigma_flow, warm)
        values.insert(W(k), omega0)
        keys = [W(k)]
        first, last = log.ends[0] and k == 1, log.ends[1] and k == len(log.frames) - 1
        self._add(graph, chain_start(W(k), omega0, p.initial_rate_sigma) if k == 0
                  else rate_walk(k, log, loose=(first or last) and len(log.frames) >= 3))
        if log.acceleration_psd is not None and k >= 2:
            self._add(graph, rate_acceleration(k, log))
        elif (log.ends[0] and k == 2) or (last and k >= 2):
            self._add(graph, rate_slope_change(k, log))
        if frame.ok:
            values.insert(T(k), gtsam.Unit3(t0))
            keys.append(T(k))
            j = self.last_direction_k
            walk = j is not None and frame.t_s - log.frames[j].t_s < max_direction_gap_s
            stencil = log.rate_stencil(k)
            if stencil is not None and self.incremental and not walk and max(stencil[0]) > 0:
                stencil = None  # T(k) must be determined by the factors it comes with
            due = k if stencil is None else k + max(0, max(stencil[0]))
            self._pending.setdefault(due, []).append((frame, sigma_flow, t0, stencil))
        # the feature factors whose last rate key is W(k): frame k's own, or an earlier frame's
        for waiting, sigma, t_ref, stencil in self._pending.pop(k, ()):
            for factor in rates_factors(waiting, p, sigma, t_ref, self.stacked, stencil):
                self._add(graph, factor, stacked=self.stacked is not None)
        if frame.ok:
            if walk:
                self._add(graph, direction_walk(j, k, log))
            self.last_direction_k = k
        if self.rotations is not None:
            self._add_attitude(k, omega0, graph, values, keys)
        self.previous = (omega0, t0)
        return graph, values, keys

    def search_valleys(self, sigma_flow):
        """The valley search of every frame that will need an initial guess, from its J3 solve,
        done ahead and together (:func:`~vgraph.graph.initial.search_valleys_from_j3`): the
        chain of guesses then looks each frame's up where the J3 solve is its best start. For a
        batch solve, before the first :meth:`frame` (an incremental one may change the flow
        noise or the frames as it goes)."""
        frames = [f for f in self.log.frames if not self._keeps_warm(f.k)]
        scales = {f.k: self.log.noise_scale(f.k) for f in frames}
        for scale in sorted(set(scales.values())):   # each frame at its own flow noise
            search_valleys_from_j3(self.log, [f for f in frames if scales[f.k] == scale],
                                   sigma_flow * scale)

    def _keeps_warm(self, k):
        """Frame ``k`` starts from its warm start as it is (kept, with features and a warm
        direction), without an initial guess."""
        return (self.log.frames[k].ok and self.keep is not None and self.keep[k]
                and self.warm is not None and self.warm[k][1] is not None)

    def _add(self, graph, factor, stacked=False):
        """``factor`` into ``graph``, and into :attr:`rest` unless a stacked one makes it."""
        graph.add(factor)
        if self.rest is not None and not stacked:
            self.rest.add(factor)

    def cost(self, values):
        """The summed error at ``values`` of every factor :meth:`frame` has made, as
        ``graph.error`` of them gives it to rounding: the stacked factors' from their one
        numpy pass each (filling their caches for a linearisation at ``values``), without a
        Python callback per factor; None where a stacked pass cannot run (then
        ``graph.error``); only with ``stacked``."""
        total = self.rest.error(values)
        for stacked in (self.stacked, self.stacked_steps):
            if stacked is not None:
                part = stacked.cost(values)
                if part is None:
                    return None
                total += part
        return total

    def _guess(self, frame, sigma_flow, warm):
        """:func:`~vgraph.graph.initial.initial_guess` of ``frame`` from ``self.previous``,
        looked up in the frame's ``guesses`` first (an overlapping chunk's, bit for bit)."""
        first = self.last_direction_k is None
        key = (b"".join(np.asarray(x, float).tobytes() for x in self.previous), first,
               None if warm is None else b"".join(np.asarray(x, float).tobytes() for x in warm),
               float(sigma_flow), self.log.valley_search_deg, self.log.params)
        if key not in frame.guesses:
            frame.guesses[key] = initial_guess(frame, self.log, sigma_flow, self.previous,
                                               first=first, warm=warm)
        return frame.guesses[key]

    def _add_attitude(self, k, omega0, graph, values, keys):
        """Frame ``k``'s attitude key, its kinematics (or the gauge) and the rotations ending
        at it."""
        if k == 0:
            R0 = np.eye(3)
            self._add(graph, gauge_prior(0))
        else:
            R_prev, omega_prev = self._attitude
            dt = float(self.log.dt_s[k])
            R0 = next_attitude(R_prev, omega_prev, omega0, dt)
            self._add(graph, attitude_step(k, dt, self.log.params.rate_psd, self.stacked_steps),
                      stacked=self.stacked_steps is not None)
        values.insert(RKEY(k), gtsam.Rot3(R0))
        keys.append(RKEY(k))
        for factor in self.rotations.get(k, ()):
            self._add(graph, factor)
        self._attitude = (R0, np.asarray(omega0, float))

    def update_previous(self, omega_body, t_cam):
        """Next frame's fallback initial values: the latest estimate."""
        self.previous = (np.asarray(omega_body, float), np.asarray(t_cam, float))
