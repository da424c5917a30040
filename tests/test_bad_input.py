"""Well-formed but wrong input files: each gives one clear line naming the file, never a wrong
result or a traceback (the issue "safe with files")."""
import os

import numpy as np
import pytest
import yaml

from vgraph.cli import main
from vgraph.datasets import csv_tables
from vgraph.datasets import flightlog as fl
from vgraph.datasets.camera import CameraModel
from vgraph.datasets.camera_yaml import camera_to_dict, load_yaml
from vgraph.datasets.euroc import read_sensor_yaml
from vgraph.datasets.scenario import ScenarioError, load_scenario
from vgraph.flow import flows_from_tracks

TRACKS_HEADER = "frame,t_s,track_id,x_px,y_px\n"
EST_HEADER = ("t_s,p_rad_s,q_rad_s,r_rad_s,alpha_rad,beta_rad,sigma_p_rad_s,n_features,"
              "status\n")


def _write(path, text):
    path.write_text(text)
    return path


def _camera_dict():
    cam = CameraModel(width=640, height=480, fx=500.0, fy=500.0, cx=320.0, cy=240.0,
                      R_body_camera=np.eye(3))
    return camera_to_dict(cam)


def _one_line(err):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vgraph: error: "), err
    return lines[0]


# --- 1. BOM --------------------------------------------------------------------------------

def test_csv_with_a_bom_is_read(tmp_path):
    path = tmp_path / "tracks.csv"
    path.write_bytes(b"\xef\xbb\xbf" + (TRACKS_HEADER + "0,0.0,1,10.0,20.0\n").encode())
    tracks = fl.read_tracks(path)
    assert tracks["frame"].tolist() == [0] and tracks["x_px"].tolist() == [10.0]


def test_camera_yaml_with_a_bom_is_read(tmp_path):
    path = tmp_path / "camera.yaml"
    path.write_bytes(b"\xef\xbb\xbf" + yaml.safe_dump(_camera_dict()).encode())
    assert fl.read_camera(path).width == 640


# --- 2. 5e2 is a number ----------------------------------------------------------------------

@pytest.mark.parametrize("text, value", [("5e2", 500.0), ("1.0e3", 1000.0), ("-2E-3", -0.002),
                                         ("1e+2", 100.0), (".5e1", 5.0)])
def test_yaml_exponent_without_dot_is_a_float(tmp_path, text, value):
    assert load_yaml("f.yaml", f"a: {text}\n") == {"a": value}
    d = _camera_dict()
    d["cx"] = "CX"
    path = _write(tmp_path / "camera.yaml", yaml.safe_dump(d).replace("CX", text))
    assert fl.read_camera(path).cx == value


def test_yaml_words_stay_words():
    assert load_yaml("f.yaml", "a: e5\nb: 1e\nc: trim\n") == {"a": "e5", "b": "1e", "c": "trim"}


def test_scenario_accepts_exponents(tmp_path):
    text = open(load_scenario("paper").source).read()
    path = _write(tmp_path / "s.yaml", text.replace("airspeed_m_s: 180.0", "airspeed_m_s: 1.8e2")
                  + "  clutter: {count: 4e2}\n")
    sc = load_scenario(path)
    assert sc.airspeed_m_s == 180.0 and sc.environment.clutter.count == 400


# --- 3. duplicate keys -----------------------------------------------------------------------

def test_duplicate_camera_key_is_refused_naming_line(tmp_path):
    text = yaml.safe_dump(_camera_dict(), sort_keys=False) + "fx: 600.0\n"
    path = _write(tmp_path / "camera.yaml", text)
    n = len(text.splitlines())
    with pytest.raises(fl.LogFormatError,
                       match=rf"camera\.yaml, line {n}: .*duplicate key 'fx' \(first on line 3\)"):
        fl.read_camera(path)


def test_duplicate_scenario_key_is_refused(tmp_path):
    text = open(load_scenario("paper").source).read() + "aircraft: c172\n"
    path = _write(tmp_path / "s.yaml", text)
    with pytest.raises(ScenarioError, match=r"s\.yaml: not valid YAML: line \d+: duplicate key "
                                            r"'aircraft'"):
        load_scenario(path)


def test_duplicate_key_in_flow_mapping_is_refused():
    with pytest.raises(ValueError, match="line 1: .*duplicate key 'a'"):
        load_yaml("f.yaml", "x: {a: 1, a: 2}\n")


# --- 4. absurd values ------------------------------------------------------------------------

