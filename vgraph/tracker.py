"""Feature tracks from images: Shi-Tomasi corners followed by pyramidal Lucas-Kanade.

Per frame pair, every live track is followed forward with ``cv2.calcOpticalFlowPyrLK`` (seeded
with its previous image velocity, so steady fast motion such as a 100 deg/s roll starts near the
answer) and then backward from where it landed (on ``fb_max_level`` pyramid levels, by default
all); a track survives only
if the backward result returns within ``fb_threshold_px`` of its start (forward-backward
consistency), LK converged both ways, its 15 x 15 patch still looks the same (normalised
cross-correlation at least ``min_ncc``: the forward-backward check alone passes a feature whose
patch was replaced by unrelated texture, since the coarse pyramid levels pull both directions to
consistent wrong answers), and it stays ``border_px`` inside the image. Then (every frame, or
with ``refill_below`` < 1 only once the live tracks have fallen below that fraction of their
count after the last top-up) new corners
(``cv2.goodFeaturesToTrack``, refined by ``cv2.cornerSubPix``) fill the cells of a ``grid`` over
the image that hold fewer than their share of ``max_features``, at least ``min_distance_px``
from every live track; shares left unused by featureless cells (sky) go to the strongest
remaining corners anywhere. Track ids count up and are never reused.

The defaults (a 17 px window, 4 pyramid levels checked backward on all of them, new corners
once the tracks fall to 90%) were chosen by tracking rendered flights of several scenarios
with each setting and scoring per-frame J3 and the smoother against the truth; 4 levels
(``max_level=3``) follow a 100 deg/s roll about the optical axis, about 23 px a frame at
640 x 480. The figures, and why not a smaller window or fewer backward levels:
docs/tuning.md, "Tracker defaults"; ``python benchmarks/bench_tracker_settings.py``.
"""
import hashlib
import os
from pathlib import Path

import cv2
import numpy as np

from vgraph.datasets.flightlog import EXACT_TRACKS_FILE, TRACK_COLUMNS, TRACKER_RECORD_FILE

#: Record of the tracks.csv this module wrote (its digest and the parameters used);
#: ``EXACT_TRACKS_FILE`` is where an existing exact ``tracks.csv`` is kept once image tracks
#: replace it.
PROVENANCE_FILE = TRACKER_RECORD_FILE


