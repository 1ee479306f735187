"""Start and stop ncpost's headless LinuxCNC simulator in a temp folder (tests, the demo).

LinuxCNC keeps its HAL and NML state in machine-wide shared memory, so only one LinuxCNC can
run on a machine: `HeadlessSim` holds a machine-wide lock file while its control runs, and a
second one waits (bounded) for the first to stop.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import signal
import stat
import subprocess
import tempfile
import time
from importlib import resources
from pathlib import Path

from ncpost.controls.linuxcnc.link import ControlUnavailable, LinuxCNCLink

# Machine-wide, not under the user's TMPDIR: LinuxCNC's shared memory is one per machine (so
# is its own /tmp/linuxcnc.lock), and two processes with different TMPDIRs took two locks
LOCK_PATH = Path("/tmp/ncpost-linuxcnc.lock")
SIM_FILES = ("sim.ini", "sim.tbl", "headless.py")


class SimError(RuntimeError):
    """The simulator could not be started (LinuxCNC missing, start timed out)."""


def linuxcnc_program() -> str:
    path = shutil.which("linuxcnc")
    if path is None:
        raise SimError("linuxcnc not installed (tools/setup installs linuxcnc-uspace)")
    return path


def copy_sim_files(folder: Path) -> Path:
    """The shipped sim configuration copied into `folder`; returns the INI path."""
    source = resources.files("ncpost.controls.linuxcnc") / "sim_config"
    for name in SIM_FILES:
        (folder / name).write_bytes((source / name).read_bytes())
    (folder / "headless.py").chmod(0o755)
    return folder / "sim.ini"


def refuse_if_linuxcnc_runs() -> None:
    """A second LinuxCNC on the same shared memory hangs both: name the one that runs."""
    found = subprocess.run(["pidof", "linuxcncsvr", "milltask"], capture_output=True, text=True)
    if found.stdout.strip():
        raise SimError(f"another LinuxCNC is running (pids {found.stdout.strip()}): stop it "
                       f"first")


def _reachable_temp() -> str:
    """The temp folder, if another user (rtapi_app's RTAPI_UID) can pass through every folder
    above it; else /tmp. A TMPDIR inside a private folder (pytest's, a user's 0700 one) made
    LinuxCNC exit with 255 before it wrote a line."""
    folder = Path(tempfile.gettempdir()).resolve()
    if all(os.stat(f).st_mode & stat.S_IXOTH for f in (folder, *folder.parents)):
        return str(folder)
    return "/tmp"


class HeadlessSim:
    """A headless LinuxCNC sim (machine on, homed) in `folder`; start() and stop() may repeat,
    and the tool table file in the folder survives a restart like on a real control."""

    def __init__(self, folder: Path, *, start_timeout: float = 90.0, lock_timeout: float = 600.0):
        self.folder = Path(folder)
        self.start_timeout = start_timeout
        self.lock_timeout = lock_timeout
        self.ini = self.folder / "sim.ini"
        self.process: subprocess.Popen | None = None
        self._lock = None
        self._rtapi_folder: Path | None = None
        if not self.ini.exists():
            self.folder.mkdir(parents=True, exist_ok=True)
            copy_sim_files(self.folder)

    @property
    def tool_table(self) -> Path:
        return self.folder / "sim.tbl"

    def _env(self) -> dict[str, str]:
        # rtapi_app runs as RTAPI_UID and binds its socket there: a folder that user can reach
        # (the sim folder may be inside a 0700 one, like pytest's), with a 1777 one inside
        self._rtapi_folder = Path(tempfile.mkdtemp(prefix="ncpost-rtapi-",
                                                   dir=_reachable_temp()))
        self._rtapi_folder.chmod(0o755)
        fifo_folder = self._rtapi_folder / "fifo"
        fifo_folder.mkdir()
        fifo_folder.chmod(0o1777)
        env = dict(os.environ, RTAPI_FIFO_PATH=str(fifo_folder / "rtapi"))
        if os.geteuid() == 0:
            env["RTAPI_UID"] = "1"  # rtapi_app refuses to run as root
        env.pop("DISPLAY", None)
        # its own HOME: LinuxCNC keeps its tool table in $HOME/.tool.mmap, which any other
        # program of LinuxCNC's run with the same HOME (rs274, another sim) would overwrite
        home = self.folder / "home"
        home.mkdir(exist_ok=True)
        env["HOME"] = str(home)
        env.pop("PYTHONPATH", None)  # LinuxCNC's own Python scripts take Debian's modules
        return env

    def _take_lock(self) -> None:
        handle = open(LOCK_PATH, "a")  # noqa: SIM115 - held open for the sim's lifetime
        deadline = time.monotonic() + self.lock_timeout
        while True:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                self._lock = handle
                return
            except BlockingIOError:
                if time.monotonic() > deadline:
                    handle.close()
                    raise SimError(f"another LinuxCNC holds {LOCK_PATH} since "
                                   f"{self.lock_timeout} s") from None
                time.sleep(0.2)

    def start(self) -> None:
        if self.process is not None:
            return
        program = linuxcnc_program()
        self._take_lock()
        try:
            refuse_if_linuxcnc_runs()
        except SimError:
            self._release_lock()
            raise
        with contextlib.suppress(FileNotFoundError):
            (self.folder / "headless.pid").unlink()  # a stale pid must never be signalled
        log = open(self.folder / "linuxcnc.log", "ab")  # noqa: SIM115 - the child owns it
        self.process = subprocess.Popen(
            [program, str(self.ini)], cwd=self.folder, env=self._env(),
            stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        log.close()
        try:
            self._wait_ready()
        except BaseException:
            self.stop()
            raise

    def _wait_ready(self) -> None:
        deadline = time.monotonic() + self.start_timeout
        with LinuxCNCLink(ini=self.ini) as link:
            while True:
                if self.process.poll() is not None:
                    raise SimError(f"linuxcnc exited with {self.process.returncode}; see "
                                   f"{self.folder / 'linuxcnc.log'}")
                try:
                    state = link.status()
                    if state.on and state.homed:
                        return
                except ControlUnavailable:
                    pass
                if time.monotonic() > deadline:
                    raise SimError(f"LinuxCNC not on and homed after {self.start_timeout} s; see "
                                   f"{self.folder / 'linuxcnc.log'}")
                time.sleep(0.1)

    def stop(self, timeout: float = 60.0) -> None:
        """End the display program; LinuxCNC's own script then shuts down HAL and NML."""
        if self.process is None:
            return
        with contextlib.suppress(OSError, ValueError):
            os.kill(int((self.folder / "headless.pid").read_text()), signal.SIGTERM)
        try:
            self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait(timeout)
            subprocess.run(["halrun", "-U"], capture_output=True, timeout=timeout, check=False)
        with contextlib.suppress(FileNotFoundError):
            (self.folder / "headless.pid").unlink()
        self.process = None
        if self._rtapi_folder is not None:
            shutil.rmtree(self._rtapi_folder, ignore_errors=True)
            self._rtapi_folder = None
        self._release_lock()

    def _release_lock(self) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def close(self) -> None:
        self.stop()

    def __enter__(self) -> HeadlessSim:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
