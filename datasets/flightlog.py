"""The flight-log format: a directory of plain files that every vgraph tool reads and writes.

A log directory holds

``camera.yaml``
    The camera: intrinsics, distortion, mount, trim speed (:mod:`vgraph.datasets.camera_yaml`).
``tracks.csv``
    Header ``frame,t_s,track_id,x_px,y_px``; one row per feature observation, sorted by frame;
    pixels in OpenCV's convention, distorted as the camera saw them.
``truth.csv`` (optional)
    At least ``t_s,p_rad_s,q_rad_s,r_rad_s,alpha_rad,beta_rad``; extra columns are kept. A
    simulated flight's truth also gives the pose of every frame (:data:`TRUTH_POSITION_COLUMNS`,
    :data:`TRUTH_EULER_COLUMNS`), from which its images are rendered.
``frames.csv`` and ``frames/`` (optional: a log with camera images)
    Header ``frame,t_s,file``; one row per image, frames and times strictly increasing, ``file``
    the image's path relative to the log directory (``frames/000000.png``, ...:
    :func:`frame_file`).
``estimates.csv`` (written by estimators)
    ``t_s``, the five estimates, optional ``sigma_*`` columns (see
    :data:`ESTIMATE_FILE_COLUMNS`), optional ``n_features``, and ``status`` (a word:
    ``ok``, or why the frame has no estimate). Estimates may be empty, NaN or inf when status is
    not ok; ``sigma_*`` may be empty or NaN in any frame.

A *table* is a dict mapping column name to a 1-D numpy array. Readers reject malformed files with
:class:`LogFormatError` naming the file, the line and the problem. Writers round-trip every float
exactly (:mod:`vgraph.datasets.csv_tables`) and validate their input with the same rules as the
readers. This module owns the file names and column lists; it also re-exports the camera file's
functions and :class:`LogFormatError`.
"""
import contextlib
import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vgraph.datasets.camera import CameraModel
# The camera file and the CSV machinery have their own modules; their public names are part of
# this module's (callers import them from here).
from vgraph.datasets.camera_yaml import camera_to_dict, read_camera, write_camera  # noqa: F401
from vgraph.datasets.csv_tables import (LogFormatError, RowLocator, check_finite, check_increasing,
                                        check_int, check_range, extra_names, read_csv,
                                        read_numeric_csv, require_columns, scan_csv, to_float,
                                        to_int, try_float, write_csv, writer_locator)
from vgraph.datasets.status import Status

CAMERA_FILE = "camera.yaml"
TRACKS_FILE = "tracks.csv"
TRUTH_FILE = "truth.csv"
ESTIMATES_FILE = "estimates.csv"
FRAMES_FILE = "frames.csv"
#: Folder of a log's camera images.
FRAMES_DIR = "frames"

#: Required columns of ``tracks.csv``, in file order.
TRACK_COLUMNS = ("frame", "t_s", "track_id", "x_px", "y_px")
#: Required columns of ``truth.csv``, in file order.
TRUTH_COLUMNS = ("t_s", "p_rad_s", "q_rad_s", "r_rad_s")
#: Wind-angle columns of ``truth.csv``: written by the simulator, absent from gyro-only truth
#: (e.g. an imported EuRoC recording); checked like the required columns when present.
TRUTH_WIND_COLUMNS = ("alpha_rad", "beta_rad")
#: Translation-direction columns of ``truth.csv`` (optional, e.g. an imported EuRoC recording's
#: ground truth): the unit vector of the body-frame velocity in body axes; empty (NaN) where
#: unknown. ``vgraph evaluate`` scores the estimates' direction against them where present.
TRUTH_DIRECTION_COLUMNS = ("vel_dir_x_body", "vel_dir_y_body", "vel_dir_z_body")
#: NED position columns of a simulated ``truth.csv``, m (ground at ``down = 0``).
TRUTH_POSITION_COLUMNS = ("north_m", "east_m", "down_m")
#: Attitude columns of a simulated ``truth.csv``: Euler 3-2-1 from NED to body, rad
#: (:func:`vgraph.factors.frames.rotation_ned_from_body`).
TRUTH_EULER_COLUMNS = ("phi_rad", "theta_rad", "psi_rad")
#: Estimate value columns of ``estimates.csv`` (NaN allowed when status is not ok).
ESTIMATE_VALUE_COLUMNS = ("p_rad_s", "q_rad_s", "r_rad_s", "alpha_rad", "beta_rad")
#: Optional standard-deviation columns of ``estimates.csv`` (NaN where a method gives none).
ESTIMATE_SIGMA_COLUMNS = ("sigma_p_rad_s", "sigma_q_rad_s", "sigma_r_rad_s",
                          "sigma_alpha_rad", "sigma_beta_rad")
