"""Accuracy of per-frame estimates against truth: error statistics and the sigmas' honesty.

Truth is interpolated linearly to the estimate times (:func:`associate`); estimates outside the
truth's time span (or farther than a tolerance from any truth sample) are dropped and counted.
A quantity's error counts at every frame whose estimate of it is finite and whose status carries
values (:data:`vgraph.results.STATUSES_WITH_VALUES`: ``ok``, ``no_parallax`` for its rates,
``prior_only``), so each quantity reports its own frame count. :func:`error_statistics` is the
maths on one set of errors (bias, spread, percentiles, RMS of error/sigma, 1- and 3-sigma
coverage), shared by whatever scores estimates. Everything is in SI units (rad/s, rad);
:func:`format_evaluation` and :func:`display_statistics` convert to degrees for display.

Calling the module itself, ``vgraph.evaluate(log, estimates)``, runs :func:`vgraph.api.evaluate`
(a log directory or FlightLog against estimates): the package's public ``evaluate`` and this
module share the name.
"""
import json
import os
import sys
import types

import numpy as np

from vgraph.datasets.csv_tables import check_output_file, replace_file, write_csv
from vgraph.results import STATUSES_WITH_VALUES, Status

#: Quantity -> (estimate/truth column, SI unit, display unit, display factor).
QUANTITIES = {
    "p": ("p_rad_s", "rad/s", "deg/s", np.rad2deg(1.0)),
    "q": ("q_rad_s", "rad/s", "deg/s", np.rad2deg(1.0)),
    "r": ("r_rad_s", "rad/s", "deg/s", np.rad2deg(1.0)),
    "alpha": ("alpha_rad", "rad", "deg", np.rad2deg(1.0)),
    "beta": ("beta_rad", "rad", "deg", np.rad2deg(1.0)),
}
_ANGLES = ("alpha", "beta")
#: The translation direction, scored only where the truth has
#: :data:`vgraph.datasets.flightlog.TRUTH_DIRECTION_COLUMNS` (an imported EuRoC recording): the
#: angle (>= 0) between the estimate's body velocity direction, from its alpha and beta, and the
#: truth's. It then follows the quantities of :data:`QUANTITIES` in every report.
DIRECTION = "direction"
_DIRECTION_ENTRY = ("vel_dir_body", "rad", "deg", np.rad2deg(1.0))


def quantity_names(result):
    """The quantities of an :func:`associate` or :func:`evaluate` result: :data:`QUANTITIES`'
    names, then :data:`DIRECTION` where the truth has a direction."""
    return list(QUANTITIES) + ([DIRECTION] if DIRECTION in result else [])


def _quantity(name):
    """``(column, SI unit, display unit, display factor)`` of a quantity."""
    return _DIRECTION_ENTRY if name == DIRECTION else QUANTITIES[name]


def _label(name):
    """A quantity's name in the text tables (``dir``: the direction, to fit the columns)."""
    return "dir" if name == DIRECTION else name

#: Keys of :func:`error_statistics`' result, in display order.
STATISTICS = ("n", "rms", "mean", "std", "median_abs", "p95_abs", "max_abs", "norm2", "z_rms",
              "within_1sigma", "within_3sigma", "n_sigma")


