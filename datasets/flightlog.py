"""The flight-log format: a directory of plain files that every vgraph tool reads and writes.

A log directory holds

``camera.yaml``
    ``width``, ``height`` (pixels); ``fx``, ``fy``, ``cx``, ``cy`` (pixels); optional ``distortion``
    (OpenCV order ``k1 k2 p1 p2 k3``); ``R_body_camera`` (3x3 list of rows whose columns are the
    camera's OpenCV x, y, z axes in body axes); optional ``trim_speed_m_s``.
``tracks.csv``
    Header ``frame,t_s,track_id,x_px,y_px``; one row per feature observation, sorted by frame;
    pixels in OpenCV's convention, distorted as the camera saw them.
``truth.csv`` (optional)
    At least ``t_s,p_rad_s,q_rad_s,r_rad_s,alpha_rad,beta_rad``; extra columns are kept. A
    simulated flight's truth also gives the pose of every frame (:data:`TRUTH_POSITION_COLUMNS`,
    :data:`TRUTH_EULER_COLUMNS`), from which its images are rendered.
``frames.csv`` and ``frames/`` (optional: a log with camera images)
    Header ``frame,t_s,file``; one row per image, frames and times strictly increasing, ``file``
    the image's path relative to the log directory (``frames/000000.png``, ...).
``estimates.csv`` (written by estimators)
    ``t_s``, the five estimates, optional ``sigma_*`` columns (see
    :data:`ESTIMATE_FILE_COLUMNS`), optional ``n_features``, and ``status`` (a word:
    ``ok``, or why the frame has no estimate). Estimates may be empty, NaN or inf when status is
    not ok; ``sigma_*`` may be empty or NaN in any frame.

A *table* is a dict mapping column name to a 1-D numpy array. Readers reject malformed files with
:class:`LogFormatError` naming the file, the line and the problem. Writers use the shortest
round-trip representation of every float (``repr``), so a write/read round trip is exact, and
validate their input with the same rules as the readers.
"""
import csv
import io
import math
import numbers
import os
import re
import warnings
from dataclasses import dataclass

import numpy as np
import yaml

from vgraph.datasets.camera import CameraModel
from vgraph.factors import frames
from vgraph.datasets.status import Status

CAMERA_FILE = "camera.yaml"
TRACKS_FILE = "tracks.csv"
TRUTH_FILE = "truth.csv"
ESTIMATES_FILE = "estimates.csv"
FRAMES_FILE = "frames.csv"

#: Required columns of ``tracks.csv``, in file order.
TRACK_COLUMNS = ("frame", "t_s", "track_id", "x_px", "y_px")
#: Required columns of ``truth.csv``, in file order.
TRUTH_COLUMNS = ("t_s", "p_rad_s", "q_rad_s", "r_rad_s")
#: Wind-angle columns of ``truth.csv``: written by the simulator, absent from gyro-only truth
#: (e.g. an imported EuRoC recording); checked like the required columns when present.
TRUTH_WIND_COLUMNS = ("alpha_rad", "beta_rad")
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

_CAMERA_KEYS = ("width", "height", "fx", "fy", "cx", "cy", "distortion", "R_body_camera",
                "trim_speed_m_s")
_STATUS_WORD = re.compile(r"^[A-Za-z0-9_\-]+$")


class LogFormatError(ValueError):
    """A log file is missing or malformed; the message names the file, the line and the problem."""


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
# Error locations


def _at(path, line=None):
    """``'path, line N'`` prefix of an error message."""
    return f"{path}" if line is None else f"{path}, line {line}"


class _Where:
    """Maps a row index to the text naming its place in a file."""

    def __init__(self, path, lines=None, writing=False):
        self.path = path
        self.lines = lines
        self.writing = writing

    def __call__(self, i):
        if self.writing:
            return f"{self.path}, row {int(i)} (line {int(i) + 2})"
        line = int(self.lines[i]) if self.lines is not None else int(i) + 2
        return _at(self.path, line)

    def header(self):
        return _at(self.path, 1)


# --------------------------------------------------------------------------------------------
# CSV reading


