"""Camera calibration files from other tools, read into the project's :class:`CameraModel`.

Three formats, told apart by their content (not their file name):

OpenCV (``cv2.FileStorage``, YAML or XML)
    What OpenCV's calibration sample and most scripts write: ``image_width``, ``image_height``,
    ``camera_matrix`` (3 x 3) and ``distortion_coefficients`` (OpenCV order ``k1 k2 p1 p2
    [k3 ...]``), as ``!!opencv-matrix`` / ``type_id="opencv-matrix"`` nodes or as plain
    ``{rows, cols, data}`` mappings (ROS ``camera_info`` YAML, whose ``distortion_model`` must
    then be ``plumb_bob`` or ``rational_polynomial`` with zero extra terms). A fisheye
    calibration (``cv2.fisheye.calibrate``: the calibration sample's ``fisheye_model: 1``, or a
    ``distortion_model`` of ``equidistant`` / ``fisheye``) holds ``k1 k2 k3 k4`` and is read as
    an ``equidistant`` lens. OpenCV's YAML header (``%YAML:1.0`` or ``%YAML 1.2`` and ``---``) is
    accepted. No mount.
Kalibr camchain (``camchain.yaml`` / ``camchain-imucam.yaml``)
    ``cam0:`` (or the ``camera`` asked for) with ``camera_model: pinhole``, ``intrinsics: [fu,
    fv, pu, pv]``, ``distortion_model: radtan`` (``distortion_coeffs: [k1, k2, r1, r2]``),
    ``equidistant`` (``[k1, k2, k3, k4]``, an ``equidistant`` lens) or ``none``,
    ``resolution: [width, height]`` and optional ``T_cam_imu`` (4 x 4, maps IMU
    coordinates to camera coordinates). The mount is ``R_body_camera = R_cam_imu^T``: the
    IMU's axes are taken as the body's (x nose, y right wing, z down, as a flight controller's
    IMU), and the lever arm is ignored (the flow model puts the camera at the centre of gravity).
vgraph's own ``camera.yaml``
    :func:`vgraph.datasets.camera_yaml.read_camera`; it gives the mount.

Omnidirectional (Kalibr ``omni``, ``ds``, ``eucm``), field-of-view and other models are refused
with a message saying so: the log's camera holds the pinhole model with OpenCV's
radial-tangential distortion or the equidistant fisheye model. Every problem raises one
:class:`~vgraph.datasets.csv_tables.LogFormatError` naming the file (and the line or key).
"""
import math
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace

import numpy as np
import yaml

from vgraph.datasets.camera import CameraModel
from vgraph.datasets.camera_yaml import _StrictLoader, read_camera, without_opencv_header
from vgraph.datasets.csv_tables import LogFormatError, location, read_text
from vgraph.factors import frames as axes

def _turned(yaw_right_rad=0.0, pitch_down_rad=0.0):
    """The nose camera yawed right, then pitched down (the 3-2-1 sequence of an attitude)."""
    return axes.rotation_ned_from_body(0.0, -pitch_down_rad, yaw_right_rad) @ \
        axes.R_BODY_CAMERA_NOSE


#: Named camera mounts (``R_body_camera``: columns are the OpenCV camera axes in body axes).
#: ``nose`` looks forward (the paper's), ``tail`` backward, ``down`` at the ground with the
#: image's top towards the nose, ``right`` / ``left`` out of a wing with the image's top up.
MOUNTS = {
    "nose": axes.R_BODY_CAMERA_NOSE.copy(),
    "down": _turned(pitch_down_rad=0.5 * math.pi),
    "right": _turned(yaw_right_rad=0.5 * math.pi),
    "left": _turned(yaw_right_rad=-0.5 * math.pi),
    "tail": _turned(yaw_right_rad=math.pi),
}
for _R in MOUNTS.values():
    _R[np.abs(_R) < 1e-12] = 0.0     # exact zeros in camera.yaml, not 6e-17
    _R.setflags(write=False)

#: Distortion models accepted, by the names the formats use (all OpenCV's radial-tangential).
_RADTAN = ("radtan", "radial-tangential", "plumb_bob", "rational_polynomial", "none")
_FISHEYE = ("equidistant", "fisheye", "kannala_brandt", "equi")
#: Camera keys of a Kalibr camchain.
_CAM_KEY = re.compile(r"cam[0-9]+$")


