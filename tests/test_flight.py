"""The JSBSim flights of the shipped scenarios, and the scenario files' validation."""
import numpy as np
import pytest
import yaml

from vgraph.datasets.flight import SIMULATED_TRUTH_COLUMNS, simulate_flight
from vgraph.datasets.scenario import ScenarioError, list_scenarios, load_scenario, scenario_from_dict
from vgraph.factors.frames import rotation_ned_from_body


@pytest.fixture(scope="module")
def paper_truth():
    return simulate_flight(load_scenario("paper"))


def test_paper_reaches_inverted_flight_with_fast_roll(paper_truth):
    phi = np.rad2deg(paper_truth["phi_rad"])
    assert np.max(np.abs(phi)) > 170.0
    assert np.rad2deg(np.max(np.abs(paper_truth["p_rad_s"]))) > 60.0
    # Inverted flight pulls positive pitch rate (the paper's Section V).
    inverted = np.abs(phi) > 170.0
    assert np.median(paper_truth["q_rad_s"][inverted]) > np.deg2rad(3.0)
    # Ends wings level with the nose high.
    assert abs(phi[-1]) < 10.0 and np.rad2deg(paper_truth["theta_rad"][-1]) > 5.0


def test_paper_climbs_aggressively(paper_truth):
    t, h = paper_truth["t_s"], -paper_truth["down_m"]
    assert np.max(paper_truth["nz_g"]) > 4.0
    assert np.rad2deg(np.max(paper_truth["theta_rad"])) > 25.0
    assert h[t <= 9.0].max() - h[0] > 300.0
    # Trimmed straight and level at the start.
    first = t < 1.5
    assert np.ptp(h[first]) < 1.0
    assert np.max(np.abs(paper_truth["q_rad_s"][first])) < np.deg2rad(0.5)


def test_truth_columns_and_frame_times(paper_truth):
    assert set(SIMULATED_TRUTH_COLUMNS) <= set(paper_truth)
    t = paper_truth["t_s"]
    np.testing.assert_allclose(np.diff(t), 1.0 / 30.0, rtol=1e-12)
    assert t[0] == 0.0 and abs(t[-1] - 20.0) < 1e-9
    assert all(len(v) == len(t) for v in paper_truth.values())
    np.testing.assert_allclose(paper_truth["airspeed_m_s"][0], 180.0, rtol=1e-3)
    assert abs(paper_truth["north_m"][0]) < 1e-6 and abs(paper_truth["east_m"][0]) < 1e-6
    np.testing.assert_allclose(-paper_truth["down_m"][0], 120.0, atol=0.5)


def test_wind_angles_match_logged_velocities(paper_truth):
    u, v, w = paper_truth["u_m_s"], paper_truth["v_m_s"], paper_truth["w_m_s"]
    speed = np.sqrt(u * u + v * v + w * w)
    np.testing.assert_allclose(paper_truth["airspeed_m_s"], speed, rtol=1e-12)
    np.testing.assert_allclose(paper_truth["alpha_rad"], np.arctan2(w, u), atol=1e-12)
    np.testing.assert_allclose(paper_truth["beta_rad"], np.arcsin(v / speed), atol=1e-12)
    # JSBSim's own aero angles agree (no wind: air- and ground-relative are the same).
    np.testing.assert_allclose(paper_truth["alpha_jsbsim_rad"], paper_truth["alpha_rad"], atol=1e-6)
    np.testing.assert_allclose(paper_truth["beta_jsbsim_rad"], paper_truth["beta_rad"], atol=1e-6)


def test_position_integrates_body_velocity(paper_truth):
    """The NED track integrates R(euler) @ (u, v, w): position, attitude and velocity agree."""
    tr = paper_truth
    R = rotation_ned_from_body(tr["phi_rad"], tr["theta_rad"], tr["psi_rad"])
    v_ned = np.einsum("nij,nj->ni", R, np.column_stack([tr["u_m_s"], tr["v_m_s"], tr["w_m_s"]]))
    pos = np.column_stack([tr["north_m"], tr["east_m"], tr["down_m"]])
    dt = np.diff(tr["t_s"])[:, None]
    step = 0.5 * (v_ned[1:] + v_ned[:-1]) * dt
    # Trapezoid error at 30 Hz through a 5 g pull stays well under a metre per step.
    np.testing.assert_allclose(np.diff(pos, axis=0), step, atol=0.3)


