"""The `ncpost` command line (docs/interface.md). Each command is a thin shell over a module."""

from __future__ import annotations

import errno
import json
import math
import re
import signal
import sys
import threading
from decimal import Decimal, InvalidOperation
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from ncpost.errors import BadInput
from ncpost.terminal import printable

if TYPE_CHECKING:
    from ncpost.profile import Profile

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    # sub-commands and sub-apps inherit the option names from this context
    context_settings={"help_option_names": ["-h", "--help"]},
    help="NC post-processor and dimensional compensation for CNC batch grinding.",
)
gauge_app = typer.Typer(no_args_is_help=True, help="Read or emulate the MT 60K gauge counter.")
app.add_typer(gauge_app, name="gauge")

ProfileOpt = Annotated[
    str | None,
    typer.Option("--profile", "-p",
                 help="machine profile: TOML path or shipped name (see `ncpost profile list`)"),
]


def parse_params(items: list[str] | None) -> dict[str, float]:
    params: dict[str, float] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise BadInput(f"--param '{item}' is not of the form name=value", key="--param")
        try:
            params[key.strip()] = float(value)
        except ValueError:
            raise BadInput(f"--param {key}: '{value}' is not a number", key=key) from None
    return params


# --- replay (laws) -----------------------------------------------------------------------------
@app.command()
def replay(
    series: Annotated[Path, typer.Argument(help="CSV with part,dimension[,gauge_error]")],
    law: Annotated[str | None, typer.Option(help="law name (default: the profile's)")] = None,
    profile: ProfileOpt = None,
    param: Annotated[list[str] | None, typer.Option(help="law parameter name=value")] = None,
    gain: Annotated[float, typer.Option(help="real plant gain: dimension per unit com")] = 1.0,
    queue: Annotated[int | None, typer.Option(help="parts already in the queue")] = None,
    output: Annotated[Path | None, typer.Option("--output", "-o", help="CSV file")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as JSON")] = False,
    events: Annotated[bool, typer.Option(
        help="tell the law the series' process events (its `event` column)")] = True,
    feature: Annotated[str | None, typer.Option(help="the profile's feature to replay (default: its first); a series with a feature column: that feature's rows")] = None,  # noqa: E501
) -> None:
    """Closed-loop replay of a law on an uncompensated series."""
    from ncpost.fsutil import atomic_write_text
    from ncpost.laws import make_law
    from ncpost.profile import LAW_SETTINGS, load_profile, with_law_settings
    from ncpost.sim.replay import check_gain
    from ncpost.sim.replay import replay as run_replay
    from ncpost.sim.series import load_series

    whole = load_profile(profile)
    name = feature or whole.features[0].name
    prof = whole.for_feature(name)  # the feature's desired, tolerance, law and axis factor
    params = parse_params(param)
    prof = with_law_settings(prof, {k: params.pop(k) for k in LAW_SETTINGS if k in params})
    the_law = make_law(prof, law, params)
    data = load_series(series, name)
    if queue is not None and queue < 0:
        raise BadInput("--queue must be >= 0", key="--queue")
    q = prof.process.queue if queue is None else queue
    result = run_replay(data, the_law, gain=check_gain(gain), queue=q, events=events)
    if output is not None:
        atomic_write_text(output, result.to_csv())
    if as_json:
        typer.echo(json.dumps(result.summary()))
    elif output is None:
        typer.echo(result.to_csv(), nl=False)


# --- rewrite (gcode) ---------------------------------------------------------------------------
@app.command()
def rewrite(
    program: Annotated[Path, typer.Argument(help="the master NC program")],
    offset: Annotated[list[str], typer.Option(help="physical X movement in mm (diameter-mode X words move by twice this); with [[feature]] tables NAME=X, once per feature")],  # noqa: E501
    profile: ProfileOpt = None,
    output: Annotated[Path | None, typer.Option("--output", "-o", help="write here (atomically); default stdout")] = None,  # noqa: E501, UP045
    header_part: Annotated[int | None, typer.Option("--header-part", help="add the NCPOST header comment for this part number")] = None,  # noqa: E501, UP045
    com: Annotated[list[str] | None, typer.Option(help="COM= of the header (default: offset / axis_per_dimension); with features NAME=C")] = None,  # noqa: E501, UP045
    law: Annotated[list[str] | None, typer.Option(help="LAW= of the header (default: the profile's law); with features NAME=L")] = None,  # noqa: E501, UP045
    max_offset: Annotated[str | None, typer.Option("--max-offset", help="largest |offset| in mm (default: law.com_limit x |axis.axis_per_dimension|)")] = None,  # noqa: E501, UP045
) -> None:
    """Shift the X axis of one NC program by OFFSET mm (rounded to the profile's resolution).

    With [[feature]] tables in the profile, give one --offset NAME=X per feature: the X words of
    each feature's section move by its own offset, the others stay. An |offset| beyond the
    limit is refused (exit 2); one that rounds to 0 writes the program unchanged, with a note on
    stderr (exit 0)."""
    from ncpost.gcode import header_comment, rewrite_feature_file, rewrite_file
    from ncpost.profile import load_profile

    prof = load_profile(profile)
    limit = None if max_offset is None else decimal_option(max_offset, "--max-offset")
    if prof.has_features:
        offsets, headers = feature_offsets(prof, offset, limit, header_part, com or [],
                                           law or [])
        rewrite_feature_file(program, offsets, prof, output, headers=headers)
        return
    raw = decimal_option(single(offset, "--offset"), "--offset")
    rounded, note = checked_offset(raw, prof, limit)
    if note:
        print(f"ncpost: note: {note}", file=sys.stderr)
    header = None
    if header_part is not None:
        com_text, law_name = single(com or [None], "--com"), single(law or [None], "--law")
        header = header_comment(prof.nc.dialect, header_part,
                                header_com(rounded, prof.axis.axis_per_dimension, com_text),
                                rounded, law_name or prof.law.name)
    rewrite_file(program, rounded, prof, output, header=header)


def single(values: list[str | None], option: str) -> str | None:
    """The one value of an option that a profile without features takes once."""
    if len(values) != 1:
        raise BadInput(f"{option} is given {len(values)} times; without [[feature]] tables in "
                       "the profile it takes one value", key=option)
    value = values[0]
    if value is not None and re.fullmatch(r"[A-Za-z0-9_-]{1,32}=.*", value.strip()):
        raise BadInput(f"{option} {value!r}: NAME=VALUE is for a profile with [[feature]] "
                       "tables; this one has none (give the value alone)", key=option)
    return value


def named_values(items: list[str], option: str, names: tuple[str, ...]) -> dict[str, str]:
    """`NAME=VALUE` items of a repeated option, each a feature of `names`, each once."""
    found: dict[str, str] = {}
    for item in items:
        name, sep, value = item.strip().partition("=")
        if not sep or not name:
            raise BadInput(f"{option} {item!r}: the profile has features ({', '.join(names)}): "
                           f"give {option} NAME=VALUE for each", key=option)
        if name not in names:
            raise BadInput(f"{option} {item!r}: no feature {name!r} with a program section "
                           f"(features: {', '.join(names)})", key=option)
        if name in found:
            raise BadInput(f"{option} {item!r}: feature {name} is given twice", key=option)
        found[name] = value.strip()
    return found


def feature_offsets(prof: Profile, offset: list[str], limit: Decimal | None,
                    header_part: int | None, com: list[str], law: list[str]
                    ) -> tuple[dict[str, Decimal], list[str]]:
    """Each program feature's rounded offset (all required) and, with `header_part`, the
    header lines: one per feature, `NCPOST PART=.. COM=.. OFFSET=.. LAW=.. FEATURE=..`."""
    from ncpost.gcode import header_comment
    from ncpost.outputs import OutputKind

    features = [f for f in prof.features if f.output.kind == OutputKind.PROGRAM]
    names = tuple(f.name for f in features)
    given = named_values(offset, "--offset", names)
    missing = [name for name in names if name not in given]
    if missing:
        raise BadInput(f"no offset for feature {missing[0]}: give --offset NAME=X for every "
                       f"feature ({', '.join(names)})", key="--offset")
    coms, laws = named_values(com, "--com", names), named_values(law, "--law", names)
    offsets: dict[str, Decimal] = {}
    headers: list[str] = []
    for feature in features:
        option = f"--offset {feature.name}"
        raw = decimal_option(given[feature.name], option)
        rounded, note = checked_offset(raw, prof.for_feature(feature.name), limit,
                                       feature=feature.name)
        if note:
            print(f"ncpost: note: {note}", file=sys.stderr)
        offsets[feature.name] = rounded
        if header_part is not None:
            headers.append(header_comment(
                prof.nc.dialect, header_part,
                header_com(rounded, feature.axis_per_dimension, coms.get(feature.name),
                           f"--com {feature.name}"),
                rounded, laws.get(feature.name) or feature.law.name, feature.name))
    return offsets, headers


def header_com(rounded: Decimal, axis_per_dimension: float, text: str | None,
               option: str = "--com") -> Decimal:
    """COM= of a header: the option's value, else offset / axis_per_dimension (exact)."""
    from decimal import DivisionByZero, Inexact, localcontext

    if text is None:
        with localcontext() as ctx:
            ctx.traps[Inexact] = True
            try:
                return (rounded / Decimal(repr(axis_per_dimension))).normalize()
            except (Inexact, DivisionByZero):
                raise BadInput(f"give {option}: offset / axis_per_dimension is not an exact "
                               "decimal", key=option) from None
    return decimal_option(text, option).normalize()


def decimal_option(text: str, option: str) -> Decimal:
    try:
        value = Decimal(text.strip())
    except InvalidOperation:
        raise BadInput(f"{option} '{text}' is not a number", key=option) from None
    if not value.is_finite():
        raise BadInput(f"{option} '{text}' is not a finite number", key=option)
    return value


def offset_limit(profile: Profile, max_offset: Decimal | None = None,
                 feature: str | None = None) -> tuple[Decimal, str]:
    """The largest |offset| `rewrite` writes, and where it comes from: --max-offset, else the
    X movement of the largest compensation the service would ever apply (law.com_limit; a
    feature's own, for `feature`)."""
    if max_offset is not None:
        if max_offset < 0:
            raise BadInput(f"--max-offset {max_offset} must be >= 0", key="--max-offset")
        return max_offset, "--max-offset"
    com_limit = Decimal(repr(profile.law.com_limit))
    factor = abs(Decimal(repr(profile.axis.axis_per_dimension)))
    keys = ("law.com_limit", "axis.axis_per_dimension") if feature is None else (
        f"feature.{feature}.law.com_limit", f"feature.{feature}.axis_per_dimension")
    return (com_limit * factor).normalize(), f"{keys[0]} {com_limit} x |{keys[1]}| {factor}"


def checked_offset(raw: Decimal, profile: Profile, max_offset: Decimal | None = None,
                   feature: str | None = None) -> tuple[Decimal, str | None]:
    """The offset rounded to the profile's resolution, refused (BadInput) beyond the limit;
    with a note when a non-zero offset rounds to 0 (the program is then the master).
    `feature`: the offset is that feature's (`profile` as the feature sees it)."""
    from ncpost.gcode import round_offset

    limit, origin = offset_limit(profile, max_offset, feature)
    option = "--offset" if feature is None else f"--offset {feature}"
    resolution = Decimal(repr(profile.axis.resolution))
    where = f" in {profile.source}" if profile.source and max_offset is None else ""
    # far beyond the limit: refused before rounding, which could overflow on 1e999999
    rounded = round_offset(raw, profile) if abs(raw) <= limit + resolution else None
    if rounded is None or abs(rounded) > limit:
        raise BadInput(f"{raw} mm is beyond the limit of {limit} mm ({origin}{where}); "
                       "give --max-offset to allow more", key=option)
    if rounded == 0 and raw != 0:
        return rounded, (f"{option} {raw} rounds to 0 at axis.resolution {resolution} mm: "
                         "the program is written with its X values unchanged")
    return rounded, None


# --- gauge -------------------------------------------------------------------------------------
def _json_log(event: dict) -> None:
    """One JSON line per event on stderr, stamped, for a human or a log shipper."""
    from datetime import UTC, datetime

    from ncpost.gauge.records import format_timestamp

    print(json.dumps({"ts": format_timestamp(datetime.now(UTC)), **event}, default=str),
          file=sys.stderr, flush=True)


def _stop_on_signals() -> threading.Event:
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    return stop


@gauge_app.command("emulate")
def gauge_emulate(
    series: Annotated[Path, typer.Option(help="series CSV (part,dimension[,gauge_error]) to send")],
    port: Annotated[str | None, typer.Option(help="serial device or pyserial URL instead of a pty")] = None,  # noqa: E501
    interval: Annotated[float, typer.Option(help="free-running: seconds between lines; --every-stx: between new parts")] = 1.0,  # noqa: E501
    on_request: Annotated[bool, typer.Option("--on-request", help="one line per STX")] = False,
    every_stx: Annotated[bool, typer.Option("--every-stx", help="with --on-request: answer every STX with the part on display, as a real ND 28x")] = False,  # noqa: E501
    trigger_file: Annotated[Path | None, typer.Option(help="touch this file when a part is ready (for a listener with trigger = file)")] = None,  # noqa: E501
    profile: ProfileOpt = None,
    link: Annotated[Path | None, typer.Option(help="symlink to the current pty")] = None,
    fault: Annotated[list[str] | None, typer.Option(help="N=KIND spoils the N-th line; KIND: garbled, fault, lost, disconnect, xoff")] = None,  # noqa: E501
    outage: Annotated[float, typer.Option(help="seconds a disconnect fault lasts")] = 1.0,
) -> None:
    """Emulate the ND 28x counter; prints the device to connect to as its first line."""
    from ncpost.gauge.emulator import Emulator, parse_fault, series_readings
    from ncpost.gauge.serialport import check_port
    from ncpost.profile import load_profile
    from ncpost.sim.series import load_series

    prof = load_profile(profile)
    values = series_readings(load_series(series))
    for key, seconds in (("--interval", interval), ("--outage", outage)):
        if not (math.isfinite(seconds) and seconds >= 0):  # nan would pass a plain `< 0`
            raise BadInput(f"{key} must be a number of seconds >= 0 (got {seconds!r})", key=key)
    if port is not None:
        check_port(port)  # as the listener's: a bad URL is bad input, not a ValueError
    if every_stx and not on_request:
        raise BadInput("--every-stx answers STX: give --on-request too", key="--every-stx")
    faults: dict[int, list] = {}
    for number, kind in map(parse_fault, fault or []):
        faults.setdefault(number, []).append(kind)
    printed = []

    def log(event: dict) -> None:
        _json_log(event)
        if event["event"] == "gauge_emulator.reconnect" and event["path"] != printed[-1]:
            print(printable(event["path"]), flush=True)  # a new pty: say where it is now
            printed.append(event["path"])

    emulator = Emulator(values, port, profile=prof, on_request=on_request, interval=interval,
                        link=link, faults=faults, outage=outage, log=log, every_stx=every_stx,
                        trigger_file=trigger_file)
    stop = _stop_on_signals()
    with emulator:
        printed.append(emulator.path)
        print(printable(emulator.path), flush=True)
        emulator.run(stop)


@gauge_app.command("listen")
def gauge_listen(
    port: Annotated[str | None, typer.Option(help="serial device or pyserial URL, e.g. socket://HOST:PORT (default: the profile's gauge.port)")] = None,  # noqa: E501
    inbox: Annotated[Path | None, typer.Option(help="folder for the record files")] = None,
    profile: ProfileOpt = None,
    state: Annotated[Path | None, typer.Option(help="folder for the part counter (default: beside the inbox)")] = None,  # noqa: E501
    mode: Annotated[str | None, typer.Option(help="request or free (default: the profile's gauge.mode)")] = None,  # noqa: E501
    trigger_file: Annotated[Path | None, typer.Option(help="request mode: ask for a part when this file appears (sets trigger = file)")] = None,  # noqa: E501
) -> None:
    """Read gauge records from a serial port into inbox record files, until SIGTERM/SIGINT."""
    from ncpost.gauge.listener import Listener
    from ncpost.loop.config import folder_or_absent
    from ncpost.profile import load_profile, profile_relative

    prof = load_profile(profile)
    changes: dict[str, object] = {}
    if mode is not None:
        if mode not in ("request", "free"):
            raise BadInput(f"'{mode}' is not request or free", key="--mode")
        changes["mode"] = mode
        if mode == "free":  # the machine's contact triggers the counter: no request trigger
            changes.update(trigger=None, trigger_file=None, request_interval=0.0)
    if trigger_file is not None:
        changes.update(trigger="file", trigger_file=str(trigger_file.resolve()))
    if changes:
        prof = prof.with_gauge(**changes)
    port = port or prof.gauge.port
    if not port:
        raise BadInput("no port: give --port or set gauge.port in the profile", key="--port")
    inbox = inbox or profile_relative(prof, prof.service.inbox)
    if inbox is None:
        raise BadInput("no inbox: give --inbox or set service.inbox in the profile",
                       key="--inbox")
    folder_or_absent(inbox, "inbox")
    if state is not None:
        folder_or_absent(state, "state")
    listener = Listener(prof, port, inbox, state_dir=state, log=_json_log)
    listener.run(_stop_on_signals())


# --- serve, history (service, store) -----------------------------------------------------------
StateOpt = Annotated[Path, typer.Option("--state", help="the state folder of `ncpost serve`")]
ByOpt = Annotated[str | None, typer.Option(help="who (stored; default: the login name)")]
HttpOpt = Annotated[str | None, typer.Option(
    "--http", help="serve the operator page on HOST:PORT (loopback unless a host is given)")]
alarm_app = typer.Typer(no_args_is_help=True, help="List and acknowledge the service's alarms.")
app.add_typer(alarm_app, name="alarm")


@app.command()
def serve(
    profile: ProfileOpt = None,
    port: Annotated[str | None, typer.Option(help="gauge serial port or pyserial URL, e.g. socket://HOST:PORT (starts the listener)")] = None,  # noqa: E501
    inbox: Annotated[Path | None, typer.Option(help="inbox folder of record files")] = None,
    jobs: Annotated[Path | None, typer.Option(help="the machine's job folder")] = None,
    state: Annotated[Path | None, typer.Option(help="state folder: store, archive, alarms")] = None,
    master: Annotated[Path | None, typer.Option(help="master NC program")] = None,
    log_file: Annotated[Path | None, typer.Option(help="also log JSON lines here")] = None,
    http: HttpOpt = None,
) -> None:
    """The shop-floor service: listener + watcher + law + rewriter + drop, until SIGTERM/SIGINT."""
    from ncpost.loop.config import resolve_config
    from ncpost.loop.log import EventLog
    from ncpost.loop.run import run_service
    from ncpost.profile import load_profile

    config = resolve_config(load_profile(profile), port=port, inbox=inbox, jobs=jobs,
                            state=state, master=master, log_file=log_file)
    listen = _listen(http, config.profile.web.listen)
    log = EventLog(config.log_file)
    page = None
    if listen is not None:
        from ncpost.web.server import start_page

        page = start_page(config.state, config.profile, listen, log)
    try:
        run_service(config, log)
    finally:
        if page is not None:
            page.stop()


def _listen(http: str | None, profile_listen: str | None) -> str | None:
    """`--http` over the profile's `[web] listen`; a bad value is bad input (exit 2)."""
    if http is None:
        return profile_listen
    from ncpost.web.address import parse_listen

    try:
        parse_listen(http)
    except ValueError as exc:
        raise BadInput(str(exc), key="--http") from None
    return http


def _user() -> str:
    import getpass

    try:
        return getpass.getuser()
    except (KeyError, OSError):  # no login name (a container without passwd entry)
        return "unknown"


def _print_rows(rows: list[dict], columns: list[str]) -> None:
    text = [[("" if r[c] is None else printable(str(r[c]))) for c in columns] for r in rows]
    widths = [max([len(c)] + [len(t[i]) for t in text]) for i, c in enumerate(columns)]
    for line in [columns] + text:
        typer.echo("  ".join(v.ljust(w) for v, w in zip(line, widths, strict=True)).rstrip())


@app.command()
def history(
    state: StateOpt,
    as_json: Annotated[bool, typer.Option("--json", help="print the JSON list")] = False,
) -> None:
    """The decisions made so far, oldest first."""
    from ncpost.loop.store import Store

    with Store(state, create=False, check=True) as store:
        rows = store.history()
        events = [{**e, "event": e["kind"]} for e in store.events()]
        acknowledged = [a.acknowledgement() for a in store.alarms() if a.acked_at is not None]
    if as_json:
        typer.echo(json.dumps(rows))
        return
    # several features: which feature each row is of (one event row per feature it was told)
    several = len({r["feature"] for r in rows} | {e["feature"] for e in events}) > 1
    feature = ["feature"] if several else []
    _print_rows(rows, ["part", *feature, "measured", "action", "compensation_next",
                       "offset_next", "program", "reason"])
    if events:
        typer.echo("\nprocess events (each happened before that part was ground):")
        _print_rows(events, ["part", "event", *feature, "compensation_next", "program",
                             "record", "at"])
    if acknowledged:
        typer.echo("\nacknowledgements:")
        for line in acknowledged:
            typer.echo(f"  {line}")


@alarm_app.command("list")
def alarm_list(
    state: StateOpt,
    show_all: Annotated[bool, typer.Option("--all", help="closed alarms too")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="print a JSON list")] = False,
) -> None:
    """Open alarms (not acknowledged, or holding compensation until `ncpost resume`)."""
    from ncpost.loop.store import Store

    with Store(state, create=False, check=True) as store:
        rows = [a.to_dict() for a in store.alarms(open_only=not show_all)]
    if as_json:
        typer.echo(json.dumps(rows))
        return
    _print_rows(rows, ["id", "kind", "part", "stops_compensation", "raised_at", "cleared_at",
                       "acked_at", "acked_by", "ack_cause", "ack_action", "message"])