#: Column order ``write_estimates`` uses for the columns it knows.
ESTIMATE_FILE_COLUMNS = (("t_s",) + ESTIMATE_VALUE_COLUMNS + ESTIMATE_SIGMA_COLUMNS
                         + ("n_features", "status"))

#: Columns of ``frames.csv``, in file order: frame number, time (s), image file relative to the
#: log directory.
FRAME_COLUMNS = ("frame", "t_s", "file")

# Plausible ranges. Readers (and writers, which use the same rules) reject values outside them
# naming file, line and column: an absurd value (1e308, a time in ns) would otherwise overflow
# or mislead later arithmetic far from the file. The bounds are generous on purpose.
#: Largest frame number (30 years at 1 kHz).
MAX_FRAME = 10 ** 12
#: Largest track_id: ids are int64.
MAX_TRACK_ID = 2 ** 63 - 1
#: Largest |t_s|, s (about 30 years).
MAX_ABS_TIME_S = 1e9
#: Largest |x_px|, |y_px|, pixels.
MAX_ABS_PIXEL = 1e7
#: Largest |body rate| (truth, estimates), rad/s (about 1600 revolutions per second).
MAX_ABS_RATE_RAD_S = 1e4
#: Largest |alpha|, |beta| (truth, estimates), rad.
MAX_ABS_ANGLE_RAD = 1e3
#: Largest finite sigma in ``estimates.csv``; +inf (no information) is allowed. Huge because an
#: ill-conditioned frame may honestly give a huge sigma; its square must stay finite.
MAX_SIGMA = 1e100
#: Plausible time per frame step in ``tracks.csv``, s: (t_s difference) / (frame difference)
#: between consecutive frames must lie in [MIN_FRAME_INTERVAL_S, MAX_FRAME_INTERVAL_S]
#: (10 kHz to 0.1 Hz); outside it t_s is most likely in the wrong unit.
MIN_FRAME_INTERVAL_S = 1e-4
MAX_FRAME_INTERVAL_S = 10.0

_RANGE = {"t_s": (MAX_ABS_TIME_S, "s"), "x_px": (MAX_ABS_PIXEL, "px"),
          "y_px": (MAX_ABS_PIXEL, "px"), "p_rad_s": (MAX_ABS_RATE_RAD_S, "rad/s"),
          "q_rad_s": (MAX_ABS_RATE_RAD_S, "rad/s"), "r_rad_s": (MAX_ABS_RATE_RAD_S, "rad/s"),
          "alpha_rad": (MAX_ABS_ANGLE_RAD, "rad"), "beta_rad": (MAX_ABS_ANGLE_RAD, "rad")}


def _check_range(where, name, x, allow=None):
    """:func:`check_range` of a known column with its bound; rows where ``allow`` are skipped."""
    limit, unit = _RANGE[name]
    check_range(where, name, x if allow is None else np.where(allow, np.nan, x), limit, unit)


#: Rows per block of the checks that compare neighbouring rows (their temporaries stay a few
#: MB however long the log).
CHECK_BLOCK_ROWS = 1 << 18


def _blocks(n, size=None):
    """``(start, stop)`` of consecutive row blocks covering ``range(n)``."""
    size = CHECK_BLOCK_ROWS if size is None else size
    return [(s, min(n, s + size)) for s in range(0, n, size)]


