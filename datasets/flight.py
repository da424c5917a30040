"""Fly a scenario's manoeuvre with JSBSim and an autopilot; return the truth at the camera frames.

JSBSim (the ``jsbsim`` package and its bundled aircraft) integrates the nonlinear six-degree-of-
freedom equations; a small autopilot here closes loops on pitch rate and roll rate around the
scenario's targets (pitch attitude, flight-path angle or altitude; roll angle or heading).
For the F-16 the fly-by-wire is overridden (``fcs/fbw-override``) so the stick drives the
surfaces directly: its own control laws would cap the manoeuvre near 4 g and 70 deg/s of roll.

Frames: body axes x nose, y right wing, z down; Euler 3-2-1 from NED to body
(:func:`vgraph.factors.frames.rotation_ned_from_body`). Positions are in a
flat-earth local NED frame whose origin is on the ground directly below the start point (so the
city stands at ``down = 0``); over a flight of tens of seconds (a few km) the neglected earth
curvature is below 0.05 deg of frame rotation. There is no wind, so air- and ground-relative
velocities agree.
"""
import contextlib
import os

import numpy as np

from vgraph.datasets import flightlog
from vgraph.factors import frames

FT = 0.3048  #: metres per foot
G = 9.80665  #: m/s^2

#: The columns of a simulated flight's truth, in order (see the module docstring for frames and
#: units): the log format's truth columns, then body velocity and airspeed, attitude, position,
#: JSBSim's own wind angles, throttle and load factor.
SIMULATED_TRUTH_COLUMNS = (flightlog.TRUTH_COLUMNS + flightlog.TRUTH_WIND_COLUMNS
                           + ("u_m_s", "v_m_s", "w_m_s", "airspeed_m_s")
                           + flightlog.TRUTH_EULER_COLUMNS + flightlog.TRUTH_POSITION_COLUMNS
                           + ("alpha_jsbsim_rad", "beta_jsbsim_rad", "throttle", "nz_g"))

# WGS-84, for the flat-earth conversion of JSBSim's geodetic position.
_A = 6378137.0
_E2 = 6.69437999014e-3


class FlightError(ValueError):
    """JSBSim could not trim or fly the scenario (a scenario the aircraft cannot fly is bad
    input, hence a ValueError)."""


@contextlib.contextmanager
def _quiet_fds():
    """Silence C-level stdout/stderr (JSBSim writes there directly)."""
    saved = []
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        for fd in (1, 2):
            saved.append((fd, os.dup(fd)))
            os.dup2(devnull, fd)
        os.close(devnull)
        yield
    finally:
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)


def _new_fdm(aircraft, dt):
    os.environ["JSBSIM_DEBUG"] = "0"
    import jsbsim
    with _quiet_fds():
        fdm = jsbsim.FGFDMExec(None)
        fdm.set_debug_level(0)
        fdm.disable_output()
        if not fdm.load_model(aircraft):
            raise FlightError(f"JSBSim could not load aircraft {aircraft!r}")
        fdm.set_dt(dt)
        # Trapezoidal integration of attitude and position: the pose then advances with the
        # mean of the rates at both ends of a step rather than the first one, so truth rates
        # and poses sampled at the same instant agree to second order (JSBSim's default
        # rectangular Euler for attitude puts them half a step apart).
        fdm["simulation/integrator/position/rotational"] = 3
        fdm["simulation/integrator/position/translational"] = 3
    return fdm


def _trim(fdm, scenario):
    """Trim straight and level at the scenario's initial condition (engine running, gear up)."""
    fdm["ic/lat-geod-deg"] = 0.0
    fdm["ic/long-gc-deg"] = 0.0
    fdm["ic/terrain-elevation-ft"] = 0.0
    fdm["ic/h-agl-ft"] = scenario.altitude_m / FT
    fdm["ic/vt-fps"] = scenario.airspeed_m_s / FT
    fdm["ic/psi-true-deg"] = scenario.heading_deg
    fdm["ic/gamma-deg"] = 0.0
    with _quiet_fds():
        fdm.run_ic()
        # Without a running engine the trim "succeeds" and the aircraft then decelerates.
        fdm["propulsion/set-running"] = -1
        fdm["gear/gear-cmd-norm"] = 0.0
        fdm["gear/gear-pos-norm"] = 0.0
        fdm["fcs/fbw-override"] = 1.0
        fdm["fcs/mixture-cmd-norm"] = 1.0
        fdm.run()
        try:
            fdm["simulation/do_simple_trim"] = 1
        except Exception as exc:  # JSBSim raises a generic error when trimming fails
            raise FlightError(f"{scenario.source}: JSBSim could not trim {scenario.aircraft} at "
                              f"{scenario.altitude_m} m, {scenario.airspeed_m_s} m/s: {exc}")


