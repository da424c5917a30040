"""Cramér-Rao bounds of a simulated log: what the data allow, per frame and for the graph.

* **Per frame** (:func:`frame_crlb`, :func:`log_crlb`): the inverse Fisher information of one
  frame's flow at the truth, the unknowns being the body rates, the translation direction and
  every feature's inverse depth (a nuisance, eliminated): :mod:`vgraph.factors.fisher`. Flow
  noise and the features' position noise (errors in variables) both enter. It bounds any
  unbiased per-frame estimator (J1, J2, J3, the MLE, the five-point peer).
* **The graph's posterior bound** (:func:`posterior_bound`): stage one's factor graph
  (:mod:`vgraph.graph.rates`: the whitened Eq. 38 of every feature, here with each feature's
  own noise, plus the rates' and directions' random walks the smoother assumes) built at the
  truth with noise-free flow, its ``gtsam.Marginals``: the Bayesian bound of the linearised
  model. Its alpha and beta come from stage one's direction: the long-baseline chords, which
  see the translation over many frames, are not in it, so the smoother with chords may beat it.

Both need each feature's true position and depth: the scene (points and poses) of a simulated
log, as a table of noise-free observations (:func:`observation_table`). Every bound is for
Gaussian noise of the log's noise variance (uniform noise's bounded support is not used).
Sigmas: body rates, rad/s; alpha, beta, rad. Frames without five features: NaN; a frame whose
information does not fix a quantity: inf.
"""
from types import SimpleNamespace

import numpy as np

from vgraph.factors import fisher
from vgraph.factors import flow_model as fm
from vgraph.factors.frames import paper_from_normalised_cv

#: Order of the bounds' columns.
QUANTITIES = ("p", "q", "r", "alpha", "beta")
#: Fewest features for a frame's bound (five unknowns).
MIN_FEATURES = 5


def pixel_noise_std(noise_px, kind="uniform"):
    """Standard deviation of the simulator's pixel noise, px: a uniform noise's half-width
    ``a`` has std ``a / sqrt(3)``; ``gaussian`` gives the std itself."""
    if kind not in ("uniform", "gaussian"):
        raise ValueError(f"kind must be 'uniform' or 'gaussian', got {kind!r}")
    return float(noise_px) / np.sqrt(3.0) if kind == "uniform" else float(noise_px)


def normalised_noise(sigma_px, focal_px, dt_s):
    """``(sigma_flow, sigma_position)`` in normalised image units of pixel noise ``sigma_px``:
    position ``sigma_px / f``; central-difference flow ``sigma_px / (f sqrt(2) dt)`` (1/s), as
    :func:`vgraph.graph.noise.pixels_per_flow` converts."""
    sigma_position = float(sigma_px) / float(focal_px)
    return sigma_position / (np.sqrt(2.0) * float(dt_s)), sigma_position


def _wind_jacobian(R, t, B):
    """d(alpha, beta) / d(tangent coordinates at ``t``) (2, 2); ``t`` camera axes."""
    from vgraph.frame.uncertainty import wind_angle_jacobian

    return wind_angle_jacobian(R @ t) @ R @ B


def _tangent_basis(t):
    from vgraph.frame.parallax import tangent_basis

    return tangent_basis(t)


def frame_crlb(mu, nu, inv_depth, omega_body, velocity_body, R_body_paper, sigma_flow,
               sigma_position=0.0):
    """One frame's Cramér-Rao bound at the truth.

    Parameters
    ----------
    mu, nu : array, shape (N,)
        True feature positions, paper image axes (normalised).
    inv_depth : array, shape (N,)
        True ``1 / d`` (depth along the optical axis), 1/m.
    omega_body, velocity_body : array, shape (3,)
        True body rates (rad/s) and body velocity (m/s).
    R_body_paper : array, shape (3, 3)
    sigma_flow : float
        Flow noise per component, 1/s.
    sigma_position : float
        Position noise per component, normalised units (0: flow noise only).

    Returns
    -------
    sigma : array, shape (5,)
        Bound on the standard deviations of p, q, r (rad/s), alpha, beta (rad); NaN with fewer
        than :data:`MIN_FEATURES` features, inf where the information is singular.
    cov : array, shape (5, 5)
        The bound's covariance of the same quantities (NaN/inf likewise).
    """
    mu, nu, rho = (np.asarray(x, dtype=float) for x in (mu, nu, inv_depth))
    if mu.size < MIN_FEATURES:
        return np.full(5, np.nan), np.full((5, 5), np.nan)
    R = np.asarray(R_body_paper, dtype=float)
    omega = R.T @ np.asarray(omega_body, dtype=float)
    V = R.T @ np.asarray(velocity_body, dtype=float)
    speed = float(np.linalg.norm(V))
    t = V / speed
    B = _tangent_basis(t)
    info = fisher.frame_information(mu, nu, omega, t, speed * rho, B, sigma_flow,
                                    sigma_position)
    J = np.zeros((5, 5))
    J[:3, :3] = R
    J[3:, 3:] = _wind_jacobian(R, t, B)
    cov = _inverse_or_inf(info)
    if not np.isfinite(cov).all():
        # the rates may still be fixed where the direction is not (pure rotation)
        return _partial_bound(info, R), np.full((5, 5), np.inf)
    cov = J @ cov @ J.T
    return np.sqrt(np.clip(cov.diagonal(), 0.0, None)), cov