def _read_text(path):
    try:
        with open(path, newline="", encoding="utf-8") as f:
            return f.read()
    except FileNotFoundError:
        raise LogFormatError(f"{path}: missing file") from None
    except IsADirectoryError:
        raise LogFormatError(f"{path}: is a directory, expected a file") from None
    except UnicodeDecodeError as exc:
        raise LogFormatError(f"{path}: not UTF-8 text ({exc.reason})") from None


def _parse_header(path, text):
    first = text.split("\n", 1)[0].rstrip("\r")
    if not first.strip():
        raise LogFormatError(f"{_at(path, 1)}: empty file or empty header line")
    header = [h.strip() for h in next(csv.reader([first]))]
    seen = set()
    for name in header:
        if not name:
            raise LogFormatError(f"{_at(path, 1)}: empty column name in header")
        if name in seen:
            raise LogFormatError(f"{_at(path, 1)}: duplicate column {name!r} in header")
        seen.add(name)
    return header


def _fast_numeric(text, n_columns):
    """All-float columns of the body of a plain numeric CSV, or None if it is not one.

    numpy's C parser reads 600k rows in well under a second; anything unusual (quotes, blank
    lines inside, wrong field counts, words) falls back to the exact, slower csv-module path,
    which also locates the offending line.
    """
    body_start = text.find("\n")
    if body_start < 0:
        return [np.empty(0) for _ in range(n_columns)]
    body = text[body_start + 1:]
    if '"' in body or re.search(r"\n[ \t\r]*\n", body.rstrip()) or re.match(r"[ \t\r]*\n", body):
        return None
    if not body.strip():
        return [np.empty(0) for _ in range(n_columns)]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            data = np.loadtxt(io.StringIO(body), delimiter=",", dtype=float, ndmin=2,
                              comments=None)
    except ValueError:
        return None
    if data.shape[1] != n_columns:
        return None
    return [np.ascontiguousarray(data[:, j]) for j in range(n_columns)]


def _read_csv(path, fast=True):
    """Header, raw columns and line numbers of a CSV file.

    Returns
    -------
    header : list of str
    columns : dict of str -> array, shape (N,)
        float arrays where the fast numeric path applied, else arrays of str.
    lines : array, shape (N,), int
        1-based line number of each row.
    """
    text = _read_text(path)
    header = _parse_header(path, text)
    fast = _fast_numeric(text, len(header)) if fast else None
    if fast is not None:
        n = len(fast[0])
        return header, dict(zip(header, fast)), np.arange(n) + 2
    reader = csv.reader(io.StringIO(text))
    next(reader)
    rows, lines = [], []
    for row in reader:
        if not row or (len(row) == 1 and not row[0].strip()):
            continue  # blank line
        if len(row) != len(header):
            raise LogFormatError(f"{_at(path, reader.line_num)}: {len(row)} fields, "
                                 f"expected {len(header)} ({','.join(header)})")
        rows.append(row)
        lines.append(reader.line_num)
    if rows:
        cols = [np.array([s.strip() for s in c], dtype=object) for c in zip(*rows)]
    else:
        cols = [np.empty(0, dtype=object) for _ in header]
    return header, dict(zip(header, cols)), np.asarray(lines, dtype=int)


def _require_columns(where, header, required):
    missing = [c for c in required if c not in header]
    if missing:
        raise LogFormatError(f"{where.header()}: missing column(s) {', '.join(missing)} "
                             f"(header has {', '.join(header)})")


def _to_float(where, name, col, empty_is_nan=False):
    """Float array of a column, or LogFormatError at the first non-numeric value."""
    if col.dtype != object:
        return np.asarray(col, dtype=float)
    if empty_is_nan:
        col = np.where(col == "", "nan", col)
    try:
        return np.array(col.tolist(), dtype=float)
    except ValueError:
        pass
    for i, s in enumerate(col):
        try:
            float(s)
        except ValueError:
            raise LogFormatError(f"{where(i)}: non-numeric value {s!r} in column {name}") from None
    raise AssertionError("unreachable")  # pragma: no cover


def _try_float(col):
    """Float array of an extra column if every value is numeric, else the strings unchanged."""
    if col.dtype != object:
        return np.asarray(col, dtype=float)
    try:
        return np.array(col.tolist(), dtype=float)
    except ValueError:
        return col


