"""Scenario files: the aircraft, its manoeuvre, the camera and the city, as data.

A scenario is a YAML file (the shipped ones live in ``datasets/scenarios/``)::

    name: paper
    summary: one line for ``vgraph scenarios``
    aircraft: f16                  # a JSBSim aircraft bundled with the jsbsim package
    initial: {altitude_m: 120, airspeed_m_s: 180, heading_deg: 0}
    maneuver:                      # autopilot segments, in time order; the last ends the flight
      - {until_s: 2, altitude_m: 120, phi_deg: 0, throttle: trim}
      - {until_s: 4, q_deg_s: 15, phi_deg: 0, throttle: 1.0}
    camera: {width_px: 640, height_px: 480, hfov_deg: 60, fps: 30,
             R_body_camera: [[0, 0, 1], [1, 0, 0], [0, 1, 0]], distortion: [0, 0, 0, 0, 0]}
    # or, instead of R_body_camera, the camera turned away from the nose, deg:
    #   mount: {pitch_down_deg: 30, yaw_right_deg: 0, roll_deg: 0}
    # a fisheye: lens: equidistant, distortion: [k1, k2, k3, k4] (hfov_deg of the ideal
    # equidistant lens, width_px / 2 = f hfov / 2; every image corner within 85 deg of the axis)
    environment: {seed: 0, city: {...}, ground: {...}, clutter: {...}}

Each manoeuvre segment holds one pitch target (``q_deg_s`` body pitch rate, ``theta_deg`` pitch
attitude, ``gamma_deg`` flight-path angle or ``altitude_m``; default ``gamma_deg: 0``), one roll
target (``phi_deg`` unwrapped roll angle, ``p_deg_s`` roll rate or ``heading_deg``; default
``phi_deg: 0``), optional limits ``p_max_deg_s``, ``q_max_deg_s``, ``bank_max_deg`` and a
``throttle`` in [0, 1] or ``trim`` (default). Every error names the file and the key.
"""
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path

import numpy as np

from vgraph.datasets.camera import DEFAULT_LENS, LENS_MODELS, CameraModel
from vgraph.datasets.camera_yaml import load_yaml
from vgraph.datasets.csv_tables import LogFormatError, read_text
from vgraph.factors import frames

PITCH_MODES = ("q_deg_s", "theta_deg", "gamma_deg", "altitude_m")
ROLL_MODES = ("phi_deg", "p_deg_s", "heading_deg")


#: Largest scenario file, bytes.
MAX_SCENARIO_BYTES = 1 << 20
#: Longest flight (last ``until_s``), s.
MAX_DURATION_S = 600.0
#: Largest number of ground points / city lots a scenario may ask for, estimated over the
#: square of side (initial airspeed x duration + twice the margin or corridor): a bound on
#: memory, far above what a useful scenario needs.
MAX_GROUND_POINTS = 5_000_000
MAX_CITY_LOTS = 1_000_000
#: Bounds of the environment's sizes: key -> (min, max); min is exclusive for lengths.
SPEC_BOUNDS = {
    "corridor_half_width_m": (0.0, 10_000.0), "ahead_m": (0.0, 20_000.0),
    "lot_m": (5.0, 10_000.0), "footprint_m": (0.0, 10_000.0), "height_m": (0.0, 2_000.0),
    "fill": (0.0, 1.0), "clearance_m": (0.0, 10_000.0), "face_grid_m": (1.0, 1_000.0),
    "density_per_km2": (0.0, 100_000.0), "margin_m": (0.0, 50_000.0),
    "count": (0, 1_000_000), "distance_m": (0.0, 1e6), "elevation_deg": (0.0, 90.0),
}


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Segment:
    """One autopilot segment, active until ``until_s``.

    Attributes
    ----------
    until_s : float
        End time of the segment, s.
    pitch_mode, pitch_target : str, float
        One of :data:`PITCH_MODES` and its target (deg, deg/s or m as the name says).
    roll_mode, roll_target : str, float
        One of :data:`ROLL_MODES` and its target.
    p_max_deg_s, q_max_deg_s, bank_max_deg : float
        Limits on the commanded roll rate, pitch rate and (heading mode) bank angle.
    throttle : float or None
        Throttle command in [0, 1]; None for the trim throttle.
    """

    until_s: float
    pitch_mode: str = "gamma_deg"
    pitch_target: float = 0.0
    roll_mode: str = "phi_deg"
    roll_target: float = 0.0
    p_max_deg_s: float = 90.0
    q_max_deg_s: float = 20.0
    bank_max_deg: float = 30.0
    throttle: float | None = None


