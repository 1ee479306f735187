"""A state folder that takes no write (disk full, read-only, I/O error, database locked): the
loop alarms and waits with backoff instead of ending, and every record stays in the inbox."""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ncpost.loop.alarms import AlarmKind, clear_alarms, raise_alarm
from ncpost.loop.drop import Transaction
from ncpost.loop.inbox import state_trouble
from ncpost.loop.store import NewAlarm, Store, now


@dataclass(frozen=True)
class Blocked:
    """The state folder took no write: since when, why, and when to try again."""

    why: str
    since: str
    retry_at: float  # on the service's clock
    backoff: float


class StateGuard:
    """Runs the loop's steps; one that meets state trouble leaves the loop blocked, retried
    with `drop_retry_min` doubling to `drop_retry_max`."""

    def __init__(self, state: Path, svc: Any, store: Store, transaction: Transaction,
                 alarm: Callable[[AlarmKind, str, int | None], NewAlarm],
                 log: Callable[..., None], clock: Callable[[], float]) -> None:
        self.state = state
        self.svc = svc
        self.store = store
        self.transaction = transaction
        self.alarm = alarm
        self.log = log
        self.clock = clock
        self.blocked: Blocked | None = None

    def run(self, step: Callable[..., object], *args: Any, **kwargs: Any) -> bool:
        """Run one step; False if the state folder could not be written (then blocked)."""
        try:
            step(*args, **kwargs)
        except Exception as exc:
            why = state_trouble(exc)
            if why is None:
                raise
            self._failed(why)
            return False
        return True

    def waiting(self) -> bool:
        """Blocked, and not yet time to try again."""
        return self.blocked is not None and self.clock() < self.blocked.retry_at

    def retry_at(self) -> float | None:
        return None if self.blocked is None else self.blocked.retry_at

    def _failed(self, why: str) -> None:
        before = self.blocked
        backoff = (self.svc.drop_retry_min if before is None
                   else min(2 * before.backoff, self.svc.drop_retry_max))
        since = now() if before is None else before.since
        self.blocked = Blocked(why, since, self.clock() + backoff, backoff)
        self.log("state_unwritable", state=str(self.state), detail=why, since=since,
                 retry_in=backoff)
        if before is None:  # into the store too, if there happens to be room for that much
            with contextlib.suppress(Exception):
                self.transaction(lambda: list(raise_alarm(self.store, self._alarm())))

    def _alarm(self) -> NewAlarm:
        assert self.blocked is not None
        return self.alarm(AlarmKind.STATE_UNWRITABLE, f"{self.state}: {self.blocked.why}; "
                          f"records wait in the inbox (since {self.blocked.since})", None)

    def recovered(self) -> None:
        """A write after the trouble went through: raise (if it could not be stored then) and
        clear the alarm, in one more write that must go through too."""
        self.transaction(lambda: [*raise_alarm(self.store, self._alarm()),
                                  *clear_alarms(self.store, [AlarmKind.STATE_UNWRITABLE])])
        assert self.blocked is not None
        self.log("state_writable", state=str(self.state), since=self.blocked.since)
        self.blocked = None
