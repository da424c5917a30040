"""CSV tables of the log format: reading, number parsing, checks, writing with atomic replace.

A *table* is a dict mapping column name to a 1-D numpy array. Readers and checks raise
:class:`LogFormatError` naming the file, the line (or, when writing, the row) and the problem.
Writers use the shortest round-trip representation of every float (``repr``), so a write/read
round trip is exact, and replace files atomically, so readers never see a half-written file.
The file kinds themselves (columns, rules) are in :mod:`vgraph.datasets.flightlog`.
"""
import csv
import io
import math
import os
import re
import stat
import tempfile
import warnings

import numpy as np


class LogFormatError(ValueError):
    """A log file is missing or malformed; the message names the file, the line and the problem."""


# --------------------------------------------------------------------------------------------
# Error locations


def location(path, line=None):
    """``'path, line N'`` (or ``'path'`` without a line): the prefix of an error message."""
    return f"{path}" if line is None else f"{path}, line {line}"


class RowLocator:
    """Maps a row index to the text naming its place in a file (``'path, line N'``).

    Parameters
    ----------
    path : str
    lines : array, shape (N,), int, optional
        1-based line of each row as read; default: row ``i`` on line ``i + 2``.
    writing : bool
        Name rows of a table being written (``'path, row i (line i + 2)'``).
    """

    def __init__(self, path, lines=None, writing=False):
        self.path = path
        self.lines = lines
        self.writing = writing

    def __call__(self, i):
        if self.writing:
            return f"{self.path}, row {int(i)} (line {int(i) + 2})"
        line = int(self.lines[i]) if self.lines is not None else int(i) + 2
        return location(self.path, line)

    def header(self):
        """The header line's place."""
        return location(self.path, 1)


# --------------------------------------------------------------------------------------------
# Reading


#: Largest file a reader reads, bytes (1 GiB: a 10-million-row ``tracks.csv`` is ~0.5 GB);
#: larger files, and anything that is not a regular file (``/dev/zero``, a FIFO), are refused
#: rather than read into memory.
MAX_FILE_BYTES = 1 << 30


def read_text(path, max_bytes=None):
    """The whole file as UTF-8 text (a leading BOM dropped), or LogFormatError.

    Raises
    ------
    LogFormatError
        Missing, a directory, not a regular file, larger than ``max_bytes`` (default
        :data:`MAX_FILE_BYTES`), not UTF-8.
    """
    limit = MAX_FILE_BYTES if max_bytes is None else max_bytes
    try:
        f = open(path, "rb")
    except FileNotFoundError:
        raise LogFormatError(f"{path}: missing file") from None
    except IsADirectoryError:
        raise LogFormatError(f"{path}: is a directory, expected a file") from None
    with f:
        st = os.fstat(f.fileno())
        if stat.S_ISDIR(st.st_mode):
            raise LogFormatError(f"{path}: is a directory, expected a file")
        if not stat.S_ISREG(st.st_mode):
            raise LogFormatError(f"{path}: not a regular file (a device, pipe or socket); "
                                 "give a plain file")
        if st.st_size > limit:
            raise LogFormatError(f"{path}: file of {st.st_size} bytes exceeds the limit of "
                                 f"{limit} bytes; split it")
        # Read at most one byte past the limit: a file growing while read stays bounded.
        data = f.read(limit + 1)
    if len(data) > limit:
        raise LogFormatError(f"{path}: file exceeds the limit of {limit} bytes; split it")
    try:
        # utf-8-sig: spreadsheet programs start CSV files with a byte-order mark.
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise LogFormatError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start}); "
                             "save it as UTF-8") from None
    # As open(newline=""): keep line ends as written (the csv module handles them).
    return text


def _parse_header(path, text):
    """Column names of the header line, checked for empty and duplicate names."""
    first = text.split("\n", 1)[0].rstrip("\r")
    if not first.strip():
        raise LogFormatError(f"{location(path, 1)}: empty file or empty header line")
    header = [h.strip() for h in next(csv.reader([first]))]
    seen = set()
    for name in header:
        if not name:
            raise LogFormatError(f"{location(path, 1)}: empty column name in header")
        if name in seen:
            raise LogFormatError(f"{location(path, 1)}: duplicate column {name!r} in header")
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


