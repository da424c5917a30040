"""The per-frame solvers' entry points: one frame (:func:`solve_frame`), a log (:func:`solve_log`).

Each frame is solved on its own with J1, J2 or J3, in the paper's camera axes
(``omega_cam = R_body_paper.T @ omega``, likewise ``V``); the results are body rates and body
wind-axis angles with their standard deviations (:mod:`vgraph.frame.uncertainty`).

Statuses (``FrameEstimate.status``): ``ok``; ``too_few_features`` (fewer than
:data:`MIN_FEATURES` usable features); ``no_trim_speed`` (J1/J2 without a trim speed);
``collinear_features`` (all features on one image line: the rates are then undetermined);
``no_parallax`` (rates and their sigmas estimated, but the FOE is not placed: the predicted sigma
of alpha or beta exceeds ``max_wind_sigma_rad`` (default
:data:`vgraph.frame.options.MAX_WIND_SIGMA_RAD`), or the parallax step finds no parallax above
``min_parallax`` or a direction with body ``u <= 0``; alpha and beta NaN, their sigmas kept);
``not_converged`` (LM hit its iteration limit: values kept, not to be trusted).
"""
import math
import sys
from dataclasses import replace
from functools import lru_cache

import numpy as np
from tqdm import tqdm

from vgraph.factors.flow_model import rotational_flow_matrix
from vgraph.factors.foe_residual import translational_flow_estimate
from vgraph.factors.frames import is_rotation, wind_angles_from_velocity
from vgraph.feature_selection import select_features
from vgraph.flow import FrameFlow
from vgraph.results import Status

from .j1 import solve_j1
from .j2 import solve_j2
from .j3 import solve_j3
from .mle import solve_mle
from .options import frame_options
from .parallax import fit_foe
from .solution import FrameSolution
from .uncertainty import add_uncertainty

METHODS = ("j1", "j2", "j3")
#: Every per-frame method: the paper's three and the maximum-likelihood solve
#: (:mod:`vgraph.frame.mle`).
ALL_METHODS = METHODS + ("mle",)
#: Five unknowns (three rates, two direction parameters): at least five features.
MIN_FEATURES = 5
#: Per-frame feature budget :func:`solve_log` uses when the caller passes ``max_features=None``
#: (None here: every feature); chosen by measurement: docs/tuning.md#per-frame-solvers.
#: ``max_features="all"`` overrides it.
DEFAULT_MAX_FEATURES = {"j1": 400, "j2": None, "j3": None, "mle": None}


def collinear(mu, nu):
    """True if the features ``mu, nu`` (N,) lie on one image line.

    The singular values of the centred positions (N, 2), ``s_min <= 1e-9 s_max``. They are the
    spreads along and across the principal axis, whose angle comes from the 2 x 2 scatter
    matrix; measured on the features themselves, the spread across stays accurate to ~1e-16
    ``s_max`` (an eigenvalue of the scatter matrix would resolve only ~1e-8).
    """
    x, y = mu - mu.sum() / mu.size, nu - nu.sum() / nu.size
    th = 0.5 * math.atan2(2.0 * float(x @ y), float(x @ x) - float(y @ y))
    c, s = math.cos(th), math.sin(th)
    along, across = c * x + s * y, c * y - s * x
    return not math.sqrt(across @ across) > 1e-9 * max(math.sqrt(along @ along), 1e-300)


def _is_rotation_cached(R):
    """:func:`vgraph.factors.frames.is_rotation`, remembered per matrix (a log has one mount)."""
    if R.shape != (3, 3):
        return is_rotation(R)
    return _is_rotation_of_bytes(R.tobytes())


@lru_cache(maxsize=64)
def _is_rotation_of_bytes(R_bytes):
    return bool(is_rotation(np.frombuffer(R_bytes).reshape(3, 3)))


def _finite_flow(flow):
    """``flow`` without its non-finite features; ``TypeError`` if it is not a FrameFlow."""
    if not isinstance(flow, FrameFlow):
        raise TypeError(f"flow must be a FrameFlow, got {type(flow).__name__}")
    return flow.finite()


def solve_frame_details(flow, R_body_paper, method, trim_speed_m_s=None, options=None,
                        **overrides):
    """Solve one frame with J1, J2, J3 or the MLE; the full :class:`FrameSolution`.

    Parameters and options as :func:`solve_frame`.
    """
    return _solve_frame_details(flow, R_body_paper, method, trim_speed_m_s, options,
                                **overrides)