def error_statistics(errors, sigmas=None):
    """Summary statistics of a set of errors, and of the errors relative to their sigmas.

    Parameters
    ----------
    errors : array_like, shape (N,)
        Estimate minus truth, in one SI unit (rad/s or rad). Non-finite entries are left out.
    sigmas : array_like, shape (N,), optional
        The estimate's standard deviation of each error, same unit. Entries that are not
        finite and positive (a method that gives none) leave their error out of the sigma
        statistics only.

    Returns
    -------
    stats : dict
        ``n`` (errors used), ``rms``, ``mean`` (the bias), ``std`` (population, ddof 0, so
        ``rms**2 == mean**2 + std**2``), ``median_abs``, ``p95_abs`` (95th percentile of
        ``|e|``, linear interpolation), ``max_abs``, ``norm2`` (sqrt of the sum of squares:
        the paper's "2-norm of total error"), all in the errors' unit; ``z_rms`` (RMS of
        ``e / sigma``), ``within_1sigma`` and ``within_3sigma`` (fractions with
        ``|e| <= k sigma``), over the ``n_sigma`` errors with a usable sigma. Floats are NaN
        where nothing was used (``norm2`` is then 0).
    """
    e = np.asarray(errors, dtype=float).reshape(-1)
    finite = np.isfinite(e)
    if sigmas is None:
        s = np.full(e.shape, np.nan)
    else:
        s = np.asarray(sigmas, dtype=float).reshape(-1)
        if s.shape != e.shape:
            raise ValueError(f"sigmas have shape {s.shape}, errors {e.shape}")
    s, e = s[finite], e[finite]
    n = len(e)
    nan = float("nan")
    stats = dict.fromkeys(STATISTICS, nan)
    stats.update(n=n, n_sigma=0, norm2=float(np.sqrt(np.sum(e * e))))
    if n:
        a = np.abs(e)
        stats.update(rms=float(np.sqrt(np.mean(e * e))), mean=float(np.mean(e)),
                     std=float(np.std(e)), median_abs=float(np.median(a)),
                     p95_abs=float(np.percentile(a, 95.0)), max_abs=float(np.max(a)))
    with np.errstate(invalid="ignore"):
        has_sigma = np.isfinite(s) & (s > 0)
    if has_sigma.any():
        z = e[has_sigma] / s[has_sigma]
        stats.update(n_sigma=int(has_sigma.sum()), z_rms=float(np.sqrt(np.mean(z * z))),
                     within_1sigma=float(np.mean(np.abs(z) <= 1.0)),
                     within_3sigma=float(np.mean(np.abs(z) <= 3.0)))
    return stats


#: Slack at the ends of the truth span when no association tolerance is given, s (float noise).
SPAN_SLACK_S = 1e-9


def sigma_column(column):
    """The estimates' standard-deviation column of a value column (``p_rad_s`` ->
    ``sigma_p_rad_s``)."""
    return "sigma_" + column


