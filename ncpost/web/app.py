"""The operator page: the loop live, alarms acknowledged where the operator stands.

`create_app(state, profile)` is the whole page as an ASGI app; `ncpost serve --http` runs it
in a thread beside the service (ncpost.web.server), tests run it on their own. Reads come from
the store through ncpost.web.feed; the two writes (acknowledge, resume) open the store like
`ncpost alarm ack` / `ncpost resume` do, and need the token.
"""

from __future__ import annotations

import json
import threading
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from ncpost.errors import BadInput
from ncpost.loop.alarms import sync_alarm_files
from ncpost.loop.store import Store
from ncpost.profile import Profile
from ncpost.web.feed import Cursor, StoreFeed
from ncpost.web.security import SecurityHeaders, authorized, ensure_token
from ncpost.web.sse import Message, changes, event_response

STATIC = Path(__file__).resolve().parent / "static"
MAX_BODY = 8192
# closed alarms sent to the page (a months-long state has thousands; /api/alarms has them all)
CLOSED_SHOWN = 50
LIMITS = {"by": 60, "cause": 200, "action": 200, "note": 500}


class BadRequest(Exception):
    """A write's body is not what the page sends: 400 with the reason."""


def _json(value: Any) -> Response:
    """Byte for byte what the command line prints (`typer.echo(json.dumps(...))`)."""
    return Response(json.dumps(value) + "\n", media_type="application/json")


def _printable(text: str) -> bool:
    """No control characters, and text SQLite can store (a lone surrogate from JSON's \\udxxx
    escapes cannot be UTF-8)."""
    return not any(ord(c) < 32 or ord(c) == 127 or 0xD800 <= ord(c) <= 0xDFFF for c in text)


def _error(status: int, message: str) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)


async def _body(request: Request, required: tuple[str, ...]) -> dict[str, str | None]:
    raw = await request.body()
    if len(raw) > MAX_BODY:
        raise BadRequest(f"body larger than {MAX_BODY} bytes")
    try:
        data = json.loads(raw or b"{}")
    except (ValueError, UnicodeDecodeError):
        raise BadRequest("body is not JSON") from None
    if not isinstance(data, dict):
        raise BadRequest("body must be a JSON object")
    unknown = sorted(set(data) - set(LIMITS))
    if unknown:
        raise BadRequest(f"unknown field '{unknown[0]}'")
    out: dict[str, str | None] = {}
    for key, limit in LIMITS.items():
        value = data.get(key)
        if value is not None and not isinstance(value, str):
            raise BadRequest(f"{key} must be text")
        value = (value or "").strip() or None
        if value is None and key in required:
            raise BadRequest(f"{key} is required")
        if value is not None and (len(value) > limit or not _printable(value)):
            raise BadRequest(f"{key}: at most {limit} characters, no control characters")
        out[key] = value
    return out


class PageApp(SecurityHeaders):
    """The ASGI app, with what its server needs to shut it down."""

    def __init__(self, app: Starlette, feed: StoreFeed, stopping: threading.Event, *,
                 loopback_only: bool) -> None:
        super().__init__(app, loopback_only=loopback_only)
        self.feed = feed
        self.stopping = stopping

    def close(self) -> None:
        """End every event stream, then let go of the store."""
        self.stopping.set()
        self.feed.close()


