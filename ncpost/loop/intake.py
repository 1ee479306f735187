"""The inbox as the loop takes it: ready paths from the watcher, read into records, process
events and bad files, in part order; files that may still be being written wait."""

from __future__ import annotations

import hashlib
import math
import os
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from ncpost.errors import BadInput
from ncpost.loop.config import ServiceConfig
from ncpost.loop.event_intake import EventFile, load_event
from ncpost.loop.inbox import RefusedEntry, read_record_file, refused, shown, state_trouble
from ncpost.loop.log import EventLog
from ncpost.loop.records import BadFile, BadRecord, Record, read_inbox_record
from ncpost.loop.watcher import InboxWatcher
from ncpost.process_events import is_event_record

Item = Record | EventFile | BadFile


def batch_order(item: Item, queue: int) -> float:
    """Part order; an event after the reading whose decision set its part's program; a bad
    file whose part is unknown first, so that a gap it leaves is told (ncpost.loop.decide)."""
    if isinstance(item, EventFile):
        return item.order(queue)
    return -math.inf if item.part is None else item.part


class Intake:
    """Paths the watcher reported (and those deferred), read once each."""

    def __init__(self, config: ServiceConfig, log: EventLog,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.profile = config.profile
        self.log = log
        self.clock = clock
        # a bad file's identity (inode, size, mtime) when first seen, on `clock`: how long it
        # has been left alone, whatever the wall clock and its mtime say
        self._first_seen: dict[Path, tuple[tuple[int, int, int], float]] = {}
        svc = self.profile.service
        self.watcher = InboxWatcher([config.inbox, config.inbox / "rejected"],
                                    polling=svc.observer == "polling",
                                    poll_interval=svc.poll_interval)
        self._deferred: set[Path] = set()
        self._stuck: set[Path] = set()  # inbox entries not even quarantinable: left alone

    def take(self) -> set[Path]:
        """What is ready now: new paths and those deferred before."""
        paths = set(self.watcher.take()) | self._deferred
        self._deferred = set()
        return paths

    def defer(self, paths: Iterable[Path]) -> None:
        """Looked at again at the next turn."""
        self._deferred |= set(paths)

    def give_up(self, path: Path, exc: Exception) -> None:
        """An entry that could not even be quarantined: left where it is by this run."""
        self._stuck.add(path)
        self.log("record_stuck", record=shown(path.name), detail=f"{type(exc).__name__}: {exc}")

    def load_all(self, paths: Iterable[Path]) -> list[Item]:
        """The inputs among `paths`, in the order they are applied."""
        loaded = [item for item in map(self._load_safely, paths) if item is not None]
        queue = self.profile.process.queue
        loaded.sort(key=lambda r: (batch_order(r, queue), r.path.name))
        return loaded

    def _load_safely(self, path: Path) -> Item | None:
        if path in self._stuck:
            return None
        try:
            return self.load(path)
        except Exception as exc:
            if state_trouble(exc) is not None:
                raise
            why = f"cannot be read: {type(exc).__name__}: {exc}"
            try:
                return BadFile(path, refused(path, os.lstat(path), why).identity, why,
                               whole=False)
            except FileNotFoundError:
                return None

    def load(self, path: Path) -> Item | None:
        """The input in `path`; None if it is gone, or may still be being written."""
        try:
            data = read_record_file(path)
        except FileNotFoundError:
            return None  # already archived
        except RefusedEntry as exc:  # never opened again: moved aside as it is
            return BadFile(path, exc.identity, exc.why, whole=False)
        except OSError as exc:  # not readable (perhaps not yet: its writer may still chmod it)
            why = f"cannot be read: {exc.strerror or exc}"
            bad = BadFile(path, refused(path, os.lstat(path), why).identity, why, whole=False)
            return self._when_settled(path, bad)
        try:
            if is_event_record(data):
                try:
                    return load_event(data, path, self.profile.feature_names)
                except BadInput as exc:
                    raise BadRecord(exc.one_line()) from None
            return read_inbox_record(data, path, rejected_folder=path.parent.name == "rejected",
                                     features=self.profile.feature_names)
        except BadRecord as exc:
            bad = BadFile(path, hashlib.sha256(data).hexdigest(), str(exc), exc.part)
            return self._when_settled(path, bad)

    def _when_settled(self, path: Path, bad: BadFile) -> BadFile | None:
        """`bad` once the file has been left alone for `service.settle` s; until then it may
        still be being written, and is looked at again later."""
        settle = self.profile.service.settle
        if self.profile.service.observer == "polling":
            settle += 2 * self.profile.service.poll_interval
        try:
            st = os.lstat(path)
        except FileNotFoundError:
            self._first_seen.pop(path, None)
            return None
        identity = (st.st_ino, st.st_size, st.st_mtime_ns)
        seen = self._first_seen.get(path)
        if seen is None or seen[0] != identity:
            seen = self._first_seen[path] = (identity, self.clock())
        # Left alone long enough by the wall clock, or by this process's own clock: an mtime
        # ahead of the wall clock (the clock stepped back, a share's server clock ahead) would
        # keep it "young" until the wall clock caught up (an hour for an hour's step).
        wall_age = time.time() - st.st_mtime
        if wall_age < settle and self.clock() - seen[1] < settle:
            self._deferred.add(path)
            return None
        del self._first_seen[path]
        return bad