def associate(estimates, truth, t_offset_s=0.0, time_tolerance_s=None):
    """Pair every estimate with truth: the errors, their sigmas and their times, per quantity.

    Truth is interpolated linearly to the estimate times (``t_s + t_offset_s``). An estimate is
    associated with truth when its time lies within the truth span (``time_tolerance_s=None``)
    or within ``time_tolerance_s`` of a truth sample (then also just outside the span, taking
    the end value; an estimate inside a truth gap longer than twice the tolerance is dropped);
    other estimates are dropped and counted, not an error.

    Parameters
    ----------
    estimates : dict of str -> array, shape (K,)
        ``t_s``, any of ``p_rad_s, q_rad_s, r_rad_s, alpha_rad, beta_rad``, their optional
        ``sigma_*`` columns and optionally ``status`` (missing: every frame ok), as from
        :func:`vgraph.datasets.flightlog.read_estimates`.
    truth : dict of str -> array, shape (M,)
        ``t_s`` (strictly increasing) and any of the same quantity columns. A quantity whose
        column is missing, or entirely NaN, is absent. NaN rows of a column are left out of its
        interpolation.
    t_offset_s : float
        Added to the estimate times before association, s (a clock offset between the logs).
    time_tolerance_s : float, optional
        Largest distance from an estimate to the nearest truth sample, s.

    Returns
    -------
    pairs : dict
        For each quantity of :data:`QUANTITIES` a dict with ``present``, ``reason`` (why absent,
        else ""), ``unit`` (SI) and, over the frames used (a status of
        :data:`vgraph.results.STATUSES_WITH_VALUES` and a finite estimate), ``row`` (their
        estimate rows), ``t_s`` (shifted
        estimate times, s), ``error`` (estimate minus truth; angles wrapped to [-pi, pi)) and
        ``sigma`` (NaN where the estimates give none), arrays of shape (n_used,), and
        ``n_skipped`` (associated frames not used); the same for :data:`DIRECTION` where the
        truth has a direction (``error`` the angle, >= 0). Also ``t_s`` (every shifted
        estimate time, (K,)), ``status`` (object array (K,)), ``associated`` (bool (K,)),
        ``n_frames`` (K),
        ``n_outside_truth`` (frames not associated) and ``truth_span_s`` (first, last truth
        time, s).

    Raises
    ------
    ValueError
        Missing ``t_s``, columns of unequal length, empty truth, truth times not strictly
        increasing, non-finite times or offset, a negative tolerance, or no estimate
        associated at all (the message gives both spans).
    """
    t_est = _column(estimates, "t_s", "estimates")
    t_true = _column(truth, "t_s", "truth")
    n = len(t_est)
    for table, name, size in ((estimates, "estimates", n), (truth, "truth", len(t_true))):
        lengths = {c: len(np.atleast_1d(v)) for c, v in table.items()}
        if any(length != size for length in lengths.values()):
            raise ValueError(f"{name} columns have different lengths: {lengths}")
    if len(t_true) == 0:
        raise ValueError("truth is empty")
    if not np.all(np.isfinite(t_true)) or np.any(np.diff(t_true) <= 0):
        raise ValueError("truth t_s must be finite and strictly increasing")
    if not np.all(np.isfinite(t_est)):
        raise ValueError("estimates t_s must be finite")
    if not np.isfinite(t_offset_s):
        raise ValueError(f"time offset must be finite, got {t_offset_s}")
    if time_tolerance_s is not None and not time_tolerance_s >= 0:
        raise ValueError(f"time tolerance must be >= 0 s, got {time_tolerance_s}")
    t_est = t_est + float(t_offset_s)
    if time_tolerance_s is None:
        associated = (t_est >= t_true[0] - SPAN_SLACK_S) & (t_est <= t_true[-1] + SPAN_SLACK_S)
    else:
        j = np.searchsorted(t_true, t_est)
        before = t_true[np.clip(j - 1, 0, len(t_true) - 1)]
        after = t_true[np.clip(j, 0, len(t_true) - 1)]
        nearest = np.minimum(np.abs(t_est - before), np.abs(t_est - after))
        associated = nearest <= time_tolerance_s

    if n and not associated.any():
        raise ValueError(
            f"no estimate time within the truth span [{t_true[0]:.6g}, {t_true[-1]:.6g}] s "
            f"(estimates span [{t_est.min():.6g}, {t_est.max():.6g}] s after the offset of "
            f"{float(t_offset_s):.6g} s); are the logs aligned?")
    if "status" in estimates:
        status = np.array([str(s) for s in np.asarray(estimates["status"]).tolist()],
                          dtype=object)
    else:
        status = np.full(n, Status.OK.value, dtype=object)
    use = associated & np.isin(status, STATUSES_WITH_VALUES)
    t_clip = np.clip(t_est, t_true[0], t_true[-1])

    pairs = {}
    for name, (col, unit, _, _) in QUANTITIES.items():
        pairs[name] = _pair_one(name, col, unit, estimates, truth, t_est, t_clip, t_true, use,
                                int(associated.sum()))
    direction = _pair_direction(estimates, truth, t_est, t_true, use, int(associated.sum()))
    if direction is not None:
        pairs[DIRECTION] = direction
    pairs.update(t_s=t_est, status=status, associated=associated, n_frames=n,
                 n_outside_truth=int(n - associated.sum()),
                 truth_span_s=(float(t_true[0]), float(t_true[-1])))
    return pairs


def _pair_one(name, col, unit, estimates, truth, t_est, t_clip, t_true, use, n_associated):
    absent = {"present": False, "unit": unit, "row": np.empty(0, dtype=int),
              "t_s": np.empty(0), "error": np.empty(0), "sigma": np.empty(0),
              "n_skipped": n_associated}
    if col not in truth or not np.isfinite(np.asarray(truth[col], dtype=float)).any():
        return {**absent, "reason": "not in truth"}
    if col not in estimates:
        return {**absent, "reason": "not in estimates"}
    y_true = np.atleast_1d(np.asarray(truth[col], dtype=float))
    known = np.isfinite(y_true)
    y_est = np.atleast_1d(np.asarray(estimates[col], dtype=float))
    used = use & np.isfinite(y_est)
    err = y_est[used] - np.interp(t_clip[used], t_true[known], y_true[known])
    if name in _ANGLES:
        err = (err + np.pi) % (2.0 * np.pi) - np.pi
    scol = sigma_column(col)
    sigma = (np.atleast_1d(np.asarray(estimates[scol], dtype=float))[used] if scol in estimates
             else np.full(len(err), np.nan))
    return {"present": True, "reason": "", "unit": unit, "row": np.flatnonzero(used),
            "t_s": t_est[used], "error": err,
            "sigma": sigma, "n_skipped": int(n_associated - used.sum())}


