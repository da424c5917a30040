"""Import a PX4 flight log (ULog, ``.ulg``) as a vgraph log: rate and air-data truth, camera times.

The file is parsed by pyulog (PX4's own ULog parser). Topics and fields read (instance 0 of each;
PX4's body axes are FRD, x nose, y right wing, z down: vgraph's body axes, so nothing is rotated):

Rates (``p_rad_s, q_rad_s, r_rad_s``), from the first of
    * ``vehicle_angular_velocity``: ``xyz[0..2]`` (rad/s), at ``timestamp_sample`` where the log
      has it, else ``timestamp``. PX4 already subtracts the estimator's gyro bias from it.
    * ``sensor_combined``: ``gyro_rad[0..2]`` (rad/s) at ``timestamp``, minus the estimator's
      in-run bias where the log has it: ``estimator_sensor_bias`` ``gyro_bias[0..2]`` (rows with
      ``gyro_bias_valid``), else the older ``sensor_bias`` ``gyro_bias[0..2]`` (or
      ``gyro_x_bias, gyro_y_bias, gyro_z_bias``), linearly interpolated to the gyro times.
Wind angles (``alpha_rad``, ``beta_rad``), where the vanes were logged
    ``airflow_aoa`` ``aoa_rad`` and ``airflow_slip`` ``slip_rad`` (rad; rows with ``valid``
    false are left out), linearly interpolated to the rate times. Truth rows where a logged vane
    has no valid sample within :data:`MAX_GAP_INTERVALS` sample intervals on both sides are
    dropped (``truth.csv`` holds no empty values). They are taken as vgraph's alpha and beta
    (alpha > 0 nose up into the flow, beta > 0 with the relative wind from the right): check a
    vane's sign on the airframe. The vanes measure the local flow at their mounting point,
    uncorrected for the rates' lever arm.
Camera frame times, from the first of
    ``camera_capture`` and ``camera_trigger``: ``timestamp`` (the flight computer's boot clock,
    the truth's) and ``seq``. The frames are the images ``seq[0]``, ``seq[0] + 1``, ... up to
    the last, less those ``camera_capture`` says failed (``result`` 0: no image); a sequence
    number missing from the log (a logger dropout) gets its time by linear interpolation
    between its neighbours. ``timestamp_utc`` is
    reported, not used: the truth is on the boot clock.

Times. ``t_s`` counts seconds from the first camera frame where the log has camera times, else
from the ULog header's start time; so a video imported separately (``vgraph import-video --fps``,
frame 0 at 0 s) that starts at the first capture is on the truth's clock.

With a video (and its calibration), the frames are imported through
:func:`vgraph.datasets.video.import_video` with the camera times as its timestamps; without one
the log holds ``truth.csv`` only. Nothing is half-written: the log is assembled beside
``out_dir`` and moved in only once complete.
"""
import contextlib
import io
import mmap
import os
import struct
from dataclasses import dataclass

import numpy as np

from vgraph.datasets.flightlog import (TRUTH_FILE, LogFormatError, check_log_directory,
                                       staged_log, write_truth)

#: ULog file magic (7 bytes, then the version byte and the uint64 start time in us).
ULOG_MAGIC = b"ULog\x01\x12\x35"
#: Rate topics in order of preference, and the fields read.
RATE_TOPIC = "vehicle_angular_velocity"
GYRO_TOPIC = "sensor_combined"
BIAS_TOPICS = ("estimator_sensor_bias", "sensor_bias")
AOA_TOPIC, SLIP_TOPIC = "airflow_aoa", "airflow_slip"
CAMERA_TOPICS = ("camera_capture", "camera_trigger")
TOPICS = (RATE_TOPIC, GYRO_TOPIC) + BIAS_TOPICS + (AOA_TOPIC, SLIP_TOPIC) + CAMERA_TOPICS
#: A vane sample farther than this many median sample intervals from a truth row's neighbours
#: leaves the row without a wind angle (the vane was invalid or not logged there).
MAX_GAP_INTERVALS = 10.0
#: Incompatible-flag bit 0 of the ULog flag-bits message: data appended at given offsets.
_DATA_APPENDED = 0x1


