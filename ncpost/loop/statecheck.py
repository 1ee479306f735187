"""Does the state folder belong to the program in the job folder? Checked at every start.

A zero-length or missing `ncpost.db`, a missing state folder, a database from another machine or
an older backup: the service would start from compensation 0 and pair the next part with it,
although it was ground with the program in the job folder (its header says `COM=0.0168`). So
a start that finds a program with an ncpost header that no decision of this state explains
alarms (`state_mismatch`, holding) and waits for the operator:

- `ncpost state adopt --state DIR`: the header's COM is the compensation in force; the law
  goes on from it (its own learned state starts afresh);
- `ncpost state reset --state DIR`: start from 0; the service at once drops the master with no
  shift, so the job folder agrees with the state again.

Either is a baseline (meta key `baseline`): it stands for every decision up to the newest one
at the time (`after_decision`), until decisions after it take over.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from decimal import Decimal
from pathlib import Path
from typing import Any, Literal

from ncpost.errors import BadInput
from ncpost.loop.alarms import AlarmKind
from ncpost.loop.store import DB_NAME, Alarm, Store, now

_HEADER = re.compile(rb"NCPOST PART=(\d{1,18}) COM=([-+]?\d{1,6}(?:\.\d{1,18})?) "
                     rb"OFFSET=([-+]?\d{1,6}(?:\.\d{1,18})?) LAW=([A-Za-z0-9_.+-]{1,40})"
                     rb"(?: FEATURE=([A-Za-z0-9_-]{1,32}))?")
_HEAD_BYTES = 65536  # the header sits after the program start, in the first lines


@dataclass(frozen=True)
class JobProgram:
    """The program in the job folder, as its ncpost header describes it."""

    path: str
    sha256: str
    part: int
    com: Decimal
    law: str
    # with features: each feature's PART and COM from its own header line (COM as text)
    coms: tuple[tuple[str, int, str], ...] = ()

    def of(self, feature: str) -> tuple[int, Decimal]:
        """PART and COM of `feature`'s header line (the first line's without features)."""
        return next(((p, Decimal(c)) for name, p, c in self.coms if name == feature),
                    (self.part, self.com))


@dataclass(frozen=True)
class Baseline:
    """The compensation in force set by an operator (adopt or reset)."""

    after_decision: int  # decisions up to this id are older than the baseline
    com: float
    law_state: dict[str, Any]
    part: int  # the header PART of the program it stands for
    source: Literal["adopt", "reset"]
    program_sha256: str | None  # adopt: the program it took; reset: the one it dropped
    at: str

    def covers(self, decision_id: int | None) -> bool:
        """The baseline is newer than this decision (None: no decision at all)."""
        return decision_id is None or decision_id <= self.after_decision


def fresh_state(state: Path) -> str | None:
    """Before the store is opened: why it will be a new, empty store, or None."""
    if not state.exists():
        return f"the state folder {state} did not exist"
    db = state / DB_NAME
    if not db.exists():
        return f"{db} did not exist"
    if db.stat().st_size == 0:
        return f"{db} was empty (0 bytes)"
    return None


def job_program(path: Path) -> JobProgram | None:
    """The job folder's program, if it is there and carries an ncpost header."""
    try:
        data = path.read_bytes()
    except (FileNotFoundError, IsADirectoryError):
        return None
    lines = list(_HEADER.finditer(data[:_HEAD_BYTES]))
    if not lines:
        return None
    part, com, _offset, law, _feature = (g.decode("ascii") if g else g
                                         for g in lines[0].groups())
    coms = tuple((m.group(5).decode("ascii"), int(m.group(1)), m.group(2).decode("ascii"))
                 for m in lines if m.group(5))
    return JobProgram(str(path), hashlib.sha256(data).hexdigest(), int(part), Decimal(com), law,
                      coms)


def baseline(store: Store) -> Baseline | None:
    found = store.meta("baseline")
    return Baseline(**found) if found else None


