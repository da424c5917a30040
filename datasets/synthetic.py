"""Synthetic flight logs with known truth, for tests.

A rigid body flies through a static random scene of points (NED world, body x nose, y right wing,
z down). Body rates and body velocity are given as smooth functions of time; attitude (a unit
quaternion) and position are integrated together by RK4 with small substeps. Every point in front
of the camera and inside the image is projected with :meth:`CameraModel.project` (lens distortion
included), optionally with pixel noise, and logged with ``track_id`` = point index.

Use :func:`make_synthetic_log`; write the result with :func:`vgraph.datasets.flightlog.write_log`.
"""
from dataclasses import dataclass, field, replace

import numpy as np

from vgraph.datasets.camera import CameraModel
from vgraph.datasets.flightlog import FlightLog
from vgraph.datasets.observe import check_noise_kind
from vgraph.factors import frames


def default_omega_body(t):
    """Default body rates (p, q, r) at time ``t`` (s), rad/s: a rolling, pitching, yawing turn."""
    return np.array([0.6 + 0.3 * np.sin(2.0 * t),
                     0.25 + 0.1 * np.cos(1.5 * t),
                     -0.15 + 0.05 * np.sin(1.0 * t)])


def default_velocity_body(t):
    """Default body velocity (u, v, w) at time ``t`` (s), m/s: ~100 m/s, alpha ~3.4 deg,
    beta ~1.7 deg."""
    return np.array([100.0 + 2.0 * np.sin(0.5 * t),
                     3.0 + 1.0 * np.sin(1.3 * t),
                     6.0 + 2.0 * np.sin(0.9 * t)])


def camera_mount(pitch_down_rad=0.0, yaw_right_rad=0.0, roll_rad=0.0):
    """``R_body_camera`` of a camera turned away from the nose.

    Parameters
    ----------
    pitch_down_rad, yaw_right_rad, roll_rad : float
        The optical axis is pitched down, then yawed right, of the nose direction; the image is
        rolled (clockwise as seen by the camera) about the optical axis, rad.

    Returns
    -------
    R_body_camera : array, shape (3, 3)
        Columns: OpenCV camera axes in body axes.
    """
    # The same 3-2-1 sequence as an attitude: yaw, then pitch (up positive), then roll.
    turn = frames.rotation_ned_from_body(roll_rad, -pitch_down_rad, yaw_right_rad)
    return turn @ frames.R_BODY_CAMERA_NOSE


@dataclass
class SyntheticLog(FlightLog):
    """A :class:`~vgraph.datasets.flightlog.FlightLog` with the hidden state that made it.

    Attributes
    ----------
    points_ned : array, shape (K, 3)
        Scene points, NED, m; ``track_id`` k observes ``points_ned[k]``.
    R_ned_body : array, shape (F, 3, 3)
        Attitude at each frame (body -> NED).
    position_ned : array, shape (F, 3)
        Camera (= CG) position at each frame, NED, m.
    frame_t_s : array, shape (F,)
        Time of each frame ``0 .. F-1``, s.
    omega_body, velocity_body : callable
        ``f(t) -> array, shape (3,)``: the body rates (rad/s) and body velocity (m/s) flown.
    """

    points_ned: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    R_ned_body: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))
    position_ned: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    frame_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    omega_body: object = None
    velocity_body: object = None

    def eta_paper(self, frame_index, point_index):
        """Points relative to the camera, paper camera axes, m.

        Parameters
        ----------
        frame_index : int
            Index into ``frame_t_s`` (equal to the ``frame`` number of the tracks).
        point_index : array, shape (N,), int

        Returns
        -------
        eta : array, shape (N, 3)
        """
        R_np = self.R_ned_body[frame_index] @ self.camera.R_body_paper
        return (self.points_ned[point_index] - self.position_ned[frame_index]) @ R_np