def _solve_frame_details(flow, R_body_paper, method, trim_speed_m_s=None, options=None,
                         dt_s=None, warm=None, **overrides):
    """:func:`solve_frame_details`, with the MLE's frame interval ``dt_s`` and warm start
    ``warm`` (:func:`vgraph.frame.mle.solve_mle`) that only :func:`solve_log` knows."""
    if method not in ALL_METHODS:
        raise ValueError(f"method must be one of {ALL_METHODS}, got {method!r}")
    options = frame_options(options, **overrides)
    R = np.asarray(R_body_paper, dtype=float)
    if not _is_rotation_cached(R):
        raise ValueError("R_body_paper must be a 3x3 rotation matrix")
    if trim_speed_m_s is not None:
        try:
            trim_ok = np.isfinite(float(trim_speed_m_s)) and float(trim_speed_m_s) > 0
        except (TypeError, ValueError):
            trim_ok = False
        if not trim_ok:
            raise ValueError(f"trim_speed_m_s must be positive and finite, got {trim_speed_m_s!r}")
    flow = _finite_flow(flow)
    if options.max_features is not None:
        flow = flow.subset(select_features(flow, options.max_features,
                                           rng_seed=options.rng_seed))
    n = len(flow)
    if method in ("j1", "j2") and trim_speed_m_s is None:
        return FrameSolution(method, Status.NO_TRIM_SPEED, n)
    if n < MIN_FEATURES:
        return FrameSolution(method, Status.TOO_FEW_FEATURES, n)
    mu, nu, md, nd = flow.mu, flow.nu, flow.mu_dot, flow.nu_dot
    if collinear(mu, nu):
        return FrameSolution(method, Status.COLLINEAR_FEATURES, n)
    A = rotational_flow_matrix(mu, nu)
    if method == "mle":
        return solve_mle(flow, A, R, options, dt_s=dt_s, warm=warm)
    if method == "j3":
        sol = solve_j3(flow, A, options)
    elif method == "j2":
        sol = solve_j2(flow, A, R, float(trim_speed_m_s), options)
    else:
        sol = solve_j1(flow, A, R, float(trim_speed_m_s), options)
    if not np.isfinite(sol.omega_cam).all():
        sol.status = Status.NOT_CONVERGED
        return sol
    sol.omega_body = R @ sol.omega_cam
    min_parallax = options.min_parallax
    mu_T, nu_T, _ = translational_flow_estimate(mu, nu, md, nd, sol.omega_cam, A)
    if method in ("j1", "j3"):
        t, info = fit_foe(mu, nu, mu_T, nu_T, keep=options.keep, weight=options.weight,
                          min_parallax=min_parallax)
        sol.foe_info = info
        sol.t_cam = t
        placed = info["status"] == Status.OK
    else:
        placed = bool(np.max(np.hypot(mu_T, nu_T)) > min_parallax)
        if not placed:
            sol.t_cam = np.full(3, np.nan)
    add_uncertainty(sol, R, mu, nu, mu_T, nu_T, A)
    # the FOE is placed only if it is known to within max_wind_sigma_rad: below that little
    # translational flow is left over the flow noise (far scenes, near-pure rotation)
    if placed and not max(sol.sigma_alpha, sol.sigma_beta) <= options.max_wind_sigma_rad:
        placed = False
    # an aircraft flies forwards (u > 0, Eq. 34): a parallax-step direction pointing backwards
    # is noise taken for contraction
    if placed and not (R @ sol.t_cam)[0] > 0:
        placed = False
    if not placed:
        sol.status = Status.NO_PARALLAX if sol.status == Status.OK else sol.status
        return sol
    sol.alpha, sol.beta = (float(x) for x in wind_angles_from_velocity(R @ sol.t_cam))
    return sol


def solve_frame(flow, R_body_paper, method, trim_speed_m_s=None, options=None, **overrides):
    """Estimate one frame's body rates and wind-axis angles with the paper's J1, J2 or J3.

    Parameters
    ----------
    flow : FrameFlow
        The frame's features and flow, paper image axes. Non-finite features are dropped.
    R_body_paper : array, shape (3, 3)
        Paper camera axes in body axes (``vgraph.factors.frames.body_from_paper(R_body_camera)``).
    method : {"j1", "j2", "j3", "mle"}
        ``mle``: :mod:`vgraph.frame.mle` (one frame alone: flow noise only, no warm start;
        :func:`solve_log` gives it both).
    trim_speed_m_s : float, optional
        The assumed ``|V|`` of J1 and J2 (Eq. 35), m/s; unused by J3.
    options : FrameOptions, optional
        The solver settings (:class:`vgraph.frame.options.FrameOptions`; default its defaults).
    **overrides
        Any :class:`FrameOptions` field by name, replacing that of ``options``
        (``max_features=200``, ``max_wind_sigma_rad=np.inf``, ...); another name raises
        ``TypeError``.

    Returns
    -------
    FrameEstimate
        Body rates and alpha, beta with their standard deviations (``sigma_omega``,
        ``sigma_alpha``, ``sigma_beta``); ``n_features`` used; ``status`` as the module
        docstring. With ``no_parallax`` the rates and all sigmas are kept and alpha, beta are
        NaN.
    """
    sol = solve_frame_details(flow, R_body_paper, method, trim_speed_m_s, options, **overrides)
    return sol.to_estimate(flow.t_s)


