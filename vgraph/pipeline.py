"""From a flight log to estimates: flow from tracks, then the chosen estimator."""
import sys
import time
from typing import NamedTuple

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
                   pixel_noise_px=None, chord_lag_s=None, progress=False, checkpoint=None):
    """Estimate every frame of a list of :class:`~vgraph.flow.FrameFlow`.

    Parameters
    ----------
    flows : list of FrameFlow
    camera : vgraph.datasets.camera.CameraModel
    method : {"j1", "j2", "j3", "mle"}
        The paper's cost, or ``mle`` (:mod:`vgraph.frame.mle`, per frame). The factor-graph
        modes are built on J3.
    mode : {"frame", "smoother", "isam2", "fixed-lag"}
        ``frame``: the paper's per-frame solve; the others: the J3 factor graph.
    lag_s : float
        Window of ``fixed-lag``, s.
    max_features : int, optional
        Features used per frame; ``None`` for the estimator's default.
    pixel_noise_px : float, optional
        Assumed track noise std, px (factor graph only).
    chord_lag_s : float, optional
        Baseline of the long-baseline chords, s (factor graph only; 0: the instantaneous graph
        alone; ``None``: the mode's default, :class:`vgraph.graph.GraphParameters`).
    progress : bool
        Progress bar on stderr.
    checkpoint : callable, optional
        ``checkpoint(estimates so far)`` now and then in a long ``smoother`` run
        (:class:`vgraph.graph.chunked.Checkpoints`), e.g. to write them.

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
                               pixel_noise_px=pixel_noise_px, chord_lag_s=chord_lag_s)
    if mode == "smoother":
        from vgraph.graph.chunked import smooth  # in chunks if the log is long

        return smooth(estimator, flows, camera, progress=progress, checkpoint=checkpoint)
    return estimator.estimate(flows, camera, progress=progress)


def estimate_log(log, flow_window=3, **kwargs):
    """Estimate every frame of a :class:`vgraph.datasets.flightlog.FlightLog`.

    ``flow_window``: frames per flow derivative (:func:`vgraph.flow.flows_from_tracks`);
    other keyword arguments as :func:`estimate_flows`. A long log's flows are computed in
    blocks (:func:`vgraph.graph.chunked.log_flows_for`).
    """
    from vgraph.graph.chunked import log_flows_for

    return estimate_flows(log_flows_for(log, flow_window=flow_window, **kwargs), log.camera,
                          **kwargs)


class EstimatorRun(NamedTuple):
    """One estimator's result on one log."""

    estimates: dict     #: estimates table (:func:`vgraph.results.estimates_to_columns`)
    seconds: float      #: time of the estimator alone (flow from tracks excluded), s


def run_estimators(log, estimators, progress=False, clock=time.process_time, name=""):
    """Run several estimators on one log, each timed, sharing the flow from tracks.

    Parameters
    ----------
    log : vgraph.datasets.flightlog.FlightLog
    estimators : sequence of (label, method, mode) or (label, method, mode, options)
        ``method`` and ``mode`` as :func:`estimate_flows`; ``options``, a dict of its other
        keyword arguments (e.g. ``{"chord_lag_s": 0.0}``).
    progress : bool
        A message per estimator (``[name] label``) and progress bars on stderr.
    clock : callable
        Returns seconds; CPU time by default (``time.perf_counter`` for wall time).
    name : str
        Names the log in the progress messages.

    Returns
    -------
    runs : dict
        label -> :class:`EstimatorRun`, in the order of ``estimators``.
    """
    from vgraph.results import estimates_to_columns

    flows = log_flows(log)
    runs = {}
    for label, method, mode, *options in estimators:
        if progress:
            print(f"[{name}] {label}", file=sys.stderr, flush=True)
        start = clock()
        est = estimate_flows(flows, log.camera, method=method, mode=mode, progress=progress,
                             **(options[0] if options else {}))
        seconds = clock() - start
        runs[label] = EstimatorRun(estimates_to_columns(est), seconds)
    return runs
