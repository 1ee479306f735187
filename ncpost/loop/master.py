"""The master program as the service may use it: complete, settled, rendered from checked bytes.

A master copied in place (a slow copy onto a share) is, for a while, any prefix of itself, and
every prefix parses. So a master is used only when
1. it is complete: its dialect's program end is its last block (gcode/program_end.py);
2. it has settled: the same content for `service.master_settle` seconds, by this process's
   clock (a share's timestamps come from another clock; at the first look the file's own
   ctime/mtime say how old the content is, bounded by this process's earlier looks);
3. it is still the same after rendering: the program is rendered from the bytes that were
   checked (never read again from the file), and the file is read once more before the program
   is published.
Otherwise the program in the job folder stays and the service alarms (see service.py).
"""

from __future__ import annotations

import hashlib
import io
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path
from typing import TYPE_CHECKING

from ncpost.errors import BadInput
from ncpost.gcode import ENCODING, ERRORS, rewrite_feature_lines, rewrite_lines
from ncpost.gcode.plan import build_plan
from ncpost.gcode.program_end import missing_end

if TYPE_CHECKING:
    from ncpost.gcode.plan import Plan, PlanCache
    from ncpost.profile import Profile


class MasterRefused(Exception):
    """The master could not be read, is incomplete, or the rewriter refused it."""


class MasterUnsettled(Exception):
    """The master is changing (being copied?): look again in `wait` seconds."""

    def __init__(self, why: str, wait: float) -> None:
        super().__init__(why)
        self.wait = wait


@dataclass(frozen=True, eq=False)  # a plan holds arrays: no value equality
class MasterCopy:
    """The master's bytes as read and checked once; programs are rendered from these."""

    path: Path
    data: bytes
    sha256: str
    plan: Plan | None
    stat: tuple[int, ...] | None = None  # the file's identity when read, if it was still

    def text(self) -> io.StringIO:
        return io.StringIO(self.data.decode(ENCODING, ERRORS), newline="")

    def unchanged(self) -> bool:
        """The file still holds these bytes (the re-check after rendering): read again unless
        its identity (inode, size, mtime, ctime: any write changes the ctime) is the one read
        and old enough that a write in the same timestamp tick cannot hide."""
        try:
            if self.stat is not None and _trusted(self.stat, os.stat(self.path)):
                return True
            return hashlib.sha256(self.path.read_bytes()).hexdigest() == self.sha256
        except OSError:
            return False


def read_master(path: Path) -> tuple[bytes, os.stat_result | None]:
    """The master's bytes and its stat, None if it was written to during the read."""
    try:
        before = os.stat(path)
        data = path.read_bytes()
        after = os.stat(path)
    except OSError as exc:
        raise MasterRefused(f"{path}: cannot read master: {exc.strerror or exc}") from None
    if _identity(before) != _identity(after):
        return data, None
    return data, after


def complete_copy(profile: Profile, path: Path, data: bytes, plan: Plan | None,
                  sha256: str | None = None) -> MasterCopy:
    """A copy of bytes read from `path`, refused when the program end is not there."""
    why = missing_end(profile.nc.dialect, data)
    if why is not None:
        raise MasterRefused(f"{path}: {why}")
    return MasterCopy(path, data, sha256 or hashlib.sha256(data).hexdigest(), plan)


def master_file(profile: Profile, path: Path, plans: PlanCache | None = None) -> MasterCopy:
    """The master file as it is now, checked complete (no settling: for tools and tests; the
    service goes through its MasterWatch). `plans` keeps its plan between calls."""
    data, _ = read_master(path)
    try:
        plan = plans.plan(profile, path) if plans is not None else None
    except OSError as exc:
        raise MasterRefused(f"{path}: cannot read master: {exc.strerror or exc}") from None
    return complete_copy(profile, path, data, plan)


