"""One `ncpost serve` per state folder and per inbox: locks the kernel releases when the process
dies. Two services on one inbox (each with its own state) would share its records out between
two laws, each learning from part of the parts, and both write the job folder's program."""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path
from typing import IO

LOCK_NAME = "serve.lock"


class ServeLock:
    """The state folder's lock file and the inbox folder itself, held until `close`."""

    def __init__(self, state: Path, inbox: Path) -> None:
        self._file = lock_state(state)
        try:
            self._inbox = lock_inbox(inbox)
        except BaseException:
            self._file.close()
            raise

    def close(self) -> None:
        if self._inbox is not None:
            os.close(self._inbox)
            self._inbox = None
        self._file.close()


def lock_state(state: Path) -> IO[str]:
    """The held lock file; RuntimeError when another service holds it."""
    state.mkdir(parents=True, exist_ok=True)
    handle = open(state / LOCK_NAME, "a+", encoding="utf-8")  # noqa: SIM115
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        raise RuntimeError(f"another `ncpost serve` is running on {state}") from None
    with contextlib.suppress(OSError):  # the pid is for people: a full disk must not stop us
        os.ftruncate(handle.fileno(), 0)
        os.pwrite(handle.fileno(), f"{os.getpid()}\n".encode(), 0)
    return handle


def lock_inbox(inbox: Path) -> int | None:
    """The inbox folder, locked (a lock on the folder itself: no file is left in it); None
    where its file system cannot lock a folder (left unguarded rather than refused)."""
    fd = os.open(inbox, os.O_RDONLY | os.O_DIRECTORY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise RuntimeError(f"another `ncpost serve` is running on the inbox {inbox}") from None
    except OSError:
        os.close(fd)
        return None
    return fd
