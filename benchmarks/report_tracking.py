"""Tracking report: a simulated flight rendered to images, tracked, and estimated from the tracks.

For a scenario (default ``paper``): simulate the flight, render every frame, track the images
with KLT, then print tracks per frame (min/median/max), track lifetimes (median, 90th
percentile, frames and seconds), the track error against the exact projections of the world
points the tracks started on (median, 95th percentile, px), and the RMS errors of per-frame J1,
J2, J3 and the J3 smoother on the tracked features beside those on the simulator's exact
(noise-free) features. Progress goes to stderr, the report to stdout (and ``report.txt`` in the
output directory). The flight, its tracks and their errors come from ``tracked_flight.py`` beside
this file.

Usage::

    python benchmarks/report_tracking.py [--scenario paper] [--out tracking_out]
        [--max-features 300] [--seconds 20]
"""
import argparse
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from tracked_flight import (CLUTTER, GROUND, SKY, say, simulate_tracked_flight, track_errors,
                            track_world_points)
from vgraph.evaluate import QUANTITIES as EVALUATED
from vgraph.evaluate import evaluate
from vgraph.argtypes import number_type
from vgraph.pipeline import run_estimators

#: (label, method, mode) of the estimators compared.
ESTIMATORS = (("J1", "j1", "frame"), ("J2", "j2", "frame"), ("J3", "j3", "frame"),
              ("J3 smoother", "j3", "smoother"))
QUANTITIES = tuple(EVALUATED)     # p, q, r, alpha, beta


# ---------------------------------------------------------------------------------------------
# Track statistics


def track_statistics(tracks, n_frames):
    """Tracks per frame and track lifetimes.

    Parameters
    ----------
    tracks : table
        ``frame`` (int, 0 .. n_frames - 1), ``t_s``, ``track_id``.
    n_frames : int
        Frames of the log (frames without tracks count as 0).

    Returns
    -------
    stats : dict
        ``per_frame`` (array (n_frames,), int), ``lifetime_frames`` (array (T,): frames each
        track is seen in), ``lifetime_s`` (array (T,): last minus first time, s), ``n_tracks``.
    """
    frame = np.asarray(tracks["frame"], dtype=np.int64)
    tid = np.asarray(tracks["track_id"], dtype=np.int64)
    t = np.asarray(tracks["t_s"], dtype=float)
    if len(frame) and (frame.min() < 0 or frame.max() >= n_frames):
        raise ValueError(f"frames span {frame.min()}..{frame.max()}, outside 0..{n_frames - 1}")
    ids, inv, counts = np.unique(tid, return_inverse=True, return_counts=True)
    t_first = np.full(len(ids), np.inf)
    t_last = np.full(len(ids), -np.inf)
    np.minimum.at(t_first, inv, t)
    np.maximum.at(t_last, inv, t)
    return {"per_frame": np.bincount(frame, minlength=n_frames), "lifetime_frames": counts,
            "lifetime_s": t_last - t_first, "n_tracks": len(ids)}


# ---------------------------------------------------------------------------------------------
# Estimators on tracked versus exact features


def estimator_errors(log, estimators=ESTIMATORS, progress=False, name=""):
    """Run estimators on a log and evaluate them against its truth.

    Returns
    -------
    errors : dict
        label -> :func:`vgraph.evaluate.evaluate` result.
    wall_s : dict
        label -> wall time of the estimator (flow excluded), s.
    """
    runs = run_estimators(log, estimators, progress=progress, clock=time.perf_counter, name=name)
    return ({label: evaluate(run.estimates, log.truth) for label, run in runs.items()},
            {label: run.seconds for label, run in runs.items()})


@dataclass
class TrackingReport:
    """Everything :func:`format_tracking_report` prints (SI units, radians)."""

    scenario: str
    n_frames: int
    duration_s: float
    max_features: int
    tracked_stats: dict
    exact_stats: dict
    world_kind: np.ndarray            # kind of each tracked track's world point
    n_edge: int                       # tracks starting on an edge (see track_world_points)
    errors: dict                      # track_errors() of the tracked tracks
    estimator_errors: dict            # "exact"/"tracked" -> label -> evaluate() result
    wall_s: dict = field(default_factory=dict)


