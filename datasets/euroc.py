"""Import a EuRoC MAV / ASL-format recording as a vgraph log.

A recording holds ``mav0/cam0/`` (``data.csv``: ``#timestamp [ns],filename``; ``data/`` with the
images; ``sensor.yaml``: intrinsics, distortion, ``T_BS``, ``resolution``, ``rate_hz``) and
``mav0/imu0/`` (``data.csv``: timestamp, gyro ``w_RS_S_x,y,z`` in rad/s, accelerometer in m/s^2;
optional ``sensor.yaml`` with the IMU's own ``T_BS``). Its ``sensor.yaml`` files start with
OpenCV's ``%YAML:1.0`` directive, which PyYAML rejects; that line (and a ``---`` after it) is
skipped before parsing.

Cameras: ``camera_model: pinhole`` with ``distortion_model: radial-tangential`` (EuRoC) or
``equidistant`` (TUM-VI's fisheye, ``k1 k2 k3 k4``; its pixels more than 90 deg off the axis have
no normalised coordinates and their tracks are left out of the flow).

Ground truth, where the recording has it: ``mav0/state_groundtruth_estimate0/data.csv``
(``#timestamp, p_RS_R_x [m], ..., q_RS_w [], ..., v_RS_R_x [m s^-1], ..., b_w_RS_S_x [rad s^-1],
...``: the IMU's pose, velocity and biases from the motion-capture fit). Its gyro bias
``b_w_RS_S`` is interpolated to the gyro's samples (held at its first and last value outside
its span) and subtracted. Its velocity, turned into the body frame (``v_B = R_BS(imu) R_RS^T
v_RS_R``, ``R_RS`` from ``q_RS``), gives the translation direction at each frame.

The log written: ``camera.yaml``, ``frames/`` (the images, copied or linked, renumbered
``000000.png, ...``) with ``frames.csv`` (``frame,t_s,file``), and ``truth.csv`` with
``t_s,p_rad_s,q_rad_s,r_rad_s`` (the gyro, bias-corrected where the ground truth has the bias,
resampled to the frame times) and, with a ground truth, ``speed_m_s`` (``|v_B|``) and
:data:`TRUTH_DIRECTION_COLUMNS` ``vel_dir_x_body, vel_dir_y_body, vel_dir_z_body``: the unit
vector of the body-frame velocity, empty (NaN) at frames outside the ground truth's span or
slower than ``min_speed_m_s``. EuRoC has no air data, so there are no
``alpha_rad``/``beta_rad`` columns (its body frame is no aircraft's either). ``t_s`` counts
seconds from the first frame kept; frames outside the gyro's time span are dropped. Run
``vgraph track`` (or :func:`vgraph.tracker.track_log`) on the result to get ``tracks.csv``.
The log is assembled in a hidden folder beside the output and moved in only once complete: a
failed import leaves nothing behind (and an old log, with ``force``, as it was).

Axes. vgraph's body frame is the aircraft's (x nose, y right wing, z down); a EuRoC rig has no
nose. Here the *body frame is EuRoC's body frame B*, which in EuRoC is the IMU's sensor frame
(``imu0`` ``T_BS`` is the identity; on the VI-sensor its axes are roughly x up, y right, z
forward along the camera). The import does not re-orient it:

* ``R_body_camera`` = rotation part of cam0's ``T_BS`` (``T_BS`` maps camera coordinates to body
  coordinates, so its rotation's columns are the camera's OpenCV x, y, z axes in B: exactly
  vgraph's convention). cam0's translation (a few cm) is ignored: the flow model puts the camera
  at the centre of gravity.
* ``p_rad_s, q_rad_s, r_rad_s`` = the gyro rate about B's x, y, z, i.e. ``R_BS(imu) @ w_RS_S``
  (the raw gyro when the IMU's ``T_BS`` is the identity or absent).

Every estimator works in the camera frame (``omega_cam = R_body_paper.T @ omega_body``) and
reports body rates through the same ``R_body_camera``, so its estimates are comparable with this
truth component by component, though "roll/pitch/yaw" here mean rates about B's axes.
"""
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from vgraph.datasets.camera import CameraModel
from vgraph.datasets.camera_yaml import load_yaml, without_opencv_header
from vgraph.datasets.csv_tables import read_text
from vgraph.datasets.flightlog import (CAMERA_FILE, FRAMES_DIR, FRAMES_FILE,
                                       TRUTH_DIRECTION_COLUMNS, TRUTH_FILE, LogFormatError,
                                       check_log_directory, frame_file, staged_log,
                                       write_camera, write_frames, write_truth)