@alarm_app.command("ack")
def alarm_ack(
    state: StateOpt,
    ids: Annotated[list[int] | None, typer.Argument(help="alarm ids (see `alarm list`)")] = None,
    ack_all: Annotated[bool, typer.Option("--all", help="every unacknowledged alarm")] = False,
    note: Annotated[str | None, typer.Option(help="operator's note, stored")] = None,
    by: ByOpt = None,
    cause: Annotated[str | None, typer.Option(help="what caused it (see [web] ack_causes)")] = None,
    action: Annotated[str | None, typer.Option(help="what was done ([web] ack_actions)")] = None,
) -> None:
    """Acknowledge alarms; their files go. A holding alarm keeps holding until `ncpost resume`."""
    from ncpost.loop.alarms import sync_alarm_files
    from ncpost.loop.store import Store

    if not ids and not ack_all:
        raise BadInput("name the alarm ids to acknowledge, or --all", key="ids")
    with Store(state, create=False, check=True) as store:
        acked = store.ack(None if ack_all else list(ids or []), note, by=by or _user(),
                          cause=cause, action=action)
        sync_alarm_files(store)
        holding = store.holding()
    for alarm in acked:
        typer.echo(f"acknowledged alarm {alarm.id} ({printable(alarm.kind)})")
    if holding:
        typer.echo(f"still not compensating: {len(holding)} alarm(s) hold it; run `ncpost resume`")


