"""A whole simulated log: fly, build the city, observe, add noise, write and read back."""
import numpy as np
import pytest

from vgraph.datasets.flightlog import read_log
from vgraph.datasets.scenario import load_scenario, scenario_from_dict
from vgraph.datasets.simulate import simulate


def _short_scenario():
    """Three seconds of the paper's F-16: level, then a pull and a roll."""
    return scenario_from_dict({
        "name": "short", "aircraft": "f16",
        "initial": {"altitude_m": 120.0, "airspeed_m_s": 180.0},
        "maneuver": [{"until_s": 1.0, "altitude_m": 120.0},
                     {"until_s": 2.0, "q_deg_s": 10.0},
                     {"until_s": 3.0, "q_deg_s": 0.0, "phi_deg": -60.0, "p_max_deg_s": 90.0}],
        "camera": {"fps": 30.0},
        "environment": {"seed": 5},
    }, source="short")


@pytest.fixture(scope="module")
def clean():
    return simulate(_short_scenario())


def test_log_contents(clean):
    tr, truth = clean.tracks, clean.truth
    assert clean.path is None
    assert clean.camera.trim_speed_m_s == 180.0
    assert set(tr) >= {"frame", "t_s", "track_id", "x_px", "y_px"}
    assert np.all(np.diff(tr["frame"]) >= 0)
    n = np.bincount(tr["frame"])
    assert len(n) == len(truth["t_s"]) == 91 and n.min() >= 20
    np.testing.assert_allclose(tr["t_s"], truth["t_s"][tr["frame"]])
    assert np.all(clean.camera.in_image(np.column_stack([tr["x_px"], tr["y_px"]])))
    for col in ("t_s", "p_rad_s", "q_rad_s", "r_rad_s", "alpha_rad", "beta_rad", "u_m_s",
                "v_m_s", "w_m_s", "airspeed_m_s", "phi_rad", "theta_rad", "psi_rad",
                "north_m", "east_m", "down_m"):
        assert col in truth and np.all(np.isfinite(truth[col])), col


def test_noise_is_seeded_and_bounded(clean):
    noisy = simulate(_short_scenario(), noise_px=0.5, seed=1)
    np.testing.assert_array_equal(noisy.tracks["track_id"], clean.tracks["track_id"])
    dx = noisy.tracks["x_px"] - clean.tracks["x_px"]
    dy = noisy.tracks["y_px"] - clean.tracks["y_px"]
    assert np.max(np.abs(dx)) <= 0.5 and np.max(np.abs(dy)) <= 0.5 and np.std(dx) > 0.2
    again = simulate(_short_scenario(), noise_px=0.5, seed=1)
    np.testing.assert_array_equal(again.tracks["x_px"], noisy.tracks["x_px"])
    other = simulate(_short_scenario(), noise_px=0.5, seed=2)
    assert not np.array_equal(other.tracks["x_px"], noisy.tracks["x_px"])
    gauss = simulate(_short_scenario(), noise_px=0.5, noise="gaussian", seed=1)
    np.testing.assert_allclose(np.std(gauss.tracks["x_px"] - clean.tracks["x_px"]), 0.5,
                               rtol=0.1)


def test_written_log_reads_back(tmp_path, clean):
    out = tmp_path / "log"
    log = simulate(_short_scenario(), out_dir=out)
    assert log.path == str(out)
    back = read_log(out)
    assert back.camera.trim_speed_m_s == 180.0
    np.testing.assert_allclose(back.camera.R_body_camera, clean.camera.R_body_camera)
    for col in ("frame", "track_id", "x_px", "y_px"):
        np.testing.assert_array_equal(back.tracks[col], clean.tracks[col])
    for col in ("p_rad_s", "alpha_rad", "north_m", "down_m"):
        np.testing.assert_array_equal(back.truth[col], clean.truth[col])


def test_bad_arguments_are_one_clear_error():
    with pytest.raises(ValueError, match="noise_px"):
        simulate(_short_scenario(), noise_px=-0.1)
    with pytest.raises(ValueError, match="noise must be"):
        simulate(_short_scenario(), noise="pink")
    with pytest.raises(ValueError, match="render=True needs out_dir"):
        simulate(_short_scenario(), render=True)
    with pytest.raises(ValueError, match="unknown scenario"):
        simulate("no-such-scenario")


def test_side_looking_camera_sees_the_city(tmp_path):
    """Any R_body_camera: a camera looking out of the right wing still sees the city."""
    import yaml
    data = yaml.safe_load(open(load_scenario("paper").source))
    data["maneuver"] = data["maneuver"][:1]
    data["maneuver"][0]["until_s"] = 1.0
    # Columns: camera x (right) = body -x (tail), y (down) = body z, z (optical) = body y.
    data["camera"]["R_body_camera"] = [[-1, 0, 0], [0, 0, 1], [0, 1, 0]]
    path = tmp_path / "side.yaml"
    path.write_text(yaml.safe_dump(data))
    log = simulate(str(path))
    assert np.bincount(log.tracks["frame"]).min() >= 20


def test_simulation_prints_nothing(capfd):
    """JSBSim's console output is silenced (the CLI's output stays clean)."""
    simulate(_short_scenario())
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_simulate_logs_flies_once_for_every_noise_level():
    from vgraph.datasets.simulate import simulate_logs
    scenario = load_scenario("paper")
    city, (clean, noisy, clean_again) = simulate_logs(scenario, (0.0, 0.5, 0.0), seed=3)
    assert clean.truth is noisy.truth and len(city.boxes) > 0
    np.testing.assert_array_equal(clean.tracks["x_px"], clean_again.tracks["x_px"])
    dx = noisy.tracks["x_px"] - clean.tracks["x_px"]
    assert 0.4 < np.max(np.abs(dx)) <= 0.5
