"""Render a simulated city to camera images by ray casting on the CPU.

The world is the one of :mod:`vgraph.datasets.city`: flat ground at ``down = 0`` (NED), axis-aligned box
buildings standing on it, and sky beyond. Every pixel's ray is computed once per camera from the
camera model (intrinsics, OpenCV lens distortion via ``cv2.undistortPoints``, mount
``R_body_camera``), so the images show the world exactly as :meth:`CameraModel.project` maps it:
a world point seen at pixel ``(x, y)`` projects to ``(x, y)``.

Per frame, rays are rotated into NED and intersected with the ground plane and the boxes (slab
test); the nearest hit wins, so occlusion is exact. Boxes are culled per 16 x 16-pixel tile: a box
is tested only on tiles whose ray cone meets its projected bounding rectangle, and not at all on
tiles already covered by nearer geometry (boxes are visited near to far).

Texture is procedural and fixed to the world (computed from the hit point's world coordinates):
multi-scale random cells on the ground and roofs, wall panels and per-window glass brightness on
facades. Each pattern is box-filtered over the pixel's footprint on the surface, so the images do
not shimmer as the camera moves, and detail fades smoothly to its mean with distance. Distance
haze blends far surfaces towards the horizon sky.

The city's background clutter (``city.points`` off any building, ``point_face == -1``, above the
ground) is drawn as small dark blobs, centred to sub-pixel accuracy and hidden by nearer
geometry, so that frames looking at the sky still hold something to track, as the simulated exact
tracks do. Clutter is not hazed: it stands for far objects made to be seen.

Images are grey (``uint8``, shape ``(H, W)``) by default; ``color=True`` gives RGB
(shape ``(H, W, 3)``) with one tint per surface kind. Files are written as PNG.
"""
from pathlib import Path

import cv2
import numpy as np

# frames.csv is a log-format file: its reader and writer live in flightlog (re-exported here for
# callers that import them from this module).
from vgraph.datasets.flightlog import write_frames
from vgraph.factors import frames

_TILE_PX = 16
_SKY_ZENITH = 0.62          # grey levels in [0, 1]
_SKY_HORIZON = 0.86
_RGB_TINT = {               # multiplies the grey texture; sky has its own colours
    "ground": np.array([0.85, 0.95, 0.75]),
    "roof": np.array([0.95, 0.9, 0.85]),
    "facade": np.array([1.0, 0.93, 0.82]),
}
#: Light per face: index ``2 * axis + (ray component along axis > 0)``. A ray going north (+)
#: sees a south-facing wall. Ground and roofs (axis 2) are seen from above only.
_FACE_LIGHT = np.array([0.8, 1.0, 0.97, 0.88, 1.0, 1.0], dtype=np.float32)
_CLUTTER_GREY = 0.2
_SKY_RGB_ZENITH = np.array([0.35, 0.55, 0.9])
_SKY_RGB_HORIZON = np.array([0.78, 0.85, 0.95])

#: Corner pairs of the 12 box edges, corners numbered as in ``CityRenderer._box_corners``
#: (bit 2: north, bit 1: east, bit 0: down).
_EDGES = np.array([[i, i | bit] for i in range(8) for bit in (1, 2, 4) if not i & bit])


# ---------------------------------------------------------------------------------------------
# Procedural texture (all functions take and return float32 arrays of one shape)


def _hash01(i, j, seed):
    """Uniform value in [0, 1) for integer cell ``(i, j)`` (murmur3 finaliser)."""
    h = (i.astype(np.int64) * 73856093) ^ (j.astype(np.int64) * 19349663) ^ (seed * 83492791)
    h = (h & 0xFFFFFFFF).astype(np.uint32)
    h ^= h >> np.uint32(16)
    h *= np.uint32(0x85EBCA6B)
    h ^= h >> np.uint32(13)
    h *= np.uint32(0xC2B2AE35)
    h ^= h >> np.uint32(16)
    return h.astype(np.float32) * np.float32(1.0 / 4294967296.0)


def _neighbour_weight(a, W):
    """Box-filter coverage of the neighbouring cell along one axis.

    ``a`` is the coordinate in cell units, ``W < 1`` the filter width in cell units. Returns the
    neighbour's index offset (-1 or +1) and its weight in [0, 0.5].
    """
    f = a - np.floor(a)
    left = f < 0.5
    w_left = np.clip((0.5 * W - f) / W, 0.0, 1.0)
    w_right = np.clip((f + 0.5 * W - 1.0) / W, 0.0, 1.0)
    return np.where(left, -1, 1), np.where(left, w_left, w_right)


