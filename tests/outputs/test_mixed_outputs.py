"""A profile whose features have different outputs: od1 and od2 in the rewritten program, od3
in an offset program of its own (the service in-process, real store, watcher and files)."""

from __future__ import annotations

import io
import re
from decimal import Decimal
from pathlib import Path

import pytest
from support.features import MASTER, record, shaft_profile
from support.service import Intake, write_record

from ncpost.loop.config import resolve_config
from ncpost.loop.log import EventLog
from ncpost.loop.service import Service
from ncpost.loop.store import Store
from ncpost.profile import load_profile

HEADER = re.compile(r"\(NCPOST PART=(\d+) COM=\S+ OFFSET=(\S+) LAW=\w+ FEATURE=(\w+)\)")
OD3_OUTPUT = """[feature.output]
kind = "offset-program"
control = "fanuc"
type = "x-wear"
number = 3
file = "O9003.nc"
"""
# od1 and od2 on target, od3 6 um large: only od3's offset moves
SIZES = {"od1": Decimal("20.0000"), "od2": Decimal("25.0000"), "od3": Decimal("30.0060")}


def mixed_profile(root: Path) -> Path:
    """The stepped shaft with od3's output an offset program; its master without od3's
    section markers (a section is a program feature's: the rewriter refuses one of another)."""
    lines = MASTER.read_text().splitlines(keepends=True)
    begin = lines.index("(NCPOST FEATURE=od3)\n")
    end = lines.index("(NCPOST END)\n", begin)
    master = root / "master.nc"
    master.write_text("".join(lines[:begin] + lines[begin + 1:end] + lines[end + 1:]))
    path = shaft_profile(root)
    text = path.read_text().replace(str(MASTER), str(master))
    at = text.index('name = "od3"')
    law = text.index("[feature.law]", at)  # od3's own tables follow its keys
    path.write_text(text[:law] + OD3_OUTPUT + text[law:])
    return path


def start(root: Path) -> tuple[Intake, io.StringIO]:
    out = io.StringIO()
    service = Service(resolve_config(load_profile(mixed_profile(root))), EventLog(stream=out))
    service.watcher.start()
    return Intake(root, service, out), out


@pytest.mark.slow
def test_the_program_carries_its_features_and_the_offset_program_the_other(tmp_path) -> None:
    intake, _ = start(tmp_path)
    try:
        for part in (1, 2, 3):
            for feature, size in SIZES.items():
                write_record(tmp_path / "inbox", f"{part}-{feature}.json",
                             record(part, feature, size))
            intake.run()
            program = (tmp_path / "jobs" / "O2000.nc").read_text()
            carried = {f: (int(p), Decimal(o)) for p, o, f in HEADER.findall(program)}
            assert sorted(carried) == ["od1", "od2"]  # od3 is not the program's
            assert {p for p, _ in carried.values()} == {part + 1}
            od3 = (tmp_path / "jobs" / "O9003.nc").read_text()
            assert f"PART={part + 1} " in od3 and "FEATURE=od3" in od3
        with Store(tmp_path / "state", create=False) as store:
            od3_offset = store.latest_decision(final=True, feature="od3").offset_next
            assert store.holding() == []
        assert od3_offset < 0
        assert f"G10 P3 X{od3_offset}\n" in od3
    finally:
        intake.close()
    again, out = start(tmp_path)  # a restart: the state explains the program, no hold
    try:
        again.run()
        assert '"state_mismatch"' not in out.getvalue()
        with Store(tmp_path / "state", create=False) as store:
            assert store.holding() == []
    finally:
        again.close()