def tracking_report(flight, max_features, estimators=ESTIMATORS, progress=False):
    """Statistics, track errors and estimator errors of a :class:`TrackedFlight`."""
    n = len(flight.truth["t_s"])
    t = np.asarray(flight.truth["t_s"], dtype=float)
    wall = dict(flight.wall_s)
    start = time.perf_counter()
    say("matching tracks to world points", progress)
    world = track_world_points(flight.tracked.tracks, flight.tracked.camera, flight.city,
                               flight.truth)
    errors = track_errors(flight.tracked.tracks, flight.tracked.camera, flight.truth, world)
    wall["track error"] = time.perf_counter() - start
    est = {}
    for name, log in (("exact", flight.exact), ("tracked", flight.tracked)):
        est[name], w = estimator_errors(log, estimators, progress=progress, name=name)
        wall.update({f"{label} ({name})": v for label, v in w.items()})
    return TrackingReport(
        scenario=flight.scenario.name, n_frames=n, duration_s=float(t[-1] - t[0]),
        max_features=int(max_features),
        tracked_stats=track_statistics(flight.tracked.tracks, n),
        exact_stats=track_statistics(flight.exact.tracks, n),
        world_kind=world["kind"], n_edge=int(np.sum(world["edge"])), errors=errors,
        estimator_errors=est, wall_s=wall)


# ---------------------------------------------------------------------------------------------
# Text


def _pct(x, q):
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.percentile(x, q)) if len(x) else np.nan


def _kind_counts(kind):
    kind = np.asarray(kind)
    return {"building": int(np.sum(kind >= 0)), "ground": int(np.sum(kind == GROUND)),
            "clutter": int(np.sum(kind == CLUTTER)), "empty sky": int(np.sum(kind == SKY))}