from vgraph.factors import frames as axes


#: Ground-truth folder of a EuRoC recording.
GROUNDTRUTH = "state_groundtruth_estimate0"
#: Columns of its ``data.csv`` in EuRoC's order (the header's names, units dropped); used when
#: the file has no header.
GROUNDTRUTH_COLUMNS = ("timestamp", "p_RS_R_x", "p_RS_R_y", "p_RS_R_z", "q_RS_w", "q_RS_x",
                       "q_RS_y", "q_RS_z", "v_RS_R_x", "v_RS_R_y", "v_RS_R_z", "b_w_RS_S_x",
                       "b_w_RS_S_y", "b_w_RS_S_z", "b_a_RS_S_x", "b_a_RS_S_y", "b_a_RS_S_z")
#: Truth column of the body-frame speed, m/s.
TRUTH_SPEED_COLUMN = "speed_m_s"
#: Default slowest speed with a direction in truth, m/s: a hovering MAV's velocity direction is
#: noise of the motion-capture fit.
MIN_SPEED_M_S = 0.2
#: Distortion model names of an equidistant (fisheye) camera in a ``sensor.yaml``.
_EQUIDISTANT = ("equidistant", "equi", "fisheye", "kannala-brandt", "kannala_brandt")


@dataclass
class EurocImport:
    """What :func:`import_euroc` wrote.

    Attributes
    ----------
    camera : CameraModel
    frames : table
        ``frame``, ``t_s``, ``file`` (relative to the log directory).
    truth : table
        ``t_s, p_rad_s, q_rad_s, r_rad_s``, body (EuRoC B) axes, rad/s; with a ground truth
        also ``speed_m_s`` and :data:`TRUTH_DIRECTION_COLUMNS` (NaN where unknown).
    n_dropped : int
        Frames left out because the gyro does not cover their time.
    bias_subtracted : bool
        The ground truth's gyro bias was subtracted.
    n_direction : int
        Frames with a velocity direction in truth.
    """

    camera: CameraModel
    frames: dict
    truth: dict
    n_dropped: int
    bias_subtracted: bool = False
    n_direction: int = 0


def _err(path, problem):
    return LogFormatError(f"{path}: {problem}")


def read_sensor_yaml(path):
    """Parse a EuRoC ``sensor.yaml`` (with or without the ``%YAML:1.0`` header).

    Returns
    -------
    dict
    """
    path = Path(path)
    if not path.is_file():
        raise _err(path, "no such file")
    # read_text names the file when it is not UTF-8, too large or not a regular file.
    data = load_yaml(path, without_opencv_header(read_text(str(path))), prefix_line=False)
    if not isinstance(data, dict):
        raise _err(path, "expected a mapping of keys to values")
    return data


def _numbers(path, data, key, n):
    """``data[key]`` as a float array of length ``n``."""
    if key not in data:
        raise _err(path, f"missing key {key!r}")
    v = data[key]
    try:
        a = np.asarray(v, dtype=float).ravel()
    except (TypeError, ValueError):
        raise _err(path, f"{key} must be a list of {n} numbers, got {v!r}") from None
    if a.size != n or not np.all(np.isfinite(a)):
        raise _err(path, f"{key} must be a list of {n} finite numbers, got {v!r}")
    return a


