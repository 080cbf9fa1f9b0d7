"""The wheel is usable alone: built from the sources, installed into a fresh virtual environment
(its dependencies borrowed from this one, after its own packages), run outside any checkout."""

from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

from tests.support import REPO

pytestmark = pytest.mark.timeout(300)
SOURCES = ("pyproject.toml", "README.md", "planner", "service", "collocate", "problems")


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """A fresh venv with the wheel installed; returns its ``bin`` folder."""
    root = tmp_path_factory.mktemp("wheel")
    src = root / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in SOURCES:  # a copy: building writes build/ and *.egg-info next to the sources
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, src / name, symlinks=True, ignore=ignore)
        else:
            shutil.copy2(path, src / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                    str(root / "dist"), str(src)], check=True, capture_output=True, timeout=240)
    (wheel,) = (root / "dist").glob("collocate-*.whl")
    fresh = root / "fresh"
    venv.create(fresh, with_pip=False)
    python = fresh / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", "-q",
                    str(wheel)], check=True, capture_output=True, timeout=120)
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             check=True, capture_output=True, text=True).stdout.strip()
    Path(purelib, "borrowed-dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return fresh / "bin"


def _run(bin_dir: Path, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {"PATH": f"{bin_dir}:/usr/bin:/bin", "NO_COLOR": "1", "COLUMNS": "200", "COLLOCATE_COMPILE": "off"}
    return subprocess.run([str(bin_dir / "collocate"), *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=120)


def test_the_installed_wheel_lists_and_solves_the_shipped_problems_anywhere(installed, tmp_path):
    shipped = sorted(p.name for p in (REPO / "problems").glob("*.toml"))
    proc = _run(installed, "problems", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert f"{len(shipped)} problems in " in proc.stdout and all(name in proc.stdout for name in shipped)
    folder = Path(_run(installed, "problems", "--path", cwd=tmp_path).stdout.strip())
    assert folder.is_relative_to(installed.parent) and str(REPO) not in str(folder)  # the wheel's own copy
    solved = _run(installed, "solve", str(folder / "pendulum_mintime.toml"), "-o", "p.json", cwd=tmp_path)
    assert solved.returncode == 0 and (tmp_path / "p.json").is_file(), solved.stdout + solved.stderr


def test_the_installed_service_serves_the_shipped_problems(installed):
    code = ("from service.config import default_problems_dir; from service.server import _problems_payload; "
            "print(len(_problems_payload(default_problems_dir())))")
    proc = subprocess.run([str(installed / "python"), "-c", code], capture_output=True, text=True, timeout=120,
                          cwd=installed.parent)
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout) == len(list((REPO / "problems").glob("*.toml")))
