"""Files: temp files never follow links, outputs never land on inputs, nothing stale survives."""
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from vgraph.datasets import csv_tables, flightlog
from vgraph.datasets.camera_yaml import read_camera, write_camera
from vgraph.datasets.csv_tables import replace_file, write_csv


def _table():
    return {"a": np.arange(3), "b": np.array([0.5, 1.5, 2.5])}


# --------------------------------------------------------------------------------------------
# 1. Temporary files


@pytest.mark.parametrize("temp_name", ["out.csv.tmp{pid}", ".out.csv.planted.tmp"])
def test_symlink_at_a_temp_name_is_not_written_through(tmp_path, temp_name):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    link = tmp_path / temp_name.format(pid=os.getpid())
    link.symlink_to(victim)
    out = tmp_path / "out.csv"
    write_csv(out, ["a", "b"], _table())
    assert victim.read_text() == "precious\n"
    assert link.is_symlink() and os.readlink(link) == str(victim)
    assert out.read_text() == "a,b\n0,0.5\n1,1.5\n2,2.5\n"


def test_write_camera_does_not_follow_a_planted_link(tmp_path, synthetic_log):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    out = tmp_path / "camera.yaml"
    (tmp_path / f"camera.yaml.tmp{os.getpid()}").symlink_to(victim)
    camera = synthetic_log().camera
    write_camera(out, camera)
    assert victim.read_text() == "precious\n"
    assert read_camera(out).fx == camera.fx


def test_written_file_has_normal_permissions_and_no_temp_is_left(tmp_path):
    out = tmp_path / "out.csv"
    write_csv(out, ["a", "b"], _table())
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~umask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_csv_written_in_blocks_is_the_same_file(tmp_path, monkeypatch):
    """Rows are formatted a block at a time; the file does not depend on the block size, and a
    bad value in a late block leaves the old file and no temp file."""
    rng = np.random.default_rng(0)
    table = {"i": np.arange(10), "x": rng.normal(size=10), "s": [f"w{k}" for k in range(10)]}
    whole, blocks = tmp_path / "whole.csv", tmp_path / "blocks.csv"
    write_csv(whole, list(table), table)
    monkeypatch.setattr(csv_tables, "WRITE_BLOCK_ROWS", 3)
    write_csv(blocks, list(table), table)
    assert blocks.read_bytes() == whole.read_bytes()
    lines = whole.read_text().splitlines()
    assert lines[0] == "i,x,s" and len(lines) == 11 and lines[-1].startswith("9,")
    table["s"][8] = "a,b"
    with pytest.raises(csv_tables.LogFormatError, match=r"blocks\.csv: column s"):
        write_csv(blocks, list(table), table)
    assert blocks.read_bytes() == whole.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocks.csv", "whole.csv"]


def test_failed_check_removes_the_temp_file_and_keeps_the_old_file(tmp_path):
    out = tmp_path / "out.txt"
    out.write_text("old\n")

    def reject(tmp):
        raise csv_tables.LogFormatError(f"{tmp}: bad")

    with pytest.raises(csv_tables.LogFormatError, match=r"out\.txt: bad") as info:
        replace_file(out, "new\n", check=reject)
    assert ".tmp" not in str(info.value)
    assert out.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


@pytest.mark.parametrize("case, match", [
    ("missing_dir", "does not exist"), ("directory", "is a directory")])
def test_write_errors_name_the_users_path_not_the_temp_file(tmp_path, case, match):
    out = tmp_path / "nowhere" / "out.csv" if case == "missing_dir" else tmp_path
    with pytest.raises(OSError, match=match) as info:
        write_csv(out, ["a", "b"], _table())
    assert str(out) in str(info.value) and ".tmp" not in str(info.value)
    with pytest.raises(OSError, match=match):
        csv_tables.check_output_file(out)


# --------------------------------------------------------------------------------------------
# 2, 3. estimate --out: never onto the log's inputs, never silently over a foreign file, and
# a bad path is reported before the work


def _run(capsys, *argv):
    from vgraph.cli import main

    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _one_line_error(code, err, *words):
    assert code == 2 and err.startswith("vgraph: error: ")
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    for w in words:
        assert w in err, err