@dataclass
class UlogImport:
    """What :func:`import_ulog` read and wrote.

    Attributes
    ----------
    truth : table
        ``t_s`` (s), ``p_rad_s, q_rad_s, r_rad_s`` (body FRD, rad/s) and, where the log has
        vanes, ``alpha_rad`` / ``beta_rad`` (rad).
    rate_source : str
        ``"vehicle_angular_velocity"`` or ``"sensor_combined"``.
    bias_source : str or None
        Topic whose gyro bias was subtracted (``sensor_combined`` only).
    wind_sources : tuple of str
        The vane topics written (``airflow_aoa``, ``airflow_slip``).
    n_truth_dropped : int
        Rate samples left out: not finite, repeated times, or no valid vane sample near them.
    camera_source : str or None
        ``"camera_capture"`` or ``"camera_trigger"``.
    frame_times_s : array (F,) or None
        The camera's frame times on the truth's clock, s (frame 0 at 0).
    n_seq_filled : int
        Frame times interpolated for sequence numbers missing from the log.
    utc_first_frame_us : int or None
        ``timestamp_utc`` of the first frame, us since the Unix epoch, where the log has it.
    t0_us : int
        Boot-clock time of ``t_s = 0``, us.
    video : VideoImport or None
        The video import (:mod:`vgraph.datasets.video`), with ``video=``.
    """

    truth: dict
    rate_source: str
    bias_source: str | None
    wind_sources: tuple
    n_truth_dropped: int
    camera_source: str | None
    frame_times_s: np.ndarray | None
    n_seq_filled: int
    utc_first_frame_us: int | None
    t0_us: int
    video: object = None


def _err(path, problem):
    return LogFormatError(f"{os.fspath(path)}: {problem}")


# ---------------------------------------------------------------------------------------------
# Reading the file

def _appended_offsets(buf, size):
    """Offsets of appended data sections named by a leading flag-bits message, else ()."""
    if size < 16 + 3 + 40:
        return ()
    n, kind = struct.unpack_from("<HB", buf, 16)
    if kind != ord("B") or n < 40 or 16 + 3 + n > size:
        return ()
    incompat = buf[16 + 3 + 8]
    if not incompat & _DATA_APPENDED:
        return ()
    return tuple(sorted(o for o in struct.unpack_from("<3Q", buf, 16 + 3 + 16) if o))


def check_ulog_framing(path):
    """Refuse a file that is not a ULog or ends inside a message (a cut or truncated log).

    Walks the message headers (``uint16`` size, ``uint8`` type) from the end of the 16-byte
    file header; pyulog itself stops silently at a cut.

    Raises
    ------
    LogFormatError
        Not a ULog file (magic bytes), or the last message runs past the end of the file.
    """
    path = os.fspath(path)
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        if size < 16:
            head = f.read()
            if not ULOG_MAGIC.startswith(head[:7]) or not head:
                raise _err(path, "not a ULog file (no ULog header)")
            raise _err(path, f"truncated ULog file: {size} bytes, shorter than the 16-byte "
                             "header")
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            if buf[:7] != ULOG_MAGIC:
                raise _err(path, "not a ULog file (no ULog header)")
            appended = list(_appended_offsets(buf, size))
            pos, n_msgs = 16, 0
            while pos + 3 <= size:
                n, _ = struct.unpack_from("<HB", buf, pos)
                end = pos + 3 + n
                if appended and end > appended[0] >= pos:
                    # the logger resumed at an appended section; the rest of this one is void
                    pos = appended.pop(0)
                    continue
                if end > size:
                    raise _err(path, f"truncated ULog file: message {n_msgs + 1} at byte "
                                     f"{pos} needs {n} bytes but the file ends after "
                                     f"{size - pos - 3} (a cut or incomplete copy)")
                pos, n_msgs = end, n_msgs + 1
            if pos != size:
                raise _err(path, f"truncated ULog file: {size - pos} stray bytes at its end "
                                 f"(byte {pos}), inside a message header")