class Autopilot:
    """Pitch-rate and roll-rate loops around the scenario's segment targets.

    Outer loops turn an attitude, flight-path, altitude or heading target into a pitch- or
    roll-rate command (limited by the segment's ``q_max_deg_s``/``p_max_deg_s``); inner PI loops
    turn rate errors into elevator and aileron (with a feed-forward on the roll-rate command).
    The rudder stays centred: the F-16 keeps its own yaw damper under ``fcs/fbw-override``, and
    the sideslip this leaves (a few degrees in rolls) is part of the truth. Gains are scaled by
    dynamic pressure relative to trim so one set serves from the trim speed to the climb's low
    speed.
    """

    def __init__(self, fdm, segments, dt):
        self.fdm, self.segments, self.dt = fdm, segments, dt
        self.elev_trim = fdm["fcs/elevator-cmd-norm"]
        self.ail_trim = fdm["fcs/aileron-cmd-norm"]
        self.throttle_trim = fdm["fcs/throttle-cmd-norm"]
        self.qbar_trim = max(fdm["aero/qbar-psf"], 1.0)
        self.iq = 0.0
        self.ip = 0.0
        self.phi_unwrapped = fdm["attitude/phi-rad"]
        self.phi_prev = self.phi_unwrapped

    def segment(self, t):
        for seg in self.segments:
            if t < seg.until_s:
                return seg
        return self.segments[-1]

    def _unwrap_phi(self):
        phi = self.fdm["attitude/phi-rad"]
        self.phi_unwrapped += (phi - self.phi_prev + np.pi) % (2 * np.pi) - np.pi
        self.phi_prev = phi
        return self.phi_unwrapped

    def step(self, t):
        fdm, seg, dt = self.fdm, self.segment(t), self.dt
        phi = self._unwrap_phi()
        theta = fdm["attitude/theta-rad"]
        p, q = fdm["velocities/p-rad_sec"], fdm["velocities/q-rad_sec"]
        vt = max(fdm["velocities/vt-fps"] * FT, 1.0)
        gamma = fdm["flight-path/gamma-rad"]
        gain = np.clip(self.qbar_trim / max(fdm["aero/qbar-psf"], 1.0), 0.5, 4.0)

        # Roll: a roll-rate command from the segment's roll target.
        p_max = np.deg2rad(seg.p_max_deg_s)
        if seg.roll_mode == "p_deg_s":
            p_cmd = np.deg2rad(seg.roll_target)
        else:
            if seg.roll_mode == "heading_deg":
                psi = fdm["attitude/psi-rad"]
                err = (np.deg2rad(seg.roll_target) - psi + np.pi) % (2 * np.pi) - np.pi
                bank_max = np.deg2rad(seg.bank_max_deg)
                bank = np.clip(1.5 * err, -bank_max, bank_max)
                # Bank about the nearest multiple of 2 pi of the unwrapped roll.
                phi_t = bank + 2 * np.pi * np.round(phi / (2 * np.pi))
            else:
                phi_t = np.deg2rad(seg.roll_target)
            p_cmd = 3.0 * (phi_t - phi)
        p_cmd = float(np.clip(p_cmd, -p_max, p_max))
        ep = p_cmd - p
        self.ip = np.clip(self.ip + ep * dt, -0.5, 0.5)
        aileron = self.ail_trim + gain * (0.45 * p_cmd + 0.3 * ep + 0.5 * self.ip)

        # Pitch: a pitch-rate command from the segment's pitch target.
        q_max = np.deg2rad(seg.q_max_deg_s)
        if seg.pitch_mode == "q_deg_s":
            q_cmd = np.deg2rad(seg.pitch_target)
        else:
            if seg.pitch_mode == "theta_deg":
                q_cmd = 2.0 * (np.deg2rad(seg.pitch_target) - theta) * np.cos(phi)
            else:
                if seg.pitch_mode == "altitude_m":
                    h = fdm["position/h-agl-ft"] * FT
                    gamma_t = np.clip(0.3 * (seg.pitch_target - h) / vt, -0.2, 0.2)
                else:
                    gamma_t = np.deg2rad(seg.pitch_target)
                # Turn compensation: a level turn at bank phi needs q = g sin^2(phi) / (V cos phi).
                cphi = np.cos(phi)
                turn = G * np.sin(phi) ** 2 / (vt * max(abs(cphi), 0.3)) * np.sign(cphi)
                q_cmd = 2.0 * (gamma_t - gamma) * cphi + turn
            q_cmd = float(np.clip(q_cmd, -q_max, q_max))
        eq = q_cmd - q
        self.iq = np.clip(self.iq + eq * dt, -0.5, 0.5)
        # Negative elevator command pitches the nose up.
        elevator = self.elev_trim - gain * (1.0 * eq + 2.0 * self.iq)

        fdm["fcs/aileron-cmd-norm"] = float(np.clip(aileron, -1.0, 1.0))
        fdm["fcs/elevator-cmd-norm"] = float(np.clip(elevator, -1.0, 1.0))
        fdm["fcs/rudder-cmd-norm"] = 0.0
        fdm["fcs/throttle-cmd-norm"] = (self.throttle_trim if seg.throttle is None
                                        else seg.throttle)