@app.command()
def resume(
    state: StateOpt,
    note: Annotated[str | None, typer.Option(help="operator's note, stored")] = None,
    by: ByOpt = None,
) -> None:
    """Resume compensating after a holding alarm (acknowledges it): the next part is learned."""
    from ncpost.loop.alarms import AlarmKind, sync_alarm_files
    from ncpost.loop.store import Store

    own_command = (AlarmKind.STATE_MISMATCH,)
    with Store(state, create=False, check=True) as store:
        released = store.resume(note, by=by or _user(), keep=own_command)
        sync_alarm_files(store)
        kept = [a for a in store.holding() if a.kind in own_command]
    if not released and not kept:
        typer.echo("nothing to resume: compensation is not held")
    for alarm in released:
        typer.echo(f"resumed: released alarm {alarm.id} ({printable(alarm.kind)})")
    for alarm in kept:
        typer.echo(f"still held by alarm {alarm.id} ({printable(alarm.kind)}): see "
                   "`ncpost state --help`")


# --- state: a state that does not match the job folder, part number jumps ---------------------
state_app = typer.Typer(no_args_is_help=True, help="Settle a state that does not match the job "
                        "folder's program (alarm state_mismatch); confirm a part number jump.")
app.add_typer(state_app, name="state")


def _settle(state: Path, action: str, note: str | None) -> None:
    from ncpost.loop.alarms import sync_alarm_files
    from ncpost.loop.statecheck import settle
    from ncpost.loop.store import Store

    with Store(state, create=False, check=True) as store:
        base, released = settle(store, action, note)  # type: ignore[arg-type]
        sync_alarm_files(store)
    what = (f"adopted COM={base.com} from the job folder's program (PART={base.part}) as the "
            "compensation in force" if action == "adopt" else
            "reset to compensation 0: the service drops the master without shift")
    typer.echo(what)
    for alarm in released:
        typer.echo(f"released alarm {alarm.id} ({alarm.kind})")


