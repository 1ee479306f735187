"""A start whose state does not explain the program in the job folder (an empty or missing
ncpost.db, a missing state folder, another machine's state, an older backup) alarms and holds
until the operator adopts the program's COM or resets to 0; it never pairs the next part with
compensation 0 as if it were a first start."""

from __future__ import annotations

import shutil
from decimal import Decimal
from pathlib import Path

import pytest
from support.service import (
    Serve,
    program_header,
    record_text,
    wait_until,
    write_profile,
    write_record,
)

from ncpost.loop.store import Store


def grind(root: Path, serve: Serve, parts: range, size: str) -> None:
    for part in parts:
        write_record(root / "inbox", f"{part:06d}.json", record_text(part, size))
        wait_until(lambda p=part: (h := program_header(root / "jobs" / "O1234.nc"))
                   and h[0] == p + 1, what=f"part {part}'s program")
    assert serve is not None


def stop_clean(serve: Serve, root: Path) -> None:
    """SIGTERM, and every record archived. Killed (Serve's exit) right after the last program
    appeared, the service had not yet archived that part's record: the start on the broken
    state took it as a new reading, and with the older backup or another machine's state
    raised `part_missing` within milliseconds of `state_mismatch` (two alarms at start)."""
    assert serve.stop() == 0
    assert not list((root / "inbox").glob("*.json"))


def decisions(serve: Serve, part: int) -> list[dict]:
    return [e for e in serve.events("decision") if e["part"] == part]


def break_state(root: Path, how: str, backup: Path, other: Path) -> None:
    state = root / "state"
    if how == "empty_db":
        for extra in state.glob("ncpost.db-*"):
            extra.unlink()
        (state / "ncpost.db").write_bytes(b"")
    elif how == "missing_folder":
        shutil.rmtree(state)
    elif how in ("older_backup", "other_machine"):
        shutil.rmtree(state)
        shutil.copytree(backup if how == "older_backup" else other, state)


@pytest.mark.slow
@pytest.mark.parametrize("how", ["empty_db", "missing_folder", "other_machine", "older_backup"])
@pytest.mark.parametrize("command", ["adopt", "reset"])
def test_a_state_that_does_not_explain_the_job_program_holds_until_adopt_or_reset(
        tmp_path: Path, cli, how: str, command: str) -> None:
    root = tmp_path / "shop"
    profile = write_profile(root, service={"hold_on": []})
    job, state = root / "jobs" / "O1234.nc", root / "state"
    other = tmp_path / "other"
    if how == "other_machine":  # another machine's state: other parts, another compensation
        other_profile = write_profile(other, service={"hold_on": []})
        with Serve(other_profile) as serve:
            grind(other, serve, range(1, 3), "9.4300")
            stop_clean(serve, other)
    with Serve(profile) as serve:
        grind(root, serve, range(1, 2), "9.4395")
        stop_clean(serve, root)
    backup = tmp_path / "backup"
    shutil.copytree(state, backup)
    with Serve(profile) as serve:
        grind(root, serve, range(2, 4), "9.4395")
        stop_clean(serve, root)
    part, com, _, _ = program_header(job)
    assert part == 4 and com != 0
    before = job.read_bytes()

    break_state(root, how, backup, other / "state")
    with Serve(profile) as serve:
        (alarm,) = wait_until(lambda: serve.events("alarm"), what="the alarm")
        assert alarm["kind"] == "state_mismatch" and alarm["stops_compensation"]
        assert f"PART=4 COM={com}" in alarm["message"] and "ncpost state adopt" in alarm["message"]
        write_record(root / "inbox", "000004.json", record_text(4, "9.4395"))
        (held,) = wait_until(lambda: decisions(serve, 4), what="part 4's decision")
        assert held["action"] == "hold" and job.read_bytes() == before  # nothing dropped

        # the operator's commands, in this process, on the state the running service holds
        done = cli("resume", "--state", state)  # a plain resume does not settle it
        assert done.returncode == 0 and "state_mismatch" in done.stdout
        done = cli("state", command, "--state", state)
        assert done.returncode == 0, done.stderr
        if command == "reset":  # the job folder gets the master without shift at once
            wait_until(lambda: program_header(job)[1] == 0, what="the reset's program")
            assert program_header(job)[:3] == (4, Decimal(0), Decimal(0))
        write_record(root / "inbox", "000005.json", record_text(5, "9.4395"))
        (decision,) = wait_until(lambda: decisions(serve, 5), what="part 5's decision")
        assert decision["action"] != "hold"
        # part 5 was ground with the program in the job folder: its COM, not a fresh 0
        assert Decimal(repr(decision["applied"])) == (com if command == "adopt" else 0)
        wait_until(lambda: program_header(job)[0] == 6, what="part 5's program")
    # and a start after that is a normal one
    with Serve(profile) as serve:
        write_record(root / "inbox", "000006.json", record_text(6, "9.4395"))
        wait_until(lambda: program_header(job)[0] == 7, what="part 6's program")
        assert not [e for e in serve.events("alarm") if e["kind"] == "state_mismatch"]


def test_a_state_command_without_a_mismatch_says_so(tmp_path: Path, cli) -> None:
    Store(tmp_path / "state").close()  # the state a service made, no mismatch in it
    done = cli("state", "adopt", "--state", tmp_path / "state")
    assert done.returncode == 2 and "no state mismatch" in done.stderr


@pytest.mark.slow
@pytest.mark.parametrize("com", ["0.9", "-0.0501"])
def test_a_header_com_beyond_the_limit_is_not_adopted(tmp_path: Path, cli, com: str) -> None:
    """A job program whose (hand-edited) header says COM=0.9, beyond law.com_limit 0.05: adopt
    is exit 2 and the alarm keeps holding (it was adopted, and the next program dropped with
    OFFSET=0.45 mm, 18 times the limit, no com_limit alarm); reset still settles it."""
    root = tmp_path / "shop"
    profile = write_profile(root, service={"hold_on": []})
    job, state = root / "jobs" / "O1234.nc", root / "state"
    with Serve(profile) as serve:
        grind(root, serve, range(1, 2), "9.4395")
        stop_clean(serve, root)
    text = job.read_text()
    part, old_com, old_offset, _ = program_header(job)
    job.write_text(text.replace(f"COM={old_com} OFFSET={old_offset}",
                                f"COM={com} OFFSET={Decimal(com) / 2}"))
    with Serve(profile) as serve:
        (alarm,) = wait_until(lambda: serve.events("alarm"), what="the alarm")
        assert alarm["kind"] == "state_mismatch"
        done = cli("state", "adopt", "--state", state)
        assert done.returncode == 2
        assert done.stderr.strip().splitlines() == [
            f"ncpost: {state / 'ncpost.db'}: cannot adopt: the header's COM={com} is beyond "
            "this profile's law.com_limit 0.05; `ncpost state reset` starts from 0 (the "
            "service drops the master without shift)"]
        write_record(root / "inbox", f"{part:06d}.json", record_text(part, "9.4395"))
        (held,) = wait_until(lambda: decisions(serve, part), what="the held decision")
        assert held["action"] == "hold" and f"COM={com} " in job.read_text()  # not dropped
        assert cli("state", "reset", "--state", state).returncode == 0
        wait_until(lambda: program_header(job)[1] == 0, what="the reset's program")
