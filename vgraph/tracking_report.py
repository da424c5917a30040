"""How well image tracking serves the estimators: a simulated flight rendered, tracked, compared.

A scenario is flown and its city built (:func:`vgraph.datasets.simulate.simulate_scene`), the flight is
rendered to a log's ``frames/`` (:func:`vgraph.datasets.render.render_frames`) and tracked with KLT
(:func:`vgraph.tracker.track_log`, which keeps the simulator's exact tracks aside in
``tracks_exact.csv``). The report then gives

* tracks per frame and track lifetimes;
* the *track error*: how far a track drifts from the world point it started on. The point is
  where the exact ray through the track's first sub-pixel position meets the renderer's world
  (ground, boxes; or the clutter blob it started on), the renderer's
  :meth:`~vgraph.datasets.render.CityRenderer.cast` of that frame flags starts on an edge and decides
  clutter visibility, and the point is projected with the true pose in every later frame of
  the track;
* every estimator's errors on the tracked features beside those on the exact (noise-free)
  features of the same flight.

The benchmark ``benchmarks/report_tracking.py`` runs it; nothing here is on the CLI.
"""
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vgraph.demo import run_case

#: (label, method, mode) of the estimators compared.
ESTIMATORS = (("J1", "j1", "frame"), ("J2", "j2", "frame"), ("J3", "j3", "frame"),
              ("J3 smoother", "j3", "smoother"))
QUANTITIES = ("p", "q", "r", "alpha", "beta")

#: Kinds of world point a track can start on (``kind`` of :func:`track_world_points`): box
#: indices ``m >= 0`` are buildings.
GROUND, SKY, CLUTTER = -2, -1, -3
#: A track starting this close to a visible clutter point's projection is on that clutter blob, px.
CLUTTER_MATCH_PX = 2.0
#: Truth rows and track times further apart than this are different frames, s.
TIME_MATCH_S = 1e-6