def check_frame_intervals(where, frame, t):
    """Reject time per frame step outside the plausible range (frames sorted, times checked).

    Parameters
    ----------
    where : callable
        Row index -> location text.
    frame, t : array, shape (N,)
        Frame numbers (sorted) and times of the rows.
    """
    frame, t = np.asarray(frame), np.asarray(t)
    for s, e in _blocks(len(frame) - 1):
        # rows s .. e against rows s + 1 .. e + 1
        step = s + np.flatnonzero(frame[s + 1:e + 1] > frame[s:e])
        if not len(step):
            continue
        dt = (t[step + 1] - t[step]) / (frame[step + 1] - frame[step])
        bad = (dt < MIN_FRAME_INTERVAL_S) | (dt > MAX_FRAME_INTERVAL_S)
        if bad.any():
            k = int(np.argmax(bad))
            i = int(step[k]) + 1
            raise ValueError(f"{where(i)}: frame {frame[i]} at t_s {float(t[i])!r} is "
                             f"{float(dt[k]):.3g} s per frame after frame {frame[i - 1]} at t_s "
                             f"{float(t[i - 1])!r}; frame intervals must lie in "
                             f"[{MIN_FRAME_INTERVAL_S:g}, {MAX_FRAME_INTERVAL_S:g}] s: give t_s "
                             "in seconds")


_STATUS_WORD = re.compile(r"^[A-Za-z0-9_\-]+$")


@dataclass
class FlightLog:
    """One flight log in memory.

    Attributes
    ----------
    path : str or None
        Log directory, or None for a log made in memory.
    camera : CameraModel
    tracks : dict of str -> array, shape (N,)
        ``frame`` (int), ``t_s``, ``track_id`` (int), ``x_px``, ``y_px``, sorted by frame.
    truth : dict of str -> array, shape (M,), or None
        At least ``t_s`` and the five truth quantities, SI units.
    """

    path: str | None
    camera: CameraModel
    tracks: dict
    truth: dict | None = None


# --------------------------------------------------------------------------------------------
# Validation shared by readers and writers


def _check_order(where, frame, t):
    """Frames sorted, one time per frame, time increasing with frame: the first row breaking
    each rule, the rules in this order, compared block by block."""
    first = [None, None, None]  # not sorted, two times, time not increasing
    for s, e in _blocks(len(frame) - 1):
        df = frame[s + 1:e + 1] - frame[s:e]
        dt = t[s + 1:e + 1] - t[s:e]
        for c, bad in enumerate((df < 0, (df == 0) & (dt != 0), (df > 0) & (dt <= 0))):
            if first[c] is None and bad.any():
                first[c] = s + 1 + int(np.argmax(bad))
        if first[0] is not None:
            break  # nothing later outranks it
    i = first[0]
    if i is not None:
        raise LogFormatError(f"{where(i)}: frames not sorted: frame {frame[i]} after "
                             f"{frame[i - 1]}")
    i = first[1]
    if i is not None:
        raise LogFormatError(f"{where(i)}: frame {frame[i]} has two times, t_s "
                             f"{float(t[i])!r} and {float(t[i - 1])!r}")
    i = first[2]
    if i is not None:
        what = "time going backwards" if t[i] < t[i - 1] else "repeated time"
        raise LogFormatError(f"{where(i)}: {what}: frame {frame[i]} at t_s "
                             f"{float(t[i])!r}, frame {frame[i - 1]} at t_s "
                             f"{float(t[i - 1])!r}")


def _check_duplicates(where, frame, track_id):
    """No (frame, track_id) twice (frames sorted): the earliest second observation, searched in
    blocks of whole frames, so that a pair never straddles two blocks."""
    n, s = len(frame), 0
    while s < n:
        e = min(n, s + CHECK_BLOCK_ROWS)
        e = int(np.searchsorted(frame, frame[e - 1], side="right"))  # the block's last frame whole
        f, tid = frame[s:e], track_id[s:e]
        order = np.lexsort((tid, f))
        same = (np.diff(f[order]) == 0) & (np.diff(tid[order]) == 0)
        if same.any():
            k = np.flatnonzero(same)
            i = s + int(np.maximum(order[k], order[k + 1]).min())
            raise LogFormatError(f"{where(i)}: duplicate observation of track_id {track_id[i]} "
                                 f"in frame {frame[i]}")
        s = e


def _validate_tracks(where, cols):
    """Checked tracks table from float/int column arrays."""
    frame = check_int(where, "frame", cols["frame"], hi=MAX_FRAME)
    track_id = check_int(where, "track_id", cols["track_id"], hi=MAX_TRACK_ID)
    t = np.asarray(cols["t_s"], dtype=float)
    x = np.asarray(cols["x_px"], dtype=float)
    y = np.asarray(cols["y_px"], dtype=float)
    for name, v in (("t_s", t), ("x_px", x), ("y_px", y)):
        check_finite(where, name, v)
        _check_range(where, name, v)
    if len(frame):
        _check_order(where, frame, t)
        try:
            check_frame_intervals(where, frame, t)
        except ValueError as exc:
            raise LogFormatError(str(exc)) from None
        _check_duplicates(where, frame, track_id)
    out = {"frame": frame, "t_s": t, "track_id": track_id, "x_px": x, "y_px": y}
    return out