@state_app.command("adopt")
def state_adopt(
    state: StateOpt,
    note: Annotated[str | None, typer.Option(help="operator's note, stored")] = None,
) -> None:
    """Take the COM in the job folder program's header as the compensation in force."""
    _settle(state, "adopt", note)


@state_app.command("confirm-part")
def state_confirm_part(
    part: Annotated[int, typer.Argument(help="the part number of the `part_jump` alarm")],
    state: StateOpt,
    note: Annotated[str | None, typer.Option(help="operator's note, stored")] = None,
) -> None:
    """Confirm a part number jump: the service learns the held reading of PART (and of any
    later held part) and counts on from there."""
    from ncpost.loop.alarms import AlarmKind, sync_alarm_files
    from ncpost.loop.history import CONFIRMED_PART
    from ncpost.loop.store import Store

    with Store(state, create=False, check=True) as store:
        held = [r for r in store.unconfirmed(part) if r.part == part]
        if not held:
            raise BadInput(f"no reading of part {part} is waiting for a confirmation",
                           source=store.path, key="part")
        with store.transaction():
            store.set_meta(CONFIRMED_PART, part)
            acked = store.release(AlarmKind.PART_JUMP, note)
        sync_alarm_files(store)
    typer.echo(f"confirmed part {part}: `ncpost serve` learns its reading now")
    for alarm in acked:
        typer.echo(f"acknowledged alarm {alarm.id} ({alarm.kind})")


