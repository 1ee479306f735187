"""What the inbox may hold and how it is read: regular record files only, never blocking,
never following a link; names that fit the archive; errors that are the state folder's.

The service's intake (ncpost.loop.service) reads every inbox entry through `read_record_file`, so no
entry (a FIFO, a device, a link to /dev/zero, a huge file) can hang it, exhaust its memory or
have it open something outside the inbox.
"""

from __future__ import annotations

import errno
import hashlib
import os
import sqlite3
import stat
from pathlib import Path

from ncpost.gauge.records import MAX_RECORD_BYTES


class RefusedEntry(Exception):
    """An inbox entry that is not a regular file of record size: never read as a record.

    `identity` stands for the bytes' hash (there are none to hash): the same entry found again
    after a crash is recognised as already stored.
    """

    def __init__(self, why: str, identity: str) -> None:
        super().__init__(why)
        self.why = why
        self.identity = identity


def shown(path: Path | str) -> str:
    """A path as text for the store, the log and the alarms: a name that is not UTF-8 gets
    \\xNN escapes (SQLite refuses the lone surrogates Python reads such a name into)."""
    return os.fsencode(path).decode("utf-8", "backslashreplace")


_ENTRY_KINDS = {stat.S_IFIFO: "a FIFO", stat.S_IFCHR: "a character device",
                stat.S_IFBLK: "a block device", stat.S_IFDIR: "a directory",
                stat.S_IFLNK: "a symbolic link (links are not followed)",
                stat.S_IFSOCK: "a socket"}


def _not_regular(kind: int) -> str:
    return f"not a regular file but {_ENTRY_KINDS.get(kind, 'not a file')}"


def refused(path: Path, info: os.stat_result, why: str) -> RefusedEntry:
    # Stable while the entry stays where it is (a rename would change its ctime: it is gone).
    key = f"{why}|{info.st_dev}|{info.st_ino}|{info.st_ctime_ns}|{shown(path)}"
    return RefusedEntry(why, "entry:" + hashlib.sha256(key.encode()).hexdigest())


def read_record_file(path: Path) -> bytes:
    """The bytes of a regular inbox file of at most MAX_RECORD_BYTES; RefusedEntry otherwise.

    Never blocks and never follows a link: lstat first (a device is not even opened: opening a
    serial port would toggle its lines), then O_NOFOLLOW|O_NONBLOCK and fstat, in case the entry
    was swapped in between.
    """
    info = os.lstat(path)
    kind = stat.S_IFMT(info.st_mode)
    if kind != stat.S_IFREG:
        raise refused(path, info, _not_regular(kind))
    flags = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC | os.O_NOCTTY
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        if exc.errno != errno.ELOOP:
            raise
        raise refused(path, info, _not_regular(stat.S_IFLNK)) from None
    try:
        info = os.fstat(fd)
        kind = stat.S_IFMT(info.st_mode)
        if kind != stat.S_IFREG:
            raise refused(path, info, _not_regular(kind))
        chunks, size = [], 0
        while size <= MAX_RECORD_BYTES:
            chunk = os.read(fd, MAX_RECORD_BYTES + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        if size > MAX_RECORD_BYTES:
            raise refused(path, info, f"larger than {MAX_RECORD_BYTES} bytes: not a record")
        return b"".join(chunks)
    finally:
        os.close(fd)


def archive_name(folder: Path, name: str, n: int) -> Path:
    """`name` in `folder`, or `<stem>.<n><suffix>` for the n-th other file of that name; the
    stem cut so that it fits the file system's name length, with room for a temporary's dot
    and suffix (a 255-byte name plus `.1` does not: ENAMETOOLONG, after the commit)."""
    try:
        limit = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    limit -= len(".") + len(".XXXXXXXX.tmp")  # what atomic_writer adds
    stem, suffix = os.path.splitext(name)
    tail = os.fsencode(f".{n}{suffix}" if n else suffix)
    whole = os.fsencode(stem) + tail
    if len(whole) <= limit:
        return folder / os.fsdecode(whole)
    return folder / os.fsdecode(os.fsencode(stem)[: max(1, limit - len(tail))] + tail)


def same_bytes(path: Path, data: bytes) -> bool:
    try:
        return read_record_file(path) == data
    except (OSError, RefusedEntry):
        return False


# Errors of the state folder's disk or database, not of the record in hand: every record then
# stays in the inbox, and the service waits for the state to take writes again.
_STATE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO,
                           errno.EACCES, errno.EPERM, errno.EMFILE, errno.ENFILE,
                           errno.ENOMEM})


def state_trouble(exc: BaseException) -> str | None:
    """Why the state cannot take a write now, if `exc` is such an error; None otherwise."""
    if isinstance(exc, sqlite3.OperationalError) or type(exc) is sqlite3.DatabaseError:
        return f"database: {exc}"
    if isinstance(exc, OSError) and exc.errno in _STATE_ERRNOS:
        where = f"{shown(exc.filename)}: " if exc.filename else ""
        return f"{where}{exc.strerror or exc}"
    return None