def _truth_columns(table):
    return TRUTH_COLUMNS + tuple(c for c in TRUTH_WIND_COLUMNS if c in table)


def _validate_truth(where, cols):
    out = {}
    for name in _truth_columns(cols):
        out[name] = np.asarray(cols[name], dtype=float)
        check_finite(where, name, out[name])
        _check_range(where, name, out[name])
    check_increasing(where, "t_s", out["t_s"])
    return out


def _validate_estimates(where, cols):
    status = np.array([str(s) for s in np.asarray(cols["status"]).tolist()], dtype=object)
    for i, s in enumerate(status):
        if not _STATUS_WORD.match(s):
            raise LogFormatError(f"{where(i)}: status {s!r} is not a word")
    ok = status == Status.OK
    out = {"t_s": np.asarray(cols["t_s"], dtype=float)}
    check_finite(where, "t_s", out["t_s"])
    _check_range(where, "t_s", out["t_s"])
    check_increasing(where, "t_s", out["t_s"])
    for name in ESTIMATE_VALUE_COLUMNS:
        out[name] = np.asarray(cols[name], dtype=float)
        check_finite(where, name, out[name], allow=~ok)
        # Only ok rows carry estimates; the others may hold whatever a failed solve left.
        _check_range(where, name, out[name], allow=~ok)
    for name in ESTIMATE_SIGMA_COLUMNS:
        if name in cols:
            s = np.asarray(cols[name], dtype=float)
            # NaN (empty): the method gives no sigma; +inf: the data carry no information
            check_finite(where, name, s, allow=np.isnan(s) | (s == np.inf))
            bad = s < 0
            if bad.any():
                i = int(np.argmax(bad))
                raise LogFormatError(f"{where(i)}: negative {name} {float(s[i])!r}")
            check_range(where, name, s, MAX_SIGMA, "(+inf allowed)")
            out[name] = s
    if "n_features" in cols:
        out["n_features"] = check_int(where, "n_features", cols["n_features"], hi=2 ** 31 - 1)
    out["status"] = status
    return out


# --------------------------------------------------------------------------------------------
# Tracks, truth, estimates


def read_tracks(path):
    """Read ``tracks.csv``.

    Returns
    -------
    tracks : dict of str -> array, shape (N,)
        ``frame`` (int64), ``t_s`` (s), ``track_id`` (int64), ``x_px``, ``y_px`` (distorted
        pixels, OpenCV convention); extra columns as float (or str) arrays.

    Raises
    ------
    LogFormatError
        Missing file or columns, non-numeric or non-finite values, negative or non-integer
        frame/track_id, frame above :data:`MAX_FRAME`, values outside the plausible ranges
        (``MAX_ABS_*``), frames not sorted, time going backwards, a time per frame step outside
        [:data:`MIN_FRAME_INTERVAL_S`, :data:`MAX_FRAME_INTERVAL_S`], duplicate
        (frame, track_id).
    """
    path = os.fspath(path)
    scan = scan_csv(path)
    if scan.plain and sorted(scan.header) == sorted(TRACK_COLUMNS):
        # The usual file: read in chunks into arrays, never holding the text (memory about the
        # file's size, docs/tuning.md#long-logs).
        num, where = read_numeric_csv(path, scan, _TRACK_CONVERSIONS)
        return _validate_tracks(where, num)
    # Quotes, extra columns, missing ones: the general reader, the whole file at once.
    header, cols, lines = read_csv(path, exact=("frame", "track_id"))
    where = RowLocator(path, lines)
    require_columns(where, header, TRACK_COLUMNS)
    num = {c: to_float(where, c, cols[c]) for c in ("t_s", "x_px", "y_px")}
    # Integers exactly: a float round trip merges ids above 2^53 and wraps ids above 2^63.
    num["frame"] = to_int(where, "frame", cols["frame"], MAX_FRAME)
    num["track_id"] = to_int(where, "track_id", cols["track_id"], MAX_TRACK_ID)
    out = _validate_tracks(where, num)
    for c in extra_names(cols, TRACK_COLUMNS):
        out[c] = try_float(cols[c])
    return out


