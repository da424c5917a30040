"""CSV tables of the log format: reading, number parsing, checks, writing with atomic replace.

A *table* is a dict mapping column name to a 1-D numpy array. Readers and checks raise
:class:`LogFormatError` naming the file, the line (or, when writing, the row) and the problem.
Writers use the shortest round-trip representation of every float (``repr``), so a write/read
round trip is exact, and replace files atomically, so readers never see a half-written file.
The file kinds themselves (columns, rules) are in :mod:`vgraph.datasets.flightlog`.
"""
import bisect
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
    first_line : int
        Line of row 0 without ``lines`` (2: the row after the header).
    """

    def __init__(self, path, lines=None, writing=False, first_line=2):
        self.path = path
        self.lines = lines
        self.writing = writing
        self.first_line = first_line

    def __call__(self, i):
        if self.writing:
            return f"{self.path}, row {int(i)} (line {int(i) + 2})"
        line = int(self.lines[i]) if self.lines is not None else int(i) + self.first_line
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


def _open_regular(path, limit):
    """``(binary file, size)`` of a regular file of at most ``limit`` bytes, or LogFormatError
    (missing, a directory, not a regular file, too large)."""
    try:
        f = open(path, "rb")
    except FileNotFoundError:
        raise LogFormatError(f"{path}: missing file") from None
    except IsADirectoryError:
        raise LogFormatError(f"{path}: is a directory, expected a file") from None
    try:
        st = os.fstat(f.fileno())
        if stat.S_ISDIR(st.st_mode):
            raise LogFormatError(f"{path}: is a directory, expected a file")
        if not stat.S_ISREG(st.st_mode):
            raise LogFormatError(f"{path}: not a regular file (a device, pipe or socket); "
                                 "give a plain file")
        if st.st_size > limit:
            raise LogFormatError(f"{path}: file of {st.st_size} bytes exceeds the limit of "
                                 f"{limit} bytes; split it")
    except BaseException:
        f.close()
        raise
    return f, st.st_size


def _utf8_error(path, exc, offset=0):
    return LogFormatError(f"{path}: not UTF-8 text ({exc.reason} at byte {offset + exc.start}); "
                          "save it as UTF-8")


def read_text(path, max_bytes=None):
    """The whole file as UTF-8 text (a leading BOM dropped), or LogFormatError.

    Raises
    ------
    LogFormatError
        Missing, a directory, not a regular file, larger than ``max_bytes`` (default
        :data:`MAX_FILE_BYTES`), not UTF-8.
    """
    limit = MAX_FILE_BYTES if max_bytes is None else max_bytes
    f, _ = _open_regular(path, limit)
    with f:
        # Read at most one byte past the limit: a file growing while read stays bounded.
        data = f.read(limit + 1)
    if len(data) > limit:
        raise LogFormatError(f"{path}: file exceeds the limit of {limit} bytes; split it")
    try:
        # utf-8-sig: spreadsheet programs start CSV files with a byte-order mark.
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise _utf8_error(path, exc) from None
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


def _fast_body(body, n_columns, final=True):
    """All-float columns of CSV lines ``body`` (no header), or None if they are not plain
    numbers.

    numpy's C parser reads 600k rows in about a second; anything unusual (quotes, blank lines
    inside, wrong field counts, words) returns None, for the exact, slower csv-module path,
    which also locates the offending line. ``final``: ``body`` ends the file, so trailing blank
    lines are allowed (elsewhere a blank line would shift the line numbers).
    """
    inner = body.rstrip() if final else body
    if '"' in body or re.search(r"\n[ \t\r]*\n", inner) or re.match(r"[ \t\r]*\n", body):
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


def _exact_ok(header, cols, exact):
    """False if a column named in ``exact`` holds a value a float cannot give exactly."""
    return not any(len(col) and not np.all(np.abs(col) < FLOAT_EXACT_INT)
                   for name, col in zip(header, cols) if name in exact)


def _slow_body(path, body, header, first_line):
    """String columns and 1-based line numbers of CSV lines ``body`` starting at line
    ``first_line``, by the csv module: blank lines skipped, field counts checked."""
    reader = csv.reader(io.StringIO(body))
    rows, lines = [], []
    for row in reader:
        if not row or (len(row) == 1 and not row[0].strip()):
            continue  # blank line
        line = first_line - 1 + reader.line_num
        if len(row) != len(header):
            raise LogFormatError(f"{location(path, line)}: {len(row)} fields, "
                                 f"expected {len(header)} ({','.join(header)})")
        rows.append(row)
        lines.append(line)
    if rows:
        cols = [np.array([s.strip() for s in c], dtype=object) for c in zip(*rows)]
    else:
        cols = [np.empty(0, dtype=object) for _ in header]
    return cols, np.asarray(lines, dtype=int)


def _body_columns(path, body, header, first_line, fast=True, exact=(), final=True):
    """``(columns, lines)`` of CSV lines ``body`` starting at line ``first_line``: float
    columns by the fast path where it applies (and keeps every ``exact`` integer exact), else
    str columns; ``lines`` None for the fast path (then row ``i`` is on line
    ``first_line + i``)."""
    cols = _fast_body(body, len(header), final) if fast else None
    if cols is not None and _exact_ok(header, cols, exact):
        return cols, None
    return _slow_body(path, body, header, first_line)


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
    start = text.find("\n")
    body = text[start + 1:] if start >= 0 else ""
    cols, lines = _body_columns(path, body, header, 2, fast, exact)
    if lines is None:
        lines = np.arange(len(cols[0])) + 2
    return header, dict(zip(header, cols)), lines


# --------------------------------------------------------------------------------------------
# Reading large numeric files in chunks, into preallocated arrays

#: Bytes read per chunk by :func:`read_numeric_csv`: the chunk's temporaries (its bytes, text
#: and numpy's parse, about ten times the chunk) stay small against the arrays it fills, and
#: numpy's parser is as fast as on the whole file.
CHUNK_BYTES = 1 << 20


class SegmentLocator:
    """Row index -> ``'path, line N'`` for a file read in chunks.

    Each chunk is a segment of rows: either on consecutive lines from its first (the fast
    path) or with a line per row (the csv module's, which skips blank lines).
    """

    def __init__(self, path):
        self.path = path
        self._starts, self._segments = [], []

    def add(self, row_start, first_line, lines=None):
        """Rows from ``row_start`` on start at line ``first_line`` (or lie on ``lines``)."""
        self._starts.append(int(row_start))
        self._segments.append((int(first_line), lines))

    def line(self, i):
        k = bisect.bisect_right(self._starts, int(i)) - 1
        first, lines = self._segments[k]
        offset = int(i) - self._starts[k]
        return int(lines[offset]) if lines is not None else first + offset

    def __call__(self, i):
        return location(self.path, self.line(i))

    def header(self):
        return location(self.path, 1)


_BOM = b"\xef\xbb\xbf"


def _line_chunks(f, block):
    """``(bytes, offset, final)`` chunks of a binary file, each ending after a newline (the
    last one at the end of the file), of about ``block`` bytes."""
    offset, carry = 0, b""
    data = f.read(block)
    while data:
        buf = carry + data
        data = f.read(block)  # read ahead: is this the last chunk?
        cut = len(buf) if not data else buf.rfind(b"\n") + 1
        if cut == 0:
            carry = buf  # no line end yet
            continue
        yield buf[:cut], offset, not data
        offset += cut
        carry = buf[cut:]


class CsvScan:
    """What a first pass over a CSV file found (:func:`scan_csv`).

    Attributes
    ----------
    header : list of str
    newlines : int
        Line ends in the file: at least its number of data rows.
    plain : bool
        No quote and no bare carriage return anywhere: the file can be read in chunks split
        at line ends, with lines numbered as the csv module numbers them.
    """

    def __init__(self, header, newlines, plain):
        self.header, self.newlines, self.plain = header, newlines, plain


def scan_csv(path, block=None):
    """First pass over a CSV file, holding one chunk at a time: the checks of
    :func:`read_text` (same messages) and the header's (:func:`read_csv`).

    Returns
    -------
    CsvScan

    Raises
    ------
    LogFormatError
        Missing, not a regular file, larger than :data:`MAX_FILE_BYTES`, not UTF-8, a bad
        header line.
    """
    block = CHUNK_BYTES if block is None else block
    limit = MAX_FILE_BYTES
    f, _ = _open_regular(path, limit)
    newlines, plain, bom, first = 0, True, 0, ""
    with f:
        for chunk, offset, _ in _line_chunks(f, block):
            if offset + len(chunk) > limit:
                raise LogFormatError(f"{path}: file exceeds the limit of {limit} bytes; "
                                     "split it")
            start = 0
            if offset == 0 and chunk.startswith(_BOM):
                bom = start = len(_BOM)
            try:
                # A chunk ends at a line end, and a newline byte never lies inside a UTF-8
                # sequence: the first error is where decoding the whole file finds it.
                text = chunk[start:].decode("utf-8")
            except UnicodeDecodeError as exc:
                # utf-8-sig counts bytes after the BOM, as read_text reports them
                raise _utf8_error(path, exc, offset + start - bom) from None
            if offset == 0:
                first = text
            newlines += chunk.count(b"\n")
            plain = plain and b'"' not in chunk and chunk.count(b"\r") == chunk.count(b"\r\n")
    return CsvScan(_parse_header(path, first), newlines, plain)


def read_numeric_csv(path, scan, conversions, block=None):
    """Numeric columns of a plain CSV file, read in chunks into preallocated arrays.

    The same values and the same errors as :func:`read_csv` followed by :func:`to_float` /
    :func:`to_int` of each column in the order of ``conversions``, but the text is never held
    whole: peak memory is the arrays plus a chunk's temporaries.

    Parameters
    ----------
    path : str
    scan : CsvScan
        From :func:`scan_csv`; ``scan.plain`` must be True and ``scan.header`` hold exactly
        the columns of ``conversions``.
    conversions : sequence of (name, kind, hi)
        ``kind`` ``"float"`` (:func:`to_float`) or ``"int"`` (:func:`to_int` in ``[0, hi]``,
        exact); a column's first bad value is reported only if no column before it in this
        order has one (as converting the whole columns one after the other would).
    block : int, optional
        Bytes per chunk (default :data:`CHUNK_BYTES`).

    Returns
    -------
    columns : dict of str -> array, shape (N,)
        float64, or int64 for ``"int"`` columns.
    where : SegmentLocator
        Row -> line.

    Raises
    ------
    LogFormatError
        Wrong field counts (the first such line), then the first bad value of the first
        column in ``conversions`` order that has one.
    """
    block = CHUNK_BYTES if block is None else block
    header = scan.header
    if not scan.plain or sorted(header) != sorted(c[0] for c in conversions):
        raise ValueError("read_numeric_csv needs a plain file with exactly the given columns")
    exact = [name for name, kind, _ in conversions if kind == "int"]
    n = scan.newlines + 1
    out = {name: np.empty(n, dtype=np.int64 if kind == "int" else float)
           for name, kind, _ in conversions}
    where = SegmentLocator(path)
    errors = [None] * len(conversions)
    row, line = 0, 0  # rows filled, lines before the chunk
    f, _ = _open_regular(path, MAX_FILE_BYTES)
    with f:
        for chunk, offset, final in _line_chunks(f, block):
            text = chunk.decode("utf-8")  # checked by the scan
            first_line = line + 1 if offset else 2
            line += chunk.count(b"\n")
            if offset == 0:
                start = text.find("\n")
                text = text[start + 1:] if start >= 0 else ""
            cols, lines = _body_columns(path, text, header, first_line, True, exact, final)
            m = len(cols[0])
            if not m:
                continue
            if row + m > n:
                raise LogFormatError(f"{path}: the file grew while it was read; read it again "
                                     "once it is complete")
            where.add(row, first_line, lines)
            local = RowLocator(path, lines, first_line=first_line)
            for c, (name, kind, hi) in enumerate(conversions):
                col = cols[header.index(name)]
                try:
                    out[name][row:row + m] = (to_float(local, name, col) if kind == "float"
                                              else to_int(local, name, col, hi))
                except LogFormatError as exc:
                    errors[c] = errors[c] or exc
            row += m
            del cols, text
    for exc in errors:
        if exc is not None:
            raise exc
    return {name: a[:row] for name, a in out.items()}, where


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
        xi = x.astype(np.int64, copy=False)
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
    text : str, bytes or iterable of str
        Written as UTF-8 (bytes: as they are, e.g. a PNG); an iterable's pieces are written as
        they come, so a large file need never be whole in memory.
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
        binary = isinstance(text, bytes)
        with (os.fdopen(fd, "wb") if binary
              else os.fdopen(fd, "w", newline=newline, encoding="utf-8")) as f:
            for piece in ((text,) if isinstance(text, (str, bytes)) else text):
                f.write(piece)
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


#: Rows formatted at a time by :func:`write_csv`: the text of a long table (tens of bytes a
#: row, and several times that as Python strings) is never whole in memory.
WRITE_BLOCK_ROWS = 1 << 12


def write_csv(path, names, table):
    """Write columns ``names`` of ``table`` as a CSV file (header, then one line per row).

    The rows are formatted and written :data:`WRITE_BLOCK_ROWS` at a time; the file appears
    only once whole (:func:`replace_file`).

    Raises
    ------
    LogFormatError
        A value that would need CSV quoting (comma, quote or newline).
    """
    columns = [table[name] for name in names]
    n_rows = len(columns[0]) if columns else 0

    def pieces():
        yield ",".join(names) + "\n"
        for start in range(0, n_rows, WRITE_BLOCK_ROWS):
            cols = []
            for name, column in zip(names, columns):
                try:
                    cols.append(_format_column(column[start:start + WRITE_BLOCK_ROWS]))
                except ValueError as exc:
                    raise LogFormatError(f"{path}: column {name}: {exc}") from None
            yield "\n".join(map(",".join, zip(*cols))) + "\n"

    replace_file(path, pieces(), newline="")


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
