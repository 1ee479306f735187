#!/usr/bin/python3
"""Bridge between ncpost and LinuxCNC's Python module, run with Debian's /usr/bin/python3.

The `linuxcnc` module is built only for the system Python, not for ncpost's venv, so ncpost
starts this script and talks JSON lines over its stdin/stdout: one request object per line,
one answer per line, `{"ok": true, ...}` or `{"ok": false, "error": "...", "kind": "..."}`;
a long request (a program run) sends `{"progress": true}` lines before its answer.
Standard library and `linuxcnc` only: it must not import ncpost.

Each request makes fresh stat/command channels: after LinuxCNC is stopped an old channel keeps
reading the last shared-memory snapshot, and a restarted LinuxCNC would not be seen.
Numbers travel as strings (repr of the control's double) so that the caller can make Decimals.
"""

import json
import os
import sys
import time

import linuxcnc

INTERP = {
    linuxcnc.INTERP_IDLE: "idle",
    linuxcnc.INTERP_READING: "reading",
    linuxcnc.INTERP_PAUSED: "paused",
    linuxcnc.INTERP_WAITING: "waiting",
}
MODES = {linuxcnc.MODE_MANUAL: "manual", linuxcnc.MODE_AUTO: "auto", linuxcnc.MODE_MDI: "mdi"}


class Refused(Exception):
    """The control is up but will not do this now (busy, not homed, timeout)."""


EXPECTED_INI = os.environ.get("NCPOST_LINUXCNC_INI")
SETTLED = 1e-9  # mm: feedback this close to the command is at rest (resolutions are >= 1e-4)


def use_nml_file_of(ini_path):
    """A machine whose INI names its own [EMC] NML_FILE is reached through that file."""
    name = linuxcnc.ini(ini_path).find("EMC", "NML_FILE")
    if name:
        linuxcnc.nmlfile = os.path.join(os.path.dirname(ini_path), name)


def channels():
    try:
        status = linuxcnc.stat()
        status.poll()
        command = linuxcnc.command()
    except (linuxcnc.error, SystemError) as error:  # SystemError: NML buffer not ready yet
        raise ConnectionError(f"LinuxCNC is not running ({error})") from error
    running = os.path.realpath(status.ini_filename)
    if EXPECTED_INI and running != os.path.realpath(EXPECTED_INI):
        # never write into another machine's (or a leftover sim's) tool table
        raise ConnectionError(f"the running LinuxCNC uses {running}, not {EXPECTED_INI}")
    return status, command


def snapshot(status):
    tools = {str(entry.id): repr(entry.xoffset) for entry in status.tool_table if entry.id > 0}
    return {
        "interp": INTERP.get(status.interp_state, str(status.interp_state)),
        "mode": MODES.get(status.task_mode, str(status.task_mode)),
        "on": status.task_state == linuxcnc.STATE_ON,
        "homed": all(joint["homed"] for joint in status.joint[: status.joints]),
        "tools": tools,
        "x": repr(status.actual_position[0]),
        "line": status.current_line,
        "file": status.file,
        "tool_table_file": status.ini_filename and tool_table_file(status.ini_filename),
    }


def tool_table_file(ini_path):
    ini = linuxcnc.ini(ini_path)
    name = ini.find("EMCIO", "TOOL_TABLE")
    return name and os.path.join(os.path.dirname(ini_path), name)


def wait_command(command, timeout):
    if command.wait_complete(timeout) == -1:
        raise Refused(f"LinuxCNC did not complete the command within {timeout} s")


def require_idle(status):
    status.poll()
    if status.interp_state != linuxcnc.INTERP_IDLE:
        raise Refused("busy: the interpreter is not idle (a program or MDI command runs)")
    if status.task_state != linuxcnc.STATE_ON or not all(
        joint["homed"] for joint in status.joint[: status.joints]
    ):
        raise Refused("not ready: the machine is not on and homed")


def mdi(status, command, line, timeout):
    require_idle(status)
    command.mode(linuxcnc.MODE_MDI)
    wait_command(command, timeout)
    status.poll()
    if status.task_mode != linuxcnc.MODE_MDI:
        raise Refused("busy: LinuxCNC refused MDI mode")
    command.mdi(line)
    wait_command(command, timeout)
    deadline = time.monotonic() + timeout
    while True:  # wait_complete only says the command was accepted, not that it ran
        status.poll()
        if status.interp_state == linuxcnc.INTERP_IDLE:
            return
        if time.monotonic() > deadline:
            raise Refused(f"MDI {line!r} still running after {timeout} s")
        time.sleep(0.005)


def start_program(status, command, path, timeout):
    require_idle(status)
    command.mode(linuxcnc.MODE_AUTO)
    wait_command(command, timeout)
    command.program_open(path)
    wait_command(command, timeout)
    command.auto(linuxcnc.AUTO_RUN, 0)  # no wait_complete: it lasts the whole program
    deadline = time.monotonic() + timeout
    while status.poll() or status.interp_state == linuxcnc.INTERP_IDLE:
        if time.monotonic() > deadline:  # the interpreter starts a moment after the run
            raise Refused(f"the program did not start within {timeout} s")
        time.sleep(0.002)