def _transform(path, data, key="T_BS"):
    """4x4 matrix from EuRoC's ``{rows: 4, cols: 4, data: [...]}`` form."""
    if key not in data:
        raise _err(path, f"missing key {key!r}")
    block = data[key]
    if not isinstance(block, dict) or "data" not in block:
        raise _err(path, f"{key} must have rows, cols and data")
    if int(block.get("rows", 4)) != 4 or int(block.get("cols", 4)) != 4:
        raise _err(path, f"{key} must be 4 x 4, got {block.get('rows')} x {block.get('cols')}")
    T = _numbers(path, block, "data", 16).reshape(4, 4)
    return T


def _rotation_of(path, T, key="T_BS"):
    """Nearest rotation to the 3x3 block of ``T`` (EuRoC prints ~10 digits)."""
    R = T[:3, :3]
    if not axes.is_rotation(R, tol=1e-3):
        raise _err(path, f"{key} rotation part is not a rotation matrix: {R.tolist()}")
    return axes.nearest_rotation(R)


def read_euroc_camera(path):
    """Camera model from a EuRoC camera ``sensor.yaml``.

    Parameters
    ----------
    path : path
        ``mav0/cam0/sensor.yaml``.

    Returns
    -------
    CameraModel
        Pinhole with OpenCV distortion ``k1 k2 p1 p2 0``, or (``distortion_model:
        equidistant``, TUM-VI) an ``equidistant`` lens ``k1 k2 k3 k4``; ``R_body_camera`` =
        rotation of ``T_BS``.

    Raises
    ------
    LogFormatError
        Missing keys, a camera model other than pinhole, a distortion model other than
        radial-tangential or equidistant, bad numbers.
    """
    path = Path(path)
    data = read_sensor_yaml(path)
    model = str(data.get("camera_model", "pinhole")).strip().lower()
    if model != "pinhole":
        raise _err(path, f"camera_model {model!r} is not supported (only pinhole)")
    dist_model = str(data.get("distortion_model", "radial-tangential")).strip().lower()
    if dist_model not in ("radial-tangential", "radtan", "plumb_bob") + _EQUIDISTANT:
        raise _err(path, f"distortion_model {dist_model!r} is not supported "
                         "(radial-tangential, OpenCV's k1 k2 p1 p2, or equidistant, "
                         "cv2.fisheye's k1 k2 k3 k4)")
    fu, fv, cu, cv = _numbers(path, data, "intrinsics", 4)
    k = _numbers(path, data, "distortion_coefficients", 4)
    w, h = _numbers(path, data, "resolution", 2)
    if w != int(w) or h != int(h) or w < 1 or h < 1:
        raise _err(path, f"resolution must be two positive integers, got {data['resolution']!r}")
    if fu <= 0 or fv <= 0:
        raise _err(path, f"focal lengths must be positive, got {fu}, {fv}")
    R = _rotation_of(path, _transform(path, data))
    fisheye = dist_model in _EQUIDISTANT
    return CameraModel(width=int(w), height=int(h), fx=float(fu), fy=float(fv), cx=float(cu),
                       cy=float(cv), R_body_camera=R,
                       distortion=np.array(k) if fisheye else np.array([*k, 0.0]),
                       lens="equidistant" if fisheye else "pinhole-radtan")


def _read_rows(path, n_columns):
    """Rows of a EuRoC CSV: comment header ``#...``, then comma-separated fields.

    Returns
    -------
    list of (line number, list of str)
    """
    path = Path(path)
    if not path.is_file():
        raise _err(path, "no such file")
    rows = []
    for n, line in enumerate(read_text(str(path)).splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = [p.strip() for p in s.split(",")]
        if len(parts) < n_columns:
            raise _err(path, f"line {n}: expected {n_columns} fields, got {len(parts)}")
        rows.append((n, parts))
    if not rows:
        raise _err(path, "no data rows")
    return rows


def _timestamps(path, rows):
    """Integer nanosecond timestamps, strictly increasing."""
    try:
        ts = np.array([int(p[0]) for _, p in rows], dtype=np.int64)
    except ValueError:
        bad = next(n for n, p in rows if not p[0].lstrip("-").isdigit())
        raise _err(path, f"line {bad}: timestamp must be an integer (ns)") from None
    d = np.diff(ts)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0)) + 1
        raise _err(path, f"line {rows[i][0]}: timestamps must be strictly increasing "
                         f"({ts[i]} after {ts[i - 1]})")
    return ts