def _fade(W):
    """Contrast kept by a pattern whose cells are ``W`` filter widths wide: 1 below 0.5, 0 at 1."""
    return np.clip(2.0 - 2.0 * W, 0.0, 1.0)


def cell_noise(u, v, footprint, cell_m, seed):
    """Random constant-per-cell pattern, box-filtered over the pixel footprint.

    Parameters
    ----------
    u, v : array, shape (N,)
        Surface coordinates, m.
    footprint : array, shape (N,)
        Pixel footprint on the surface, m.
    cell_m : float
        Cell size, m.
    seed : int

    Returns
    -------
    value : array, shape (N,)
        In [0, 1], mean 0.5.
    """
    a, b = u / cell_m, v / cell_m
    W = np.maximum(footprint / cell_m, 1e-6)
    Wc = np.minimum(W, 0.999)
    i, j = np.floor(a), np.floor(b)
    di, wi = _neighbour_weight(a, Wc)
    dj, wj = _neighbour_weight(b, Wc)
    val = ((1 - wi) * (1 - wj) * _hash01(i, j, seed) + wi * (1 - wj) * _hash01(i + di, j, seed)
           + (1 - wi) * wj * _hash01(i, j + dj, seed) + wi * wj * _hash01(i + di, j + dj, seed))
    return 0.5 + (val - 0.5) * _fade(W)


def _pulse_integral(x, a, b):
    """Integral from 0 to ``x`` of the unit-period pulse that is 1 on ``[a, b)``."""
    n = np.floor(x)
    return n * (b - a) + np.clip(x - n - a, 0.0, b - a)


def pulse_train(u, footprint, period_m, a, b):
    """Box-filtered periodic pulse: 1 where ``frac(u / period)`` is in ``[a, b)``, else 0.

    Exact for a box filter of width ``footprint``; tends to the duty cycle ``b - a`` as the
    footprint grows.
    """
    W = np.maximum(footprint / period_m, 1e-6)
    x = u / period_m
    return (_pulse_integral(x + 0.5 * W, a, b) - _pulse_integral(x - 0.5 * W, a, b)) / W


def ground_texture(north, east, footprint):
    """Grey level of the ground: four octaves of random cells (fields, lots, slabs, tiles)."""
    g = np.full(north.shape, 0.45, dtype=np.float32)
    for cell_m, amp, seed in ((60.0, 0.3, 11), (19.0, 0.25, 12), (6.5, 0.2, 13), (2.3, 0.15, 14)):
        # Each octave is offset so that cell edges of different octaves do not coincide.
        g += amp * (cell_noise(north + 0.37 * cell_m, east + 0.61 * cell_m, footprint,
                               cell_m, seed) - 0.5)
    return g


def roof_texture(north, east, footprint, box_index):
    """Grey level of roofs: per-building tone, slabs and small fixtures."""
    tone = 0.3 + 0.25 * _hash01(box_index, box_index * 7 + 3, 21)
    g = tone + 0.25 * (cell_noise(north, east, footprint, 7.0, 22) - 0.5)
    g += 0.2 * (cell_noise(north + 0.5, east + 1.1, footprint, 2.1, 23) - 0.5)
    return g