def _inverse_or_inf(info):
    """``info^-1``, or inf where it is (numerically) singular."""
    w = np.linalg.eigvalsh(info)
    if not w[0] > 1e-12 * max(w[-1], 1e-300):
        return np.full(info.shape, np.inf)
    return np.linalg.inv(info)


def _partial_bound(info, R):
    """Bounds where the direction is undetermined: the angles inf, the rates' that of the
    direction known (``info[:3, :3]^-1``: exact when the translational flow is nil, as the
    blocks then decouple; lower, so still a bound, otherwise)."""
    out = np.full(5, np.inf)
    C = _inverse_or_inf(info[:3, :3])
    if np.isfinite(C).all():
        out[:3] = np.sqrt(np.clip((R @ C @ R.T).diagonal(), 0.0, None))
    return out


# ----------------------------------------------------------------------------- the scene


def observation_table(frame, track_id, point, points_ned, truth, camera):
    """Every noise-free observation's true position and depth, from the scene.

    Parameters
    ----------
    frame, track_id, point : array, shape (M,), int
        Each observation's frame (= truth row), track and scene point.
    points_ned : array, shape (K, 3)
        Scene points, NED, m.
    truth : table
        One row per frame: ``t_s``, NED position and Euler columns, ``p_rad_s`` ...,
        ``u_m_s, v_m_s, w_m_s``.
    camera : vgraph.datasets.camera.CameraModel

    Returns
    -------
    dict of str -> array, shape (M,)
        ``frame``, ``track_id``, ``mu``, ``nu`` (paper image axes, undistorted), ``depth_m``
        (along the optical axis), sorted by frame then track.
    """
    from vgraph.datasets.observe import truth_poses

    frame = np.asarray(frame, dtype=np.int64)
    track_id = np.asarray(track_id, dtype=np.int64)
    point = np.asarray(point, dtype=np.int64)
    pos, R_nb = truth_poses(truth, rows=frame)
    rel = np.asarray(points_ned, dtype=float)[point] - pos
    # OpenCV camera axes of each observation's pose (points_in_camera, one pose per row)
    R_nc = R_nb @ np.asarray(camera.R_body_camera, dtype=float)
    pc = np.einsum("mi,mij->mj", rel, R_nc)
    z = pc[:, 2]
    mu, nu = paper_from_normalised_cv(pc[:, 0] / z, pc[:, 1] / z)
    order = np.lexsort((track_id, frame))
    return {"frame": frame[order], "track_id": track_id[order], "mu": mu[order],
            "nu": nu[order], "depth_m": z[order]}


def scene_table_of_synthetic(log):
    """:func:`observation_table` of a :class:`vgraph.datasets.synthetic.SyntheticLog` (its
    ``track_id`` is the point index), from its noise-free geometry."""
    tr = log.tracks
    return observation_table(tr["frame"], tr["track_id"], tr["track_id"], log.points_ned,
                             log.truth, log.camera)


def _truth_at(truth, k):
    omega = np.array([truth[c][k] for c in ("p_rad_s", "q_rad_s", "r_rad_s")], dtype=float)
    V = np.array([truth[c][k] for c in ("u_m_s", "v_m_s", "w_m_s")], dtype=float)
    return omega, V


