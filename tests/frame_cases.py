"""Frames with known truth for the per-frame solver tests (a helper module, not a test).

Frames are built from :mod:`vgraph.factors.flow_model`: random features (60 deg x 47 deg
field), depths 30-1500 m, known body rates and velocity, for a nose camera and cameras turned
25 deg (pitched down) and 20 deg (yawed right, rolled). "0.5 px" flow noise is Gaussian with
std ``0.5 px / 554 px * 30 /s = 0.027 /s`` on each flow component (0.5 px position noise at
30 fps, focal length 554 px: a 640 px wide 60 deg camera).
"""
import numpy as np

from vgraph.datasets.synthetic import camera_mount
from vgraph.factors import flow_model as fm
from vgraph.factors import frames
from vgraph.flow import FrameFlow

NOISE_05PX = 0.5 / 554.0 * 30.0
SPEED = 150.0
MOUNTS = {
    "nose": frames.R_BODY_CAMERA_NOSE,
    "pitched25": camera_mount(pitch_down_rad=np.deg2rad(25.0)),
    "yawed20rolled": camera_mount(yaw_right_rad=np.deg2rad(20.0), roll_rad=np.deg2rad(15.0)),
}


def make_frame(rng, R_body_camera, n=100, alpha=0.1, beta=-0.05, speed=SPEED, noise=0.0,
               omega_body=None, depth_range=(30.0, 1500.0)):
    """A FrameFlow with truth (camera axes: omega, V, inverse depths; body: omega, alpha, beta)."""
    R = frames.body_from_paper(R_body_camera)
    omega_body = rng.normal(scale=0.3, size=3) if omega_body is None else np.asarray(omega_body)
    V_body = speed * frames.velocity_direction_from_wind_angles(alpha, beta)
    omega, V = R.T @ omega_body, R.T @ V_body
    mu, nu = rng.uniform(-0.39, 0.39, n), rng.uniform(-0.58, 0.58, n)
    depth = rng.uniform(*depth_range, n)
    md, nd = fm.optical_flow(mu, nu, omega, V, depth)
    md = md + rng.normal(scale=noise, size=n) if noise else md
    nd = nd + rng.normal(scale=noise, size=n) if noise else nd
    flow = FrameFlow(7, 0.25, np.arange(n), mu, nu, md, nd)
    truth = dict(omega_cam=omega, V_cam=V, inv_depth=1.0 / depth, omega_body=omega_body,
                 alpha=alpha, beta=beta)
    return flow, R, truth


def unit(v):
    """``v`` scaled to unit length."""
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)

