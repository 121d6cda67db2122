"""``pip install .`` (not editable) gives a package that works away from the checkout: the wheel is
built offline with the venv's own setuptools, installed into a fresh virtual environment, and
``ppc simulate`` runs a robot scene found through ``importlib.resources`` from another directory.

The fresh environment reuses the dependencies already installed in the project's venv (nothing is
downloaded): a ``.pth`` file adds that venv's site-packages and runs its ``.pth`` hooks (Pinocchio's
``cmeel`` paths) except the editable install's, which would map the packages back to the checkout.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SOURCES = ["pyproject.toml", "README.md", "motion", "perception", "pipeline", "data"]
SCENE = ("scenes", "paper_a_robot.json")


def _copy_sources(dst: Path) -> Path:
    """The files a build needs, without caches (a build in the shared checkout would leave build/)."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc", "*.egg-info")
    dst.mkdir(parents=True)
    for name in SOURCES:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, dst / name, ignore=ignore)
        else:
            shutil.copy2(src, dst / name)
    return dst


def _deps_module(site_packages: str) -> str:
    """A module that adds the venv's site-packages and runs its .pth hooks, not the editable finder's
    (imported by a one-line .pth at start-up)."""
    return (
        "import os, site, sys\n"
        f"DEPS = {site_packages!r}\n"
        "sys.path.append(DEPS)\n"
        "for name in sorted(os.listdir(DEPS)):\n"
        "    if name.endswith('.pth') and not name.startswith('__editable__'):\n"
        "        site.addpackage(DEPS, name, set())\n"
    )


@pytest.mark.skipif(sys.prefix == sys.base_prefix, reason="needs the project's virtual environment")
def test_wheel_installs_and_runs_a_robot_scene_away_from_the_checkout(tmp_path: Path) -> None:
    src = _copy_sources(tmp_path / "src")
    wheels = tmp_path / "wheels"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
         "-w", str(wheels), str(src)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert build.returncode == 0, build.stderr[-3000:]
    (wheel,) = wheels.glob("ppc_pipeline-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for needed in ("ppc_data/robots/lwr4plus.urdf", "ppc_data/scenes/paper_a_robot.json",
                   "ppc_data/scenes/suite/", "ppc_data/datasets/uois-tabletop/camera.json"):  # fmt: skip
        assert any(n.startswith(needed) for n in names), needed

    env = tmp_path / "env"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env)], check=True, timeout=120)
    python = env / "bin" / "python"
    install = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", "-q", str(wheel)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert install.returncode == 0, install.stderr[-3000:]
    env_site = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    (Path(env_site) / "zz_project_deps.py").write_text(_deps_module(sysconfig.get_paths()["purelib"]))
    (Path(env_site) / "zz_project_deps.pth").write_text("import zz_project_deps\n")

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    clean_env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    where = subprocess.run(
        [python, "-c",
         "import json, motion, pipeline, ppc_data; from ppc_data import data_path; "
         "from motion.robot.model import load_robot; r = load_robot('lwr4plus'); "
         "print(json.dumps({'motion': motion.__file__, 'data': str(data_path()), 'joints': len(r.joint_names), "
         f"'scene': str(data_path(*{SCENE!r})), "
         "'dataset': data_path('datasets', 'uois-tabletop', 'camera.json').is_file()}))"],
        capture_output=True, text=True, cwd=elsewhere, env=clean_env, timeout=120,
    )  # fmt: skip
    assert where.returncode == 0, where.stderr[-3000:]
    found = json.loads(where.stdout)
    for key in ("motion", "data", "scene"):
        assert Path(found[key]).is_relative_to(env), (key, found[key])  # not the checkout
        assert not Path(found[key]).is_relative_to(REPO)
    assert found["joints"] == 7 and found["dataset"] is True

    sim = subprocess.run(
        [env / "bin" / "ppc", "simulate", found["scene"], "--json"],
        capture_output=True, text=True, cwd=elsewhere, env=clean_env, timeout=300,
    )  # fmt: skip
    assert sim.returncode == 0, sim.stderr[-3000:]
    s = json.loads(sim.stdout)
    assert s["reached"] is True and s["penetrated"] is False and s["robot"]