def _pair_direction(estimates, truth, t_est, t_true, use, n_associated):
    """:func:`_pair_one` of :data:`DIRECTION`, or None when the truth has no direction.

    The truth's unit vectors are interpolated between two samples that both have one (a gap of
    unknown direction, a hovering MAV, is not bridged) and normalised; the error is the angle
    to ``(cos a cos b, sin b, sin a cos b)`` of the estimate's alpha ``a`` and beta ``b``.
    """
    from vgraph.datasets.flightlog import TRUTH_DIRECTION_COLUMNS

    if not all(c in truth for c in TRUTH_DIRECTION_COLUMNS):
        return None
    d_true = np.column_stack([np.atleast_1d(np.asarray(truth[c], dtype=float))
                              for c in TRUTH_DIRECTION_COLUMNS])
    known = np.all(np.isfinite(d_true), axis=1)
    if not known.any():
        return None
    if "alpha_rad" not in estimates or "beta_rad" not in estimates:
        return {"present": False, "reason": "no alpha, beta in estimates", "unit": "rad",
                "row": np.empty(0, dtype=int), "t_s": np.empty(0), "error": np.empty(0),
                "sigma": np.empty(0), "n_skipped": n_associated}
    a = np.atleast_1d(np.asarray(estimates["alpha_rad"], dtype=float))
    b = np.atleast_1d(np.asarray(estimates["beta_rad"], dtype=float))
    d_est = np.column_stack([np.cos(a) * np.cos(b), np.sin(b), np.sin(a) * np.cos(b)])
    m = len(t_true)
    j = np.searchsorted(t_true, t_est, side="right")      # t_true[j - 1] <= t < t_true[j]
    lo, hi = np.clip(j - 1, 0, m - 1), np.clip(j, 0, m - 1)
    span = t_true[hi] - t_true[lo]
    w = np.where(span > 0, (t_est - t_true[lo]) / np.where(span > 0, span, 1.0), 0.0)
    w = np.clip(w, 0.0, 1.0)
    has_truth = known[lo] & (known[hi] | (w == 0.0))
    used = use & has_truth & np.all(np.isfinite(d_est), axis=1)
    d_hi = np.where(known[hi[used], None], d_true[hi[used]], 0.0)    # w = 0 there if unknown
    d = (1.0 - w[used, None]) * d_true[lo[used]] + w[used, None] * d_hi
    d /= np.linalg.norm(d, axis=1)[:, None]
    e = d_est[used]
    err = np.arctan2(np.linalg.norm(np.cross(e, d), axis=1), np.sum(e * d, axis=1))
    return {"present": True, "reason": "", "unit": "rad", "row": np.flatnonzero(used),
            "t_s": t_est[used], "error": err, "sigma": np.full(len(err), np.nan),
            "n_skipped": int(n_associated - used.sum())}


def evaluate(estimates, truth, t_offset_s=0.0, time_tolerance_s=None):
    """Errors of estimates against truth, per quantity (SI units).

    Parameters
    ----------
    estimates, truth : dict of str -> array
        As :func:`associate`: estimates with optional ``sigma_*`` and ``status`` columns.
    t_offset_s : float
        Added to the estimate times, s.
    time_tolerance_s : float, optional
        Largest distance from an estimate to the nearest truth sample, s (default: any time
        within the truth span). Estimates not associated are dropped and counted.

    Returns
    -------
    result : dict
        For each quantity name in :data:`QUANTITIES` (``p q r alpha beta``) a dict with
        ``present`` (bool), ``reason`` (why absent, else ""), ``unit`` (SI unit), every key of
        :func:`error_statistics` (``n``, ``rms``, ``mean``, ``std``, ``median_abs``,
        ``p95_abs``, ``max_abs``, ``norm2``, ``z_rms``, ``within_1sigma``, ``within_3sigma``,
        ``n_sigma``; NaN when absent or nothing used; sigmas from the ``sigma_*`` columns),
        ``n_used`` (= ``n``) and ``n_skipped`` (frames associated with truth but not used).
        Also ``n_frames`` (estimate rows), ``n_outside_truth`` (rows not associated with
        truth), ``n_ok`` (status ok), ``by_status`` (status -> count, every row) and
        ``skipped_by_status`` (the same without ``ok``). Angle errors are wrapped to
        [-pi, pi). Where the truth has a direction, also :data:`DIRECTION` (the angle between
        the estimated and the true velocity direction, rad; no sigmas).

    Raises
    ------
    ValueError
        As :func:`associate`.
    """
    return summarize(associate(estimates, truth, t_offset_s, time_tolerance_s))