#: ``tracks.csv``'s columns in the order their values are checked (the general reader's).
_TRACK_CONVERSIONS = (("t_s", "float", None), ("x_px", "float", None), ("y_px", "float", None),
                      ("frame", "int", MAX_FRAME), ("track_id", "int", MAX_TRACK_ID))


def write_tracks(path, tracks):
    """Write a tracks table (see :func:`read_tracks`) to ``path``; extra columns follow."""
    path = os.fspath(path)
    where = writer_locator(path, tracks, TRACK_COLUMNS)
    checked = _validate_tracks(where, tracks)
    table = {**tracks, **checked}
    write_csv(path, list(TRACK_COLUMNS) + extra_names(tracks, TRACK_COLUMNS), table)


def read_truth(path):
    """Read ``truth.csv``.

    Returns
    -------
    truth : dict of str -> array, shape (M,)
        ``t_s`` (strictly increasing), ``p_rad_s``, ``q_rad_s``, ``r_rad_s`` (body rates),
        ``alpha_rad``, ``beta_rad`` where present (gyro-only truth has none), plus every extra
        column (float if numeric, else str).
    """
    path = os.fspath(path)
    header, cols, lines = read_csv(path)
    where = RowLocator(path, lines)
    require_columns(where, header, TRUTH_COLUMNS)
    known = _truth_columns(cols)
    out = _validate_truth(where, {c: to_float(where, c, cols[c]) for c in known})
    for c in extra_names(cols, known):
        out[c] = try_float(cols[c])
    return out


def write_truth(path, truth):
    """Write a truth table (see :func:`read_truth`); required columns first, then extras."""
    path = os.fspath(path)
    where = writer_locator(path, truth, TRUTH_COLUMNS)
    table = {**truth, **_validate_truth(where, truth)}
    known = _truth_columns(truth)
    write_csv(path, list(known) + extra_names(truth, known), table)


def read_estimates(path):
    """Read ``estimates.csv``.

    Returns
    -------
    estimates : dict of str -> array, shape (K,)
        ``t_s``; ``p_rad_s``, ``q_rad_s``, ``r_rad_s``, ``alpha_rad``, ``beta_rad`` (NaN
        allowed only where status is not ok); the ``sigma_*`` and ``n_features`` columns when
        present; ``status`` (object array of str); extra columns.
    """
    path = os.fspath(path)
    # Small files with a word column: the csv-module path keeps every value as written.
    header, cols, lines = read_csv(path, fast=False)
    where = RowLocator(path, lines)
    require_columns(where, header, ("t_s",) + ESTIMATE_VALUE_COLUMNS + ("status",))
    num = {"t_s": to_float(where, "t_s", cols["t_s"]), "status": cols["status"]}
    for c in ESTIMATE_VALUE_COLUMNS + ESTIMATE_SIGMA_COLUMNS:
        if c in cols:
            num[c] = to_float(where, c, cols[c], empty_is_nan=True)
    if "n_features" in cols:
        num["n_features"] = to_int(where, "n_features", cols["n_features"], 2 ** 31 - 1)
    out = _validate_estimates(where, num)
    for c in extra_names(cols, ESTIMATE_FILE_COLUMNS):
        out[c] = try_float(cols[c])
    return out


def write_estimates(path, estimates):
    """Write an estimates table (e.g. from :func:`vgraph.results.estimates_to_columns`)."""
    path = os.fspath(path)
    where = writer_locator(path, estimates, ("t_s",) + ESTIMATE_VALUE_COLUMNS + ("status",))
    table = {**estimates, **_validate_estimates(where, estimates)}
    names = [c for c in ESTIMATE_FILE_COLUMNS if c in estimates]
    write_csv(path, names + extra_names(estimates, ESTIMATE_FILE_COLUMNS), table)


# --------------------------------------------------------------------------------------------
# Frames (camera images)


def _frame_files(where, files):
    """File names of a frames table as an object array of non-empty str."""
    out = np.array([str(f).strip() for f in np.asarray(files, dtype=object).tolist()],
                   dtype=object)
    for i, f in enumerate(out):
        if not f:
            raise LogFormatError(f"{where(i)}: empty file name")
    return out


