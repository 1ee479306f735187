"""A gauge port that cannot be opened, or is lost, while `ncpost serve --port` runs: a
`gauge_link` alarm while it lasts, cleared once the port is open again. It was only a log line
(`gauge.port_unavailable`): the operator page, the alarm files and the plant showed nothing
wrong while no reading came."""

from __future__ import annotations

import os
import pty
import threading
import time
from pathlib import Path

import pytest
from support.service import alarm_list, start_intake, wait_until, write_profile

from ncpost.gauge.listener import Listener
from ncpost.loop.service import GAUGE_LINK_GRACE
from ncpost.profile import Gauge, Profile


def _fast() -> Profile:
    return Profile(gauge=Gauge(timeout=0.2, retries=3, backoff_initial=0.05, backoff_max=0.2))


def test_the_listener_says_why_its_port_is_away_until_it_opens(tmp_path: Path) -> None:
    port = tmp_path / "ttyGAUGE"
    listener = Listener(_fast(), str(port), tmp_path / "inbox", log=lambda fields: None)
    assert listener.link_trouble() is None  # not tried yet
    stop = threading.Event()
    thread = threading.Thread(target=listener.run, args=(stop,), daemon=True)
    thread.start()
    master, slave = pty.openpty()
    try:
        trouble = wait_until(listener.link_trouble, what="the port's trouble")
        assert trouble.startswith(f"{port} cannot be opened: ")
        port.symlink_to(os.ttyname(slave))  # the adapter is plugged in
        wait_until(lambda: listener.link_trouble() is None, what="the port open")
        assert listener.connected.is_set()
    finally:
        stop.set()
        thread.join(5)
        os.close(master)
        os.close(slave)
    assert not thread.is_alive()


@pytest.mark.parametrize("outages", [1, 2, 3])
def test_an_outage_is_one_alarm_cleared_when_the_port_is_back(tmp_path: Path,
                                                              outages: int) -> None:
    write_profile(tmp_path, service={"settle": 0, "hold_on": []})
    trouble: list[str | None] = [None]
    now = [0.0]
    intake = start_intake(tmp_path, clock=lambda: now[0])
    intake.service.gauge_link = lambda: trouble[0]
    check = intake.service._check_gauge_link  # what each turn of the loop does
    try:
        for k in range(outages):
            trouble[0] = f"/dev/ttyUSB0 cannot be opened: [Errno 2] outage {k}"
            for _ in range(4):  # away for less than the grace: no alarm
                check()
                now[0] += GAUGE_LINK_GRACE / 5
            assert not [a for a in alarm_list(intake.state) if a["kind"] == "gauge_link"
                        and a["cleared_at"] is None]
            for _ in range(3):  # every turn while it lasts: still one alarm
                now[0] += GAUGE_LINK_GRACE / 5
                check()
            standing = [a for a in alarm_list(intake.state) if a["kind"] == "gauge_link"
                        and a["cleared_at"] is None]
            assert [a["message"] for a in standing] == [
                f"gauge port /dev/ttyUSB0 cannot be opened: [Errno 2] outage {k}: no readings "
                "come until it is back (retried)"]
            trouble[0] = None
            check()
            assert not [a for a in alarm_list(intake.state, show_all=True)
                        if a["kind"] == "gauge_link" and a["cleared_at"] is None]
        assert len([a for a in alarm_list(intake.state, show_all=True)
                    if a["kind"] == "gauge_link"]) == outages
    finally:
        intake.close()


@pytest.mark.slow
def test_serve_with_a_port_that_is_not_there_alarms_and_clears(tmp_path: Path) -> None:
    """The real `ncpost serve --port`: the alarm while the port is missing, gone once the
    pty is linked in."""
    from support.service import Serve

    profile = write_profile(tmp_path, service={"settle": 0},
                            gauge={"backoff_initial": 0.05, "backoff_max": 0.2})
    port = tmp_path / "ttyGAUGE"
    master, slave = pty.openpty()
    try:
        with Serve(profile, "--port", str(port)):
            def standing() -> list[dict]:
                return [a for a in alarm_list(tmp_path / "state", show_all=True)
                        if a["kind"] == "gauge_link" and a["cleared_at"] is None]

            [alarm] = wait_until(standing, timeout=20, what="the gauge_link alarm")
            assert f"gauge port {port} cannot be opened" in alarm["message"]
            port.symlink_to(os.ttyname(slave))
            wait_until(lambda: not standing(), timeout=20, what="the alarm cleared")
            time.sleep(0.2)
    finally:
        os.close(master)
        os.close(slave)
