"""From a flight log to estimates: flow from tracks, then the chosen estimator."""
from vgraph.flow import log_flows

MODES = ("frame", "smoother", "isam2", "fixed-lag")


def make_estimator(mode, lag_s=1.0, **parameters):
    """The factor-graph estimator of a mode (``smoother``, ``isam2`` or ``fixed-lag``).

    Parameters
    ----------
    mode : str
    lag_s : float
        Window of the fixed-lag smoother, s.
    **parameters
        Overrides of :class:`vgraph.graph.GraphParameters` (``None`` values ignored).
    """
    from vgraph.graph import ESTIMATORS

    overrides = {k: v for k, v in parameters.items() if v is not None}
    if mode not in ESTIMATORS:
        raise ValueError(f"mode must be one of {tuple(ESTIMATORS)}, got {mode!r}")
    if mode == "fixed-lag":
        overrides["lag_s"] = lag_s
    return ESTIMATORS[mode](**overrides)


def estimate_flows(flows, camera, method="j3", mode="smoother", lag_s=1.0, max_features=None,
                   pixel_noise_px=None, progress=False):
    """Estimate every frame of a list of :class:`~vgraph.flow.FrameFlow`.

    Parameters
    ----------
    flows : list of FrameFlow
    camera : vgraph.datasets.camera.CameraModel
    method : {"j1", "j2", "j3"}
        The paper's cost. The factor-graph modes are built on J3.
    mode : {"frame", "smoother", "isam2", "fixed-lag"}
        ``frame``: the paper's per-frame solve; the others: the J3 factor graph.
    lag_s : float
        Window of ``fixed-lag``, s.
    max_features : int, optional
        Features used per frame; ``None`` for the estimator's default.
    pixel_noise_px : float, optional
        Assumed track noise std, px (factor graph only).
    progress : bool
        Progress bar on stderr.

    Returns
    -------
    list of FrameEstimate, one per flow.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if mode == "frame":
        from vgraph.frame import solve_log

        return solve_log(flows, camera, method, max_features=max_features, progress=progress)
    if method != "j3":
        raise ValueError(f"method {method} is a per-frame solve; the factor graph is built on J3")
    estimator = make_estimator(mode, lag_s=lag_s, max_features=max_features,
                               pixel_noise_px=pixel_noise_px)
    return estimator.estimate(flows, camera, progress=progress)


def estimate_log(log, **kwargs):
    """Estimate every frame of a :class:`vgraph.datasets.flightlog.FlightLog`.

    Keyword arguments as :func:`estimate_flows`.
    """
    return estimate_flows(log_flows(log), log.camera, **kwargs)