def summarize(pairs, rows=None):
    """:func:`evaluate`'s result from :func:`associate`'s, optionally on a subset of rows.

    Parameters
    ----------
    pairs : dict
        From :func:`associate`.
    rows : array of bool, shape (K,), optional
        Estimate rows to include (e.g. a time segment); default all.
    """
    n = pairs["n_frames"]
    rows = np.ones(n, dtype=bool) if rows is None else np.asarray(rows, dtype=bool)
    status = pairs["status"][rows]
    n_associated = int((pairs["associated"] & rows).sum())
    result = {}
    for name in quantity_names(pairs):
        q = pairs[name]
        take = rows[q["row"]]
        stats = error_statistics(q["error"][take], q["sigma"][take])
        if not q["present"]:
            stats = {k: (0 if k in ("n", "n_sigma") else np.nan) for k in stats}
        n_used = stats["n"]
        result[name] = {"present": q["present"], "reason": q["reason"], "unit": q["unit"],
                        **stats, "n_used": n_used, "n_skipped": n_associated - n_used}
    by_status = {}
    for s in status:
        by_status[s] = by_status.get(s, 0) + 1
    result.update(n_frames=int(rows.sum()), n_outside_truth=int(rows.sum()) - n_associated,
                  n_ok=int(by_status.get(Status.OK.value, 0)), by_status=by_status,
                  skipped_by_status={k: v for k, v in by_status.items() if k != Status.OK})
    return result


def _column(table, name, what):
    if name not in table:
        raise ValueError(f"{what} lack column {name}")
    return np.atleast_1d(np.asarray(table[name], dtype=float))


#: Table columns of :func:`format_evaluation`: (header, statistic, kind).
_TABLE = (("n", "n", "count"), ("RMS", "rms", "error"), ("mean", "mean", "error"),
          ("std", "std", "error"), ("med|e|", "median_abs", "error"),
          ("p95|e|", "p95_abs", "error"), ("max|e|", "max_abs", "error"),
          ("2-norm", "norm2", "error"), ("z_rms", "z_rms", "ratio"),
          ("1sig%", "within_1sigma", "percent"), ("3sig%", "within_3sigma", "percent"),
          ("skipped", "n_skipped", "count"))
_WIDTH = {"count": 8, "error": 9, "ratio": 7, "percent": 7}


def display_statistics(stats, name):
    """One quantity's statistics in display units: errors in deg/s (rates) or deg (angles),
    ``z_rms`` and the fractions unchanged, counts as ints.

    Parameters
    ----------
    stats : dict
        One quantity's entry of :func:`evaluate`'s result (SI).
    name : str
        The quantity (a key of :data:`QUANTITIES`).
    """
    factor = _quantity(name)[3]
    out = {}
    for _, key, kind in _TABLE:
        value = stats[key]
        out[key] = int(value) if kind == "count" else float(value) * (
            factor if kind == "error" else 1.0)
    return out


def format_evaluation(result, title=None):
    """Plain-text table of :func:`evaluate`'s result, rates in deg/s and angles in deg.

    Parameters
    ----------
    result : dict
        From :func:`evaluate`.
    title : str, optional
        First line, e.g. the estimator's name.

    Returns
    -------
    text : str
        A legend line, the header, then one row per quantity: frames used, RMS, mean (bias),
        std, median, 95th percentile and max of ``|error|``, the paper's 2-norm of total error
        (display units), RMS of error/sigma, the percentages within 1 and 3 sigma, frames
        skipped; then the frame counts by status.
    """
    head = f"{'quantity':<13}" + "".join(f"{h:>{_WIDTH[k]}}" for h, _, k in _TABLE)
    lines = [] if title is None else [str(title)]
    lines += ["errors: rates in deg/s, angles in deg; z = error / the estimate's sigma; "
              "2-norm = sqrt of the sum of squared errors"]
    if DIRECTION in result:
        lines.append("dir: angle between the estimated (alpha, beta) and the true body "
                     "velocity direction")
    lines += [head, "-" * len(head)]
    for name in quantity_names(result):
        r = result[name]
        label = f"{_label(name)} [{_quantity(name)[2]}]"
        if not r["present"]:
            lines.append(f"{label:<13}{'absent (' + r['reason'] + ')':>40}")
            continue
        d = display_statistics(r, name)
        lines.append(f"{label:<13}" + "".join(_cell(d[key], kind) for _, key, kind in _TABLE))
    detail = ", ".join(f"{k} {v}" for k, v in sorted(result["by_status"].items()))
    outside = result.get("n_outside_truth", 0)
    lines.append(f"frames: {result['n_frames']}, ok {result['n_ok']}, not ok "
                 f"{result['n_frames'] - result['n_ok']}"
                 + (f"; by status: {detail}" if detail else "")
                 + (f"; {outside} outside the truth (not evaluated)" if outside else ""))
    return "\n".join(lines)


