"""A city scaled to the aircraft, laid along a flown trajectory (the paper's Section V recipe).

Axis-aligned box buildings stand on flat ground at ``down = 0`` (NED, m) in lots along the ground
track; a building that would come within ``clearance_m`` of the flight path is left out, so the
aircraft never flies through one. Each building face (four walls and the roof) carries feature
points at the centres of a grid of about 50 ft; feature points are scattered uniformly on the
ground around the path; a few points far away in all directions above the ground are background
clutter. Everything is drawn from one seeded generator, so a scenario always gives the same city.
"""
from dataclasses import dataclass

import numpy as np

#: Outward unit normals (NED) of a box's faces, by face number within the box:
#: north_min wall, north_max wall, east_min wall, east_max wall, roof.
FACE_NORMALS = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0],
                         [0.0, 0.0, -1.0]])
FACES_PER_BOX = len(FACE_NORMALS)
#: What a ray or a point is on when not on box ``m >= 0``: nothing (sky) or the ground.
SKY, GROUND = -1, -2
#: Ground points lie at ``down = 0``; points within this of it are on the ground, m.
_GROUND_TOLERANCE_M = 1e-9


@dataclass
class City:
    """Buildings and feature points.

    Attributes
    ----------
    boxes : array, shape (M, 5)
        ``[north_min_m, east_min_m, north_max_m, east_max_m, height_m]`` of each building, on
        the ground at ``down = 0`` (its roof at ``down = -height_m``).
    points : array, shape (K, 3)
        Feature points, NED, m.
    point_face : array, shape (K,), int
        Face of each point, ``FACES_PER_BOX * box + k`` with ``k`` indexing
        :data:`FACE_NORMALS`; -1 for ground points and clutter.
    """

    boxes: np.ndarray
    points: np.ndarray
    point_face: np.ndarray

    @property
    def face_normals(self):
        """Outward normal of every face, shape (FACES_PER_BOX * M, 3), NED."""
        return np.tile(FACE_NORMALS, (len(self.boxes), 1))

    @property
    def point_box(self):
        """Building of each point, shape (K,), -1 for ground points and clutter."""
        return np.where(self.point_face >= 0, self.point_face // FACES_PER_BOX, -1)


def box_bounds(boxes):
    """Lower and upper NED corners of box buildings standing on ``down = 0``.

    Parameters
    ----------
    boxes : array, shape (M, 5)
        ``[north_min, east_min, north_max, east_max, height]``, m.

    Returns
    -------
    lo, hi : array, shape (M, 3)
        ``(north_min, east_min, -height)`` and ``(north_max, east_max, 0)``, m.
    """
    boxes = np.asarray(boxes, dtype=float).reshape(-1, 5)
    lo = np.column_stack([boxes[:, 0], boxes[:, 1], -boxes[:, 4]])
    hi = np.column_stack([boxes[:, 2], boxes[:, 3], np.zeros(len(boxes))])
    return lo, hi


def box_corners(lo, hi):
    """The eight corners of each box, shape (M, 8, 3), NED.

    Corner ``4 i + 2 j + k`` takes north from ``hi`` if ``i``, east if ``j`` and down if ``k``
    (else from ``lo``), for the bounds ``lo, hi`` (M, 3) of :func:`box_bounds`.
    """
    sel = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    return np.where(sel[None, :, :] == 0, lo[:, None, :], hi[:, None, :])


def is_ground_point(points, point_face):
    """Mask of ground points among city points: on no face and at ``down = 0``.

    Parameters
    ----------
    points : array, shape (K, 3)
        NED, m.
    point_face : array, shape (K,), int
        As :attr:`City.point_face`; clutter is on no face either, but above the ground.
    """
    return (np.asarray(point_face) < 0) & (np.abs(np.asarray(points)[:, 2]) < _GROUND_TOLERANCE_M)


def face_points(box, spacing_m):
    """Feature points on the five faces of one building, at the centres of a ``spacing_m`` grid.

    Centres rather than corners keep every point off the box's edges, so a point belongs to one
    face only.

    Parameters
    ----------
    box : array, shape (5,)
        ``[north_min, east_min, north_max, east_max, height]``, m.
    spacing_m : float
        Grid spacing (the paper's 50 ft = 15.24 m); each face gets a whole number of cells of
        about this size.

    Returns
    -------
    points : array, shape (P, 3)
        NED, m.
    face : array, shape (P,), int
        Face number within the box (index into :data:`FACE_NORMALS`).
    """
    n0, e0, n1, e1, h = (float(x) for x in box)

    def centres(a, b):
        count = max(1, int(round((b - a) / spacing_m)))
        return a + (np.arange(count) + 0.5) * (b - a) / count

    ns, es, ds = centres(n0, n1), centres(e0, e1), -centres(0.0, h)
    pts, face = [], []
    for k, fixed in ((0, n0), (1, n1)):  # walls of constant north
        E, D = np.meshgrid(es, ds, indexing="ij")
        pts.append(np.column_stack([np.full(E.size, fixed), E.ravel(), D.ravel()]))
        face.append(np.full(E.size, k))
    for k, fixed in ((2, e0), (3, e1)):  # walls of constant east
        N, D = np.meshgrid(ns, ds, indexing="ij")
        pts.append(np.column_stack([N.ravel(), np.full(N.size, fixed), D.ravel()]))
        face.append(np.full(N.size, k))
    N, E = np.meshgrid(ns, es, indexing="ij")
    pts.append(np.column_stack([N.ravel(), E.ravel(), np.full(N.size, -h)]))
    face.append(np.full(N.size, 4))
    return np.vstack(pts), np.concatenate(face)


def _distance_to_polyline(q, path):
    """Horizontal distance from points ``q`` (N, 2) to a polyline ``path`` (P, 2), and the
    index of the nearest path vertex."""
    a, b = path[:-1], path[1:]
    ab = b - a
    L2 = np.maximum(np.sum(ab * ab, axis=1), 1e-12)
    t = np.clip(((q[:, None, :] - a[None]) * ab[None]).sum(-1) / L2, 0.0, 1.0)
    nearest = a[None] + t[..., None] * ab[None]
    d = np.linalg.norm(q[:, None, :] - nearest, axis=-1)
    return d.min(axis=1)


def _box_path_clearance(boxes, path_ne, path_h):
    """Smallest 3-D distance from each box to the sampled flight path, m, shape (M,)."""
    lo = np.column_stack([boxes[:, 0], boxes[:, 1], np.zeros(len(boxes))])
    hi = np.column_stack([boxes[:, 2], boxes[:, 3], boxes[:, 4]])
    p = np.column_stack([path_ne, path_h])  # north, east, height
    gap = np.maximum(lo[:, None, :] - p[None], 0.0) + np.maximum(p[None] - hi[:, None, :], 0.0)
    return np.linalg.norm(gap, axis=-1).min(axis=1)


def _densify(points, step_m):
    """Resample a polyline (P, D) so that consecutive points are at most ``step_m`` apart."""
    out = [points[:1]]
    for a, b in zip(points[:-1], points[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step_m)))
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.vstack(out)