@pytest.fixture
def no_work(monkeypatch):
    """Make estimating fail loudly: a refused output must be refused before it."""
    import vgraph.pipeline

    def boom(*args, **kwargs):
        raise AssertionError("estimated before checking the output")
    monkeypatch.setattr(vgraph.pipeline, "estimate_log", boom)


@pytest.mark.parametrize("target", ["tracks.csv", "./tracks.csv", "camera.yaml", "truth.csv",
                                    "frames.csv", "frames/new.csv", "link", "sub/../truth.csv",
                                    "hardlink"])
def test_estimate_refuses_to_write_onto_the_logs_inputs(synthetic_log_dir, capsys, no_work,
                                                        target):
    directory, _ = synthetic_log_dir(n_frames=8, n_points=40)
    (directory / "frames").mkdir(exist_ok=True)
    (directory / "sub").mkdir(exist_ok=True)
    if not (directory / "link").exists():
        (directory / "link").symlink_to(directory / "tracks.csv")
    if not (directory / "hardlink").exists():
        os.link(directory / "tracks.csv", directory / "hardlink")
    before = {p.name: p.read_bytes() for p in directory.iterdir() if p.is_file()}
    out = f"{directory}/{target}"
    for force in ([], ["--force"]):
        code, _, err = _run(capsys, "estimate", directory, "--out", out, "--quiet", *force)
        _one_line_error(code, err, str(Path(out)), "log's own files")
    assert {p.name: p.read_bytes() for p in directory.iterdir() if p.is_file()} == before


def test_estimate_overwrites_only_estimates_unless_forced(synthetic_log_dir, capsys, tmp_path,
                                                          monkeypatch):
    directory, _ = synthetic_log_dir(n_frames=8, n_points=40)
    notes = tmp_path / "notes.csv"
    notes.write_text("my,own\n1,2\n")
    import vgraph.pipeline
    real = vgraph.pipeline.estimate_log
    calls = []
    monkeypatch.setattr(vgraph.pipeline, "estimate_log",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    code, _, err = _run(capsys, "estimate", directory, "--out", notes, "--mode", "frame",
                        "--quiet")
    _one_line_error(code, err, str(notes), "not an estimates file", "--force")
    assert notes.read_text() == "my,own\n1,2\n" and not calls
    code, _, _ = _run(capsys, "estimate", directory, "--out", notes, "--mode", "frame",
                      "--quiet", "--force")
    assert code == 0 and "p_rad_s" in notes.read_text()
    # An estimates file (this tool's own output) is replaced without --force.
    code, _, _ = _run(capsys, "estimate", directory, "--out", notes, "--mode", "frame", "--quiet")
    assert code == 0 and len(calls) == 2


@pytest.mark.parametrize("case, words", [
    ("missing_dir", ["does not exist"]), ("directory", ["is a directory"]),
    ("read_only", ["not writable"])])
def test_estimate_reports_a_bad_output_path_before_the_work(synthetic_log_dir, capsys, tmp_path,
                                                            no_work, case, words):
    directory, _ = synthetic_log_dir(n_frames=8, n_points=40)
    out = {"missing_dir": tmp_path / "nowhere" / "est.csv", "directory": tmp_path,
           "read_only": tmp_path / "ro" / "est.csv"}[case]
    if case == "read_only":
        out.parent.mkdir()
        out.parent.chmod(0o500)
        if os.access(out.parent, os.W_OK):     # running as root: permissions do not bind
            pytest.skip("directory permissions are not enforced for this user")
    code, _, err = _run(capsys, "estimate", directory, "--out", out, "--quiet")
    _one_line_error(code, err, str(out), *words)
    assert ".tmp" not in err


# --------------------------------------------------------------------------------------------
# 4. simulate / import-euroc into an existing log


def _scenario_file(tmp_path):
    import yaml

    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump({
        "name": "short", "aircraft": "f16",
        "initial": {"altitude_m": 120.0, "airspeed_m_s": 180.0},
        "maneuver": [{"until_s": 0.3, "altitude_m": 120.0}],
        "camera": {"fps": 30.0}, "environment": {"seed": 5}}))
    return path


