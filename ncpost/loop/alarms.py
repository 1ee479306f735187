"""Alarm files: one small JSON file per open alarm in `<state>/alarms/`, for a PLC or HMI.

A file exists while its alarm is open (not acknowledged, or holding compensation and not
resumed); it disappears when the operator acknowledges it (`ncpost alarm ack`) or resumes
(`ncpost resume`). The database is the truth; the files are rebuilt from it after every change,
so a crash between the two never leaves a stale or missing alarm file for long.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from enum import StrEnum
from pathlib import Path

from ncpost.fsutil import atomic_writer
from ncpost.loop.events import AlarmCleared, AlarmRaised, AlarmRepeated
from ncpost.loop.store import Alarm, NewAlarm, Store

ALARM_DIR = "alarms"

class AlarmKind(StrEnum):
    """Every alarm the service raises; `service.hold_on` takes any of them."""

    IMPLAUSIBLE = "implausible"
    FAULT = "fault"
    BAD_RECORD = "bad_record"
    COM_LIMIT = "com_limit"
    LAW_ALARM = "law_alarm"
    OUT_OF_TOLERANCE = "out_of_tolerance"
    MASTER_REFUSED = "master_refused"
    MASTER_CHANGING = "master_changing"
    JOBS_UNWRITABLE = "jobs_unwritable"
    STATE_UNWRITABLE = "state_unwritable"
    INBOX_UNAVAILABLE = "inbox_unavailable"
    REMEASURE_FAILED = "remeasure_failed"
    PART_MISSING = "part_missing"
    PART_ORDER = "part_order"
    PART_JUMP = "part_jump"
    STATE_MISMATCH = "state_mismatch"
    PLANT_LINK = "plant_link"
    GAUGE_LINK = "gauge_link"
    # the linuxcnc output (ncpost.outputs.sinks)
    CONTROL_UNAVAILABLE = "control_unavailable"
    CONTROL_BUSY = "control_busy"
    TOOL_TABLE_EDITED = "tool_table_edited"
    CONTROL_REFUSED = "control_refused"


# What each alarm kind means, for the docs and the operator's message.
KINDS: dict[AlarmKind, str] = {
    AlarmKind.IMPLAUSIBLE: "a reading outside the gauge range or the plausible band: not "
                           "learned from",
    AlarmKind.FAULT: "the gauge sent a fault record: not learned from",
    AlarmKind.BAD_RECORD: "an inbox file that is not a measurement record: not learned from",
    AlarmKind.COM_LIMIT: "the law reached the absolute compensation limit (law.com_limit)",
    AlarmKind.LAW_ALARM: "the law refused to update (e.g. a part beyond its upper tolerance)",
    AlarmKind.OUT_OF_TOLERANCE: "service.max_out_of_tolerance_in_row parts in a row out of "
                                "tolerance",
    AlarmKind.MASTER_REFUSED: "the master program is incomplete (no program end), unreadable "
                              "or refused by the rewriter: the last good program stays",
    AlarmKind.MASTER_CHANGING: "the master changed and has not stayed the same for "
                               "service.master_settle s yet (being copied?): the last good "
                               "program stays",
    AlarmKind.JOBS_UNWRITABLE: "the job folder cannot be written: retrying with backoff",
    AlarmKind.STATE_UNWRITABLE: "the state folder takes no write (disk full, read-only, I/O "
                                "error, database locked): records wait in the inbox, retried "
                                "with backoff",
    AlarmKind.INBOX_UNAVAILABLE: "the inbox folder was deleted, replaced (by a file, another "
                                 "folder, a link moved) or cannot be made: records put there "
                                 "are not seen until it is a folder again, then taken at once",
    AlarmKind.REMEASURE_FAILED: "a re-measure was asked for but no second reading came",
    AlarmKind.PART_MISSING: "parts between two decided ones have no reading at all",
    AlarmKind.PART_ORDER: "a reading for a part before the last decided one: not learned from",
    AlarmKind.PART_JUMP: "a part number more than service.max_part_jump after the last decided "
                         "one: not learned from until `ncpost state confirm-part`",
    AlarmKind.STATE_MISMATCH: "the job folder's program does not match the state (an empty, "
                              "missing or other state folder): holding until `ncpost state "
                              "adopt` or `ncpost state reset`",
    AlarmKind.PLANT_LINK: "the MQTT broker cannot be reached: messages wait in the state; "
                          "compensation goes on",
    AlarmKind.GAUGE_LINK: "the gauge port cannot be opened or was lost (serve --port): no "
                          "readings come until it is back (the listener retries)",
    AlarmKind.CONTROL_UNAVAILABLE: "the control (LinuxCNC) cannot be reached: the tool offset "
                                   "is written once it is back (retried with backoff)",
    AlarmKind.CONTROL_BUSY: "the control's interpreter stayed busy for the output's "
                            "idle_timeout: the tool offset is written once it is idle",
    AlarmKind.TOOL_TABLE_EDITED: "the tool table shows an X offset ncpost did not write (an "
                                 "operator's edit): holding until `ncpost resume`, which "
                                 "takes the operator's value as the new base",
    AlarmKind.CONTROL_REFUSED: "the control refused the tool offset, read back another value, "
                               "or has no such tool: holding until `ncpost resume`",
}


def raise_alarm(store: Store, alarm: NewAlarm) -> list[AlarmRaised | AlarmRepeated]:
    """Inside a transaction: one alarm per standing condition, not one per reading; an alarm
    about one input that comes again before the condition cleared (bad records in a row)
    counts it and names the latest, so none goes unseen and none floods the list."""
    standing = store.uncleared(alarm.kind, feature=alarm.feature)
    if standing is None:
        return [AlarmRaised.of(store.add_alarm(alarm), alarm)]
    if alarm.kind not in PER_INPUT:
        return []
    count = standing.count + 1
    message = f"the latest of {count} since {standing.raised_at}: {alarm.message}"
    store.repeat_alarm(standing.id, message, alarm.part)
    return [AlarmRepeated(standing.id, alarm.kind, alarm.part, count, message)]


# each raised about one input (a file, a reading): a run of them is one alarm that counts them
PER_INPUT = (AlarmKind.BAD_RECORD, AlarmKind.IMPLAUSIBLE, AlarmKind.FAULT)


def clear_alarms(store: Store, kinds: Iterable[str],
                 feature: str | None = None) -> list[AlarmCleared]:
    """Inside a transaction: the conditions behind these kinds of alarm went away (of
    `feature` and of the machine only, if a feature is given)."""
    return [AlarmCleared(i, kind) for kind in kinds for i in store.clear(kind, feature=feature)]


def publish_text(path: Path, text: str) -> None:
    """Atomically, readable by others."""
    with atomic_writer(path) as out:
        out.write(text.encode("utf-8"))


def alarm_file_name(alarm: Alarm) -> str:
    return f"alarm-{alarm.id:06d}-{alarm.kind}.json"


def sync_alarm_files(store: Store) -> list[Path]:
    """Make `<state>/alarms/` hold exactly one file per open alarm; returns the files."""
    folder = store.state_dir / ALARM_DIR
    folder.mkdir(exist_ok=True)
    wanted: dict[str, str] = {}
    for alarm in store.alarms(open_only=True):
        wanted[alarm_file_name(alarm)] = json.dumps(alarm.to_dict(), sort_keys=True) + "\n"
    for path in folder.glob("alarm-*.json"):
        if path.name not in wanted:
            path.unlink(missing_ok=True)
    files = []
    for name, text in wanted.items():
        path = folder / name
        try:
            same = path.read_text(encoding="utf-8") == text
        except FileNotFoundError:
            same = False
        if not same:
            publish_text(path, text)
        files.append(path)
    return files