@dataclass(frozen=True)
class Calibration:
    """A camera read from a calibration file.

    Attributes
    ----------
    camera : CameraModel
        Intrinsics and distortion; ``R_body_camera`` is the file's mount where it has one,
        else the nose camera's.
    format : str
        ``"opencv"``, ``"kalibr"`` or ``"vgraph"``.
    has_mount : bool
        The file gave the mount (Kalibr ``T_cam_imu``, vgraph ``R_body_camera``).
    path : str
    """

    camera: CameraModel
    format: str
    has_mount: bool
    path: str


def mount_rotation(name):
    """``R_body_camera`` of a named mount (:data:`MOUNTS`), shape (3, 3).

    Raises
    ------
    ValueError
        Unknown name (the message lists the known ones).
    """
    try:
        return np.array(MOUNTS[name], dtype=float)
    except KeyError:
        raise ValueError(f"unknown mount {name!r} (known: {', '.join(MOUNTS)})") from None


# ---------------------------------------------------------------------------------------------
# Parsing

class _CalibrationLoader(_StrictLoader):
    """vgraph's strict YAML loader that also reads OpenCV's ``!!opencv-matrix`` nodes."""


def _opencv_matrix(loader, node):
    return dict(loader.construct_mapping(node, deep=True), _opencv_matrix=True)


_CalibrationLoader.add_constructor("tag:yaml.org,2002:opencv-matrix", _opencv_matrix)


def _load_yaml(path, text):
    """Parse YAML, OpenCV's header lines blanked (keeping line numbers)."""
    try:
        return yaml.load(without_opencv_header(text), Loader=_CalibrationLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise LogFormatError(f"{location(path, line)}: not a calibration file: YAML error: "
                             f"{problem}") from None


def _xml_value(path, el):
    """An OpenCV FileStorage XML element as Python: number, string, list or matrix dict."""
    if el.get("type_id") == "opencv-matrix":
        out = {"_opencv_matrix": True}
        for child in el:
            out[child.tag] = (child.text or "").split() if child.tag == "data" else \
                (child.text or "").strip()
        return out
    if len(el):
        return {child.tag: _xml_value(path, child) for child in el}
    text = (el.text or "").strip()
    parts = text.split()
    try:
        nums = [float(p) for p in parts]
    except ValueError:
        return text
    return nums[0] if len(nums) == 1 else nums


def _load_xml(path, text):
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        line = exc.position[0] if getattr(exc, "position", None) else None
        raise LogFormatError(f"{location(path, line)}: not a calibration file: XML error: "
                             f"{str(exc).split(':')[0]}") from None
    if root.tag != "opencv_storage":
        raise LogFormatError(f"{path}: XML root is <{root.tag}>, expected OpenCV's "
                             "<opencv_storage> (a cv2.FileStorage file)")
    return {child.tag: _xml_value(path, child) for child in root}


def _fail(path, problem):
    raise LogFormatError(f"{path}: {problem}")


def _numbers(path, value, key, sizes):
    """``value`` as a finite float array whose length is one of ``sizes``."""
    if isinstance(value, dict):              # {rows, cols, data} (opencv-matrix or ROS)
        if "data" not in value:
            _fail(path, f"{key} has no data")
        try:
            rows, cols = int(float(value.get("rows", 0))), int(float(value.get("cols", 0)))
        except (TypeError, ValueError):
            _fail(path, f"{key}: rows and cols must be integers")
        value = value["data"]
        if rows * cols and isinstance(value, list) and len(value) != rows * cols:
            _fail(path, f"{key} is {rows} x {cols} but holds {len(value)} numbers")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list) or any(isinstance(v, bool) for v in value):
        _fail(path, f"{key} must be a list of numbers, got {value!r}")
    try:
        a = np.array([float(v) for v in value], dtype=float)
    except (TypeError, ValueError):
        _fail(path, f"{key} must hold numbers, got {value!r}")
    if a.size not in sizes:
        want = " or ".join(map(str, sizes))
        _fail(path, f"{key} must hold {want} numbers, got {a.size}")
    if not np.all(np.isfinite(a)):
        _fail(path, f"{key} must hold finite numbers, got {a.tolist()}")
    return a


