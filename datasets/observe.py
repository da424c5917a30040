"""What the camera sees: visible feature points with occlusion, tracks with ids, pixel noise.

A point is observed in a frame only if it is in front of the camera, projects inside the image,
lies on a face whose outward normal points toward the camera (ground points: the camera is above
the ground) and no building box cuts the segment from the camera to it. The camera sits at the
centre of gravity (as in the paper), mounted with ``camera.R_body_camera``.
"""
import numpy as np

from vgraph.datasets.city import box_bounds, box_corners, is_ground_point
from vgraph.datasets.flightlog import TRUTH_EULER_COLUMNS, TRUTH_POSITION_COLUMNS
from vgraph.factors.frames import rotation_ned_from_body

#: Kinds of pixel noise: ``uniform`` (half-width given) or ``gaussian`` (standard deviation).
NOISE_KINDS = ("uniform", "gaussian")

# A point on a face touches its own box at the segment's end; stopping the segment this far
# short of the point (a fraction of its length) leaves that contact out.
_SEGMENT_END = 1.0 - 1e-7


def truth_poses(truth, rows=None):
    """Camera (= centre of gravity) position and attitude at truth rows.

    Parameters
    ----------
    truth : table
        With :data:`~vgraph.datasets.flightlog.TRUTH_POSITION_COLUMNS` (NED, m) and
        :data:`~vgraph.datasets.flightlog.TRUTH_EULER_COLUMNS` (Euler 3-2-1, rad).
    rows : array, shape (N,), int, optional
        Rows to take; default all.

    Returns
    -------
    position : array, shape (N, 3)
        NED, m.
    R_ned_body : array, shape (N, 3, 3)
        ``v_ned = R_ned_body @ v_body``.
    """
    cols = {c: np.asarray(truth[c], dtype=float)
            for c in TRUTH_POSITION_COLUMNS + TRUTH_EULER_COLUMNS}
    if rows is not None:
        cols = {c: v[rows] for c, v in cols.items()}
    R = rotation_ned_from_body(*(cols[c] for c in TRUTH_EULER_COLUMNS))
    return np.column_stack([cols[c] for c in TRUTH_POSITION_COLUMNS]), R


def points_in_camera(points_ned, position_ned, R_ned_body, R_body_camera):
    """Points in OpenCV camera axes, m.

    Parameters
    ----------
    points_ned : array, shape (K, 3)
    position_ned : array, shape (3,)
        Camera (= centre of gravity) position, NED, m.
    R_ned_body : array, shape (3, 3)
        ``v_ned = R_ned_body @ v_body``.
    R_body_camera : array, shape (3, 3)
        Columns: OpenCV camera axes in body axes.

    Returns
    -------
    p_camera : array, shape (K, 3)
    """
    R_ned_camera = np.asarray(R_ned_body) @ np.asarray(R_body_camera)
    return (np.asarray(points_ned) - np.asarray(position_ned)) @ R_ned_camera


