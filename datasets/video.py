"""Import a video file or a folder of images, with a calibration file, as a vgraph log.

The log written holds ``camera.yaml`` (from the calibration file:
:func:`vgraph.datasets.calibration.read_calibration`) and ``frames.csv`` with ``frames/``; run
``vgraph track`` on it for ``tracks.csv``. There is no ``truth.csv``.

Frames. A video (anything OpenCV's FFmpeg backend reads) is decoded one frame at a time and
each frame stored as an 8-bit grey image (lossless; grey is what the tracker reads), so a video
never sits whole in memory and the log is self-contained. The format is ``frame_format``:
``pgm`` (the default: binary Netpbm, uncompressed, written and read in well under a
millisecond, 307 KB for a 640 x 480 frame) or ``png`` (compressed, about 0.3 times the size
on the rendered paper flight, but about 7 ms more per frame to write and read back; see
docs/tuning.md). A folder's images (``.png .jpg .jpeg .bmp .tif .tiff .pgm .ppm``,
in natural order of their names: ``img2`` before ``img10``) are copied unchanged, after each is
read once to check it decodes and has the calibration's size.

Times (``t_s``, s), from one of

* ``fps``: frame ``k`` at ``k / fps``;
* a timestamps file: one time per line in seconds, kept as given (the clock of a truth file
  recorded alongside); or EuRoC-style rows ``timestamp_ns,filename`` (``#`` comment lines
  skipped), counted from the first frame as :mod:`vgraph.datasets.euroc` does; for a folder
  these rows also name the images, which must lie inside it;
* neither, for a video: the container's frame rate (``CAP_PROP_FPS``).

Nothing is half-written: the log is assembled in a hidden folder beside ``out_dir`` and moved
into place only once every frame was read and written (an old log there is removed only then,
and only with ``force``).
"""
import os
import re
import shutil
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from vgraph.datasets.calibration import mount_rotation, read_calibration
from vgraph.datasets.camera import CameraModel
from vgraph.datasets.csv_tables import read_text
from vgraph.datasets.flightlog import (CAMERA_FILE, FRAMES_DIR, FRAMES_FILE, LogFormatError,
                                       check_log_directory, frame_file, staged_log,
                                       write_camera, write_frames)
from vgraph.factors import frames as axes

#: Image files an image folder may hold (lower-case suffixes).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")
#: PNG compression of decoded video frames (and a bag's, :mod:`vgraph.datasets.rosbag`): 1 is
#: the fastest level, lossless like all levels.
PNG_COMPRESSION = 1
#: Formats a decoded video frame may be stored in, and their file suffixes.
FRAME_FORMATS = {"pgm": ".pgm", "png": ".png"}
#: The default: uncompressed, so writing and reading a frame costs almost nothing next to
#: tracking it (import + track speed, docs/tuning.md).
DEFAULT_FRAME_FORMAT = "pgm"


@dataclass
class VideoImport:
    """What :func:`import_video` wrote.

    Attributes
    ----------
    camera : CameraModel
    frames : table
        ``frame``, ``t_s`` (s), ``file`` (relative to the log directory).
    calibration_format : str
        ``opencv``, ``kalibr`` or ``vgraph``.
    mount : str
        Where ``R_body_camera`` came from: ``"option"``, ``"calibration"`` or ``"default"``
        (the nose camera).
    time_source : str
        ``"fps"``, ``"timestamps"`` or ``"container"``.
    fps : float or None
        Frame rate used (``fps`` or the container's), frames/s.
    """

    camera: CameraModel
    frames: dict
    calibration_format: str
    mount: str
    time_source: str
    fps: float | None


def _err(path, problem):
    return LogFormatError(f"{path}: {problem}")


def _natural_key(name):
    return [int(s) if s.isdigit() else s.lower() for s in re.split(r"(\d+)", name)]


def folder_images(folder):
    """Image files of a folder, in natural order of their names.

    Returns
    -------
    list of Path
    """
    folder = Path(folder)
    names = [n for n in os.listdir(folder)
             if Path(n).suffix.lower() in IMAGE_SUFFIXES and (folder / n).is_file()]
    if not names:
        raise _err(folder, f"no images ({' '.join(IMAGE_SUFFIXES)}) in this folder")
    return [folder / n for n in sorted(names, key=_natural_key)]


