"""Records leave the inbox only after their reading is committed: into `<state>/archive/`
(by status), or, for entries that are no record file, moved aside as they are."""

from __future__ import annotations

import errno
import os
from collections.abc import Callable
from pathlib import Path

from ncpost.fsutil import atomic_writer, fsync_dir
from ncpost.loop.inbox import RefusedEntry, archive_name, read_record_file, same_bytes, shown
from ncpost.loop.store import ReadingStatus

ARCHIVE = "archive"
QUARANTINE = ".bad"  # in the inbox: entries moved aside where archive/bad/ is another disk
REJECTED_DIR = "rejected"
UNCONFIRMED_DIR = "unconfirmed"  # in the archive: readings held back as part number jumps
BAD_DIR = "bad"
_FOLDER_OF = {ReadingStatus.REJECTED: REJECTED_DIR, ReadingStatus.BAD: BAD_DIR,
              ReadingStatus.UNCONFIRMED: UNCONFIRMED_DIR}


class Archive:
    """The state's archive folders, and the inbox's quarantine."""

    def __init__(self, state: Path, inbox: Path, log: Callable[..., None]) -> None:
        self.root = state / ARCHIVE
        self.inbox = inbox
        self.log = log

    @property
    def unconfirmed(self) -> Path:
        return self.root / UNCONFIRMED_DIR

    def folders(self) -> list[Path]:
        return [self.root, *(self.root / sub for sub in _FOLDER_OF.values())]

    def keep(self, path: Path, status: ReadingStatus | str) -> None:
        """Take a record out of the inbox, after its reading is committed; never lose it.

        Link + unlink, not rename: a rename out of a watched folder is an unpaired move that
        watchdog's inotify emitter holds for 0.5 s, delaying every event queued after it.
        """
        sub = _FOLDER_OF.get(status)  # type: ignore[call-overload]
        folder = self.root / sub if sub else self.root
        folder.mkdir(parents=True, exist_ok=True)
        try:
            data = read_record_file(path)
        except FileNotFoundError:
            return
        except RefusedEntry:  # swapped for something else since it was read
            self.quarantine(path)
            return
        n = 0
        while True:
            target = archive_name(folder, path.name, n)
            try:
                os.link(path, target, follow_symlinks=False)
                break
            except FileExistsError:
                if same_bytes(target, data):
                    break  # archived before a crash: only the inbox copy is left to remove
                n += 1
            except FileNotFoundError:
                return
            except OSError as exc:
                if exc.errno not in (errno.EXDEV, errno.EPERM, errno.EMLINK):
                    raise
                # inbox and state on different file systems (or no hard links there): copy
                if os.path.lexists(target):
                    n += 1
                    continue
                with atomic_writer(target) as out:
                    out.write(data)
                break
        fsync_dir(folder)
        path.unlink(missing_ok=True)
        fsync_dir(path.parent)

    def quarantine(self, path: Path) -> None:
        """Move an inbox entry that is no record file aside as it is, never opened or followed:
        into archive/bad/, or, with the state on another file system (a FIFO or a directory
        cannot be copied), into the inbox's hidden `.bad/` folder, which is never read.

        Link + unlink as in `keep` (a rename out of the watched inbox held every later event
        0.5 s); a directory, which takes no hard link, is renamed. A link made before a crash
        is known by its inode: the entry is never put aside twice."""
        for folder in (self.root / BAD_DIR, self.inbox / QUARANTINE):
            folder.mkdir(parents=True, exist_ok=True)
            try:
                target = self._put_aside(path, folder)
            except FileNotFoundError:
                return
            except OSError as exc:
                if exc.errno == errno.EXDEV:
                    continue
                raise
            fsync_dir(folder)
            fsync_dir(path.parent)
            self.log("quarantined", record=shown(path.name), to=shown(target))
            return

    @staticmethod
    def _put_aside(path: Path, folder: Path) -> Path:
        """`path` into `folder` under a free archive name; the name it has there."""
        entry = os.lstat(path)
        n = 0
        while os.path.lexists(target := archive_name(folder, path.name, n)):
            if os.path.samestat(os.lstat(target), entry):  # linked before a crash
                path.unlink()
                return target
            n += 1
        try:
            os.link(path, target, follow_symlinks=False)
        except OSError as exc:
            if exc.errno not in (errno.EPERM, errno.EMLINK):  # EPERM: a directory
                raise
            os.rename(path, target)
        else:
            path.unlink()
        return target