def _validate_frames(where, cols, check_order=True):
    """Checked frames table; ``check_order`` also demands strictly increasing frames and times."""
    frame = check_int(where, "frame", cols["frame"], hi=MAX_FRAME)
    t = np.asarray(cols["t_s"], dtype=float)
    check_finite(where, "t_s", t)
    _check_range(where, "t_s", t)
    files = _frame_files(where, cols["file"])
    if check_order:
        for name, x in (("frame", frame), ("t_s", t)):
            bad = np.diff(x) <= 0
            if bad.any():
                i = int(np.argmax(bad)) + 1
                raise LogFormatError(f"{where(i)}: {name} must be strictly increasing, got "
                                     f"{x[i]!r} after {x[i - 1]!r}")
    return {"frame": frame, "t_s": t, "file": files}


def frame_file(k, suffix=".png"):
    """Path of image ``k`` relative to the log directory: ``frames/000042.png`` for 42."""
    return f"{FRAMES_DIR}/{k:06d}{suffix}"


def read_frames(path):
    """Read ``frames.csv``, the index of a log's camera images.

    Parameters
    ----------
    path : str or path

    Returns
    -------
    frames : dict of str -> array, shape (F,)
        ``frame`` (int64, strictly increasing), ``t_s`` (s, strictly increasing), ``file``
        (object array of str, as written: relative to the directory of ``path``).

    Raises
    ------
    LogFormatError
        Missing file, wrong header, no rows, wrong field counts, non-numeric or non-finite
        values, negative or non-integer frame, empty file name, frames or times not strictly
        increasing.
    """
    path = os.fspath(path)
    # A word column: the csv-module path keeps every value as written.
    header, cols, lines = read_csv(path, fast=False)
    where = RowLocator(path, lines)
    if header != list(FRAME_COLUMNS):
        raise LogFormatError(f"{where.header()}: header must be {','.join(FRAME_COLUMNS)}, "
                             f"got {','.join(header)}")
    if len(lines) == 0:
        raise LogFormatError(f"{path}: no frames")
    num = {"frame": to_int(where, "frame", cols["frame"], MAX_FRAME),
           "t_s": to_float(where, "t_s", cols["t_s"]), "file": cols["file"]}
    return _validate_frames(where, num)


def write_frames(path, frames):
    """Write a frames table (see :func:`read_frames`) as ``frames.csv``.

    The writer checks what a well-formed file needs (the three columns of one length, integer
    frames >= 0, finite times, non-empty file names without commas, quotes or newlines); order
    is checked by :func:`read_frames`, so a log with out-of-order frames can be written and is
    then rejected on reading, naming the line.

    Parameters
    ----------
    path : str or path
    frames : dict
        ``frame`` (int), ``t_s`` (s), ``file`` (str, relative to the file's directory).
    """
    path = os.fspath(path)
    where = writer_locator(path, frames, FRAME_COLUMNS)
    checked = _validate_frames(where, frames, check_order=False)
    write_csv(path, list(FRAME_COLUMNS), checked)


# --------------------------------------------------------------------------------------------
# Whole logs


def read_log(directory):
    """Read a log directory: ``camera.yaml``, ``tracks.csv`` and, if present, ``truth.csv``.

    Returns
    -------
    FlightLog
    """
    directory = os.fspath(directory)
    if not os.path.isdir(directory):
        raise LogFormatError(f"{directory}: missing log directory")
    camera = read_camera(os.path.join(directory, CAMERA_FILE))
    tracks = read_tracks(os.path.join(directory, TRACKS_FILE))
    truth_path = os.path.join(directory, TRUTH_FILE)
    truth = read_truth(truth_path) if os.path.exists(truth_path) else None
    return FlightLog(path=directory, camera=camera, tracks=tracks, truth=truth)


