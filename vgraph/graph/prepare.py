"""A log as the factor graph reads it: flows checked, cleaned and thinned, and its flow noise."""
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from vgraph.datasets.camera import CameraModel
from vgraph.factors.stencils import stencil_rate_coefficients
from vgraph.feature_selection import select_features
from vgraph.flow import FrameFlow

from .initial import solve_frame
from .noise import estimated_flow_noise, frame_noise_scale, pixels_per_flow
from .parameters import (CAUSAL_RATE_WALK_HUBER, DEFAULT_CHORD_LAG_S, DEFAULT_VALLEY_SEARCH_DEG, FALLBACK_PIXEL_NOISE_PX,
                         GraphParameters)


@dataclass(frozen=True, eq=False)
class PreparedFrame:
    """One flow with the features the graph uses.

    Attributes
    ----------
    k : int
        Index of the flow in the log.
    t_s : float
        Time, s.
    flow : FrameFlow
        Finite features, thinned to ``max_features`` where the frame is ``ok``.
    ok : bool
        At least ``min_features`` usable features: the frame has feature factors.
    R_body_paper : array, shape (3, 3)
        The camera's paper axes in body axes.
    """

    k: int
    t_s: float
    flow: FrameFlow
    ok: bool
    R_body_paper: np.ndarray = field(repr=False)

    @cached_property
    def j3_guess(self):
        """(omega_body, t_cam) of the per-frame J3 solve, or None
        (:func:`vgraph.graph.initial.solve_frame`); solved once: the noise estimate and the
        initial guess both need it."""
        return solve_frame(self)

    @cached_property
    def guesses(self):
        """``{arguments: (omega_body, t_cam)}``: the frame's initial guesses so far
        (:func:`vgraph.graph.initial.initial_guess` is a function of the frame and its
        arguments alone), shared by the chunks that hold the frame
        (:func:`vgraph.graph.chunked.sub_log`): where two chunks overlap, the later one's
        chain of guesses soon runs into the earlier one's, and is not searched again."""
        return {}

    @cached_property
    def valleys(self):
        """``{arguments: ((omega_body, t_cam), ...)}``: the frame's valley searches done ahead
        of its initial guesses (:func:`vgraph.graph.initial.search_valleys_from_j3`), looked up
        by :func:`vgraph.graph.initial.valley_candidates`."""
        return {}


