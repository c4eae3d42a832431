"""The installable package: a wheel built from the checkout holds every config file, and installed
without ``-e`` in a fresh venv it trains from a directory outside the checkout.

The wheel is built (``pip wheel --no-deps --no-build-isolation``) from a copy of the files that
make it, so a ``build/`` folder of an earlier build cannot slip stale modules in. The venv gets the
test interpreter's site-packages (torch and the other dependencies) behind its own, so the wheel is
installed with ``--no-deps`` and nothing is downloaded.
"""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: What the wheel is built from (pyproject.toml's metadata, setup.py's package list).
SOURCES = ("pyproject.toml", "setup.py", "README.md", "LICENSE", "uavtrack_rl", "conf")

pytestmark = pytest.mark.package


def _clean_env() -> dict[str, str]:
    """The environment without what would import the checkout instead of the installed copy."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "HYDRA_FULL_ERROR")}
    env["PYTHONNOUSERSITE"] = "1"
    return env


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    pytest.importorskip("setuptools", minversion="70.1")  # bdist_wheel built in ([dev] extra)
    src = tmp_path_factory.mktemp("src")
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(path, src / name)
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                           "--quiet", "-w", str(out), str(src)], capture_output=True, text=True, env=_clean_env())
    assert proc.returncode == 0, proc.stderr[-3000:]
    (built,) = out.glob("uavtrack_rl-*.whl")
    return built


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory) -> Path:
    """A fresh venv with the wheel installed (no ``-e``); returns its python."""
    root = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", "--system-site-packages", str(root)], check=True)
    python = root / "bin" / "python"
    own = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                         capture_output=True, text=True, check=True).stdout.strip()
    # the dependencies: this interpreter's site-packages, after the venv's own (a path line, so an
    # editable install's finder there is not loaded)
    Path(own, "_test_dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    proc = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps",
                           "--quiet", str(wheel)], capture_output=True, text=True, env=_clean_env())
    assert proc.returncode == 0, proc.stderr[-3000:]
    return python


def test_the_wheel_holds_every_config_file_and_the_console_script(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    configs = sorted(p.relative_to(ROOT / "conf").as_posix() for p in (ROOT / "conf").rglob("*.yaml"))
    assert len(configs) >= 40  # config.yaml and the groups (algo, env, preset, recipe, experiment, ...)
    assert [c for c in configs if f"uavtrack_rl/conf/{c}" not in names] == []
    assert [n for n in names if n.startswith("uavtrack_rl/conf/") and not n.endswith(".yaml")] == []
    (entry_points,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
    assert "uavtrack-train = uavtrack_rl.train:main" in zipfile.ZipFile(wheel).read(entry_points).decode()
    # every module of the checkout, and none that the checkout no longer has
    modules = {p.relative_to(ROOT).as_posix() for p in (ROOT / "uavtrack_rl").rglob("*.py")}
    assert modules == {n for n in names if n.endswith(".py")}


def test_the_installed_package_trains_the_smoke_preset_outside_the_checkout(venv, tmp_path):
    where = tmp_path / "elsewhere"
    where.mkdir()
    probe = subprocess.run([str(venv), "-c", "import uavtrack_rl; print(uavtrack_rl.__file__); print(uavtrack_rl.CONF_DIR)"],
                           capture_output=True, text=True, cwd=where, env=_clean_env(), check=True)
    module, conf = (Path(line) for line in probe.stdout.split())
    assert ROOT not in module.parents and venv.parent.parent in module.parents
    assert conf == module.parent / "conf" and (conf / "config.yaml").is_file()
    proc = subprocess.run([str(venv), "-m", "uavtrack_rl.train", "algo=zdrl", "env=s_curve", "preset=smoke",
                           "train.threads=1", "train.progress=false", "hydra.run.dir=run"],
                          capture_output=True, text=True, cwd=where, env=_clean_env(), timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "final eval: mean error" in proc.stdout
    assert (where / "run" / "results.json").is_file() and (where / "run" / "checkpoint.pt").is_file()


def test_the_console_script_reports_a_bad_value_in_one_line(venv, tmp_path):
    script = venv.parent / "uavtrack-train"
    assert script.is_file()
    proc = subprocess.run([str(script), "algo=vdn", "algo.n_quantiles=4"], capture_output=True, text=True,
                          cwd=tmp_path, env=_clean_env(), timeout=300)
    assert proc.returncode != 0
    assert len(proc.stderr.splitlines()) == 1 and "algo.n_quantiles=4" in proc.stderr and "algo=vdn" in proc.stderr
