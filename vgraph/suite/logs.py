"""The log of one suite run: the entry's flight and scene, then the seed's noise and outliers.

A run's log is made in four steps, each by the library's own generator:

1. the noise-free scene: :func:`vgraph.datasets.simulate.simulate_scene` of the entry's
   scenario cut to the run's length, or :func:`vgraph.datasets.synthetic.make_synthetic_log`
   (scene seed 0); cached per process, since every estimator and seed of an entry shares it;
2. pixel noise, :func:`vgraph.datasets.observe.add_pixel_noise` with the run's seed;
3. a random subset of tracks averaging ``features_per_frame`` per frame (seed + 1);
4. outliers, :mod:`vgraph.datasets.contamination` (seeds + 2, + 3).

The scene also gives every observation's true position and depth
(:func:`vgraph.bounds.observation_table`), from which :func:`run_bounds` computes a run's
Cramér-Rao bounds on the features its log keeps.
"""
from dataclasses import replace

import numpy as np

#: Scenes kept per process (each a few MB).
_SCENE_CACHE_SIZE = 4
_scene_cache = {}


def cut_scenario(scenario, duration_s):
    """The scenario's manoeuvre cut at ``duration_s`` (s): a :class:`Scenario`."""
    kept = []
    for seg in scenario.segments:
        kept.append(seg)
        if seg.until_s >= duration_s:
            kept[-1] = replace(seg, until_s=float(duration_s))
            break
    return replace(scenario, segments=tuple(kept))


def _motion_functions(motion):
    """Body rates (rad/s) and body velocity (m/s) as functions of time, from an entry's
    ``synthetic.motion``."""
    mean, amp = motion["rates_rad_s"], motion["rates_amplitude_rad_s"]
    w = 2.0 * np.pi / motion["rates_period_s"]
    phase = np.array([0.0, 0.5 * np.pi, np.pi])
    a, b, speed = motion["alpha_rad"], motion["beta_rad"], motion["speed_m_s"]
    velocity = speed * np.array([np.cos(a) * np.cos(b), np.sin(b), np.sin(a) * np.cos(b)])
    return (lambda t: mean + amp * np.sin(w * t + phase)), velocity


def _scene(entry, duration_s):
    """(camera, truth, noise-free tracks, observation table) of an entry at a log length,
    cached (the table: :func:`vgraph.bounds.observation_table`)."""
    key = (entry.source, entry.definition, float(duration_s))
    if key in _scene_cache:
        return _scene_cache[key]
    if entry.synthetic is not None:
        from vgraph.datasets.synthetic import make_synthetic_log

        kw = dict(entry.synthetic)
        omega, velocity = _motion_functions(kw.pop("motion"))
        fps = kw.pop("fps")
        log = make_synthetic_log(n_frames=int(round(duration_s * fps)) + 1, fps=fps,
                                 omega_body=omega, velocity_body=velocity, seed=0, **kw)
        from vgraph.bounds import scene_table_of_synthetic

        scene = (log.camera, log.truth, log.tracks, scene_table_of_synthetic(log))
    else:
        from vgraph.datasets.observe import assign_track_ids
        from vgraph.datasets.simulate import simulate_scene

        from vgraph.bounds import observation_table

        scenario = cut_scenario(entry.scenario, duration_s)
        truth, city, obs = simulate_scene(scenario)
        tracks = {"frame": obs["frame"], "t_s": obs["t_s"],
                  "track_id": assign_track_ids(obs["frame"], obs["point"]),
                  "x_px": np.asarray(obs["x_px"], dtype=float),
                  "y_px": np.asarray(obs["y_px"], dtype=float)}
        table = observation_table(obs["frame"], tracks["track_id"], obs["point"], city.points,
                                  truth, scenario.camera)
        scene = (scenario.camera, truth, tracks, table)
    while len(_scene_cache) >= _SCENE_CACHE_SIZE:
        _scene_cache.pop(next(iter(_scene_cache)))
    _scene_cache[key] = scene
    return scene


