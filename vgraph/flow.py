"""Optical flow of tracked features, in the paper's image axes."""
from dataclasses import dataclass

import numpy as np

from vgraph.datasets.flightlog import TRACK_COLUMNS, check_frame_intervals
from vgraph.factors import frames


@dataclass
class FrameFlow:
    """Measured optical flow of the features seen at one frame.

    All image quantities are in the paper's normalised image axes of the camera
    (``mu`` up, ``nu`` right, focal length 1; see :mod:`vgraph.factors.frames`).

    Attributes
    ----------
    frame : int
        Frame number from ``tracks.csv``.
    t_s : float
        Time, s.
    track_id : array, shape (N,), int
    mu, nu : array, shape (N,)
        Undistorted feature positions at ``t_s``.
    mu_dot, nu_dot : array, shape (N,)
        Feature image velocities at ``t_s``, 1/s.
    flow_gain : float or None
        Flow noise per unit position noise of these velocities, 1/s: the norm of the
        difference's weights (:func:`flows_from_tracks`). None: the 3-point central
        difference's, ``1 / (sqrt(2) dt)`` at the log's frame interval.
    stencil_offsets : tuple of int or None
        The difference every feature of the frame shares: the frames (offsets from this one in
        the flows' list) whose positions it takes, e.g. ``(-1, 0, 1)``; None where the flow is
        the instantaneous one or its features' stencils differ (the graph then models the
        rates at ``t_s`` alone).
    stencil_weights : tuple of float or None
        The weights on those frames' positions, 1/s (:mod:`vgraph.factors.stencils`).
    """

    frame: int
    t_s: float
    track_id: np.ndarray
    mu: np.ndarray
    nu: np.ndarray
    mu_dot: np.ndarray
    nu_dot: np.ndarray
    flow_gain: float = None
    stencil_offsets: tuple = None
    stencil_weights: tuple = None

    def __post_init__(self):
        # Validated once, here: every consumer may take the arrays as they are.
        self.frame = int(self.frame)
        self.t_s = float(self.t_s)
        if self.flow_gain is not None:
            self.flow_gain = float(self.flow_gain)
            if not (np.isfinite(self.flow_gain) and self.flow_gain > 0):
                raise ValueError(f"FrameFlow.flow_gain must be positive, got {self.flow_gain!r}")
        if (self.stencil_offsets is None) != (self.stencil_weights is None):
            raise ValueError("FrameFlow.stencil_offsets and stencil_weights go together")
        if self.stencil_offsets is not None:
            self.stencil_offsets = tuple(int(o) for o in self.stencil_offsets)
            self.stencil_weights = tuple(float(w) for w in self.stencil_weights)
            if (len(self.stencil_offsets) != len(self.stencil_weights)
                    or len(set(self.stencil_offsets)) != len(self.stencil_offsets)
                    or not all(np.isfinite(self.stencil_weights))):
                raise ValueError("FrameFlow.stencil_offsets must be distinct, one finite weight "
                                 "each")
        self.track_id = np.asarray(self.track_id, dtype=np.int64)
        for name in ("mu", "nu", "mu_dot", "nu_dot"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=float))
        shapes = {a.shape for a in (self.track_id, self.mu, self.nu, self.mu_dot, self.nu_dot)}
        if len(shapes) != 1 or self.mu.ndim != 1:
            raise ValueError("FrameFlow.track_id, mu, nu, mu_dot, nu_dot must be 1-D arrays of "
                             f"one length, got shapes {sorted(shapes)}")

    def __len__(self):
        return len(self.mu)

    def finite(self):
        """The frame without features that have a non-finite position or flow (itself if none)."""
        ok = (np.isfinite(self.mu) & np.isfinite(self.nu) & np.isfinite(self.mu_dot)
              & np.isfinite(self.nu_dot))
        return self if ok.all() else self.subset(np.flatnonzero(ok))

    def subset(self, index):
        """The same frame restricted to features ``index`` (mask or integer array)."""
        return FrameFlow(self.frame, self.t_s, self.track_id[index], self.mu[index],
                         self.nu[index], self.mu_dot[index], self.nu_dot[index],
                         self.flow_gain, self.stencil_offsets, self.stencil_weights)


