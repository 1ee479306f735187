"""The decision core in-process: a Decider on a MemoryHistory, fed readings as the service's
loop feeds them (ncpost.loop.service.Service._handle), without files, threads or a clock."""

from __future__ import annotations

from dataclasses import dataclass, field
from decimal import Decimal
from typing import Any

from ncpost.gauge.plausibility import implausible
from ncpost.laws import dec, make_law
from ncpost.loop.decide import Decider, Outcome, Policy, committed_law_state
from ncpost.loop.history import MemoryHistory
from ncpost.loop.store import DecisionRow
from ncpost.profile import Profile, profile_from_dict

FAULT = "fault: the counter sent a '?' fault record"


def core_profile(*, process: dict[str, Any] | None = None,
                 service: dict[str, Any] | None = None, law: str = "smtilc",
                 law_params: dict[str, Any] | None = None) -> Profile:
    """The service tests' profile (tests/support/service.py), as a value."""
    return profile_from_dict({
        "process": {"desired": 9.435, "tolerance": 0.005, "queue": 0, **(process or {})},
        "law": {"name": law, **(law_params or {})},
        "nc": {"dialect": "fanuc", "program_name": "O1234", "extension": ".nc"},
        "service": {"hold_on": [], **(service or {})},
    })


def closed_loop(profile: Profile, values: list[Decimal], queue: int,
                missing: set[int]) -> list[tuple[int, float, str, float]]:
    """The loop as the machine runs it, with the law alone: the program made after the
    decision on part k grinds part k+1+Q on; a part with no reading gets no decision, so it
    drops no program and the one before stays in the job folder.
    (part, applied, action, compensation_next) per decision."""
    law = make_law(profile)
    made_for: dict[int, float] = {}
    in_folder = 0.0
    rows = []
    for k, value in enumerate(values, start=1):
        in_folder = made_for.get(k, in_folder)
        if k in missing:
            continue
        decision = law.update(float(value + dec(in_folder)), in_folder, part=k)
        assert decision.action != "remeasure"
        rows.append((k, in_folder, decision.action, decision.compensation_next))
        made_for[k + 1 + queue] = decision.compensation_next
    return rows


@dataclass
class Core:
    """One feature's decisions in memory. `asked` lists the parts it asked to re-measure."""

    profile: Profile
    can_remeasure: bool = False
    history: MemoryHistory = field(default_factory=MemoryHistory)
    outcomes: list[Outcome] = field(default_factory=list)
    asked: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.decider = Decider(Policy.of(self.profile, "state",
                                         can_remeasure=self.can_remeasure))

    def law_state(self) -> dict[str, Any]:
        return committed_law_state(self.history, make_law(self.profile).state())

    def read(self, part: int, dimension: Decimal | str | None, *,
             rejected: str | None = None, name: str | None = None) -> Outcome:
        """A record of `part` as the loop takes it: rejected or implausible, a pending
        re-measure of another part settled first, then decided and committed."""
        name = name or f"{part:06d}.json"
        value = None if dimension is None else Decimal(dimension)
        why = rejected
        if why is None:
            assert value is not None
            why = implausible(value, self.profile.process.unit, self.profile)
        if why is not None:
            return self._commit(self.decider.rejected(name, part, why), part, value)
        assert value is not None
        if self.decider.pending_other(self.history, part):
            self.no_remeasure()
        outcome = self.decider.reading(self.history, self.law_state(), name, part, value)
        if outcome.remeasure is not None:
            self.asked.append(outcome.remeasure)
        return self._commit(outcome, part, value)

    def bad(self, why: str, part: int | None = None, name: str = "bad.json") -> Outcome:
        return self._commit(self.decider.bad(name, why, part), part, None)

    def no_remeasure(self) -> Outcome | None:
        outcome = self.decider.no_remeasure(self.history, self.law_state())
        return None if outcome is None else self._commit(outcome, None, None)

    def _commit(self, outcome: Outcome, part: int | None, value: Decimal | None) -> Outcome:
        self.history.commit(outcome, part, value)
        self.outcomes.append(outcome)
        return outcome

    # --- what a test looks at -------------------------------------------------------------
    def final(self) -> list[DecisionRow]:
        return [d for d in self.history.decisions if d.final]

    def alarms(self) -> list[tuple[str, int | None, str]]:
        return [(a.kind, a.part, a.message) for a in self.history.alarms]

    def events(self, kind: type) -> list[Any]:
        return [e for o in self.outcomes for e in o.events if isinstance(e, kind)]