def read_csv(path, fast=True, exact=()):
    """Header, raw columns and line numbers of a CSV file.

    Parameters
    ----------
    path : str
    fast : bool
        Try numpy's parser for an all-numeric file first.
    exact : sequence of str
        Integer columns that must be read exactly: if the fast path gives any of them a value
        a float cannot hold exactly (>= 2^53), the file is re-read as text.

    Returns
    -------
    header : list of str
    columns : dict of str -> array, shape (N,)
        float arrays where the fast numeric path applied, else arrays of str.
    lines : array, shape (N,), int
        1-based line number of each row.
    """
    text = read_text(path)
    header = _parse_header(path, text)
    fast = _fast_numeric(text, len(header)) if fast else None
    if fast is not None and any(
            len(col) and not np.all(np.abs(col) < FLOAT_EXACT_INT)
            for name, col in zip(header, fast) if name in exact):
        fast = None  # a float round trip would change the integer (or it is NaN/inf)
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
            raise LogFormatError(f"{location(path, reader.line_num)}: {len(row)} fields, "
                                 f"expected {len(header)} ({','.join(header)})")
        rows.append(row)
        lines.append(reader.line_num)
    if rows:
        cols = [np.array([s.strip() for s in c], dtype=object) for c in zip(*rows)]
    else:
        cols = [np.empty(0, dtype=object) for _ in header]
    return header, dict(zip(header, cols)), np.asarray(lines, dtype=int)


def require_columns(where, header, required):
    """LogFormatError at the header if any ``required`` column is missing."""
    missing = [c for c in required if c not in header]
    if missing:
        raise LogFormatError(f"{where.header()}: missing column(s) {', '.join(missing)} "
                             f"(header has {', '.join(header)})")


def to_float(where, name, col, empty_is_nan=False):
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


#: Integers of at most this magnitude are exact in a float64.
FLOAT_EXACT_INT = 2 ** 53
_INT_TEXT = re.compile(r"^[+-]?[0-9]+$")


def _exact_int(where, i, name, s):
    """Exact int of a numeric string (``"12"``, or an integral float below 2^53)."""
    if _INT_TEXT.match(s):
        return int(s)
    try:
        x = float(s)
    except ValueError:
        raise LogFormatError(f"{where(i)}: non-numeric value {s!r} in column {name}") from None
    if not math.isfinite(x):
        raise LogFormatError(f"{where(i)}: non-finite value {x!r} in column {name}")
    if x != int(x):
        raise LogFormatError(f"{where(i)}: non-integer {name} {x!r}")
    if abs(x) >= FLOAT_EXACT_INT:
        raise LogFormatError(f"{where(i)}: {name} {s} is not exact as a float; write it as "
                             "an integer (digits only)")
    return int(x)


def to_int(where, name, col, hi):
    """Exact int64 array of an integer column with values in ``[0, hi]``.

    Text is parsed as integers (no float round trip); float columns (numpy's fast path) are
    accepted when every value is integral and below 2^53, where floats are exact.

    Raises
    ------
    LogFormatError
        At the first value that is not an integer or lies outside ``[0, hi]``.
    """
    if col.dtype != object:
        x = np.asarray(col, dtype=float)
        ok = np.isfinite(x) & (np.abs(x) < FLOAT_EXACT_INT)
        ok[ok] = x[ok] == np.round(x[ok])
        if ok.all() and (not len(x) or (x.min() >= 0 and x.max() <= hi)):
            return x.astype(np.int64)
        values = [repr(float(v)) for v in x.tolist()]
    else:
        values = [str(v) for v in col.tolist()]
    out = np.empty(len(values), dtype=np.int64)
    for i, s in enumerate(values):
        v = _exact_int(where, i, name, s)
        if v < 0:
            raise LogFormatError(f"{where(i)}: negative {name} {v}")
        if v > hi:
            raise LogFormatError(f"{where(i)}: {name} {v} outside [0, {hi}]; {name} must be a "
                                 "non-negative integer of at most that size")
        out[i] = v
    return out


