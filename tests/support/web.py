"""Helpers for the page tests: a stored state, the page in-process, an SSE reader (Chromium is
the `chromium` fixture in tests/conftest.py)."""

from __future__ import annotations

import contextlib
import json
import socket
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path
from typing import Any

from ncpost.loop.alarms import sync_alarm_files
from ncpost.loop.store import NewAlarm, NewDecision, Reading, Store
from ncpost.profile import Profile


def free_port() -> int:
    """A loopback port free right now (a restarted service gets the same one)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def add_part(store: Store, part: int, dim: str, *, gauge: str = "MT60K-1") -> None:
    """One reading and its final decision, committed, as the service stores them."""
    with store.transaction():
        rid = store.add_reading(Reading(f"{part}.json", f"sha{part}-{dim}", part, Decimal(dim),
                                        "applied", gauge=gauge, unit="mm"))
        store.add_decision(rid, NewDecision(
            part=part, final=True, measured=float(dim), error=9.435 - float(dim), applied=0.0,
            compensation_next=-0.001 * part, offset_next=Decimal("-0.0005") * part,
            action="compensate", reason="Eq. 27", law_state={"law": "smtilc"}, in_force=0.0,
            oot_run=0, drop_status="dropped"))


def make_state(folder: Path) -> Path:
    """Two decided parts, a holding alarm and an informational one."""
    with Store(folder) as store:
        add_part(store, 1, "9.4391")
        add_part(store, 2, "9.4432")
        with store.transaction():
            store.add_alarm(NewAlarm("out_of_tolerance", "parts in a row", 2, stops=True))
            store.add_alarm(NewAlarm("implausible", "part 2: far", 2))
        sync_alarm_files(store)
    return folder


@contextlib.contextmanager
def page_server(state: Path, profile: Profile | None = None) -> Iterator[tuple[str, list]]:
    """The page on a free loopback port, in this process; yields its URL and its log."""
    from ncpost.web.app import create_app
    from ncpost.web.server import WebServer

    logged: list[tuple[str, dict]] = []
    server = WebServer(lambda: create_app(state, profile or Profile()), "127.0.0.1", 0,
                       lambda event, **fields: logged.append((event, fields)))
    url = server.start()
    assert url is not None, logged
    try:
        yield url, logged
    finally:
        server.stop()


@dataclass
class Answer:
    status: int
    headers: dict[str, str]
    body: bytes

    def json(self) -> Any:
        return json.loads(self.body)


def http(url: str, *, method: str = "GET", body: Any = None,
         headers: dict[str, str] | None = None) -> Answer:
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(url, data=data, method=method, headers={
        **({"Content-Type": "application/json"} if data else {}), **(headers or {})})
    try:
        with urllib.request.urlopen(request, timeout=10) as response:
            return Answer(response.status, {k.lower(): v for k, v in response.headers.items()},
                          response.read())
    except urllib.error.HTTPError as error:
        return Answer(error.code, {k.lower(): v for k, v in error.headers.items()},
                      error.read())


class EventReader:
    """A server-sent event stream read the plain way: (event, id, data) per message."""

    def __init__(self, url: str, last_id: str | None = None, timeout: float = 5.0) -> None:
        headers = {"Accept": "text/event-stream"}
        if last_id is not None:
            headers["Last-Event-ID"] = last_id
        self.response = urllib.request.urlopen(urllib.request.Request(url, headers=headers),
                                               timeout=timeout)

    def next(self) -> tuple[str, str | None, Any]:
        event, id_, data = None, None, None
        while True:
            line = self.response.readline().decode()
            if not line:
                raise EOFError("the stream ended")
            line = line.rstrip("\n")
            if not line:
                if event is not None:
                    return event, id_, data
                continue
            key, _, value = line.partition(": ")
            if key == "event":
                event = value
            elif key == "id":
                id_ = value
            elif key == "data":
                data = json.loads(value)

    def until(self, event: str) -> tuple[str | None, Any]:
        while True:
            got, id_, data = self.next()
            if got == event:
                return id_, data

    def close(self) -> None:
        self.response.close()
