"""Where the repository is, and the real command line run as a user runs it."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent.parent
DATA = ROOT / "ncpost" / "data"


def run_ncpost(*args: str, cwd: Path | None = None, timeout: float = 120, **kw):
    """Run the real command line in a subprocess, as a user would."""
    return subprocess.run(
        [sys.executable, "-m", "ncpost", *map(str, args)],
        capture_output=True, text=True, cwd=cwd or ROOT, timeout=timeout, **kw,
    )


def require_tool(name: str) -> str:
    """Path of an external oracle; CI (NCPOST_REQUIRE_ORACLES=1) fails instead of skipping."""
    path = shutil.which(name)
    if path is None:
        if os.environ.get("NCPOST_REQUIRE_ORACLES") == "1":
            pytest.fail(f"{name} is required in CI but not installed")
        pytest.skip(f"{name} not installed (run tools/setup as root)")
    return path


def processes_naming(folder: Path) -> list[int]:
    """Live processes whose command line names `folder` (the demo's `serve --profile ...`)."""
    found = []
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and str(folder).encode() in (entry / "cmdline").read_bytes():
                found.append(int(entry.name))
        except OSError:
            pass  # gone meanwhile
    return found