def make_synthetic_log(n_frames=30, fps=30.0, n_points=300, omega_body=default_omega_body,
                       velocity_body=default_velocity_body, R_body_camera=None, camera=None,
                       noise_px=0.0, noise="uniform", seed=0, euler0_rad=(0.0, 0.06, 0.5),
                       position0_ned_m=(0.0, 0.0, -500.0), depth_range_m=(30.0, 300.0),
                       far_fraction=0.05, far_depth_range_m=(1500.0, 5000.0),
                       min_visible_fraction=0.9, min_depth_m=1.0, substeps=20):
    """A noise-controlled flight log with exact truth.

    Parameters
    ----------
    n_frames : int
        Frames ``0 .. n_frames-1`` at times ``k / fps``, s.
    fps : float
        Frame rate, 1/s.
    n_points : int
        Scene points (tracks).
    omega_body, velocity_body : callable or array, shape (3,)
        Body rates (p, q, r), rad/s, and body velocity (u, v, w), m/s, as smooth functions of
        time ``f(t_s) -> array (3,)`` or constants. Zero velocity gives pure rotation.
    R_body_camera : array, shape (3, 3), optional
        Camera mount (columns: OpenCV camera axes in body axes); default the camera's, or the
        nose camera. See :func:`camera_mount`.
    camera : CameraModel, optional
        Default: 640x480 pixels, 60 deg horizontal field of view, no distortion. A camera
        without ``trim_speed_m_s`` gets the initial airspeed.
    noise_px : float
        Pixel noise: half-width (``uniform``) or standard deviation (``gaussian``), each axis.
    noise : {"uniform", "gaussian"}
    seed : int
        Seed of the scene and the noise.
    euler0_rad : (phi, theta, psi)
        Initial attitude, Euler 3-2-1 from NED to body, rad.
    position0_ned_m : array, shape (3,)
        Initial position, NED, m.
    depth_range_m : (float, float)
        Depth along the optical axis at which points are placed on rays through random pixels
        of a random frame, m.
    far_fraction : float
        Share of points placed at ``far_depth_range_m`` instead (background clutter).
    min_visible_fraction : float
        Points are drawn in batches (a few tries) and those seen longest are kept: first those
        seen in every frame, then those seen in at least this share of the frames, so most
        tracks span the whole log for any motion and mount.
    min_depth_m : float
        Points nearer than this along the optical axis are not observed, m.
    substeps : int
        RK4 steps per frame interval.

    Returns
    -------
    SyntheticLog
        ``path`` None; ``tracks`` sorted by frame then track_id; ``truth`` one row per frame with
        ``t_s``, ``p_rad_s``, ``q_rad_s``, ``r_rad_s``, ``alpha_rad`` (atan2(w, u)),
        ``beta_rad`` (asin(v/|V|); both 0 at zero speed), ``u_m_s``, ``v_m_s``, ``w_m_s``,
        ``airspeed_m_s``, ``phi_rad``, ``theta_rad``, ``psi_rad``, ``north_m``, ``east_m``,
        ``down_m``.
    """
    n_frames, n_points, substeps = int(n_frames), int(n_points), int(substeps)
    if n_frames < 1 or n_points < 0 or substeps < 1 or not fps > 0:
        raise ValueError(f"need n_frames >= 1, n_points >= 0, substeps >= 1 and fps > 0; got "
                         f"{n_frames}, {n_points}, {substeps}, {fps}")
    check_noise_kind(noise)
    if noise_px < 0:
        raise ValueError(f"noise_px must be >= 0, got {noise_px}")
    omega_f, vel_f = _as_function(omega_body, "omega_body"), _as_function(velocity_body,
                                                                            "velocity_body")
    camera = _camera(camera, R_body_camera, vel_f(0.0))
    rng = np.random.default_rng(seed)

    t = np.arange(n_frames) / float(fps)
    q, pos = _integrate(omega_f, vel_f, t,
                        _quat_from_rot(frames.rotation_ned_from_body(*euler0_rad)),
                        np.asarray(position0_ned_m, dtype=float), substeps)
    R_nb = _rot_from_quat(q)
    R_nc = R_nb @ camera.R_body_camera  # OpenCV camera axes -> NED, per frame
    bounds = _undistorted_bounds(camera)
    points = _scene(rng, camera, R_nc, pos, n_points, depth_range_m, far_fraction,
                    far_depth_range_m, min_visible_fraction, min_depth_m, bounds)

    cols = {"frame": [], "t_s": [], "track_id": [], "x_px": [], "y_px": []}
    for k in range(n_frames):
        px, seen = _observe(camera, points, R_nc[k], pos[k], min_depth_m, bounds)
        ids = np.flatnonzero(seen)
        px = px[ids]
        if noise_px > 0:
            px = px + (rng.uniform(-noise_px, noise_px, px.shape) if noise == "uniform"
                       else rng.normal(0.0, noise_px, px.shape))
            inside = camera.in_image(px)
            ids, px = ids[inside], px[inside]
        cols["frame"].append(np.full(len(ids), k, dtype=np.int64))
        cols["t_s"].append(np.full(len(ids), t[k]))
        cols["track_id"].append(ids.astype(np.int64))
        cols["x_px"].append(px[:, 0])
        cols["y_px"].append(px[:, 1])
    tracks = {c: np.concatenate(v) for c, v in cols.items()}
    truth = _truth_table(t, omega_f, vel_f, R_nb, pos)
    return SyntheticLog(path=None, camera=camera, tracks=tracks, truth=truth, points_ned=points,
                        R_ned_body=R_nb, position_ned=pos, frame_t_s=t, omega_body=omega_f,
                        velocity_body=vel_f)