def _cell(x, kind):
    w = _WIDTH[kind]
    if kind == "count":
        return f"{x:>{w}d}"
    if not np.isfinite(x):
        return f"{'-':>{w}}"
    if kind == "percent":
        return f"{100.0 * x:>{w}.1f}"
    return f"{x:>{w}.{2 if kind == 'ratio' else 4}f}"


# --------------------------------------------------------------------------------------------
# Segments, JSON, CSV and the error plot


def segment_rows(pairs, segment_s):
    """Split the associated estimate rows into consecutive time segments.

    Segments are ``segment_s`` long from the truth's first time; estimates associated just
    outside the span (a time tolerance) join the first or last segment.

    Parameters
    ----------
    pairs : dict
        From :func:`associate`.
    segment_s : float
        Segment length, s (> 0).

    Returns
    -------
    segments : list of (t_start_s, t_end_s, rows)
        Segments holding at least one associated estimate, in time order; ``rows`` a bool
        array of shape (K,) for :func:`summarize`.
    """
    if not segment_s > 0 or not np.isfinite(segment_s):
        raise ValueError(f"segment length must be a positive number of seconds, got {segment_s}")
    t0, t1 = pairs["truth_span_s"]
    count = max(int(np.ceil((t1 - t0) / segment_s - 1e-9)), 1)
    index = np.clip(np.floor((pairs["t_s"] - t0) / segment_s), 0, count - 1).astype(int)
    out = []
    for k in range(count):
        rows = pairs["associated"] & (index == k)
        if rows.any():
            out.append((t0 + k * segment_s, min(t0 + (k + 1) * segment_s, t1), rows))
    return out


def summarize_segments(pairs, segment_s):
    """:func:`summarize` over each time segment of :func:`segment_rows`.

    Returns
    -------
    segments : list of (t_start_s, t_end_s, result)
        ``result`` as :func:`evaluate`'s, over the segment's estimates.
    """
    return [(a, b, summarize(pairs, rows)) for a, b, rows in segment_rows(pairs, segment_s)]


def evaluate_segments(estimates, truth, segment_s, t_offset_s=0.0, time_tolerance_s=None):
    """:func:`evaluate` on consecutive time segments of the flight (:func:`segment_rows`).

    Returns
    -------
    segments : list of (t_start_s, t_end_s, result)
        ``result`` as :func:`evaluate`'s, over the segment's estimates.
    """
    return summarize_segments(associate(estimates, truth, t_offset_s, time_tolerance_s),
                              segment_s)


#: Statistics of the JSON and CSV reports, in order (display units, as the table).
REPORT_STATISTICS = ("rms", "mean", "std", "median_abs", "p95_abs", "max_abs", "norm2", "n",
                     "z_rms", "within_1sigma", "within_3sigma", "n_skipped")


def _report_entry(stats, name):
    d = display_statistics(stats, name)
    d["n_skipped"] = int(stats["n_skipped"])
    return {key: d[key] for key in REPORT_STATISTICS}


def evaluation_json(result, segments=None):
    """The evaluation as a JSON object keyed ``p q r alpha beta`` (and ``direction`` where the
    truth has one; display units).

    Parameters
    ----------
    result : dict
        From :func:`evaluate`.
    segments : list of (t_start_s, t_end_s, result), optional
        From :func:`evaluate_segments`; each quantity then also holds ``segments``, a list
        of objects with ``t_start_s``, ``t_end_s`` and the same statistics.

    Returns
    -------
    text : str
        Each quantity holds ``unit`` (``deg/s`` or ``deg``), ``present`` and
        :data:`REPORT_STATISTICS`: errors in deg/s or deg, ``z_rms`` unitless,
        ``within_1sigma`` and ``within_3sigma`` fractions (0-1); NaN is ``null``.
    """
    obj = {}
    for name in quantity_names(result):
        entry = {"unit": _quantity(name)[2], "present": bool(result[name]["present"]),
                 **_report_entry(result[name], name)}
        if segments is not None:
            entry["segments"] = [{"t_start_s": float(a), "t_end_s": float(b),
                                  **_report_entry(r[name], name)} for a, b, r in segments]
        obj[name] = entry
    return json.dumps(_nan_to_none(obj), indent=2, allow_nan=False)