def _size(path, w, h, key):
    for name, v in (("width", w), ("height", h)):
        if v != int(v) or v < 1:
            _fail(path, f"{key}: image {name} must be a positive integer, got {v!r}")
    return int(w), int(h)


def _distortion5(path, k, key):
    """OpenCV's ``k1 k2 p1 p2 k3`` from 4, 5 or more coefficients (extra ones must be 0)."""
    if k.size > 5 and np.any(k[5:] != 0):
        _fail(path, f"{key} has {k.size} coefficients with nonzero terms beyond k3 (OpenCV's "
                    "rational or thin-prism model); only k1 k2 p1 p2 k3 are supported")
    return np.concatenate([k, np.zeros(5)])[:5]


def _camera(path, width, height, K_or_f, dist, lens="pinhole-radtan"):
    fx, fy, cx, cy = K_or_f
    if fx <= 0 or fy <= 0:
        _fail(path, f"focal lengths must be positive, got fx={fx}, fy={fy}")
    return CameraModel(width=width, height=height, fx=float(fx), fy=float(fy), cx=float(cx),
                       cy=float(cy), distortion=dist, lens=lens)


def _is_opencv_fisheye(path, data, model):
    """Whether an OpenCV file holds a ``cv2.fisheye`` calibration: ``fisheye_model`` nonzero
    (OpenCV's calibration sample) or a fisheye ``distortion_model`` name."""
    flag = data.get("fisheye_model", 0)
    if isinstance(flag, list) and len(flag) == 1:
        flag = flag[0]
    if isinstance(flag, bool) or not isinstance(flag, (int, float)) or flag not in (0, 1):
        _fail(path, f"fisheye_model must be 0 or 1, got {flag!r}")
    return bool(flag) or model in _FISHEYE