def create_app(state_dir: Path, profile: Profile, *, loopback_only: bool = True) -> PageApp:
    """The page for one state folder; `loopback_only` answers loopback host names only."""
    state_dir = Path(state_dir)
    token = ensure_token(state_dir)
    feed = StoreFeed(state_dir, profile)
    stop = threading.Event()

    def page_config() -> dict[str, Any]:
        web = profile.web
        return {"features": [f.__dict__ for f in feed.features], "ack_causes": web.ack_causes,
                "ack_actions": web.ack_actions, "last_parts": web.last_parts,
                "chart_parts": web.chart_parts, "unit": profile.process.unit}

    def catch_up(cursor: Cursor | None) -> list[Message]:
        """Everything the browser needs after `cursor`; None or a cursor from another state
        (ids beyond ours): start over with the chart's window."""
        current = feed.cursor()
        if cursor is not None and not current.covers(cursor):
            cursor = None
        points, now = feed.points_since(cursor)
        first = [Message("reset", page_config())] if cursor is None else []
        return [*first, *_live(points, now)]

    def live_after(cursor: Cursor) -> tuple[list[Message], Cursor]:
        points, now = feed.points_since(cursor)
        return _live(points, now), now

    def _live(points: list, now: Cursor) -> list[Message]:
        return [Message("points", [p.to_dict() for p in points]),
                Message("status", [s.to_dict() for s in feed.statuses()]),
                Message("process_events", feed.process_events()),
                Message("alarms", feed.alarms(closed_shown=CLOSED_SHOWN), id=str(now))]

    async def events(request: Request) -> Response:
        # the browser's own reconnect sends the header; live.js's fresh start the query
        cursor = Cursor.parse(request.headers.get("last-event-id")
                              or request.query_params.get("last"))

        async def stream() -> AsyncIterator[Message | None]:
            version = await run_in_threadpool(feed.version)  # before the first read
            first = await run_in_threadpool(catch_up, cursor)
            for message in first:
                yield message
            now = Cursor.parse(first[-1].id) or Cursor()
            async for changed in changes(feed.version, stop, since=version):
                if not changed:
                    yield None
                    continue
                messages, now = await run_in_threadpool(live_after, now)
                for message in messages:
                    yield message

        return event_response(request, stream())

    async def index(request: Request) -> Response:
        return FileResponse(STATIC / "operator.html", headers={"Cache-Control": "no-store"})

    async def history(request: Request) -> Response:
        return _json(await run_in_threadpool(feed.history))

    async def alarms(request: Request) -> Response:
        return _json(await run_in_threadpool(feed.alarms))

    def write(action: Any) -> Any:
        with Store(state_dir, create=False) as store:
            result = action(store)
            sync_alarm_files(store)
            return result, [a.id for a in store.holding()]

    async def ack(request: Request) -> Response:
        if not authorized(request, token):
            return _error(401, "a valid token is needed (Authorization: Bearer <state>/web-token)")
        alarm_id = int(request.path_params["alarm_id"])
        try:
            body = await _body(request, ("by", "cause", "action"))
        except BadRequest as exc:
            return _error(400, str(exc))

        def acknowledge(store: Store) -> Any:
            acked = store.ack([alarm_id], body["note"], by=body["by"], cause=body["cause"],
                              action=body["action"])
            return [a for a in store.alarms() if acked and a.id == alarm_id]  # as stored now
        try:
            acked, holding = await run_in_threadpool(write, acknowledge)
        except BadInput:
            return _error(404, f"no alarm with id {alarm_id}")
        if not acked:
            return _error(409, f"alarm {alarm_id} is already acknowledged")
        return JSONResponse({"acknowledged": acked[0].to_dict(), "holding": holding})

    async def resume(request: Request) -> Response:
        if not authorized(request, token):
            return _error(401, "a valid token is needed (Authorization: Bearer <state>/web-token)")
        try:
            body = await _body(request, ("by",))
        except BadRequest as exc:
            return _error(400, str(exc))
        if body["cause"] or body["action"]:
            return _error(400, "resume takes by and note only")
        released, _ = await run_in_threadpool(
            write, lambda store: store.resume(body["note"], by=body["by"]))
        return JSONResponse({"released": [a.to_dict() for a in released]})

    app = Starlette(routes=[
        Route("/", index),
        Route("/api/history", history),
        Route("/api/alarms", alarms),
        Route("/api/events", events),
        Route("/api/alarms/{alarm_id:int}/ack", ack, methods=["POST"]),
        Route("/api/resume", resume, methods=["POST"]),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ])
    return PageApp(app, feed, stop, loopback_only=loopback_only)
