"""pyserial's `loop://` as the line between the listener and a counter the test plays.

`loop://` alone echoes what is written back to the reader. Here what the listener writes goes
to the far end instead (`take` reads it), and what the test `send`s is what the listener reads.
The port's own DTR and RTS are what the listener reads as DSR and CTS (loop:// wires them), so
the test drives the machine's part-ready line too.
"""

from __future__ import annotations

import threading
import time
from decimal import Decimal

from serial.urlhandler import protocol_loop

from ncpost.gauge.records import STX, format_line


class LoopLine(protocol_loop.Serial):
    def __init__(self, timeout: float = 0.02) -> None:
        super().__init__(None, timeout=timeout)
        self.port = "loop://"  # given to the constructor, it would open at once
        self._far = bytearray()
        self._got = threading.Condition()

    def reopen(self) -> LoopLine:
        """The listener's `open_port`: the same line, opened again after each loss."""
        if not self.is_open:
            self.open()
        return self

    def write(self, data: bytes) -> int:
        with self._got:
            self._far += bytes(data)
            self._got.notify_all()
        self.answer(bytes(data))
        return len(data)

    def answer(self, data: bytes) -> None:
        """What the far end does with what the listener wrote (a bare line: nothing)."""

    def send(self, data: bytes) -> None:
        """The counter puts `data` on the line."""
        super().write(data)

    def take(self, want: int, timeout: float = 3.0) -> bytes:
        """Up to `want` bytes the listener wrote, waiting at most `timeout` for them."""
        end = time.monotonic() + timeout
        with self._got:
            while len(self._far) < want and self._got.wait(max(0.0, end - time.monotonic())):
                pass
            data = bytes(self._far[:want])
            del self._far[:want]
            return data


class LoopCounter(LoopLine):
    """A real ND 28x at the far end: every STX is answered with what it shows."""

    shown: Decimal | None = None
    asked = 0

    def answer(self, data: bytes) -> None:
        for byte in data:
            if byte == STX[0]:
                self.asked += 1
                if self.shown is not None:
                    self.send(format_line(self.shown))