# --------------------------------------------------------------------------------------------
# Motion


def _as_function(x, name):
    if callable(x):
        def f(t):
            v = np.asarray(x(t), dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name}({t}) must return 3 finite numbers, got {v!r}")
            return v
        return f
    v = np.asarray(x, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a callable of time or 3 finite numbers, got {x!r}")
    return lambda t: v


def _camera(camera, R_body_camera, V0):
    if camera is None:
        camera = CameraModel.from_fov(640, 480, np.deg2rad(60.0))
    if R_body_camera is not None:
        R = np.asarray(R_body_camera, dtype=float)
        if not frames.is_rotation(R):
            raise ValueError(f"R_body_camera is not a rotation matrix: {R!r}")
        camera = replace(camera, R_body_camera=R)
    if camera.trim_speed_m_s is None and np.linalg.norm(V0) > 0:
        camera = replace(camera, trim_speed_m_s=float(np.linalg.norm(V0)))
    return camera


def _quat_mul(a, b):
    """Hamilton product of quaternions (w, x, y, z)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw])


def _quat_from_rot(R):
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd: the largest of the four
    squared components is taken from the diagonal, the others from off-diagonal sums)."""
    R = np.asarray(R, dtype=float)
    trace = np.trace(R)
    k = int(np.argmax([trace, R[0, 0], R[1, 1], R[2, 2]]))
    if k == 0:
        w = 0.5 * np.sqrt(1.0 + trace)
        q = [w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w),
             (R[1, 0] - R[0, 1]) / (4 * w)]
    elif k == 1:
        x = 0.5 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / (4 * x), x, (R[0, 1] + R[1, 0]) / (4 * x),
             (R[0, 2] + R[2, 0]) / (4 * x)]
    elif k == 2:
        y = 0.5 * np.sqrt(1.0 - R[0, 0] + R[1, 1] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / (4 * y), (R[0, 1] + R[1, 0]) / (4 * y), y,
             (R[1, 2] + R[2, 1]) / (4 * y)]
    else:
        z = 0.5 * np.sqrt(1.0 - R[0, 0] - R[1, 1] + R[2, 2])
        q = [(R[1, 0] - R[0, 1]) / (4 * z), (R[0, 2] + R[2, 0]) / (4 * z),
             (R[1, 2] + R[2, 1]) / (4 * z), z]
    return np.array(q)