def read_ulog(path):
    """Parse a ULog with pyulog, only the topics vgraph reads (:data:`TOPICS`).

    Returns
    -------
    pyulog.ULog

    Raises
    ------
    LogFormatError
        Missing, not a ULog, truncated or corrupt (pyulog's own complaint quoted).
    """
    from pyulog import ULog
    from pyulog.exceptions import ULogException

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise _err(path, "no such ULog file")
    check_ulog_framing(path)
    said = io.StringIO()
    try:
        # pyulog prints its warnings to stdout; they are reported here instead
        with contextlib.redirect_stdout(said):
            ulog = ULog(path, message_name_filter_list=list(TOPICS))
    except ULogException as exc:
        raise _err(path, f"not a readable ULog file: {exc}") from None
    except (ValueError, KeyError, IndexError, struct.error, UnicodeDecodeError) as exc:
        raise _err(path, f"corrupt ULog file ({type(exc).__name__}: {exc})") from None
    if ulog.file_corruption:
        first = next((s.strip() for s in said.getvalue().splitlines() if s.strip()),
                     "bad message sizes or ids")
        raise _err(path, f"corrupt ULog file (pyulog: {first})")
    return ulog


def _dataset(ulog, name):
    try:
        return ulog.get_dataset(name, 0).data
    except (KeyError, IndexError, ValueError):
        return None


def _need(path, topic, data, fields):
    missing = [f for f in fields if f not in data]
    if missing:
        raise _err(path, f"topic {topic} has no field {', '.join(missing)} (PX4's message "
                         f"definition has {', '.join(fields)})")
    return [np.asarray(data[f]) for f in fields]


def _vector(path, topic, data, stem):
    """``stem[0..2]`` of a topic as an (N, 3) float array."""
    return np.column_stack(_need(path, topic, data, [f"{stem}[{i}]" for i in range(3)])
                           ).astype(float)


def _times_us(data, prefer_sample=True):
    """A topic's sample times, us (int64): ``timestamp_sample`` where nonzero, else ``timestamp``."""
    t = np.asarray(data["timestamp"], dtype=np.int64)
    if prefer_sample and "timestamp_sample" in data:
        ts = np.asarray(data["timestamp_sample"], dtype=np.int64)
        t = np.where(ts > 0, ts, t)
    return t


# ---------------------------------------------------------------------------------------------
# Truth and camera times

def _rates(path, ulog):
    """Rate samples: times (us), (N, 3) rad/s, source topic, bias topic."""
    data = _dataset(ulog, RATE_TOPIC)
    if data is not None:
        return _times_us(data), _vector(path, RATE_TOPIC, data, "xyz"), RATE_TOPIC, None
    data = _dataset(ulog, GYRO_TOPIC)
    if data is None:
        raise _err(path, f"no rate topic: the log has neither {RATE_TOPIC} nor {GYRO_TOPIC} "
                         "(log them with the logger's default profile)")
    t = _times_us(data, prefer_sample=False)
    w = _vector(path, GYRO_TOPIC, data, "gyro_rad")
    for topic in BIAS_TOPICS:
        b = _dataset(ulog, topic)
        if b is None:
            continue
        if "gyro_bias[0]" not in b and "gyro_x_bias" in b:
            bias = np.column_stack(_need(path, topic, b, [f"gyro_{a}_bias" for a in "xyz"])
                                   ).astype(float)
        else:
            bias = _vector(path, topic, b, "gyro_bias")
        tb = _times_us(b)
        keep = np.all(np.isfinite(bias), axis=1)
        if "gyro_bias_valid" in b:
            keep &= np.asarray(b["gyro_bias_valid"]) != 0
        if not keep.any():
            continue
        tb, bias = tb[keep], bias[keep]
        order = np.argsort(tb, kind="stable")
        tb, bias = tb[order], bias[order]
        # relative times keep the interpolation exact in float64
        rel = (t - tb[0]).astype(float)
        relb = (tb - tb[0]).astype(float)
        w = w - np.column_stack([np.interp(rel, relb, bias[:, i]) for i in range(3)])
        return t, w, GYRO_TOPIC, topic
    return t, w, GYRO_TOPIC, None


