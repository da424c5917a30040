"""What the rendered city looks like: procedural texture, light per face, sky and haze.

Texture is computed from a hit point's world coordinates (so it does not move with the camera):
multi-scale random cells on the ground and roofs, wall panels and per-window glass brightness on
facades. Each pattern is box-filtered over the pixel's footprint on the surface, so images do not
shimmer as the camera moves and detail fades smoothly to its mean with distance. The texture
functions take and return float32 arrays of one shape; grey levels are in [0, 1].
:func:`shade_rays` turns the renderer's ray hits into grey levels (and RGB tints).
"""
import numpy as np

from vgraph.datasets.city import GROUND, SKY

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
_SKY_RGB_ZENITH = np.array([0.35, 0.55, 0.9])
_SKY_RGB_HORIZON = np.array([0.78, 0.85, 0.95])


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


def shade_rays(o, d, t_best, kind, axis, pixel_angle, haze_m=6000.0, antialias=True,
               color=False):
    """Grey level of every cast ray and, for colour, its RGB tint.

    Parameters
    ----------
    o : array, shape (3,)
        Ray origin, NED, m.
    d : array, shape (..., 3), float32
        Ray directions, NED, unit optical-axis component.
    t_best, kind, axis : arrays of the shape of ``d`` without its last axis
        Depth of each ray's hit (m), what it hit (:data:`~vgraph.datasets.city.SKY`,
        :data:`~vgraph.datasets.city.GROUND` or a box index) and the hit face's axis.
    pixel_angle : float
        Ray spacing, normalised image units (sets the footprint the texture is filtered over).
    haze_m, antialias, color
        As :class:`vgraph.datasets.render.CityRenderer`.

    Returns
    -------
    grey : array, shape (R,), float32
        Flat, in [0, 1].
    tint : array, shape (R, 3), or None without ``color``
        Multiplies ``grey`` into RGB.
    """
    d = d.reshape(-1, 3)
    t = t_best.ravel()
    kind = kind.ravel()
    axis = axis.ravel()
    grey = np.empty(t.shape, dtype=np.float32)
    dnorm = np.sqrt(np.sum(d * d, axis=1))
    sky = kind == SKY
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
    foot = (ts * dnorm[solid] * pixel_angle / cos_inc).astype(np.float32)
    if not antialias:
        foot = np.full_like(foot, 1e-6)
    g = np.empty(ts.shape, dtype=np.float32)
    k = kind[solid]
    ground = k == GROUND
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
    if haze_m:
        h = np.exp(-(ts * dnorm[solid]) / haze_m).astype(np.float32)
        g = g * h + _SKY_HORIZON * (1.0 - h)
    else:
        h = None
    grey[solid] = g
    if not color:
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
