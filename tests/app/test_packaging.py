"""A plain (not editable) `pip install .` from what the Dockerfile copies, into a fresh virtual
environment, run from another folder: the shipped profiles and sample programs come with it."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import venv
from pathlib import Path

import pytest
from support.run import ROOT

pytestmark = pytest.mark.slow


def dockerfile_sources() -> list[str]:
    """What the Dockerfile copies into its build folder /src (`COPY a b ./` or `COPY a ./a`)."""
    text = (ROOT / "Dockerfile").read_text()
    sources = []
    for line in re.findall(r"^COPY (.+)$", text, re.M):
        *paths, target = line.split()
        if target.startswith("./") or target == ".":
            sources += paths
    return sources


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """bin/ of a fresh venv with ncpost installed from a copy of the Docker build folder; the
    dependencies are this environment's (a .pth line), ncpost itself only the new install."""
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"
    src.mkdir()
    for name in dockerfile_sources():
        source = ROOT / name
        if source.is_dir():
            shutil.copytree(source, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy(source, src / name)
    env_dir = base / "venv"
    venv.create(env_dir)  # no pip of its own: this environment's pip installs into it
    # (ensurepip was most of this fixture's time)
    site = Path(sysconfig.get_path("purelib", vars={"base": str(env_dir),
                                                    "platbase": str(env_dir)}))
    (site / "deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    bin_dir = env_dir / "bin"
    done = subprocess.run([sys.executable, "-m", "pip", "--python", bin_dir / "python",
                           "install", "-q", "--no-deps", "--disable-pip-version-check", str(src)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return bin_dir


def ncpost(bin_dir: Path, *args: object, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([bin_dir / "ncpost", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=180)


def test_the_installed_package_is_not_the_repository(installed: Path, tmp_path: Path) -> None:
    done = subprocess.run([installed / "python", "-c", "import ncpost.profile as p; "
                           "print(p.__file__); print(p.PROFILE_DIR)"],
                          capture_output=True, text=True, cwd=tmp_path, check=True)
    module, profiles = map(Path, done.stdout.split())
    assert installed.parent in module.parents and ROOT not in module.parents
    assert profiles == module.parent / "machine_profiles"


def test_profiles_by_name_and_profile_commands(installed: Path, tmp_path: Path) -> None:
    done = ncpost(installed, "profile", "list", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    names = [line.split()[0] for line in done.stdout.splitlines()[1:]]
    assert names == sorted(p.stem for p in (ROOT / "machine_profiles").glob("*.toml"))
    done = ncpost(installed, "profile", "show", "insert_grinder_sinumerik", cwd=tmp_path)
    assert done.stdout == (ROOT / "machine_profiles" / "insert_grinder_sinumerik.toml").read_text()
    done = ncpost(installed, "profile", "init", "paper_insert_grinder", "shop", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    master = tmp_path / "shop" / "insert_35deg_fanuc.nc"
    assert master.read_bytes() == (ROOT / "sample_programs" / master.name).read_bytes()
    done = ncpost(installed, "rewrite", master, "--offset", "0.004", "--profile",
                  "shop/paper_insert_grinder.toml", cwd=tmp_path)
    assert done.returncode == 0 and "\nN70 G0 X20.004 C0.\n" in done.stdout, done.stderr


def test_demo_runs_from_any_folder(installed: Path, tmp_path: Path) -> None:
    done = ncpost(installed, "demo", "--parts", "5", "--speed", "4", "--json",
                  "--chart", "chart.png", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["with"]["parts"] == 5 and summary["law"] == "smtilc"
    assert (tmp_path / "chart.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not Path(summary["folder"]).exists()  # the demo's folders are gone


def test_the_version_is_the_installed_one(installed: Path, tmp_path: Path) -> None:
    done = ncpost(installed, "--version", cwd=tmp_path)
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert done.stdout == f"ncpost {version}\n"
