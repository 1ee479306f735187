"""A law that asks for re-measures (registered by the tests that use it) and the service in
this process with it."""

from __future__ import annotations

from pathlib import Path

from ncpost.laws.smtilc import SMTILC
from support.service import InProcessService


class Screening(SMTILC):
    """The paper's law, asking for a re-measure of any reading more than 6 um off target."""

    name = "test_screening"

    def _screen(self, measured: float, error: float, applied: float) -> str | None:
        return f"|E|={abs(error):.4f} looks like a chip on the part" if abs(error) > 0.006 else None


class Running(InProcessService):
    def __init__(self, root: Path, remeasure=None) -> None:
        super().__init__(root, law=Screening.name, remeasure=remeasure,
                         service={"remeasure_timeout": 2.0})
