"""The gauge behind a serial-to-Ethernet device server: `--port socket://HOST:PORT`.

A small TCP server plays the device server with the counter behind it: on each connection it
sends ND 28x lines. The real `ncpost gauge listen` and `ncpost serve` read them, outlive the
server dropping the connection, and (serve) decide on them.
"""

from __future__ import annotations

import json
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from decimal import Decimal
from pathlib import Path

import pytest
from support.service import Serve, history, wait_until, write_profile

from ncpost.errors import BadInput
from ncpost.gauge.listener import Listener
from ncpost.gauge.protocols import find_protocol
from ncpost.profile import Gauge, Profile

ND28X = find_protocol("nd28x")
FAST = {"timeout": 0.2, "backoff_initial": 0.05, "backoff_max": 0.2}


@contextmanager
def device_server(connections: Sequence[Sequence[str]]) -> Iterator[int]:
    """A TCP server on 127.0.0.1; the k-th connection gets the k-th list of values as counter
    lines, then is closed (the device server restarted, say), except the last, held open.
    It sends once the reader shows it is there (any byte: the listener's XON after a quiet
    `timeout`), because pyserial's socket:// open discards what has already arrived."""
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    done = threading.Event()
    errors: queue.Queue = queue.Queue()

    def serve() -> None:
        try:
            for number, values in enumerate(connections, start=1):
                conn, _ = server.accept()
                conn.settimeout(5)
                conn.recv(16)
                for value in values:
                    conn.sendall(ND28X.frame(Decimal(value), unit="mm", status="=",
                                             decimals=4))
                    time.sleep(0.05)
                if number < len(connections):
                    conn.close()
                else:
                    done.wait(30)
                    conn.close()
        except Exception as exc:  # noqa: BLE001 (shown by the test, not lost in the thread)
            errors.put(exc)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield port
    finally:
        done.set()
        server.close()
        thread.join(5)
    assert errors.empty(), errors.get()


@pytest.mark.slow
def test_gauge_listen_reads_a_counter_behind_a_tcp_device_server(tmp_path: Path) -> None:
    profile = tmp_path / "shop.toml"
    profile.write_text("[gauge]\n" + "".join(f"{k} = {v}\n" for k, v in FAST.items()))
    inbox = tmp_path / "inbox"
    with device_server([["9.4362", "9.4371"], ["9.4330"]]) as port:
        listen = subprocess.Popen(
            [sys.executable, "-m", "ncpost", "gauge", "listen", "--port",
             f"socket://127.0.0.1:{port}", "--inbox", str(inbox), "--profile", str(profile)],
            stderr=subprocess.PIPE, text=True)
        try:
            wait_until(lambda: len(list(inbox.glob("*.json"))) == 3, timeout=20,
                       what="three records")
        finally:
            listen.send_signal(signal.SIGTERM)
            _, err = listen.communicate(timeout=10)
    assert listen.returncode == 0, err
    found = [json.loads(p.read_text()) for p in sorted(inbox.glob("*.json"))]
    assert [(r["part"], r["dimension"], r["raw"]) for r in found] == [
        (1, 9.4362, "+    9.4362  =A"), (2, 9.4371, "+    9.4371  =A"),
        (3, 9.433, "+    9.4330  =A")]
    events = [json.loads(line)["event"] for line in err.splitlines() if line.startswith("{")]
    assert events.count("gauge.connected") == 2  # the server dropped it once: reconnected
    assert "gauge.port_lost" in events


@pytest.mark.slow
def test_serve_reads_and_decides_on_a_gauge_behind_a_tcp_device_server(tmp_path: Path) -> None:
    values = ["9.4391", "9.4372", "9.4330", "9.4401"]
    profile = write_profile(tmp_path / "shop", service={"hold_on": []}, gauge=FAST)
    with device_server([values[:2], values[2:]]) as port, \
            Serve(profile, "--port", f"socket://127.0.0.1:{port}") as serve:
        wait_until(lambda: len(serve.events("drop")) == len(values), timeout=30,
                   what="a program per reading")
        assert serve.stop() == 0
    decided = history(tmp_path / "shop" / "state")
    assert [h["part"] for h in decided] == [1, 2, 3, 4]
    assert [Decimal(str(h["measured"])) for h in decided] == [Decimal(v) for v in values]


@pytest.mark.parametrize("url", ["tcp://127.0.0.1:1", "nd28x://x"])
def test_a_port_url_pyserial_does_not_know_is_bad_input(tmp_path: Path, url: str) -> None:
    with pytest.raises(BadInput) as caught:
        Listener(Profile(gauge=Gauge(**FAST)), url, tmp_path / "inbox")
    line = caught.value.one_line()
    assert line.startswith(f"<input>: key '--port': '{url}': invalid URL")
    assert "socket://HOST:PORT" in line
