"""The Python API: vgraph.estimate / vgraph.evaluate on a synthetic log with known truth."""
import subprocess
import sys

import numpy as np
import pytest

import vgraph
from vgraph.datasets import flightlog
from vgraph.flow import log_flows

VALUES = ("p_rad_s", "q_rad_s", "r_rad_s", "alpha_rad", "beta_rad")


def _truth_at(log, est, col):
    return np.interp(est["t_s"], log.truth["t_s"], log.truth[col])


def test_import_is_cheap_and_names_load_on_use():
    code = ("import sys, vgraph; heavy = [m for m in ('gtsam', 'cv2', 'matplotlib', 'numpy') "
            "if m in sys.modules]; print(heavy, vgraph.__version__, callable(vgraph.estimate))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out[0] == "[]" and out[1] == vgraph.__version__ and out[2] == "True"
    assert {"estimate", "evaluate", "Estimates", "format_evaluation"} <= set(dir(vgraph))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        vgraph.nope


def test_estimate_a_log_directory_against_its_truth(synthetic_log_dir):
    directory, log = synthetic_log_dir(n_frames=20, n_points=80)
    est = vgraph.estimate(str(directory), mode="smoother")
    assert isinstance(est, vgraph.Estimates) and len(est) == 20
    assert est.columns == flightlog.ESTIMATE_FILE_COLUMNS
    assert set(est["status"]) == {"ok"}
    interior = slice(1, -1)     # the end frames' flow is a one-sided difference
    for col in VALUES:
        err = est[col] - _truth_at(log, est, col)
        assert np.max(np.abs(err[interior])) < 1e-3, col   # noise-free: rad/s, rad
        assert np.all(np.isfinite(est["sigma_" + col]))
    with pytest.raises(KeyError, match="no column 'x'"):
        est["x"]


def test_every_kind_of_input_gives_the_same_estimates(synthetic_log_dir):
    directory, log = synthetic_log_dir(n_frames=20, n_points=80)
    ref = vgraph.estimate(directory, mode="frame")
    others = [vgraph.estimate(log, mode="frame"),
              vgraph.estimate(log.tracks, mode="frame", camera=log.camera),
              vgraph.estimate(log.tracks, mode="frame", camera=directory / "camera.yaml"),
              vgraph.estimate(log_flows(log), mode="frame", camera=log.camera)]
    for other in others:
        for col in VALUES:
            np.testing.assert_allclose(other[col], ref[col], rtol=0, atol=1e-12)
    with pytest.raises(TypeError, match="need camera"):
        vgraph.estimate(log.tracks, mode="frame")
    with pytest.raises(TypeError, match="log must be"):
        vgraph.estimate(42)
    with pytest.raises(ValueError, match="per-frame solve"):
        vgraph.estimate(log, method="j2", mode="smoother")


def test_evaluate_and_to_csv_agree_with_the_files(synthetic_log_dir, tmp_path):
    directory, log = synthetic_log_dir(n_frames=20, n_points=80, noise_px=0.5)
    est = vgraph.estimate(log, mode="frame")
    res = vgraph.evaluate(log, est)
    for name, col in (("p", "p_rad_s"), ("beta", "beta_rad")):
        e = est[col] - _truth_at(log, est, col)
        z = e / est["sigma_" + col]
        assert res[name]["n"] == 20
        assert res[name]["rms"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-12)
        assert res[name]["mean"] == pytest.approx(np.mean(e), rel=1e-12)
        assert res[name]["z_rms"] == pytest.approx(np.sqrt(np.mean(z**2)), rel=1e-12)
    # a path to the written file, the log directory, its truth.csv, a dict: the same numbers
    path = tmp_path / "est.csv"
    est.to_csv(path)
    back = vgraph.Estimates.read_csv(path)
    for col in est.columns:         # exact: floats are written shortest-round-trip
        if col == "status":
            assert [str(s) for s in back[col]] == [str(s) for s in est[col]]
        else:
            np.testing.assert_array_equal(back[col], est[col])
    for log_arg, est_arg in ((directory, path), (directory / "truth.csv", est.to_dict()),
                             (log.truth, back)):
        again = vgraph.evaluate(log_arg, est_arg)
        assert again["p"]["rms"] == res["p"]["rms"]
        assert again["alpha"]["p95_abs"] == res["alpha"]["p95_abs"]
    assert "p [deg/s]" in vgraph.format_evaluation(res)


def test_evaluate_is_callable_after_the_module_is_imported():
    # importing vgraph.evaluate binds the submodule under the same name in the package
    code = ("import vgraph.evaluate, vgraph; import numpy as np; "
            "t = {'t_s': np.array([0.0, 1.0]), 'p_rad_s': np.array([0.0, 1.0])}; "
            "e = {'t_s': np.array([0.5]), 'p_rad_s': np.array([0.75])}; "
            "print(vgraph.evaluate(t, e)['p']['rms'])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert float(out) == pytest.approx(0.25)


def _small_estimates():
    return vgraph.Estimates({"t_s": [0.0, 0.1], "p_rad_s": [0.1, 0.2],
                             "status": np.array(["ok", "no_parallax"], dtype=object)})


def test_to_pandas_without_pandas_is_a_clear_import_error(monkeypatch):
    est = _small_estimates()
    assert len(est) == 2 and repr(est) == "<Estimates: 2 frames (1 no_parallax, 1 ok)>"
    monkeypatch.setitem(sys.modules, "pandas", None)     # as if not installed
    with pytest.raises(ImportError, match="needs pandas"):
        est.to_pandas()


def test_to_pandas():
    pandas = pytest.importorskip("pandas")
    est = _small_estimates()
    frame = est.to_pandas()
    assert isinstance(frame, pandas.DataFrame) and list(frame.columns) == list(est.columns)
    assert frame["p_rad_s"].tolist() == [0.1, 0.2]


def test_estimates_reject_ragged_columns():
    with pytest.raises(ValueError, match="different lengths"):
        vgraph.Estimates({"t_s": [0.0, 1.0], "p_rad_s": [0.0]})
    with pytest.raises(ValueError, match="t_s"):
        vgraph.Estimates({"p_rad_s": [0.0]})


def test_distribution_metadata_names_the_license():
    from importlib.metadata import metadata, version

    meta = metadata("vgraph")
    assert version("vgraph") == vgraph.__version__
    assert meta["License-Expression"] == "MIT"
    assert any(c.startswith("Topic :: Scientific/Engineering") for c in meta.get_all("Classifier"))


def test_estimate_takes_a_config(synthetic_log, tmp_path):
    from vgraph.config import EstimateConfig

    log = synthetic_log(n_frames=20, n_points=80, noise_px=0.5)
    path = tmp_path / "c.yaml"
    path.write_text("frame:\n  keep: 0.9\n")
    from_file = vgraph.estimate(log, mode="frame", config=path)
    from_object = vgraph.estimate(log, mode="frame", config=EstimateConfig(frame={"keep": 0.9}))
    default = vgraph.estimate(log, mode="frame")
    np.testing.assert_array_equal(from_file["alpha_rad"], from_object["alpha_rad"])
    assert not np.array_equal(from_file["alpha_rad"], default["alpha_rad"], equal_nan=True)


def test_flow_window_reaches_every_kind_of_input(synthetic_log_dir):
    """``flow_window=7`` gives the same estimates from a directory, a FlightLog and a tracks
    table, and they differ from the 3-point flows' (the CLI's ``--flow-window`` likewise)."""
    from vgraph.cli import main

    directory, log = synthetic_log_dir(n_frames=20, n_points=80)
    ref = vgraph.estimate(directory, mode="frame", flow_window=7)
    for other in (vgraph.estimate(log, mode="frame", flow_window=7),
                  vgraph.estimate(log.tracks, mode="frame", camera=log.camera, flow_window=7)):
        for col in VALUES:
            np.testing.assert_array_equal(other[col], ref[col])
    three = vgraph.estimate(directory, mode="frame")
    assert not np.array_equal(three["p_rad_s"], ref["p_rad_s"])
    assert main(["estimate", str(directory), "--mode", "frame", "--flow-window", "7",
                 "--quiet", "--out", str(directory / "e7.csv")]) == 0
    from vgraph.datasets.flightlog import read_estimates
    np.testing.assert_array_equal(read_estimates(directory / "e7.csv")["p_rad_s"],
                                  ref["p_rad_s"])
    with pytest.raises(ValueError, match="window must be one of"):
        vgraph.estimate(log, mode="frame", flow_window=5)