def read_euroc_images(cam_dir):
    """Frame timestamps and image paths of ``mav0/camN``.

    Returns
    -------
    t_ns : array, shape (F,), int64
    paths : list of Path
    """
    cam_dir = Path(cam_dir)
    csv = cam_dir / "data.csv"
    rows = _read_rows(csv, 2)
    ts = _timestamps(csv, rows)
    paths = [cam_dir / "data" / p[1] for _, p in rows]
    # data.csv is the recording's, not ours: a name like /etc/passwd or ../../x must not make
    # the import copy (or link) a file from outside the image folder into the log.
    data_dir = (cam_dir / "data").resolve()
    for (n, p), path in zip(rows, paths):
        if not path.resolve().is_relative_to(data_dir):
            raise _err(csv, f"line {n}: image {p[1]!r} is outside {cam_dir / 'data'}; "
                            "data.csv must name files inside that folder")
    missing = [(n, p) for (n, _), p in zip(rows, paths) if not p.is_file()]
    if missing:
        n, p = missing[0]
        raise _err(csv, f"line {n}: image {p} is missing ({len(missing)} missing in all)")
    return ts, paths


def read_euroc_gyro(imu_dir):
    """Gyro samples of ``mav0/imuN`` in EuRoC's body frame B.

    Returns
    -------
    t_ns : array, shape (N,), int64
    omega : array, shape (N, 3)
        ``R_BS @ w_RS_S``, rad/s (``R_BS`` from the IMU's ``sensor.yaml``, identity if absent).
    """
    imu_dir = Path(imu_dir)
    csv = imu_dir / "data.csv"
    rows = _read_rows(csv, 4)
    ts = _timestamps(csv, rows)
    try:
        w = np.array([[float(x) for x in p[1:4]] for _, p in rows])
    except ValueError:
        raise _err(csv, "gyro columns 2-4 must be numbers (rad/s)") from None
    bad = ~np.all(np.isfinite(w), axis=1)
    if bad.any():
        raise _err(csv, f"line {rows[int(np.argmax(bad))][0]}: non-finite gyro value")
    return ts, w @ imu_rotation(imu_dir).T


def imu_rotation(imu_dir):
    """``R_BS`` of ``mav0/imuN`` (rotation of its ``sensor.yaml``'s ``T_BS``; identity if the
    file or the key is absent), shape (3, 3)."""
    yaml_path = Path(imu_dir) / "sensor.yaml"
    if yaml_path.is_file():
        data = read_sensor_yaml(yaml_path)
        if "T_BS" in data:
            return _rotation_of(yaml_path, _transform(yaml_path, data))
    return np.eye(3)


def _header_names(path):
    """Column names of a EuRoC CSV's ``#`` header line (units in brackets dropped), or None."""
    for line in read_text(str(path)).splitlines():
        s = line.strip()
        if not s:
            continue
        if not s.startswith("#"):
            return None
        return [p.split("[")[0].strip().lstrip("#").strip() for p in s.split(",")]
    return None