def disagreement(store: Store, program: JobProgram, queue: int,
                 features: Sequence[str] | None = None) -> str | None:
    """Why the state does not explain `program`, or None when it does.

    Explained by the newest dropped decision, by any final decision after it (a crash between
    the drop and its commit), or by the baseline; by the program's sha256 or by its header's
    PART and COM. `features`: those the program carries (None: every one), when others have
    outputs of their own."""
    base = baseline(store)
    if base is not None and base.program_sha256 == program.sha256:
        return None
    dropped = store.latest_dropped(features=features)
    candidates = [d for d in store.final_decisions_from(dropped.id if dropped else 0)
                  if features is None or d.feature in features]
    for d in candidates:
        if d.program_sha256 == program.sha256:
            return None
        part, com = program.of(d.feature)
        if d.part + 1 + queue == part and _same(d.compensation_next, com):
            return None
    if (base is not None and base.part == program.part and _same(base.com, program.com)
            and base.covers(dropped.id if dropped else None)):
        return None
    if dropped is None and base is None:
        return "the state has no decision at all"
    last = candidates[-1] if candidates else dropped
    assert last is not None
    return (f"the state's last decision is part {last.part} with COM="
            f"{_text(last.compensation_next)} (program for part {last.part + 1 + queue})")


def _same(com: float, text: Decimal) -> bool:
    return Decimal(repr(com)) == text


def _text(com: float) -> str:
    return format(Decimal(repr(com)), "f")


def adopt_refusal(program: JobProgram, com_limits: dict[str, float]) -> str | None:
    """Why the header's COM cannot be taken as the compensation in force: beyond its feature's
    law.com_limit (a hand-edited or foreign header), which no program of ncpost ever carries;
    the service would drop programs with that shift. None: it can."""
    first = next(iter(com_limits))
    coms = [(name, Decimal(com)) for name, _, com in program.coms] or [(first, program.com)]
    for name, com in coms:
        limit = com_limits.get(name)
        if limit is not None and abs(com) > Decimal(repr(limit)):
            where = "" if not program.coms else f" of feature {name}"
            return (f"the header's COM={format(com, 'f')}{where} is beyond this profile's "
                    f"law.com_limit {limit}")
    return None


def record_mismatch(store: Store, program: JobProgram, fresh_law: dict[str, Any],
                    refusal: str | None = None) -> None:
    """Inside a transaction: what adopt or reset will need, kept until one of them runs;
    `refusal`: why adopt may not take this program's COM (adopt_refusal)."""
    adopted_law = {**fresh_law, "current": float(program.com)}
    store.set_meta("mismatch", {**_plain(program), "adopt_law": adopted_law,
                                "reset_law": fresh_law, "adopt_refused": refusal})


def _plain(program: JobProgram) -> dict[str, Any]:
    values = asdict(program)
    values["com"] = format(program.com, "f")
    return values


def settle(store: Store, action: Literal["adopt", "reset"], note: str | None = None
           ) -> tuple[Baseline, list[Alarm]]:
    """`ncpost state adopt|reset`: set the baseline and release the state_mismatch alarm."""
    with store.transaction():
        found = store.meta("mismatch")
        if found is None:
            raise BadInput("no state mismatch to settle here: `ncpost serve` raises one when "
                           "the job folder's program does not match the state", source=store.path)
        adopt = action == "adopt"
        if adopt and found.get("adopt_refused"):
            raise BadInput(f"cannot adopt: {found['adopt_refused']}; `ncpost state reset` "
                           "starts from 0 (the service drops the master without shift)",
                           source=store.path)
        base = Baseline(
            after_decision=store.latest_decision_id(),
            com=float(Decimal(found["com"])) if adopt else 0.0,
            law_state=found["adopt_law"] if adopt else found["reset_law"],
            part=int(found["part"]), source=action,
            program_sha256=found["sha256"] if adopt else None, at=now())
        store.set_meta("baseline", asdict(base))
        store.delete_meta("mismatch")
        # programs of the state that did not match are never dropped now
        store.supersede_pending(base.after_decision + 1)
        released = store.release(AlarmKind.STATE_MISMATCH, note)
    return base, released


def set_reset_program(store: Store, sha256: str) -> None:
    """Inside a transaction: the reset's program (no shift) is in the job folder."""
    found = store.meta("baseline")
    store.set_meta("baseline", {**found, "program_sha256": sha256})
