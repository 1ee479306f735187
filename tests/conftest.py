import contextlib
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings
from support.run import require_tool

# With PYTHONDONTWRITEBYTECODE set (this container sets it), every Python process the suite
# starts (hundreds of `ncpost` runs) compiled ncpost from source, and pytest re-rewrote the
# test modules on every run: about 0.2 s of CPU a process and 9 s a collection. The suite keeps
# byte code in the (ignored) __pycache__ folders instead; it changes nothing the tests check.
sys.dont_write_bytecode = False
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)

# A shared, loaded machine stalls a process for seconds now and then: Hypothesis's per-example
# deadline and its slow-generation health check then fail a property that holds. Counts stay
# as each test sets them; a failure prints the blob that reproduces it.
settings.register_profile("ncpost", deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ncpost")


class Overran(BaseException):
    """A command run by `cli` took longer than its timeout. Not an Exception: the command's own
    `except Exception` (its loop's guard, `ncpost.cli.run`'s last line of defence) lets it by."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The suite runs on two workers (pytest-xdist, `-n 2 --dist loadgroup` in pyproject.toml),
    each test wherever a worker is free, except: every test of the real LinuxCNC
    (tests/controls) on one worker (only one LinuxCNC runs per machine, and their session's
    sim is shared), and a module with a module-scoped fixture (a packaging venv, a Chromium, a
    bench run) on one worker, so that the fixture is made once. The LinuxCNC tests run first,
    then the slow ones, the short ones last: they fill the gaps, and no worker is left with a
    long test at the end while the other idles. A group keeps its tests together."""
    groups: dict[pytest.Item, str] = {}
    for item in items:
        path = Path(item.path).relative_to(Path(__file__).parent)
        if path.parts[0] == "controls":
            groups[item] = "linuxcnc"
        elif any(definition.scope == "module"
                 for definitions in item._fixtureinfo.name2fixturedefs.values()
                 for definition in definitions):
            groups[item] = path.as_posix()
        if item in groups:
            item.add_marker(pytest.mark.xdist_group(groups[item]))
    rank: dict[str, int] = {}
    for item in items:
        own = 0 if groups.get(item) == "linuxcnc" else 1 if item.get_closest_marker("slow") else 2
        group = groups.get(item, item.nodeid)
        rank[group] = min(rank.get(group, own), own)
    items.sort(key=lambda item: rank[groups.get(item, item.nodeid)])  # stable: else as found


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch):
    """`cli(*args, cwd=None, timeout=60)`: the command line run in this process, as
    `ncpost.cli.main` runs it, without a Python start-up (about a second each on a loaded
    machine); the answer has returncode, stdout and stderr as from subprocess.run. A command
    still running after `timeout` s fails the test (a refusal that regressed into starting
    `serve`'s loop would otherwise hang it): SIGALRM interrupts it. Tests of the installed entry
    point and of signals still run `ncpost` as a subprocess (`run_ncpost`)."""
    from ncpost.cli import run

    def call(*args: object, cwd: Path | None = None,
             timeout: float = 60) -> subprocess.CompletedProcess[str]:
        argv = [str(a) for a in args]

        def overran(signum: int, frame: object) -> None:
            raise Overran(f"`ncpost {' '.join(argv)}` still ran after {timeout} s")

        if cwd is not None:
            monkeypatch.chdir(cwd)
        capsys.readouterr()
        handlers = {sig: signal.getsignal(sig)
                    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGALRM)}
        signal.signal(signal.SIGALRM, overran)
        signal.setitimer(signal.ITIMER_REAL, timeout)
        try:
            code = run(argv)
        finally:  # a command that got as far as its signal handlers leaves pytest's alone
            signal.setitimer(signal.ITIMER_REAL, 0)
            for sig, handler in handlers.items():
                signal.signal(sig, handler)
        out, err = capsys.readouterr()
        return subprocess.CompletedProcess(["ncpost", *argv], code, out, err)

    return call


CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run",
                 "--disable-quic"]


@pytest.fixture(scope="module")
def chromium_browser():
    """Debian's Chromium driven by Playwright, started once per test module (a start is
    seconds on a loaded machine); each test gets a fresh context from `chromium`. Not once per
    session: Playwright's sync API keeps an asyncio loop running in the main thread while it
    is open, and every later `asyncio.run` in another module would fail."""
    executable = require_tool("chromium")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        if os.environ.get("NCPOST_REQUIRE_ORACLES") == "1":
            raise
        pytest.skip("playwright not installed (pip install -e '.[test]')")
    with sync_playwright() as driver:
        browser = driver.chromium.launch(executable_path=executable, headless=True,
                                         args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture
def chromium(chromium_browser):
    """`with chromium() as browser:` a fresh browser context (no cookies, storage or cache
    from another test) in the session's Chromium."""

    @contextlib.contextmanager
    def context():
        fresh = chromium_browser.new_context(viewport={"width": 1280, "height": 1000})
        try:
            yield fresh
        finally:
            fresh.close()

    return context


@pytest.fixture(scope="session")
def rs274() -> str:
    """LinuxCNC's G-code interpreter (Debian package linuxcnc-uspace), the programs' oracle."""
    return require_tool("rs274")