@state_app.command("reset")
def state_reset(
    state: StateOpt,
    note: Annotated[str | None, typer.Option(help="operator's note, stored")] = None,
) -> None:
    """Start from compensation 0 (the job folder gets the master without shift)."""
    _settle(state, "reset", note)


# --- profile -----------------------------------------------------------------------------------
profile_app = typer.Typer(no_args_is_help=True, help="The machine profiles shipped with ncpost.")
app.add_typer(profile_app, name="profile")


@profile_app.command("list")
def profile_list() -> None:
    """The shipped profiles: name, dialect, law and what machine each describes."""
    from ncpost.profile_files import shipped_profiles

    found = shipped_profiles()
    _print_rows([vars(p) for p in found], ["name", "dialect", "law", "summary"])


@profile_app.command("show")
def profile_show(
    name: Annotated[str, typer.Argument(help="shipped profile name or TOML path")],
) -> None:
    """Print a profile's TOML (validated first; every key is commented)."""
    from ncpost.profile import load_profile, resolve_profile_path

    path = resolve_profile_path(name)
    load_profile(path)
    text = path.read_text(encoding="utf-8")
    typer.echo("\n".join(printable(line) for line in text.splitlines()))


@profile_app.command("init")
def profile_init(
    name: Annotated[str, typer.Argument(help="shipped profile name or TOML path")],
    folder: Annotated[Path, typer.Argument(help="folder to copy it into (made if missing)")],
) -> None:
    """Copy a profile and its master program into FOLDER to edit; never overwrites."""
    from ncpost.profile_files import init_profile

    for path in init_profile(name, folder):
        typer.echo(f"wrote {printable(str(path))}")