def _say(message, progress):
    if progress:
        print(message, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------
# Simulating, rendering and tracking one flight


@dataclass
class TrackedFlight:
    """One simulated flight, its rendered frames and both sets of tracks.

    Attributes
    ----------
    scenario : vgraph.datasets.scenario.Scenario
    city : vgraph.datasets.city.City
    truth : table
        One row per rendered frame (the first ``seconds`` of the flight).
    exact : vgraph.datasets.flightlog.FlightLog
        The simulator's noise-free tracks of the same frames.
    tracked : vgraph.datasets.flightlog.FlightLog
        KLT tracks from the rendered images (read back from ``out_dir``).
    out_dir : Path
        Log directory: ``camera.yaml``, ``truth.csv``, ``frames.csv``, ``frames/``, ``tracks.csv``
        (tracked), ``tracks_exact.csv``.
    wall_s : dict
        Wall time of each stage (``simulate``, ``render``, ``track``), s.
    """

    scenario: object
    city: object
    truth: dict
    exact: object
    tracked: object
    out_dir: Path
    wall_s: dict = field(default_factory=dict)


def first_seconds(truth, obs, seconds):
    """The first ``seconds`` of a simulated flight: truth rows and the observations in them.

    Parameters
    ----------
    truth : table
        One row per frame.
    obs : table
        ``frame`` indexes truth rows (as from :func:`vgraph.datasets.observe.observe_flight`).
    seconds : float or None
        Flight time kept from the first frame, s; None keeps everything.

    Returns
    -------
    truth, obs : tables
    """
    if seconds is None:
        return truth, obs
    if not (np.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds must be a positive number, got {seconds!r}")
    t = np.asarray(truth["t_s"], dtype=float)
    n = int(np.searchsorted(t, t[0] + seconds + TIME_MATCH_S, side="right"))
    if n < 3:
        raise ValueError(f"the first {seconds} s hold {n} frame(s); need at least 3")
    keep = np.asarray(obs["frame"]) < n
    return ({c: np.asarray(v)[:n] for c, v in truth.items()},
            {c: np.asarray(v)[keep] for c, v in obs.items()})


def simulate_tracked_flight(scenario, out_dir, max_features=300, seconds=None, progress=False,
                            render_options=None, tracker_options=None):
    """Fly a scenario, render it, track the images; the exact tracks are kept alongside.

    Parameters
    ----------
    scenario : Scenario, str or path
        A loaded scenario, a shipped scenario's name or a YAML file.
    out_dir : path
        Log directory to write (created; an existing log there is overwritten).
    max_features : int
        Live tracks the tracker aims for per frame.
    seconds : float, optional
        Use only the first ``seconds`` of the flight (the city is the whole flight's).
    progress : bool
        Stage messages and progress bars on stderr.
    render_options, tracker_options : dict, optional
        Passed to :class:`vgraph.datasets.render.CityRenderer` and :class:`vgraph.tracker.FeatureTracker`.

    Returns
    -------
    TrackedFlight
    """
    from vgraph.datasets.flightlog import read_log, write_log
    from vgraph.datasets.render import render_frames
    from vgraph.datasets.scenario import Scenario, load_scenario
    from vgraph.datasets.simulate import log_from_scene, simulate_scene
    from vgraph.tracker import track_log

    if int(max_features) != max_features or max_features < 1:
        raise ValueError(f"max_features must be a positive integer, got {max_features!r}")
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    out = Path(out_dir)
    wall = {}
    start = time.perf_counter()
    _say(f"simulating '{sc.name}'", progress)
    truth, city, obs = simulate_scene(sc, progress=progress)
    truth, obs = first_seconds(truth, obs, seconds)
    exact = log_from_scene(sc, truth, obs)
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("tracks.csv", "tracks_exact.csv", "tracks_tracker.txt"):
        (out / stale).unlink(missing_ok=True)    # a previous run's tracks are not this flight's
    write_log(out, sc.camera, exact.tracks, truth)
    exact.path = str(out)
    wall["simulate"] = time.perf_counter() - start
    start = time.perf_counter()
    _say(f"rendering {len(truth['t_s'])} frames into {out / 'frames'}", progress)
    render_frames(sc.camera, city, truth, out, progress=progress, **(render_options or {}))
    wall["render"] = time.perf_counter() - start
    start = time.perf_counter()
    _say(f"tracking (max {max_features} features)", progress)
    track_log(out, max_features=max_features, progress=progress, **(tracker_options or {}))
    tracked = read_log(out)
    wall["track"] = time.perf_counter() - start
    return TrackedFlight(sc, city, truth, exact, tracked, out, wall)


# ---------------------------------------------------------------------------------------------
# Track error against the exact projections


def frame_rows(truth, t_s):
    """Truth row of each time (the frame it was rendered from).

    Parameters
    ----------
    truth : table
        ``t_s`` strictly increasing.
    t_s : array, shape (N,)

    Returns
    -------
    rows : array, shape (N,), int

    Raises
    ------
    ValueError
        A time with no truth row within :data:`TIME_MATCH_S`.
    """
    t_true = np.asarray(truth["t_s"], dtype=float)
    t = np.asarray(t_s, dtype=float).ravel()
    hi = np.clip(np.searchsorted(t_true, t), 0, len(t_true) - 1)
    lo = np.maximum(hi - 1, 0)
    i = np.where(np.abs(t_true[lo] - t) < np.abs(t_true[hi] - t), lo, hi)     # nearest row
    bad = np.abs(t_true[i] - t) > TIME_MATCH_S
    if bad.any():
        raise ValueError(f"{int(bad.sum())} track time(s) match no truth row (first "
                         f"{float(t[bad][0])!r} s); tracks and truth must come from one flight")
    return i


def camera_poses(truth, camera, rows):
    """Camera position and orientation at truth rows.

    Parameters
    ----------
    truth : table
        ``phi_rad, theta_rad, psi_rad`` (Euler 3-2-1, NED to body) and ``north_m, east_m,
        down_m``.
    camera : CameraModel
        Supplies ``R_body_camera``.
    rows : array, shape (N,), int

    Returns
    -------
    position : array, shape (N, 3)
        NED, m (the camera sits at the centre of gravity).
    R_ned_body : array, shape (N, 3, 3)
        ``v_ned = R_ned_body @ v_body``.
    R_ned_cam : array, shape (N, 3, 3)
        Columns: OpenCV camera axes in NED.
    """
    from vgraph.factors.frames import rotation_ned_from_body

    R = rotation_ned_from_body(np.asarray(truth["phi_rad"])[rows],
                               np.asarray(truth["theta_rad"])[rows],
                               np.asarray(truth["psi_rad"])[rows]).reshape(-1, 3, 3)
    pos = np.column_stack([np.asarray(truth[c], dtype=float)[rows]
                           for c in ("north_m", "east_m", "down_m")])
    return pos, R, R @ np.asarray(camera.R_body_camera, dtype=float)


def _clutter_points(city):
    """The clutter the renderer draws: off-building points more than 1 m above the ground."""
    pts = getattr(city, "points", None)
    if pts is None:
        return np.zeros((0, 3))
    pts = np.asarray(pts, dtype=float).reshape(-1, 3)
    face = np.asarray(getattr(city, "point_face", np.full(len(pts), -1))).ravel()
    return pts[(face == -1) & (pts[:, 2] < -1.0)]


def _cast_rays(o, d, bmin, bmax):
    """Nearest hit of rays with the ground and the boxes (the renderer's world, exactly).

    Parameters
    ----------
    o : array, shape (3,)
        Ray origin, NED, m.
    d : array, shape (N, 3)
        Ray directions, NED, scaled to unit optical-axis component (so ``t`` is a depth).
    bmin, bmax : array, shape (M, 3)
        Box corners, NED.

    Returns
    -------
    t : array, shape (N,)
        Depth of the hit along the optical axis, m; inf for sky.
    kind : array, shape (N,), int
        Box index, :data:`GROUND` or :data:`SKY`.
    """
    t = np.full(len(d), np.inf)
    kind = np.full(len(d), SKY, dtype=int)
    if o[2] < 0:
        g = d[:, 2] > 0
        t[g] = -o[2] / d[g, 2]
        kind[g] = GROUND
    if len(bmin) and len(d):
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (bmin[None] - o) / d[:, None, :]                      # (N, M, 3)
            t2 = (bmax[None] - o) / d[:, None, :]
        t_in = np.max(np.fmin(t1, t2), axis=2)
        t_out = np.min(np.fmax(t1, t2), axis=2)
        t_box = np.where((t_in <= t_out) & (t_in > 0), t_in, np.inf)
        m = np.argmin(t_box, axis=1)
        tb = t_box[np.arange(len(d)), m]
        nearer = tb < t
        t[nearer] = tb[nearer]
        kind[nearer] = m[nearer]
    return t, kind


def track_world_points(tracks, camera, city, truth, renderer=None):
    """The world point each track starts on.

    The exact ray through each track's first sub-pixel position is cast into the renderer's
    world (ground and boxes, nearest hit), so a track that started on a surface point gets that
    point exactly. A track starting within :data:`CLUTTER_MATCH_PX` of a visible clutter blob's
    centre is on that clutter point; one starting on empty sky has no point. The renderer's
    :meth:`~vgraph.datasets.render.CityRenderer.cast` of the first frame decides clutter visibility
    (as the renderer does) and flags ``edge`` starts: the pixel's centre shows another surface
    than the sub-pixel ray (building outlines, grazing faces), where "the point a track started
    on" is ambiguous by a pixel.

    Parameters
    ----------
    tracks : table
        ``t_s, track_id, x_px, y_px`` (as from :func:`vgraph.datasets.flightlog.read_tracks`).
    camera : CameraModel
    city : vgraph.datasets.city.City
    truth : table
        The flight's truth (``t_s``, Euler angles, NED position), one row per frame.
    renderer : CityRenderer, optional
        Built from ``camera`` and ``city`` if not given.

    Returns
    -------
    world : table
        ``track_id`` (int, sorted), ``point_ned`` (array (T, 3), m; NaN without a point),
        ``kind`` (int: ``m >= 0`` building, :data:`GROUND`, :data:`CLUTTER`, :data:`SKY`),
        ``edge`` (bool).
    """
    from vgraph.datasets.render import CityRenderer

    if renderer is None:
        renderer = CityRenderer(camera, city)
    tid = np.asarray(tracks["track_id"], dtype=np.int64)
    ids, first = np.unique(tid, return_index=True)
    xy = np.column_stack([np.asarray(tracks["x_px"], float)[first],
                          np.asarray(tracks["y_px"], float)[first]])
    rows = frame_rows(truth, np.asarray(tracks["t_s"], float)[first])
    points = np.full((len(ids), 3), np.nan)
    kinds = np.full(len(ids), SKY, dtype=int)
    edge = np.zeros(len(ids), dtype=bool)
    clutter = _clutter_points(city)
    boxes = np.asarray(city.boxes, dtype=float).reshape(-1, 5)
    bmin = np.column_stack([boxes[:, 0], boxes[:, 1], -boxes[:, 4]])
    bmax = np.column_stack([boxes[:, 2], boxes[:, 3], np.zeros(len(boxes))])
    s = renderer.supersample
    start_rows = np.unique(rows)
    pos, R_body, R_cam = camera_poses(truth, camera, start_rows)
    for j, row in enumerate(start_rows):
        sel = np.flatnonzero(rows == row)
        o, R = pos[j], R_cam[j]
        kind_img, depth_img = renderer.cast(o, R_body[j])
        H, W = kind_img.shape

        def cell(px):     # (super)pixel holding each position
            return (np.clip(np.round((px[:, 1] + 0.5) * s - 0.5).astype(int), 0, H - 1),
                    np.clip(np.round((px[:, 0] + 0.5) * s - 0.5).astype(int), 0, W - 1))

        xn, yn = camera.normalise(xy[sel])
        d = np.column_stack([xn, yn, np.ones(len(sel))]) @ R.T          # NED, unit z_cam
        t, kind = _cast_rays(o, d, bmin, bmax)
        iy, ix = cell(xy[sel])
        edge[sel] = kind_img[iy, ix] != kind
        p = o + np.where(np.isfinite(t), t, np.nan)[:, None] * d
        if len(clutter):
            pc = (clutter - o) @ R
            front = pc[:, 2] > 1.0
            px = camera.project(pc[front])
            ok = camera.in_image(px)
            cy, cx = cell(px[ok])
            seen = depth_img[cy, cx] > pc[front][ok, 2]
            cand, cpx = clutter[front][ok][seen], px[ok][seen]
            if len(cand):
                dist = np.linalg.norm(xy[sel, None, :] - cpx[None, :, :], axis=2)
                near = np.argmin(dist, axis=1)
                on = dist[np.arange(len(sel)), near] < CLUTTER_MATCH_PX
                p[on] = cand[near[on]]
                kind[on] = CLUTTER
                edge[sel[on]] = False
        points[sel] = p
        kinds[sel] = np.where(np.all(np.isfinite(p), axis=1), kind, SKY)
    return {"track_id": ids, "point_ned": points, "kind": kinds, "edge": edge}


def track_errors(tracks, camera, truth, world):
    """Distance of every observation from the projection of its track's world point.

    Parameters
    ----------
    tracks : table
        ``t_s, track_id, x_px, y_px``.
    camera : CameraModel
    truth : table
        One row per frame.
    world : table
        From :func:`track_world_points` (covers every track id of ``tracks``).

    Returns
    -------
    errors : table, one row per observation, in the order of ``tracks``
        ``track_id``, ``age`` (frames since the track's first observation, 0 there),
        ``kind`` and ``edge`` (of its world point), ``error_px`` (NaN where the track has no
        world point or the point is behind the camera).
    """
    tid = np.asarray(tracks["track_id"], dtype=np.int64)
    j = np.searchsorted(world["track_id"], tid)
    if np.any(j >= len(world["track_id"])) or np.any(world["track_id"][np.minimum(
            j, len(world["track_id"]) - 1)] != tid):
        raise ValueError("world points do not cover every track of the table")
    rows = frame_rows(truth, tracks["t_s"])
    pos, _, R_cam = camera_poses(truth, camera, rows)
    pc = np.einsum("ni,nij->nj", world["point_ned"][j] - pos, R_cam)
    err = np.full(len(tid), np.nan)
    front = np.isfinite(pc[:, 2]) & (pc[:, 2] > 1e-6)
    px = camera.project(pc[front])
    err[front] = np.hypot(np.asarray(tracks["x_px"], float)[front] - px[:, 0],
                          np.asarray(tracks["y_px"], float)[front] - px[:, 1])
    # Age in frames: truth rows since the track's first row.
    first_row = np.full(len(world["track_id"]), np.iinfo(np.int64).max)
    np.minimum.at(first_row, j, rows)
    return {"track_id": tid, "age": rows - first_row[j], "kind": world["kind"][j],
            "edge": world["edge"][j], "error_px": err}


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
    case = run_case(name, log, progress=progress, estimators=estimators, clock=time.perf_counter)
    return case.errors, case.seconds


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
    _say("matching tracks to world points", progress)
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
