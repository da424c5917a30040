"""The command line: it writes what it says, and a user's mistake is one line on stderr, exit 2."""
import numpy as np
import pytest

from datasets import flightlog
from vgraph.cli import main


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_estimate_then_evaluate(synthetic_log_dir, capsys, tmp_path):
    directory, log = synthetic_log_dir(n_frames=20, n_points=80)
    code, out, _ = _run(capsys, "estimate", directory, "--mode", "frame", "--quiet")
    assert code == 0 and "estimates.csv" in out
    est = flightlog.read_estimates(directory / "estimates.csv")
    assert len(est["t_s"]) == len(np.unique(log.tracks["frame"]))
    truth_p = np.interp(est["t_s"], log.truth["t_s"], log.truth["p_rad_s"])
    interior = slice(1, -1)  # end frames have one-sided flow only
    assert np.max(np.abs(est["p_rad_s"][interior] - truth_p[interior])) < 1e-2

    out_file = tmp_path / "smoothed.csv"
    code, out, _ = _run(capsys, "estimate", directory, "--out", out_file, "--quiet")
    assert code == 0 and out_file.exists()
    assert np.all(np.isfinite(flightlog.read_estimates(out_file)["sigma_p_rad_s"]))

    code, out, _ = _run(capsys, "evaluate", directory, out_file)
    assert code == 0
    assert "p [deg/s]" in out and "alpha [deg]" in out


@pytest.mark.parametrize("argv, message", [
    (["estimate", "{missing}"], "missing log directory"),
    (["estimate", "{log}", "--method", "j2"], "per-frame solve"),
    (["evaluate", "{log}", "{missing}"], "no such file"),
    (["simulate", "--scenario", "no-such-scenario", "--out", "{missing}"], "unknown scenario"),
])
def test_user_mistakes_are_one_line_without_traceback(synthetic_log_dir, capsys, tmp_path,
                                                      argv, message):
    directory, _ = synthetic_log_dir(n_frames=8, n_points=40)
    argv = [a.format(log=directory, missing=tmp_path / "missing") for a in argv]
    code, out, err = _run(capsys, *argv)
    assert code == 2
    assert err.startswith("vgraph: error: ") and message in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_malformed_log_names_file_and_line(synthetic_log_dir, capsys):
    directory, _ = synthetic_log_dir(n_frames=8, n_points=40)
    lines = (directory / "tracks.csv").read_text().splitlines()
    lines[3] = lines[3].replace(lines[3].split(",")[3], "abc")
    (directory / "tracks.csv").write_text("\n".join(lines) + "\n")
    code, _, err = _run(capsys, "estimate", directory, "--quiet")
    assert code == 2 and "tracks.csv, line 4" in err and "non-numeric" in err


def test_bad_option_values_are_rejected_by_the_parser(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["estimate", "x", "--lag", "-1"])
    assert exc.value.code == 2
    assert "must be positive" in capsys.readouterr().err


def test_scenarios_lists_the_shipped_ones(capsys):
    code, out, _ = _run(capsys, "scenarios")
    assert code == 0
    names = [line.split()[0] for line in out.splitlines()]
    assert {"paper", "cruise", "low-slow"} <= set(names)
