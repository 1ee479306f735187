"""The gauge side of a test: a gauge profile with short timeouts, lines read back from a port,
an emulator served on a thread, and `ncpost` started as a process whose first line is awaited."""

from __future__ import annotations

import select
import subprocess
import sys
import threading
import time

import serial

from ncpost.gauge.emulator import Emulator
from ncpost.profile import Gauge

GAUGE = Gauge(timeout=0.2, retries=3, backoff_initial=0.05, backoff_max=0.2)


def read_lines(port: serial.Serial, n: int, timeout: float = 5.0) -> list[bytes]:
    """n lines, each put together from however many reads it takes (a read may time out)."""
    data = b""
    end = time.monotonic() + timeout
    while data.count(b"\r\n") < n and time.monotonic() < end:
        data += port.read_until(b"\r\n")
    *lines, rest = data.split(b"\r\n")
    return [line + b"\r\n" for line in lines] + ([rest] if rest else [])


def served(emulator: Emulator) -> tuple[threading.Thread, threading.Event]:
    stop = threading.Event()
    thread = threading.Thread(target=emulator.run, args=(stop,), daemon=True)
    thread.start()
    return thread, stop


def ncpost(*args: str, **kwargs: object) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "ncpost", *args], **kwargs)  # type: ignore


def first_line(proc: subprocess.Popen, timeout: float = 30.0) -> str:
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    assert ready, "no first line"
    return proc.stdout.readline().decode().strip()