def subsample_tracks(tracks, per_frame, seed):
    """A random subset of whole tracks averaging ``per_frame`` observations per frame.

    Returns
    -------
    dict of str -> array
        The rows of the kept tracks, in their order (a new table; all of it if the log has
        fewer).
    """
    frames = np.unique(tracks["frame"])
    mean = len(tracks["frame"]) / max(len(frames), 1)
    if mean <= per_frame:
        return {c: np.array(v, copy=True) for c, v in tracks.items()}
    ids = np.unique(tracks["track_id"])
    rng = np.random.default_rng(seed)
    # Tracks live for different spans: add random tracks until the rows reach the target.
    order = rng.permutation(len(ids))
    rows_per_id = np.bincount(np.searchsorted(ids, tracks["track_id"]), minlength=len(ids))
    cum = np.cumsum(rows_per_id[order])
    n_keep = int(np.searchsorted(cum, per_frame * len(frames))) + 1
    keep = np.isin(tracks["track_id"], ids[order[:n_keep]])
    return {c: np.asarray(v)[keep] for c, v in tracks.items()}


def build_log(entry, seed, duration_s):
    """The log of one run of a suite entry.

    Parameters
    ----------
    entry : vgraph.suite.entries.SuiteEntry
    seed : int
        Draws the pixel noise, the track subset and the outliers (the scene is the entry's).
    duration_s : float
        Log length, s.

    Returns
    -------
    vgraph.datasets.flightlog.FlightLog
        ``path`` None; ``tracks`` sorted by frame, ``truth`` the flight's.
    """
    from vgraph.datasets.contamination import drift_tracks, gross_observations
    from vgraph.datasets.flightlog import FlightLog
    from vgraph.datasets.observe import add_pixel_noise

    seed = int(seed)
    camera, truth, clean, _ = _scene(entry, duration_s)
    x, y = add_pixel_noise(clean["x_px"], clean["y_px"], entry.noise_px, kind=entry.noise_kind,
                           seed=seed)
    tracks = {**clean, "x_px": x, "y_px": y}
    # Noise may push a pixel off the image: drop it, as a tracker loses such a point.
    inside = camera.in_image(np.column_stack([x, y]))
    tracks = {c: np.asarray(v)[inside] for c, v in tracks.items()}
    if entry.features_per_frame is not None:
        tracks = subsample_tracks(tracks, entry.features_per_frame, seed + 1)
    if entry.drifting_fraction > 0:
        tracks, _ = drift_tracks(tracks, entry.drifting_fraction, entry.drift_speed_px_s,
                                 seed=seed + 2, image_size=(camera.width, camera.height))
    if entry.gross_fraction > 0:
        count = int(round(entry.gross_fraction * len(tracks["x_px"])))
        tracks, _ = gross_observations(tracks, count, entry.gross_offset_px, seed=seed + 3)
    return FlightLog(path=None, camera=camera, tracks=tracks, truth=truth)


#: Bounds kept per process: every estimator of a run shares its log's.
_BOUND_CACHE_SIZE = 4
_bound_cache = {}


def run_bounds(entry, seed, duration_s, log=None):
    """The Cramér-Rao bounds of one run's log, cached per process.

    The features are those of the run's flow (its noise, subset and outliers applied); each
    one's true position and depth come from the scene (:func:`_scene`), so the bounds treat the
    outlier tracks as good ones (a lower bound still). Noise: the entry's pixel noise std
    (:func:`vgraph.bounds.pixel_noise_std`).

    Parameters
    ----------
    entry : vgraph.suite.entries.SuiteEntry
    seed : int
    duration_s : float
    log : vgraph.datasets.flightlog.FlightLog, optional
        The run's log if built already (:func:`build_log`).

    Returns
    -------
    dict
        ``frame``: :func:`vgraph.bounds.log_crlb`; ``graph``:
        :func:`vgraph.bounds.posterior_bound` (the smoother's default settings).
    """
    from vgraph import bounds
    from vgraph.flow import log_flows

    key = (entry.source, entry.definition, int(seed), float(duration_s))
    if key in _bound_cache:
        return _bound_cache[key]
    log = build_log(entry, seed, duration_s) if log is None else log
    table = _scene(entry, duration_s)[3]
    truths = bounds.frame_truths(log_flows(log), table, log.truth)
    sigma_px = bounds.pixel_noise_std(entry.noise_px, entry.noise_kind)
    out = {"frame": bounds.log_crlb(truths, log.camera, sigma_px),
           "graph": bounds.posterior_bound(truths, log.camera, sigma_px)}
    while len(_bound_cache) >= _BOUND_CACHE_SIZE:
        _bound_cache.pop(next(iter(_bound_cache)))
    _bound_cache[key] = out
    return out
