"""``vgraph compare``: every estimator on one log, beside an OpenCV five-point peer.

The peer is what a user of OpenCV would write without vgraph: per pair of consecutive frames,
``cv2.findEssentialMat`` (RANSAC or LMEDS, OpenCV's default probability and a 1 px threshold)
on the tracks seen in both, undistorted to pixels, then ``cv2.recoverPose``. The relative
rotation gives the body rates, the translation direction alpha and beta, at the pair's middle
time; it gives no sigmas. ``recoverPose`` counts only points nearer than 50 baselines, by
which it also picks among the four decompositions of the essential matrix: a pair whose scene
is all farther (kilometres at a few metres per frame) gets no estimate (``too_few_features``).
vgraph's estimators run through :func:`vgraph.pipeline.run_estimators` on the same log, and
every result is scored by :func:`vgraph.evaluate.evaluate`.
"""
import os
import time
from dataclasses import dataclass

import numpy as np

from vgraph.datasets.status import Status
from vgraph.factors.frames import wind_angles_from_velocity
from vgraph.evaluate import QUANTITIES, check_report_output, display_statistics

#: vgraph's estimators by name: (label, method, mode).
OWN_METHODS = {"j1": ("J1", "j1", "frame"), "j2": ("J2", "j2", "frame"),
               "j3": ("J3", "j3", "frame"), "mle": ("MLE", "mle", "frame"),
               "smoother": ("J3 smoother", "j3", "smoother"),
               "isam2": ("J3 isam2", "j3", "isam2"),
               "fixed-lag": ("J3 fixed-lag", "j3", "fixed-lag")}
#: The OpenCV peers by name: (label, robust method of ``cv2.findEssentialMat``).
PEER_METHODS = {"five-point": ("5-point RANSAC", "ransac"),
                "five-point-lmeds": ("5-point LMEDS", "lmeds")}
METHOD_NAMES = tuple(OWN_METHODS) + tuple(PEER_METHODS)
#: What ``vgraph compare`` runs without ``--methods``: J1 (the slowest by 10x) only on request.
DEFAULT_METHODS = ("j2", "j3", "smoother", "fixed-lag", "five-point")
#: Fewest inliers of the essential matrix for a pair to give an estimate (five points).
MIN_PEER_POINTS = 5


def five_point_estimates(tracks, camera, robust="ransac", threshold_px=1.0, prob=0.999,
                         seed=0):
    """Rates and wind-axis angles from OpenCV's five-point solver, per pair of frames.

    Parameters
    ----------
    tracks : dict of str -> array
        As :func:`vgraph.datasets.flightlog.read_tracks` (frame, t_s, track_id, x_px, y_px).
    camera : vgraph.datasets.camera.CameraModel
    robust : {"ransac", "lmeds"}
        ``cv2.findEssentialMat``'s method.
    threshold_px : float
        RANSAC's inlier threshold, px (undistorted pixels).
    prob : float
        RANSAC's and LMEDS's confidence.
    seed : int
        OpenCV's random seed, so that runs repeat.

    Returns
    -------
    estimates : dict of str -> array, shape (F - 1,)
        An estimates table (:func:`vgraph.results.estimates_to_columns`' columns) with one row
        per pair of consecutive frames, at the pair's middle time: body rates (rad/s) from the
        relative rotation over the pair's interval, alpha and beta (rad) from the translation
        direction (the camera's motion, as body-axis velocity), ``n_features`` the inliers;
        sigmas NaN. ``status`` ``too_few_features`` where fewer than :data:`MIN_PEER_POINTS`
        tracks or inliers (values NaN).
    """
    import cv2

    flags = {"ransac": cv2.RANSAC, "lmeds": cv2.LMEDS}
    if robust not in flags:
        raise ValueError(f"robust must be one of {tuple(flags)}, got {robust!r}")
    cv2.setRNGSeed(int(seed))
    frame = np.asarray(tracks["frame"])
    ids = np.asarray(tracks["track_id"])
    t = np.asarray(tracks["t_s"], dtype=float)
    xn, yn = camera.normalise(np.column_stack([tracks["x_px"], tracks["y_px"]]))
    # Undistorted pixels, so that the threshold is in pixels as a user would give it.
    px = np.column_stack([camera.fx * xn + camera.cx, camera.fy * yn + camera.cy])
    K = camera.K
    frames, starts = np.unique(frame, return_index=True)
    ends = np.append(starts[1:], len(frame))
    n = max(len(frames) - 1, 0)
    out = {c: np.full(n, np.nan) for c in ("t_s", "p_rad_s", "q_rad_s", "r_rad_s", "alpha_rad",
                                           "beta_rad", "sigma_p_rad_s", "sigma_q_rad_s",
                                           "sigma_r_rad_s", "sigma_alpha_rad", "sigma_beta_rad")}
    n_features = np.zeros(n, dtype=int)
    status = np.full(n, Status.TOO_FEW_FEATURES.value, dtype=object)
    for k in range(n):
        a, b = slice(starts[k], ends[k]), slice(starts[k + 1], ends[k + 1])
        ta, tb = t[starts[k]], t[starts[k + 1]]
        out["t_s"][k] = 0.5 * (ta + tb)
        _, ia, ib = np.intersect1d(ids[a], ids[b], assume_unique=True, return_indices=True)
        if len(ia) < MIN_PEER_POINTS:
            continue
        p1, p2 = px[a][ia], px[b][ib]
        E, mask = cv2.findEssentialMat(p1, p2, K, method=flags[robust], prob=prob,
                                       threshold=threshold_px)
        if E is None or E.shape[0] < 3:
            continue
        inliers, R, tvec, _ = cv2.recoverPose(E[:3], p1, p2, K, mask=mask)
        n_features[k] = int(inliers)
        if inliers < MIN_PEER_POINTS:
            continue
        # x2 = R x1 + t for a static point: R = C2^T C1, so the camera turned by R^T over the
        # pair, and t = -(the camera's displacement in the second camera's axes).
        omega_camera = -cv2.Rodrigues(R)[0].ravel() / (tb - ta)
        omega = camera.R_body_camera @ omega_camera
        velocity = camera.R_body_camera @ (-tvec.ravel())
        alpha, beta = wind_angles_from_velocity(velocity)
        out["p_rad_s"][k], out["q_rad_s"][k], out["r_rad_s"][k] = omega
        out["alpha_rad"][k], out["beta_rad"][k] = alpha, beta
        status[k] = Status.OK.value
    out["n_features"] = n_features
    out["status"] = status
    return out


