"""Frames with known truth for the per-frame solver tests (a helper module, not a test).

Frames are built from :mod:`vgraph.factors.flow_model`: random features (60 deg x 47 deg
field), depths 30-1500 m, known body rates and velocity, for a nose camera and cameras turned
25 deg (pitched down) and 20 deg (yawed right, rolled). "0.5 px" flow noise is Gaussian with
std ``0.5 px / 554 px * 30 /s = 0.027 /s`` on each flow component (0.5 px position noise at
30 fps, focal length 554 px: a 640 px wide 60 deg camera).
"""
import numpy as np

from vgraph.datasets.synthetic import camera_mount
from vgraph.factors import frames
from vgraph.synthetic_flow import random_frame

NOISE_05PX = 0.5 / 554.0 * 30.0
SPEED = 150.0
MOUNTS = {
    "nose": frames.R_BODY_CAMERA_NOSE,
    "pitched25": camera_mount(pitch_down_rad=np.deg2rad(25.0)),
    "yawed20rolled": camera_mount(yaw_right_rad=np.deg2rad(20.0), roll_rad=np.deg2rad(15.0)),
}


def make_frame(rng, R_body_camera, n=100, alpha=0.1, beta=-0.05, speed=SPEED, noise=0.0,
               omega_body=None, depth_range=(30.0, 1500.0)):
    """A FrameFlow with truth (camera axes: omega, V, inverse depths; body: omega, alpha, beta),
    from :func:`vgraph.synthetic_flow.random_frame`."""
    R = frames.body_from_paper(R_body_camera)
    omega_body = rng.normal(scale=0.3, size=3) if omega_body is None else np.asarray(omega_body)
    V_body = speed * frames.velocity_direction_from_wind_angles(alpha, beta)
    flow, depth = random_frame(rng, R, omega_body, V_body, n, depth_range_m=depth_range,
                               flow_noise=noise)
    truth = dict(omega_cam=R.T @ omega_body, V_cam=R.T @ V_body, inv_depth=1.0 / depth,
                 omega_body=omega_body, alpha=alpha, beta=beta)
    return flow, R, truth


def unit(v):
    """``v`` scaled to unit length."""
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)

