"""One `ncpost serve` per state folder: a lock the kernel releases when the process dies."""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path
from typing import IO

LOCK_NAME = "serve.lock"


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