def solve_j3_rates(flow, options=None, **overrides):
    """J3's first step (Eq. 41): rates and FOE minimising ``sum e3_i^2``.

    Parameters
    ----------
    flow : FrameFlow
        At least five features with finite values (others are dropped).
    options : FrameOptions, optional
        Of its fields this uses ``max_iter``, ``gtol``, ``xtol`` (the LM run).
    **overrides
        :class:`FrameOptions` fields by name, as :func:`solve_frame`.

    Returns
    -------
    omega_cam : array, shape (3,)
        Rates, paper camera axes, rad/s.
    t_cam : array, shape (3,)
        Unit ``(mu_F, nu_F, 1)`` of the fitted FOE, signed so translational flow expands away
        from it (so it points along the camera velocity).
    cost : float
        ``sum e3_i^2`` at the solution.
    """
    sol = solve_j3(_finite_flow(flow), None, frame_options(options, **overrides))
    return sol.omega_cam, sol.t_solver, sol.cost


def solve_log(flows, camera, method, max_features=None, progress=False, options=None,
              **overrides):
    """Solve every frame of a log independently.

    Parameters
    ----------
    flows : iterable of FrameFlow
    camera : vgraph.datasets.camera.CameraModel
        Supplies ``R_body_paper`` and ``trim_speed_m_s``.
    method : {"j1", "j2", "j3", "mle"}
        ``mle`` starts each frame also from the previous frame's solution and weighs the
        position noise by the frame interval (:func:`vgraph.frame.mle.solve_mle`).
    max_features : int, "all" or None
        Per-frame feature budget (:func:`vgraph.feature_selection.select_features`); ``"all"``:
        every feature; None: ``options.max_features`` if that is set, else the method's
        default, :data:`DEFAULT_MAX_FEATURES`.
    progress : bool
        Show a progress bar on stderr.
    options, **overrides
        As :func:`solve_frame`.

    Returns
    -------
    list of FrameEstimate
    """
    if method not in ALL_METHODS:
        raise ValueError(f"method must be one of {ALL_METHODS}, got {method!r}")
    options = frame_options(options, **overrides)
    if max_features is None:
        max_features = options.max_features
        if max_features is None:
            max_features = DEFAULT_MAX_FEATURES[method]
    elif isinstance(max_features, str):
        if max_features != "all":
            raise ValueError(f"max_features must be a positive integer, 'all' or None, "
                             f"got {max_features!r}")
        max_features = None
    options = replace(options, max_features=max_features)
    flows = list(flows)
    R = camera.R_body_paper
    out = []
    if method == "mle":
        return _solve_log_mle(flows, R, options, progress)
    for f in tqdm(flows, desc=f"{method} frames", disable=not progress, file=sys.stderr):
        out.append(solve_frame(f, R, method, camera.trim_speed_m_s, options))
    return out


def _solve_log_mle(flows, R, options, progress):
    """:func:`solve_log` of the MLE: each frame warm-started from the last solved one, its
    position noise weighed by its central difference's step (half its neighbours' span)."""
    t = np.array([f.t_s for f in flows])
    median_dt = float(np.median(np.diff(t))) if len(t) > 1 else None
    out, warm = [], None
    for k, f in enumerate(tqdm(flows, desc="mle frames", disable=not progress,
                               file=sys.stderr)):
        dt = 0.5 * (t[k + 1] - t[k - 1]) if 0 < k < len(t) - 1 else median_dt
        sol = _solve_frame_details(f, R, "mle", None, options, dt_s=dt, warm=warm)
        if sol.status in (Status.OK, Status.NO_PARALLAX):
            warm = (sol.omega_cam, sol.t_solver)
        out.append(sol.to_estimate(f.t_s))
    return out