#: Observations farther outside the image than this share of its width (height) are dropped
#: as mismatches.
OUTSIDE_IMAGE_MARGIN = 0.1

#: An observation this many times the log's median off the line through its track's
#: neighbours is a mismatch (:func:`mismatched_observations`); 10 medians of 0.5 px noise
#: are about 4 px.
JUMP_MEDIANS = 10.0
#: ... and never less than this, px: a static point's image acceleration in a 120 deg/s roll
#: moves a position up to ~1.7 px off that line at 30 Hz; noise-free logs have no noise scale.
JUMP_FLOOR_PX = 3.0

#: ... nor than this share of the track's step per frame there: a near point's image motion
#: turns fast, by a share of its speed.
JUMP_STEP_SHARE = 0.5

#: Below this many central differences in a frame, its one-sided ones are used too (five
#: unknowns per frame in J3).
MIN_CENTRAL_FEATURES = 5


#: Orders of accuracy :func:`flows_from_tracks` offers: 3-point (2) and 5-point (4) central
#: differences.
DIFFERENCE_ORDERS = (2, 4)

#: Frames per derivative :func:`flows_from_tracks` offers: 3 (the central difference of
#: ``order``) and 7 (a cubic fitted by least squares, :func:`least_squares_weights`).
FLOW_WINDOWS = (3, 7)


def least_squares_weights(h, degree=3):
    """Weights of the derivative at 0 of the polynomial fitted by least squares to samples.

    Parameters
    ----------
    h : array, shape (N, M)
        Each row's sample times relative to the instant of the derivative, s (M > degree).
    degree : int

    Returns
    -------
    w : array, shape (N, M)
        ``sum_j w[:, j] x_j`` is the fitted polynomial's slope at 0, 1/s: exact for polynomials
        of degree ``degree``. Over 7 uniform samples with degree 3 the weights are
        (22, -67, -58, 0, 58, 67, -22) / (252 dt): error O(dt^4), like the 5-point central
        difference, with 0.72 times the 3-point difference's noise for independent position
        errors (the 5-point one has 1.34 times).
    """
    h = np.asarray(h, dtype=float)
    scale = np.max(np.abs(h), axis=1, keepdims=True)       # conditioning: powers of h / scale
    V = (h / scale)[:, :, None] ** np.arange(degree + 1)[None, None, :]
    return np.linalg.pinv(V)[:, 1, :] / scale


