"""Files: temp files never follow links, outputs never land on inputs, nothing stale survives."""
import os
import stat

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