def build_city_along(north, east, down, spec, ground, clutter, seed=0):
    """Generate a city along a trajectory.

    Parameters
    ----------
    north, east, down : array, shape (N,)
        The flight path, NED, m (ground at ``down = 0``).
    spec : vgraph.datasets.scenario.CitySpec
    ground : vgraph.datasets.scenario.GroundSpec
    clutter : vgraph.datasets.scenario.ClutterSpec
    seed : int

    Returns
    -------
    City
    """
    rng = np.random.default_rng(seed)
    path = np.column_stack([north, east, -np.asarray(down, dtype=float)])
    path = _densify(path, 10.0)
    track = path[:, :2]
    # Extend the ground track straight ahead so the camera has buildings to look at at the end.
    heading = track[-1] - track[max(0, len(track) - 20)]
    heading = heading / max(np.linalg.norm(heading), 1e-9)
    ahead = track[-1] + np.linspace(0.0, spec.ahead_m, 30)[1:, None] * heading
    track_ext = np.vstack([track, ahead])

    # Lots on a north/east grid covering the corridor around the extended track.
    lo = track_ext.min(axis=0) - spec.corridor_half_width_m
    hi = track_ext.max(axis=0) + spec.corridor_half_width_m
    gn = np.arange(lo[0], hi[0], spec.lot_m)
    ge = np.arange(lo[1], hi[1], spec.lot_m)
    LN, LE = np.meshgrid(gn, ge, indexing="ij")
    lots = np.column_stack([LN.ravel(), LE.ravel()])
    centre = lots + 0.5 * spec.lot_m
    near = _distance_to_polyline(centre, track_ext) <= spec.corridor_half_width_m
    lots = lots[near & (rng.random(len(lots)) < spec.fill)]
    size = rng.uniform(*spec.footprint_m, size=(len(lots), 2))
    size = np.minimum(size, 0.9 * spec.lot_m)
    offset = rng.uniform(0.0, 1.0, size=(len(lots), 2)) * (spec.lot_m - size)
    height = rng.uniform(*spec.height_m, size=len(lots))
    n0, e0 = lots[:, 0] + offset[:, 0], lots[:, 1] + offset[:, 1]
    boxes = np.column_stack([n0, e0, n0 + size[:, 0], e0 + size[:, 1], height])
    if len(boxes):
        boxes = boxes[_box_path_clearance(boxes, path[:, :2], path[:, 2]) > spec.clearance_m]

    pts, faces = [np.zeros((0, 3))], [np.zeros(0, dtype=int)]
    for b, box in enumerate(boxes):
        p, f = face_points(box, spec.face_grid_m)
        pts.append(p)
        faces.append(f + FACES_PER_BOX * b)

    # Ground: uniform over the flight area grown by the margin, off the building footprints.
    glo = track_ext.min(axis=0) - ground.margin_m
    ghi = track_ext.max(axis=0) + ground.margin_m
    area_km2 = np.prod(ghi - glo) / 1e6
    g = rng.uniform(glo, ghi, size=(int(round(ground.density_per_km2 * area_km2)), 2))
    inside = np.zeros(len(g), dtype=bool)
    for box in boxes:
        inside |= ((g[:, 0] >= box[0]) & (g[:, 0] <= box[2])
                   & (g[:, 1] >= box[1]) & (g[:, 1] <= box[3]))
    g = g[~inside]
    pts.append(np.column_stack([g, np.zeros(len(g))]))
    faces.append(np.full(len(g), -1))

    # Clutter: far points in all directions around the middle of the path, above the horizon,
    # uniform in solid angle between the elevation limits.
    mid = 0.5 * (track.min(axis=0) + track.max(axis=0))
    az = rng.uniform(0.0, 2 * np.pi, clutter.count)
    s0, s1 = np.sin(np.deg2rad(np.clip(clutter.elevation_deg, 0.0, 90.0)))
    el = np.arcsin(rng.uniform(s0, s1, clutter.count))
    rng_m = rng.uniform(*clutter.distance_m, size=clutter.count)
    c = np.column_stack([mid[0] + rng_m * np.cos(el) * np.cos(az),
                         mid[1] + rng_m * np.cos(el) * np.sin(az), -rng_m * np.sin(el)])
    pts.append(c)
    faces.append(np.full(len(c), -1))
    return City(boxes=np.asarray(boxes, dtype=float).reshape(-1, 5), points=np.vstack(pts),
                point_face=np.concatenate(faces).astype(int))


def build_city(scenario, truth):
    """The scenario's city along its flown trajectory.

    Parameters
    ----------
    scenario : vgraph.datasets.scenario.Scenario
    truth : table
        From :func:`vgraph.datasets.flight.simulate_flight`; uses ``north_m, east_m, down_m``.

    Returns
    -------
    City
    """
    env = scenario.environment
    return build_city_along(truth["north_m"], truth["east_m"], truth["down_m"], env.city,
                            env.ground, env.clutter, seed=env.seed)
