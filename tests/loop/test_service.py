"""`ncpost serve` as a real subprocess on real folders: the loop, the contract, the alarms."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import stat
import time
from pathlib import Path

import pytest
from support.service import (
    MASTER,
    Serve,
    grind,
    history,
    ncpost,
    program_header,
    record_text,
    rejected_text,
    uncompensated,
    wait_until,
    write_profile,
    write_record,
    write_series,
    x_values,
)

from ncpost.gcode import header_comment, rewrite_lines
from ncpost.laws import dec, make_law
from ncpost.profile import load_profile


@pytest.mark.slow
@pytest.mark.parametrize(("law", "queue", "parts"), [("smtilc", 0, 100), ("ptype", 1, 40)])
def test_every_program_carries_the_replay_compensation(tmp_path, law, queue, parts):
    profile_path = write_profile(tmp_path, law=law, process={"queue": queue},
                                 service={"hold_on": []})
    values = uncompensated(parts, seed=parts)
    with Serve(profile_path) as serve:
        programs = grind(tmp_path, values, queue).programs
        assert serve.stop() == 0
    write_series(tmp_path / "series.csv", values)
    done = ncpost("replay", str(tmp_path / "series.csv"), "--profile", str(profile_path),
                  "-o", str(tmp_path / "replay.csv"))
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader((tmp_path / "replay.csv").open()))
    assert len(rows) == parts

    profile = load_profile(profile_path)
    settings = make_law(profile).settings
    master_x = x_values(MASTER)
    for row in rows[queue + 1:]:
        k = int(row["part"])
        com = float(row["compensation"])
        offset = settings.offset_of(settings.counts(com))
        text = programs[k]
        header = header_comment("fanuc", k, dec(com), offset, law)
        assert header in text.splitlines()[2], (k, text.splitlines()[:3])
        assert [x - m for x, m in zip(x_values(text), master_x, strict=True)] == \
            [offset] * len(master_x)
        expected = "".join(rewrite_lines(MASTER.splitlines(keepends=True), offset, profile,
                                         header=header))
        assert text == expected
    hist = history(tmp_path / "state")
    assert [h["part"] for h in hist] == list(range(1, parts + 1))
    assert [h["action"] for h in hist] == [r["action"] for r in rows]
    assert all(h["program"] == "O1234.nc" and len(h["program_sha256"]) == 64 for h in hist)
    assert {"part", "feature", "measured", "action", "compensation_next", "offset_next", "program",
            "program_sha256", "reason"} == set(hist[0])


@pytest.mark.slow
def test_log_lines_are_json_on_stderr_and_in_the_log_file(tmp_path):
    profile = write_profile(tmp_path)
    log_file = tmp_path / "ncpost.log"
    serve = Serve(profile, "--log-file", str(log_file)).start()
    try:
        write_record(tmp_path / "inbox", "000001.json", record_text(1, "9.4372"))
        wait_until(lambda: serve.events("drop"), what="the first drop")
    finally:
        assert serve.stop(signal.SIGINT) == 0
    events = serve.events()
    # the checks at start (the master: complete, settled) are logged before `start`
    assert [e["event"] for e in events] == ["master_ready", "start", "record", "decision",
                                            "drop", "signal", "stop"]
    assert [json.loads(line) for line in log_file.read_text().splitlines()] == events
    assert events[3]["part"] == 1 and events[3]["measured"] == 9.4372
    assert events[5]["signal"] == "SIGINT"


@pytest.mark.slow
def test_bad_paths_exit_2_with_one_line(tmp_path):
    profile = write_profile(tmp_path)
    done = ncpost("serve", "--profile", str(profile), "--master", str(tmp_path / "nope.nc"))
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"ncpost: {tmp_path / 'nope.nc'}: master program not found"]
    done = ncpost("serve", "--profile", str(profile), "--jobs", str(tmp_path / "unmounted"))
    assert done.returncode == 2 and "job folder does not exist" in done.stderr
    done = ncpost("history", "--state", str(tmp_path / "empty"))
    assert done.returncode == 2 and "no ncpost state here" in done.stderr


@pytest.mark.slow
def test_one_service_per_state_folder(tmp_path):
    profile = write_profile(tmp_path)
    with Serve(profile):
        done = ncpost("serve", "--profile", str(profile))
        assert done.returncode == 1 and "another `ncpost serve` is running" in done.stderr


@pytest.mark.slow
def test_duplicates_remeasures_late_and_offline_records(tmp_path):
    profile = write_profile(tmp_path)
    inbox, state = tmp_path / "inbox", tmp_path / "state"
    # Arrive while the service is down, out of name order: applied in part order.
    write_record(inbox, "b.json", record_text(2, "9.4371"))
    write_record(inbox, "a.json", record_text(1, "9.4380"))
    with Serve(profile) as serve:
        wait_until(lambda: len(serve.events("drop")) == 2, what="two drops")
        # The same bytes again under another name: known, not applied again.
        write_record(inbox, "c.json", record_text(2, "9.4371"))
        # A second, different record for part 2 after its decision: stored, never a new part.
        write_record(inbox, "d.json",
                     record_text(2, "9.4390", measured_at="2026-12-14T11:00:00.000Z"))
        wait_until(lambda: not list(inbox.glob("*.json")), what="inbox empty")
        write_record(inbox, "e.json", record_text(4, "9.4360"))
        wait_until(lambda: len(serve.events("drop")) == 3, what="part 4")
        write_record(inbox, "f.json", record_text(3, "9.4360"))  # late: after part 4
        wait_until(lambda: not list(inbox.glob("*.json")), what="inbox empty")
        known = serve.events("record_known")
        not_applied = serve.events("record_not_applied")
    assert [h["part"] for h in history(state)] == [1, 2, 4]
    assert [(e["record"], e["part"]) for e in known] == [("c.json", 2)]
    assert [(e["record"], e["part"]) for e in not_applied] == [("d.json", 2), ("f.json", 3)]
    assert "re-measure after the decision" in not_applied[0]["detail"]
    assert "arrived after part 4" in not_applied[1]["detail"]
    # part 4 found part 3 missing; part 3, late, raised its own alarm; the re-measure did not
    assert [(a["kind"], a["part"]) for a in alarm_files(state)] == [
        ("part_missing", 3), ("part_order", 3)]
    assert sorted(p.name for p in (state / "archive").iterdir()) == [
        "a.json", "b.json", "c.json", "d.json", "e.json", "f.json"]


@pytest.mark.slow
def test_a_part_count_that_went_back_is_alarmed_not_learned(tmp_path):
    profile = write_profile(tmp_path)
    inbox, state = tmp_path / "inbox", tmp_path / "state"
    with Serve(profile) as serve:
        for k in (1, 2, 3):
            write_record(inbox, f"{k:06d}.json", record_text(k, "9.4371"))
            wait_until(lambda k=k: len(serve.events("drop")) == k, what=f"part {k}")
        # the gauge's count restarted: new readings come as parts 1 and 2 again
        for k in (1, 2):
            write_record(inbox, f"again{k}.json",
                         record_text(k, "9.4400", measured_at=f"2026-12-14T12:00:0{k}.000Z"))
        wait_until(lambda: not list(inbox.glob("*.json")), what="both stored")
        alarms = alarm_files(state)
        write_record(inbox, "000004.json", record_text(4, "9.4371"))
        wait_until(lambda: len(serve.events("drop")) == 4, what="part 4")
        cleared = {e["kind"] for e in serve.events("alarm_cleared")}
    assert [h["part"] for h in history(state)] == [1, 2, 3, 4]  # the law learned neither
    assert [(a["kind"], a["part"]) for a in alarms] == [("part_order", 1)]  # one, standing
    assert "part count went back" in alarms[0]["message"]
    assert "part_order" in cleared  # a part decided again clears it


def alarm_files(state: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((state / "alarms").glob("alarm-*.json"))]


@pytest.mark.slow
def test_rejected_implausible_and_bad_records_alarm_and_never_reach_the_law(tmp_path):
    profile = write_profile(tmp_path)
    inbox, state = tmp_path / "inbox", tmp_path / "state"
    with Serve(profile) as serve:
        write_record(inbox / "rejected", "000001.json",
                     rejected_text(1, measured_at="2026-12-14T10:00:01.000Z"))
        write_record(inbox, "000002.json", record_text(2, "9.9990"))  # 0.564 from desired
        write_record(inbox, "000003.json", "this is not JSON")
        wait_until(lambda: len(alarm_files(state)) == 3, what="three alarms")
        write_record(inbox, "000004.json", record_text(4, "9.4371"))
        # the record is archived after its program is dropped: wait for both
        wait_until(lambda: (state / "archive" / "000004.json").exists(), what="a good part")
        cleared = {e["kind"] for e in serve.events("alarm_cleared")}
    assert [(a["kind"], a["part"]) for a in alarm_files(state)] == [
        ("fault", 1), ("implausible", 2), ("bad_record", None)]
    assert cleared == {"fault", "implausible", "bad_record"}  # a good reading came after
    assert [h["part"] for h in history(state)] == [4]
    assert history(state)[0]["compensation_next"] == make_law(load_profile(profile)).update(
        9.4371, 0.0).compensation_next  # the law saw only part 4
    archived = sorted(str(p.relative_to(state / "archive"))
                      for p in (state / "archive").rglob("*.json"))
    assert archived == ["000004.json", "bad/000003.json", "rejected/000001.json",
                        "rejected/000002.json"]


@pytest.mark.slow
def test_out_of_tolerance_run_holds_until_resume(tmp_path):
    profile = write_profile(tmp_path, service={"max_out_of_tolerance_in_row": 3})
    inbox, state = tmp_path / "inbox", tmp_path / "state"
    job = tmp_path / "jobs" / "O1234.nc"
    with Serve(profile) as serve:
        for k in (1, 2, 3):  # 0.008 over: out of tolerance each time
            write_record(inbox, f"{k:06d}.json", record_text(k, "9.4430"))
            wait_until(lambda k=k: len(serve.events("drop")) == k, what=f"part {k}")
        (alarm,) = alarm_files(state)
        assert alarm["kind"] == "out_of_tolerance" and alarm["stops_compensation"]
        held_program = job.read_bytes()
        write_record(inbox, "000004.json", record_text(4, "9.4430"))
        wait_until(lambda: len(history(state)) == 4, what="part 4")
        assert history(state)[3]["action"] == "hold" and job.read_bytes() == held_program
        assert "ncpost resume" in history(state)[3]["reason"]

        done = ncpost("alarm", "ack", "--state", str(state), "--all")
        assert done.returncode == 0 and "run `ncpost resume`" in done.stdout
        assert len(alarm_files(state)) == 1  # acknowledged but still holding
        done = ncpost("resume", "--state", str(state), "--note", "wheel dressed")
        assert done.returncode == 0 and "released alarm 1 (out_of_tolerance)" in done.stdout
        assert alarm_files(state) == []
        write_record(inbox, "000005.json", record_text(5, "9.4300"))
        wait_until(lambda: len(serve.events("drop")) == 4, what="compensating again")
    fourth, fifth = history(state)[3:]
    assert fourth["action"] == "hold" and fifth["action"] in ("compensate", "limit")
    assert fifth["compensation_next"] > fourth["compensation_next"]  # the law learned again
    done = ncpost("alarm", "list", "--state", str(state), "--all", "--json")
    (listed,) = json.loads(done.stdout)
    assert listed["note"] == "wheel dressed" and listed["resumed_at"] is not None


@pytest.mark.slow
def test_com_limit_alarm(tmp_path):
    profile = write_profile(tmp_path, service={"hold_on": []})
    text = profile.read_text().replace("[law]\n", "[law]\ncom_limit = 0.004\n")
    profile.write_text(text)
    inbox, state = tmp_path / "inbox", tmp_path / "state"
    with Serve(profile) as serve:
        for k in (1, 2, 3):
            write_record(inbox, f"{k:06d}.json", record_text(k, "9.4390"))
            wait_until(lambda k=k: len(serve.events("decision")) == k, what=f"part {k}")
    actions = [h["action"] for h in history(state)]
    assert "alarm" in actions
    assert all(abs(h["compensation_next"]) <= 0.004 for h in history(state))
    assert [a["kind"] for a in alarm_files(state)] == ["com_limit"]


@pytest.mark.slow
def test_a_refused_master_alarms_at_start(tmp_path):
    profile = write_profile(tmp_path)
    (tmp_path / "master.nc").write_text(MASTER.replace("G0 X20.0 Z2.0", "G0 X20 Z2.0"))
    with Serve(profile) as serve:
        (alarm,) = alarm_files(tmp_path / "state")
        assert serve.events("alarm")[0]["kind"] == "master_refused"
    assert alarm["kind"] == "master_refused" and "no decimal point" in alarm["message"]
    assert alarm["message"].startswith(f"{tmp_path / 'master.nc'}:4:")  # file and line


@pytest.mark.slow
def test_refused_master_keeps_the_last_good_program(tmp_path):
    profile = write_profile(tmp_path)
    inbox, state = tmp_path / "inbox", tmp_path / "state"
    job = tmp_path / "jobs" / "O1234.nc"
    with Serve(profile) as serve:
        write_record(inbox, "000001.json", record_text(1, "9.4380"))
        wait_until(lambda: serve.events("drop"), what="first drop")
        good = job.read_bytes()
        (tmp_path / "master.nc").write_text(MASTER.replace("G90 G21 G40", "G90 G21 G40\nG92 X0."))
        write_record(inbox, "000002.json", record_text(2, "9.4380"))
        # first it waits for the new master to settle, then refuses it
        refused = [e for e in serve.events("drop_failed") if e["kind"] == "master_refused"]
        wait_until(lambda: refused or refused.extend(
            e for e in serve.events("drop_failed") if e["kind"] == "master_refused"),
            what="the refusal")
        assert job.read_bytes() == good
        assert sorted(p.name for p in job.parent.iterdir()) == ["O1234.nc"]  # no temp left
        (alarm,) = [a for a in alarm_files(state) if a["kind"] == "master_refused"]
        assert "G92" in alarm["message"]
        # Readable by the control and a PLC, not mkstemp's 0600.
        umask = os.umask(0o022)
        os.umask(umask)
        for path in (job, *(state / "alarms").glob("alarm-*.json")):
            assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask, path
        (tmp_path / "master.nc").write_text(MASTER)  # fixed: the retry drops part 2's program
        wait_until(lambda: len(serve.events("drop")) == 2, what="the retry")
    assert program_header(job)[0] == 3
    assert [h["program"] for h in history(state)] == ["O1234.nc", "O1234.nc"]
    assert all(a["cleared_at"] is not None for a in alarm_files(state))


@pytest.mark.slow
def test_unwritable_job_folder_retries_and_never_writes_a_partial_program(tmp_path):
    wrapper: tuple[str, ...] = ()
    if os.geteuid() == 0:  # root writes anywhere: run it without the capability to
        if not shutil.which("setpriv"):
            pytest.skip("running as root and util-linux's setpriv is missing")
        wrapper = ("setpriv", "--bounding-set=-dac_override,-dac_read_search", "--")
    profile = write_profile(tmp_path)
    inbox, state, jobs = tmp_path / "inbox", tmp_path / "state", tmp_path / "jobs"
    with Serve(profile, wrapper=wrapper) as serve:
        write_record(inbox, "000001.json", record_text(1, "9.4380"))
        wait_until(lambda: serve.events("drop"), what="first drop")
        jobs.chmod(0o555)
        try:
            write_record(inbox, "000002.json", record_text(2, "9.4385"))
            write_record(inbox, "000003.json", record_text(3, "9.4370"))
            wait_until(lambda: len(serve.events("drop_failed")) >= 3, what="retries")
            assert [p.name for p in jobs.iterdir()] == ["O1234.nc"]
            assert program_header(jobs / "O1234.nc")[0] == 2
            (alarm,) = alarm_files(state)
            assert alarm["kind"] == "jobs_unwritable"
        finally:
            jobs.chmod(0o755)
        wait_until(lambda: len(serve.events("drop")) == 2, what="the drop after the retry")
        delays = [e["retry_in"] for e in serve.events("drop_failed")]
    assert delays[:3] == [0.1, 0.2, 0.4] and max(delays) == 0.4  # backoff, capped
    assert program_header(jobs / "O1234.nc")[0] == 4  # the newest decision, not part 2's
    assert [h["program"] for h in history(state)] == ["O1234.nc", None, "O1234.nc"]
    assert alarm_files(state)[0]["cleared_at"] is not None


@pytest.mark.slow
def test_polling_observer_for_network_shares(tmp_path):
    profile = write_profile(tmp_path, service={"observer": "polling", "poll_interval": 0.05})
    with Serve(profile) as serve:
        assert serve.events("start")[0]["observer"] == "polling"
        for k in range(1, 7):  # one poll sees them all: applied in part order
            write_record(tmp_path / "inbox", f"{k:06d}.json", record_text(k, "9.4380"))
        wait_until(lambda: len(serve.events("drop")) == 6, what="six drops")
    assert [h["part"] for h in history(tmp_path / "state")] == [1, 2, 3, 4, 5, 6]


@pytest.mark.slow
def test_a_slow_writer_is_read_when_it_closes_the_file(tmp_path):
    profile = write_profile(tmp_path, service={"settle": 2.0})
    text = record_text(1, "9.4380")
    with Serve(profile) as serve:
        with open(tmp_path / "inbox" / "000001.json", "w") as handle:  # not atomic
            handle.write(text[:20])
            handle.flush()
            time.sleep(0.6)  # created and modified, not closed: not read yet
            handle.write(text[20:])
        wait_until(lambda: serve.events("drop"), what="the drop")
        assert serve.events("record_bad") == []
    assert alarm_files(tmp_path / "state") == []


@pytest.mark.parametrize(("option", "where", "expected"), [
    ("--log-file", "no-such-folder/ncpost.log", "cannot open the log file: No such file or "
                                                "directory"),
    ("--log-file", "logs", "cannot open the log file: Is a directory"),
    ("--jobs", "a-file", "job folder is not a folder"),
])
def test_a_bad_path_at_start_is_exit_2_naming_it(tmp_path, option, where, expected, cli):
    """The log file is opened, and the job folder checked, before anything starts: a path that
    cannot be one is exit 2 with one line naming it (a log file's was exit 1,
    FileNotFoundError), and nothing is made."""
    profile = write_profile(tmp_path)
    (tmp_path / "logs").mkdir()
    (tmp_path / "a-file").write_text("")
    before = sorted(tmp_path.rglob("*"))
    done = cli("serve", "--profile", profile, option, tmp_path / where, timeout=30)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [f"ncpost: {tmp_path / where}: {expected}"]
    assert sorted(tmp_path.rglob("*")) == before