def _grey(image, source):
    """uint8 grey image from an array or a file path."""
    if isinstance(image, (str, os.PathLike)):
        img = cv2.imread(os.fspath(image), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ValueError(f"{image}: cannot read image")
        source = image
    else:
        img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if img.ndim != 2:
        raise ValueError(f"{source}: expected a grey or colour image, got shape {img.shape}")
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        img = np.clip(img, 0, 255).astype(np.uint8)
    return img


def _patches(img, pts, radius):
    """Bilinear patches of side ``2 radius + 1`` centred on ``pts`` (N, 2): shape (N, S * S).

    ``img`` is best float32 already (converted otherwise, at the cost of a full-image copy)."""
    offs = np.arange(-radius, radius + 1, dtype=np.float32)
    n, S = len(pts), len(offs)
    mapx = np.broadcast_to(pts[:, 0, None, None] + offs[None, None, :], (n, S, S))
    mapy = np.broadcast_to(pts[:, 1, None, None] + offs[None, :, None], (n, S, S))
    out = cv2.remap(np.asarray(img, np.float32), np.ascontiguousarray(mapx.reshape(n * S, S)),
                    np.ascontiguousarray(mapy.reshape(n * S, S)), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(n, S * S)


def _patch_ncc(img0, img1, p0, p1, radius=7):
    """Normalised cross-correlation of the patches at ``p0`` in ``img0`` and ``p1`` in ``img1``.

    Returns shape (N,), in [-1, 1]; 0 where either patch is flat.
    """
    a = _patches(img0, p0.astype(np.float32), radius)
    b = _patches(img1, p1.astype(np.float32), radius)
    a -= a.mean(axis=1, keepdims=True)
    b -= b.mean(axis=1, keepdims=True)
    den = np.sqrt(np.sum(a * a, axis=1) * np.sum(b * b, axis=1))
    return np.where(den > 1e-6, np.sum(a * b, axis=1) / np.maximum(den, 1e-6), 0.0)


class FeatureTracker:
    """Incremental KLT tracker; feed frames in order with :meth:`step`.

    Parameters
    ----------
    max_features : int
        Live tracks aimed for per frame.
    quality_level : float
        Shi-Tomasi threshold relative to the frame's strongest corner.
    min_distance_px : float
        Least spacing of new corners from each other and from live tracks, px.
    grid : (int, int)
        Cells across and down; each cell gets about ``max_features / (nx * ny)`` tracks, which
        spreads features over the image instead of piling them onto the richest texture.
    win_size_px : int
        LK window side, px (odd).
    max_level : int
        Pyramid levels above the full image.
    fb_threshold_px : float
        Largest forward-backward round-trip error kept, px.
    border_px : float
        Tracks closer than this to the image edge are dropped, px.
    subpix : bool
        Refine new corners with ``cv2.cornerSubPix``.
    predict : bool
        Seed LK with each track's last image displacement (constant velocity).
    min_ncc : float
        Least normalised cross-correlation between a track's 15 x 15 patches in consecutive
        frames.
    refill_below : float
        New corners are looked for only once the live tracks fall below this fraction of the
        count after the last top-up (or of ``max_features``, if less); 1 tops up every frame.
        The corner detector costs a whole image's work however few corners are wanted, about
        as much as tracking, and a scene with little texture (sky) may never fill
        ``max_features``; see docs/tuning.md.
    fb_max_level : int or None
        Pyramid levels above the full image for the backward (checking) pass, at most
        ``max_level``; None: as ``max_level``. The backward pass starts at the track's previous
        position, so a consistent track needs no coarse levels to be found again.
    """

    def __init__(self, max_features=300, quality_level=0.01, min_distance_px=10.0, grid=(8, 6),
                 win_size_px=17, max_level=3, fb_threshold_px=0.5, border_px=4.0, subpix=True,
                 predict=True, min_ncc=0.9, refill_below=0.9, fb_max_level=None):
        if int(max_features) < 1:
            raise ValueError(f"max_features must be a positive integer, got {max_features!r}")
        if not 0 < quality_level < 1:
            raise ValueError(f"quality_level must be in (0, 1), got {quality_level!r}")
        if int(win_size_px) < 3 or int(max_level) < 0 or fb_threshold_px <= 0:
            raise ValueError("need win_size_px >= 3, max_level >= 0 and fb_threshold_px > 0")
        if not -1.0 <= min_ncc <= 1.0:
            raise ValueError(f"min_ncc must be in [-1, 1], got {min_ncc!r}")
        if not min_distance_px > 0:
            raise ValueError(f"min_distance_px must be positive, got {min_distance_px!r}")
        if len(grid) != 2 or min(grid) < 1:
            raise ValueError(f"grid must be two positive integers, got {grid!r}")
        if not 0 < refill_below <= 1:
            raise ValueError(f"refill_below must be in (0, 1], got {refill_below!r}")
        if fb_max_level is not None and int(fb_max_level) < 0:
            raise ValueError(f"fb_max_level must be >= 0 or None, got {fb_max_level!r}")
        self.max_features = int(max_features)
        self.quality_level = float(quality_level)
        self.min_distance_px = float(min_distance_px)
        self.grid = (int(grid[0]), int(grid[1]))
        self.win_size = (int(win_size_px), int(win_size_px))
        self.max_level = int(max_level)
        self.fb_threshold_px = float(fb_threshold_px)
        self.border_px = float(border_px)
        self.subpix = bool(subpix)
        self.predict = bool(predict)
        self.min_ncc = float(min_ncc)
        self.refill_below = float(refill_below)
        self.fb_max_level = self.max_level if fb_max_level is None else \
            min(int(fb_max_level), self.max_level)
        self._criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
        self._prev = None
        self._prev_f32 = None                           # the previous frame as float32 (NCC)
        self._pts = np.zeros((0, 2), np.float32)       # live positions in the previous frame
        self._vel = np.zeros((0, 2), np.float32)       # last displacement per frame, px
        self._ids = np.zeros(0, np.int64)
        self._next_id = 0
        self._n_topped_up = self.max_features           # live tracks after the last top-up

    def params(self):
        """The settings, as a dict (for provenance records)."""
        return {"max_features": self.max_features, "quality_level": self.quality_level,
                "min_distance_px": self.min_distance_px, "grid": list(self.grid),
                "win_size_px": self.win_size[0], "max_level": self.max_level,
                "fb_threshold_px": self.fb_threshold_px, "border_px": self.border_px,
                "subpix": self.subpix, "predict": self.predict, "min_ncc": self.min_ncc,
                "refill_below": self.refill_below, "fb_max_level": self.fb_max_level}

    def step(self, image):
        """Track into a new frame and top up the features.

        Parameters
        ----------
        image : array, shape (H, W) or (H, W, 3) BGR, or an image file path

        Returns
        -------
        track_id : array, shape (N,), int
        xy : array, shape (N, 2)
            Positions in this frame, OpenCV pixels (x right, y down).
        """
        img = _grey(image, "image")
        if self._prev is not None and img.shape != self._prev.shape:
            raise ValueError(f"frame size changed from {self._prev.shape} to {img.shape}")
        img_f32 = None
        if self._prev is not None and len(self._pts):
            img_f32 = self._follow(self._prev, img)
        self._detect(img)
        self._prev = img
        self._prev_f32 = img_f32
        return self._ids.copy(), self._pts.astype(float)

    def _inside(self, pts, shape):
        h, w = shape
        b = self.border_px
        return ((pts[:, 0] >= b) & (pts[:, 0] <= w - 1 - b)
                & (pts[:, 1] >= b) & (pts[:, 1] <= h - 1 - b))

    def _follow(self, prev, img):
        """Move the live tracks into ``img``; returns ``img`` as float32 if it was made."""
        p0 = self._pts.reshape(-1, 1, 2)
        lk = dict(winSize=self.win_size, maxLevel=self.max_level, criteria=self._criteria)
        if self.predict:
            guess = (self._pts + self._vel).reshape(-1, 1, 2).astype(np.float32)
            p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev, img, p0, guess.copy(),
                                                  flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk)
        else:
            p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev, img, p0, None, **lk)
        lk["maxLevel"] = self.fb_max_level
        p0r, st2, _ = cv2.calcOpticalFlowPyrLK(img, prev, p1, p0.copy(),
                                               flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk)
        p1 = p1.reshape(-1, 2)
        fb = np.linalg.norm(p0r.reshape(-1, 2) - self._pts, axis=1)
        keep = ((st1.ravel() == 1) & (st2.ravel() == 1) & (fb < self.fb_threshold_px)
                & np.all(np.isfinite(p1), axis=1) & self._inside(p1, img.shape))
        img_f32 = None
        if np.any(keep):
            # The float images are shared with the next pair (this frame is its previous).
            prev_f32 = self._prev_f32 if self._prev_f32 is not None else prev.astype(np.float32)
            img_f32 = img.astype(np.float32)
            ncc = _patch_ncc(prev_f32, img_f32, self._pts[keep], p1[keep])
            keep[np.flatnonzero(keep)[ncc < self.min_ncc]] = False
        self._vel = (p1 - self._pts)[keep].astype(np.float32)
        self._pts = p1[keep].astype(np.float32)
        self._ids = self._ids[keep]
        return img_f32

    def _detect(self, img):
        h, w = img.shape
        nx, ny = self.grid
        quota = int(np.ceil(self.max_features / (nx * ny)))
        need = self.max_features - len(self._pts)
        # refill_below 1: every frame that is short of max_features (even if no track was lost:
        # the scene may show new corners).
        if need <= 0 or (self.refill_below < 1 and len(self._pts) and len(self._pts)
                         >= self.refill_below * min(self._n_topped_up, self.max_features)):
            return
        self._n_topped_up = len(self._pts)      # also when no corner is found below
        mask = np.full(img.shape, 255, np.uint8)
        b = int(np.ceil(self.border_px))
        mask[:b, :] = 0
        mask[h - b:, :] = 0
        mask[:, :b] = 0
        mask[:, w - b:] = 0
        r = max(int(round(self.min_distance_px)), 1)
        for x, y in np.rint(self._pts).astype(int).tolist():
            cv2.circle(mask, (x, y), r, 0, -1)
        corners = cv2.goodFeaturesToTrack(img, maxCorners=4 * self.max_features,
                                          qualityLevel=self.quality_level,
                                          minDistance=self.min_distance_px, mask=mask,
                                          blockSize=7)
        if corners is None:
            return
        corners = corners.reshape(-1, 2)
        # Strongest first within each cell, up to the cell's quota minus its live tracks.
        def cell(p):
            cx = np.clip((p[:, 0] * nx / w).astype(int), 0, nx - 1)
            cy = np.clip((p[:, 1] * ny / h).astype(int), 0, ny - 1)
            return cy * nx + cx
        free = quota - np.bincount(cell(self._pts), minlength=nx * ny) if len(self._pts) else \
            np.full(nx * ny, quota)
        chosen = []
        for k, c in enumerate(cell(corners)):
            if free[c] > 0:
                chosen.append(k)
                free[c] -= 1
                if len(chosen) == need:
                    break
        # Quota left unused by featureless cells (sky) goes to the strongest remaining corners.
        if len(chosen) < need:
            rest = np.setdiff1d(np.arange(len(corners)), chosen)[:need - len(chosen)]
            chosen = sorted(chosen + rest.tolist())
        if not chosen:
            return
        new = corners[chosen].astype(np.float32)
        if self.subpix:
            new = cv2.cornerSubPix(img, new.reshape(-1, 1, 2), (5, 5), (-1, -1),
                                   (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.01))
            new = new.reshape(-1, 2)
            new = new[self._inside(new, img.shape)]
        n = len(new)
        self._pts = np.vstack([self._pts, new]).astype(np.float32)
        self._vel = np.vstack([self._vel, np.zeros((n, 2), np.float32)])
        self._ids = np.concatenate([self._ids, self._next_id + np.arange(n)])
        self._next_id += n
        self._n_topped_up = len(self._pts)


