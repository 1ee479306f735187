"""What the service checks once at start, before the first reading."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

from ncpost.gcode import program_filename
from ncpost.laws import make_law
from ncpost.loop.alarms import AlarmKind
from ncpost.loop.config import ServiceConfig
from ncpost.loop.master import program_carries
from ncpost.loop.statecheck import JobProgram, disagreement, job_program
from ncpost.loop.store import NewAlarm, Store
from ncpost.profile import Profile


def remove_temporaries(config: ServiceConfig, folders: Iterable[Path],
                       log: Callable[..., None]) -> None:
    """Temp files our atomic writes leave when killed mid-write (never a finished file):
    in the job folder (the program's, each offset program's), the alarm files' folder and
    `folders` (the archive's)."""
    jobs = [program_filename(config.profile), *own_job_files(config.profile)]
    patterns = [*((config.jobs, f".{name}.*.tmp") for name in jobs),
                (config.state / "alarms", ".alarm-*.tmp"),
                *((folder, ".*.tmp") for folder in folders)]
    for folder, pattern in patterns:
        for path in folder.glob(pattern):
            log("temporary_removed", path=str(path))
            path.unlink(missing_ok=True)


def own_job_files(profile: Profile) -> list[str]:
    """The job-folder files the features' own outputs write (offset programs)."""
    from ncpost.outputs.kinds import OffsetProgramOutput

    return [f.output.file for f in profile.features
            if isinstance(f.output, OffsetProgramOutput)]


def unexplained_program(config: ServiceConfig, store: Store, fresh: str | None
                        ) -> tuple[JobProgram, NewAlarm] | None:
    """A program of ours in the job folder that this state does not explain, and the alarm
    that holds until `ncpost state adopt` or `reset`; None when the state explains it."""
    path = config.jobs / program_filename(config.profile)
    program = job_program(path)
    if program is None:
        return None
    why = disagreement(store, program, config.profile.process.queue,
                       program_carries(config.profile))
    if why is None:
        return None
    state = config.state
    origin = f" ({fresh})" if fresh else ""
    message = (f"{path} has the header PART={program.part} COM={program.com}, but {why}"
               f"{origin}: holding. `ncpost state adopt --state {state}` takes "
               f"COM={program.com} as the compensation in force; `ncpost state reset "
               f"--state {state}` starts from 0")
    return program, NewAlarm(AlarmKind.STATE_MISMATCH, message, None, stops=True)


def note_config(store: Store, config: ServiceConfig, log: Callable[..., None]) -> None:
    """The profile's law and queue at the first start; a later start with others says so.
    Of the law, its name and parameters stay as the state has them (what it learned was
    learned under them); the machine's settings (target, tolerance, limits, axis) are the
    profile's of now (`under_settings`), and a change of them is logged too."""
    profile = config.profile
    wanted = {"law": make_law(profile).state(), "queue": profile.process.queue}
    with store.transaction():
        first = store.meta("config")
        if first is None:  # the profile's path too, for `ncpost report`
            store.set_meta("config", {**wanted, "profile": profile.source})
    if first is None or store.latest_decision() is None:
        return
    before, now = first.get("law") or {}, wanted["law"]
    if ({k: before.get(k) for k in ("law", "params")} != {k: now[k] for k in ("law", "params")}
            or first.get("queue") != wanted["queue"]):
        log("config_changed", detail="the profile's law or queue differs from the one this "
            "state started with; continuing with the stored law state (use a new --state "
            "folder to start a new law)")
    old = before.get("settings") or {}
    changed = {k: (old.get(k), v) for k, v in now["settings"].items() if old.get(k) != v}
    if changed:
        what = ", ".join(f"{k} {a} -> {b}" for k, (a, b) in sorted(changed.items()))
        log("config_changed", detail=f"the profile's settings differ from the first start's "
            f"({what}): the profile's are used from now on, what the law learned is kept")
        with store.transaction():
            store.set_meta("config", {**first, "law": {**before, "settings": now["settings"]}})