@dataclass(frozen=True)
class CitySpec:
    """Parameters of the generated city (see :mod:`vgraph.datasets.city`); lengths in m."""

    corridor_half_width_m: float = 350.0
    ahead_m: float = 1500.0
    lot_m: float = 110.0
    footprint_m: tuple = (30.0, 70.0)
    height_m: tuple = (20.0, 110.0)
    fill: float = 0.3
    clearance_m: float = 40.0
    face_grid_m: float = 15.24  # the paper's 50 ft


@dataclass(frozen=True)
class GroundSpec:
    """Ground feature points: uniform over the flight area grown by ``margin_m``."""

    density_per_km2: float = 80.0
    margin_m: float = 1500.0


@dataclass(frozen=True)
class ClutterSpec:
    """Far points in all directions above the horizon (background clutter): ranges in m,
    elevations in deg, uniform in solid angle."""

    count: int = 400
    distance_m: tuple = (5000.0, 12000.0)
    elevation_deg: tuple = (0.0, 60.0)


@dataclass(frozen=True)
class Environment:
    seed: int = 0
    city: CitySpec = field(default_factory=CitySpec)
    ground: GroundSpec = field(default_factory=GroundSpec)
    clutter: ClutterSpec = field(default_factory=ClutterSpec)


@dataclass(frozen=True)
class Scenario:
    """A whole scenario; see the module docstring for the file format.

    Attributes
    ----------
    name, summary, aircraft : str
    altitude_m, airspeed_m_s, heading_deg : float
        Initial (trimmed, straight and level) flight condition; altitude above flat ground.
    segments : tuple of Segment
        The manoeuvre; the flight lasts until the last segment's ``until_s``.
    camera : CameraModel
        With ``trim_speed_m_s`` set to the initial airspeed.
    fps : float
        Camera frame rate, Hz.
    environment : Environment
    source : str
        The file it came from (for messages).
    """

    name: str
    summary: str
    aircraft: str
    altitude_m: float
    airspeed_m_s: float
    heading_deg: float
    segments: tuple
    camera: CameraModel
    fps: float
    environment: Environment
    source: str = "<memory>"

    @property
    def duration_s(self):
        return self.segments[-1].until_s


def _scenario_dir():
    return resources.files("vgraph.datasets") / "scenarios"


def list_scenarios():
    """Shipped scenarios.

    Returns
    -------
    list of (str, str)
        ``(name, summary)`` pairs, sorted by name.
    """
    out = []
    for entry in sorted(_scenario_dir().iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".yaml"):
            out.append((entry.name[:-5], load_scenario(str(entry)).summary))
    return out


def load_scenario(name_or_path):
    """Load and validate a scenario.

    Parameters
    ----------
    name_or_path : str or Path
        A shipped scenario's name (see :func:`list_scenarios`) or a YAML file's path.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Unknown name, unreadable file or invalid content (the message names the file and key).
    """
    text_path = str(name_or_path)
    path = Path(text_path)
    if not path.suffix and not path.exists():
        shipped = _scenario_dir() / f"{text_path}.yaml"
        if not shipped.is_file():
            names = ", ".join(sorted(e.name[:-5] for e in _scenario_dir().iterdir()
                                     if e.name.endswith(".yaml")))
            raise ScenarioError(f"unknown scenario {text_path!r}; shipped scenarios: {names}")
        path = Path(str(shipped))
    try:
        text = read_text(str(path), max_bytes=MAX_SCENARIO_BYTES)
    except LogFormatError as exc:
        raise ScenarioError(str(exc)) from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror or exc}") from None
    data = load_yaml(path, text, error=ScenarioError, prefix_line=False)
    return scenario_from_dict(data, source=str(path))


# --- validation helpers: each names the file and the dotted key -----------------------------

