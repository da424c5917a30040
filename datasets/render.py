"""Render a simulated city to camera images by ray casting on the CPU.

The world is the one of :mod:`vgraph.datasets.city`: flat ground at ``down = 0`` (NED),
axis-aligned box buildings standing on it, and sky beyond. Every pixel's ray is computed once per
camera from the camera model (intrinsics, lens: OpenCV's radial-tangential distortion or an
equidistant fisheye, :meth:`CameraModel.normalise`; mount ``R_body_camera``), so the images
show the world exactly as :meth:`CameraModel.project` maps it: a world point seen at pixel
``(x, y)`` projects to ``(x, y)``.

Per frame, rays are rotated into NED and intersected with the ground plane and the boxes (slab
test); the nearest hit wins, so occlusion is exact. Boxes are culled per 16 x 16-pixel tile: a box
is tested only on tiles whose ray cone meets its projected bounding rectangle, and not at all on
tiles already covered by nearer geometry (boxes are visited near to far).

Surfaces are shaded by :mod:`vgraph.datasets.shading`: procedural texture fixed to the world and
filtered over each pixel's footprint, light per face, sky, and distance haze.

The city's background clutter (:func:`clutter_points`) is drawn as small dark blobs, centred to
sub-pixel accuracy and hidden by nearer geometry, so that frames looking at the sky still hold
something to track, as the simulated exact tracks do. Clutter is not hazed: it stands for far
objects made to be seen.

Besides images, the renderer answers what a pixel or any ray sees (:meth:`CityRenderer.cast`,
:meth:`CityRenderer.cast_rays`) and which clutter points a frame shows
(:meth:`CityRenderer.visible_clutter`), so tools comparing tracks with the world use its world.

Images are grey (``uint8``, shape ``(H, W)``) by default; ``color=True`` gives RGB
(shape ``(H, W, 3)``) with one tint per surface kind. Files are written as PNG.
"""
from pathlib import Path

import cv2
import numpy as np

from vgraph.datasets.city import GROUND, SKY, box_bounds, box_corners
from vgraph.datasets.flightlog import (FRAMES_DIR, FRAMES_FILE, TRUTH_EULER_COLUMNS,
                                       TRUTH_POSITION_COLUMNS, frame_file, write_frames)
from vgraph.datasets.observe import truth_poses
from vgraph.datasets.shading import shade_rays

_TILE_PX = 16
_CLUTTER_GREY = 0.2
#: Corner pairs of the 12 box edges, corners numbered as in :func:`vgraph.datasets.city.box_corners`
#: (bit 2: north, bit 1: east, bit 0: down).
_EDGES = np.array([[i, i | bit] for i in range(8) for bit in (1, 2, 4) if not i & bit])
#: Clutter nearer than this along the optical axis is not drawn, m.
_CLUTTER_MIN_DEPTH_M = 1.0


def clutter_points(city):
    """The clutter the renderer draws: points on no face more than 1 m above the ground.

    Parameters
    ----------
    city : object with ``points`` (K, 3) and optionally ``point_face`` (K,), or None

    Returns
    -------
    points : array, shape (C, 3)
        NED, m; empty for ``None`` or a city without ``points``.
    """
    if city is None or getattr(city, "points", None) is None:
        return np.zeros((0, 3))
    pts = np.asarray(city.points, dtype=float).reshape(-1, 3)
    face = np.asarray(getattr(city, "point_face", np.full(len(pts), -1))).ravel()
    if len(face) != len(pts):
        raise ValueError(f"city.point_face has {len(face)} entries for {len(pts)} points")
    return pts[(face == -1) & (pts[:, 2] < -1.0)]


# ---------------------------------------------------------------------------------------------
# Renderer


