"""Which inbox record files are complete and ready: a watchdog observer on the inbox folders.

A native (inotify) observer reports a file when it is closed after writing or moved into the
folder, never when it is created (that fires before the file is complete). The polling observer
(for network shares, where inotify sees nothing) cannot see closes, so there a file appearing or
changing makes the folders be listed again; a record that does not parse yet is retried by the
service. Entries that are no regular file (a FIFO, a link, a directory: never closed after
writing) are reported when they are created or moved in, for the service to move them aside.
The folders are rescanned at start and whenever the observer reports that events were lost.
A watch follows the folder it was put on: an inbox deleted, replaced or moved away while served
(`lost`) is watched again as the folder that is there now (`rewatch`), and listed again.
"""

from __future__ import annotations

import os
import stat
import threading
from pathlib import Path

from watchdog.events import FileSystemEvent, FileSystemEventHandler
from watchdog.observers.api import BaseObserver
from watchdog.observers.polling import PollingObserver


def is_record_name(name: str) -> bool:
    """Record files end in .json; dot files are writers' temporaries."""
    return name.endswith(".json") and not name.startswith(".")


def _regular(path: Path) -> bool:
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:
        return True  # gone already: nothing to offer


def _native_observer() -> BaseObserver:
    try:
        from watchdog.observers.inotify import InotifyObserver
    except ImportError:  # not Linux: the platform's own observer
        from watchdog.observers import Observer
        return Observer()
    # Full events: a file moved in from an unwatched folder is a move, not a "created".
    return InotifyObserver(generate_full_events=True)


def _identity(folder: Path) -> tuple[int, int] | None:
    try:
        st = os.stat(folder)
    except OSError:
        return None
    return st.st_dev, st.st_ino


class _Handler(FileSystemEventHandler):
    def __init__(self, watcher: InboxWatcher, polling: bool) -> None:
        self.watcher = watcher
        self.polling = polling

    def on_closed(self, event: FileSystemEvent) -> None:
        if not event.is_directory:
            self.watcher.offer(Path(str(event.src_path)))

    def on_moved(self, event: FileSystemEvent) -> None:
        if event.dest_path:  # a directory too: it is no record, and must not stay
            self.watcher.offer(Path(str(event.dest_path)))

    def on_created(self, event: FileSystemEvent) -> None:
        # A poll's events come one by one; listing the folders after the first sees them all,
        # so a part is never taken before a lower one found by the same poll.
        if self.polling and not event.is_directory:
            self.watcher.request_rescan()
        elif not _regular(Path(str(event.src_path))):
            # A FIFO, a link, a directory is never closed after writing: seen now or never.
            self.watcher.offer(Path(str(event.src_path)))

    def on_modified(self, event: FileSystemEvent) -> None:
        self.on_created(event)

    def on_events_lost(self, event: FileSystemEvent) -> None:
        self.watcher.request_rescan()


class InboxWatcher:
    """Collects ready record paths from the observer thread for the service's thread to take."""

    def __init__(self, folders: list[Path], *, polling: bool = False,
                 poll_interval: float = 1.0) -> None:
        self._given = [Path(f).absolute() for f in folders]  # a link in them is followed anew
        self.folders = [f.resolve() for f in self._given]
        self.polling = polling
        self.observer = PollingObserver(timeout=poll_interval) if polling else _native_observer()
        self.wake = threading.Event()
        self._lock = threading.Lock()
        self._ready: set[Path] = set()
        self._rescan = True  # the first take() lists what is already there
        self._handler = _Handler(self, polling)
        self._top = Path(os.path.commonpath(self._given))
        self._watched = self._schedule()

    def _schedule(self) -> tuple[int, int] | None:
        """Watch the folders as they are now; the identity of the folder watched."""
        # One watch on the folders' common parent, so one inotify descriptor delivers their
        # events in arrival order (a watch each would let one folder's records overtake).
        self.folders = [f.resolve() for f in self._given]
        top = Path(os.path.commonpath(self.folders))
        self.watches = [self.observer.schedule(self._handler, str(top),
                                               recursive=len(self.folders) > 1)]
        return _identity(top)

    def lost(self) -> str | None:
        """Why the folder watched is no longer the inbox (deleted, replaced by a file or by
        another folder, a link pointed elsewhere), or None."""
        try:
            st = os.stat(self._top)
        except OSError as exc:
            return exc.strerror or str(exc)
        if not stat.S_ISDIR(st.st_mode):
            return "not a folder"
        if (st.st_dev, st.st_ino) != self._watched:
            return "replaced by another folder"
        if self._top.resolve() != Path(os.path.commonpath(self.folders)):
            return f"now a link to {self._top.resolve()}"
        # deleted and made again, its inode number reused: the observer stopped its watch
        if self.observer.is_alive() and not all(e.is_alive() for e in self.observer.emitters):
            return "deleted and made again"
        return None

    def rewatch(self) -> None:
        """Watch the inbox as it is now and list it again (what came meanwhile is taken)."""
        self.observer.unschedule_all()
        self._watched = self._schedule()
        self.request_rescan()

    def start(self) -> None:
        self.observer.start()

    def stop(self) -> None:
        self.observer.stop()
        self.observer.join(timeout=5)

    def offer(self, path: Path) -> None:
        """From the observer thread: a path that may be a complete record."""
        if is_record_name(path.name) and path.parent.resolve() in self.folders:
            with self._lock:
                self._ready.add(path)
            self.wake.set()

    def request_rescan(self) -> None:
        with self._lock:
            self._rescan = True
        self.wake.set()

    def take(self) -> list[Path]:
        """The ready paths (all record files after a rescan), and forget them."""
        with self._lock:
            ready, self._ready = self._ready, set()
            rescan, self._rescan = self._rescan, False
            self.wake.clear()
        if rescan:
            for folder in self.folders:
                try:
                    ready.update(p for p in folder.iterdir() if is_record_name(p.name))
                except OSError:  # gone or replaced (`lost`): listed again once it is back
                    with self._lock:
                        self._rescan = True
        return sorted(ready)

    def wait(self, timeout: float) -> bool:
        return self.wake.wait(timeout)