# --- process events ----------------------------------------------------------------------------
@app.command()
def event(
    kind: Annotated[str, typer.Argument(help="dress, wheel_change, restart or new_batch")],
    inbox: Annotated[Path, typer.Option(help="the inbox folder `ncpost serve` watches")],
    part: Annotated[int | None, typer.Option(
        help="the part it came before (default: the next part the service decides)")] = None,
    feature: Annotated[str | None, typer.Option(help="the feature it concerns")] = None,
) -> None:
    """Tell the service a process event happened (from a PLC, an NC macro or an operator)."""
    from datetime import UTC, datetime

    from ncpost.process_events import parse_event, write_event

    fields = {"event": kind, "at": datetime.now(UTC).isoformat()}
    fields |= {"part": part} if part is not None else {}
    fields |= {"feature": feature} if feature is not None else {}
    # the same strict reading the service applies, so a bad event never reaches the inbox;
    # its error names the argument or option the value came from
    try:
        checked = parse_event(json.dumps(fields))
    except BadInput as exc:
        option = {"event": "KIND", "part": "--part", "feature": "--feature"}.get(exc.key or "")
        raise BadInput(exc.problem, key=option or exc.key) from None
    typer.echo(write_event(inbox, checked))


# --- bench (scenarios, robust) -----------------------------------------------------------------
@app.command()
def bench(
    scenarios: Annotated[Path | None, typer.Option(
        help="folder of series CSVs (default: the shipped suite)")] = None,
    profile: ProfileOpt = None,
    gain: Annotated[float | None, typer.Option(
        help="run every scenario with this plant gain instead of its own")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the figures as JSON")] = False,
    events: Annotated[bool, typer.Option(
        help="tell the laws the scenarios' process events (the `event` column)")] = True,
) -> None:
    """Every law on every scenario, side by side; the best figure of each row is marked *."""
    from rich.console import Console

    from ncpost.profile import load_profile
    from ncpost.sim.bench import load_scenarios, run_bench, run_limits, table
    from ncpost.sim.replay import check_gain

    if gain is not None:
        check_gain(gain)
    prof = load_profile(profile)
    suite = load_scenarios(scenarios)
    results = run_bench(suite, prof, gain=gain, events=events)
    if as_json:
        typer.echo(json.dumps({"scenarios": results}))
        return
    title = "ncpost bench" + (f" (plant gain {gain:g} everywhere)" if gain is not None else "")
    title += "" if events else " (laws not told the events)"
    limits = run_limits(suite, prof, gain=gain)
    shown = {rich_text(name): figures for name, figures in results.items()}  # file names
    limits = {rich_text(name): figures for name, figures in limits.items()}
    Console(width=max(Console().width, 190)).print(table(shown, title, limits))


def rich_text(text: object) -> str:
    """Text from files for a rich console: control characters escaped, no markup."""
    from rich.markup import escape

    return escape(printable(str(text)))


# --- demo, report ------------------------------------------------------------------------------
@app.command()
def demo(
    scenario: Annotated[str, typer.Option(help="shipped scenario name or a series CSV")] = "table2",
    law: Annotated[str, typer.Option(help="law the service runs")] = "smtilc",
    parts: Annotated[int | None, typer.Option(help="only the first N parts")] = None,
    speed: Annotated[float, typer.Option(help="grinding cycles faster (>1) or slower")] = 1.0,
    noise: Annotated[float, typer.Option(help="process noise sigma (mm)")] = 0.0,
    seed: Annotated[int, typer.Option(help="noise seed")] = 1,
    keep: Annotated[bool, typer.Option(help="keep the demo's folders")] = False,
    chart: Annotated[Path, typer.Option(help="where the run chart PNG goes")] = Path(
        "ncpost-demo.png"),
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as JSON")] = False,
    http: HttpOpt = None,
    control: Annotated[str, typer.Option(
        help="simulated, or linuxcnc: a headless LinuxCNC executes every part's program "
             "(docs/linuxcnc.md)")] = "simulated",
    output: Annotated[str, typer.Option(
        help="program: the service drops each rewritten program; tool-offset (with --control "
             "linuxcnc): it keeps the wheel's X offset in LinuxCNC's tool table and LinuxCNC "
             "runs the released master")] = "program",
) -> None:
    """The whole loop on a simulated grinder: emulated gauge, `ncpost serve`, run chart."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn
    from rich.table import Table

    from ncpost.sim.demo import Demo, summary_table

    console = Console(stderr=as_json)
    listen = _listen(http, None)
    run = Demo(scenario=scenario, law=law, parts=parts, speed=speed, noise=noise, seed=seed,
               keep=keep, chart=chart, http=listen, control=control, output=output)
    # SIGTERM unwinds like Ctrl-C, so the service is stopped and the folders go
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    console.print(f"demo folders: {rich_text(run.folder)}")
    if listen is not None:
        from ncpost.web.address import parse_listen, url_of

        console.print(f"operator page: {url_of(*parse_listen(listen))} (token for writes: "
                      f"{run.folder / 'state' / 'web-token'})")
    try:
        with Progress("grinding", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      console=console, transient=as_json) as bar:
            task = bar.add_task("parts", total=len(run.series))
            result = run.run(lambda done, total: bar.update(task, completed=done))
    finally:
        run.cleanup()
    if as_json:
        typer.echo(json.dumps(result.to_dict()))
        return
    shown = result.features or {"": result}  # one table per feature
    for name, one in shown.items():
        named = f" {name}" if name else ""
        title = f"{one.scenario}{named}: law {one.law}, {len(run.series)} parts"
        table = Table(title=rich_text(title))
        for column in ("", "without compensation", "with compensation"):
            table.add_column(column)
        for row in summary_table(one, paper=scenario == "table2" and parts is None):
            table.add_row(*row)
        console.print(table)
    if result.seconds_per_part is not None:
        console.print(f"LinuxCNC: {result.seconds_per_part:.1f} s per part (one program run)")
    console.print(f"run chart: {rich_text(result.chart)}")
    if keep:
        console.print(f"folders kept: {rich_text(result.folder)}")


@app.command()
def report(
    state: Annotated[Path, typer.Option("--state", help="the state folder of `ncpost serve`")],
    output: Annotated[Path, typer.Option("--output", "-o", help="report file, .png or .html")],
    profile: ProfileOpt = None,
) -> None:
    """Run chart and capability summary of what the service saw."""
    from ncpost.profile import load_profile
    from ncpost.sim.report import capability_line, runs_from_state, summary_rows, write_report

    runs = runs_from_state(state, load_profile(profile) if profile else None)
    write_report(runs, output)
    if len(runs) == 1:
        for name, value in summary_rows(runs[0].capability(), runs[0].wear()):
            typer.echo(f"{name}: {value}")
    else:  # one capability row per feature
        for run in runs:
            typer.echo(printable(capability_line(run)))
    typer.echo(f"report: {printable(str(output))}")


# --- the plant: export, plant page (ncpost.plant) ------------------------------------------------
@app.command()
def export(
    state: StateOpt,
    output: Annotated[Path, typer.Option("--output", "-o", help="the file to write (atomically)")],  # noqa: E501
    fmt: Annotated[str, typer.Option("--format", help="dfq (Q-DAS AQDEF) or csv")] = "dfq",
    profile: ProfileOpt = None,
) -> None:
    """Every reading of a state folder, for qs-STAT (.dfq) or a spreadsheet (.csv)."""
    from ncpost.plant.export import export as run_export

    count = run_export(state, fmt, output, profile)
    typer.echo(f"{count} readings: {output}")



@app.command()
def plant(
    mqtt: Annotated[str, typer.Option("--mqtt", help="the broker: mqtt://HOST:PORT or mqtts://HOST:PORT")],  # noqa: E501
    http: Annotated[str, typer.Option("--http", help="where the page listens, HOST:PORT (loopback unless a host is given)")] = "127.0.0.1:8090",  # noqa: E501
    username: Annotated[str | None, typer.Option(help="broker user")] = None,
    password_file: Annotated[Path | None, typer.Option(help="file whose first line is the broker password")] = None,  # noqa: E501
    ca_file: Annotated[Path | None, typer.Option(help="mqtts: the broker's CA certificates")] = None,  # noqa: E501
) -> None:
    """One page for every machine that publishes to the broker, until SIGTERM/SIGINT."""
    from ncpost.plant.page import run_plant

    password = None
    if password_file is not None:
        try:
            password = password_file.read_text(encoding="utf-8").splitlines()[0]
        except (OSError, IndexError, UnicodeDecodeError) as exc:
            raise BadInput(f"cannot read the password: {exc}", source=password_file) from None
    run_plant(mqtt, http, username=username, password=password, ca_file=ca_file,
              log=lambda line: typer.echo(line, err=True))


def package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("ncpost")
    except PackageNotFoundError:  # a source tree that was never installed
        from ncpost import __version__

        return __version__


def _show_version(value: bool) -> None:
    if value:
        typer.echo(f"ncpost {package_version()}")
        raise typer.Exit()


_version_source = typer.Typer()


@_version_source.command()
def _version_holder(
    version: Annotated[bool, typer.Option(
        "--version", callback=_show_version, is_eager=True, expose_value=False,
        help="Print the version and exit.")] = False,
) -> None:
    """Only here to let typer build the `--version` option that every command gets."""


@cache  # built once: a run in a test process (tests/conftest.py `cli`) reuses it
def command_tree():  # a click command (click is vendored inside typer)
    """The app as one click command, `--version` added to it and every sub-command."""
    version_option = typer.main.get_command(_version_source).params[0]
    root = typer.main.get_command(app)
    pending = [root]
    while pending:
        command = pending.pop()
        command.params.append(version_option)
        pending.extend(getattr(command, "commands", {}).values())
    return root


def run(argv: list[str] | None = None) -> int:
    """The command line on `argv` (default: sys.argv): bad input is one line on stderr and
    exit code 2; anything else that fails exit code 1."""
    try:
        code = command_tree().main(argv, prog_name="ncpost", standalone_mode=False)
    except BadInput as exc:
        print(f"ncpost: {exc.one_line()}", file=sys.stderr)
        return 2
    except typer.Exit as exc:
        return exc.exit_code
    except typer.Abort:
        print("ncpost: aborted", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except OSError as exc:
        if exc.errno not in PATH_ERRNOS or not (exc.filename2 or exc.filename):
            return _failed(exc)
        # a path the user gave that cannot be one (a folder for a file, a file in a folder's
        # place, no such folder): bad input, named; a rename names its destination second
        where = exc.filename2 or exc.filename
        print(f"ncpost: {BadInput(exc.strerror or str(exc), source=where).one_line()}",
              file=sys.stderr)
        return 2
    except Exception as exc:  # the last line of defence: one line, never a traceback wall
        if hasattr(exc, "show") and hasattr(exc, "exit_code"):  # click's usage errors
            exc.show()
            return exc.exit_code
        return _failed(exc)
    return code if isinstance(code, int) else 0  # what ctx.exit(n) / typer.Exit(n) asked for


# errors of a path itself, which the user can fix (not a full disk, not an I/O error)
PATH_ERRNOS = frozenset({errno.ENOENT, errno.ENOTDIR, errno.EISDIR, errno.EEXIST, errno.EACCES,
                         errno.EPERM, errno.EROFS, errno.ENAMETOOLONG, errno.ELOOP})


def _failed(exc: Exception) -> int:
    print(printable(f"ncpost: error: {type(exc).__name__}: {exc}"), file=sys.stderr)
    return 1


def main() -> None:
    """The `ncpost` entry point."""
    sys.exit(run())
