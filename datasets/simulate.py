"""A whole simulated flight log from a scenario: fly, build the city, film it, add noise."""
from vgraph.datasets.city import build_city
from vgraph.datasets.flight import simulate_flight
from vgraph.datasets.observe import (add_pixel_noise, assign_track_ids, check_pixel_noise,
                                     observe_flight)
from vgraph.datasets.scenario import Scenario, load_scenario


def simulate(scenario, noise_px=0.0, noise="uniform", seed=0, out_dir=None, progress=False,
             render=False, force=False):
    """Simulate a scenario's flight and the feature tracks its camera records.

    Parameters
    ----------
    scenario : Scenario, str or path
        A loaded scenario, a shipped scenario's name or a YAML file.
    noise_px : float
        Pixel noise: half-width for ``uniform`` (the paper's 0.5 px), standard deviation for
        ``gaussian``; independent per axis and observation.
    noise : {"uniform", "gaussian"}
    seed : int
        Seed of the pixel noise (the city's seed is the scenario's ``environment.seed``).
    out_dir : path, optional
        If given, the log is written there (``camera.yaml``, ``tracks.csv``, ``truth.csv``).
    progress : bool
        Progress bars on stderr.
    render : bool
        Also render the camera images into ``out_dir/frames`` (needs ``out_dir``).
    force : bool
        Replace an existing log in ``out_dir``: its files and ``frames/`` are removed once the
        flight is simulated. Without it a non-empty ``out_dir`` is refused before any work; a
        directory holding files that are not a log's is always refused.

    Returns
    -------
    vgraph.datasets.flightlog.FlightLog
        ``camera`` with ``trim_speed_m_s`` = the initial airspeed; ``tracks`` (``frame, t_s,
        track_id, x_px, y_px``); ``truth`` (see :func:`vgraph.datasets.flight.simulate_flight`).

    Raises
    ------
    ValueError
        Bad noise settings, or ``render`` without ``out_dir``; ScenarioError for a bad scenario;
        an ``out_dir`` holding files that are not a log's.
    OSError
        ``out_dir`` not empty (without ``force``) or not writable.
    """
    from vgraph.datasets.flightlog import check_log_directory, clear_log_directory, write_log

    check_pixel_noise(noise_px, noise, python_number=True)    # before flying
    if render and out_dir is None:
        raise ValueError("render=True needs out_dir to write the frames into")
    if out_dir is not None:
        check_log_directory(out_dir, force=force)       # before flying
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    truth, city, obs = simulate_scene(scenario, progress=progress)
    log = log_from_scene(scenario, truth, obs, noise_px, noise, seed)
    if out_dir is not None:
        log.path = str(out_dir)
        # The old log's tracks, estimates and frames/ would otherwise pass for this flight's.
        clear_log_directory(out_dir)
        write_log(out_dir, scenario.camera, log.tracks, truth)
        if render:
            from vgraph.datasets.render import render_frames
            render_frames(scenario.camera, city, truth, out_dir, progress=progress)
    return log


def log_from_scene(scenario, truth, obs, noise_px=0.0, noise="uniform", seed=0):
    """The log a scene's observations make once pixel noise is added (nothing written).

    Parameters as :func:`simulate`; ``truth`` and ``obs`` from :func:`simulate_scene`.

    Returns
    -------
    vgraph.datasets.flightlog.FlightLog
        With ``path`` None.
    """
    from vgraph.datasets.flightlog import FlightLog

    x, y = add_pixel_noise(obs["x_px"], obs["y_px"], noise_px, kind=noise, seed=seed)
    tracks = {"frame": obs["frame"], "t_s": obs["t_s"],
              "track_id": assign_track_ids(obs["frame"], obs["point"]), "x_px": x, "y_px": y}
    return FlightLog(path=None, camera=scenario.camera, tracks=tracks, truth=truth)


def simulate_logs(scenario, noise_levels_px=(0.0, 0.5), noise="uniform", seed=0,
                  progress=False):
    """One flight of a scenario observed at several pixel-noise levels (nothing written).

    Parameters
    ----------
    scenario : Scenario, str or path
    noise_levels_px : sequence of float
        Noise of each log, px (see :func:`simulate`).
    noise : {"uniform", "gaussian"}
    seed : int
        Seed of the pixel noise, the same for every level.
    progress : bool

    Returns
    -------
    city : vgraph.datasets.city.City
    logs : list of vgraph.datasets.flightlog.FlightLog
        One log per noise level, in order, sharing the flight's truth.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    truth, city, obs = simulate_scene(scenario, progress=progress)
    return city, [log_from_scene(scenario, truth, obs, n, noise, seed) for n in noise_levels_px]


def simulate_scene(scenario, progress=False):
    """Fly the scenario, build its city and observe it (noise-free).

    Returns
    -------
    truth : table
        See :func:`vgraph.datasets.flight.simulate_flight`.
    city : vgraph.datasets.city.City
    obs : table
        See :func:`vgraph.datasets.observe.observe_flight` (``point`` indexes ``city.points``).
    """
    truth = simulate_flight(scenario)
    city = build_city(scenario, truth)
    obs = observe_flight(city, truth, scenario.camera, progress=progress)
    return truth, city, obs