def write_log(directory, camera, tracks=None, truth=None):
    """Write a log directory (created if needed).

    Parameters
    ----------
    directory : str or path
    camera : CameraModel or FlightLog
        A :class:`FlightLog` (e.g. from :func:`vgraph.datasets.synthetic.make_synthetic_log`) writes
        its camera, tracks and truth; ``tracks`` and ``truth`` must then be omitted.
    tracks : dict, see :func:`read_tracks`
    truth : dict or None, see :func:`read_truth`
        None writes no ``truth.csv`` (an existing one is left in place).
    """
    if isinstance(camera, FlightLog):
        if tracks is not None or truth is not None:
            raise TypeError("write_log(directory, log) takes no tracks/truth arguments")
        camera, tracks, truth = camera.camera, camera.tracks, camera.truth
    if tracks is None:
        raise TypeError("write_log needs tracks")
    directory = os.fspath(directory)
    os.makedirs(directory, exist_ok=True)
    write_camera(os.path.join(directory, CAMERA_FILE), camera)
    write_tracks(os.path.join(directory, TRACKS_FILE), tracks)
    if truth is not None:
        write_truth(os.path.join(directory, TRUTH_FILE), truth)


# --------------------------------------------------------------------------------------------
# Guarding outputs: nothing written onto a log's inputs, nothing stale left behind

#: Files the tracker writes next to ``tracks.csv`` (the simulator's exact tracks moved aside, and
#: the record of the tracker's own output).
EXACT_TRACKS_FILE = "tracks_exact.csv"
TRACKER_RECORD_FILE = "tracks_tracker.txt"
#: Every file a log directory may hold besides ``frames/``.
LOG_FILES = (CAMERA_FILE, TRACKS_FILE, TRUTH_FILE, FRAMES_FILE, ESTIMATES_FILE,
             EXACT_TRACKS_FILE, TRACKER_RECORD_FILE)
_FRAME_IMAGE = re.compile(r"^\d{6}\.[A-Za-z0-9]+$")


def _is_estimates_file(path):
    """True if ``path``'s header line is one :func:`write_estimates` writes."""
    try:
        with open(path, encoding="utf-8", newline="") as f:
            first = f.readline(64 * 1024)
    except (OSError, UnicodeDecodeError):
        return False
    header = [h.strip() for h in first.rstrip("\r\n").split(",")]
    required = ("t_s",) + ESTIMATE_VALUE_COLUMNS + ("status",)
    return bool(header) and header[0] == "t_s" and all(c in header for c in required)


def check_estimates_output(path, log_dir, force=False):
    """Refuse, before any work, an estimates output that would destroy something.

    Parameters
    ----------
    path : path
        Where the estimates are to be written.
    log_dir : path
        The log they are estimated from.
    force : bool
        Overwrite an existing file even if it is not an estimates file.

    Raises
    ------
    LogFormatError
        ``log_dir`` is not a directory.
    ValueError
        ``path`` is one of the log's inputs (compared after resolving ``.``, ``..`` and links)
        or lies under its ``frames/``.
    FileExistsError
        ``path`` holds a file that is not an estimates file, and not ``force``.
    OSError
        ``path`` could not be written (see :func:`~vgraph.datasets.csv_tables.check_output_file`).
    """
    from vgraph.datasets.csv_tables import check_output_file

    path = os.fspath(path)
    if not os.path.isdir(log_dir):
        raise LogFormatError(f"{os.fspath(log_dir)}: missing log directory")
    target = os.path.realpath(path)
    log_real = os.path.realpath(os.fspath(log_dir))
    inputs = [os.path.join(log_real, n) for n in LOG_FILES if n != ESTIMATES_FILE]
    frames_dir = os.path.join(log_real, FRAMES_DIR)
    # realpath catches ./, .. and symlinks; samefile also catches a hard link to an input.
    same = os.path.exists(target) and any(os.path.exists(i) and os.path.samefile(target, i)
                                          for i in inputs)
    if same or target in inputs or target == frames_dir or target.startswith(frames_dir + os.sep):
        which = next((os.path.basename(i) for i in inputs if os.path.exists(i) and
                      os.path.exists(target) and os.path.samefile(target, i)),
                     os.path.relpath(target, log_real))
        raise ValueError(f"{path}: is one of the log's own files ({which}); write the estimates "
                         f"elsewhere, e.g. {os.path.join(os.fspath(log_dir), ESTIMATES_FILE)}")
    check_output_file(path)
    if os.path.lexists(path) and not force and not _is_estimates_file(path):
        raise FileExistsError(f"{path}: exists and is not an estimates file; use --force to "
                              "overwrite it, or choose another name")


