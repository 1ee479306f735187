"""`ncpost serve` as a process: the gauge listener, the plant outputs and the service loop on
their threads, stopped by SIGTERM or SIGINT; a state folder that takes no write at start is
waited for."""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable, Sequence

from ncpost.gauge.listener import Listener
from ncpost.loop.config import ServiceConfig
from ncpost.loop.inbox import state_trouble
from ncpost.loop.log import EventLog
from ncpost.loop.service import Remeasurer, Service
from ncpost.loop.sinks import Sink
from ncpost.loop.store import now
from ncpost.plant.outputs import PlantOutputs


class SignalRelay:
    """Wakes the loop the moment SIGTERM or SIGINT comes (and tells of a SIGHUP). The Python
    handler only runs when the main thread next runs Python code, and the main thread waits
    on the watcher for up to half a second a turn (a signal delivered to another thread does
    not interrupt that wait): a stop took that long. The signal's C handler writes its number
    to a pipe (signal.set_wakeup_fd); this thread reads it and calls `wake` from outside the
    handler, where taking a lock is safe. Made and closed in the main thread."""

    def __init__(self, wake: Callable[[], None],
                 hangup: Callable[[], None] = lambda: None) -> None:
        self._read, write = os.pipe()
        os.set_blocking(write, False)
        self._write = write
        self._previous = signal.set_wakeup_fd(write, warn_on_full_buffer=False)
        self._wake = wake
        self._hangup = hangup
        self._thread = threading.Thread(target=self._run, name="signal-relay", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while data := os.read(self._read, 64):  # b"" once closed
            if {signal.SIGTERM, signal.SIGINT} & set(data):
                self._wake()
            if signal.SIGHUP in data:
                self._hangup()

    def close(self) -> None:
        signal.set_wakeup_fd(self._previous)
        os.close(self._write)  # the thread reads the end of the pipe and returns
        self._thread.join(timeout=5)
        os.close(self._read)


def open_service(config: ServiceConfig, log: EventLog, remeasure: Remeasurer | None,
                 stop: threading.Event, outputs: Sequence[Sink] = (),
                 gauge_link: Callable[[], str | None] | None = None) -> Service | None:
    """The service on its state folder; one that takes no write yet (its disk full at start)
    is waited for with backoff and a `state_unwritable` line, not an exit 1 that a supervisor
    restarts into the same full disk. None if stopped meanwhile."""
    svc = config.profile.service
    backoff, since = svc.drop_retry_min, now()
    while True:
        try:
            return Service(config, log, remeasure, outputs=outputs, gauge_link=gauge_link)
        except Exception as exc:
            why = state_trouble(exc)
            if why is None:
                raise
        log("state_unwritable", state=str(config.state), detail=why, since=since,
            retry_in=backoff)
        if stop.wait(backoff):
            return None
        backoff = min(2 * backoff, svc.drop_retry_max)


def run_service(config: ServiceConfig, log: EventLog | None = None,
                outputs: Sequence[Sink] = ()) -> None:
    """`ncpost serve`: gauge listener (if a port is given) + watcher + decisions, until a signal;
    `outputs`: sinks besides the log, the alarm files and the job folder."""
    log = log or EventLog(config.log_file)
    stop = threading.Event()
    service_box: list[Service] = []

    def on_signal(signum: int, frame: object) -> None:
        # No logging here: the main thread may be inside the log's lock right now.
        if service_box:  # a signal while the service is still being made just stops it
            service_box[0].stop_signal = signal.Signals(signum).name
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    # The terminal it was started in hung up (an ssh session closed): no reason to stop
    # grinding. Handled, not ignored, so that the relay can say so.
    signal.signal(signal.SIGHUP, lambda *_: None)
    relay = SignalRelay(lambda: service_box[0].watcher.wake.set() if service_box else None,
                        hangup=lambda: log("signal_ignored", signal="SIGHUP"))
    listener_stop = threading.Event()
    thread = None
    remeasure = None
    plant = None
    try:
        if config.port:
            listener = Listener(config.profile, config.port, config.inbox,
                                state_dir=config.state / "gauge",
                                log=lambda fields: log(**fields))
            remeasure = listener.request_remeasure
            thread = threading.Thread(target=listener.run, args=(listener_stop,),
                                      name="gauge-listener", daemon=True)
        service = open_service(config, log, remeasure, stop, outputs,
                               listener.link_trouble if config.port else None)
        if service is None:
            return  # stopped while waiting for the state folder
        service_box.append(service)
        if thread is not None:
            listener.count_from((service.store.last_part() or 0) + 1)
            thread.start()
        plant = PlantOutputs(config.profile, config.state, log).start()
        service.run(stop)
    finally:
        relay.close()
        if plant is not None:
            plant.stop()
        listener_stop.set()
        if thread is not None and thread.ident is not None:  # a start-up error came before it
            thread.join(timeout=5)
        log.close()
