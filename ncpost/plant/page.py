"""`ncpost plant --mqtt URL --http HOST:PORT`: one page for every machine on the broker.

It subscribes to what each `ncpost serve` keeps retained on the broker (`status`, `summary`,
`alarms`), so a page started at any time shows every machine at once, and streams the fleet to
the browser with server-sent events. The same stack and the same safety as the operator page
(ncpost.web: Starlette, uvicorn, its SSE helper, its strict CSP, loopback host names only when
it listens on loopback), and its static assets; it writes nothing anywhere.

A machine's state: `offline` (its status is offline: stopped, or dead by its last will),
`holding` (an alarm holds compensation), `alarm` (an alarm whose condition still stands: not
cleared, e.g. the job folder still unwritable), else `online`.
"""

from __future__ import annotations

import enum
import json
import math
import threading
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

from ncpost.plant.mqtt import Broker, make_client

STATIC = Path(__file__).resolve().parent / "static"
TOPICS = ("ncpost/+/status", "ncpost/+/summary", "ncpost/+/alarms")


class State(enum.StrEnum):
    ONLINE = "online"
    HOLDING = "holding"
    ALARM = "alarm"
    OFFLINE = "offline"


def machine_view(name: str, status: str | None, summary: dict[str, Any] | None,
                 alarms: list[dict[str, Any]] | None) -> dict[str, Any]:
    """What the page shows of one machine, from its three retained messages."""
    summary = summary or {}
    # an alarm whose condition went away (cleared) but nobody acknowledged yet is history
    opened = [a for a in alarms or [] if a.get("holding") or not a.get("cleared")]
    if status == "offline":
        state = State.OFFLINE
    elif summary.get("holding") or any(a.get("holding") for a in opened):
        state = State.HOLDING
    elif opened or (alarms is None and summary.get("open_alarms")):
        state = State.ALARM
    else:
        state = State.ONLINE if status == "online" else State.OFFLINE
    features = []
    for feature, f in (summary.get("features") or {}).items():  # in the profile's order
        parts = f.get("parts") or 0
        features.append({
            "name": feature, "last_part": f.get("last_part"), "parts": parts,
            # each feature its own law and size (an older ncpost sent the machine's only)
            "law": f.get("law", summary.get("law")),
            "desired": f.get("desired", summary.get("desired")),
            "tolerance": f.get("tolerance", summary.get("tolerance")),
            "in_tolerance": f.get("in_tolerance") or 0,
            "rate": None if not parts else (f.get("in_tolerance") or 0) / parts,
            "offset": f.get("offset_next"), "measured": f.get("measured"),
            "action": f.get("action"), "recent": f.get("recent") or []})
    return {"machine": name, "state": str(state), "law": summary.get("law"),
            "page": summary.get("page"), "unit": summary.get("unit"),
            "desired": summary.get("desired"), "tolerance": summary.get("tolerance"),
            "alarms": [{"kind": a.get("kind"), "part": a.get("part"),
                        "message": a.get("message"), "holding": bool(a.get("holding"))}
                       for a in opened],
            "features": features}


# What the page reads of a machine's retained messages, by type (each may be missing or
# null): anyone may publish under ncpost/#, and one machine's malformed message must not take
# the whole page down. A message not of this shape is ignored, as one not of ours is.
_NUMBER = (int, float)
_FEATURE_FIELDS: dict[str, tuple[type, ...]] = {
    "last_part": (int,), "parts": (int,), "in_tolerance": (int,), "offset_next": _NUMBER,
    "measured": _NUMBER, "action": (str,), "law": (str,), "desired": _NUMBER,
    "tolerance": _NUMBER}
_SUMMARY_FIELDS: dict[str, tuple[type, ...]] = {
    "law": (str,), "page": (str,), "unit": (str,), "desired": _NUMBER, "tolerance": _NUMBER,
    "holding": (bool,), "open_alarms": (int,)}
_ALARM_FIELDS: dict[str, tuple[type, ...]] = {
    "kind": (str,), "part": (int,), "message": (str,), "holding": (bool,), "cleared": (bool,)}


def _typed(value: Any, kinds: tuple[type, ...]) -> bool:
    if value is None:
        return True
    if isinstance(value, bool):  # a bool is an int to Python, not to the page
        return bool in kinds
    if isinstance(value, float) and not math.isfinite(value):  # NaN: JSON has none
        return False
    return isinstance(value, kinds)


def _fields_ok(value: Any, fields: dict[str, tuple[type, ...]]) -> bool:
    return isinstance(value, dict) and all(_typed(value.get(key), kinds)
                                           for key, kinds in fields.items())


def _recent_ok(recent: Any) -> bool:
    return recent is None or isinstance(recent, list) and all(
        isinstance(r, list) and len(r) == 3 and r[0] is not None and _typed(r[0], (int,))
        and r[1] is not None and _typed(r[1], _NUMBER) and isinstance(r[2], bool)
        for r in recent)


def summary_ok(value: Any) -> bool:
    """A retained summary of the shape `ncpost serve` publishes (its page link http(s))."""
    if not _fields_ok(value, _SUMMARY_FIELDS):
        return False
    page = value.get("page")
    if page is not None and not page.startswith(("http://", "https://")):
        return False
    features = value.get("features")
    return features is None or isinstance(features, dict) and all(
        isinstance(name, str) and _fields_ok(f, _FEATURE_FIELDS) and _recent_ok(f.get("recent"))
        for name, f in features.items())


def alarms_ok(value: Any) -> bool:
    alarms = value.get("alarms") if isinstance(value, dict) else None
    return isinstance(value, dict) and (alarms is None or isinstance(alarms, list) and all(
        _fields_ok(a, _ALARM_FIELDS) for a in alarms))