class _Reader:
    def __init__(self, source):
        self.source = source

    def fail(self, key, message):
        raise ScenarioError(f"{self.source}: {key}: {message}")

    def mapping(self, value, key, allowed):
        if not isinstance(value, dict):
            self.fail(key, f"must be a mapping, got {type(value).__name__}")
        unknown = sorted(set(value) - set(allowed))
        if unknown:
            self.fail(f"{key}.{unknown[0]}" if key else unknown[0],
                      f"unknown key (allowed: {', '.join(allowed)})")
        return value

    def number(self, value, key, lo=-np.inf, hi=np.inf, lo_open=False):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            self.fail(key, f"must be a finite number, got {value!r}")
        if value < lo or value > hi or (lo_open and value == lo):
            bracket = "(" if lo_open else "["
            self.fail(key, f"must be in {bracket}{lo}, {hi}], got {value!r}")
        return float(value)

    def integer(self, value, key, lo=0, hi=2 ** 63 - 1):
        if isinstance(value, float) and value.is_integer():
            value = int(value)  # 1e3 is read as a float
        if isinstance(value, bool) or not isinstance(value, int) or value < lo:
            self.fail(key, f"must be an integer >= {lo}, got {value!r}")
        if value > hi:
            self.fail(key, f"must be at most {hi}, got {value!r}")
        return int(value)

    def text(self, value, key):
        if not isinstance(value, str) or not value.strip():
            self.fail(key, f"must be a non-empty string, got {value!r}")
        return value

    def interval(self, value, key, lo=0.0, hi=np.inf):
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            self.fail(key, f"must be a pair [min, max], got {value!r}")
        a = self.number(value[0], f"{key}[0]", lo=lo, hi=hi)
        b = self.number(value[1], f"{key}[1]", lo=lo, hi=hi)
        if b < a:
            self.fail(key, f"max must be >= min, got {value!r}")
        return (a, b)


def _aircraft_exists(name):
    import jsbsim
    root = Path(jsbsim.get_default_root_dir()) / "aircraft" / name / f"{name}.xml"
    return root.is_file()


def _read_segment(rd, seg, key, prev_until):
    allowed = ("until_s",) + PITCH_MODES + ROLL_MODES + (
        "p_max_deg_s", "q_max_deg_s", "bank_max_deg", "throttle")
    rd.mapping(seg, key, allowed)
    if "until_s" not in seg:
        rd.fail(f"{key}.until_s", "missing")
    until = rd.number(seg["until_s"], f"{key}.until_s", lo=prev_until, lo_open=True,
                      hi=MAX_DURATION_S)
    kw = {"until_s": until}
    for modes, mode_key, target_key in ((PITCH_MODES, "pitch_mode", "pitch_target"),
                                        (ROLL_MODES, "roll_mode", "roll_target")):
        given = [m for m in modes if m in seg]
        if len(given) > 1:
            rd.fail(f"{key}.{given[1]}", f"conflicts with {given[0]}: only one of "
                    f"{', '.join(modes)} per segment")
        if given:
            kw[mode_key] = given[0]
            kw[target_key] = rd.number(seg[given[0]], f"{key}.{given[0]}")
    if kw.get("pitch_mode") == "altitude_m" and kw["pitch_target"] <= 0:
        rd.fail(f"{key}.altitude_m", "must be above the ground (> 0)")
    for lim in ("p_max_deg_s", "q_max_deg_s", "bank_max_deg"):
        if lim in seg:
            kw[lim] = rd.number(seg[lim], f"{key}.{lim}", lo=0.0, lo_open=True,
                                hi=89.0 if lim == "bank_max_deg" else 720.0)
    throttle = seg.get("throttle", "trim")
    if throttle != "trim":
        kw["throttle"] = rd.number(throttle, f"{key}.throttle", lo=0.0, hi=1.0)
    return Segment(**kw)


#: Keys of a ``camera.mount`` (the camera turned away from the nose, deg; see
#: :func:`vgraph.datasets.synthetic.camera_mount`).
MOUNT_KEYS = ("pitch_down_deg", "yaw_right_deg", "roll_deg")


def _read_mount(rd, mount, key):
    from vgraph.datasets.synthetic import camera_mount

    mount = rd.mapping(mount, key, MOUNT_KEYS)
    angles = {k: np.deg2rad(rd.number(mount.get(k, 0.0), f"{key}.{k}", lo=-180.0, hi=180.0))
              for k in MOUNT_KEYS}
    return camera_mount(pitch_down_rad=angles["pitch_down_deg"],
                        yaw_right_rad=angles["yaw_right_deg"], roll_rad=angles["roll_deg"])