def progress_mark(status):
    """What changes while a program makes progress (a move, a dwell counting down, the next
    block); equal marks for `stall` s mean LinuxCNC is stuck, however slowly it runs."""
    return (status.exec_state, status.interp_state, status.motion_line, status.current_line,
            status.queue, tuple(status.actual_position), round(status.delay_left, 3))


def at_rest_in_dwell(status, line):
    """The task dwells after the block of `line`, and X's feedback has reached the commanded
    end of that block.

    Only the task's own fields name the dwell: `exec_state` and `current_line` (during a G4
    the line of the block before it). Not `motion_line`, `queue` or `current_vel`, which come
    from the servo thread: starved of CPU it catches up in bursts, and they then lag or jump
    (one run showed `motion_line` at the block before the finishing pass while X stood at its
    end; the old sampling read X after the back-off once, 0.5 mm off). The feedback trails
    the command by a few servo cycles: a reading before they agree is not at rest (they then
    agree to the last bits of a double; the joint-to-axis arithmetic leaves those)."""
    return (status.exec_state == linuxcnc.EXEC_WAITING_FOR_DELAY
            and status.current_line == line
            and abs(status.actual_position[0] - status.position[0]) < SETTLED)


def sample_x_in_dwell(status, line, stall, beat):
    """Run the program to its end; the X axis position while LinuxCNC's task dwelt (G4) after
    the move of `line` (the spark-out after the finishing pass), as a string; None if it never
    dwelt there.

    No timing is involved: the task starts a dwell only once motion is done (the queue empty,
    in position) and sends the next move only after the dwell, so every status that shows the
    task dwelling shows X at rest at the end of `line`'s move, however late the task, the
    servo thread or this process run. Each of them is read; they must all agree. The run is
    stopped as stuck only after `stall` s without any change in the status; `beat()` tells the
    caller at least once a second that the program is still making progress."""
    errors = linuxcnc.error_channel()
    seen = set()
    mark, moved_at = None, time.monotonic()
    beat_at = moved_at
    while True:
        status.poll()
        error = errors.poll()
        if error:
            raise Refused(f"LinuxCNC: {error[1]}")
        if at_rest_in_dwell(status, line):
            seen.add(repr(status.actual_position[0]))
        if status.interp_state == linuxcnc.INTERP_IDLE:
            break
        now = time.monotonic()
        if progress_mark(status) != mark:
            mark, moved_at = progress_mark(status), now
        elif now - moved_at > stall:
            raise Refused(
                f"the program made no progress for {stall} s (interp {status.interp_state}, "
                f"exec {status.exec_state}, task {status.task_state}, paused {status.paused}, "
                f"line {status.current_line}, motion line {status.motion_line}, "
                f"queue {status.queue}, velocity {status.current_vel})")
        if now - beat_at >= 1.0:
            beat()
            beat_at = now
        time.sleep(0.001)
    if len(seen) > 1:
        raise Refused(f"X was not at rest while LinuxCNC dwelt after line {line}: "
                      f"{sorted(seen)}")
    return next(iter(seen), None)


def handle(request, beat):
    status, command = channels()
    op = request["op"]
    timeout = float(request.get("timeout", 10.0))
    if op == "status":
        pass
    elif op == "set_tool_x":
        mdi(status, command, f"G10 L1 P{int(request['tool'])} X{request['x']}", timeout)
    elif op == "mdi":
        mdi(status, command, request["line"], timeout)
    elif op == "feed_override":
        command.feedrate(float(request["scale"]))
    elif op == "run":
        start_program(status, command, request["path"], timeout)
    elif op == "run_and_sample":
        start_program(status, command, request["path"], timeout)
        sampled = sample_x_in_dwell(status, int(request["line"]), float(request["stall"]),
                                    beat)
        return {**snapshot(status), "sampled_x": sampled}
    else:
        raise ValueError(f"unknown op {op!r}")
    status.poll()
    return snapshot(status)


def own_stdout():
    """The answers' channel: the real stdout, kept for JSON lines only. LinuxCNC's C library
    prints its own messages to fd 1 ("No such file or directory" while NML comes up): those
    go to stderr, never between two answers."""
    answers = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    return answers


def main():
    answers = own_stdout()
    if EXPECTED_INI:
        use_nml_file_of(EXPECTED_INI)
    def beat():  # still at work on the request: the caller's wait starts again
        reply(answers, {"progress": True})

    for line in sys.stdin:
        try:
            answer = {"ok": True, **handle(json.loads(line), beat)}
        except ConnectionError as error:
            answer = {"ok": False, "kind": "unavailable", "error": str(error)}
            reply(answers, answer)
            return  # after a failed attach the module does not reconnect: ncpost starts anew
        except Refused as error:
            answer = {"ok": False, "kind": "refused", "error": str(error)}
        except Exception as error:  # noqa: BLE001 - one bad request must not end the bridge
            answer = {"ok": False, "kind": "error", "error": f"{type(error).__name__}: {error}"}
        reply(answers, answer)


def reply(answers, answer):
    answers.write(json.dumps(answer) + "\n")
    answers.flush()


if __name__ == "__main__":
    main()