# --------------------------------------------------------------------------------------------
# Validation shared by readers and writers


def _check_finite(where, name, x, allow=None):
    """Reject NaN/inf, except at rows where ``allow`` is True."""
    bad = ~np.isfinite(x)
    if allow is not None:
        bad &= ~allow
    if bad.any():
        i = int(np.argmax(bad))
        raise LogFormatError(f"{where(i)}: non-finite value {float(x[i])!r} in column {name}")


def _check_int(where, name, x):
    """Non-negative integer column (as floats or ints) -> int64 array."""
    x = np.asarray(x)
    if x.dtype.kind in "iu":
        xi = x.astype(np.int64)
    else:
        x = np.asarray(x, dtype=float)
        _check_finite(where, name, x)
        bad = x != np.round(x)
        if bad.any():
            i = int(np.argmax(bad))
            raise LogFormatError(f"{where(i)}: non-integer {name} {float(x[i])!r}")
        xi = x.astype(np.int64)
    bad = xi < 0
    if bad.any():
        i = int(np.argmax(bad))
        raise LogFormatError(f"{where(i)}: negative {name} {int(xi[i])}")
    return xi


def _check_increasing(where, name, t, strict=True):
    d = np.diff(t)
    bad = d <= 0 if strict else d < 0
    if bad.any():
        i = int(np.argmax(bad)) + 1
        what = "time going backwards" if d[i - 1] < 0 else "repeated time"
        raise LogFormatError(f"{where(i)}: {what}: {name} {float(t[i])!r} after "
                             f"{float(t[i - 1])!r}")


def _check_lengths(where, table, names):
    n = {c: len(np.atleast_1d(table[c])) for c in names}
    if len(set(n.values())) > 1:
        raise LogFormatError(f"{where.path}: columns have different lengths {n}")


def _validate_tracks(where, cols):
    """Checked tracks table from float/int column arrays."""
    frame = _check_int(where, "frame", cols["frame"])
    track_id = _check_int(where, "track_id", cols["track_id"])
    t = np.asarray(cols["t_s"], dtype=float)
    x = np.asarray(cols["x_px"], dtype=float)
    y = np.asarray(cols["y_px"], dtype=float)
    for name, v in (("t_s", t), ("x_px", x), ("y_px", y)):
        _check_finite(where, name, v)
    if len(frame):
        df = np.diff(frame)
        bad = df < 0
        if bad.any():
            i = int(np.argmax(bad)) + 1
            raise LogFormatError(f"{where(i)}: frames not sorted: frame {frame[i]} after "
                                 f"{frame[i - 1]}")
        dt = np.diff(t)
        bad = (df == 0) & (dt != 0)
        if bad.any():
            i = int(np.argmax(bad)) + 1
            raise LogFormatError(f"{where(i)}: frame {frame[i]} has two times, t_s "
                                 f"{float(t[i])!r} and {float(t[i - 1])!r}")
        bad = (df > 0) & (dt <= 0)
        if bad.any():
            i = int(np.argmax(bad)) + 1
            what = "time going backwards" if dt[i - 1] < 0 else "repeated time"
            raise LogFormatError(f"{where(i)}: {what}: frame {frame[i]} at t_s "
                                 f"{float(t[i])!r}, frame {frame[i - 1]} at t_s "
                                 f"{float(t[i - 1])!r}")
        # Frames are sorted, so a duplicate pair is adjacent once sorted by track within frame.
        order = np.lexsort((track_id, frame))
        same = (np.diff(frame[order]) == 0) & (np.diff(track_id[order]) == 0)
        if same.any():
            k = np.flatnonzero(same)
            second = np.maximum(order[k], order[k + 1])
            i = int(second.min())
            raise LogFormatError(f"{where(i)}: duplicate observation of track_id {track_id[i]} "
                                 f"in frame {frame[i]}")
    out = {"frame": frame, "t_s": t, "track_id": track_id, "x_px": x, "y_px": y}
    return out


def _truth_columns(table):
    return TRUTH_COLUMNS + tuple(c for c in TRUTH_WIND_COLUMNS if c in table)


