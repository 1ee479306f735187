"""One headless LinuxCNC for the whole session: it takes seconds to start and home, and the
tests that use it need no fresh one (each reads the base it starts from; a test that stops it
starts it again). LinuxCNC keeps HAL and NML in machine-wide shared memory, so only one runs at
a time: a test that starts its own (`ncpost demo --control linuxcnc`) asks for `no_linuxcnc`,
which stops the shared one first; the next test that needs it starts it again."""

from __future__ import annotations

import pytest
from support.run import require_tool

from ncpost.controls.linuxcnc.sim import HeadlessSim

_made: list[HeadlessSim] = []  # the session's sim, once a test asked for it


@pytest.fixture(scope="session")
def shared_sim(tmp_path_factory):
    require_tool("linuxcnc")
    running = HeadlessSim(tmp_path_factory.mktemp("linuxcnc"))
    _made.append(running)
    try:
        yield running
    finally:
        running.stop()


@pytest.fixture
def sim(shared_sim: HeadlessSim) -> HeadlessSim:
    shared_sim.start()  # nothing when it runs; again after a test (or `no_linuxcnc`) stopped it
    return shared_sim


@pytest.fixture
def no_linuxcnc() -> None:
    """No LinuxCNC of this session runs during the test (it starts its own)."""
    for made in _made:
        made.stop()