def _vane(path, ulog, topic, field):
    """Valid samples of a vane topic: times (us, sorted, unique) and values (rad), or None."""
    data = _dataset(ulog, topic)
    if data is None:
        return None
    (x,) = _need(path, topic, data, [field])
    x = x.astype(float)
    t = _times_us(data, prefer_sample=False)
    keep = np.isfinite(x)
    if "valid" in data:
        keep &= np.asarray(data["valid"]) != 0
    t, x = t[keep], x[keep]
    order = np.argsort(t, kind="stable")
    t, x = t[order], x[order]
    if len(t) == 0:
        return None
    first = np.concatenate([[True], np.diff(t) > 0])
    return t[first], x[first]


def interpolate_with_gaps(t_query, t, x, max_gap):
    """Linear interpolation that refuses to bridge gaps.

    Parameters
    ----------
    t_query : array (M,)
    t, x : array (N,)
        Samples, ``t`` strictly increasing (same unit as ``t_query``).
    max_gap : float
        Largest spacing of the two samples around a query, same unit.

    Returns
    -------
    values : array (M,)
    ok : array of bool (M,)
        Query inside the samples' span, its two neighbours at most ``max_gap`` apart (or an
        exact sample time).
    """
    t_query = np.asarray(t_query, dtype=float)
    t = np.asarray(t, dtype=float)
    hi = np.clip(np.searchsorted(t, t_query), 1, max(len(t) - 1, 1))
    lo = hi - 1
    inside = (t_query >= t[0]) & (t_query <= t[-1])
    exact = np.isin(t_query, t)
    ok = inside & (exact | (t[hi] - t[lo] <= max_gap)) if len(t) > 1 else exact
    return np.interp(t_query, t, np.asarray(x, dtype=float)), ok


def _camera_times(path, ulog):
    """Camera frames' boot-clock times (us, float), source, seqs filled, first UTC (us)."""
    for topic in CAMERA_TOPICS:
        data = _dataset(ulog, topic)
        if data is None:
            continue
        t, seq = (x.astype(np.int64) for x in _need(path, topic, data, ["timestamp", "seq"]))
        utc = np.asarray(data.get("timestamp_utc", np.zeros(len(t))), dtype=np.int64)
        # a failed capture (result 0) took no image: its seq is not a frame
        failed = np.asarray(data["result"]) == 0 if "result" in data else np.zeros(len(t), bool)
        keep = (t > 0) & ~failed
        if not keep.any():
            continue
        t, seq, utc = t[keep], seq[keep], utc[keep]
        order = np.argsort(seq, kind="stable")
        t, seq, utc = t[order], seq[order], utc[order]
        first = np.concatenate([[True], np.diff(seq) > 0])
        t, seq, utc = t[first], seq[first], utc[first]
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise _err(path, f"{topic}: image seq {seq[i]} is at {t[i]} us, not after seq "
                             f"{seq[i - 1]} at {t[i - 1]} us")
        # every seq from the first to the last took an image, but the failed ones; those the
        # log lost (a dropout) get their time between their neighbours'
        seq_failed = np.asarray(data["seq"], dtype=np.int64)[failed]
        full = np.setdiff1d(np.arange(seq[0], seq[-1] + 1), seq_failed)
        times = np.interp(full, seq, (t - t[0]).astype(float)) + float(t[0])
        utc0 = int(utc[0]) if utc[0] > 0 else None
        return times, topic, int(len(full) - len(seq)), utc0
    return None, None, 0, None