def _validate_truth(where, cols):
    out = {}
    for name in _truth_columns(cols):
        out[name] = np.asarray(cols[name], dtype=float)
        _check_finite(where, name, out[name])
    _check_increasing(where, "t_s", out["t_s"])
    return out


def _validate_estimates(where, cols):
    status = np.array([str(s) for s in np.asarray(cols["status"]).tolist()], dtype=object)
    for i, s in enumerate(status):
        if not _STATUS_WORD.match(s):
            raise LogFormatError(f"{where(i)}: status {s!r} is not a word")
    ok = status == Status.OK
    out = {"t_s": np.asarray(cols["t_s"], dtype=float)}
    _check_finite(where, "t_s", out["t_s"])
    _check_increasing(where, "t_s", out["t_s"])
    for name in ESTIMATE_VALUE_COLUMNS:
        out[name] = np.asarray(cols[name], dtype=float)
        _check_finite(where, name, out[name], allow=~ok)
    for name in ESTIMATE_SIGMA_COLUMNS:
        if name in cols:
            s = np.asarray(cols[name], dtype=float)
            # NaN (empty): the method gives no sigma; +inf: the data carry no information
            _check_finite(where, name, s, allow=np.isnan(s) | (s == np.inf))
            bad = s < 0
            if bad.any():
                i = int(np.argmax(bad))
                raise LogFormatError(f"{where(i)}: negative {name} {float(s[i])!r}")
            out[name] = s
    if "n_features" in cols:
        out["n_features"] = _check_int(where, "n_features", cols["n_features"])
    out["status"] = status
    return out


# --------------------------------------------------------------------------------------------
# CSV writing


def _format_column(x):
    """Strings of one column: ints as ints, floats by repr (exact round trip), else str."""
    a = np.asarray(x)
    if a.dtype.kind in "iub":
        return list(map(str, a.astype(np.int64).tolist()))
    if a.dtype.kind == "f":
        return list(map(repr, a.astype(float).tolist()))
    strs = list(map(str, a.tolist()))
    for s in strs:
        if any(c in s for c in ',"\n\r'):
            raise ValueError(f"value {s!r} would need CSV quoting; use a plain word")
    return strs


def _write_csv(path, names, table):
    cols = []
    for name in names:
        try:
            cols.append(_format_column(table[name]))
        except ValueError as exc:
            raise LogFormatError(f"{path}: column {name}: {exc}") from None
    text = ",".join(names) + "\n"
    if cols and cols[0]:
        text += "\n".join(map(",".join, zip(*cols))) + "\n"
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, path)  # readers never see a half-written file


def _extra_names(table, known):
    return [c for c in table if c not in known]