@dataclass(frozen=True, eq=False)
class PreparedLog:
    """Everything the stages read about a log, fixed for the run.

    Attributes
    ----------
    frames : list of PreparedFrame
        A causal run's track screening replaces a frame before adding it
        (:class:`vgraph.graph.screening.CausalScreening`).
    R_body_paper : array, shape (3, 3)
    dt_s : array, shape (K,)
        Interval to the previous flow, s; ``dt_s[0]`` the log's median interval.
    focal_px : float
        Mean of the camera's ``fx`` and ``fy``, px.
    sigma_flow : float
        Flow noise, 1/s: given, estimated from the whole log, or (causal run, not given) the
        fallback until the run estimates it (:class:`vgraph.graph.noise.CausalFlowNoise`).
    valley_search_deg : float
        ``params.valley_search_deg`` resolved for the mode, deg.
    params : GraphParameters
    chord_lag_s : float
        ``params.chord_lag_s`` resolved for the mode, s (0: no chords).
    rate_walk_huber : float
        ``params.rate_walk_huber`` resolved for the mode, step sigmas (``inf``: Gaussian).
    flow_gain : float or None
        The flows' noise per unit position noise, 1/s (the frames' median
        :attr:`vgraph.flow.FrameFlow.flow_gain`); None: 3-point central differences,
        ``1 / (sqrt(2) dt)``.
    flows : tuple of FrameFlow
        Every flow's finite features before thinning (what the track screening tests).
    left_out_mask : list of (array of bool or None)
        Per frame, which of ``flows[k]``'s features come from tracks the screening left out
        (:mod:`vgraph.graph.screening`); None where none (every frame before it).
    ends : (bool, bool)
        Whether the first and the last frame are the recording's ends, where the rates' walk
        gives way to a slope prior (:func:`vgraph.graph.priors.rate_slope_change`): not a
        chunk's inner ends (:func:`vgraph.graph.chunked.sub_log`), nor a causal run's.
    rate_stencils : tuple of ((tuple of int, array) or None)
        Per frame, the offsets of the frames whose rates its flow's difference averages and
        their coefficients (:func:`frame_rate_stencils`); None (or the tuple empty: a causal
        run) where no stencil is known. Use :meth:`rate_stencil` (the model's, None with
        ``stencil_rates`` off) or :meth:`stencil_average`, which also leave out a stencil
        reaching outside the log (a chunk's inner ends).
    acceleration_psd : array, shape (3,), or None
        ``params.rate_acceleration_psd`` resolved per axis, rad^2/s^5
        (:func:`resolved_acceleration_psd`); None: the rates' walk alone.
    """

    frames: list
    R_body_paper: np.ndarray
    dt_s: np.ndarray
    focal_px: float
    sigma_flow: float
    valley_search_deg: float
    params: GraphParameters
    chord_lag_s: float = 0.0
    flows: tuple = ()
    left_out_mask: list = field(default_factory=list)
    rate_walk_huber: float = np.inf
    flow_gain: float = None
    ends: tuple = (True, True)
    rate_stencils: tuple = ()
    acceleration_psd: np.ndarray = None

    def _stencil(self, k):
        """Frame ``k``'s ``(offsets, coefficients)`` inside this log, or None."""
        stencil = self.rate_stencils[k] if k < len(self.rate_stencils) else None
        if stencil is None or not all(0 <= k + o < len(self.frames) for o in stencil[0]):
            return None
        return stencil

    def rate_stencil(self, k):
        """``(offsets (tuple of int), coefficients (array))`` of the rates frame ``k``'s flow
        measures, ``sum_i c_i omega(k + offsets_i)``, as the model takes them, or None: its own
        rates alone (``stencil_rates`` off, no stencil known, or one reaching outside this
        log)."""
        return self._stencil(k) if self.params.stencil_rates else None

    def stencil_average(self, omegas):
        """Each frame's stencil average (:meth:`rate_stencil`'s, whether or not the model takes
        it) of every frame's body rates ``omegas`` (K, 3), rad/s; a frame's own rates where it
        has no stencil. (K, 3)."""
        omegas = np.asarray(omegas, dtype=float)
        out = omegas.copy()
        for k in range(len(omegas)):
            stencil = self._stencil(k)
            if stencil is not None:
                offsets, c = stencil
                out[k] = c @ omegas[[k + o for o in offsets]]
        return out

    def measured_rates(self, omegas):
        """The rates each frame's flow measures as the model sees them, from every frame's body
        rates ``omegas`` (K, 3), rad/s: :meth:`stencil_average` with ``stencil_rates``, else
        their own (K, 3)."""
        if self.params.stencil_rates:
            return self.stencil_average(omegas)
        return np.array(omegas, dtype=float)

    def wind_flow_noise(self, sigma_flow):
        """The flow noise stage two weighs its flow-line factors with, 1/s, for flow noise
        ``sigma_flow``: the 3-point difference's for the same track noise. Flows over more
        frames are less noisy, but each position then enters six frames' flows beside the
        chords that span it, and at their own smaller sigma they outweighed the chords: alpha
        and beta 15-50% worse (docs/tuning.md, "A 7-frame derivative")."""
        if self.flow_gain is None:
            return sigma_flow
        return self.position_noise(sigma_flow) / (np.sqrt(2.0) * self.dt_s[0])

    def noise_scale(self, k):
        """Frame ``k``'s flow noise per unit of the log's (``sigma_flow``): the gain of its
        flows over the log's (:attr:`vgraph.flow.FrameFlow.flow_gain`; None is the 3-point
        central difference's at ``dt_s[0]``). 1 for a frame of central differences; about 3.6
        at the log's ends, whose one-sided differences span three frames."""
        return frame_noise_scale(self.frames[k].flow.flow_gain, self.flow_gain, self.dt_s[0])

    def wind_noise_scale(self, k):
        """As :meth:`noise_scale` for stage two, which weighs every frame at the 3-point
        difference's noise (:meth:`wind_flow_noise`): only frames noisier than that scale."""
        gain = self.frames[k].flow.flow_gain
        return 1.0 if gain is None else max(1.0, frame_noise_scale(gain, None, self.dt_s[0]))

    def position_noise(self, sigma_flow):
        """Track position noise (rad: pixel noise / focal length) of flow noise ``sigma_flow``
        (1/s): what a chord's rays carry."""
        if self.flow_gain is None:
            return sigma_flow * np.sqrt(2.0) * self.dt_s[0]
        return sigma_flow / self.flow_gain

    @property
    def left_out(self):
        """Per frame, how many of its finite features the screening left out, list of int."""
        return [0 if m is None else int(m.sum()) for m in self.left_out_mask]

    def without_tracks(self, rejected):
        """The log with the tracks ``rejected`` (a set of ids, replacing any set this log left
        out) left out of every frame, each frame thinned again from what is left; the flow
        noise is kept."""
        ids = np.fromiter(rejected, dtype=np.int64, count=len(rejected))
        frames, masks = list(self.frames), [None] * len(self.frames)
        before = self.left_out_mask or masks
        for k, flow in enumerate(self.flows):
            bad = np.isin(flow.track_id, ids)
            masks[k] = bad if bad.any() else None
            # from the whole flow again where tracks go, or come back, since this log was made
            if masks[k] is not None or before[k] is not None:
                frames[k] = prepare_frame(k, flow.subset(~bad), self.params, self.R_body_paper)
        return replace(self, frames=frames, left_out_mask=masks)


