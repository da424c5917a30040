"""Synthetic optical flow with known truth, for tests and benchmarks.

Flow comes from the exact model (:func:`vgraph.factors.flow_model.optical_flow`, Eqs. 15a-15b)
at random image points and depths, so any error an estimator makes on it is its own. Two
generators, one per kind of check:

* :func:`random_frame`: one frame in normalised image coordinates, with Gaussian noise on the
  flow itself (the per-frame solvers' tests and benchmarks).
* :func:`manoeuvre_flows`: a sequence of frames of a camera in pixels, flying a given
  manoeuvre, with pixel noise carried through the central difference (the flow's noise is then
  what a tracker's position noise gives), optional background clutter and outlier tracks (the
  factor graphs' tests and benchmarks).

For whole simulated logs with tracks, attitude and a scene, see
:func:`vgraph.datasets.synthetic.make_synthetic_log`.
"""
import numpy as np

from vgraph.factors import flow_model as fm
from vgraph.factors import frames
from vgraph.flow import FrameFlow

#: Half-sizes of the image box of :func:`random_frame`, normalised units (about 44 deg x 60 deg).
MU_HALF, NU_HALF = 0.39, 0.58


def random_frame(rng, R_body_paper, omega_body, V_body, n, depth_range_m=(30.0, 1500.0),
                 flow_noise=0.0, mu_half=MU_HALF, nu_half=NU_HALF, frame=7, t_s=0.25):
    """One frame's exact flow at random points, plus Gaussian flow noise.

    Parameters
    ----------
    rng : numpy.random.Generator
        Draws, in order: ``mu``, ``nu``, depths (each shape (n,)), then the noise of
        ``mu_dot`` and ``nu_dot`` if ``flow_noise`` > 0.
    R_body_paper : array, shape (3, 3)
        Paper camera axes in body axes.
    omega_body, V_body : array, shape (3,)
        Body rates, rad/s, and body velocity, m/s.
    n : int
        Features.
    depth_range_m : (float, float)
        Depths, uniform, m.
    flow_noise : float
        Standard deviation of the noise on each flow component, 1/s.
    mu_half, nu_half : float
        Features are uniform in ``|mu| <= mu_half``, ``|nu| <= nu_half``.
    frame, t_s : int, float
        The FrameFlow's frame number and time.

    Returns
    -------
    flow : FrameFlow
        ``track_id`` 0..n-1.
    depth : array, shape (n,)
        Depth of each feature along the optical axis, m.
    """
    R = np.asarray(R_body_paper, dtype=float)
    mu, nu = rng.uniform(-mu_half, mu_half, n), rng.uniform(-nu_half, nu_half, n)
    depth = rng.uniform(*depth_range_m, n)
    md, nd = fm.optical_flow(mu, nu, R.T @ np.asarray(omega_body, float),
                             R.T @ np.asarray(V_body, float), depth)
    if flow_noise:
        md = md + rng.normal(scale=flow_noise, size=n)
        nd = nd + rng.normal(scale=flow_noise, size=n)
    return FrameFlow(frame, t_s, np.arange(n), mu, nu, md, nd), depth


def manoeuvre_flows(camera, manoeuvre, n_frames, n_features, speed_m_s=100.0, fps=30.0,
                    noise_px=0.0, noise="gaussian", depth_range_m=(30.0, 300.0),
                    far_fraction=0.0, far_range_m=(2000.0, 5000.0), outlier_fraction=0.0,
                    outlier_px=20.0, seed=0, start=0):
    """Flows of a camera flying a manoeuvre, at random pixels and depths in every frame.

    Parameters
    ----------
    camera : vgraph.datasets.camera.CameraModel
        Image size, focal length (noise in pixels) and mount.
    manoeuvre : callable
        ``manoeuvre(t_s) -> (omega_body (3,), alpha, beta)``: body rates, rad/s, and wind-axis
        angles, rad, at time ``t_s``.
    n_frames, n_features : int
        Frames ``start .. start + n_frames - 1`` at ``k / fps`` s; features per frame (new
        points in every frame, each with its own ``track_id``).
    speed_m_s : float
        Airspeed, m/s.
    fps : float
        Frame rate, 1/s.
    noise_px : float
        Pixel noise on each position at frames ``k - 1, k, k + 1``, each axis: the standard
        deviation (``gaussian``) or the half-width (``uniform``), px. The flow is their
        central difference.
    noise : {"gaussian", "uniform"}
    depth_range_m : (float, float)
        Depths of the near features, uniform, m.
    far_fraction : float
        Share of features at ``far_range_m`` instead (background clutter, little parallax).
    outlier_fraction : float
        Share of features whose flow is off by ``outlier_px`` of one position, in a random
        direction (a bad match).
    seed : int
        Seed of every draw. Per frame: pixels, (far mask and far depths if ``far_fraction``),
        depths, the noise (3, 2, n), the outlier mask and the outlier directions.
    start : int
        First frame number.

    Returns
    -------
    flows : list of FrameFlow
    truth : dict
        ``omega`` (F, 3) body rad/s, ``alpha``, ``beta`` (F,) rad.
    """
    if noise not in ("gaussian", "uniform"):
        raise ValueError(f"noise must be 'gaussian' or 'uniform', got {noise!r}")
    rng = np.random.default_rng(seed)
    R, dt, f = camera.R_body_paper, 1.0 / fps, camera.fx
    flows, om, al, be = [], [], [], []
    for k in range(start, start + n_frames):
        omega, alpha, beta = manoeuvre(k * dt)
        V = speed_m_s * frames.velocity_direction_from_wind_angles(alpha, beta)
        px = rng.uniform([0, 0], [camera.width, camera.height], (n_features, 2))
        mu, nu = frames.paper_from_normalised_cv(*camera.normalise(px))
        if far_fraction > 0:
            far = rng.random(n_features) < far_fraction
            depth = np.where(far, rng.uniform(*far_range_m, n_features),
                             rng.uniform(*depth_range_m, n_features))
        else:
            depth = rng.uniform(*depth_range_m, n_features)
        mu_dot, nu_dot = fm.optical_flow(mu, nu, R.T @ omega, R.T @ V, depth)
        if noise == "gaussian":
            e = rng.normal(0.0, noise_px, (3, 2, n_features)) / f  # at k - 1, k, k + 1
        else:
            e = rng.uniform(-noise_px, noise_px, (3, 2, n_features)) / f
        mu, nu = mu + e[1, 0], nu + e[1, 1]
        mu_dot = mu_dot + (e[2, 0] - e[0, 0]) / (2 * dt)
        nu_dot = nu_dot + (e[2, 1] - e[0, 1]) / (2 * dt)
        bad = rng.random(n_features) < outlier_fraction
        ang = rng.uniform(0, 2 * np.pi, n_features)
        mu_dot = mu_dot + bad * outlier_px / f / (2 * dt) * np.cos(ang)
        nu_dot = nu_dot + bad * outlier_px / f / (2 * dt) * np.sin(ang)
        # new points every frame, so new track ids: no track spans two frames
        ids = (k - start) * n_features + np.arange(n_features)
        flows.append(FrameFlow(k, k * dt, ids, mu, nu, mu_dot, nu_dot))
        om.append(omega)
        al.append(alpha)
        be.append(beta)
    return flows, {"omega": np.array(om), "alpha": np.array(al), "beta": np.array(be)}