@pytest.mark.parametrize("row, column", [
    ("0,1.0e+308,1,10.0,20.0", "t_s"), ("0,0.0,1,1e300,20.0", "x_px"),
    ("0,0.0,1,10.0,-1e12", "y_px")])
def test_absurd_track_values_are_refused(tmp_path, row, column):
    path = _write(tmp_path / "tracks.csv", TRACKS_HEADER + row + "\n")
    with pytest.raises(fl.LogFormatError, match=rf"tracks\.csv, line 2: {column} .* outside the "
                                                r"plausible range"):
        fl.read_tracks(path)


def test_absurd_sigma_and_rate_are_refused(tmp_path):
    path = _write(tmp_path / "estimates.csv",
                  EST_HEADER + "0.0,0.1,0.2,0.3,0.04,0.05,0.01,10,ok\n"
                               "0.1,0.1,0.2,0.3,0.04,0.05,1.0e+308,10,ok\n")
    with pytest.raises(fl.LogFormatError, match=r"estimates\.csv, line 3: sigma_p_rad_s .*range"):
        fl.read_estimates(path)
    path = _write(tmp_path / "e2.csv", EST_HEADER + "0.0,1e6,0.2,0.3,0.04,0.05,,10,ok\n")
    with pytest.raises(fl.LogFormatError, match=r"e2\.csv, line 2: p_rad_s 1000000.0 outside"):
        fl.read_estimates(path)


def test_failed_frames_may_hold_anything_finite(tmp_path):
    path = _write(tmp_path / "estimates.csv",
                  EST_HEADER + "0.0,1e300,0.2,0.3,0.04,0.05,inf,0,too_few_features\n")
    est = fl.read_estimates(path)
    assert est["p_rad_s"][0] == 1e300 and est["sigma_p_rad_s"][0] == np.inf


# --- 5, 6. exact integers --------------------------------------------------------------------

def test_large_track_ids_are_exact(tmp_path):
    a, b = 2 ** 53, 2 ** 53 + 1  # the same float
    path = _write(tmp_path / "tracks.csv", TRACKS_HEADER + f"0,0.0,{a},1.0,2.0\n"
                                                          f"0,0.0,{b},1.0,2.0\n")
    assert fl.read_tracks(path)["track_id"].tolist() == [a, b]


def test_track_id_of_2_63_is_refused(tmp_path):
    path = _write(tmp_path / "tracks.csv", TRACKS_HEADER + f"0,0.0,{2 ** 63},1.0,2.0\n")
    with pytest.raises(fl.LogFormatError, match=rf"line 2: track_id {2 ** 63} outside \[0, "):
        fl.read_tracks(path)


def test_huge_frame_is_refused_not_a_false_two_times(tmp_path):
    f = 10 ** 17
    path = _write(tmp_path / "tracks.csv", TRACKS_HEADER + f"{f},0.0,1,1.0,2.0\n"
                                                          f"{f + 1},0.033,1,1.0,2.0\n")
    with pytest.raises(fl.LogFormatError, match=rf"line 2: frame {f} outside \[0, {fl.MAX_FRAME}\]"):
        fl.read_tracks(path)


def test_integers_written_as_floats_still_read(tmp_path):
    path = _write(tmp_path / "tracks.csv", TRACKS_HEADER + "0.0,0.0,7.0,1.0,2.0\n")
    assert fl.read_tracks(path)["track_id"].tolist() == [7]


def test_huge_float_written_id_is_refused(tmp_path):
    path = _write(tmp_path / "tracks.csv", TRACKS_HEADER + "0,0.0,1e17,1.0,2.0\n")
    with pytest.raises(fl.LogFormatError, match=r"line 2: track_id 1e17 is not exact"):
        fl.read_tracks(path)


# --- 7. frame intervals ----------------------------------------------------------------------

def _tracks_text(dt, n=4):
    rows = [f"{k},{k * dt!r},{j},{100.0 + k + j},{200.0 + j}" for k in range(n) for j in range(3)]
    return TRACKS_HEADER + "\n".join(rows) + "\n"


@pytest.mark.parametrize("dt", [1e-6 / 30, 60.0])
def test_implausible_frame_interval_is_refused(tmp_path, dt):
    path = _write(tmp_path / "tracks.csv", _tracks_text(dt))
    with pytest.raises(fl.LogFormatError, match=r"tracks\.csv, line 5: frame 1 .* s per frame "
                                                r"after frame 0.*give t_s in seconds"):
        fl.read_tracks(path)