def ulog_truth(path, ulog=None):
    """The truth table and camera times of a ULog (see the module's description).

    Returns
    -------
    UlogImport
        With ``video`` None.

    Raises
    ------
    LogFormatError
        Unreadable file, no rate topic, missing fields, no usable sample.
    """
    path = os.fspath(path)
    ulog = read_ulog(path) if ulog is None else ulog
    t_us, w, source, bias_source = _rates(path, ulog)
    frames_us, camera, n_filled, utc0 = _camera_times(path, ulog)
    t0 = int(round(frames_us[0])) if frames_us is not None else int(ulog.start_timestamp)

    order = np.argsort(t_us, kind="stable")
    t_us, w = t_us[order], w[order]
    keep = np.all(np.isfinite(w), axis=1) & np.concatenate([[True], np.diff(t_us) > 0])
    truth = {"t_s": (t_us - t0) * 1e-6}
    for i, c in enumerate(("p_rad_s", "q_rad_s", "r_rad_s")):
        truth[c] = w[:, i]
    winds = []
    for topic, field, col in ((AOA_TOPIC, "aoa_rad", "alpha_rad"),
                              (SLIP_TOPIC, "slip_rad", "beta_rad")):
        vane = _vane(path, ulog, topic, field)
        if vane is None:
            continue
        tv, xv = vane
        interval = float(np.median(np.diff(tv))) if len(tv) > 1 else 0.0
        truth[col], ok = interpolate_with_gaps(t_us, tv, xv, MAX_GAP_INTERVALS * interval)
        keep &= ok
        winds.append(topic)
    if not keep.any():
        what = f"{source} samples" + (f" within the valid samples of {', '.join(winds)}"
                                      if winds else "")
        raise _err(path, f"no usable {what} (all non-finite, or none where the vanes are valid)")
    truth = {k: np.asarray(v)[keep] for k, v in truth.items()}
    frame_times = (frames_us - t0) * 1e-6 if frames_us is not None else None
    return UlogImport(truth=truth, rate_source=source, bias_source=bias_source,
                      wind_sources=tuple(winds), n_truth_dropped=int((~keep).sum()),
                      camera_source=camera, frame_times_s=frame_times, n_seq_filled=n_filled,
                      utc_first_frame_us=utc0, t0_us=t0)


# ---------------------------------------------------------------------------------------------
# Writing the log

def import_ulog(path, out_dir, video=None, calib=None, mount=None, camera="cam0", force=False,
                progress=False):
    """Turn a PX4 ULog (and optionally the flight's video) into a log directory.

    Parameters
    ----------
    path : path
        The ``.ulg`` file.
    out_dir : path
        Log directory to write: new, empty, or (with ``force``) an old log.
    video : path, optional
        A video file or image folder of the flight's camera; its frame ``k`` is the ULog's
        camera image ``seq[0] + k``. Needs ``calib`` and camera times in the ULog.
    calib : path, optional
        Calibration file (:func:`vgraph.datasets.calibration.read_calibration`), with ``video``.
    mount, camera
        As :func:`vgraph.datasets.video.import_video`.
    force : bool
        Replace an old log in ``out_dir``.
    progress : bool
        Progress bar on stderr (the video's frames).

    Returns
    -------
    UlogImport

    Raises
    ------
    LogFormatError
        Unreadable, truncated or corrupt ULog; no rate topic; with ``video``, no camera times,
        or as :func:`~vgraph.datasets.video.import_video` (frame count not the camera's).
    ValueError
        ``video`` without ``calib`` or the reverse, ``mount`` without ``video``; ``out_dir``
        holding files not a log's.
    OSError
        ``out_dir`` not empty (without ``force``) or not writable.
    """
    if (video is None) != (calib is None):
        raise ValueError("--video and --calib go together: the calibration is the video's "
                         "camera")
    if video is None and mount is not None:
        raise ValueError("--mount is the video's camera mount: give it with --video")
    check_log_directory(out_dir, force=force)            # before any work
    path = os.fspath(path)
    result = ulog_truth(path)
    if video is not None and result.frame_times_s is None:
        raise _err(path, f"has no camera times ({' or '.join(CAMERA_TOPICS)}), so the video's "
                         "frames cannot be put on the flight computer's clock: import it with "
                         "'vgraph import-video' and find the offset with 'vgraph align'")
    with staged_log(out_dir) as log:
        if video is not None:
            from vgraph.datasets.video import import_video

            times = log.parent / "camera_times.txt"
            times.write_text("".join(f"{t!r}\n" for t in result.frame_times_s.tolist()))
            frames = log.parent / "frames_import"
            try:
                result.video = import_video(video, calib, frames, timestamps=times,
                                            mount=mount, camera=camera, progress=progress)
            except LogFormatError as exc:
                # the timestamps are the ULog's camera times: name them, not the scratch file
                raise LogFormatError(str(exc).replace(
                    str(times), f"{path} ({result.camera_source} times)")) from None
            for name in os.listdir(frames):
                os.rename(frames / name, log / name)
        write_truth(log / TRUTH_FILE, result.truth)
    return result