def check_range(where, name, x, limit, unit):
    """Reject finite values with ``|x| > limit`` (absurd values that overflow later arithmetic).

    Non-finite values are left to :func:`check_finite`, which knows where they are allowed.
    """
    x = np.asarray(x, dtype=float)
    with np.errstate(invalid="ignore"):
        bad = np.isfinite(x) & (np.abs(x) > limit)
    if bad.any():
        i = int(np.argmax(bad))
        raise LogFormatError(f"{where(i)}: {name} {float(x[i])!r} outside the plausible range "
                             f"[-{limit:g}, {limit:g}] {unit}; check the column and its units")


def try_float(col):
    """Float array of an extra column if every value is numeric, else the strings unchanged."""
    if col.dtype != object:
        return np.asarray(col, dtype=float)
    try:
        return np.array(col.tolist(), dtype=float)
    except ValueError:
        return col


# --------------------------------------------------------------------------------------------
# Checks shared by readers and writers


def check_finite(where, name, x, allow=None):
    """Reject NaN/inf, except at rows where ``allow`` is True."""
    bad = ~np.isfinite(x)
    if allow is not None:
        bad &= ~allow
    if bad.any():
        i = int(np.argmax(bad))
        raise LogFormatError(f"{where(i)}: non-finite value {float(x[i])!r} in column {name}")


def check_int(where, name, x, hi=2 ** 63 - 1):
    """Integer column in ``[0, hi]`` (as floats or ints) -> int64 array."""
    x = np.asarray(x)
    if x.dtype.kind in "iu":
        if x.dtype.kind == "u" and len(x) and int(x.max()) > 2 ** 63 - 1:
            i = int(np.argmax(x > 2 ** 63 - 1))
            raise LogFormatError(f"{where(i)}: {name} {int(x[i])} outside [0, {hi}]")
        xi = x.astype(np.int64)
    else:
        x = np.asarray(x, dtype=float)
        check_finite(where, name, x)
        bad = x != np.round(x)
        if bad.any():
            i = int(np.argmax(bad))
            raise LogFormatError(f"{where(i)}: non-integer {name} {float(x[i])!r}")
        bad = np.abs(x) >= FLOAT_EXACT_INT
        if bad.any():
            i = int(np.argmax(bad))
            raise LogFormatError(f"{where(i)}: {name} {float(x[i])!r} is too large to be exact "
                                 "as a float; give integers as int64")
        xi = x.astype(np.int64)
    bad = xi < 0
    if bad.any():
        i = int(np.argmax(bad))
        raise LogFormatError(f"{where(i)}: negative {name} {int(xi[i])}")
    bad = xi > hi
    if bad.any():
        i = int(np.argmax(bad))
        raise LogFormatError(f"{where(i)}: {name} {int(xi[i])} outside [0, {hi}]")
    return xi


def check_increasing(where, name, t, strict=True):
    """Reject time going backwards, and (``strict``) repeated times."""
    d = np.diff(t)
    bad = d <= 0 if strict else d < 0
    if bad.any():
        i = int(np.argmax(bad)) + 1
        what = "time going backwards" if d[i - 1] < 0 else "repeated time"
        raise LogFormatError(f"{where(i)}: {what}: {name} {float(t[i])!r} after "
                             f"{float(t[i - 1])!r}")


def check_lengths(where, table, names):
    """Reject columns ``names`` of ``table`` that differ in length."""
    n = {c: len(np.atleast_1d(table[c])) for c in names}
    if len(set(n.values())) > 1:
        raise LogFormatError(f"{where.path}: columns have different lengths {n}")


# --------------------------------------------------------------------------------------------
# Writing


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