def test_flows_from_tracks_refuses_implausible_intervals():
    tracks = {"frame": np.repeat(np.arange(4), 3), "t_s": np.repeat(np.arange(4) * 1e-7, 3),
              "track_id": np.tile(np.arange(3), 4), "x_px": np.ones(12), "y_px": np.ones(12)}
    cam = CameraModel(width=640, height=480, fx=500.0, fy=500.0, cx=320.0, cy=240.0,
                      R_body_camera=np.eye(3))
    with pytest.raises(ValueError, match=r"tracks: frame 1 .*frame intervals must lie in"):
        flows_from_tracks(tracks, cam)


def test_plausible_interval_with_skipped_frames_is_read(tmp_path):
    path = _write(tmp_path / "tracks.csv", TRACKS_HEADER + "0,0.0,1,1.0,2.0\n"
                                                          "100,3.3,1,1.0,2.0\n")
    assert fl.read_tracks(path)["frame"].tolist() == [0, 100]


# --- 8. EuRoC sensor.yaml --------------------------------------------------------------------

def test_non_utf8_sensor_yaml_names_the_file(tmp_path):
    path = tmp_path / "sensor.yaml"
    path.write_bytes(b"%YAML:1.0\nrate_hz: 20\ncomment: caf\xe9\n")
    with pytest.raises(fl.LogFormatError, match=r"sensor\.yaml: not UTF-8 text"):
        read_sensor_yaml(path)


def test_sensor_yaml_errors_keep_the_file_line(tmp_path):
    path = _write(tmp_path / "sensor.yaml", "%YAML:1.0\n---\nrate_hz: 20\nrate_hz: 30\n")
    with pytest.raises(fl.LogFormatError, match=r"sensor\.yaml: not valid YAML: line 4: "
                                                r"duplicate key 'rate_hz'"):
        read_sensor_yaml(path)


# --- 9. one-line scenario errors -------------------------------------------------------------

def test_scenario_syntax_error_is_one_line(tmp_path):
    path = _write(tmp_path / "broken.yaml", "aircraft: [f16\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert "\n" not in str(info.value) and "broken.yaml: not valid YAML: line" in str(info.value)


def test_cli_scenario_error_is_one_line(tmp_path, capsys):
    path = _write(tmp_path / "broken.yaml", "aircraft: [f16\n")
    code = main(["simulate", "--scenario", str(path), "--out", str(tmp_path / "log"), "--quiet"])
    assert code == 2
    assert "broken.yaml: not valid YAML" in _one_line(capsys.readouterr().err)


# --- 10. bounds ------------------------------------------------------------------------------

@pytest.mark.parametrize("old, new, key", [
    ("", "  clutter: {count: 1e8}\n", "environment.clutter.count: must be at most"),
    ("", "  city: {ahead_m: 1e9}\n", r"environment\.city\.ahead_m: must be in"),
    ("", "  city: {lot_m: 0.001}\n", r"environment\.city\.lot_m: must be in"),
    ("until_s: 20.0", "until_s: 1e9", r"maneuver\[\d\]\.until_s: must be in"),
    ("", "  ground: {density_per_km2: 1e4, margin_m: 5e4}\n", "environment.ground.density_per_km2: about"),
])
def test_scenario_sizes_are_bounded(tmp_path, old, new, key):
    text = open(load_scenario("paper").source).read()
    assert text.endswith("environment:\n  seed: 0\n") and old in text
    text = text.replace(old, new) if old else text + new
    path = _write(tmp_path / "s.yaml", text)
    with pytest.raises(ScenarioError, match=rf"s\.yaml: {key}"):
        load_scenario(path)


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="needs /dev/zero")
def test_tracks_pointing_at_dev_zero_is_refused(tmp_path, capsys):
    log = tmp_path / "log"
    log.mkdir()
    _write(log / "camera.yaml", yaml.safe_dump(_camera_dict()))
    os.symlink("/dev/zero", log / "tracks.csv")
    with pytest.raises(fl.LogFormatError, match=r"tracks\.csv: not a regular file"):
        fl.read_tracks(log / "tracks.csv")
    code = main(["estimate", str(log), "--quiet"])
    assert code == 2 and "tracks.csv: not a regular file" in _one_line(capsys.readouterr().err)


def test_oversized_file_is_refused(tmp_path, monkeypatch):
    path = _write(tmp_path / "tracks.csv", TRACKS_HEADER + "0,0.0,1,1.0,2.0\n" * 10)
    monkeypatch.setattr(csv_tables, "MAX_FILE_BYTES", 100)
    with pytest.raises(fl.LogFormatError, match=r"tracks\.csv: file of \d+ bytes exceeds the "
                                                r"limit of 100 bytes"):
        fl.read_tracks(path)