def _slab_hits(origin, d, lo, hi):
    """Slab test of segments ``origin + s d``, ``0 <= s < 1``, against boxes, pairwise.

    ``d``, ``lo`` and ``hi`` broadcast against each other (last axis 3); returns a bool array of
    the broadcast shape without the last axis.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (lo - origin) * inv
        t2 = (hi - origin) * inv
        # fmin/fmax drop the NaN of a segment lying in a slab's boundary plane.
        t_enter = np.nanmax(np.fmin(t1, t2), axis=-1)
        t_exit = np.nanmin(np.fmax(t1, t2), axis=-1)
    return (t_enter <= t_exit) & (t_exit > 0.0) & (t_enter < _SEGMENT_END)


def segments_blocked(origin, targets, boxes, target_box=None):
    """Whether the segment from ``origin`` to each target passes through any box.

    Exact slab test of every (segment, box) pair, vectorised.

    Parameters
    ----------
    origin : array, shape (3,)
        Camera position, NED, m.
    targets : array, shape (N, 3)
        Segment ends, NED, m.
    boxes : array, shape (M, 5)
        ``[north_min, east_min, north_max, east_max, height]``, standing on ``down = 0``.
    target_box : array, shape (N,), int, optional
        Box each target lies on (-1 for none); that pair is not tested.

    Returns
    -------
    blocked : array, shape (N,), bool
    """
    targets = np.asarray(targets, dtype=float).reshape(-1, 3)
    origin = np.asarray(origin, dtype=float)
    lo, hi = box_bounds(boxes)
    if len(targets) == 0 or len(lo) == 0:
        return np.zeros(len(targets), dtype=bool)
    hit = _slab_hits(origin, (targets - origin)[:, None, :], lo[None], hi[None])
    if target_box is not None:
        hit &= np.asarray(target_box)[:, None] != np.arange(len(lo))[None]
    return hit.any(axis=1)


def _blocked_in_view(origin, R_ned_camera, targets, xn, yn, z, boxes, target_box):
    """:func:`segments_blocked` for points seen by a camera, testing only the (point, box)
    pairs where the box's image footprint covers the point and the box is nearer than it.

    ``xn, yn, z`` are the targets' normalised OpenCV coordinates and depths, shape (N,);
    ``target_box`` the box each lies on (-1 for none).
    """
    lo, hi = box_bounds(boxes)
    c = (box_corners(lo, hi) - origin) @ R_ned_camera                 # (M, 8, 3)
    cz = c[..., 2]
    zmin = cz.min(axis=1)
    front = zmin > 1e-3
    with np.errstate(divide="ignore", invalid="ignore"):
        cx, cy = c[..., 0] / cz, c[..., 1] / cz
    # A box wholly in front projects inside the hull of its corners; a box partly behind the
    # camera could cover any pixel, so it gets an unbounded footprint.
    x0 = np.where(front, cx.min(axis=1), -np.inf)
    x1 = np.where(front, cx.max(axis=1), np.inf)
    y0 = np.where(front, cy.min(axis=1), -np.inf)
    y1 = np.where(front, cy.max(axis=1), np.inf)
    sel = np.flatnonzero(cz.max(axis=1) > 0.0)  # boxes wholly behind hide nothing
    blocked = np.zeros(len(targets), dtype=bool)
    if len(sel) == 0:
        return blocked
    eps = 1e-9
    x0, x1, y0, y1, zmin = x0[sel] - eps, x1[sel] + eps, y0[sel] - eps, y1[sel] + eps, zmin[sel]
    step = max(1, 2_000_000 // len(sel))  # bounds the memory of the pair masks
    for s in range(0, len(targets), step):
        sl = slice(s, s + step)
        cover = ((xn[sl, None] >= x0) & (xn[sl, None] <= x1)
                 & (yn[sl, None] >= y0) & (yn[sl, None] <= y1)
                 & (z[sl, None] > zmin) & (target_box[sl, None] != sel[None]))
        i, j = np.nonzero(cover)
        if len(i) == 0:
            continue
        i = i + s
        hit = _slab_hits(origin, targets[i] - origin, lo[sel[j]], hi[sel[j]])
        blocked[i[hit]] = True
    return blocked


def visible_points(city, position_ned, R_ned_body, camera):
    """Indices and pixels of the city's points that the camera sees in one frame.

    Parameters
    ----------
    city : vgraph.datasets.city.City
    position_ned : array, shape (3,)
        Camera position, NED, m.
    R_ned_body : array, shape (3, 3)
        Body-to-NED rotation.
    camera : vgraph.datasets.camera.CameraModel

    Returns
    -------
    index : array, shape (N,), int
        Indices into ``city.points``, increasing.
    pixels : array, shape (N, 2)
        Noise-free (distorted) pixels ``(x_px, y_px)``.
    """
    position_ned = np.asarray(position_ned, dtype=float)
    R_ned_camera = np.asarray(R_ned_body) @ camera.R_body_camera
    pc = points_in_camera(city.points, position_ned, R_ned_body, camera.R_body_camera)
    z = pc[:, 2]
    front = z > 1e-6
    idx = np.flatnonzero(front)
    zi = z[idx]
    xn, yn = pc[idx, 0] / zi, pc[idx, 1] / zi
    if camera.is_fisheye:
        # A fisheye images far beyond its focal length's pinhole box: bound the ray's angle
        # instead, by the image border's, 2 deg wider; then the exact test.
        ok = np.arctan(np.hypot(xn, yn)) <= camera.image_ray_angle_rad() + np.deg2rad(2.0)
    else:
        # Undistorted bounds first (cheap), with a margin of half the image each side for a
        # lens (so a lens may pull in points from up to twice the ideal field); then the
        # exact test.
        pad = 0.5 if camera.has_distortion else 0.0
        u, v = camera.fx * xn + camera.cx, camera.fy * yn + camera.cy
        w, h = camera.width, camera.height
        ok = ((u >= -0.5 - pad * w) & (u <= w - 0.5 + pad * w)
              & (v >= -0.5 - pad * h) & (v <= h - 0.5 + pad * h))
    idx = idx[ok]
    face = city.point_face[idx]
    # Facing test: the face's outward normal must point toward the camera. Ground points face up.
    normals = np.zeros((len(idx), 3))
    normals[:, 2] = -1.0
    on_face = face >= 0
    if on_face.any():
        normals[on_face] = city.face_normals[face[on_face]]
    facing = np.einsum("ij,ij->i", position_ned - city.points[idx], normals) > 0.0
    on_ground = is_ground_point(city.points[idx], face)
    facing |= (face < 0) & ~on_ground  # clutter has no surface: it faces every way
    idx = idx[facing]
    pixels = camera.project(pc[idx])
    inside = camera.in_image(pixels)
    idx, pixels = idx[inside], pixels[inside]
    if len(idx) and len(city.boxes):
        zi = pc[idx, 2]
        blocked = _blocked_in_view(position_ned, R_ned_camera, city.points[idx],
                                   pc[idx, 0] / zi, pc[idx, 1] / zi, zi, city.boxes,
                                   city.point_box[idx])
        idx, pixels = idx[~blocked], pixels[~blocked]
    return idx, pixels


def observe_flight(city, truth, camera, progress=False):
    """Noise-free observations of the city from every truth frame.

    Parameters
    ----------
    city : vgraph.datasets.city.City
    truth : table
        ``t_s, phi_rad, theta_rad, psi_rad, north_m, east_m, down_m`` per frame.
    camera : vgraph.datasets.camera.CameraModel
    progress : bool
        Show a progress bar on stderr.

    Returns
    -------
    obs : table
        ``frame`` (int), ``t_s``, ``point`` (int, index into ``city.points``), ``x_px``, ``y_px``;
        sorted by frame, then point.
    """
    t = np.asarray(truth["t_s"], dtype=float)
    pos, R = truth_poses(truth)
    frames = range(len(t))
    if progress:
        from tqdm import tqdm
        frames = tqdm(frames, desc="camera", unit="frame")
    parts = []
    for k in frames:
        idx, px = visible_points(city, pos[k], R[k], camera)
        parts.append((np.full(len(idx), k), idx, px))
    frame = np.concatenate([p[0] for p in parts]).astype(int)
    point = np.concatenate([p[1] for p in parts]).astype(int)
    px = np.vstack([p[2] for p in parts]) if parts else np.zeros((0, 2))
    return {"frame": frame, "t_s": t[frame], "point": point, "x_px": px[:, 0], "y_px": px[:, 1]}


def assign_track_ids(frame, point):
    """Track ids: a point keeps its id while seen in consecutive frames; a reappearance gets a
    new id. Ids are never reused.

    Parameters
    ----------
    frame, point : array, shape (N,), int
        Observations sorted by frame (each point at most once per frame).

    Returns
    -------
    track_id : array, shape (N,), int
        Numbered from 0 in order of first appearance.
    """
    frame = np.asarray(frame, dtype=int)
    point = np.asarray(point, dtype=int)
    track_id = np.empty(len(frame), dtype=int)
    if len(frame) == 0:
        return track_id
    current = np.full(point.max() + 1, -1)  # id of each point's running track, -1 if none
    last_seen = np.full(point.max() + 1, -2)
    next_id = 0
    bounds = np.flatnonzero(np.diff(frame)) + 1
    for s, e in zip(np.r_[0, bounds], np.r_[bounds, len(frame)]):
        k, pts = frame[s], point[s:e]
        fresh = last_seen[pts] != k - 1
        current[pts[fresh]] = next_id + np.arange(fresh.sum())
        next_id += int(fresh.sum())
        track_id[s:e] = current[pts]
        last_seen[pts] = k
    return track_id


def check_noise_kind(kind):
    """ValueError unless ``kind`` is one of :data:`NOISE_KINDS`."""
    if kind not in NOISE_KINDS:
        raise ValueError(f"noise must be {' or '.join(map(repr, NOISE_KINDS))}, got {kind!r}")


def check_pixel_noise(noise_px, kind, python_number=False):
    """ValueError unless ``noise_px`` is a finite number >= 0 and ``kind`` a noise kind.

    ``python_number`` also rejects anything but a Python int or float (before numpy sees it).
    """
    if (isinstance(noise_px, bool) or (python_number and not isinstance(noise_px, (int, float)))
            or not np.isfinite(noise_px) or noise_px < 0):
        raise ValueError(f"noise_px must be a finite number >= 0, got {noise_px!r}")
    check_noise_kind(kind)


def add_pixel_noise(x_px, y_px, noise_px, kind="uniform", seed=0):
    """Pixel noise on every observation, independently per axis.

    Parameters
    ----------
    x_px, y_px : array, shape (N,)
    noise_px : float
        ``uniform``: half-width of the uniform distribution (the paper's "up to 0.5 pixel");
        ``gaussian``: standard deviation. Pixels.
    kind : {"uniform", "gaussian"}
    seed : int

    Returns
    -------
    x_px, y_px : array, shape (N,)
    """
    check_pixel_noise(noise_px, kind)
    x = np.asarray(x_px, dtype=float)
    y = np.asarray(y_px, dtype=float)
    if noise_px == 0:
        return x.copy(), y.copy()
    rng = np.random.default_rng(seed)
    if kind == "uniform":
        nx, ny = rng.uniform(-noise_px, noise_px, size=(2, len(x)))
    else:
        nx, ny = rng.normal(0.0, noise_px, size=(2, len(x)))
    return x + nx, y + ny
