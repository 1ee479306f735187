"""The shared shape of every learning law: dead band, change limit, absolute limit, state as JSON.

The dead band is the profile's `law.e_lim` unless a law documents its own (`dead_band()`);
the machine's limits below are the same for every law.

A law works in units of the measured dimension. It is told each measured part and the
compensation that part was ground with, and answers with the compensation for the next program.
Everything a machine can actually do with that number (the X resolution, the per-part change
limit, the absolute limit) is applied here once, so every law obeys the same guarantees.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from decimal import ROUND_HALF_EVEN, Decimal
from typing import Any, ClassVar

from ncpost.errors import BadInput
from ncpost.laws.params import Param, check_params
from ncpost.numbers import dec  # re-exported: `from ncpost.laws.base import dec` still works
from ncpost.process_events import EventKind

ACTIONS = ("hold", "compensate", "limit", "remeasure", "alarm")


@dataclass(frozen=True)
class Settings:
    """What every law shares, taken from the machine profile."""

    desired: float = 9.435
    e_lim: float = 0.003
    c_max: float = 0.01
    com_limit: float = 0.05
    axis_per_dimension: float = 0.5
    resolution: float = 0.0001
    tolerance: float = 0.005

    def counts(self, com: float) -> int:
        """Compensation as a whole number of X resolution steps (what the machine can do)."""
        steps = dec(com) * dec(self.axis_per_dimension) / dec(self.resolution)
        return int(steps.to_integral_value(rounding=ROUND_HALF_EVEN))

    def com_of(self, counts: int) -> float:
        return float(Decimal(counts) * dec(self.resolution) / dec(self.axis_per_dimension))

    def offset_of(self, counts: int) -> Decimal:
        return Decimal(counts) * dec(self.resolution)

    def max_counts(self, limit: float) -> int:
        steps = dec(limit) * abs(dec(self.axis_per_dimension)) / dec(self.resolution)
        return int(steps.to_integral_value(rounding="ROUND_FLOOR"))

    def beyond_com_limit(self, counts: int) -> bool:
        """A program of `counts` X steps would pass com_limit (the machine's absolute bound)."""
        return abs(counts) > self.max_counts(self.com_limit)


@dataclass(frozen=True)
class EventOutcome:
    """What the law made of a process event: the compensation for the next program."""

    kind: EventKind
    part: int | None
    compensation_next: float
    action: str
    reason: str


@dataclass(frozen=True)
class Decision:
    """What the law decided after one measured part."""

    measured: float
    error: float
    applied: float
    compensation_next: float
    action: str
    reason: str
    part: int | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class Law:
    """Base of all laws. Subclasses set `name`, `PARAMS` and implement `_propose`."""

    name: ClassVar[str] = "base"
    # parameter name -> its declaration (default, meaning, bounds): the one place it is checked
    PARAMS: ClassVar[dict[str, Param]] = {}
    # Names of the subclass's own state attributes, saved and restored with the state.
    STATE: ClassVar[tuple[str, ...]] = ()

    def __init__(self, settings: Settings | None = None, **params: float) -> None:
        self.settings = settings or Settings()
        self.params: dict[str, float] = check_params(self.name, self.PARAMS, params)
        self.current = 0.0
        self.parts_seen = 0
        # the number of the part being learned from, when the caller gives it
        self.part_now: int | None = None
        self.reset_state()

    # --- what subclasses provide -------------------------------------------------
    def reset_state(self) -> None:
        """Set the subclass's own state to its starting values."""

    def _propose(self, measured: float, error: float, applied: float) -> tuple[float, str]:
        """Observe one part (updating own state) and propose the next compensation."""
        raise NotImplementedError

    def _screen(self, measured: float, error: float, applied: float) -> str | None:
        """Return a reason to ask for a re-measure before learning, or None. Must not mutate."""
        return None

    def dead_band(self) -> float:
        """|E| up to this holds the program: the profile's e_lim, unless the law documents a
        band of its own (nullband's null_band, robust's dead_band)."""
        return self.settings.e_lim

    def _in_dead_band(self, error: Decimal) -> bool:
        return abs(error) <= dec(self.dead_band())

    # --- the public interface ----------------------------------------------------
    def update(
        self,
        measured: float,
        applied: float | None = None,
        *,
        part: int | None = None,
        remeasured: bool = False,
    ) -> Decision:
        """Feed one measurement; get the compensation for the next program.

        `applied` is the compensation the measured part was ground with (defaults to the last
        one this law issued, which is right when no parts wait between grinder and gauge).
        """
        if not math.isfinite(measured):
            raise BadInput(f"measured value {measured!r} is not a finite number")
        if applied is None:
            applied = self.current
        self.part_now = part
        s = self.settings
        error_exact = dec(s.desired) - dec(measured)
        error = float(error_exact)
        # The program running now is the last one this law issued; with parts in the queue it
        # is newer than the measured part's. Holding keeps it and c_max limits the change from
        # it, so the program never changes inside the dead band, whatever the queue.
        running = self.current if self.parts_seen else applied
        if not remeasured:
            why = self._screen(measured, error, applied)
            if why is not None:
                return Decision(measured, error, applied, running, "remeasure", why, part)
        proposal, reason = self._propose(measured, error, applied)
        self.parts_seen += 1
        if self._in_dead_band(error_exact):
            action, counts = "hold", s.counts(running)
            reason = f"|E|={abs(error_exact)} within dead band {self.dead_band()}"
        else:
            action, counts, reason = self._limited(proposal, reason, running)
        next_com = s.com_of(counts)
        self.current = next_com
        return Decision(measured, error, applied, next_com, action, reason, part)

    def event(self, kind: EventKind | str, part: int | None = None) -> EventOutcome:
        """Be told that `kind` happened before part `part` was ground (None: before the next).

        The answer is the compensation for the next program: the one running unless the law
        uses events, through the same limits as `update`.
        """
        kind = EventKind(kind)
        running = self.current
        proposed = self._on_event(kind, part)
        if proposed is None:
            return EventOutcome(kind, part, running, "hold", f"{self.name} ignores events")
        action, counts, reason = self._limited(*proposed, running)
        self.current = self.settings.com_of(counts)
        return EventOutcome(kind, part, self.current, action, reason)

    def _on_event(self, kind: EventKind, part: int | None) -> tuple[float, str] | None:
        """Use an event (updating own state) and propose the next compensation, or None to
        ignore it, as the peers do."""
        return None

    def _limited(self, proposal: float, reason: str, running: float) -> tuple[str, int, str]:
        """The machine's limits on a proposal: c_max from the running program, com_limit."""
        s = self.settings
        running_counts = s.counts(running)
        if not math.isfinite(proposal):
            return "alarm", running_counts, f"{reason}; no update, holding"
        action, counts = "compensate", s.counts(proposal)
        step = s.max_counts(s.c_max)
        if abs(counts - running_counts) > step:
            counts = running_counts + (step if counts > running_counts else -step)
            action = "limit"
            reason = f"{reason}; change limited to c_max {s.c_max}"
        if s.beyond_com_limit(counts):
            return ("alarm", running_counts,
                    f"compensation would pass com_limit {s.com_limit}; holding")
        return action, counts, reason

    # --- state --------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """Everything needed to continue bit for bit; plain JSON types only."""
        return {
            "law": self.name,
            "settings": asdict(self.settings),
            "params": dict(self.params),
            "current": self.current,
            "parts_seen": self.parts_seen,
            "own": {key: getattr(self, key) for key in self.STATE},
        }

    def restore(self, state: dict[str, Any]) -> None:
        if state.get("law") != self.name:
            raise BadInput(f"state is for law '{state.get('law')}', not '{self.name}'")
        self.current = float(state["current"])
        self.parts_seen = int(state["parts_seen"])
        own = state["own"]
        for key in self.STATE:
            if key not in own:
                continue  # saved before the key existed: its starting value (reset_state)
            value = own[key]
            setattr(self, key, list(value) if isinstance(value, list) else value)