@dataclass
class MethodResult:
    """One estimator's run on the compared log."""

    label: str          #: display name
    estimates: dict     #: estimates table
    seconds: float      #: CPU time of the estimator, s (vgraph's: flow from tracks excluded)
    errors: dict        #: :func:`vgraph.evaluate.evaluate` result


def compare(log, methods=DEFAULT_METHODS, progress=False, clock=time.process_time):
    """Run and score several estimators on one log with truth.

    Parameters
    ----------
    log : vgraph.datasets.flightlog.FlightLog
        With ``truth``.
    methods : sequence of str
        Names of :data:`METHOD_NAMES` (vgraph's :data:`OWN_METHODS`, the
        :data:`PEER_METHODS`), in the order of the table.
    progress : bool
        A message per estimator, and progress bars, on stderr.
    clock : callable
        Seconds; CPU time by default.

    Returns
    -------
    results : dict
        Name -> :class:`MethodResult`, in the order of ``methods``.
    """
    from vgraph.evaluate import evaluate
    from vgraph.pipeline import run_estimators

    unknown = [m for m in methods if m not in METHOD_NAMES]
    if unknown or not methods:
        raise ValueError(f"unknown method(s) {', '.join(unknown) or '(none given)'}; known: "
                         f"{', '.join(METHOD_NAMES)}")
    if log.truth is None:
        raise ValueError(f"{log.path or 'the log'}: no truth.csv to compare against")
    own = [(name, *OWN_METHODS[name][1:]) for name in methods if name in OWN_METHODS]
    runs = run_estimators(log, own, progress=progress, clock=clock, name="compare")
    results = {}
    for name in methods:
        if name in OWN_METHODS:
            est, seconds = runs[name].estimates, runs[name].seconds
            label = OWN_METHODS[name][0]
        else:
            label, robust = PEER_METHODS[name]
            if progress:
                import sys

                print(f"[compare] {name}", file=sys.stderr, flush=True)
            start = clock()
            est = five_point_estimates(log.tracks, log.camera, robust=robust)
            seconds = clock() - start
        results[name] = MethodResult(label, est, seconds, evaluate(est, log.truth))
    return results