def validate_flows(flows, camera):
    """``(list of flows, times (K,))``, or TypeError / ValueError for what the graph cannot use."""
    flows = list(flows)
    if not flows:
        raise ValueError("no flows to estimate from")
    if not all(isinstance(f, FrameFlow) for f in flows):
        raise TypeError("flows must be a sequence of vgraph.flow.FrameFlow")
    if not isinstance(camera, CameraModel):
        raise TypeError(f"camera must be a vgraph.datasets.camera.CameraModel, "
                        f"got {type(camera).__name__}")
    t = np.array([f.t_s for f in flows], dtype=float)
    if not np.all(np.isfinite(t)):
        raise ValueError("flow times t_s must be finite")
    if len(t) > 1 and not np.all(np.diff(t) > 0):
        raise ValueError("flow times t_s must be strictly increasing")
    return flows, t


def prepare_log(flows, camera, params, causal=False):
    """The :class:`PreparedLog` of ``flows`` seen by ``camera``.

    Non-finite features are dropped; frames with at least ``min_features`` left are thinned to
    ``max_features``. Unless ``params.pixel_noise_px`` is given the flow noise is estimated from
    the whole log (:func:`vgraph.graph.noise.estimated_flow_noise`); a ``causal`` run cannot see
    the whole log and starts from :data:`FALLBACK_PIXEL_NOISE_PX` instead.
    """
    flows, t = validate_flows(flows, camera)
    # The tracker's frame interval: flows normally come one per frame.
    dt_nominal = float(np.median(np.diff(t))) if len(t) > 1 else 1.0 / 30.0
    focal = 0.5 * (float(camera.fx) + float(camera.fy))
    dt = np.concatenate([[dt_nominal], np.diff(t)])
    R = camera.R_body_paper
    flows = tuple(flow.finite() for flow in flows)
    frames = [prepare_frame(k, flow, params, R) for k, flow in enumerate(flows)]
    # the log's gain is most frames': window 3 gives one only to frames of one-sided differences
    gains = [f.flow_gain for f in flows if f.flow_gain is not None]
    flow_gain = float(np.median(gains)) if 2 * len(gains) > len(flows) else None
    px_per_flow = pixels_per_flow(focal, dt_nominal, flow_gain)
    scales = [frame_noise_scale(f.flow.flow_gain, flow_gain, dt_nominal) for f in frames]
    if params.pixel_noise_px is None and causal:
        # The first frame alone would not do: its flow is a one-sided difference, 3.6 times
        # as noisy (docs/tuning.md#graphparameterspixel_noise_px).
        sigma_flow = FALLBACK_PIXEL_NOISE_PX / px_per_flow
    elif params.pixel_noise_px is None:
        sigma_flow = estimated_flow_noise(frames, px_per_flow, params, scales=scales)
    else:
        sigma_flow = params.pixel_noise_px / px_per_flow
    search = params.valley_search_deg
    if search is None:
        search = 0.0 if causal else DEFAULT_VALLEY_SEARCH_DEG
    chord = params.chord_lag_s
    if chord is None:
        chord = 0.0 if causal else DEFAULT_CHORD_LAG_S
    walk = params.rate_walk_huber
    if walk is None:
        walk = CAUSAL_RATE_WALK_HUBER if causal else np.inf
    # the model's averages (stencil_rates), or the reported rates' bend term without it
    stencils = frame_rate_stencils(flows, t) if not causal else ()
    return PreparedLog(frames, R, dt, focal, sigma_flow, float(search), params,
                       float(chord), flows, [None] * len(frames), float(walk), flow_gain,
                       (not causal, not causal), stencils,
                       resolved_acceleration_psd(frames, scales, params, causal))