class Fleet:
    """The retained messages of every machine, as they come; `version` counts the changes."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._status: dict[str, str] = {}
        self._summary: dict[str, dict[str, Any]] = {}
        self._alarms: dict[str, list[dict[str, Any]]] = {}
        self.version = 0
        self.broker_up = False

    def take(self, topic: str, payload: bytes) -> bool:
        """One message; False (ignored) when it is not one of ours."""
        parts = topic.split("/")
        if len(parts) != 3 or parts[0] != "ncpost":
            return False
        _, machine, kind = parts
        try:
            if kind == "status":
                value: Any = payload.decode("utf-8")
            else:
                value = json.loads(payload) if payload else None
        except (UnicodeDecodeError, ValueError, RecursionError):  # nested too deep, too
            return False
        with self._lock:
            if kind == "status":
                self._status[machine] = value
            elif kind == "summary" and summary_ok(value):
                self._summary[machine] = value
            elif kind == "alarms" and alarms_ok(value):
                self._alarms[machine] = list(value.get("alarms") or [])
            else:
                return False
            self.version += 1
        return True

    def set_link(self, up: bool) -> None:
        with self._lock:
            self.broker_up = up
            self.version += 1

    def snapshot(self) -> dict[str, Any]:
        with self._lock:
            names = sorted(set(self._status) | set(self._summary))
            machines = [machine_view(n, self._status.get(n), self._summary.get(n),
                                     self._alarms.get(n)) for n in names]
            up = self.broker_up
        counts = {str(s): sum(m["state"] == s for m in machines) for s in State}
        return {"broker_up": up, "counts": counts, "machines": machines}


class FleetListener:
    """A paho subscriber feeding a Fleet; reconnects by itself."""

    def __init__(self, broker: Broker, fleet: Fleet, **client: Any) -> None:
        import os

        self.fleet = fleet
        self.client = make_client(broker, f"ncpost-plant-{os.getpid()}", **client)
        self.client.on_connect = self._connected
        self.client.on_disconnect = lambda *_: fleet.set_link(False)
        self.client.on_message = lambda c, u, msg: fleet.take(msg.topic, bytes(msg.payload))
        self.broker = broker

    def _connected(self, client: Any, userdata: Any, flags: Any, reason: Any,
                   properties: Any) -> None:
        if reason.is_failure:
            return
        for topic in TOPICS:
            client.subscribe(topic, qos=1)
        self.fleet.set_link(True)

    def start(self) -> None:
        self.client.connect_async(self.broker.host, self.broker.port, 30)
        self.client.loop_start()

    def stop(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


def create_plant_app(fleet: Fleet, stopping: threading.Event, *, loopback_only: bool) -> Any:
    from starlette.applications import Starlette
    from starlette.requests import Request
    from starlette.responses import FileResponse, JSONResponse, Response
    from starlette.routing import Mount, Route
    from starlette.staticfiles import StaticFiles

    from ncpost.web.app import STATIC as WEB_STATIC
    from ncpost.web.security import SecurityHeaders
    from ncpost.web.sse import Message, changes, event_response

    async def index(request: Request) -> Response:
        return FileResponse(STATIC / "plant.html", headers={"Cache-Control": "no-store"})

    async def api_fleet(request: Request) -> Response:
        return JSONResponse(fleet.snapshot())

    async def events(request: Request) -> Response:
        async def stream() -> AsyncIterator[Message | None]:
            version = fleet.version
            yield Message("fleet", fleet.snapshot())
            async for changed in changes(lambda: fleet.version, stopping, since=version):
                yield Message("fleet", fleet.snapshot()) if changed else None

        return event_response(request, stream())

    app = Starlette(routes=[
        Route("/", index), Route("/api/fleet", api_fleet), Route("/api/events", events),
        Mount("/static", StaticFiles(directory=WEB_STATIC), name="static"),
        Mount("/plant", StaticFiles(directory=STATIC), name="plant"),
    ])
    return SecurityHeaders(app, loopback_only=loopback_only)


def run_plant(url: str, listen: str, *, username: str | None = None,
              password: str | None = None, ca_file: Path | None = None,
              log: Callable[[str], None] = print) -> None:
    """Serve the plant page until SIGINT/SIGTERM (uvicorn's own signal handling)."""
    import socket

    import uvicorn

    from ncpost.errors import BadInput
    from ncpost.plant.mqtt import parse_url
    from ncpost.web.address import parse_listen, url_of
    from ncpost.web.security import is_loopback

    broker = parse_url(url)
    try:
        host, port = parse_listen(listen)
    except ValueError as exc:
        raise BadInput(str(exc), key="--http") from None
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise BadInput(f"cannot listen on {host}:{port}: {exc.strerror or exc}",
                       key="--http") from None
    sock.listen(64)
    fleet = Fleet()
    listener = FleetListener(broker, fleet, username=username, password=password,
                             ca_file=ca_file)
    stopping = threading.Event()
    app = create_plant_app(fleet, stopping, loopback_only=is_loopback(host))
    listener.start()
    log(f"plant page: {url_of(host, sock.getsockname()[1])} (broker {broker})")
    config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off",
                            http="h11", ws="none", timeout_graceful_shutdown=1)
    server = uvicorn.Server(config)

    original = server.handle_exit

    def handle_exit(sig: int, frame: Any) -> None:
        stopping.set()  # the event streams end, so uvicorn can
        original(sig, frame)

    server.handle_exit = handle_exit  # type: ignore[method-assign]
    try:
        server.run(sockets=[sock])
    finally:
        stopping.set()
        listener.stop()
        sock.close()