def read_euroc_groundtruth(gt_dir):
    """The ground truth of ``mav0/state_groundtruth_estimate0``.

    Returns
    -------
    dict
        ``t_ns`` (N,) int64; ``q_RS`` (N, 4) unit quaternions ``w x y z`` (sign made continuous)
        or None; ``v_R`` (N, 3), m/s, or None; ``b_w`` (N, 3) gyro bias in the IMU's axes,
        rad/s, or None. A group is None when the file lacks all its columns.

    Raises
    ------
    LogFormatError
        Naming the file (and line): a group with some of its columns only, fields missing or
        not numbers, non-finite values, timestamps not strictly increasing, a quaternion far
        from unit length.
    """
    csv = Path(gt_dir) / "data.csv"
    if not csv.is_file():
        raise _err(csv, "no such file")
    names = _header_names(csv) or list(GROUNDTRUTH_COLUMNS)
    rows = _read_rows(csv, len(names))
    ts = _timestamps(csv, rows)
    index = {n: i for i, n in enumerate(names)}

    def group(cols):
        have = [c for c in cols if c in index]
        if not have:
            return None
        if len(have) < len(cols):
            missing = [c for c in cols if c not in index]
            raise _err(csv, f"has {', '.join(have)} but not {', '.join(missing)}")
        out = np.empty((len(rows), len(cols)))
        for r, (n, parts) in enumerate(rows):
            try:
                out[r] = [float(parts[index[c]]) for c in cols]
            except ValueError:
                raise _err(csv, f"line {n}: {', '.join(cols)} must be numbers") from None
        bad = ~np.all(np.isfinite(out), axis=1)
        if bad.any():
            raise _err(csv, f"line {rows[int(np.argmax(bad))][0]}: non-finite "
                            f"{cols[0][:-2]} value")
        return out

    q = group(("q_RS_w", "q_RS_x", "q_RS_y", "q_RS_z"))
    if q is not None:
        norm = np.linalg.norm(q, axis=1)
        bad = np.abs(norm - 1.0) > 1e-2
        if bad.any():
            i = int(np.argmax(bad))
            raise _err(csv, f"line {rows[i][0]}: q_RS has length {norm[i]:.6g}, not a unit "
                            "quaternion")
        q = q / norm[:, None]
        # q and -q are one rotation: make neighbours agree so that interpolation is short.
        flip = np.concatenate([[1.0], np.sign(np.sum(q[1:] * q[:-1], axis=1))])
        q = q * np.cumprod(np.where(flip == 0, 1.0, flip))[:, None]
    return {"t_ns": ts, "q_RS": q, "v_R": group(("v_RS_R_x", "v_RS_R_y", "v_RS_R_z")),
            "b_w": group(("b_w_RS_S_x", "b_w_RS_S_y", "b_w_RS_S_z"))}


def _rotation_from_quaternion(q):
    """Rotation matrices (N, 3, 3) of unit quaternions (N, 4) ``w x y z``."""
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=1)


def _interp_columns(t, ts, values):
    """Each column of ``values`` (N, k) linearly interpolated at ``t`` (F,): (F, k)."""
    return np.column_stack([np.interp(t, ts, values[:, i]) for i in range(values.shape[1])])