def resolved_acceleration_psd(frames, scales, params, causal=False):
    """``params.rate_acceleration_psd`` per axis (3,), rad^2/s^5, or None (the walk alone).

    ``auto``: :func:`vgraph.graph.slope_prior.acceleration_psd` of the frames' per-frame J3
    rates (each at its noise ``scales``), an axis it cannot estimate at the grid's loosest;
    a causal run cannot see the log ahead, and has the walk alone.
    """
    psd = params.rate_acceleration_psd
    if psd is None or (psd == "auto" and causal):
        return None
    if psd != "auto":
        return np.full(3, float(psd))
    from .priors import ACCELERATION_WALK_LOOSENING
    from .slope_prior import ACCELERATION_PSD_GRID, acceleration_psd

    omega = np.array([f.j3_guess[0] if f.ok and f.j3_guess is not None else np.full(3, np.nan)
                      for f in frames], float).reshape(-1, 3)
    t = np.array([f.t_s for f in frames], float)
    out = acceleration_psd(t, omega, np.asarray(scales, float),
                           params.rate_psd * ACCELERATION_WALK_LOOSENING ** 2)
    return np.where(np.isfinite(out), out, ACCELERATION_PSD_GRID[-1])


def frame_rate_stencils(flows, t):
    """Per flow, ``(offsets, coefficients)`` of the rates its difference measures
    (:func:`vgraph.factors.stencils.stencil_rate_coefficients` at the frames' times ``t`` (K,),
    s), or None: no stencil said (:attr:`vgraph.flow.FrameFlow.stencil_offsets`), a stencil
    reaching outside the flows, or one of a single frame. Tuple of length K."""
    out = []
    for k, flow in enumerate(flows):
        offsets = flow.stencil_offsets
        if (offsets is None or len(offsets) < 2
                or not all(0 <= k + o < len(flows) for o in offsets)):
            out.append(None)
            continue
        tau = np.array([t[k + o] - t[k] for o in offsets])
        out.append((tuple(offsets), stencil_rate_coefficients(tau, flow.stencil_weights)))
    return tuple(out)


def prepare_frame(k, flow, params, R_body_paper):
    """Frame ``k``'s :class:`PreparedFrame` from its finite ``flow``: ``ok`` with at least
    ``params.min_features`` features, then thinned to ``params.max_features``."""
    ok = len(flow) >= params.min_features
    if ok:
        flow = flow.subset(select_features(flow, params.max_features))
    return PreparedFrame(k, float(flow.t_s), flow, ok, R_body_paper)