def _writer_where(path, table, required):
    where = _Where(path, writing=True)
    missing = [c for c in required if c not in table]
    if missing:
        raise LogFormatError(f"{path}: table lacks column(s) {', '.join(missing)}")
    _check_lengths(where, table, list(table))
    return where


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
        frame/track_id, frames not sorted, time going backwards, duplicate (frame, track_id).
    """
    path = os.fspath(path)
    header, cols, lines = _read_csv(path)
    where = _Where(path, lines)
    _require_columns(where, header, TRACK_COLUMNS)
    num = {c: _to_float(where, c, cols[c]) for c in TRACK_COLUMNS}
    out = _validate_tracks(where, num)
    for c in _extra_names(cols, TRACK_COLUMNS):
        out[c] = _try_float(cols[c])
    return out


def write_tracks(path, tracks):
    """Write a tracks table (see :func:`read_tracks`) to ``path``; extra columns follow."""
    path = os.fspath(path)
    where = _writer_where(path, tracks, TRACK_COLUMNS)
    checked = _validate_tracks(where, tracks)
    table = {**tracks, **checked}
    _write_csv(path, list(TRACK_COLUMNS) + _extra_names(tracks, TRACK_COLUMNS), table)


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
    header, cols, lines = _read_csv(path)
    where = _Where(path, lines)
    _require_columns(where, header, TRUTH_COLUMNS)
    known = _truth_columns(cols)
    out = _validate_truth(where, {c: _to_float(where, c, cols[c]) for c in known})
    for c in _extra_names(cols, known):
        out[c] = _try_float(cols[c])
    return out


def write_truth(path, truth):
    """Write a truth table (see :func:`read_truth`); required columns first, then extras."""
    path = os.fspath(path)
    where = _writer_where(path, truth, TRUTH_COLUMNS)
    table = {**truth, **_validate_truth(where, truth)}
    known = _truth_columns(truth)
    _write_csv(path, list(known) + _extra_names(truth, known), table)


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
    header, cols, lines = _read_csv(path, fast=False)
    where = _Where(path, lines)
    _require_columns(where, header, ("t_s",) + ESTIMATE_VALUE_COLUMNS + ("status",))
    num = {"t_s": _to_float(where, "t_s", cols["t_s"]), "status": cols["status"]}
    for c in ESTIMATE_VALUE_COLUMNS + ESTIMATE_SIGMA_COLUMNS:
        if c in cols:
            num[c] = _to_float(where, c, cols[c], empty_is_nan=True)
    if "n_features" in cols:
        num["n_features"] = _to_float(where, "n_features", cols["n_features"])
    out = _validate_estimates(where, num)
    for c in _extra_names(cols, ESTIMATE_FILE_COLUMNS):
        out[c] = _try_float(cols[c])
    return out


def write_estimates(path, estimates):
    """Write an estimates table (e.g. from :func:`vgraph.results.estimates_to_columns`)."""
    path = os.fspath(path)
    where = _writer_where(path, estimates, ("t_s",) + ESTIMATE_VALUE_COLUMNS + ("status",))
    table = {**estimates, **_validate_estimates(where, estimates)}
    names = [c for c in ESTIMATE_FILE_COLUMNS if c in estimates]
    _write_csv(path, names + _extra_names(estimates, ESTIMATE_FILE_COLUMNS), table)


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
    frame = _check_int(where, "frame", cols["frame"])
    t = np.asarray(cols["t_s"], dtype=float)
    _check_finite(where, "t_s", t)
    files = _frame_files(where, cols["file"])
    if check_order:
        for name, x in (("frame", frame), ("t_s", t)):
            bad = np.diff(x) <= 0
            if bad.any():
                i = int(np.argmax(bad)) + 1
                raise LogFormatError(f"{where(i)}: {name} must be strictly increasing, got "
                                     f"{x[i]!r} after {x[i - 1]!r}")
    return {"frame": frame, "t_s": t, "file": files}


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
    header, cols, lines = _read_csv(path, fast=False)
    where = _Where(path, lines)
    if header != list(FRAME_COLUMNS):
        raise LogFormatError(f"{where.header()}: header must be {','.join(FRAME_COLUMNS)}, "
                             f"got {','.join(header)}")
    if len(lines) == 0:
        raise LogFormatError(f"{path}: no frames")
    num = {"frame": _to_float(where, "frame", cols["frame"]),
           "t_s": _to_float(where, "t_s", cols["t_s"]), "file": cols["file"]}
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
    where = _writer_where(path, frames, FRAME_COLUMNS)
    checked = _validate_frames(where, frames, check_order=False)
    _write_csv(path, list(FRAME_COLUMNS), checked)


# --------------------------------------------------------------------------------------------
# Camera


def _yaml_key_lines(text):
    """1-based line of each top-level key of a YAML mapping (empty if not a mapping)."""
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return {}
    if not isinstance(node, yaml.MappingNode):
        return {}
    return {k.value: k.start_mark.line + 1 for k, _ in node.value if hasattr(k, "value")}


def _is_number(x):
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def read_camera(path):
    """Read ``camera.yaml`` into a :class:`~vgraph.datasets.camera.CameraModel`.

    Raises
    ------
    LogFormatError
        Missing file, YAML syntax error or not a mapping, missing/unknown keys, non-numeric or
        non-finite values, non-positive size or focal length, distortion not of length 5,
        ``R_body_camera`` not a 3x3 rotation, non-positive trim speed.
    """
    path = os.fspath(path)
    text = _read_text(path)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc)
        raise LogFormatError(f"{_at(path, line)}: YAML syntax error: {problem}") from None
    if not isinstance(data, dict):
        raise LogFormatError(f"{_at(path, 1)}: expected a YAML mapping of camera parameters, "
                             f"got {type(data).__name__}")
    key_line = _yaml_key_lines(text)

    def fail(key, problem):
        raise LogFormatError(f"{_at(path, key_line.get(key, 1))}: {problem}")

    for key in data:
        if key not in _CAMERA_KEYS:
            fail(key, f"unknown key {key!r} (known: {', '.join(_CAMERA_KEYS)})")
    for key in ("width", "height", "fx", "fy", "cx", "cy", "R_body_camera"):
        if key not in data:
            fail(None, f"missing key {key!r}")

    def number(key, positive=False, integer=False):
        x = data[key]
        if not _is_number(x):
            fail(key, f"{key} must be a number, got {x!r}")
        if not math.isfinite(x):
            fail(key, f"{key} must be finite, got {x!r}")
        if integer and x != int(x):
            fail(key, f"{key} must be an integer, got {x!r}")
        if positive and x <= 0:
            fail(key, f"{key} must be positive, got {x!r}")
        return int(x) if integer else float(x)

    width = number("width", positive=True, integer=True)
    height = number("height", positive=True, integer=True)
    fx, fy = number("fx", positive=True), number("fy", positive=True)
    cx, cy = number("cx"), number("cy")

    dist = data.get("distortion")
    if dist is None:
        dist = [0.0] * 5
    if not isinstance(dist, list) or len(dist) != 5:
        fail("distortion", f"distortion must be a list of 5 numbers (k1 k2 p1 p2 k3), "
                           f"got {dist!r}")
    if not all(_is_number(d) and math.isfinite(d) for d in dist):
        fail("distortion", f"distortion must hold finite numbers, got {dist!r}")

    R = data["R_body_camera"]
    if (not isinstance(R, list) or len(R) != 3
            or not all(isinstance(row, list) and len(row) == 3 for row in R)
            or not all(_is_number(x) for row in R for x in row)):
        fail("R_body_camera", f"R_body_camera must be a 3x3 list of rows of numbers, got {R!r}")
    R = np.array(R, dtype=float)
    if not frames.is_rotation(R):
        dev = (float(np.abs(R.T @ R - np.eye(3)).max()) if np.all(np.isfinite(R))
               else float("nan"))
        fail("R_body_camera", f"R_body_camera is not a rotation (max |R^T R - I| = {dev:.3g}, "
                              f"det = {np.linalg.det(R) if np.all(np.isfinite(R)) else 'nan'}); "
                              "give at least 7 significant digits")

    trim = data.get("trim_speed_m_s")
    if trim is not None:
        trim = number("trim_speed_m_s", positive=True)
    return CameraModel(width=width, height=height, fx=fx, fy=fy, cx=cx, cy=cy,
                       R_body_camera=R, distortion=np.array(dist, dtype=float),
                       trim_speed_m_s=trim)


def camera_to_dict(camera):
    """Plain-Python mapping of a camera as stored in ``camera.yaml``."""
    d = {
        "width": int(camera.width), "height": int(camera.height),
        "fx": float(camera.fx), "fy": float(camera.fy),
        "cx": float(camera.cx), "cy": float(camera.cy),
        "distortion": [float(x) for x in np.asarray(camera.distortion, dtype=float).ravel()],
        "R_body_camera": [[float(x) for x in row]
                          for row in np.asarray(camera.R_body_camera, dtype=float)],
    }
    if camera.trim_speed_m_s is not None:
        d["trim_speed_m_s"] = float(camera.trim_speed_m_s)
    return d


def write_camera(path, camera):
    """Write a :class:`~vgraph.datasets.camera.CameraModel` to ``camera.yaml`` (exact floats)."""
    path = os.fspath(path)
    # PyYAML writes floats with repr, so the values read back are bit-identical.
    text = yaml.safe_dump(camera_to_dict(camera), sort_keys=False, default_flow_style=None)
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
    # Validate what was written, so a bad camera never reaches disk as a valid-looking file.
    try:
        read_camera(tmp)
    except LogFormatError as exc:
        os.remove(tmp)
        raise LogFormatError(str(exc).replace(tmp, path)) from None
    os.replace(tmp, path)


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