def format_tracking_report(report):
    """Plain-text report: track counts, lifetimes, track error, estimator errors side by side.

    Returns
    -------
    text : str
        Rates in deg/s, angles in deg, pixels in px.
    """
    ts, xs = report.tracked_stats, report.exact_stats
    fps = (report.n_frames - 1) / report.duration_s if report.duration_s > 0 else np.nan
    lines = [f"Tracking report: scenario '{report.scenario}', {report.n_frames} frames "
             f"({report.duration_s:.2f} s, {fps:.0f} fps), tracker max {report.max_features} "
             "features", ""]
    head = f"{'':34s}{'tracked':>12s}{'exact':>12s}"
    lines += [head, "-" * len(head)]

    def row(label, a, b, fmt):
        lines.append(f"{label:34s}{format(a, fmt):>12s}{format(b, fmt):>12s}")

    row("tracks (distinct ids)", ts["n_tracks"], xs["n_tracks"], "d")
    for label, q in (("tracks per frame: min", 0), ("tracks per frame: median", 50),
                     ("tracks per frame: max", 100)):
        row(label, _pct(ts["per_frame"], q), _pct(xs["per_frame"], q), ".0f")
    row("track lifetime, median [frames]", _pct(ts["lifetime_frames"], 50),
        _pct(xs["lifetime_frames"], 50), ".0f")
    row("track lifetime, 90th pct [frames]", _pct(ts["lifetime_frames"], 90),
        _pct(xs["lifetime_frames"], 90), ".0f")
    row("track lifetime, median [s]", _pct(ts["lifetime_s"], 50), _pct(xs["lifetime_s"], 50),
        ".2f")
    row("track lifetime, 90th pct [s]", _pct(ts["lifetime_s"], 90), _pct(xs["lifetime_s"], 90),
        ".2f")

    e = report.errors
    later = e["age"] > 0
    err = e["error_px"][later]
    kinds = _kind_counts(report.world_kind)
    lines += ["", "Track error against the exact projection of the world point each track "
              "started on", "(observations after a track's first; px)"]
    lines.append("tracks starting on: " + ", ".join(f"{k} {v}" for k, v in kinds.items())
                 + f" (on an edge: {report.n_edge})")
    head = f"{'':22s}{'observations':>13s}{'median':>9s}{'95th pct':>10s}{'> 3 px':>9s}"
    lines += [head, "-" * len(head)]
    groups = (("all", np.ones(len(err), bool)), ("building", e["kind"][later] >= 0),
              ("ground", e["kind"][later] == GROUND), ("clutter", e["kind"][later] == CLUTTER),
              ("started on an edge", e["edge"][later]))
    for label, sel in groups:
        x = err[sel & np.isfinite(err)]
        if not len(x):
            continue
        lines.append(f"{label:22s}{len(x):13d}{np.median(x):9.3f}{np.percentile(x, 95):10.3f}"
                     f"{100 * np.mean(x > 3.0):8.1f}%")
    for age_lo, age_hi in ((1, 10), (10, 30), (30, 90), (90, None)):
        sel = (e["age"][later] >= age_lo) & (e["age"][later] < (age_hi or np.inf))
        x = err[sel & np.isfinite(err)]
        if len(x):
            label = f"age {age_lo}-{age_hi - 1} frames" if age_hi else f"age >= {age_lo} frames"
            lines.append(f"{label:22s}{len(x):13d}{np.median(x):9.3f}"
                         f"{np.percentile(x, 95):10.3f}{100 * np.mean(x > 3.0):8.1f}%")

    ex, tr = report.estimator_errors["exact"], report.estimator_errors["tracked"]
    lines += ["", "Estimator RMS error (p, q, r deg/s; alpha, beta deg), exact noise-free "
              "features | tracked features"]
    lines.append("(frames: how many frames give rates / angles)")
    head = (f"{'method':13s}" + "".join(f"{q:>8s}" for q in QUANTITIES) + "   frames |"
            + "".join(f"{q:>8s}" for q in QUANTITIES) + "   frames")
    lines += [head, "-" * len(head)]

    def frames(err):
        return f"{err['p']['n_used']}/{err['alpha']['n_used']}"
    for label in ex:
        a, b = ex[label], tr[label]
        lines.append(f"{label:13s}" + "".join(f"{np.rad2deg(a[q]['rms']):8.3f}" for q in QUANTITIES)
                     + f"{frames(a):>9s} |"
                     + "".join(f"{np.rad2deg(b[q]['rms']):8.3f}" for q in QUANTITIES)
                     + f"{frames(b):>9s}")
    if report.wall_s:
        lines += ["", "Wall time [s]: " + ", ".join(f"{k} {v:.1f}"
                                                     for k, v in report.wall_s.items())]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# Command line


def build_parser():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="paper",
                    help="shipped scenario name or YAML file (default: paper)")
    ap.add_argument("--out", default="tracking_out",
                    help="log directory to write frames and tracks into (default: tracking_out)")
    ap.add_argument("--max-features", type=number_type(int), default=300,
                    help="live tracks the tracker aims for per frame (default: 300)")
    ap.add_argument("--seconds", type=number_type(float), default=None,
                    help="use only the first SECONDS of the flight (default: all of it)")
    return ap


def main(argv=None):
    args = build_parser().parse_args(argv)
    start = time.perf_counter()
    try:
        flight = simulate_tracked_flight(args.scenario, args.out, max_features=args.max_features,
                                         seconds=args.seconds, progress=True)
    except ValueError as exc:          # bad scenario, too short a flight: one clear message
        print(f"report_tracking: {exc}", file=sys.stderr)
        return 2
    report = tracking_report(flight, args.max_features, progress=True)
    report.wall_s["total"] = time.perf_counter() - start
    text = format_tracking_report(report)
    print(text)
    (flight.out_dir / "report.txt").write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
