"""A simulated flight rendered and tracked, and how far its tracks drift from the world.

A scenario is flown and its city built (:func:`vgraph.datasets.simulate.simulate_scene`), the
flight is rendered to a log's ``frames/`` (:func:`vgraph.datasets.render.render_frames`) and
tracked with KLT (:func:`vgraph.tracker.track_log`, which keeps the simulator's exact tracks aside
in ``tracks_exact.csv``).

The *track error* is how far a track drifts from the world point it started on. The point is
where the exact ray through the track's first sub-pixel position meets the renderer's world
(:meth:`~vgraph.datasets.render.CityRenderer.cast_rays`; or the clutter blob it started on, from
:meth:`~vgraph.datasets.render.CityRenderer.visible_clutter`); the renderer's
:meth:`~vgraph.datasets.render.CityRenderer.cast` of that frame flags starts on an edge and
decides clutter visibility, and the point is projected with the true pose in every later frame
of the track.

Used by ``benchmarks/report_tracking.py``; nothing here is on the CLI.
"""
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vgraph.datasets.city import GROUND, SKY  # noqa: F401 (kinds of world point, with CLUTTER)

#: Kind of a track starting on a clutter blob (:func:`track_world_points`); the others are the
#: renderer's: box indices ``m >= 0`` are buildings, :data:`GROUND`, :data:`SKY`.
CLUTTER = -3
#: A track starting this close to a visible clutter point's projection is on that clutter blob, px.
CLUTTER_MATCH_PX = 2.0
#: Truth rows and track times further apart than this are different frames, s.
TIME_MATCH_S = 1e-6


def say(message, progress):
    """Print a stage message on stderr if ``progress``."""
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
        Passed to :class:`vgraph.datasets.render.CityRenderer` and
        :class:`vgraph.tracker.FeatureTracker`.

    Returns
    -------
    TrackedFlight
    """
    from vgraph.datasets.flightlog import FRAMES_DIR, TRACKS_FILE, read_log, write_log
    from vgraph.datasets.render import render_frames
    from vgraph.datasets.scenario import Scenario, load_scenario
    from vgraph.datasets.simulate import log_from_scene, simulate_scene
    from vgraph.tracker import EXACT_TRACKS_FILE, PROVENANCE_FILE, track_log

    if int(max_features) != max_features or max_features < 1:
        raise ValueError(f"max_features must be a positive integer, got {max_features!r}")
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    out = Path(out_dir)
    wall = {}
    start = time.perf_counter()
    say(f"simulating '{sc.name}'", progress)
    truth, city, obs = simulate_scene(sc, progress=progress)
    truth, obs = first_seconds(truth, obs, seconds)
    exact = log_from_scene(sc, truth, obs)
    out.mkdir(parents=True, exist_ok=True)
    for stale in (TRACKS_FILE, EXACT_TRACKS_FILE, PROVENANCE_FILE):
        (out / stale).unlink(missing_ok=True)    # a previous run's tracks are not this flight's
    write_log(out, sc.camera, exact.tracks, truth)
    exact.path = str(out)
    wall["simulate"] = time.perf_counter() - start
    start = time.perf_counter()
    say(f"rendering {len(truth['t_s'])} frames into {out / FRAMES_DIR}", progress)
    render_frames(sc.camera, city, truth, out, progress=progress, **(render_options or {}))
    wall["render"] = time.perf_counter() - start
    start = time.perf_counter()
    say(f"tracking (max {max_features} features)", progress)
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
        Position and Euler angles (see :func:`vgraph.datasets.observe.truth_poses`).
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
    from vgraph.datasets.observe import truth_poses

    pos, R = truth_poses(truth, rows)
    return pos, R, R @ np.asarray(camera.R_body_camera, dtype=float)


def track_world_points(tracks, camera, city, truth, renderer=None):
    """The world point each track starts on.

    The exact ray through each track's first sub-pixel position is cast into the renderer's
    world (:meth:`~vgraph.datasets.render.CityRenderer.cast_rays`), so a track that started on a
    surface point gets that point exactly. A track starting within :data:`CLUTTER_MATCH_PX` of a
    visible clutter blob's centre is on that clutter point; one starting on empty sky has no
    point. The renderer's :meth:`~vgraph.datasets.render.CityRenderer.cast` of the first frame
    decides clutter visibility (as the renderer does) and flags ``edge`` starts: the pixel's
    centre shows another surface than the sub-pixel ray (building outlines, grazing faces),
    where "the point a track started on" is ambiguous by a pixel.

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
    start_rows = np.unique(rows)
    pos, R_body, R_cam = camera_poses(truth, camera, start_rows)
    for j, row in enumerate(start_rows):
        sel = np.flatnonzero(rows == row)
        o = pos[j]
        kind_img, depth_img = renderer.cast(o, R_body[j])
        xn, yn = camera.normalise(xy[sel])
        d = np.column_stack([xn, yn, np.ones(len(sel))]) @ R_cam[j].T   # NED, unit z_cam
        t, kind = renderer.cast_rays(o, d)
        iy, ix = renderer.pixel_cells(xy[sel])
        edge[sel] = kind_img[iy, ix] != kind
        p = o + np.where(np.isfinite(t), t, np.nan)[:, None] * d
        cand, cpx, _ = renderer.visible_clutter(o, R_body[j], depth_img)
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
