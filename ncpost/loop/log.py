"""The service's JSON log: one object per line and event, on stderr and in the log file."""

from __future__ import annotations

import errno
import json
import sys
import threading
from pathlib import Path
from typing import IO, Any, BinaryIO

from ncpost.errors import BadInput
from ncpost.loop.store import now


def _open_log(path: Path) -> BinaryIO:
    """A log file that cannot be opened at start (no such folder, a folder by that name) is
    bad input, named: the operator gave the path."""
    try:
        return open(path, "ab", buffering=0)  # noqa: SIM115
    except OSError as exc:
        raise BadInput(f"cannot open the log file: {exc.strerror or exc}", source=path) from None


class EventLog:
    """One JSON object per line and event, on stderr and in the log file.

    A log file that cannot be written (its disk full) never stops the service: the line still
    goes to stderr, and the file gets the lines again once it can take them. Nor does a stderr
    that takes no more (the terminal hung up, the pipe's reader died: EIO, EPIPE) or none at
    all (started with it closed): the file still gets every line, and says so once.
    """

    def __init__(self, log_file: Path | None = None, stream: IO[str] | None = None) -> None:
        self.stream: IO[str] | None = stream if stream is not None else sys.stderr
        # Unbuffered: a line the disk refused is not kept back to come out half, later.
        self.file = _open_log(log_file) if log_file else None
        self.log_file = log_file
        self._file_failed = False  # the last write to the file failed or came out short
        self._stream_failed = False  # the last write to the stream failed
        self._lock = threading.Lock()

    def __call__(self, event: str, **fields: Any) -> None:
        line = json.dumps({"ts": now(), "event": event, **fields}, default=str) + "\n"
        with self._lock:
            self._to_stream(line)
            if self.file is not None:
                self._to_file(line)

    def _to_stream(self, line: str) -> None:
        try:
            if self.stream is None:  # started with its stderr closed (`2>&-`): no sys.stderr
                raise OSError(errno.EBADF, "stderr is closed")
            self.stream.write(line)
            self.stream.flush()
        except (OSError, ValueError) as exc:  # ValueError: the stream was closed under us
            if not self._stream_failed and self.file is not None:
                self._to_file(json.dumps({"ts": now(), "event": "log_stream_unwritable",
                                          "detail": getattr(exc, "strerror", None) or str(exc)})
                              + "\n")
            self._stream_failed = True
            return
        self._stream_failed = False

    def _to_file(self, line: str) -> None:
        assert self.file is not None
        data = ("\n" + line if self._file_failed else line).encode("utf-8")
        try:
            written = self.file.write(data)
        except OSError as exc:
            if not self._file_failed:
                self._to_stream(json.dumps({"ts": now(), "event": "log_file_unwritable",
                                            "path": str(self.log_file),
                                            "detail": exc.strerror or str(exc)}) + "\n")
            self._file_failed = True
            return
        self._file_failed = written != len(data)

    def close(self) -> None:
        if self.file is not None:
            self.file.close()