#: Largest angle from the optical axis of a simulated camera's image corners, deg: the
#: simulator and the renderer work with normalised coordinates ``x / z``, which end at 90 deg.
MAX_SIMULATED_RAY_ANGLE_DEG = 85.0


def _read_camera(rd, cam, airspeed, key="camera"):
    allowed = ("width_px", "height_px", "hfov_deg", "fps", "R_body_camera", "mount",
               "distortion", "lens")
    cam = rd.mapping(cam if cam is not None else {}, key, allowed)
    width = rd.integer(cam.get("width_px", 640), f"{key}.width_px", lo=2, hi=10_000)
    height = rd.integer(cam.get("height_px", 480), f"{key}.height_px", lo=2, hi=10_000)
    hfov = rd.number(cam.get("hfov_deg", 60.0), f"{key}.hfov_deg", lo=0.0, hi=179.0,
                     lo_open=True)
    fps = rd.number(cam.get("fps", 30.0), f"{key}.fps", lo=0.0, hi=1000.0, lo_open=True)
    if "mount" in cam and "R_body_camera" in cam:
        rd.fail(f"{key}.mount", "conflicts with R_body_camera: give one of them")
    if "mount" in cam:
        R = _read_mount(rd, cam["mount"], f"{key}.mount")
    else:
        try:
            R = np.array(cam.get("R_body_camera", frames.R_BODY_CAMERA_NOSE.tolist()),
                         dtype=float)
        except (TypeError, ValueError):
            rd.fail(f"{key}.R_body_camera", "must be a 3x3 list of numbers")
        if R.shape != (3, 3) or not frames.is_rotation(R, tol=1e-4):
            rd.fail(f"{key}.R_body_camera", "must be a 3x3 proper rotation matrix "
                    "(columns: OpenCV camera x, y, z in body axes)")
    # Re-orthonormalise so that rounded YAML entries give an exact rotation.
    R = frames.nearest_rotation(R)
    lens = cam.get("lens", DEFAULT_LENS)
    if not isinstance(lens, str) or lens not in LENS_MODELS:
        rd.fail(f"{key}.lens", f"must be one of {', '.join(LENS_MODELS)}, got {lens!r}")
    n_dist = LENS_MODELS[lens]
    want = f"must be {n_dist} numbers " + ("k1 k2 p1 p2 k3" if n_dist == 5 else
                                          "k1 k2 k3 k4 (an equidistant lens)")
    try:
        dist = np.array(cam.get("distortion", [0.0] * n_dist), dtype=float)
    except (TypeError, ValueError):
        rd.fail(f"{key}.distortion", want)
    if dist.shape != (n_dist,) or not np.all(np.isfinite(dist)):
        rd.fail(f"{key}.distortion", want)
    camera = CameraModel.from_fov(width=width, height=height, hfov_rad=np.deg2rad(hfov),
                                  R_body_camera=R, distortion=dist, trim_speed_m_s=airspeed,
                                  lens=lens)
    if lens != DEFAULT_LENS:
        corner = np.rad2deg(camera.image_ray_angle_rad())
        if not corner <= MAX_SIMULATED_RAY_ANGLE_DEG:
            rd.fail(f"{key}.hfov_deg", f"the image corners are {corner:.1f} deg from the "
                    f"optical axis; a simulated camera must see within "
                    f"{MAX_SIMULATED_RAY_ANGLE_DEG:g} deg (narrow hfov_deg or the image)")
    return camera, fps


def camera_from_dict(cam, source, trim_speed_m_s=None, key="camera"):
    """Validate a scenario's ``camera`` mapping (the module docstring's keys) on its own.

    Parameters
    ----------
    cam : dict or None
        ``width_px``, ``height_px``, ``hfov_deg``, ``fps``, ``R_body_camera`` or ``mount``
        (``pitch_down_deg``, ``yaw_right_deg``, ``roll_deg``), ``lens``, ``distortion``.
    source : str
        The file, for messages.
    trim_speed_m_s : float, optional
        Given to the camera model (the airspeed J1 and J2 assume), m/s.
    key : str
        The mapping's dotted key in ``source``, for messages.

    Returns
    -------
    camera : CameraModel
    fps : float
        Frame rate, Hz.

    Raises
    ------
    ScenarioError
        Naming ``source`` and the key.
    """
    return _read_camera(_Reader(source), cam, trim_speed_m_s, key=key)


