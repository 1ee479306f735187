"""`ncpost serve` with an offset-program output: for each decision the FANUC program that sets
the wear offset to base + offset, in the job folder, exactly once; the master is not rewritten."""

from __future__ import annotations

from decimal import Decimal
from pathlib import Path

import pytest
from support.service import MASTER, Serve, history, record_text, wait_until, write_record

from ncpost.gcode import header_comment
from ncpost.outputs import load_output
from ncpost.outputs.offset_program import render_offset_program

OUTPUT = {"kind": "offset-program", "control": "fanuc", "type": "x-wear", "number": 3,
          "base": "0.5", "file": "O9001.nc"}


def write_profile(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "master.nc").write_text(MASTER)
    for sub in ("inbox", "jobs", "state"):
        (folder / sub).mkdir(exist_ok=True)
    output = "\n".join(f"{k} = {v!r}".replace("'", '"') for k, v in OUTPUT.items())
    path = folder / "profile.toml"
    path.write_text(f"""
[process]
desired = 9.435
tolerance = 0.005
[nc]
dialect = "fanuc"
master = "master.nc"
[service]
inbox = "inbox"
jobs = "jobs"
state = "state"
settle = 0.3
master_settle = 0.0
[[feature]]
name = "flank"
desired = 9.435
[feature.output]
{output}
""")
    return path


def expected(decision: dict) -> bytes:
    offset = Decimal(str(decision["offset_next"])).quantize(Decimal("0.0001"))
    header = header_comment("fanuc", decision["part"] + 1, Decimal(str(
        decision["compensation_next"])), offset, "smtilc", feature="flank")
    return render_offset_program(load_output(OUTPUT, "o"), offset, Decimal("0.0001"), header)


@pytest.mark.slow
def test_each_decision_drops_its_offset_program_once(tmp_path: Path) -> None:
    profile = write_profile(tmp_path)
    job = tmp_path / "jobs" / "O9001.nc"
    dimensions = ["9.4420", "9.4390", "9.4300", "9.4362"]
    with Serve(profile) as serve:
        for part, dimension in enumerate(dimensions, start=1):
            write_record(tmp_path / "inbox", f"{part:06d}.json", record_text(part, dimension))
            wait_until(lambda p=part: [e for e in serve.events("drop") if e["part"] == p],
                       what=f"the offset program for part {part + 1}")
            decided = history(tmp_path / "state")[-1]
            assert job.read_bytes() == expected(decided)
        assert [e["program"] for e in serve.events("drop")] == ["O9001.nc"] * 4
    assert sorted(p.name for p in (tmp_path / "jobs").iterdir()) == ["O9001.nc"]
    before = job.stat().st_mtime_ns
    with Serve(profile) as serve:  # a restart drops nothing again: every decision is done
        wait_until(lambda: serve.events("start"))
        serve.stop()
        assert serve.events("drop") == []
    assert job.stat().st_mtime_ns == before
    assert {h["program"] for h in history(tmp_path / "state")} == {"O9001.nc"}