def replace_file(path, text, newline=None, check=None):
    """Write ``text`` to ``path`` through a temporary file, so readers never see half a file.

    The temporary file is created exclusively (:func:`tempfile.mkstemp`) in ``path``'s
    directory, so a file or symlink planted at a guessable name is never written through; it is
    flushed to disk, then renamed onto ``path``, and removed if anything fails.

    Parameters
    ----------
    path : str
    text : str
        Written as UTF-8.
    newline : str, optional
        As :func:`open` (``""`` writes ``\\n`` untranslated).
    check : callable, optional
        ``check(temporary_path)`` validates what was written before it replaces ``path``; a
        :class:`LogFormatError` it raises is re-raised naming ``path``, and ``path`` is left as
        it was.

    Raises
    ------
    OSError
        The directory is missing or not writable, or ``path`` is a directory; the message
        names ``path``, never the temporary file.
    """
    path = os.fspath(path)
    directory = os.path.dirname(path) or "."
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp",
                                   dir=directory)
    except OSError as exc:
        raise _output_error(path, exc) from None
    try:
        with os.fdopen(fd, "w", newline=newline, encoding="utf-8") as f:
            f.write(text)
            f.flush()
            # mkstemp makes the file 0600; give it the mode a plain open() would have.
            os.fchmod(f.fileno(), _new_file_mode())
            os.fsync(f.fileno())
        if check is not None:
            try:
                check(tmp)
            except LogFormatError as exc:
                raise LogFormatError(str(exc).replace(tmp, path)) from None
        try:
            os.replace(tmp, path)
        except OSError as exc:
            raise _output_error(path, exc) from None
    except BaseException:
        # Also on KeyboardInterrupt: never leave a stray temporary file behind.
        try:
            os.remove(tmp)
        except FileNotFoundError:
            pass
        raise


def _new_file_mode():
    """Permissions of a newly created file under the current umask."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _output_error(path, exc):
    """An OSError naming the user's ``path`` and what to do, from one about its temp file."""
    reason = exc.strerror or str(exc)
    if isinstance(exc, IsADirectoryError) or os.path.isdir(path):
        return IsADirectoryError(f"{path}: is a directory; give a file name to write")
    if not os.path.isdir(os.path.dirname(path) or "."):
        return FileNotFoundError(f"{path}: directory {os.path.dirname(path)} does not exist; "
                                 "create it first")
    return type(exc)(f"{path}: cannot write ({reason}); choose a writable location")


def check_output_file(path):
    """Fail now, naming ``path``, if a file could not be written there later.

    Checks that ``path`` is not a directory and that its directory exists and is writable,
    so a long computation is not wasted on an output that cannot be saved.

    Raises
    ------
    OSError
    """
    path = os.fspath(path)
    directory = os.path.dirname(path) or "."
    if os.path.isdir(path):
        raise IsADirectoryError(f"{path}: is a directory; give a file name to write")
    if not os.path.isdir(directory):
        raise FileNotFoundError(f"{path}: directory {directory} does not exist; create it first")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise PermissionError(f"{path}: directory {directory} is not writable; choose a "
                              "writable location")


def write_csv(path, names, table):
    """Write columns ``names`` of ``table`` as a CSV file (header, then one line per row).

    Raises
    ------
    LogFormatError
        A value that would need CSV quoting (comma, quote or newline).
    """
    cols = []
    for name in names:
        try:
            cols.append(_format_column(table[name]))
        except ValueError as exc:
            raise LogFormatError(f"{path}: column {name}: {exc}") from None
    text = ",".join(names) + "\n"
    if cols and cols[0]:
        text += "\n".join(map(",".join, zip(*cols))) + "\n"
    replace_file(path, text, newline="")


def extra_names(table, known):
    """Columns of ``table`` not in ``known``, in table order."""
    return [c for c in table if c not in known]


def writer_locator(path, table, required):
    """:class:`RowLocator` of a table about to be written, after checking it has the
    ``required`` columns and that all its columns have one length."""
    where = RowLocator(path, writing=True)
    missing = [c for c in required if c not in table]
    if missing:
        raise LogFormatError(f"{path}: table lacks column(s) {', '.join(missing)}")
    check_lengths(where, table, list(table))
    return where