def track_frames(frames, times, max_features=300, progress=False, min_length=2, **options):
    """Track features through a sequence of images, read one at a time.

    Parameters
    ----------
    frames : iterable of arrays (H, W) / (H, W, 3) or of image file paths
        Consumed in order, one frame at a time (a generator decoding a video works: only the
        previous frame is kept).
    times : array, shape (F,)
        Frame times, s, strictly increasing; one per frame.
    max_features : int
        Live tracks aimed for per frame.
    progress : bool
        Progress bar on stderr.
    min_length : int
        Tracks seen in fewer frames are dropped from the result (a single sighting gives no flow).
    **options
        Passed to :class:`FeatureTracker`.

    Returns
    -------
    tracks : table
        ``frame`` (int, index into ``frames``), ``t_s``, ``track_id`` (int), ``x_px``, ``y_px``
        (OpenCV pixels, distorted as in the images), sorted by frame then track id.

    Notes
    -----
    Memory: the images are never held beyond the frame pair being tracked; the result grows
    with the observations (ids as int64 and positions as the tracker's float32, 16 bytes each).
    """
    times = np.asarray(times, dtype=float).ravel()
    if hasattr(frames, "__len__") and len(times) != len(frames):
        raise ValueError(f"{len(frames)} frames but {len(times)} times")
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
        raise ValueError("frame times must be finite and strictly increasing")
    tracker = FeatureTracker(max_features=max_features, **options)
    counts, out_id, out_xy = [], [], []
    it = iter(frames)
    if progress:
        from tqdm import tqdm
        it = tqdm(it, total=len(times), desc="track", unit="frame")
    k = -1
    for k, frame in enumerate(it):
        if k >= len(times):
            raise ValueError(f"more frames than the {len(times)} times")
        ids, xy = tracker.step(_grey(frame, f"frame {k}"))
        counts.append(len(ids))
        out_id.append(ids)
        out_xy.append(xy.astype(np.float32))       # the tracker's own precision
    if k + 1 != len(times):
        raise ValueError(f"{k + 1} frames but {len(times)} times")
    frame = np.repeat(np.arange(len(counts)), counts)
    track_id = np.concatenate(out_id) if out_id else np.zeros(0, np.int64)
    xy = np.vstack(out_xy).astype(float) if out_xy else np.zeros((0, 2))
    del out_id, out_xy
    if len(track_id):
        n_seen = np.bincount(track_id)
        keep = n_seen[track_id] >= min_length
        frame, track_id, xy = frame[keep], track_id[keep], xy[keep]
    order = np.lexsort((track_id, frame))
    frame, track_id, xy = frame[order], track_id[order], xy[order]
    return dict(zip(TRACK_COLUMNS, (frame, times[frame], track_id, xy[:, 0], xy[:, 1])))