class CityRenderer:
    """Ray-casting renderer of one city through one camera.

    Parameters
    ----------
    camera : CameraModel
    city : object with ``boxes``, array (M, 5)
        ``[north_min_m, east_min_m, north_max_m, east_max_m, height_m]`` per building (NED ground
        at ``down = 0``). ``None`` or an empty array for bare ground.
    supersample : int
        Rays per pixel along each axis (1: one ray through each pixel centre; 2: 4 rays averaged).
    blur_sigma_px : float
        Gaussian blur of the final image (optics), px; 0 for none.
    haze_m : float or None
        Distance at which surfaces are blended 63 % towards the horizon sky, m; None for none.
    color : bool
        RGB output instead of grey.
    clutter : bool
        Draw the city's :func:`clutter_points` as blobs; ignored for a city without ``points``.
    clutter_radius_m : float
        World size of a clutter blob (Gaussian sigma), m; never drawn below 0.8 px.
    antialias : bool
        Box-filter the texture over each pixel's footprint (False: point-sample it, which
        aliases; for comparison only).
    """

    def __init__(self, camera, city, supersample=1, blur_sigma_px=0.5, haze_m=6000.0,
                 color=False, clutter=True, clutter_radius_m=15.0, antialias=True):
        if int(supersample) < 1:
            raise ValueError(f"supersample must be a positive integer, got {supersample!r}")
        boxes = np.zeros((0, 5)) if city is None else np.asarray(city.boxes, dtype=float)
        boxes = boxes.reshape(-1, 5) if boxes.size else np.zeros((0, 5))
        if not np.all(np.isfinite(boxes)):
            raise ValueError("city.boxes contains non-finite values")
        bad = (boxes[:, 2] <= boxes[:, 0]) | (boxes[:, 3] <= boxes[:, 1]) | (boxes[:, 4] <= 0)
        if np.any(bad):
            raise ValueError(f"city.boxes rows {np.flatnonzero(bad)[:5].tolist()} are empty "
                             "(need north_min < north_max, east_min < east_max, height > 0)")
        self.camera = camera
        self.supersample = int(supersample)
        self.blur_sigma_px = float(blur_sigma_px)
        self.haze_m = haze_m
        self.color = bool(color)
        self.antialias = bool(antialias)
        self.clutter_radius_m = float(clutter_radius_m)
        self._clutter = clutter_points(city) if clutter else np.zeros((0, 3))
        self._bmin, self._bmax = box_bounds(boxes)       # (M, 3) NED; roofs at down = -height
        self._corners = box_corners(self._bmin, self._bmax)
        self._setup_rays()

    def _setup_rays(self):
        """Undistorted ray of every (sub)pixel, grouped into tiles."""
        cam, s = self.camera, self.supersample
        H, W = cam.height * s, cam.width * s
        self._shape = (H, W)
        nty, ntx = -(-H // _TILE_PX), -(-W // _TILE_PX)
        Hp, Wp = nty * _TILE_PX, ntx * _TILE_PX
        # Sub-pixel centres in original pixel units (pixel centre at integer coordinates).
        xs = (np.arange(Wp) + 0.5) / s - 0.5
        ys = (np.arange(Hp) + 0.5) / s - 0.5
        # Padding (cropped later) repeats the last column/row: far outside the image the lens
        # model need not be invertible.
        xs, ys = np.minimum(xs, xs[W - 1]), np.minimum(ys, ys[H - 1])
        X, Y = np.meshgrid(xs, ys)
        xn, yn = cam.normalise(np.column_stack([X.ravel(), Y.ravel()]))
        if not (np.all(np.isfinite(xn)) and np.all(np.isfinite(yn))):
            # A fisheye's rays beyond 90 deg have no z = 1 form, which the casting needs.
            raise ValueError(f"the camera ({cam.lens}) has pixels whose rays lie 90 deg or "
                             "more from the optical axis; the renderer needs every ray in "
                             "front of the camera (narrow the field of view)")
        # Tile-major layout: (tiles, pixels per tile).
        def tiles(a):
            return (a.reshape(nty, _TILE_PX, ntx, _TILE_PX).transpose(0, 2, 1, 3)
                    .reshape(nty * ntx, _TILE_PX * _TILE_PX))
        xn, yn = tiles(xn.reshape(Hp, Wp)), tiles(yn.reshape(Hp, Wp))
        self._rays = np.stack([xn, yn, np.ones_like(xn)], axis=-1)        # (T, P, 3), z = 1
        self._tile_lo = np.column_stack([xn.min(axis=1), yn.min(axis=1)])  # (T, 2)
        self._tile_hi = np.column_stack([xn.max(axis=1), yn.max(axis=1)])
        self._tiles_shape = (nty, ntx, Hp, Wp)
        # Footprint uses the local pixel scale: ray spacing per (sub)pixel, in normalised units.
        self._pixel_angle = 1.0 / (s * np.sqrt(cam.fx * cam.fy))

    def render(self, position_ned, R_ned_body):
        """One image.

        Parameters
        ----------
        position_ned : array, shape (3,)
            Camera (CG) position, NED, m.
        R_ned_body : array, shape (3, 3)
            Body-to-NED rotation (:func:`vgraph.factors.frames.rotation_ned_from_body`).

        Returns
        -------
        image : array, uint8, shape (H, W) or (H, W, 3) RGB
        """
        o, d, t_best, kind, axis = self._cast(position_ned, R_ned_body)
        grey, rgb_tint = shade_rays(o, d, t_best, kind, axis, self._pixel_angle, self.haze_m,
                                    self.antialias, self.color)
        img = self._untile(grey, 1)[..., 0]
        if rgb_tint is not None:
            img = self._untile(grey[:, None] * rgb_tint, 3)
        if self.supersample > 1:
            img = cv2.resize(img, (self.camera.width, self.camera.height),
                             interpolation=cv2.INTER_AREA)
        if len(self._clutter):
            depth = self._untile(t_best.ravel(), 1)[..., 0]
            _, px, z = self.visible_clutter(o, R_ned_body, depth)
            self._draw_clutter(img, px, z)
        if self.blur_sigma_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), self.blur_sigma_px)
        return np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)

    def pixel_cells(self, pixels):
        """Row and column of the (sub)pixel of :meth:`cast`'s grid holding each image position.

        Parameters
        ----------
        pixels : array, shape (N, 2)
            ``(x_px, y_px)``, OpenCV pixels.

        Returns
        -------
        iy, ix : array, shape (N,), int
            Indices into arrays of shape ``(H * s, W * s)`` (``s`` = supersample), clipped to it.
        """
        px = np.asarray(pixels, dtype=float).reshape(-1, 2)
        s, (H, W) = self.supersample, self._shape
        return (np.clip(np.round((px[:, 1] + 0.5) * s - 0.5).astype(int), 0, H - 1),
                np.clip(np.round((px[:, 0] + 0.5) * s - 0.5).astype(int), 0, W - 1))

    def visible_clutter(self, position_ned, R_ned_body, depth):
        """The clutter points a frame shows: in front, inside the image, not hidden.

        Parameters
        ----------
        position_ned : array, shape (3,)
            Camera position, NED, m.
        R_ned_body : array, shape (3, 3)
            Body-to-NED rotation.
        depth : array, shape (H * s, W * s)
            The frame's depth per (sub)pixel, as from :meth:`cast`; a point is hidden where the
            surface at its (sub)pixel is nearer.

        Returns
        -------
        points : array, shape (C, 3)
            NED, m.
        pixels : array, shape (C, 2)
            Where they project, OpenCV pixels.
        z : array, shape (C,)
            Their depth along the optical axis, m.
        """
        cam = self.camera
        o = np.asarray(position_ned, dtype=float).reshape(-1)
        R_ned_cam = (np.asarray(R_ned_body, dtype=float)
                     @ np.asarray(cam.R_body_camera, dtype=float))
        p = (self._clutter - o) @ R_ned_cam
        front = p[:, 2] > _CLUTTER_MIN_DEPTH_M
        pts, p = self._clutter[front], p[front]
        if not len(p):
            return pts, np.zeros((0, 2)), np.zeros(0)
        px = cam.project(p)
        ok = cam.in_image(px)
        pts, px, z = pts[ok], px[ok], p[ok, 2]
        iy, ix = self.pixel_cells(px)
        seen = depth[iy, ix] > z
        return pts[seen], px[seen], z[seen]

    def _draw_clutter(self, img, px, z):
        """Blend a dark Gaussian blob onto ``img`` (float, in place) at each visible clutter point
        (pixels ``px`` (C, 2), depths ``z`` (C,) from :meth:`visible_clutter`)."""
        cam = self.camera
        sigma = np.maximum(np.sqrt(cam.fx * cam.fy) * self.clutter_radius_m / z, 0.8)
        H, W = img.shape[:2]
        for (x, y), sg in zip(px, sigma):
            r = int(np.ceil(3 * sg))
            x0, x1 = max(int(np.floor(x)) - r, 0), min(int(np.floor(x)) + r + 2, W)
            y0, y1 = max(int(np.floor(y)) - r, 0), min(int(np.floor(y)) + r + 2, H)
            gx = np.exp(-0.5 * ((np.arange(x0, x1) - x) / sg) ** 2)
            gy = np.exp(-0.5 * ((np.arange(y0, y1) - y) / sg) ** 2)
            a = (0.85 * np.outer(gy, gx)).astype(np.float32)
            if img.ndim == 3:
                a = a[..., None]
            img[y0:y1, x0:x1] = img[y0:y1, x0:x1] * (1 - a) + _CLUTTER_GREY * a

    def cast(self, position_ned, R_ned_body):
        """What every (sub)pixel sees, without shading.

        Parameters
        ----------
        position_ned : array, shape (3,)
            Camera position, NED, m.
        R_ned_body : array, shape (3, 3)
            Body-to-NED rotation.

        Returns
        -------
        kind : array, int, shape (H * s, W * s)
            :data:`SKY`, :data:`GROUND`, or ``m >= 0``: box ``m`` of ``city.boxes``
            (``s`` = supersample).
        depth : array, shape (H * s, W * s)
            Depth of the hit along the optical axis (OpenCV camera z), m; inf for sky.
        """
        _, _, t_best, kind, _ = self._cast(position_ned, R_ned_body)
        return (self._untile(kind.ravel(), 1)[..., 0],
                self._untile(t_best.ravel().astype(float), 1)[..., 0])

    def cast_rays(self, position_ned, rays_ned):
        """Nearest hit of any rays with the ground and the boxes, in double precision.

        :meth:`cast` works in single precision on the pixel grid; this casts given rays (e.g.
        through a track's sub-pixel position) into the same world exactly.

        Parameters
        ----------
        position_ned : array, shape (3,)
            Ray origin, NED, m.
        rays_ned : array, shape (N, 3)
            Ray directions, NED, scaled to unit optical-axis component (so ``t`` is a depth).

        Returns
        -------
        t : array, shape (N,)
            Depth of the hit along the optical axis, m; inf for sky.
        kind : array, shape (N,), int
            Box index, :data:`GROUND` or :data:`SKY`.
        """
        o = np.asarray(position_ned, dtype=float).reshape(-1)
        d = np.asarray(rays_ned, dtype=float).reshape(-1, 3)
        t = np.full(len(d), np.inf)
        kind = np.full(len(d), SKY, dtype=int)
        if o[2] < 0:
            g = d[:, 2] > 0
            t[g] = -o[2] / d[g, 2]
            kind[g] = GROUND
        bmin, bmax = self._bmin, self._bmax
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

    def _cast(self, position_ned, R_ned_body):
        """Ray origin, NED rays (T, P, 3), and per ray: parameter t, kind and hit axis."""
        o = np.asarray(position_ned, dtype=float).reshape(-1)
        R = np.asarray(R_ned_body, dtype=float)
        if (o.shape != (3,) or not np.all(np.isfinite(o)) or R.shape != (3, 3)
                or not np.all(np.isfinite(R))):
            raise ValueError("position_ned must be 3 finite numbers and R_ned_body a finite 3x3")
        R_ned_cam = R @ np.asarray(self.camera.R_body_camera, dtype=float)
        d = (self._rays @ R_ned_cam.T).astype(np.float32)            # (T, P, 3) NED
        T, P, _ = d.shape
        # Rays have unit optical-axis component, so t is the depth along the optical axis.
        t_best = np.full((T, P), np.inf, dtype=np.float32)
        kind = np.full((T, P), SKY, dtype=np.int32)    # or GROUND, or a box index >= 0
        axis = np.zeros((T, P), dtype=np.int8)

        # Ground plane down = 0, seen from above.
        if o[2] < 0:
            with np.errstate(divide="ignore", invalid="ignore"):
                tg = np.float32(-o[2]) / d[..., 2]
            hit = d[..., 2] > 0
            t_best[hit] = tg[hit]
            kind[hit] = GROUND
            axis[hit] = 2
        self._cast_boxes(o, R_ned_cam, d, t_best, kind, axis)
        return o, d, t_best, kind, axis

    def _cast_boxes(self, o, R_ned_cam, d, t_best, kind, axis):
        """Nearest box hit per ray, updating ``t_best``, ``kind`` and ``axis`` in place."""
        if len(self._bmin) == 0:
            return
        # Distance from the camera to each box's nearest point bounds the depth of any of its
        # visible points from below (rays have unit optical-axis component, so depth = t, and
        # the distance along the ray is t |ray| <= t max|ray|).
        closest = np.clip(o, self._bmin, self._bmax)
        dist = np.linalg.norm(closest - o, axis=1)
        ray_norm_max = float(np.sqrt(1.0 + np.max(np.sum(self._rays[..., :2] ** 2, axis=-1))))
        t_lower = np.maximum(dist / ray_norm_max, 1e-3)
        lo, hi = self._screen_bounds(o, R_ned_cam, t_lower)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.float32(1.0) / d                                     # (T, P, 3)
        tile_tmax = t_best.max(axis=1)
        for m in np.argsort(dist):
            if not np.all(np.isfinite(lo[m])):
                continue                          # no part of the box can be in view
            cand = np.all((self._tile_hi >= lo[m]) & (self._tile_lo <= hi[m]), axis=1)
            cand &= tile_tmax > t_lower[m]        # skip tiles already covered by nearer hits
            idx = np.flatnonzero(cand)
            if idx.size == 0:
                continue
            self._slab(m, o, inv[idx], idx, t_best, kind, axis)
            tile_tmax[idx] = t_best[idx].max(axis=1)

    def _screen_bounds(self, o, R_ned_cam, z_min):
        """Normalised-image bounding rectangle of the part of each box at depth >= ``z_min``.

        That part is convex with vertices at the box corners deeper than ``z_min`` and at the
        crossings of the box edges with the plane ``z = z_min``; nothing nearer than ``z_min``
        can be seen. Returns ``lo, hi`` of shape (M, 2), NaN for boxes with nothing in view.
        """
        c = (self._corners - o) @ R_ned_cam                              # (M, 8, 3) camera
        zc = z_min[:, None]
        a, b = c[:, _EDGES[:, 0]], c[:, _EDGES[:, 1]]                    # (M, 12, 3)
        za, zb = a[..., 2], b[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (zc - za) / (zb - za)
        cross = (za - zc) * (zb - zc) < 0
        pe = a + np.where(cross, s, np.nan)[..., None] * (b - a)
        pc = np.where((c[..., 2] >= zc)[..., None], c, np.nan)
        p = np.concatenate([pc, pe], axis=1)                             # (M, 20, 3)
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = p[..., :2] / p[..., 2:3]
        empty = np.all(np.isnan(xy[..., 0]), axis=1)
        xy[empty] = 0.0                      # keeps nanmin quiet; marked NaN below
        lo, hi = np.nanmin(xy, axis=1), np.nanmax(xy, axis=1)
        lo[empty], hi[empty] = np.nan, np.nan
        return lo, hi

    def _slab(self, m, o, inv, idx, t_best, kind, axis):
        """Slab test of box ``m`` against the rays of tiles ``idx``."""
        lo = (self._bmin[m] - o).astype(np.float32)
        hi = (self._bmax[m] - o).astype(np.float32)
        with np.errstate(invalid="ignore"):
            t1, t2 = lo * inv, hi * inv                                   # (k, P, 3)
        tnear = np.fmin(t1, t2)
        tfar = np.fmax(t1, t2)
        ax = np.argmax(tnear, axis=-1)
        t_in = np.take_along_axis(tnear, ax[..., None], axis=-1)[..., 0]
        t_out = np.min(tfar, axis=-1)
        sub_best = t_best[idx]
        # Camera outside the box (t_in > 0) and the box nearer than anything hit so far.
        hit = (t_in <= t_out) & (t_in > 0) & (t_in < sub_best)
        if not np.any(hit):
            return
        sub_best[hit] = t_in[hit]
        t_best[idx] = sub_best
        sub_kind = kind[idx]
        sub_kind[hit] = m
        kind[idx] = sub_kind
        sub_axis = axis[idx]
        sub_axis[hit] = ax[hit]
        axis[idx] = sub_axis

    def _untile(self, a, c):
        """Image layout (H * s, W * s, c) of a flat tile-major per-ray array."""
        nty, ntx, Hp, Wp = self._tiles_shape
        H, W = self._shape
        a = a.reshape(nty, ntx, _TILE_PX, _TILE_PX, c).transpose(0, 2, 1, 3, 4)
        return a.reshape(Hp, Wp, c)[:H, :W]


def render_frame(camera, city, position_ned, R_ned_body, **options):
    """Render one image of the city; see :class:`CityRenderer` for ``options``.

    Parameters
    ----------
    camera : CameraModel
    city : object with ``boxes``, array (M, 5), or None
    position_ned : array, shape (3,)
        Camera position, NED, m.
    R_ned_body : array, shape (3, 3)
        Body-to-NED rotation.

    Returns
    -------
    image : array, uint8, shape (H, W), or (H, W, 3) RGB with ``color=True``
    """
    return CityRenderer(camera, city, **options).render(position_ned, R_ned_body)


_POSE_COLUMNS = ("t_s",) + TRUTH_POSITION_COLUMNS + TRUTH_EULER_COLUMNS


def render_frames(camera, city, truth, out_dir, progress=False, **options):
    """Render one frame per row of ``truth`` into a log directory.

    Parameters
    ----------
    camera : CameraModel
    city : object with ``boxes``, or None
    truth : table
        Needs ``t_s, north_m, east_m, down_m, phi_rad, theta_rad, psi_rad`` (NED position, m;
        Euler 3-2-1 NED to body, rad).
    out_dir : path
        Log directory: images go to ``out_dir/frames/000000.png, ...`` and the index to
        ``out_dir/frames.csv``.
    progress : bool
        Progress bar on stderr.
    **options
        Passed to :class:`CityRenderer` (``supersample``, ``blur_sigma_px``, ``haze_m``,
        ``color``, ``clutter``, ``clutter_radius_m``).

    Returns
    -------
    frames : table
        ``frame`` (int), ``t_s`` (float), ``file`` (str, relative to ``out_dir``).
    """
    missing = [c for c in _POSE_COLUMNS if c not in truth]
    if missing:
        raise ValueError(f"truth lacks the pose columns {missing} needed to render frames")
    cols = {c: np.asarray(truth[c], dtype=float).ravel() for c in _POSE_COLUMNS}
    n = len(cols["t_s"])
    if any(len(v) != n for v in cols.values()):
        raise ValueError("truth pose columns differ in length")
    if not all(np.all(np.isfinite(v)) for v in cols.values()):
        raise ValueError("truth pose columns contain non-finite values")
    out_dir = Path(out_dir)
    (out_dir / FRAMES_DIR).mkdir(parents=True, exist_ok=True)
    renderer = CityRenderer(camera, city, **options)
    files = []
    rows = range(n)
    if progress:
        from tqdm import tqdm
        rows = tqdm(rows, desc="render", unit="frame")
    pos, R = truth_poses(cols)
    for k in rows:
        img = renderer.render(pos[k], R[k])
        rel = frame_file(k)
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
        if not cv2.imwrite(str(out_dir / rel), img):
            raise OSError(f"{out_dir / rel}: could not write image")
        files.append(rel)
    table = {"frame": np.arange(n, dtype=int), "t_s": cols["t_s"].copy(),
             "file": np.array(files, dtype=object)}
    write_frames(out_dir / FRAMES_FILE, table)
    return table
