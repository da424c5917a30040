"""The Python API: estimate a log's rates and wind angles, and score them, in a few lines.

    import vgraph
    est = vgraph.estimate("LOG", mode="smoother")
    est.to_csv("LOG/estimates.csv")
    print(vgraph.format_evaluation(vgraph.evaluate("LOG", est)))

:func:`estimate` takes a log directory, a :class:`~vgraph.datasets.flightlog.FlightLog`, a
tracks table (with ``camera=``) or a list of :class:`~vgraph.flow.FrameFlow` (with
``camera=``) and returns an :class:`Estimates` table; :func:`evaluate` compares one with the
log's truth (:func:`vgraph.evaluate.evaluate`). Units are SI and radians, as in the files.
"""
import os

import numpy as np

class Estimates:
    """Per-frame estimates as a small column table (the columns of ``estimates.csv``).

    Parameters
    ----------
    columns : dict of str -> array_like, shape (K,)
        ``t_s`` (s), ``p_rad_s``, ``q_rad_s``, ``r_rad_s`` (body rates, rad/s), ``alpha_rad``,
        ``beta_rad`` (rad), the ``sigma_*`` standard deviations (same units; NaN where a method
        gives none), ``n_features`` and ``status`` (a word per frame, ``ok`` or why not), as
        :func:`vgraph.results.estimates_to_columns` gives them. Every column has length K.

    Examples
    --------
    >>> est = vgraph.estimate("LOG")             # doctest: +SKIP
    >>> len(est), est.columns[:2], est["q_rad_s"][:3]  # doctest: +SKIP
    """

    def __init__(self, columns):
        cols = {str(k): np.asarray(v) for k, v in dict(columns).items()}
        lengths = {k: len(np.atleast_1d(v)) for k, v in cols.items()}
        if "t_s" not in cols:
            raise ValueError("estimates need a t_s column")
        if len(set(lengths.values())) > 1:
            raise ValueError(f"estimate columns have different lengths: {lengths}")
        self._columns = cols

    @classmethod
    def read_csv(cls, path):
        """An estimates file (:func:`vgraph.datasets.flightlog.read_estimates`) as a table."""
        from vgraph.datasets.flightlog import read_estimates

        return cls(read_estimates(path))

    @property
    def columns(self):
        """Column names, tuple of str (file order)."""
        return tuple(self._columns)

    def __getitem__(self, name):
        """One column, a numpy array of shape (K,)."""
        try:
            return self._columns[name]
        except KeyError:
            raise KeyError(f"no column {name!r}; columns: {', '.join(self._columns)}") from None

    def __contains__(self, name):
        return name in self._columns

    def __len__(self):
        return len(self._columns["t_s"])

    def __iter__(self):
        return iter(self._columns)

    def __repr__(self):
        status, counts = np.unique(np.asarray(self._columns.get("status", []), dtype=str),
                                   return_counts=True)
        detail = ", ".join(f"{n} {s}" for s, n in zip(status, counts))
        return f"<Estimates: {len(self)} frames" + (f" ({detail})" if detail else "") + ">"

    def to_dict(self):
        """The columns as a dict of str -> numpy array (copies)."""
        return {k: v.copy() for k, v in self._columns.items()}

    def to_csv(self, path):
        """Write ``estimates.csv`` (:func:`vgraph.datasets.flightlog.write_estimates`:
        validated, replaced atomically, floats round-trip exactly)."""
        from vgraph.datasets.flightlog import write_estimates

        write_estimates(os.fspath(path), self._columns)

    def to_pandas(self):
        """The table as a :class:`pandas.DataFrame`, one row per frame.

        Raises
        ------
        ImportError
            pandas is not installed (it is not a dependency of vgraph).
        """
        try:
            import pandas
        except ImportError:
            raise ImportError("Estimates.to_pandas needs pandas, which is not installed "
                              "(pip install pandas); Estimates.to_dict() gives the columns "
                              "as numpy arrays") from None
        return pandas.DataFrame({k: v for k, v in self._columns.items()})


def _camera(camera):
    from vgraph.datasets.camera import CameraModel
    from vgraph.datasets.flightlog import read_camera

    if camera is None:
        raise TypeError("tracks or flows need camera= (a CameraModel or a camera.yaml path)")
    if isinstance(camera, CameraModel):
        return camera
    if isinstance(camera, (str, os.PathLike)):
        return read_camera(os.fspath(camera))
    raise TypeError(f"camera must be a CameraModel or a camera.yaml path, got "
                    f"{type(camera).__name__}")