def _digest(path):
    """SHA-256 of a file, read in pieces (a long log's tracks.csv is never whole in memory)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _written_by_tracker(log_dir, tracks_path):
    """True if ``tracks.csv`` is the very file this module last wrote into the log."""
    record = log_dir / PROVENANCE_FILE
    if not record.is_file():
        return False
    lines = record.read_text().splitlines()
    return bool(lines) and lines[0].strip() == f"sha256 {_digest(tracks_path)}"


def track_log(log_dir, max_features=300, progress=False, **options):
    """Track a log's ``frames/`` (listed in ``frames.csv``) into its ``tracks.csv``.

    An existing ``tracks.csv`` that this function did not write (the simulator's exact tracks)
    is kept as ``tracks_exact.csv`` once tracking has succeeded; if that name is taken by a
    different file the function refuses, before tracking, rather than lose either. A
    ``tracks.csv`` it wrote itself (recognised by the digest in ``tracks_tracker.txt``) is simply
    replaced. Until tracking succeeds nothing in the log changes (an unreadable image or a kill
    leaves the old ``tracks.csv`` in place), and every file is replaced atomically.

    Parameters
    ----------
    log_dir : path
    max_features : int
    progress : bool
    **options
        Passed to :class:`FeatureTracker`.

    Returns
    -------
    tracks : table, as written
    """
    from vgraph.datasets.csv_tables import check_output_file, read_text, replace_file
    from vgraph.datasets.flightlog import (FRAMES_FILE, TRACKS_FILE, LogFormatError, read_frames,
                                           write_tracks)

    log_dir = Path(log_dir)
    frames = read_frames(log_dir / FRAMES_FILE)
    paths = [log_dir / f for f in frames["file"]]
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise LogFormatError(f"{missing[0]}: frame listed in {log_dir / FRAMES_FILE} is missing "
                             f"({len(missing)} missing in all)")
    tracks_path = log_dir / TRACKS_FILE
    exact_path = log_dir / EXACT_TRACKS_FILE
    check_output_file(tracks_path)                                    # before the work
    keep_exact = tracks_path.exists() and not _written_by_tracker(log_dir, tracks_path)
    if keep_exact and exact_path.exists() and _digest(exact_path) != _digest(tracks_path):
        raise FileExistsError(
            f"{tracks_path} was not written by the tracker and {exact_path} already holds "
            "different tracks; move one of them away before tracking")
    tracker = FeatureTracker(max_features=max_features, **options)   # validates options early
    tracks = track_frames(paths, frames["t_s"], max_features=max_features, progress=progress,
                          **options)
    tracks["frame"] = frames["frame"][tracks["frame"]]
    if keep_exact:
        # A copy, not a move: tracks.csv exists at every moment, old or new.
        replace_file(exact_path, read_text(tracks_path), newline="")
    write_tracks(tracks_path, tracks)
    params = tracker.params()
    replace_file(log_dir / PROVENANCE_FILE,
                 f"sha256 {_digest(tracks_path)}\n"
                 + "".join(f"{k} {v}\n" for k, v in params.items()))
    return tracks