def body_velocity_direction(t_s, gt_t_s, gt, R_BS_imu, min_speed_m_s=MIN_SPEED_M_S):
    """Body-frame speed and velocity direction at times ``t_s`` from a ground truth.

    Parameters
    ----------
    t_s : array, shape (F,)
        Times, s, on the clock of ``gt_t_s``.
    gt_t_s : array, shape (N,)
        Ground-truth times, s.
    gt : dict
        From :func:`read_euroc_groundtruth` (``q_RS`` and ``v_R`` not None).
    R_BS_imu : array, shape (3, 3)
        The IMU's mount in the body frame (:func:`imu_rotation`).
    min_speed_m_s : float
        Slower frames get no direction, m/s.

    Returns
    -------
    speed : array, shape (F,)
        ``|v_B|``, m/s; NaN outside the ground truth's span.
    direction : array, shape (F, 3)
        ``v_B / |v_B|`` in body axes; NaN outside the span or below ``min_speed_m_s``.
    """
    inside = (t_s >= gt_t_s[0]) & (t_s <= gt_t_s[-1])
    q = _interp_columns(t_s, gt_t_s, gt["q_RS"])
    q /= np.linalg.norm(q, axis=1)[:, None]
    v_R = _interp_columns(t_s, gt_t_s, gt["v_R"])
    # v_S = R_RS^T v_R, then into the body frame.
    v_S = np.einsum("fji,fj->fi", _rotation_from_quaternion(q), v_R)
    v_B = v_S @ np.asarray(R_BS_imu, dtype=float).T
    speed = np.linalg.norm(v_B, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        direction = v_B / speed[:, None]
    direction[~inside | ~(speed >= min_speed_m_s)] = np.nan
    speed[~inside] = np.nan
    return speed, direction


def _window_mean(t, ts, w, half):
    """Mean over ``[t - half, t + half]`` of the piecewise-linear signal through ``(ts, w)``.

    ``t`` (F,), ``ts`` (N,), ``w`` (N, 3); windows must lie inside ``[ts[0], ts[-1]]``.
    """
    dt = np.diff(ts)
    cum = np.concatenate([np.zeros((1, w.shape[1])),
                          np.cumsum(0.5 * (w[1:] + w[:-1]) * dt[:, None], axis=0)])

    def integral(x):
        i = np.clip(np.searchsorted(ts, x, side="right") - 1, 0, len(ts) - 2)
        s = (x - ts[i])[:, None]
        slope = (w[i + 1] - w[i]) / dt[i][:, None]
        return cum[i] + w[i] * s + 0.5 * slope * s * s

    return (integral(t + half) - integral(t - half)) / (2.0 * half)


def _find_mav0(path):
    path = Path(path)
    for cand in (path / "mav0", path):
        if (cand / "cam0").is_dir() or (cand / "imu0").is_dir():
            return cand
    raise LogFormatError(f"{path}: not a EuRoC recording (no mav0/cam0 or cam0 folder)")


def import_euroc(path, out_dir, camera="cam0", imu="imu0", link=False, gyro_window_s=0.0,
                 groundtruth=GROUNDTRUTH, subtract_gyro_bias=True, min_speed_m_s=MIN_SPEED_M_S,
                 progress=False, force=False):
    """Turn a EuRoC / ASL / TUM-VI recording into a log directory (without tracks).

    Parameters
    ----------
    path : path
        The recording: a folder holding ``mav0/``, or ``mav0`` itself.
    out_dir : path
        Log directory to write (created if needed).
    camera, imu : str
        Sensor folders under ``mav0``.
    link : bool
        Symlink the images instead of copying them.
    gyro_window_s : float
        0: gyro linearly interpolated at each frame time; > 0: its mean over a window of this
        length centred on the frame time (e.g. one frame period, to match flow measured between
        frames), s.
    groundtruth : str or None
        Ground-truth folder under ``mav0``, used where present (None: ignored).
    subtract_gyro_bias : bool
        Subtract the ground truth's gyro bias ``b_w_RS_S`` where it has one.
    min_speed_m_s : float
        Frames slower than this get no velocity direction in truth, m/s.
    progress : bool
        Progress bar on stderr.
    force : bool
        Replace an existing log in ``out_dir`` (only once the new one is complete). Without it
        a non-empty ``out_dir`` is refused before any work; a directory holding files that are
        not a log's is always refused.

    Returns
    -------
    EurocImport

    Raises
    ------
    LogFormatError
        Missing or malformed files, images of another size than ``resolution``, no frame inside
        the gyro's time span, image names in ``data.csv`` outside its ``data/`` folder.
    ValueError
        A bad ``gyro_window_s`` or ``min_speed_m_s``.
    OSError
        ``out_dir`` not empty (without ``force``) or not writable.
    """
    if not np.isfinite(gyro_window_s) or gyro_window_s < 0:
        raise ValueError(f"gyro_window_s must be a finite number >= 0, got {gyro_window_s!r}")
    if not np.isfinite(min_speed_m_s) or min_speed_m_s < 0:
        raise ValueError(f"min_speed_m_s must be a finite number >= 0, got {min_speed_m_s!r}")
    check_log_directory(out_dir, force=force)       # before reading the recording
    mav0 = _find_mav0(path)
    cam_dir, imu_dir = mav0 / camera, mav0 / imu
    cam = read_euroc_camera(cam_dir / "sensor.yaml")
    t_img, img_paths = read_euroc_images(cam_dir)
    t_imu, omega = read_euroc_gyro(imu_dir)
    if len(t_imu) < 2:
        raise _err(imu_dir / "data.csv", "need at least two gyro samples")
    gt = None
    if groundtruth is not None and (mav0 / groundtruth).is_dir():
        gt = read_euroc_groundtruth(mav0 / groundtruth)

    # Frames whose (window around the) time the gyro covers; times relative to the first IMU
    # sample in float seconds (ns integers would lose nothing, floats of ~1e18 ns would).
    half = 0.5 * gyro_window_s
    ts_imu = (t_imu - t_imu[0]) * 1e-9
    ts_img = (t_img - t_imu[0]) * 1e-9
    keep = (ts_img - half >= ts_imu[0]) & (ts_img + half <= ts_imu[-1])
    if not keep.any():
        raise _err(imu_dir / "data.csv", "the gyro does not cover the time of any frame of "
                                         f"{cam_dir / 'data.csv'}")
    ts_img, img_paths = ts_img[keep], [p for p, k in zip(img_paths, keep) if k]
    R_BS_imu = imu_rotation(imu_dir)
    bias_subtracted = False
    if gt is not None:
        ts_gt = (gt["t_ns"] - t_imu[0]) * 1e-9
        if subtract_gyro_bias and gt["b_w"] is not None:
            # The bias drifts slowly: held at its end values outside the ground truth's span.
            omega = omega - _interp_columns(ts_imu, ts_gt, gt["b_w"]) @ R_BS_imu.T
            bias_subtracted = True
    if half > 0:
        w = _window_mean(ts_img, ts_imu, omega, half)
    else:
        w = _interp_columns(ts_img, ts_imu, omega)

    first = cv2.imread(str(img_paths[0]), cv2.IMREAD_UNCHANGED)
    if first is None:
        raise _err(img_paths[0], "cannot read image")
    if first.shape[:2] != (cam.height, cam.width):
        raise _err(cam_dir / "sensor.yaml", f"resolution {cam.width} x {cam.height} but "
                   f"{img_paths[0].name} is {first.shape[1]} x {first.shape[0]}")

    t_rel = ts_img - ts_img[0]
    truth = {"t_s": t_rel, "p_rad_s": w[:, 0], "q_rad_s": w[:, 1], "r_rad_s": w[:, 2]}
    n_direction = 0
    if gt is not None and gt["q_RS"] is not None and gt["v_R"] is not None:
        speed, direction = body_velocity_direction(ts_img, ts_gt, gt, R_BS_imu, min_speed_m_s)
        truth[TRUTH_SPEED_COLUMN] = speed
        truth.update(zip(TRUTH_DIRECTION_COLUMNS, direction.T))
        n_direction = int(np.isfinite(direction[:, 0]).sum())

    with staged_log(out_dir) as log:
        (log / FRAMES_DIR).mkdir()
        files = []
        it = enumerate(img_paths)
        if progress:
            from tqdm import tqdm
            it = tqdm(it, total=len(img_paths), desc="import", unit="frame")
        for k, src in it:
            rel = frame_file(k, src.suffix.lower())
            if link:
                os.symlink(src.resolve(), log / rel)
            else:
                shutil.copyfile(src, log / rel)
            files.append(rel)
        frames = {"frame": np.arange(len(files)), "t_s": t_rel,
                  "file": np.array(files, dtype=object)}
        write_camera(log / CAMERA_FILE, cam)
        write_frames(log / FRAMES_FILE, frames)
        write_truth(log / TRUTH_FILE, truth)
    return EurocImport(camera=cam, frames=frames, truth=truth, n_dropped=int((~keep).sum()),
                       bias_subtracted=bias_subtracted, n_direction=n_direction)