def one_sided_weights(a, b):
    """Weights of the derivative at the first of three samples (Lagrange interpolation).

    Parameters
    ----------
    a, b : array, shape (N,)
        Signed steps from the first sample to the second and from the second to the third, s
        (both positive for a forward difference, both negative for a backward one).

    Returns
    -------
    w : array, shape (N, 3)
        ``w[:, 0] x_0 + w[:, 1] x_1 + w[:, 2] x_2`` is the derivative at ``x_0``'s instant,
        1/s: exact for quadratics, error ``dt^2 / 3`` times the third derivative (twice the
        central difference's). Uniform steps: ``(-3, 4, -1) / (2 dt)``, whose noise is 3.6
        times the central difference's and 1.8 times the two-frame difference's.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.column_stack([-(2.0 * a + b) / (a * (a + b)), (a + b) / (a * b),
                            -a / (b * (a + b))])


def central_weights(h):
    """Weights of the derivative at the middle of ``M`` samples (Lagrange interpolation).

    Parameters
    ----------
    h : array, shape (N, M)
        Each row's sample times relative to the instant of the derivative (one of them 0, at
        column ``M // 2``), s; non-uniform steps allowed.

    Returns
    -------
    w : array, shape (N, M)
        ``sum_j w[:, j] x_j`` is the derivative of the polynomial through the samples, 1/s:
        exact for polynomials of degree ``M - 1``, error O(dt^(M-1)).
    """
    h = np.asarray(h, dtype=float)
    n, m = h.shape
    c = m // 2
    w = np.empty_like(h)
    for j in range(m):
        others = [i for i in range(m) if i != j]
        den = np.prod([h[:, j] - h[:, i] for i in others], axis=0)
        if j == c:  # L_c'(0) = sum over the others of 1 / (0 - h_i)
            w[:, j] = sum(1.0 / (-h[:, i]) for i in others)
        else:       # L_j'(0) = prod over i != j, c of (0 - h_i) / prod over i != j of (h_j - h_i)
            w[:, j] = np.prod([-h[:, i] for i in others if i != c], axis=0) / den
    return w


def flows_from_tracks(tracks, camera, one_sided="fallback", order=2, window=3):
    """Optical flow of every tracked feature at every frame, by finite differences of its track.

    Pixels are undistorted and normalised with ``camera.normalise`` and mapped to the paper's
    image axes (:func:`vgraph.factors.frames.paper_from_normalised_cv`). A feature seen at the previous
    and the next frame of the log gets the 3-point central difference for non-uniform steps
    (error O(dt^2)). One seen on one side only has a one-sided difference: over three frames
    of its track where it has them (error O(dt^2), :func:`one_sided_weights`; 3.6 times the
    central difference's noise), else over two, which is the flow half a frame away: its
    error, angular acceleration times dt/2, reaches several times the flow noise of 0.5 px
    tracks in a hard roll (and was most of the rate error of 2-4 s logs of agile flight,
    docs/tuning.md#the-logs-end-frames-session-10). So by default
    (``one_sided="fallback"``) one-sided differences are used only in frames with fewer than
    :data:`MIN_CENTRAL_FEATURES` central differences (the log's first and last frames, a
    tracker restart), and there the two-frame ones only if fewer than that many three-frame
    ones exist. Such a frame's ``flow_gain`` says its noise (the largest of its differences').
    One seen at neither neighbour is left out of that frame. An observation more than :data:`OUTSIDE_IMAGE_MARGIN` of the image outside it, or one that jumps off its
    track (:func:`mismatched_observations`), is a mismatch: it and the differences that use it
    are not finite.

    Parameters
    ----------
    tracks : dict of str -> array, shape (N,)
        ``frame`` (int), ``t_s`` (s), ``track_id`` (int), ``x_px``, ``y_px`` (distorted pixels,
        OpenCV convention), as from :func:`vgraph.datasets.flightlog.read_tracks`. Row order is free.
    camera : vgraph.datasets.camera.CameraModel
    one_sided : {"fallback", "always", "never"}
        When one-sided differences are used (see above); "always" mixes them with the central
        ones in every frame, and the frames' ``flow_gain`` stays None (the central one's).
    order : {2, 4}
        4: a feature seen at the two previous and the two next frames gets the 5-point central
        difference instead (error O(dt^4), :func:`central_weights`); others as above. Its flow
        noise is 1.34 times the 3-point's for the same pixel noise (weights
        (1, -8, 0, 8, -1) / 12 against (-1, 0, 1) / 2), so it pays only where the flow's
        third derivative, not the pixel noise, sets the error: noise-free or near noise-free
        tracks (docs/tuning.md#the-noise-free-floor).
    window : {3, 7}
        7: a feature seen at the three previous and the three next frames gets the slope of a
        cubic fitted to those 7 positions (:func:`least_squares_weights`; error O(dt^4), 0.72
        times the 3-point difference's noise). A feature without them is left out of the
        frame, so that a frame's flows share one noise level, except in a frame with fewer
        than :data:`MIN_CENTRAL_FEATURES` such features (the log's first and last three
        frames, a tracker restart), which gets the differences of ``window`` 3. Only with
        ``order`` 2. Every frame's ``flow_gain`` then says its flows' noise per unit position
        noise (docs/tuning.md, "A 7-frame derivative").

    Returns
    -------
    flows : list of FrameFlow
        One per frame present in ``tracks``, in frame order (a frame may have no features);
        features sorted by ``track_id``.

    Raises
    ------
    ValueError
        Missing columns, columns of unequal length, a (frame, track_id) pair given twice, or a
        frame with two times, frames whose times do not increase with frame number, or a time
        per frame step outside [:data:`~vgraph.datasets.flightlog.MIN_FRAME_INTERVAL_S`,
        :data:`~vgraph.datasets.flightlog.MAX_FRAME_INTERVAL_S`].
    """
    if one_sided not in ("fallback", "always", "never"):
        raise ValueError(f"one_sided must be 'fallback', 'always' or 'never', got {one_sided!r}")
    if order not in DIFFERENCE_ORDERS:
        raise ValueError(f"order must be one of {DIFFERENCE_ORDERS}, got {order!r}")
    if window not in FLOW_WINDOWS:
        raise ValueError(f"window must be one of {FLOW_WINDOWS}, got {window!r}")
    if window != 3 and order != 2:
        raise ValueError(f"window {window} needs order 2, got order {order!r}")
    accuracy = order  # the name ``order`` is the sort below
    missing = [c for c in TRACK_COLUMNS if c not in tracks]
    if missing:
        raise ValueError(f"tracks lack column(s) {', '.join(missing)}")
    frame = np.asarray(tracks["frame"]).astype(np.int64)
    track_id = np.asarray(tracks["track_id"]).astype(np.int64)
    t = np.asarray(tracks["t_s"], dtype=float)
    px = np.column_stack([np.asarray(tracks["x_px"], dtype=float),
                          np.asarray(tracks["y_px"], dtype=float)])
    if not (len(frame) == len(track_id) == len(t) == len(px)):
        raise ValueError("tracks columns have different lengths")

    frames_u, fi = np.unique(frame, return_inverse=True)
    t_frame = np.full(len(frames_u), np.nan)
    t_frame[fi] = t
    if np.any(t_frame[fi] != t):
        raise ValueError("tracks give one frame two different times")
    if np.any(np.diff(t_frame) <= 0):
        raise ValueError("tracks' frame times do not increase with frame number")
    # A t_s in the wrong unit makes every flow wrong by that factor, yet looks like a fine log.
    check_frame_intervals(lambda k: "tracks", frames_u, t_frame)

    # A tracker reports points in its image: one far outside is a mismatch, and its flow, a
    # hundred times any other, would outweigh the frame (it and the differences using it go).
    mx, my = OUTSIDE_IMAGE_MARGIN * camera.width, OUTSIDE_IMAGE_MARGIN * camera.height
    outside = ~((px[:, 0] >= -mx) & (px[:, 0] <= camera.width - 1 + mx)
                & (px[:, 1] >= -my) & (px[:, 1] <= camera.height - 1 + my))
    px[outside] = np.nan
    px[mismatched_observations(track_id, fi, px)] = np.nan
    xn, yn = camera.normalise(px)
    mu, nu = frames.paper_from_normalised_cv(xn, yn)

    # Sort by (track, frame index): consecutive rows of one track at adjacent frames of the log
    # are the neighbours of a difference.
    order = np.lexsort((fi, track_id))
    tid_s, fi_s, mu_s, nu_s = track_id[order], fi[order], mu[order], nu[order]
    same_track = tid_s[1:] == tid_s[:-1]
    if np.any(same_track & (fi_s[1:] == fi_s[:-1])):
        raise ValueError("tracks hold a (frame, track_id) pair twice")
    link = same_track & (fi_s[1:] == fi_s[:-1] + 1)  # row j and j+1 are neighbours
    n = len(order)
    has_prev = np.zeros(n, dtype=bool)
    has_next = np.zeros(n, dtype=bool)
    has_prev[1:] = link
    has_next[:-1] = link

    mu_dot = np.full(n, np.nan)
    nu_dot = np.full(n, np.nan)
    t_s = t_frame[fi_s]
    prev = np.maximum(np.arange(n) - 1, 0)
    nxt = np.minimum(np.arange(n) + 1, n - 1)
    h1 = t_s - t_s[prev]  # only meaningful where has_prev
    h2 = t_s[nxt] - t_s   # only meaningful where has_next

    central = has_prev & has_next
    c = np.flatnonzero(central)
    if len(c):
        a, b = h1[c], h2[c]
        w_prev = -b / (a * (a + b))
        w_here = (b - a) / (a * b)
        w_next = a / (b * (a + b))
        mu_dot[c] = w_prev * mu_s[c - 1] + w_here * mu_s[c] + w_next * mu_s[c + 1]
        nu_dot[c] = w_prev * nu_s[c - 1] + w_here * nu_s[c] + w_next * nu_s[c + 1]
    # Each row's flow noise per unit position noise (its weights' norm): a frame of one-sided
    # differences reports its largest as its flow_gain.
    row_gain = np.full(n, np.nan)
    if len(c):
        row_gain[c] = np.sqrt(w_prev ** 2 + w_here ** 2 + w_next ** 2)
    # Each row's stencil, as a code into a table of (offsets, rows, their weights): a frame
    # whose features share one says so (FrameFlow.stencil_offsets). Linked neighbours are
    # adjacent frames, so one code's weights are the same across a frame's rows; a code per
    # row, not its weights, keeps the record at a byte a row.
    stencil_code = np.zeros(n, dtype=np.int8)
    stencil_table = [None]

    def set_stencil(rows, offsets, weights):
        stencil_table.append((tuple(int(o) for o in offsets), rows, weights))
        stencil_code[rows] = len(stencil_table) - 1

    if len(c):
        set_stencil(c, [-1, 0, 1], np.column_stack([w_prev, w_here, w_next]))
    if accuracy == 4:
        wide = np.zeros(n, dtype=bool)   # two linked neighbours on each side
        wide[2:-2] = central[2:-2] & has_prev[1:-3] & has_next[3:-1]
        c = np.flatnonzero(wide)
        if len(c):
            offsets = np.arange(-2, 3)
            w = central_weights(t_s[c[:, None] + offsets] - t_s[c][:, None])
            mu_dot[c] = np.sum(w * mu_s[c[:, None] + offsets], axis=1)
            nu_dot[c] = np.sum(w * nu_s[c[:, None] + offsets], axis=1)
            set_stencil(c, offsets, w)
    if window == 7:
        wide, gain_wide, gain, c, w = _least_squares_flows(fi_s, t_frame, central, has_prev,
                                                           has_next, mu_s, nu_s, mu_dot, nu_dot)
        if len(c):
            set_stencil(c, np.arange(-3, 4), w)
    # One-sided differences, over three frames where the track has them.
    two = np.zeros(n, dtype=bool)      # a two-frame difference: no second neighbour that side
    for side, h, has in ((-1, h1, has_prev), (1, h2, has_next)):
        rows = np.flatnonzero(has & ~(has_next if side < 0 else has_prev))
        third = has[rows + side]       # the neighbour has its own neighbour beyond it
        r3, r2 = rows[third], rows[~third]
        if len(r3):
            w = one_sided_weights(side * h[r3], side * h[r3 + side])
            for out, x in ((mu_dot, mu_s), (nu_dot, nu_s)):
                out[r3] = w[:, 0] * x[r3] + w[:, 1] * x[r3 + side] + w[:, 2] * x[r3 + 2 * side]
            row_gain[r3] = np.linalg.norm(w, axis=1)
            set_stencil(r3, side * np.arange(3), w)
        for out, x in ((mu_dot, mu_s), (nu_dot, nu_s)):
            out[r2] = side * (x[r2 + side] - x[r2]) / h[r2]
        if len(r2):
            set_stencil(r2, [0, side], np.column_stack([-side / h[r2], side / h[r2]]))
        row_gain[r2] = np.sqrt(2.0) / h[r2]
        two[r2] = True

    # Regroup the features that have flow by frame, track order within a frame.
    n_central = np.bincount(fi_s[central], minlength=len(frames_u))
    fallback = n_central < MIN_CENTRAL_FEATURES   # frames that need one-sided differences
    if one_sided == "always":
        usable = has_prev | has_next
    elif one_sided == "never":
        usable = central
    else:
        usable = central | ((has_prev | has_next) & fallback[fi_s])
        # a two-frame difference only where the three-frame ones are too few
        n_three = np.bincount(fi_s[usable & ~central & ~two], minlength=len(frames_u))
        usable &= ~two | (n_three[fi_s] < MIN_CENTRAL_FEATURES)
    frame_gain = None
    if one_sided != "always":
        frame_gain = np.full(len(frames_u), np.nan)
        u = np.flatnonzero(usable & fallback[fi_s])
        np.fmax.at(frame_gain, fi_s[u], row_gain[u])
    if window == 7:
        n_wide = np.bincount(fi_s[wide], minlength=len(frames_u))
        usable &= wide | (n_wide[fi_s] < MIN_CENTRAL_FEATURES)
        # frames of too few wide rows: their 3-point differences' noise (a fallback frame's
        # largest), else the frame's central one
        three = np.where(np.isfinite(frame_gain), frame_gain, gain) if frame_gain is not None \
            else gain
        frame_gain = np.where(n_wide >= MIN_CENTRAL_FEATURES, gain_wide, three)
    keep = np.flatnonzero(usable)
    keep = keep[np.argsort(fi_s[keep], kind="stable")]  # stable: tracks stay sorted
    bounds = np.searchsorted(fi_s[keep], np.arange(len(frames_u) + 1))
    out = []
    for k, f in enumerate(frames_u):
        s = keep[bounds[k]:bounds[k + 1]]
        offsets, weights = _shared_stencil(stencil_code[s], s, stencil_table)
        out.append(FrameFlow(frame=int(f), t_s=float(t_frame[k]), track_id=tid_s[s],
                             mu=mu_s[s], nu=nu_s[s], mu_dot=mu_dot[s], nu_dot=nu_dot[s],
                             flow_gain=frame_gain[k] if frame_gain is not None
                             and np.isfinite(frame_gain[k]) else None,
                             stencil_offsets=offsets, stencil_weights=weights))
    return out


def _shared_stencil(codes, rows, table):
    """``(offsets, weights)`` of the stencil every one of a frame's ``rows`` shares (``codes``
    into ``table``, whose entries are ``(offsets, rows, weights)``), offsets ascending, or
    ``(None, None)`` if they differ or there are none."""
    if not len(codes) or codes[0] == 0 or np.any(codes != codes[0]):
        return None, None
    offsets, coded, weights = table[int(codes[0])]
    w = np.asarray(weights)[np.searchsorted(coded, rows[0])]
    order = np.argsort(offsets)
    return tuple(offsets[i] for i in order), tuple(float(w[i]) for i in order)


def _least_squares_flows(fi_s, t_frame, central, has_prev, has_next, mu_s, nu_s, mu_dot, nu_dot,
                         half=3):
    """:func:`flows_from_tracks`' 7-frame slopes, written into ``mu_dot``, ``nu_dot`` where a
    row (sorted by track, then frame) has ``half`` linked neighbours either side.

    Returns ``(wide, gain, three, rows, weights)``: those rows (bool, (n,)), per frame the
    flow noise per unit position noise (1/s, (n_frames,)) of its 7-frame slopes (the weights'
    norm) and of its 3-point central differences (NaN at the log's ends), for a frame with too
    few wide rows; and the rows given 7-frame slopes (int) with their weights, (len, 7), 1/s.
    """
    n, n_frames = len(fi_s), len(t_frame)
    wide = central.copy()
    for s in range(1, half):
        wide[s:] &= has_prev[:n - s]             # row j - s has a previous row too ...
        wide[:n - s] &= has_next[s:]             # ... and row j + s a next one
    wide[:half] = False
    wide[n - half:] = False
    offsets = np.arange(-half, half + 1)
    # Linked neighbours are adjacent frames of the log: one set of weights per frame.
    frames_ok = np.arange(half, n_frames - half)
    w = np.full((n_frames, len(offsets)), np.nan)
    if len(frames_ok):
        w[frames_ok] = least_squares_weights(t_frame[frames_ok[:, None] + offsets]
                                             - t_frame[frames_ok][:, None])
    # A frame with too few wide rows keeps its 3-point differences, every feature of it.
    n_wide = np.bincount(fi_s[wide], minlength=n_frames)
    c = np.flatnonzero(wide & (n_wide[fi_s] >= MIN_CENTRAL_FEATURES))
    if len(c):
        wc = w[fi_s[c]]
        mu_dot[c] = np.sum(wc * mu_s[c[:, None] + offsets], axis=1)
        nu_dot[c] = np.sum(wc * nu_s[c[:, None] + offsets], axis=1)
    gain = np.sqrt(np.sum(w * w, axis=1))
    three = np.full(n_frames, np.nan)
    if n_frames > 2:
        a, b = np.diff(t_frame)[:-1], np.diff(t_frame)[1:]       # to the previous, next frame
        three[1:-1] = np.linalg.norm(central_weights(np.column_stack([-a, 0.0 * a, b])), axis=1)
    return wide, gain, three, c, (w[fi_s[c]] if len(c) else np.zeros((0, len(offsets))))


def mismatched_observations(track_id, frame_index, px):
    """Mask of observations that jump off their track: single-frame mismatches.

    A static point's track is smooth at the frame rate, so each observation lies near the
    midpoint of its neighbours' (at a track's end: the extrapolation of the next two, its
    distance halved to match). One farther than :data:`JUMP_MEDIANS` times the log's median distance (and
    :data:`JUMP_FLOOR_PX`, and :data:`JUMP_STEP_SHARE` of the track's step per frame there) is
    a mismatch. Its neighbours, half as far off, may be caught too:
    a few good observations lost, where one bad one would bend every flow around it. Slower
    errors (a drifting track) are left to the track screening (:mod:`vgraph.graph.screening`).

    Parameters
    ----------
    track_id, frame_index : array, shape (N,), int
        Each observation's track and the index of its frame in the log.
    px : array, shape (N, 2)
        Pixels; NaN rows are no evidence.

    Returns
    -------
    array, shape (N,), bool
    """
    order = np.lexsort((frame_index, track_id))
    tid, fi, p = track_id[order], frame_index[order], px[order]
    n = len(order)
    link = (tid[1:] == tid[:-1]) & (fi[1:] == fi[:-1] + 1)
    prev, nxt = np.zeros(n, bool), np.zeros(n, bool)
    prev[1:], nxt[:-1] = link, link
    off, step = np.full(n, np.nan), np.full(n, np.nan)
    j = np.flatnonzero(prev & nxt)
    off[j] = np.linalg.norm(p[j] - 0.5 * (p[j - 1] + p[j + 1]), axis=1)
    step[j] = 0.5 * np.linalg.norm(p[j + 1] - p[j - 1], axis=1)
    nxt2, prev2 = np.zeros(n, bool), np.zeros(n, bool)
    nxt2[:-1], prev2[1:] = nxt[:-1] & nxt[1:], prev[1:] & prev[:-1]
    for j, a, b in ((np.flatnonzero(~prev & nxt2), 1, 2), (np.flatnonzero(~nxt & prev2), -1, -2)):
        # an extrapolation is off by a whole second difference, a midpoint by half of one
        off[j] = 0.5 * np.linalg.norm(p[j] - (2.0 * p[j + a] - p[j + b]), axis=1)
        step[j] = np.linalg.norm(p[j + a] - p[j + b], axis=1)
    known = np.isfinite(off) & np.isfinite(step)
    out = np.zeros(n, bool)
    if known.any():
        limit = np.maximum(max(JUMP_MEDIANS * float(np.median(off[known])), JUMP_FLOOR_PX),
                           JUMP_STEP_SHARE * step)
        out[order] = known & (off > limit)
    return out


def log_flows(log, window=3):
    """:func:`flows_from_tracks` of a :class:`vgraph.datasets.flightlog.FlightLog`, with
    ``window`` frames per derivative."""
    return flows_from_tracks(log.tracks, log.camera, window=window)