def format_comparison(results):
    """One table of the results: per method and quantity the RMS error, the bias, the RMS of
    error/sigma, the frames with a value; and the method's CPU seconds.

    Parameters
    ----------
    results : dict
        From :func:`compare`.
    """
    head = (f"{'method':<16}{'quantity':<13}{'RMS':>9}{'bias':>9}{'z_rms':>8}{'frames':>8}"
            f"{'CPU s':>9}")
    lines = ["errors: rates in deg/s, angles in deg; bias = mean error; z = error / sigma "
             "(- where a method gives no sigma)", head, "-" * len(head)]
    for r in results.values():
        for i, (name, (_, _, unit, _)) in enumerate(QUANTITIES.items()):
            e = r.errors[name]
            first = f"{r.label:<16}" if i == 0 else " " * 16
            cpu = f"{r.seconds:>9.2f}" if i == 0 else ""
            if not e["present"]:
                lines.append(f"{first}{name + ' [' + unit + ']':<13}{'absent':>9}{cpu:>42}")
                continue
            d = display_statistics(e, name)
            lines.append(f"{first}{name + ' [' + unit + ']':<13}{_num(d['rms'], 9, 3)}"
                         f"{_num(d['mean'], 9, 3)}{_num(d['z_rms'], 8, 2)}{d['n']:>8d}{cpu}")
    return "\n".join(lines)


def _num(x, width, digits):
    return f"{'-':>{width}}" if not np.isfinite(x) else f"{x:>{width}.{digits}f}"


#: Files :func:`write_comparison` writes into its directory: name -> report kind.
OUTPUT_FILES = {"compare.csv": None, "compare_rates.png": "png",
                "compare_wind_angles.png": "png"}
#: Columns of ``compare.csv``.
COMPARISON_COLUMNS = ("method", "label", "quantity", "unit", "rms", "mean", "std", "z_rms", "n",
                      "cpu_s")


def check_comparison_output(out_dir, log_dir):
    """Refuse, before the work, an output directory that would mix with the log or replace
    files that are not this command's.

    Raises
    ------
    ValueError
        ``out_dir`` is the log directory or lies inside it.
    FileExistsError
        ``out_dir`` is a file, or holds a file of :data:`OUTPUT_FILES`' names that is not an
        earlier comparison's.
    OSError
        ``out_dir``'s parent is missing or not writable.
    """
    out_dir, log_dir = os.fspath(out_dir), os.fspath(log_dir)
    out_real, log_real = os.path.realpath(out_dir), os.path.realpath(log_dir)
    if out_real == log_real or out_real.startswith(log_real + os.sep):
        raise ValueError(f"{out_dir}: is inside the log {log_dir}; write the comparison "
                         "elsewhere")
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise FileExistsError(f"{out_dir}: exists and is not a directory")
    if not os.path.isdir(out_dir):
        parent = os.path.dirname(os.path.abspath(out_dir))
        if not os.path.isdir(parent):
            raise FileNotFoundError(f"{out_dir}: directory {parent} does not exist; create it "
                                    "first")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise PermissionError(f"{out_dir}: {parent} is not writable")
        return
    for name, kind in OUTPUT_FILES.items():
        path = os.path.join(out_dir, name)
        if kind is not None:
            check_report_output(path, [], kind)
        elif os.path.lexists(path):
            with open(path, "rb") as f:
                if f.read(len(",".join(COMPARISON_COLUMNS))) != ",".join(
                        COMPARISON_COLUMNS).encode():
                    raise FileExistsError(f"{path}: exists and is not a comparison CSV; "
                                          "remove it or choose another directory")


def write_comparison(out_dir, log, results):
    """Write ``compare.csv`` (the table: errors in deg/s or deg, each row naming its ``unit``)
    and the figures: rates and wind-axis angles of every method over the truth.

    Parameters
    ----------
    out_dir : path
        Created if missing (its parent must exist).
    log : FlightLog
    results : dict
        From :func:`compare`.

    Returns
    -------
    paths : list of str
    """
    from vgraph.datasets.csv_tables import write_csv
    from vgraph.figures import plot_rate_estimates, plot_wind_angle_estimates

    out_dir = os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    rows = []
    for name, r in results.items():
        for q, (_, _, unit, _) in QUANTITIES.items():
            d = display_statistics(r.errors[q], q)
            rows.append((name, r.label, q, unit, d["rms"], d["mean"], d["std"], d["z_rms"],
                         d["n"], float(r.seconds)))
    table = {c: np.array([row[i] for row in rows],
                         dtype=object if i < 4 else (int if c == "n" else float))
             for i, c in enumerate(COMPARISON_COLUMNS)}
    # labels hold spaces but no commas: plain CSV words
    csv_path = os.path.join(out_dir, "compare.csv")
    write_csv(csv_path, list(COMPARISON_COLUMNS), table)
    estimates = {r.label: r.estimates for r in results.values()}
    rates = plot_rate_estimates(log.truth, estimates, os.path.join(out_dir, "compare_rates.png"),
                                sigma=False, title="Body rates: every method over the truth")
    angles = plot_wind_angle_estimates(
        log.truth, estimates, os.path.join(out_dir, "compare_wind_angles.png"), sigma=False,
        title="Wind-axis angles: every method over the truth")
    return [csv_path, os.fspath(rates), os.fspath(angles)]
