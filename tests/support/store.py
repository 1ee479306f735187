"""Rows for store tests (a reading, a decision), shared by the store and outbox tests."""

from __future__ import annotations

from decimal import Decimal

from ncpost.loop.store import NewDecision, Reading


def reading(name: str, part: int, dim: str = "9.4362") -> Reading:
    return Reading(name, f"sha-{name}", part, Decimal(dim), "applied", unit="mm",
                   gauge="MT60K-1", measured_at="2026-12-14T10:31:02.120Z",
                   raw=f"+      {dim}  =A")


def decision(part: int, com: float, offset: str, *, final: bool = True) -> NewDecision:
    return NewDecision(part=part, final=final, measured=9.4362, error=-0.0012, applied=0.0,
                       compensation_next=com, offset_next=Decimal(offset), action="compensate",
                       reason="Eq. 27", law_state={"law": "smtilc", "current": com},
                       in_force=0.0, oot_run=0, drop_status="pending")
