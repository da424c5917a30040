"""The installed distribution: vgraph.factors and vgraph.datasets, no top-level datasets/factors.

A top-level ``datasets`` package would shadow Hugging Face's ``datasets``; the repository's
top-level folders install inside the ``vgraph`` namespace instead.
"""
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    # built from a copy: pip builds in the source tree (build/, *.egg-info)
    src, out = tmp_path_factory.mktemp("src"), tmp_path_factory.mktemp("wheel")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for name in ("vgraph", "factors", "datasets"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    run = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet",
                          "-w", str(out), str(src)], capture_output=True, text=True)
    if run.returncode != 0:
        pytest.fail(f"building the wheel failed:\n{run.stderr[-2000:]}")
    (path,) = out.glob("vgraph-*.whl")
    return path


def test_wheel_installs_everything_inside_the_vgraph_namespace(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert top == {"vgraph"}
    # every module of the three folders, at its installed place (a package missing from
    # pyproject's list would be left out silently)
    installed = {"vgraph": "vgraph", "factors": "vgraph/factors", "datasets": "vgraph/datasets"}
    for folder, target in installed.items():
        for path in (ROOT / folder).rglob("*.py"):
            assert f"{target}/{path.relative_to(ROOT / folder).as_posix()}" in names
    assert "vgraph/datasets/scenarios/paper.yaml" in names


def test_installed_packages_import_from_outside_the_checkout(tmp_path):
    code = ("import importlib.util, vgraph.datasets.scenario as s, vgraph.factors.frames; "
            "assert importlib.util.find_spec('datasets') is None; "
            "assert importlib.util.find_spec('factors') is None; "
            "print(len(s.list_scenarios()))")
    run = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True)
    assert run.returncode == 0, run.stderr
    assert int(run.stdout) >= 3