def frame_truths(flows, table, truth):
    """Per flow frame, the true geometry of the features the estimators see.

    Parameters
    ----------
    flows : list of vgraph.flow.FrameFlow
        The log's flow (which features each frame has).
    table : dict
        :func:`observation_table`.
    truth : table
        One row per frame number (row ``k`` at frame ``k``'s time, else ``ValueError``).

    Returns
    -------
    list of SimpleNamespace
        ``frame``, ``t_s``, ``mu``, ``nu``, ``inv_depth`` (true, of the flow's features found
        in the table), ``omega_body``, ``velocity_body``, ``dt_s`` (half the span of the
        neighbouring frames: the central difference's step), ``central`` (False for the first
        and last frame, whose flow is a one-sided difference), ``flow_gain`` (the flow's,
        :attr:`vgraph.flow.FrameFlow.flow_gain`).
    """
    key = table["frame"] * (1 << 32) + table["track_id"]
    t = np.array([f.t_s for f in flows])
    t_truth = np.asarray(truth["t_s"], dtype=float)
    frames = np.array([f.frame for f in flows], dtype=int)
    if len(frames) and (frames.max() >= len(t_truth)
                        or not np.allclose(t_truth[frames], t, rtol=0.0, atol=1e-6)):
        raise ValueError("truth must have one row per frame number, at the frames' times")
    out = []
    for i, f in enumerate(flows):
        want = f.frame * (1 << 32) + f.track_id
        j = np.searchsorted(key, want)
        j = np.clip(j, 0, len(key) - 1)
        found = key[j] == want
        j = j[found]
        if 0 < i < len(flows) - 1:
            dt = 0.5 * (t[i + 1] - t[i - 1])
        else:
            dt = float(np.median(np.diff(t))) if len(t) > 1 else np.nan
        omega, V = _truth_at(truth, f.frame)
        out.append(SimpleNamespace(frame=f.frame, t_s=f.t_s, mu=table["mu"][j],
                                   nu=table["nu"][j], inv_depth=1.0 / table["depth_m"][j],
                                   omega_body=omega, velocity_body=V, dt_s=dt,
                                   central=0 < i < len(flows) - 1, flow_gain=f.flow_gain))
    return out


def _frame_noise(ft, sigma_px, focal):
    """``(sigma_flow, sigma_position)`` of a frame: the flow's gain times the position noise
    where the flow says it (a one-sided difference at the first and last frame: over three
    frames 3.6 times the central one's noise, over two frames twice), else the central
    difference's (the one-sided flow's correlation with the position noise, which shares a
    sample, is left out)."""
    s_flow, s_pos = normalised_noise(sigma_px, focal, ft.dt_s)
    gain = getattr(ft, "flow_gain", None)
    if gain is not None:
        return s_pos * gain, s_pos
    return (s_flow if getattr(ft, "central", True) else 2.0 * s_flow), s_pos


def log_crlb(truths, camera, sigma_px, errors_in_variables=True):
    """Per-frame bounds of a log.

    Parameters
    ----------
    truths : list
        :func:`frame_truths`.
    camera : vgraph.datasets.camera.CameraModel
    sigma_px : float
        Pixel noise std of the tracks, px (:func:`pixel_noise_std`).
    errors_in_variables : bool
        Include the position noise (else flow noise only).

    Returns
    -------
    dict
        ``t_s`` (F,), ``sigma`` (F, 5): p, q, r (rad/s), alpha, beta (rad); ``n_features``
        (F,).
    """
    focal = 0.5 * (camera.fx + camera.fy)
    R = camera.R_body_paper
    sig = np.full((len(truths), 5), np.nan)
    for k, ft in enumerate(truths):
        s_flow, s_pos = _frame_noise(ft, sigma_px, focal)
        if sigma_px <= 0:
            sig[k] = 0.0
            continue
        sig[k] = frame_crlb(ft.mu, ft.nu, ft.inv_depth, ft.omega_body, ft.velocity_body, R,
                            s_flow, s_pos if errors_in_variables else 0.0)[0]
    return {"t_s": np.array([ft.t_s for ft in truths]), "sigma": sig,
            "n_features": np.array([len(ft.mu) for ft in truths])}


# ----------------------------------------------------------------------------- the graph