def from_opencv_mapping(path, data):
    """The camera of an OpenCV/ROS calibration mapping, checked as a calibration file's.

    Parameters
    ----------
    path : path or str
        What to name in errors (the file, or e.g. a bag's CameraInfo topic).
    data : dict
        ``camera_matrix`` and ``distortion_coefficients`` (each ``rows``, ``cols``, ``data``),
        ``image_width``, ``image_height`` (px), optional ``distortion_model`` (default
        ``plumb_bob``) and ``fisheye_model``.

    Returns
    -------
    CameraModel
        With the default mount (no mount in an OpenCV file).

    Raises
    ------
    LogFormatError
        A missing key, an unsupported distortion model or a malformed value, naming ``path``.
    """
    for key in ("camera_matrix", "distortion_coefficients", "image_width", "image_height"):
        if key not in data:
            _fail(path, f"missing key {key!r} (an OpenCV calibration file has camera_matrix, "
                        "distortion_coefficients, image_width, image_height)")
    model = str(data.get("distortion_model", "plumb_bob")).strip().lower()
    fisheye = _is_opencv_fisheye(path, data, model)
    if not fisheye and model not in _RADTAN:
        _fail(path, f"distortion_model {model!r} is not supported (plumb_bob, OpenCV's "
                    "k1 k2 p1 p2 k3, or equidistant, cv2.fisheye's k1 k2 k3 k4)")
    K = _numbers(path, data["camera_matrix"], "camera_matrix", (9,)).reshape(3, 3)
    if K[0, 1] != 0 or np.any(K[2] != (0.0, 0.0, 1.0)) or K[1, 0] != 0:
        _fail(path, f"camera_matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got "
                    f"{K.tolist()}")
    w, h = _size(path, _numbers(path, data["image_width"], "image_width", (1,))[0],
                 _numbers(path, data["image_height"], "image_height", (1,))[0], "image size")
    f = (K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    if fisheye:
        # cv2.fisheye's k1 k2 k3 k4; a skew term (K[0, 1]) was refused above.
        dist = _numbers(path, data["distortion_coefficients"], "distortion_coefficients of a "
                        "fisheye (equidistant) calibration", (4,))
        return _camera(path, w, h, f, dist, lens="equidistant")
    dist = _numbers(path, data["distortion_coefficients"], "distortion_coefficients",
                    (0, 4, 5, 8, 12, 14))
    return _camera(path, w, h, f, _distortion5(path, dist, "distortion_coefficients"))


def _from_kalibr(path, data, camera):
    if camera not in data:
        names = ", ".join(sorted(str(k) for k in data if _CAM_KEY.match(str(k))))
        _fail(path, f"no camera {camera!r} in this Kalibr camchain (has {names})")
    cam = data[camera]
    if not isinstance(cam, dict):
        _fail(path, f"{camera} must be a mapping of camera_model, intrinsics, ...")
    where = f"{path}: {camera}"

    def need(key):
        if key not in cam:
            _fail(where, f"missing key {key!r}")
        return cam[key]

    model = str(need("camera_model")).strip().lower()
    if model != "pinhole":
        _fail(where, f"camera_model {model!r} is not supported (only pinhole)")
    dist_model = str(cam.get("distortion_model", "none")).strip().lower()
    if dist_model not in ("radtan", "equidistant", "none"):
        _fail(where, f"distortion_model {dist_model!r} is not supported (radtan, OpenCV's "
                     "k1 k2 p1 p2; equidistant, cv2.fisheye's k1 k2 k3 k4; or none)")
    f = _numbers(where, need("intrinsics"), "intrinsics", (4,))
    if dist_model == "none":
        k = np.zeros(4)
    else:
        k = _numbers(where, need("distortion_coeffs"), "distortion_coeffs", (4,))
    w, h = _size(where, *_numbers(where, need("resolution"), "resolution", (2,)), "resolution")
    if dist_model == "equidistant":
        cam_model = _camera(where, w, h, f, k, lens="equidistant")
    else:
        cam_model = _camera(where, w, h, f, _distortion5(where, k, "distortion_coeffs"))
    if "T_cam_imu" not in cam:
        return cam_model, False
    T = cam["T_cam_imu"]
    if not (isinstance(T, list) and len(T) == 4 and all(isinstance(r, list) and len(r) == 4
                                                        for r in T)):
        _fail(where, "T_cam_imu must be 4 rows of 4 numbers")
    T = _numbers(where, [x for r in T for x in r], "T_cam_imu", (16,)).reshape(4, 4)
    R_cam_imu = T[:3, :3]
    # Kalibr prints about 16 digits, but hand-edited files carry fewer: accept 1e-3, use the
    # nearest rotation.
    if not axes.is_rotation(R_cam_imu, tol=1e-3):
        _fail(where, f"T_cam_imu's rotation part is not a rotation: {R_cam_imu.tolist()}")
    return replace(cam_model, R_body_camera=axes.nearest_rotation(R_cam_imu).T), True


def read_calibration(path, camera="cam0"):
    """Read a calibration file of any supported format (see the module's description).

    Parameters
    ----------
    path : str or path
    camera : str
        Which camera of a Kalibr camchain (``cam0``, ``cam1``, ...).

    Returns
    -------
    Calibration

    Raises
    ------
    LogFormatError
        Missing or unreadable file, syntax errors, missing keys, bad numbers, unsupported
        camera or distortion models; one line naming the file.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise LogFormatError(f"{path}: no such calibration file")
    text = read_text(path)
    if text.lstrip().startswith("<"):
        return Calibration(from_opencv_mapping(path, _load_xml(path, text)), "opencv", False, path)
    data = _load_yaml(path, text)
    if not isinstance(data, dict):
        raise LogFormatError(f"{path}: not a calibration file (expected a mapping: OpenCV's "
                             "camera_matrix, ..., Kalibr's cam0, or vgraph's camera.yaml)")
    if "camera_matrix" in data:
        return Calibration(from_opencv_mapping(path, data), "opencv", False, path)
    if any(_CAM_KEY.match(str(k)) for k in data):
        cam, has_mount = _from_kalibr(path, data, camera)
        return Calibration(cam, "kalibr", has_mount, path)
    if "fx" in data:
        return Calibration(read_camera(path), "vgraph", True, path)
    raise LogFormatError(
        f"{path}: not a calibration file vgraph reads: expected OpenCV's camera_matrix, "
        f"Kalibr's cam0 or vgraph's fx (found keys: {', '.join(map(str, list(data)[:6]))})")