def _read_spec(rd, value, key, cls, intervals=(), integers=()):
    value = rd.mapping(value if value is not None else {}, key, [f.name for f in fields(cls)])
    kw = {}
    for name, val in value.items():
        lo, hi = SPEC_BOUNDS[name]
        if name in intervals:
            kw[name] = rd.interval(val, f"{key}.{name}", lo=lo, hi=hi)
        elif name in integers:
            kw[name] = rd.integer(val, f"{key}.{name}", lo=lo, hi=hi)
        elif name == "fill":
            kw[name] = rd.number(val, f"{key}.{name}", lo=lo, hi=hi)
        else:
            kw[name] = rd.number(val, f"{key}.{name}", lo=lo, hi=hi, lo_open=True)
    return cls(**kw)


def scenario_from_dict(data, source="<memory>"):
    """Validate a parsed scenario mapping (see the module docstring) and build a :class:`Scenario`.

    Raises
    ------
    ScenarioError
        Naming ``source`` and the offending key.
    """
    rd = _Reader(source)
    rd.mapping(data, "", ("name", "summary", "aircraft", "initial", "maneuver", "camera",
                          "environment"))
    for required in ("aircraft", "initial", "maneuver"):
        if required not in data:
            rd.fail(required, "missing")
    name = rd.text(data.get("name", Path(source).stem), "name")
    summary = rd.text(data.get("summary", name), "summary")
    aircraft = rd.text(data["aircraft"], "aircraft")
    if not _aircraft_exists(aircraft):
        rd.fail("aircraft", f"no JSBSim aircraft named {aircraft!r} in the jsbsim package")
    init = rd.mapping(data["initial"], "initial", ("altitude_m", "airspeed_m_s", "heading_deg"))
    for required in ("altitude_m", "airspeed_m_s"):
        if required not in init:
            rd.fail(f"initial.{required}", "missing")
    altitude = rd.number(init["altitude_m"], "initial.altitude_m", lo=3.0)
    airspeed = rd.number(init["airspeed_m_s"], "initial.airspeed_m_s", lo=0.0, hi=700.0,
                         lo_open=True)
    heading = rd.number(init.get("heading_deg", 0.0), "initial.heading_deg")
    maneuver = data["maneuver"]
    if not isinstance(maneuver, list) or not maneuver:
        rd.fail("maneuver", "must be a non-empty list of segments")
    segments, prev = [], 0.0
    for i, seg in enumerate(maneuver):
        segments.append(_read_segment(rd, seg, f"maneuver[{i}]", prev))
        prev = segments[-1].until_s
    camera, fps = _read_camera(rd, data.get("camera"), airspeed)
    env = rd.mapping(data.get("environment") or {}, "environment",
                     ("seed", "city", "ground", "clutter"))
    environment = Environment(
        seed=rd.integer(env.get("seed", 0), "environment.seed"),
        city=_read_spec(rd, env.get("city"), "environment.city", CitySpec,
                        intervals=("footprint_m", "height_m")),
        ground=_read_spec(rd, env.get("ground"), "environment.ground", GroundSpec),
        clutter=_read_spec(rd, env.get("clutter"), "environment.clutter", ClutterSpec,
                           intervals=("distance_m", "elevation_deg"), integers=("count",)),
    )
    # Sizes that multiply: the flight's extent times densities (memory, not physics, limits).
    side_m = airspeed * segments[-1].until_s
    g, c = environment.ground, environment.city
    n_ground = g.density_per_km2 * (side_m + 2 * g.margin_m) ** 2 / 1e6
    if n_ground > MAX_GROUND_POINTS:
        rd.fail("environment.ground.density_per_km2",
                f"about {n_ground:.3g} ground points over this flight, more than "
                f"{MAX_GROUND_POINTS}; lower the density, the margin or the duration")
    n_lots = ((side_m + 2 * c.corridor_half_width_m + c.ahead_m) / c.lot_m) ** 2
    if n_lots > MAX_CITY_LOTS:
        rd.fail("environment.city.lot_m",
                f"about {n_lots:.3g} city lots over this flight, more than {MAX_CITY_LOTS}; "
                "raise lot_m or lower the corridor, ahead_m or the duration")
    return Scenario(name=name, summary=summary, aircraft=aircraft, altitude_m=altitude,
                    airspeed_m_s=airspeed, heading_deg=heading, segments=tuple(segments),
                    camera=camera, fps=fps, environment=environment, source=source)