def estimate(log, mode="smoother", method="j3", *, camera=None, lag_s=1.0, max_features=None,
             pixel_noise_px=None, chord_lag_s=None, config=None, progress=False,
             flow_window=3):
    """Estimate body rates and wind-axis angles at every frame of a log.

    Parameters
    ----------
    log : path, FlightLog, tracks table or list of FrameFlow
        A log directory (``camera.yaml``, ``tracks.csv``); a
        :class:`~vgraph.datasets.flightlog.FlightLog`; a tracks table (dict with ``frame``,
        ``t_s``, ``track_id``, ``x_px``, ``y_px`` arrays, as ``tracks.csv``); or the flow of
        every frame (:func:`vgraph.flow.flows_from_tracks`). The last two need ``camera``.
    mode : {"smoother", "isam2", "fixed-lag", "frame"}
        The J3 factor graph offline, incrementally or causally, or the paper's per-frame solve.
    method : {"j3", "j1", "j2", "mle"}
        The paper's cost, or ``mle`` (the per-frame maximum-likelihood solve,
        :mod:`vgraph.frame.mle`); J1, J2 and MLE only with ``mode="frame"``.
    camera : CameraModel or path, optional
        The camera of a tracks table or flows (a ``camera.yaml`` path is read).
    lag_s, max_features, pixel_noise_px, chord_lag_s, progress
        As :func:`vgraph.pipeline.estimate_flows` (window of ``fixed-lag``, s; features per
        frame; track noise std, px; chords' baseline, s; progress bar on stderr).
    config : path or vgraph.config.EstimateConfig, optional
        Estimator settings (a ``--config`` YAML file, :mod:`vgraph.config`); the keyword
        options above win where given.
    flow_window : {3, 7}
        Frames per flow derivative from tracks (:func:`vgraph.flow.flows_from_tracks`): 3, the
        central difference; 7, a cubic fitted to 7 positions (less noise, more frames of a
        track needed). Not used when ``log`` is a list of flows already.

    Returns
    -------
    Estimates
        One row per frame, body axes, SI units.
    """
    from vgraph.datasets.flightlog import FlightLog, read_log
    from vgraph.flow import FrameFlow, flows_from_tracks, log_flows
    from vgraph.pipeline import estimate_flows
    from vgraph.results import estimates_to_columns

    if isinstance(log, (str, os.PathLike)):
        log = read_log(log)
    if isinstance(log, FlightLog):
        flows, cam = log_flows(log, flow_window), log.camera
    elif isinstance(log, dict):
        cam = _camera(camera)
        flows = flows_from_tracks(log, cam, window=flow_window)
    elif isinstance(log, (list, tuple)) and all(isinstance(f, FrameFlow) for f in log):
        flows, cam = list(log), _camera(camera)
    else:
        raise TypeError("log must be a log directory, a FlightLog, a tracks table (dict of "
                        f"arrays) or a list of FrameFlow, got {type(log).__name__}")
    options = dict(method=method, mode=mode, lag_s=lag_s, max_features=max_features,
                   pixel_noise_px=pixel_noise_px, chord_lag_s=chord_lag_s, progress=progress)
    if config is None:
        est = estimate_flows(flows, cam, **options)
    else:
        from vgraph.config import EstimateConfig, estimate_flows_with_config, load_config

        if not isinstance(config, EstimateConfig):
            config = load_config(config)
        est = estimate_flows_with_config(flows, cam, config, **options)
    return Estimates(estimates_to_columns(est))


def _truth(log):
    from vgraph.datasets.flightlog import TRUTH_FILE, FlightLog, read_truth

    if isinstance(log, (str, os.PathLike)):
        path = os.fspath(log)
        path = os.path.join(path, TRUTH_FILE) if os.path.isdir(path) else path
        return read_truth(path)
    if isinstance(log, FlightLog):
        if log.truth is None:
            raise ValueError(f"{log.path or 'the log'}: no truth to evaluate against")
        return log.truth
    if isinstance(log, dict):
        return log
    raise TypeError(f"truth must be a log directory, a truth.csv path, a FlightLog or a truth "
                    f"table, got {type(log).__name__}")


def evaluate(log, estimates, t_offset_s=0.0, time_tolerance_s=None):
    """Errors of estimates against a log's truth, per quantity (SI units).

    Parameters
    ----------
    log : path, FlightLog or truth table
        A log directory or its ``truth.csv``, a :class:`~vgraph.datasets.flightlog.FlightLog`
        with truth, or a truth table (dict of arrays).
    estimates : Estimates, estimates table or path
        From :func:`estimate`, a dict of columns, or an ``estimates.csv``.
    t_offset_s : float
        Added to the estimate times, s.
    time_tolerance_s : float, optional
        Largest distance from an estimate to a truth sample, s (default: the truth span).

    Returns
    -------
    result : dict
        As :func:`vgraph.evaluate.evaluate`: per quantity ``p q r alpha beta`` the RMS, bias,
        std, median, 95th percentile and max of ``|error|``, RMS of error/sigma and the
        fractions within 1 and 3 sigma (rad/s, rad); the frame counts. Shown in degrees by
        :func:`vgraph.evaluate.format_evaluation`.
    """
    from vgraph.datasets.flightlog import read_estimates
    from vgraph.evaluate import evaluate as evaluate_tables

    if isinstance(estimates, Estimates):
        table = estimates._columns
    elif isinstance(estimates, (str, os.PathLike)):
        table = read_estimates(os.fspath(estimates))
    elif isinstance(estimates, dict):
        table = estimates
    else:
        raise TypeError(f"estimates must be Estimates, a dict of columns or a path, got "
                        f"{type(estimates).__name__}")
    return evaluate_tables(table, _truth(log), t_offset_s=t_offset_s,
                           time_tolerance_s=time_tolerance_s)
