"""One record with a part number far beyond the last one (service.max_part_jump) is kept and
alarmed, not learned, so the real parts after it go on being learned; once an operator confirms
it (`ncpost state confirm-part`), it is learned and the count goes on from it."""

from __future__ import annotations

from pathlib import Path

import pytest
from support.service import (
    Serve,
    history,
    ncpost,
    program_header,
    record_text,
    wait_until,
    write_profile,
    write_record,
)

from ncpost.loop.store import Store


def decide(root: Path, part: int, size: str = "9.4380") -> None:
    write_record(root / "inbox", f"{part:07d}.json", record_text(part, size))
    wait_until(lambda: (h := program_header(root / "jobs" / "O1234.nc")) and h[0] == part + 1,
               what=f"part {part}'s program")


@pytest.mark.slow
# 999_999_998: the test decides the part after it too, and 999_999_999 is the largest part
# number a record may carry (a larger one is a bad record, tests/loop/test_service_intake.py).
# One run end to end (the confirmation from another process); the jumps of 101 and 1000000
# are decided in-process in tests/loop/test_decide.py (test_a_part_number_jump_waits_...).
@pytest.mark.parametrize("jump", [999_999_998])
def test_a_part_number_jump_waits_for_a_confirmation(tmp_path: Path, jump: int) -> None:
    profile = write_profile(tmp_path, service={"hold_on": [], "max_part_jump": 100})
    state, job = tmp_path / "state", tmp_path / "jobs" / "O1234.nc"
    with Serve(profile) as serve:
        for part in range(1, 4):
            decide(tmp_path, part)
        write_record(tmp_path / "inbox", "jump.json", record_text(jump, "9.4370"))
        (alarm,) = wait_until(lambda: serve.events("alarm"), what="the alarm")
        assert alarm["kind"] == "part_jump" and alarm["part"] == jump
        assert f"confirm-part {jump}" in alarm["message"]
        assert program_header(job)[0] == 4  # not learned: no program for it
        for part in range(4, 7):  # the real parts are learned as before
            decide(tmp_path, part)
        assert [h["part"] for h in history(state)] == [1, 2, 3, 4, 5, 6]
        with Store(state, create=False) as store:
            assert store.last_part() == 6  # the gauge's count is not moved by it
        assert (state / "archive" / "unconfirmed" / "jump.json").is_file()

        done = ncpost("state", "confirm-part", str(jump), "--state", str(state))
        assert done.returncode == 0, done.stderr
        wait_until(lambda: program_header(job)[0] == jump + 1, what="the confirmed part")
        decide(tmp_path, jump + 1)
    assert [h["part"] for h in history(state)] == [1, 2, 3, 4, 5, 6, jump, jump + 1]
    assert (state / "archive" / "jump.json").is_file()


def test_confirming_a_part_that_does_not_wait_says_so(tmp_path: Path, cli) -> None:
    Store(tmp_path / "state").close()  # the state a service made, with no reading in it
    done = cli("state", "confirm-part", "12", "--state", tmp_path / "state")
    assert done.returncode == 2 and "no reading of part 12" in done.stderr