def _old_log(directory):
    """A previous flight's log: stale frames, tracks, estimates, tracker files."""
    (directory / "frames").mkdir(parents=True)
    (directory / "frames" / "000000.png").write_bytes(b"old image")
    (directory / "frames" / "000999.png").write_bytes(b"old image")
    for name in ("tracks.csv", "estimates.csv", "tracks_exact.csv", "tracks_tracker.txt",
                 "frames.csv"):
        (directory / name).write_text("old\n")


def test_simulate_refuses_an_existing_log_before_flying(tmp_path, capsys):
    out = tmp_path / "log"
    _old_log(out)
    # An unknown scenario would fail later: the directory is checked first.
    code, _, err = _run(capsys, "simulate", "--scenario", "no-such-scenario", "--out", out,
                        "--quiet")
    _one_line_error(code, err, str(out), "not empty", "--force")
    assert (out / "tracks.csv").read_text() == "old\n"


def test_simulate_force_removes_the_old_logs_files(tmp_path, capsys):
    out = tmp_path / "log"
    _old_log(out)
    code, _, err = _run(capsys, "simulate", "--scenario", _scenario_file(tmp_path), "--out", out,
                        "--quiet", "--force")
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["camera.yaml", "tracks.csv", "truth.csv"]
    log = flightlog.read_log(out)
    assert len(log.tracks["frame"]) > 0


def test_log_directory_with_foreign_files_is_refused_even_with_force(tmp_path, capsys):
    out = tmp_path / "log"
    _old_log(out)
    (out / "thesis.tex").write_text("mine\n")
    (out / "frames" / "holiday.jpg").write_bytes(b"mine")
    for force in ([], ["--force"]):
        code, _, err = _run(capsys, "simulate", "--scenario", _scenario_file(tmp_path),
                            "--out", out, "--quiet", *force)
        _one_line_error(code, err, str(out), "not a log's", "thesis.tex", "frames/holiday.jpg")
    assert (out / "thesis.tex").read_text() == "mine\n"
    assert (out / "frames" / "000999.png").exists() and (out / "tracks.csv").exists()


def test_simulate_into_a_file_or_unwritable_place_is_refused(tmp_path, capsys):
    target = tmp_path / "a_file"
    target.write_text("x\n")
    code, _, err = _run(capsys, "simulate", "--out", target, "--quiet")
    _one_line_error(code, err, str(target), "not a directory")
    assert target.read_text() == "x\n"


def test_import_euroc_refuses_then_replaces_an_old_log(tmp_path, capsys):
    from test_euroc import _recording

    _recording(tmp_path / "rec", n_frames=4)
    out = tmp_path / "log"
    _old_log(out)
    code, _, err = _run(capsys, "import-euroc", tmp_path / "rec", "--out", out, "--quiet")
    _one_line_error(code, err, str(out), "not empty", "--force")
    assert (out / "tracks.csv").read_text() == "old\n"
    code, _, err = _run(capsys, "import-euroc", tmp_path / "rec", "--out", out, "--quiet",
                        "--force")
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["camera.yaml", "frames", "frames.csv",
                                                     "truth.csv"]
    assert sorted(p.name for p in (out / "frames").iterdir()) == [
        f"{k:06d}.png" for k in range(len(flightlog.read_frames(out / "frames.csv")["file"]))]


# --------------------------------------------------------------------------------------------
# 6. EuRoC frame files stay inside cam0/data


@pytest.mark.parametrize("name", ["/etc/passwd", "../../../secret.png", "../data.csv",
                                  "link.png"])
def test_import_euroc_refuses_image_names_outside_the_data_folder(tmp_path, capsys, name):
    from test_euroc import _recording

    stamps = _recording(tmp_path / "rec", n_frames=4)
    (tmp_path / "secret.png").write_bytes(b"secret")
    data = tmp_path / "rec" / "mav0" / "cam0" / "data"
    (data / "link.png").symlink_to(tmp_path / "secret.png")
    csv_path = data.parent / "data.csv"
    lines = csv_path.read_text().splitlines()
    lines[2] = f"{stamps[1]},{name}"
    csv_path.write_text("\n".join(lines) + "\n")
    out = tmp_path / "log"
    code, _, err = _run(capsys, "import-euroc", tmp_path / "rec", "--out", out, "--quiet")
    _one_line_error(code, err, f"{csv_path}: line 3", "outside")
    assert not out.exists() or not (out / "frames").exists()
