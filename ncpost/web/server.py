"""uvicorn in a daemon thread beside the service: the page can fail, the loop never notices.

The socket is bound in `start()` (so a busy port is reported at once, with the port really
used when 0 was asked for); everything after runs in the thread, and any error there is logged,
never raised into the service. The service loop shares nothing with it but the SQLite file.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ncpost.web.address import url_of

Log = Callable[..., None]  # ncpost.loop.service.EventLog: log(event, **fields)


class _ToEventLog(logging.Handler):
    """A library's own complaints (uvicorn's, asyncua's) as JSON log lines, like every other
    event of the service: never a plain line on stderr among them."""

    def __init__(self, log: Log, event: str = "web_error") -> None:
        super().__init__(logging.WARNING)
        self.log = log
        self.event = event

    def emit(self, record: logging.LogRecord) -> None:
        with contextlib.suppress(Exception):
            self.log(self.event, detail=record.getMessage())


def log_library(names: tuple[str, ...], log: Log, event: str) -> None:
    """Route these loggers' warnings and errors into the event log, and only there."""
    handler = _ToEventLog(log, event)
    for name in names:
        logger = logging.getLogger(name)
        logger.handlers = [handler]
        logger.propagate = False


class WebServer:
    """`make_app()` gives the ASGI app (ncpost.web.app.PageApp, or another page's); if it has a
    `stopping` event it is set at stop (so event streams end), and its `close()` is called."""

    def __init__(self, make_app: Callable[[], Any], host: str, port: int, log: Log) -> None:
        self.make_app, self.host, self.port = make_app, host, port
        self.log = _safe(log)
        self.url: str | None = None
        self._server: Any = None
        self._app: Any = None
        self._thread: threading.Thread | None = None

    def start(self) -> str | None:
        """Bind and serve; returns the URL, or None (logged) when the page cannot run."""
        import uvicorn

        try:
            family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
            sock = socket.socket(family, socket.SOCK_STREAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((self.host, self.port))
            sock.listen(64)
            sock.setblocking(False)
            self._app = self.make_app()
        except Exception as exc:  # a busy port, a bad address, an unreadable state: no page
            self.log("web_error", detail=f"the operator page cannot start on "
                     f"{self.host}:{self.port}: {type(exc).__name__}: {exc}")
            with contextlib.suppress(Exception):
                sock.close()
            return None
        self.port = sock.getsockname()[1]
        self.url = url_of(self.host, self.port)
        log_library(("uvicorn", "uvicorn.error"), self.log, "web_error")
        config = uvicorn.Config(self._app, log_config=None, access_log=False, lifespan="off",
                                http="h11", ws="none", timeout_graceful_shutdown=1,
                                log_level="warning")
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._run, args=(sock,), name="web",
                                        daemon=True)
        self._thread.start()
        return self.url

    def _run(self, sock: socket.socket) -> None:
        try:
            asyncio.run(self._server.serve(sockets=[sock]))
        except Exception as exc:
            self.log("web_error", detail=f"the operator page stopped: {type(exc).__name__}: {exc}")
        finally:
            sock.close()

    def stop(self, timeout: float = 5.0) -> None:
        stopping = getattr(self._app, "stopping", None)
        if stopping is not None:
            stopping.set()  # event streams end, so the server can
        if self._server is not None:
            self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout)
        close = getattr(self._app, "close", None)
        if close is not None:
            with contextlib.suppress(Exception):
                close()


def _safe(log: Log) -> Log:
    """A log that never raises into the page (the service may have closed its file)."""
    def call(event: str, **fields: Any) -> None:
        with contextlib.suppress(Exception):
            log(event, **fields)
    return call


def start_page(state: Path, profile: Any, listen: str, log: Log) -> WebServer:
    """`ncpost serve --http`: the operator page for `state`, logged as a `web` event."""
    from ncpost.web.address import parse_listen
    from ncpost.web.app import create_app
    from ncpost.web.security import TOKEN_FILE, is_loopback

    host, port = parse_listen(listen)
    server = WebServer(lambda: create_app(state, profile, loopback_only=is_loopback(host)),
                       host, port, log)
    url = server.start()
    if url is not None:
        server.log("web", url=url, token_file=str(Path(state) / TOKEN_FILE))
    return server