def facade_texture(along, height, footprint, box_index):
    """Grey level of walls: per-building tone, wall panels and windows with random glass.

    Parameters
    ----------
    along : array, shape (N,)
        Horizontal coordinate along the wall (north or east), m.
    height : array, shape (N,)
        Height above ground, m.
    footprint : array, shape (N,)
        Pixel footprint on the wall, m.
    box_index : array, shape (N,), int
        Building of each pixel, seeds its colours.
    """
    wall = 0.45 + 0.3 * _hash01(box_index, box_index * 5 + 1, 31)
    wall = wall + 0.18 * (cell_noise(along, height, footprint, 9.0, 32) - 0.5)
    bay_m, floor_m = 3.2, 3.6
    window = (pulse_train(along, footprint, bay_m, 0.2, 0.8)
              * pulse_train(height, footprint, floor_m, 0.3, 0.8))
    # Glass brightness per window, faded to its mean once windows fall below the pixel size.
    cell_i = np.floor(along / bay_m)
    cell_j = np.floor(height / floor_m)
    glass = 0.5 + (_hash01(cell_i + 1000 * box_index, cell_j, 33) - 0.5) * _fade(
        footprint / bay_m)
    glass = 0.08 + 0.45 * glass
    return wall * (1.0 - window) + glass * window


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
        Draw the city's clutter points (``city.points`` with ``point_face == -1`` more than 1 m
        above the ground) as blobs; ignored for a city without ``points``.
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
        self._clutter = np.zeros((0, 3))
        if clutter and city is not None and getattr(city, "points", None) is not None:
            pts = np.asarray(city.points, dtype=float).reshape(-1, 3)
            face = np.asarray(getattr(city, "point_face", np.full(len(pts), -1))).ravel()
            if len(face) != len(pts):
                raise ValueError(f"city.point_face has {len(face)} entries for {len(pts)} points")
            self._clutter = pts[(face == -1) & (pts[:, 2] < -1.0)]
        # Box bounds in NED: (M, 3) minima and maxima; roofs at down = -height.
        self._bmin = np.column_stack([boxes[:, 0], boxes[:, 1], -boxes[:, 4]])
        self._bmax = np.column_stack([boxes[:, 2], boxes[:, 3], np.zeros(len(boxes))])
        self._corners = self._box_corners()
        self._setup_rays()

    def _box_corners(self):
        """Corners of every box, shape (M, 8, 3), NED."""
        sel = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        lo, hi = self._bmin[:, None, :], self._bmax[:, None, :]
        return np.where(sel[None, :, :] == 0, lo, hi)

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
        grey, rgb_tint = self._shade(o, d, t_best, kind, axis)
        img = self._untile(grey, 1)[..., 0]
        if rgb_tint is not None:
            img = self._untile(grey[:, None] * rgb_tint, 3)
        if self.supersample > 1:
            img = cv2.resize(img, (self.camera.width, self.camera.height),
                             interpolation=cv2.INTER_AREA)
        if len(self._clutter):
            depth = self._untile(t_best.ravel(), 1)[..., 0]
            self._draw_clutter(img, depth, o, np.asarray(R_ned_body, dtype=float)
                               @ np.asarray(self.camera.R_body_camera, dtype=float))
        if self.blur_sigma_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), self.blur_sigma_px)
        return np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)

    def _draw_clutter(self, img, depth, o, R_ned_cam):
        """Blend a dark Gaussian blob onto ``img`` (float, in place) at each visible clutter point.

        ``depth`` is the cast depth per (sub)pixel; a point is hidden where the surface at its
        pixel is nearer.
        """
        cam, s = self.camera, self.supersample
        p = (self._clutter - o) @ R_ned_cam
        front = p[:, 2] > 1.0
        p = p[front]
        if not len(p):
            return
        px = cam.project(p)
        ok = cam.in_image(px)
        px, z = px[ok], p[ok, 2]
        iy = np.clip(np.round((px[:, 1] + 0.5) * s - 0.5).astype(int), 0, depth.shape[0] - 1)
        ix = np.clip(np.round((px[:, 0] + 0.5) * s - 0.5).astype(int), 0, depth.shape[1] - 1)
        seen = depth[iy, ix] > z
        sigma = np.maximum(np.sqrt(cam.fx * cam.fy) * self.clutter_radius_m / z, 0.8)
        H, W = img.shape[:2]
        for (x, y), sg in zip(px[seen], sigma[seen]):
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
            -1 sky, -2 ground, ``m >= 0`` box ``m`` of ``city.boxes`` (``s`` = supersample).
        depth : array, shape (H * s, W * s)
            Depth of the hit along the optical axis (OpenCV camera z), m; inf for sky.
        """
        _, _, t_best, kind, _ = self._cast(position_ned, R_ned_body)
        return (self._untile(kind.ravel(), 1)[..., 0],
                self._untile(t_best.ravel().astype(float), 1)[..., 0])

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
        kind = np.full((T, P), -1, dtype=np.int32)     # -1 sky, -2 ground, >= 0 box index
        axis = np.zeros((T, P), dtype=np.int8)

        # Ground plane down = 0, seen from above.
        if o[2] < 0:
            with np.errstate(divide="ignore", invalid="ignore"):
                tg = np.float32(-o[2]) / d[..., 2]
            hit = d[..., 2] > 0
            t_best[hit] = tg[hit]
            kind[hit] = -2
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

    def _shade(self, o, d, t_best, kind, axis):
        """Grey level of every ray (flat arrays) and, for colour, the kind of each ray."""
        d = d.reshape(-1, 3)
        t = t_best.ravel()
        kind = kind.ravel()
        axis = axis.ravel()
        grey = np.empty(t.shape, dtype=np.float32)
        dnorm = np.sqrt(np.sum(d * d, axis=1))
        sky = kind == -1
        # Sky: brighter towards the horizon; no texture, nothing to track.
        elev = np.clip(-d[sky, 2] / dnorm[sky], 0.0, 1.0)
        grey[sky] = _SKY_HORIZON + (_SKY_ZENITH - _SKY_HORIZON) * elev
        solid = ~sky
        ts = t[solid]
        p = o.astype(np.float32) + ts[:, None] * d[solid]
        ax = axis[solid]
        # Footprint: ray spacing at the hit, stretched by the incidence on the surface.
        cos_inc = np.abs(np.take_along_axis(d[solid], ax[:, None].astype(np.int64), axis=1)[:, 0])
        cos_inc = np.maximum(cos_inc / dnorm[solid], 0.05)
        foot = (ts * dnorm[solid] * self._pixel_angle / cos_inc).astype(np.float32)
        if not self.antialias:
            foot = np.full_like(foot, 1e-6)
        g = np.empty(ts.shape, dtype=np.float32)
        k = kind[solid]
        ground = k == -2
        g[ground] = ground_texture(p[ground, 0], p[ground, 1], foot[ground])
        roof = (k >= 0) & (ax == 2)
        g[roof] = roof_texture(p[roof, 0], p[roof, 1], foot[roof], k[roof])
        wall_n = (k >= 0) & (ax == 0)     # wall facing north or south: along east
        g[wall_n] = facade_texture(p[wall_n, 1], -p[wall_n, 2], foot[wall_n], k[wall_n])
        wall_e = (k >= 0) & (ax == 1)     # wall facing east or west: along north
        g[wall_e] = facade_texture(p[wall_e, 0], -p[wall_e, 2], foot[wall_e], k[wall_e])
        # Faces lit by a low sun from the south-east, so adjacent walls of one building differ.
        sign = np.take_along_axis(d[solid], ax[:, None].astype(np.int64), axis=1)[:, 0] > 0
        g = g * _FACE_LIGHT[ax.astype(np.int64) * 2 + sign.astype(np.int64)]
        if self.haze_m:
            h = np.exp(-(ts * dnorm[solid]) / self.haze_m).astype(np.float32)
            g = g * h + _SKY_HORIZON * (1.0 - h)
        else:
            h = None
        grey[solid] = g
        if not self.color:
            return grey, None
        tint = np.empty((t.size, 3), dtype=np.float32)
        tint[sky] = (_SKY_RGB_HORIZON + np.outer(elev, _SKY_RGB_ZENITH - _SKY_RGB_HORIZON)
                     ) / grey[sky, None]
        tint_solid = np.where(ground[:, None], _RGB_TINT["ground"],
                              np.where(roof[:, None], _RGB_TINT["roof"], _RGB_TINT["facade"]))
        if h is not None:    # haze drifts the tint towards neutral
            tint_solid = tint_solid * h[:, None] + (1.0 - h[:, None])
        tint[solid] = tint_solid
        return grey, tint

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


_POSE_COLUMNS = ("t_s", "north_m", "east_m", "down_m", "phi_rad", "theta_rad", "psi_rad")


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
    (out_dir / "frames").mkdir(parents=True, exist_ok=True)
    renderer = CityRenderer(camera, city, **options)
    files = []
    rows = range(n)
    if progress:
        from tqdm import tqdm
        rows = tqdm(rows, desc="render", unit="frame")
    R = frames.rotation_ned_from_body(cols["phi_rad"], cols["theta_rad"], cols["psi_rad"])
    for k in rows:
        pos = (cols["north_m"][k], cols["east_m"][k], cols["down_m"][k])
        img = renderer.render(pos, R[k])
        rel = f"frames/{k:06d}.png"
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
        if not cv2.imwrite(str(out_dir / rel), img):
            raise OSError(f"{out_dir / rel}: could not write image")
        files.append(rel)
    table = {"frame": np.arange(n, dtype=int), "t_s": cols["t_s"].copy(),
             "file": np.array(files, dtype=object)}
    write_frames(out_dir / "frames.csv", table)
    return table