def read_timestamps(path):
    """A timestamps file: one time in seconds per line, or EuRoC rows ``ns,filename``.

    Returns
    -------
    t_s : array, shape (F,)
        Seconds: as written, or (EuRoC rows) from the first row's time.
    names : list of (line, str) or None
        The file names of EuRoC rows, with their line numbers.

    Raises
    ------
    LogFormatError
        Naming the line: a bad number, mixed row kinds, times not strictly increasing.
    """
    path = os.fspath(path)
    rows = []
    for n, line in enumerate(read_text(path).splitlines(), start=1):
        s = line.strip()
        if s and not s.startswith("#"):
            rows.append((n, [p.strip() for p in s.split(",")]))
    if not rows:
        raise _err(path, "no timestamps")
    euroc = len(rows[0][1]) >= 2
    values = []
    for n, parts in rows:
        if (len(parts) >= 2) != euroc:
            kind = "timestamp_ns,filename" if euroc else "one time in seconds"
            raise _err(path, f"line {n}: expected {kind} as on line {rows[0][0]}, got "
                             f"{','.join(parts)!r}")
        try:
            v = int(parts[0]) if euroc else float(parts[0])
        except ValueError:
            what = "an integer timestamp in ns" if euroc else "a time in seconds"
            raise _err(path, f"line {n}: expected {what}, got {parts[0]!r}") from None
        if not euroc and not np.isfinite(v):
            raise _err(path, f"line {n}: time must be finite, got {parts[0]!r}")
        values.append(v)
    for i in range(1, len(values)):
        if values[i] <= values[i - 1]:
            raise _err(path, f"line {rows[i][0]}: times must be strictly increasing "
                             f"({rows[i][1][0]} after {rows[i - 1][1][0]})")
    if euroc:
        t = (np.array(values, dtype=np.int64) - values[0]) * 1e-9
        return t, [(n, parts[1]) for n, parts in rows]
    return np.array(values, dtype=float), None


def _video_frames(path):
    """Decoded frames of a video, one at a time, and its frame rate and frame count.

    Returns
    -------
    frames : iterator of array (H, W, 3), BGR
    fps : float or None
        The container's, if it gives a finite positive one.
    count : int or None
        The container's frame count (an estimate; for the progress bar only).
    """
    cap = cv2.VideoCapture(os.fspath(path), cv2.CAP_FFMPEG)
    if not cap.isOpened():
        raise _err(path, "cannot open as a video (OpenCV's FFmpeg backend); give a video "
                         "file or a folder of images")
    fps = cap.get(cv2.CAP_PROP_FPS)
    count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))

    def frames():
        try:
            while True:
                ok, img = cap.read()
                if not ok:
                    return
                yield img
        finally:
            cap.release()

    return frames(), (float(fps) if np.isfinite(fps) and fps > 0 else None), \
        (count if count > 0 else None)