def _log_contents(directory):
    """Names in ``directory`` that belong to a log, or ValueError naming those that do not."""
    names = sorted(os.listdir(directory))
    foreign = [n for n in names if n not in LOG_FILES and n != FRAMES_DIR]
    frames_dir = os.path.join(directory, FRAMES_DIR)
    if FRAMES_DIR in names:
        if os.path.islink(frames_dir) or not os.path.isdir(frames_dir):
            foreign.append(FRAMES_DIR)
        else:
            foreign += [f"{FRAMES_DIR}/{n}" for n in sorted(os.listdir(frames_dir))
                        if not _FRAME_IMAGE.match(n)
                        or (os.path.isdir(os.path.join(frames_dir, n))
                            and not os.path.islink(os.path.join(frames_dir, n)))]
    for n in names:
        if n in LOG_FILES and os.path.isdir(os.path.join(directory, n)) \
                and not os.path.islink(os.path.join(directory, n)):
            foreign.append(n)
    if foreign:
        shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
        raise ValueError(f"{directory}: holds files that are not a log's ({shown}); "
                         "choose an empty or new directory")
    return names


def check_log_directory(directory, force=False):
    """Refuse, before any work, a log directory that cannot or should not be written.

    Parameters
    ----------
    directory : path
        Log directory about to be written: new, empty, or (with ``force``) an old log.
    force : bool
        Accept an existing log, to be cleared by :func:`clear_log_directory`.

    Raises
    ------
    ValueError
        ``directory`` holds files that are not a log's (even with ``force``).
    FileExistsError
        ``directory`` is a non-empty log and not ``force``; or it is a file.
    OSError
        It, or the nearest existing folder above it, is not writable.
    """
    directory = os.fspath(directory)
    if os.path.lexists(directory) and not os.path.isdir(directory):
        raise FileExistsError(f"{directory}: exists and is not a directory; choose a new "
                              "directory for the log")
    existing = directory
    while not os.path.isdir(existing):
        parent = os.path.dirname(os.path.abspath(existing))
        if parent == os.path.abspath(existing):
            break
        existing = parent
    if not os.access(existing, os.W_OK | os.X_OK):
        raise PermissionError(f"{directory}: {existing} is not writable; choose a writable "
                              "location")
    if os.path.isdir(directory):
        names = _log_contents(directory)
        if names and not force:
            raise FileExistsError(f"{directory}: is not empty (holds {', '.join(names)}); use "
                                  "--force to replace that log, or choose a new directory")


def clear_log_directory(directory):
    """Remove an old log's files and ``frames/`` so nothing stale outlives a rewrite.

    Only a log's known files and frame images are removed (see :func:`check_log_directory`,
    which this repeats); the directory is created if it does not exist.
    """
    directory = os.fspath(directory)
    os.makedirs(directory, exist_ok=True)
    for name in _log_contents(directory):
        path = os.path.join(directory, name)
        if name == FRAMES_DIR:
            for image in os.listdir(path):
                os.remove(os.path.join(path, image))
            os.rmdir(path)
        else:
            os.remove(path)


def _dir_mode():
    """Permissions of a newly created directory under the current umask."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o777 & ~umask


@contextlib.contextmanager
def staged_log(out_dir):
    """A fresh folder beside ``out_dir`` to assemble a log in, moved into place on success.

    Parameters
    ----------
    out_dir : path
        The log directory: new, empty, or an old log already accepted by
        :func:`check_log_directory` (with ``force``).

    Yields
    ------
    pathlib.Path
        An empty folder, on ``out_dir``'s file system, to write the new log's files into. Its
        parent is scratch space for the caller (removed with it).

    Notes
    -----
    On success, a new ``out_dir`` is the folder itself (renamed, with the umask's permissions);
    an existing one keeps its permissions, its old log is cleared (:func:`clear_log_directory`)
    only now, and the new files are moved in. On an exception everything staged is removed and
    ``out_dir`` is left as it was.
    """
    out_dir = Path(out_dir)
    parent = out_dir.absolute().parent
    parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.import-", dir=parent))
    try:
        log = stage / "log"
        log.mkdir()
        yield log
        if not os.path.lexists(out_dir):
            # mkdir gave it the umask's mode already; said again so that the folder published
            # is never mkdtemp's private 0700 one (the stage)
            os.chmod(log, _dir_mode())
            os.rename(log, out_dir)
        else:
            # The old log goes only now that the new one is complete.
            clear_log_directory(out_dir)
            for name in os.listdir(log):
                os.replace(log / name, out_dir / name)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
