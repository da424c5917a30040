"""``camera.yaml``, the camera of a log: reading, checking and writing a :class:`CameraModel`.

Keys: ``width``, ``height`` (pixels); ``fx``, ``fy``, ``cx``, ``cy`` (pixels); optional
``lens`` (``pinhole-radtan``, the default, or ``equidistant``: :data:`LENS_MODELS`); optional
``distortion`` (``pinhole-radtan``: OpenCV order ``k1 k2 p1 p2 k3``; ``equidistant``: ``k1 k2 k3
k4``); ``R_body_camera`` (3x3 list of rows whose columns are the camera's OpenCV x, y, z axes in
body axes); optional ``trim_speed_m_s``. ``lens`` is written only for a lens other than the
default, so a pinhole camera's file is what it was before lenses had names. Errors are
:class:`~vgraph.datasets.csv_tables.LogFormatError` naming the file and the key's line.
"""
import math
import numbers
import os
import re

import numpy as np
import yaml

from vgraph.datasets.camera import DEFAULT_LENS, LENS_MODELS, CameraModel
from vgraph.datasets.csv_tables import LogFormatError, location, read_text, replace_file
from vgraph.factors import frames

#: Keys of ``camera.yaml``, in file order.
CAMERA_KEYS = ("width", "height", "fx", "fy", "cx", "cy", "distortion", "R_body_camera",
               "trim_speed_m_s")
#: Keys ``camera.yaml`` must have (the others default to no distortion and no trim speed).
CAMERA_REQUIRED_KEYS = tuple(k for k in CAMERA_KEYS if k not in ("distortion", "trim_speed_m_s"))
#: Optional key naming the lens model (absent: ``pinhole-radtan``); written after ``cy``.
LENS_KEY = "lens"


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that reads ``5e2`` as a float and refuses duplicate keys."""

    def construct_mapping(self, node, deep=False):
        # PyYAML silently keeps the last of two equal keys; a second value is a user's mistake.
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.get(key)
                except TypeError:
                    continue  # unhashable key: the base class reports it
                if first is not None:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key!r} (first on line {first}); keep one",
                        key_node.start_mark)
                seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)


# YAML 1.1 (PyYAML) reads a float only with a dot and a signed exponent, so ``5e2`` and
# ``1.0e3`` would be strings; YAML 1.2 and every user read them as numbers.
_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def without_opencv_header(text):
    """YAML text with OpenCV's header lines blanked: ``%YAML:1.0`` (OpenCV 3/4) is no valid
    directive and ``%YAML 1.2`` (OpenCV 5) one PyYAML refuses (it knows 1.1); the ``---``
    after them goes too. Blanking, not dropping, keeps the file's line numbers."""
    lines = text.splitlines()
    k = 0
    while k < len(lines) and (lines[k].strip().startswith("%YAML") or not lines[k].strip()):
        lines[k] = ""
        k += 1
    if k < len(lines) and lines[k].strip() == "---":
        lines[k] = ""
    return "\n".join(lines)


def load_yaml(path, text, error=LogFormatError, prefix_line=True):
    """Parse YAML ``text`` of file ``path``: numbers like ``5e2`` are floats, duplicate keys
    and syntax errors raise ``error`` with one line naming the file and the line.

    Parameters
    ----------
    path : str or path
        For messages.
    text : str
    error : type
        Exception class raised (a ValueError subclass).
    prefix_line : bool
        ``'path, line N: YAML syntax error: ...'``; False: ``'path: not valid YAML: line N:
        ...'`` (scenario messages, which name keys rather than lines, start with the path).
    """
    try:
        return yaml.load(text, Loader=_StrictLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        context = getattr(exc, "context", None)
        what = "YAML error" if isinstance(exc, yaml.constructor.ConstructorError) else \
            "YAML syntax error"
        detail = f"{problem} ({context})" if context else problem
        if prefix_line:
            raise error(f"{location(path, line)}: {what}: {detail}") from None
        at = f"line {line}: " if line is not None else ""
        raise error(f"{path}: not valid YAML: {at}{detail}") from None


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
    """A real number that is not a bool."""
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def read_camera(path):
    """Read ``camera.yaml`` into a :class:`~vgraph.datasets.camera.CameraModel`.

    Raises
    ------
    LogFormatError
        Missing file, YAML syntax error, duplicate key or not a mapping, missing/unknown keys, non-numeric or
        non-finite values, non-positive size or focal length, an unknown lens model,
        distortion not of the lens's length (5 or 4),
        ``R_body_camera`` not a 3x3 rotation, non-positive trim speed.
    """
    path = os.fspath(path)
    text = read_text(path)
    data = load_yaml(path, text)
    if not isinstance(data, dict):
        raise LogFormatError(f"{location(path, 1)}: expected a YAML mapping of camera parameters, "
                             f"got {type(data).__name__}")
    key_line = _yaml_key_lines(text)

    def fail(key, problem):
        raise LogFormatError(f"{location(path, key_line.get(key, 1))}: {problem}")

    for key in data:
        if key not in CAMERA_KEYS and key != LENS_KEY:
            fail(key, f"unknown key {key!r} (known: {', '.join(CAMERA_KEYS)}, {LENS_KEY})")
    for key in CAMERA_REQUIRED_KEYS:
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

    lens = data.get(LENS_KEY, DEFAULT_LENS)
    if not isinstance(lens, str) or lens not in LENS_MODELS:
        fail(LENS_KEY, f"lens must be one of {', '.join(LENS_MODELS)}, got {lens!r}")
    n_dist = LENS_MODELS[lens]
    dist = data.get("distortion")
    if dist is None:
        dist = [0.0] * n_dist
    if not isinstance(dist, list) or len(dist) != n_dist:
        what = "(k1 k2 p1 p2 k3)" if n_dist == 5 else "(k1 k2 k3 k4) for an equidistant lens"
        fail("distortion", f"distortion must be a list of {n_dist} numbers {what}, "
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
                       trim_speed_m_s=trim, lens=lens)


def camera_to_dict(camera):
    """Plain-Python mapping of a camera as stored in ``camera.yaml``."""
    d = {
        "width": int(camera.width), "height": int(camera.height),
        "fx": float(camera.fx), "fy": float(camera.fy),
        "cx": float(camera.cx), "cy": float(camera.cy),
    }
    if camera.lens != DEFAULT_LENS:
        d[LENS_KEY] = camera.lens
    d |= {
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
    # Validate what was written, so a bad camera never reaches disk as a valid-looking file.
    replace_file(path, text, check=read_camera)