def _read_image(path):
    img = cv2.imread(os.fspath(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise _err(path, "cannot read image")
    return img


def camera_with_mount(cal, mount):
    """The calibration's camera with the mount asked for, and where the mount came from.

    Parameters
    ----------
    cal : vgraph.datasets.calibration.Calibration
    mount : None, str or array (3, 3)
        None (the calibration's mount, else the default), a name of
        :data:`vgraph.datasets.calibration.MOUNTS`, or ``R_body_camera`` (an array, or its nine
        entries row by row as ``"0,0,1,1,0,0,0,1,0"``).

    Returns
    -------
    camera : CameraModel
    source : {"calibration", "default", "option"}

    Raises
    ------
    ValueError
        A mount that is neither a known name nor a rotation matrix.
    """
    if mount is None:
        return cal.camera, ("calibration" if cal.has_mount else "default")
    if isinstance(mount, str) and "," not in mount:
        R = mount_rotation(mount)
    else:
        R = rotation_from_entries(mount, "mount must be a name or R_body_camera as 9 numbers, "
                                  "row by row, forming a rotation (columns: the camera's x, y, z "
                                  "in body axes)")
    return replace(cal.camera, R_body_camera=R), "option"


def rotation_from_entries(value, message):
    """A rotation matrix from an array or its nine entries row by row (``"r11,...,r33"``).

    Parameters
    ----------
    value : str or array_like, shape (3, 3)
    message : str
        The ValueError's text, ``got VALUE`` appended.

    Returns
    -------
    array, shape (3, 3)

    Raises
    ------
    ValueError
        Not nine finite numbers forming a rotation (to 1e-6).
    """
    try:
        R = np.array([float(x) for x in value.split(",")] if isinstance(value, str)
                     else value, dtype=float).reshape(3, 3)
    except (TypeError, ValueError):
        R = None
    if R is None or not np.all(np.isfinite(R)) or not axes.is_rotation(R, tol=1e-6):
        raise ValueError(f"{message}, got {value!r}")
    return R


def import_video(path, calib, out_dir, fps=None, timestamps=None, mount=None, camera="cam0",
                 force=False, progress=False, frame_format=DEFAULT_FRAME_FORMAT):
    """Turn a video or an image folder and a calibration file into a log (without tracks).

    Parameters
    ----------
    path : path
        A video file, or a folder of images.
    calib : path
        Calibration file: OpenCV ``FileStorage`` YAML/XML, Kalibr camchain or ``camera.yaml``.
    out_dir : path
        Log directory to write: new, empty, or (with ``force``) an old log.
    fps : float, optional
        Frame rate, frames/s; frame ``k`` is at ``k / fps``. Not with ``timestamps``.
    timestamps : path, optional
        Frame times (see the module's description). Not with ``fps``.
    mount : str or array (3, 3), optional
        A name of :data:`vgraph.datasets.calibration.MOUNTS`, or ``R_body_camera`` (an array,
        or its nine entries row by row as ``"0,0,1,1,0,0,0,1,0"``); default the
        calibration file's mount (Kalibr ``T_cam_imu``, camera.yaml), else the nose camera.
    camera : str
        Camera of a Kalibr camchain.
    force : bool
        Replace an old log in ``out_dir`` (once the import has succeeded).
    progress : bool
        Progress bar on stderr.
    frame_format : {"pgm", "png"}
        How a video's decoded frames are stored (an image folder's are copied unchanged).

    Returns
    -------
    VideoImport

    Raises
    ------
    LogFormatError
        Malformed calibration or timestamps file, unreadable video or image, frames of another
        size than the calibration's, frame and timestamp counts that differ.
    ValueError
        Both or (for a folder) neither of ``fps`` and ``timestamps``; a bad ``fps`` or mount;
        an ``out_dir`` holding files that are not a log's.
    OSError
        ``out_dir`` not empty (without ``force``) or not writable.
    """
    if fps is not None and timestamps is not None:
        raise ValueError("give the frame times once: fps or a timestamps file, not both")
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a finite number > 0, got {fps!r}")
    if frame_format not in FRAME_FORMATS:
        raise ValueError(f"frame_format must be one of {', '.join(FRAME_FORMATS)}, got "
                         f"{frame_format!r}")
    check_log_directory(out_dir, force=force)            # before any work
    path = Path(path)
    if not path.exists():
        raise _err(path, "no such video file or image folder")
    cal = read_calibration(calib, camera=camera)
    cam, mount_source = camera_with_mount(cal, mount)

    names = None
    t_file = None
    if timestamps is not None:
        t_file, names = read_timestamps(timestamps)
    if path.is_dir():
        if names is not None:
            root = path.resolve()
            sources = []
            for n, name in names:
                p = path / name
                if not p.resolve().is_relative_to(root):
                    raise _err(timestamps, f"line {n}: image {name!r} is outside {path}")
                if not p.is_file():
                    raise _err(timestamps, f"line {n}: image {p} is missing")
                sources.append(p)
        else:
            sources = folder_images(path)
        if fps is None and t_file is None:
            raise ValueError(f"{path}: an image folder needs its frame times: give fps "
                             "(--fps N) or a timestamps file (--timestamps FILE)")
        if t_file is not None and len(t_file) != len(sources):
            raise _err(timestamps, f"{len(t_file)} timestamps for the {len(sources)} images "
                                   f"of {path}")
        count, video_fps = len(sources), None
        stream = ((p, _read_image(p)) for p in sources)
    else:
        decoded, video_fps, count = _video_frames(path)
        stream = ((None, img) for img in decoded)
    if t_file is not None:
        time_source, rate = "timestamps", None
    elif fps is not None:
        time_source, rate = "fps", float(fps)
    elif video_fps is not None:
        time_source, rate = "container", video_fps
    else:
        raise ValueError(f"{path}: the video gives no frame rate: give fps (--fps N) or a "
                         "timestamps file (--timestamps FILE)")

    with staged_log(out_dir) as log:
        (log / FRAMES_DIR).mkdir()
        if progress:
            from tqdm import tqdm
            stream = tqdm(stream, total=count, desc="import", unit="frame")
        files = []
        for k, (src, img) in enumerate(stream):
            where = src if src is not None else f"{path}, frame {k}"
            if img.shape[:2] != (cam.height, cam.width):
                raise _err(calib, f"calibration is for {cam.width} x {cam.height} images but "
                                  f"{where} is {img.shape[1]} x {img.shape[0]}")
            if t_file is not None and k >= len(t_file):
                raise _err(timestamps, f"{len(t_file)} timestamps but {path} has more frames")
            if src is not None:
                rel = frame_file(k, src.suffix.lower())
                shutil.copyfile(src, log / rel)
            else:
                rel = frame_file(k, FRAME_FORMATS[frame_format])
                grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
                params = [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION] \
                    if frame_format == "png" else []
                if not cv2.imwrite(str(log / rel), grey, params):
                    raise OSError(f"{Path(out_dir) / rel}: could not write image")
            files.append(rel)
        if not files:
            raise _err(path, "holds no frames")
        if t_file is not None and len(t_file) != len(files):
            raise _err(timestamps, f"{len(t_file)} timestamps for the {len(files)} frames of "
                                   f"{path}")
        t = t_file if t_file is not None else np.arange(len(files)) / rate
        table = {"frame": np.arange(len(files)), "t_s": np.asarray(t, dtype=float),
                 "file": np.array(files, dtype=object)}
        write_camera(log / CAMERA_FILE, cam)
        write_frames(log / FRAMES_FILE, table)
    return VideoImport(camera=cam, frames=table, calibration_format=cal.format,
                       mount=mount_source, time_source=time_source, fps=rate)
