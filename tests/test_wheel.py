"""The wheel works where a user installs it: built, installed into a fresh venv, run from an unrelated folder.

The shipped robots, tools and programs must come with the package (wtp/shipped/), not from the
source checkout. The new venv gets its dependencies from the current environment's
site-packages (a .pth line after its own site-packages, so nothing is downloaded), and wtp
itself only from the wheel: the test checks that the wtp it runs is the installed one.
"""

import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "wtp", "robots", "tools", "programs")


def _run(command, **kwargs) -> subprocess.CompletedProcess:
    result = subprocess.run(command, capture_output=True, text=True, timeout=600, **kwargs)
    assert result.returncode == 0, f"{command} failed ({result.returncode}):\n{result.stdout}\n{result.stderr}"
    return result


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(python, wtp script) of a fresh venv with the wheel built from this checkout installed."""
    root = tmp_path_factory.mktemp("wheel")
    source = root / "source"  # a clean copy: the build leaves nothing in the checkout
    source.mkdir()
    for name in SOURCES:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, source / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(REPO / name, source / name)
    wheels = root / "wheels"
    # as `pip install .` builds it: pyproject's build requirements in an isolated environment (from pip's cache
    # once the editable install has fetched them)
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(source)])
    (wheel,) = wheels.glob("wtp-*.whl")
    env_dir = root / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    python = env_dir / "bin" / "python"
    site = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
    # the dependencies from here (after the venv's own site-packages), with the .pth files that set some of them
    # up (pinocchio's), but not the editable wtp's
    here = Path(sysconfig.get_paths()["purelib"])
    (site / "aa_dependencies.pth").write_text(f"{here}\n")
    for pth in here.glob("*.pth"):
        if not pth.name.startswith("__editable__") and not (site / pth.name).exists():
            shutil.copy2(pth, site / pth.name)
    _run([str(python), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)])
    return python, env_dir / "bin" / "wtp", wheel


def test_the_wheel_holds_the_shipped_data(installed):
    _, _, wheel = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    for shipped in ("wtp/shipped/robots/lwr4plus/scene.xml", "wtp/shipped/tools/hollow_cylinder.toml",
                    "wtp/shipped/programs/hold_still.toml", "wtp/shipped/programs/pick_and_place.toml",
                    "wtp/shipped/programs/studies/zoo_compensation.toml", "wtp/shipped/tools/zoo/spindle.toml",
                    "wtp/sweep/study.py"):
        assert shipped in names, f"{shipped} is not in {wheel.name}"


@pytest.mark.slow
def test_installed_wtp_teaches_a_shipped_program_from_another_folder(installed, tmp_path):
    python, wtp, _ = installed
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {key: value for key, value in os.environ.items() if key not in ("PYTHONPATH", "PYTHONHOME")}
    where = _run([str(python), "-c", "import wtp, wtp.paths; print(wtp.__file__); print(wtp.paths.ROOT)"],
                 cwd=elsewhere, env=env).stdout.split()
    assert Path(where[0]).is_relative_to(python.parent.parent), f"runs the checkout's wtp, not the wheel's: {where}"
    assert Path(where[1]).name == "shipped"
    result = _run([str(wtp), "teach", "hold_still", "--out", "X"], cwd=elsewhere, env=env)
    out = elsewhere / "X"
    for name in ("teach.mcap", "program.json", "teach.json"):
        assert (out / name).is_file(), f"{name} missing after `wtp teach hold_still --out X`:\n{result.stdout}"
    assert not list(out.glob("*.part"))
    assert sorted(p.name for p in elsewhere.iterdir()) == ["X"], "wrote outside the folder it was given"