def posterior_bound(truths, camera, sigma_px, params=None, errors_in_variables=True):
    """The posterior bound of stage one's model: its factor graph at the truth, marginals.

    Every frame with :data:`MIN_FEATURES` features gets the whitened Eq. 38 factor of all its
    features (noise-free flow at the truth, each feature's own residual sigma,
    :func:`vgraph.factors.fisher.whitened_residual_variance`, no robust kernel: at the truth
    its weights are 1); the rates and directions are chained by the smoother's random walks
    (:mod:`vgraph.graph.priors`, ``params``' spectral densities), the first rates by its weak
    prior. ``gtsam.Marginals`` at the truth then gives each frame's covariance: that of the
    Gauss-Newton posterior, the Bayesian Cramér-Rao bound of the linearised model.

    Parameters
    ----------
    truths : list
        :func:`frame_truths`.
    camera : vgraph.datasets.camera.CameraModel
    sigma_px : float
        Pixel noise std, px.
    params : vgraph.graph.GraphParameters, optional
        The smoother's settings (default its defaults). The rates' prior is the walk at
        ``rate_psd`` alone: a slope prior (``rate_acceleration_psd``) is not in the bound, and
        an estimator with one may go below it.
    errors_in_variables : bool

    Returns
    -------
    dict
        As :func:`log_crlb` (``sigma`` (F, 5): p, q, r, alpha, beta; alpha, beta NaN on frames
        without a direction key).
    """
    import gtsam
    from gtsam.symbol_shorthand import T, W

    from vgraph.factors import gtsam_factors as gf
    from vgraph.graph import GraphParameters
    from vgraph.graph.priors import chain_start, direction_walk, rate_walk

    params = GraphParameters() if params is None else params
    focal = 0.5 * (camera.fx + camera.fy)
    R = camera.R_body_paper
    t_s = np.array([ft.t_s for ft in truths])
    dt = np.diff(t_s, prepend=t_s[0] - (np.median(np.diff(t_s)) if len(t_s) > 1 else 1.0))
    # the priors module reads the walk's settings and times from a prepared log
    # (Gaussian walk: the bound is the linear-Gaussian posterior, as the offline smoother's)
    log = SimpleNamespace(params=params, dt_s=dt, frames=[SimpleNamespace(t_s=x) for x in t_s],
                          rate_walk_huber=np.inf, acceleration_psd=None)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    has_t, last = [], None
    for k, ft in enumerate(truths):
        omega_cam = R.T @ ft.omega_body
        V = R.T @ ft.velocity_body
        speed = float(np.linalg.norm(V))
        t = V / speed
        values.insert(W(k), np.asarray(ft.omega_body, dtype=float))
        graph.add(chain_start(W(k), np.asarray(ft.omega_body, float), params.initial_rate_sigma)
                  if k == 0 else rate_walk(k, log))
        ok = len(ft.mu) >= MIN_FEATURES and sigma_px > 0
        has_t.append(ok)
        if not ok:
            continue
        s_flow, s_pos = _frame_noise(ft, sigma_px, focal)
        lam = speed * ft.inv_depth
        md, nd = fm.optical_flow(ft.mu, ft.nu, omega_cam, V, 1.0 / ft.inv_depth)
        var = fisher.whitened_residual_variance(ft.mu, ft.nu, omega_cam, t, lam, s_flow,
                                                s_pos if errors_in_variables else 0.0)
        values.insert(T(k), gtsam.Unit3(t))
        graph.add(gf.rates_foe_frame_factor(W(k), T(k), ft.mu, ft.nu, md, nd, R, np.sqrt(var),
                                            kernel=None, whiten=True))
        if last is not None:
            graph.add(direction_walk(last, k, log))
        last = k
    marginals = gtsam.Marginals(graph, values)
    sig = np.full((len(truths), 5), np.nan)
    for k, ft in enumerate(truths):
        C = marginals.marginalCovariance(W(k))
        sig[k, :3] = np.sqrt(np.clip(np.diag(C), 0.0, None))
        if has_t[k]:
            unit = values.atUnit3(T(k))
            Jw = _wind_jacobian(R, unit.point3(), unit.basis())
            sig[k, 3:] = np.sqrt(np.clip(np.diag(Jw @ marginals.marginalCovariance(T(k)) @ Jw.T),
                                         0.0, None))
    return {"t_s": t_s, "sigma": sig, "n_features": np.array([len(ft.mu) for ft in truths])}


def bound_over_frames(bound, t_s):
    """RMS of a bound's sigmas over the frames at times ``t_s`` (an estimator's frames).

    Each estimate time takes the nearest bound frame's variance; frames with a non-finite
    bound are left out (and counted).

    Returns
    -------
    rms : array, shape (5,)
        Per quantity, ``sqrt(mean(sigma^2))``; NaN where no frame has a finite bound.
    """
    t = np.asarray(bound["t_s"], dtype=float)
    out = np.full(5, np.nan)
    for q, times in enumerate(t_s):
        times = np.asarray(times, dtype=float)
        if times.size == 0 or t.size == 0:
            continue
        j = np.clip(np.searchsorted(t, times), 1, max(len(t) - 1, 1)) if len(t) > 1 else \
            np.zeros(times.size, dtype=int)
        if len(t) > 1:  # the nearer of the two neighbours
            j = np.where(np.abs(t[j - 1] - times) <= np.abs(t[j] - times), j - 1, j)
        v = bound["sigma"][j, q] ** 2
        v = v[np.isfinite(v)]
        if v.size:
            out[q] = float(np.sqrt(v.mean()))
    return out