def _rot_from_quat(q):
    """Rotation matrices of unit quaternions, shape (..., 4) -> (..., 3, 3)."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    R = np.empty(w.shape + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def _derivative(t, state, omega_f, vel_f):
    """d/dt of (quaternion body->NED, NED position): q_dot = q (x) (0, omega)/2, p_dot = R V."""
    q = state[:4]
    q_dot = 0.5 * _quat_mul(q, np.concatenate([[0.0], omega_f(t)]))
    p_dot = _rot_from_quat(q / np.linalg.norm(q)) @ vel_f(t)
    return np.concatenate([q_dot, p_dot])


def _integrate(omega_f, vel_f, t_frames, q0, p0, substeps):
    """RK4 of attitude and position, sampled at ``t_frames``: q (F, 4), p (F, 3)."""
    state = np.concatenate([q0, p0])
    out = np.empty((len(t_frames), 7))
    out[0] = state
    for k in range(1, len(t_frames)):
        t0, h = t_frames[k - 1], (t_frames[k] - t_frames[k - 1]) / substeps
        for j in range(substeps):
            s = t0 + j * h
            k1 = _derivative(s, state, omega_f, vel_f)
            k2 = _derivative(s + h / 2, state + h / 2 * k1, omega_f, vel_f)
            k3 = _derivative(s + h / 2, state + h / 2 * k2, omega_f, vel_f)
            k4 = _derivative(s + h, state + h * k3, omega_f, vel_f)
            state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            state[:4] /= np.linalg.norm(state[:4])
        out[k] = state
    return out[:, :4], out[:, 4:]


def _truth_table(t, omega_f, vel_f, R_nb, pos):
    omega = np.array([omega_f(s) for s in t]).reshape(-1, 3)
    V = np.array([vel_f(s) for s in t]).reshape(-1, 3)
    speed = np.linalg.norm(V, axis=1)
    moving = speed > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha, beta = frames.wind_angles_from_velocity(V)
    alpha, beta = np.where(moving, alpha, 0.0), np.where(moving, beta, 0.0)   # 0 at rest
    phi, theta, psi = frames.euler_from_rotation_ned_body(R_nb)
    return {"t_s": np.asarray(t, dtype=float), "p_rad_s": omega[:, 0], "q_rad_s": omega[:, 1],
            "r_rad_s": omega[:, 2], "alpha_rad": alpha, "beta_rad": beta,
            "u_m_s": V[:, 0], "v_m_s": V[:, 1], "w_m_s": V[:, 2], "airspeed_m_s": speed,
            "phi_rad": phi, "theta_rad": theta, "psi_rad": psi,
            "north_m": pos[:, 0], "east_m": pos[:, 1], "down_m": pos[:, 2]}


# --------------------------------------------------------------------------------------------
# Scene and observation


def _undistorted_bounds(camera, margin=0.1):
    """Box of undistorted normalised coordinates (xmin, xmax, ymin, ymax) covering the image.

    Points far outside the field of view can fold back into the image through the distortion
    polynomial; only points inside this box (slightly widened) are projected.
    """
    xn, yn = camera.normalise(camera.border_pixels())
    dx, dy = margin * (xn.max() - xn.min()), margin * (yn.max() - yn.min())
    return xn.min() - dx, xn.max() + dx, yn.min() - dy, yn.max() + dy


def _observe(camera, points_ned, R_nc, position, min_depth_m, bounds):
    """Noise-free pixels (N, 2) of points seen from one pose, and the mask of those seen (N,)."""
    p_cam = (points_ned - position) @ R_nc
    z = p_cam[:, 2]
    seen = z > min_depth_m
    zs = np.where(seen, z, 1.0)
    xn, yn = p_cam[:, 0] / zs, p_cam[:, 1] / zs
    seen &= (xn >= bounds[0]) & (xn <= bounds[1]) & (yn >= bounds[2]) & (yn <= bounds[3])
    px = np.full((len(points_ned), 2), np.nan)
    if seen.any():
        px[seen] = camera.project(p_cam[seen])
        seen[seen] = camera.in_image(px[seen])
    return px, seen


def _scene(rng, camera, R_nc, pos, n_points, depth_range, far_fraction, far_depth_range,
           min_visible_fraction, min_depth_m, bounds, tries=8):
    """Random static points on rays through random pixels of random frames.

    Candidates are drawn in batches until ``n_points`` of them are seen in every frame (or the
    tries run out); the longest-lived are kept, so tracks span the log whatever the mount.
    """
    n_frames = len(pos)
    cands, counts = [np.zeros((0, 3))], [np.zeros(0, dtype=int)]
    n_full, n_drawn = 0, 0
    for _ in range(tries):
        if n_full >= n_points:
            break
        # Batch size from the share of candidates seen so far to survive the whole log.
        rate = max(n_full / n_drawn, 0.02) if n_drawn else 0.25
        m = int(min(max(1.5 * (n_points - n_full) / rate, 16), 50 * max(n_points, 16)))
        n_drawn += m
        k = rng.integers(0, n_frames, m)
        px = np.column_stack([rng.uniform(-0.5, camera.width - 0.5, m),
                              rng.uniform(-0.5, camera.height - 0.5, m)])
        xn, yn = camera.normalise(px)
        far = rng.random(m) < far_fraction
        depth = np.where(far, rng.uniform(*far_depth_range, m), rng.uniform(*depth_range, m))
        p_cam = np.column_stack([xn, yn, np.ones(m)]) * depth[:, None]
        cand = pos[k] + np.einsum("nij,nj->ni", R_nc[k], p_cam)
        count = np.zeros(m, dtype=int)
        for f in range(n_frames):
            count += _observe(camera, cand, R_nc[f], pos[f], min_depth_m, bounds)[1]
        cands.append(cand)
        counts.append(count)
        n_full += int(np.sum(count == n_frames))
    cand, count = np.concatenate(cands), np.concatenate(counts)
    # Longest-lived first; candidates are in random order, so ties stay random.
    order = np.argsort(-count, kind="stable")
    good = order[count[order] >= np.ceil(min_visible_fraction * n_frames)]
    chosen = good[:n_points]
    if len(chosen) < n_points:  # motion too wild for long tracks: take the best of the rest
        chosen = order[:n_points]
    return cand[chosen[rng.permutation(len(chosen))]]