def _nan_to_none(x):
    if isinstance(x, dict):
        return {k: _nan_to_none(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_nan_to_none(v) for v in x]
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


#: Columns of the evaluation CSV (:func:`write_evaluation_csv`).
CSV_COLUMNS = ("segment", "t_start_s", "t_end_s", "quantity", "unit") + REPORT_STATISTICS


def evaluation_table(result, segments=None, span_s=None):
    """The CSV report as a table: one row per quantity, for the whole log and each segment.

    Parameters
    ----------
    result : dict
        From :func:`evaluate`.
    segments : list of (t_start_s, t_end_s, result), optional
        From :func:`evaluate_segments`.
    span_s : (float, float), optional
        Times of the whole-log rows, s (default NaN).

    Returns
    -------
    table : dict of str -> array, keys :data:`CSV_COLUMNS`
        ``segment`` is ``all`` or the segment's index (0, 1, ...); ``unit`` the unit of
        every error statistic of the row (``deg/s`` for rates, ``deg`` for angles; a column
        holds both kinds, so the unit is a column, not part of the names).
    """
    span_s = (np.nan, np.nan) if span_s is None else span_s
    parts = [("all", span_s[0], span_s[1], result)]
    parts += [(str(k), a, b, r) for k, (a, b, r) in enumerate(segments or ())]
    rows = []
    for label, a, b, res in parts:
        for name in quantity_names(res):
            rows.append({"segment": label, "t_start_s": float(a), "t_end_s": float(b),
                         "quantity": name, "unit": _quantity(name)[2],
                         **_report_entry(res[name], name)})
    table = {}
    for c in CSV_COLUMNS:
        values = [row[c] for row in rows]
        kind = object if c in ("segment", "quantity", "unit") else (
            int if c in ("n", "n_skipped") else float)
        table[c] = np.array(values, dtype=kind)
    return table


def write_evaluation_csv(path, result, segments=None, span_s=None):
    """Write :func:`evaluation_table` to ``path`` (replaced atomically)."""
    write_csv(os.fspath(path), list(CSV_COLUMNS), evaluation_table(result, segments, span_s))


def format_segments(segments):
    """Plain-text table of per-segment RMS errors (deg/s, deg) and frames used.

    Parameters
    ----------
    segments : list of (t_start_s, t_end_s, result)
        From :func:`evaluate_segments`.
    """
    names = quantity_names(segments[0][2]) if segments else list(QUANTITIES)
    head = f"{'segment, s':<16}" + "".join(f"{_label(n):>9}" for n in names) + "".join(
        f"{'n ' + _label(n):>9}" for n in names)
    lines = ["RMS error per segment (rates deg/s, angles deg), frames used", head,
             "-" * len(head)]
    for a, b, res in segments:
        cells = "".join(_cell(display_statistics(res[n], n)["rms"], "error") for n in names)
        counts = "".join(f"{res[n]['n']:>9d}" for n in names)
        lines.append(f"{f'{a:.2f}-{b:.2f}':<16}{cells}{counts}")
    return "\n".join(lines)


#: Report kinds of :func:`check_report_output`: (file-name ending or None, first bytes of a
#: file of that kind, its name). An existing file is replaced only if it is of the kind.
REPORT_KINDS = {"csv": (None, ",".join(CSV_COLUMNS).encode(), "an evaluation CSV"),
                "png": (".png", b"\x89PNG\r\n\x1a\n", "a PNG image")}


def check_report_output(path, inputs, kind, protected_dirs=()):
    """Refuse, before any work, a report output that would destroy an input or another file.

    Parameters
    ----------
    path : path
        Where a report is to be written.
    inputs : sequence of path
        Files the evaluation reads (the log's files, the estimates); compared after resolving
        ``.``, ``..`` and links, and as hard links.
    kind : {"csv", "png"}
        What is written (:data:`REPORT_KINDS`): an existing file at ``path`` is replaced only
        if it is one.
    protected_dirs : sequence of path
        Folders nothing is written into (a log's ``frames/``, whose images are PNGs too).

    Raises
    ------
    ValueError
        ``path`` is one of ``inputs``, lies in ``protected_dirs``, or lacks the kind's
        file-name ending.
    FileExistsError
        ``path`` holds a file of another kind.
    OSError
        ``path`` could not be written
        (:func:`~vgraph.datasets.csv_tables.check_output_file`).
    """
    suffix, magic, what = REPORT_KINDS[kind]
    text = os.fspath(path)
    if suffix is not None and not text.lower().endswith(suffix):
        raise ValueError(f"{text}: the file name must end in {suffix}")
    target = os.path.realpath(text)
    for d in protected_dirs:
        d = os.fspath(d)
        if target.startswith(os.path.realpath(d) + os.sep):
            raise ValueError(f"{text}: lies in {d}, which holds the log's own files; write the "
                             "report elsewhere")
    for i in inputs:
        i = os.fspath(i)
        same = os.path.realpath(i) == target or (
            os.path.exists(i) and os.path.exists(target) and os.path.samefile(i, target))
        if same:
            raise ValueError(f"{text}: is an input of the evaluation ({i}); write the report "
                             "elsewhere")
    check_output_file(text)
    if os.path.lexists(text):
        try:
            with open(text, "rb") as f:
                ok = f.read(len(magic)) == magic
        except OSError:
            ok = False
        if not ok:
            raise FileExistsError(f"{text}: exists and is not {what}; remove it or choose "
                                  "another name")


def log_inputs(log_dir):
    """The files of a log directory that an evaluation output must never replace, and the
    folder it must never write into: ``(files, folders)``."""
    from vgraph.datasets.flightlog import FRAMES_DIR, LOG_FILES

    log_dir = os.fspath(log_dir)
    return [os.path.join(log_dir, n) for n in LOG_FILES], [os.path.join(log_dir, FRAMES_DIR)]


def plot_errors(pairs, path, title=None, n_sigma=3.0):
    """Errors against time, one panel per quantity, with the estimate's ``n_sigma`` band.

    Parameters
    ----------
    pairs : dict
        From :func:`associate`.
    path : str or Path
        PNG to write (replaced atomically).
    title : str, optional
    n_sigma : float
        Half-width of the band in sigmas.

    Returns
    -------
    path : str
    """
    import io

    from matplotlib.figure import Figure

    names = [n for n in quantity_names(pairs) if pairs[n]["present"]]
    if not names:
        raise ValueError("no quantity of the estimates has truth to plot errors against")
    fig = Figure(figsize=(8.5, 1.9 * len(names) + 0.8), layout="constrained")
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
    for ax, name in zip(axes, names):
        q, factor, unit = pairs[name], _quantity(name)[3], _quantity(name)[2]
        t, e, s = q["t_s"], q["error"] * factor, q["sigma"] * factor * n_sigma
        if np.any(np.isfinite(s)):
            ax.fill_between(t, -s, s, color="tab:blue", alpha=0.2, linewidth=0,
                            label=f"±{n_sigma:g}σ of the estimate")
        ax.plot(t, e, ".", color="k", markersize=2.5, label="error")
        ax.axhline(0.0, color="0.5", linewidth=0.8)
        ax.set_ylabel(f"{name} error, {unit}")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time, s")
    handles, labels = axes[0].get_legend_handles_labels()
    axes[0].legend(handles, labels, loc="upper right", fontsize="small")
    if title:
        fig.suptitle(title)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    replace_file(os.fspath(path), buffer.getvalue())
    return os.fspath(path)


# --------------------------------------------------------------------------------------------
# vgraph.evaluate(log, estimates): the API's function under the submodule's name


class _CallableModule(types.ModuleType):
    """This module, callable as :func:`vgraph.api.evaluate`.

    Importing a submodule binds its name in the package, so ``vgraph.evaluate`` is this module
    as soon as anything imports it; calling it runs the API's ``evaluate(log, estimates)``.
    """

    def __call__(self, log, estimates, t_offset_s=0.0, time_tolerance_s=None):
        from vgraph.api import evaluate as api_evaluate

        return api_evaluate(log, estimates, t_offset_s=t_offset_s,
                            time_tolerance_s=time_tolerance_s)


sys.modules[__name__].__class__ = _CallableModule