@pytest.mark.parametrize("name", ["cruise", "low-slow"])
def test_other_scenarios_fly(name):
    scenario = load_scenario(name)
    truth = simulate_flight(scenario)
    for key, col in truth.items():
        assert np.all(np.isfinite(col)), key
    h = -truth["down_m"]
    assert h.min() > 20.0
    assert truth["airspeed_m_s"].min() > 0.6 * scenario.airspeed_m_s
    assert np.max(np.abs(np.rad2deg(truth["phi_rad"]))) > 10.0  # it turns
    assert abs(truth["t_s"][-1] - scenario.duration_s) < 1e-9


def test_list_scenarios_ships_three():
    names = dict(list_scenarios())
    assert {"paper", "cruise", "low-slow"} <= set(names)
    assert all(isinstance(s, str) and s for s in names.values())
    sc = load_scenario("paper")
    assert sc.camera.trim_speed_m_s == sc.airspeed_m_s
    assert sc.camera.width == 640 and sc.camera.height == 480 and sc.fps == 30.0
    np.testing.assert_allclose(2 * np.arctan(0.5 * sc.camera.width / sc.camera.fx),
                               np.deg2rad(60.0))


def _paper_dict():
    return yaml.safe_load(open(load_scenario("paper").source))


@pytest.mark.parametrize("edit, key", [
    (lambda d: d["camera"].update(hfov_deg=-5), "camera.hfov_deg"),
    (lambda d: d["camera"].update(R_body_camera=[[1, 0, 0], [0, 1, 0], [0, 0, 2]]),
     "camera.R_body_camera"),
    (lambda d: d["initial"].pop("airspeed_m_s"), "initial.airspeed_m_s"),
    (lambda d: d["maneuver"][2].update(until_s=1.0), r"maneuver\[2\].until_s"),
    (lambda d: d["maneuver"][0].update(q_deg_s=3.0), r"maneuver\[0\]\.\w+: conflicts"),
    (lambda d: d["maneuver"][1].update(throttle=2.0), r"maneuver\[1\].throttle"),
    (lambda d: d.update(aircraft="no-such-plane"), "aircraft"),
    (lambda d: d.update(colour="red"), "colour"),
    (lambda d: d["environment"].update(city={"fill": 1.5}), "environment.city.fill"),
])
def test_validation_names_file_and_key(tmp_path, edit, key):
    data = _paper_dict()
    edit(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ScenarioError, match=rf"bad\.yaml: {key}"):
        load_scenario(path)


def test_unknown_scenario_lists_the_shipped_ones():
    with pytest.raises(ScenarioError, match="unknown scenario 'nope'.*paper"):
        load_scenario("nope")


def test_bad_yaml_is_one_clear_error(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("aircraft: [f16\n")
    with pytest.raises(ScenarioError, match="broken.yaml: not valid YAML"):
        load_scenario(path)
    with pytest.raises(ScenarioError, match="<memory>: maneuver: must be a non-empty list"):
        scenario_from_dict({"aircraft": "f16", "initial": {"altitude_m": 100, "airspeed_m_s": 150},
                            "maneuver": []})


def test_rates_agree_with_attitude_changes(paper_truth):
    """The rotation between frames is the one the mean body rate over the frame gives, so
    imagery rendered from the poses carries the logged rates (no half-step skew)."""
    from scipy.spatial.transform import Rotation
    tr = paper_truth
    R = rotation_ned_from_body(tr["phi_rad"], tr["theta_rad"], tr["psi_rad"])
    dt = np.diff(tr["t_s"])[:, None]
    seen = Rotation.from_matrix(np.einsum("nji,njk->nik", R[:-1], R[1:])).as_rotvec() / dt
    w = np.column_stack([tr["p_rad_s"], tr["q_rad_s"], tr["r_rad_s"]])
    err = np.rad2deg(np.abs(seen - 0.5 * (w[1:] + w[:-1])))
    assert np.sqrt(np.mean(err ** 2)) < 0.1  # deg/s
    assert err.max() < 1.5  # deg/s, at the kinks of the autopilot's commands


def test_unflyable_scenarios_are_one_clear_error():
    import dataclasses
    from vgraph.datasets.flight import FlightError
    fast = dataclasses.replace(load_scenario("low-slow"), airspeed_m_s=300.0)
    with pytest.raises(FlightError, match="low-slow.yaml: JSBSim could not trim c172p"):
        simulate_flight(fast)
    data = _paper_dict()
    data["maneuver"] = [{"until_s": 10.0, "gamma_deg": -60.0, "q_max_deg_s": 60.0}]
    with pytest.raises(FlightError, match="dive: the aircraft hit the ground at t = "):
        simulate_flight(scenario_from_dict(data, source="dive"))