def refusal(profile: Profile, copy: MasterCopy) -> str | None:
    """Why the rewriter refuses the master (at any offset), or None."""
    if copy.plan is not None:
        return None if copy.plan.refusal is None else copy.plan.refusal.one_line()
    try:
        if profile.has_features:  # its markers too: a section for every program feature
            lines = rewrite_feature_lines(copy.text(), dict.fromkeys(program_features(profile),
                                                                     Decimal(0)),
                                          profile, source=str(copy.path))
        else:
            lines = rewrite_lines(copy.text(), Decimal(0), profile, source=str(copy.path))
        for _ in lines:
            pass
    except BadInput as exc:
        return exc.one_line()
    return None


def program_features(profile: Profile) -> tuple[str, ...]:
    """The features whose output is the program: each has a section of the master."""
    from ncpost.outputs import OutputKind

    return tuple(f.name for f in profile.features if f.output.kind == OutputKind.PROGRAM)


def program_carries(profile: Profile) -> tuple[str, ...] | None:
    """The features whose decisions the job-folder program carries: None (every one) unless
    some feature has an output of its own (a tool offset, an offset program)."""
    carried = program_features(profile)
    return None if len(carried) == len(profile.features) else carried


def _identity(st: os.stat_result) -> tuple[int, ...]:
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


_RACY_NS = 2_000_000_000  # a file changed this recently may change again within its ctime tick


def _trusted(known: tuple[int, ...], now: os.stat_result) -> bool:
    """`now` is the file as it was when `known` was taken, and old enough to vouch for it."""
    return _identity(now) == known and time.time_ns() - max(known[3], known[4]) >= _RACY_NS


class MasterWatch:
    """One master file, looked at on every drop; its plan kept while its content stays."""

    def __init__(self, path: Path, settle: float, *,
                 clock: Callable[[], float] = time.monotonic,
                 wall: Callable[[], float] = time.time) -> None:
        self.path = path
        self.settle = settle
        self.clock = clock
        self.wall = wall
        self._sha: str | None = None
        self._since = 0.0  # by `clock`: the content has been the same at least since then
        self._looked: float | None = None  # by `clock`: the last look
        self._plan_key: tuple[str, ...] | None = None
        self._plan: Plan | None = None
        self._last: MasterCopy | None = None  # the last good copy
        self.builds = 0  # plans built (for tests and the log)

    def copy(self, profile: Profile) -> MasterCopy:
        """The master, complete and settled; MasterUnsettled or MasterRefused otherwise."""
        last = self._last
        try:
            same = last is not None and last.stat is not None and _trusted(last.stat,
                                                                           os.stat(self.path))
        except OSError as exc:
            raise MasterRefused(f"{self.path}: cannot read master: {exc.strerror or exc}"
                                ) from None
        if same and last is not None:  # unchanged since the last good copy: not read again
            self._looked = self.clock()
            return last
        data, stat = read_master(self.path)
        self.observe(data, stat)
        waited = self.clock() - self._since
        if waited < self.settle:
            raise MasterUnsettled(
                f"{self.path}: the master changed {max(waited, 0):.1f} s ago: waiting until it "
                f"has stayed the same for {self.settle} s (service.master_settle)",
                self.settle - waited)
        copy = complete_copy(profile, self.path, data, None, self._sha)
        identity = None if stat is None else _identity(stat)
        self._last = MasterCopy(copy.path, data, copy.sha256, self._plan_of(profile, copy),
                                identity)
        return self._last

    def observe(self, data: bytes, stat: os.stat_result | None) -> None:
        """Note the content seen now; a new content restarts the settle interval."""
        now = self.clock()
        sha = hashlib.sha256(data).hexdigest()
        if sha != self._sha:
            since = now
            if stat is not None:  # the file's own age, never before our last look
                age = self.wall() - max(stat.st_mtime_ns, stat.st_ctime_ns) / 1e9
                since = now - max(age, 0.0)
            if self._looked is not None:
                since = max(since, self._looked)
            self._sha, self._since = sha, since
        self._looked = now

    def _plan_of(self, profile: Profile, copy: MasterCopy) -> Plan | None:
        if profile.has_features:  # sections: streamed (rewrite_feature_lines) every time
            return None
        key = (copy.sha256, profile.nc.model_dump_json(), profile.process.unit, str(self.path))
        if key != self._plan_key:
            self._plan = build_plan(copy.data, profile, source=str(self.path))
            self._plan_key = key
            self.builds += 1
        return self._plan