def _local_ned(lat, lon, h, lat0, lon0):
    """Flat-earth north/east/down, m, about the start's geodetic latitude and longitude (rad)."""
    s = np.sin(lat0)
    m = _A * (1 - _E2) / (1 - _E2 * s * s) ** 1.5  # meridian radius of curvature
    n = _A / np.sqrt(1 - _E2 * s * s)              # prime-vertical radius of curvature
    return (lat - lat0) * m, (lon - lon0) * n * np.cos(lat0), -h


_RECORD = ("velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec",
           "velocities/u-fps", "velocities/v-fps", "velocities/w-fps",
           "aero/alpha-rad", "aero/beta-rad", "attitude/phi-rad", "attitude/theta-rad",
           "attitude/psi-rad", "position/lat-geod-rad", "position/long-gc-rad",
           "position/h-agl-ft", "fcs/throttle-cmd-norm", "accelerations/n-pilot-z-norm")
_H_AGL = _RECORD.index("position/h-agl-ft")


def simulate_flight(scenario, steps_per_frame=None):
    """Fly the scenario and sample the truth at the camera frame times.

    Parameters
    ----------
    scenario : Scenario
        From :func:`vgraph.datasets.scenario.load_scenario`.
    steps_per_frame : int, optional
        JSBSim steps per camera frame; default the smallest giving a step of at most 1/120 s.

    Returns
    -------
    truth : table
        Columns :data:`SIMULATED_TRUTH_COLUMNS`, one row per frame at ``t = k / fps`` for
        ``k = 0..N`` up to the flight's duration. Rates in body axes (rad/s, relative to the earth);
        ``alpha_rad = atan2(w, u)``, ``beta_rad = asin(v / |V|)`` from the logged body velocity
        (JSBSim's own values are ``alpha_jsbsim_rad``/``beta_jsbsim_rad``); roll and heading
        unwrapped; position in the flat-earth NED frame of the module docstring, m; ``nz_g`` the
        pilot's normal load factor (positive pulling up).

    Raises
    ------
    FlightError
        If the aircraft cannot be trimmed, or the flight leaves the ground-clear envelope.
    """
    if steps_per_frame is None:
        steps_per_frame = int(np.ceil(120.0 / scenario.fps))
    dt = 1.0 / (scenario.fps * steps_per_frame)
    n_frames = int(np.floor(scenario.duration_s * scenario.fps + 1e-9)) + 1
    fdm = _new_fdm(scenario.aircraft, dt)
    _trim(fdm, scenario)
    pilot = Autopilot(fdm, scenario.segments, dt)
    rows = np.empty((n_frames, len(_RECORD)))
    with _quiet_fds():
        for k in range(n_frames):
            rows[k] = [fdm[name] for name in _RECORD]
            if not rows[k, _H_AGL] > 0.0:  # stop at the ground (or at NaN) with a clear message
                break
            if k == n_frames - 1:
                break
            for j in range(steps_per_frame):
                pilot.step(k / scenario.fps + j * dt)
                fdm.run()
    return _truth_table(rows[:k + 1], scenario)


def _truth_table(rows, scenario):
    rec = dict(zip(_RECORD, rows.T))
    u, v, w = (rec[f"velocities/{c}-fps"] * FT for c in "uvw")
    speed = np.sqrt(u * u + v * v + w * w)
    lat, lon = rec["position/lat-geod-rad"], rec["position/long-gc-rad"]
    north, east, down = _local_ned(lat, lon, rec["position/h-agl-ft"] * FT, lat[0], lon[0])
    t = np.arange(len(u)) / scenario.fps
    alpha, beta = frames.wind_angles_from_velocity(np.column_stack([u, v, w]))
    truth = {
        "t_s": t,
        "p_rad_s": rec["velocities/p-rad_sec"], "q_rad_s": rec["velocities/q-rad_sec"],
        "r_rad_s": rec["velocities/r-rad_sec"],
        "alpha_rad": alpha, "beta_rad": beta,
        "u_m_s": u, "v_m_s": v, "w_m_s": w, "airspeed_m_s": speed,
        "phi_rad": np.unwrap(rec["attitude/phi-rad"]),
        "theta_rad": rec["attitude/theta-rad"],
        "psi_rad": np.unwrap(rec["attitude/psi-rad"]),
        "north_m": north, "east_m": east, "down_m": down,
        "alpha_jsbsim_rad": rec["aero/alpha-rad"], "beta_jsbsim_rad": rec["aero/beta-rad"],
        "throttle": rec["fcs/throttle-cmd-norm"], "nz_g": -rec["accelerations/n-pilot-z-norm"],
    }
    truth = {k: np.asarray(truth[k], dtype=float) for k in SIMULATED_TRUTH_COLUMNS}
    if not np.all(truth["down_m"] < 0.0):
        k = int(np.argmax(~(truth["down_m"] < 0.0)))
        if not np.isfinite(truth["down_m"][k]):
            raise FlightError(f"{scenario.source}: the flight diverged at t = {t[k]:.2f} s")
        raise FlightError(f"{scenario.source}: the aircraft hit the ground at t = {t[k]:.2f} s")
    bad = [k for k, a in truth.items() if not np.all(np.isfinite(a))]
    if bad:
        raise FlightError(f"{scenario.source}: the flight diverged ({bad[0]} not finite)")
    return truth
