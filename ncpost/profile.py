"""Machine profiles: one validated TOML file per machine, so a typo never reaches a grinder."""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from importlib.resources import files
from pathlib import Path
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from ncpost.errors import BadInput
from ncpost.laws.registry import check_law
from ncpost.loop.alarms import AlarmKind
from ncpost.names import FEATURE_NAME, FEATURE_RULE
from ncpost.outputs import OutputConfig, OutputKind, ProgramOutput, load_output


def shipped_folder(name: str) -> Path:
    """A folder shipped with ncpost: inside the installed package (a wheel), else the
    repository's top-level folder of that name (the source of the package data)."""
    installed = files("ncpost") / name
    if installed.is_dir():
        return Path(str(installed))
    return Path(__file__).resolve().parent.parent / name


PROFILE_DIR = shipped_folder("machine_profiles")
DEFAULT_PROFILE_NAME = "paper_insert_grinder"
MAIN_FEATURE = "main"  # the one feature of a profile without [[feature]] tables


class _Section(BaseModel):
    # inf and nan are valid TOML floats but never a valid size, limit or factor
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class Process(_Section):
    desired: float = Field(9.435, gt=0)
    tolerance: float = Field(0.005, gt=0)
    unit: Literal["mm", "inch"] = "mm"
    # Parts already ground but not yet measured when a reading arrives.
    queue: int = Field(0, ge=0, le=10)


class LawSettings(_Section):
    name: str = "smtilc"
    e_lim: float = Field(0.003, ge=0)
    c_max: float = Field(0.01, gt=0)
    com_limit: float = Field(0.05, gt=0)
    params: dict[str, float] = Field(default_factory=dict)


class Axis(_Section):
    axis_per_dimension: float = 0.5
    resolution: float = Field(0.0001, gt=0)

    @model_validator(mode="after")
    def _nonzero(self) -> Axis:
        if self.axis_per_dimension == 0:
            raise ValueError("axis_per_dimension must not be 0 (X would never move)")
        return self


class Nc(_Section):
    # A registered dialect's name (ncpost.gcode.base: the shipped ones and any plug-in's).
    dialect: str = "fanuc"
    strategy: Literal["coordinates", "work-shift"] = "coordinates"
    master: str | None = None
    # Names the file dropped into the job folder: letters, digits, '_' or '-', no path.
    program_name: str = Field("O1234", pattern=r"^[A-Za-z0-9_][A-Za-z0-9_-]{0,31}$")
    extension: str = Field(".nc", pattern=r"^(\.[A-Za-z0-9_]{1,8})?$")
    # The program's X words are diameters (lathe-type FANUC); G7/DIAMON are tracked per program.
    diameter_mode: bool = False
    # How the control reads an X word without a decimal point (FANUC): refused unless said.
    no_decimal_point: Literal["refuse", "calculator", "increments"] = "refuse"
    increment: float = Field(0.001, gt=0)
    # What to do with offset-setting words (G92, G52, G10, TRANS, ...) and G28/G30.
    offset_words: Literal["refuse", "pass"] = "refuse"
    # FANUC G70-G79: refused, or "lathe": G70-G76 are a lathe's multiple repetitive cycles.
    fanuc_cycles: Literal["refuse", "lathe"] = "refuse"
    # The control's power-up modes, as LinuxCNC's RS274NGC_STARTUP_CODE ("G17 G21 G90"): an X
    # before the program sets G90/G91 or its unit is then read in these. None: not known.
    startup_modes: str | None = Field(None, max_length=200)

    @field_validator("dialect")
    @classmethod
    def _registered(cls, name: str) -> str:
        from ncpost.gcode.base import dialect_names, unknown_dialect  # the dialects' registry

        if name not in dialect_names():
            raise ValueError(unknown_dialect(name))
        return name

    @field_validator("fanuc_cycles")
    @classmethod
    def _fanuc_only(cls, value: str, info: ValidationInfo) -> str:
        if value != "refuse" and info.data.get("dialect") != "fanuc":
            raise ValueError(f"{value!r} is for dialect fanuc only")
        return value

    @field_validator("startup_modes")
    @classmethod
    def _startup_modes(cls, text: str | None, info: ValidationInfo) -> str | None:
        from ncpost.gcode.base import startup_problem

        if text is None or "dialect" not in info.data:
            return text
        problem = startup_problem(cls.model_construct(**info.data), text)
        if problem is not None:
            raise ValueError(f"{text!r}: {problem}")
        return text


# Request mode asks the counter for a reading when a part is ready; these say when that is.
TRIGGER_LINES = ("dsr", "cts", "ri", "cd")  # modem-status lines pyserial reads
Trigger = Literal["dsr", "cts", "ri", "cd", "file", "interval"]
# The shortest cycle `trigger = "interval"` may assume: a real counter answers every STX with
# what it shows, so each poll is taken for a part (a poll at once turned one reading into 410).
MIN_REQUEST_INTERVAL = 5.0


class Gauge(_Section):
    name: str = "MT60K-1"
    port: str | None = None
    # The counter's protocol, a module in ncpost/gauge/protocols (see docs/gauge.md).
    protocol: str = Field("nd28x", validate_default=True)
    baudrate: int = Field(9600, gt=0)
    bytesize: Literal[5, 6, 7, 8] = 7
    parity: Literal["N", "E", "O", "M", "S"] = "E"
    stopbits: Literal[1, 1.5, 2] = 2
    # The shipped profiles' mode, so a missing profile file changes nothing (see load_profile).
    mode: Literal["request", "free"] = "free"
    # Request mode: what says a part is ready to be read (required there, refused in free mode).
    trigger: Trigger | None = Field(None, validate_default=True)
    # trigger = "file": the file the machine creates per part (consumed by the listener);
    # relative to the profile file; default beside the gauge state (state/gauge/part-ready).
    trigger_file: str | None = Field(None, validate_default=True)
    # A modem-line trigger counts once the line has been active this long (contact bounce).
    trigger_debounce: float = Field(0.05, ge=0, le=2)
    timeout: float = Field(1.0, gt=0)
    retries: int = Field(3, ge=0)
    range_min: float = 0.0
    range_max: float = Field(60.0, gt=0)
    # Readings further than this from `desired` are rejected as implausible.
    plausible_band: float = Field(0.5, gt=0)
    # trigger = "interval": seconds from one reading to the next STX, the machine's cycle time.
    request_interval: float = Field(0.0, ge=0, validate_default=True)
    # Several features per part: the feature of each line of a part, in the order the counter
    # sends them (default: the profile's [[feature]] order), and what one trigger (the
    # machine's contact, an STX) brings: "every-feature" (a multi-channel counter sends one
    # line per channel) or "one-feature" (each trigger is the next feature's line).
    feature_order: tuple[str, ...] | None = Field(None, min_length=1)
    per_trigger: Literal["every-feature", "one-feature"] = "every-feature"
    # While the port is away or the counter gives no reading: first wait, doubled up to the max.
    backoff_initial: float = Field(0.5, gt=0)
    backoff_max: float = Field(30.0, gt=0)
    # The series characters (a line's column 15) whose value is the part's size: A (actual)
    # and blank (a single measurement); S (a series' minimum) or G (its maximum) where the
    # counter is set to send that as the size. A line of another series is no size: rejected
    # as implausible, never learned from.
    series: str = Field("A ", validate_default=True)

    @field_validator("series")
    @classmethod
    def _size_series(cls, chars: str) -> str:
        from ncpost.gauge.records import SERIES_CHARS

        if not chars:
            raise ValueError('name at least one series character: "A" (actual), " " (single), '
                             '"S" (min) or "G" (max)')
        if "D" in chars:
            raise ValueError("D is the difference of a series (its max - min), never a part's "
                             "size")
        unknown = sorted({c for c in chars if c not in SERIES_CHARS})
        if unknown:
            raise ValueError(f"{''.join(unknown)!r} is no series character (A, S, G or blank)")
        if len(set(chars)) != len(chars):
            raise ValueError("a series character is named twice")
        return chars

    @field_validator("protocol")
    @classmethod
    def _known_protocol(cls, name: str) -> str:
        from ncpost.gauge.protocols import find_protocol

        find_protocol(name)  # ValueError naming the known ones
        return name

    @field_validator("trigger")
    @classmethod
    def _trigger_for_request_mode(cls, trigger: str | None, info: ValidationInfo) -> str | None:
        mode = info.data.get("mode")
        if mode == "request" and trigger is None:
            raise ValueError(
                "request mode needs a trigger for each part: dsr, cts, ri or cd (a modem line "
                "the machine raises), file (a file it creates) or interval (request_interval "
                f">= {MIN_REQUEST_INTERVAL:g} s); a counter answers every STX, so polling "
                "without one makes each poll a part")
        if mode == "free" and trigger is not None:
            raise ValueError("only in request mode (in free mode the machine's contact "
                             "triggers the counter itself)")
        return trigger

    @field_validator("trigger_file")
    @classmethod
    def _file_for_file_trigger(cls, path: str | None, info: ValidationInfo) -> str | None:
        if path is not None and info.data.get("trigger", "file") != "file":
            raise ValueError('only with trigger = "file"')
        return path

    @field_validator("request_interval")
    @classmethod
    def _plausible_cycle(cls, seconds: float, info: ValidationInfo) -> float:
        trigger = info.data.get("trigger")
        if trigger == "interval" and seconds < MIN_REQUEST_INTERVAL:
            raise ValueError(f"{seconds:g} s is no grinding cycle: with trigger = \"interval\" "
                             f"it must be >= {MIN_REQUEST_INTERVAL:g} s")
        if trigger not in (None, "interval") and seconds:
            raise ValueError('only with trigger = "interval"')
        return seconds

    @model_validator(mode="after")
    def _backoff_order(self) -> Gauge:
        if self.backoff_max < self.backoff_initial:
            raise ValueError(f"backoff_max: {self.backoff_max} must not be below "
                             f"backoff_initial ({self.backoff_initial})")
        return self


class Service(_Section):
    inbox: str | None = None
    jobs: str | None = None
    state: str | None = None
    observer: Literal["native", "polling"] = "native"
    poll_interval: float = Field(1.0, gt=0)
    max_out_of_tolerance_in_row: int = Field(3, ge=1)
    # Structured (JSON lines) log file, besides stderr; relative to the profile file.
    log_file: str | None = None
    # Seconds to wait for the gauge's second reading when the law asks for a re-measure.
    remeasure_timeout: float = Field(5.0, gt=0)
    # Job folder not writable: first retry after drop_retry_min s, doubling up to drop_retry_max.
    drop_retry_min: float = Field(0.5, gt=0)
    drop_retry_max: float = Field(30.0, gt=0)
    # Seconds an unreadable inbox file may still be being written before it is a bad record.
    settle: float = Field(2.0, ge=0)
    # Seconds the master must have stayed the same before a program is made from it (a master
    # being copied in place is any prefix of itself for a while).
    master_settle: float = Field(2.0, ge=0)
    # A part number more than this after the last decided part is not learned before an
    # operator confirms it (`ncpost state confirm-part`): one bad number would stop learning.
    max_part_jump: int = Field(100, ge=1)
    # Several features: seconds after a part's first feature reading by which every feature's
    # reading must have come; a feature still missing then is a part_missing alarm of that
    # feature (its offset stays: nothing is guessed).
    feature_timeout: float = Field(60.0, gt=0)
    # Alarm kinds that stop compensating (the program in force stays) until `ncpost resume`.
    hold_on: tuple[AlarmKind, ...] = (AlarmKind.OUT_OF_TOLERANCE, AlarmKind.COM_LIMIT)


class Mqtt(_Section):
    # The plant's broker, "mqtt://HOST:PORT" or "mqtts://HOST:PORT" (TLS). Checked when serve
    # starts: a bad one is a log line and an alarm, never a reason to stop compensating.
    url: str | None = None
    # This machine's name in the topics ncpost/<machine>/...: no '/', '+' or '#'.
    machine: str | None = Field(None, pattern=r"^[A-Za-z0-9_.-]{1,64}$")
    username: str | None = None
    password: str | None = None
    password_file: str | None = None  # relative to the profile; its first line is the password
    ca_file: str | None = None  # TLS: the broker's CA certificates (default: the system's)
    cert_file: str | None = None  # TLS client certificate and key, for brokers that ask
    key_file: str | None = None
    keepalive: int = Field(30, ge=5, le=3600)
    # The machine's own operator page, for the plant page to link to (e.g. http://grinder-7:8080/)
    page_url: str | None = Field(None, pattern=r"^https?://[^\s]+$")

    @model_validator(mode="after")
    def _named(self) -> Mqtt:
        if self.url is not None and self.machine is None:
            raise ValueError("no machine: set machine, the name in the topics ncpost/<machine>/")
        if self.password is not None and self.password_file is not None:
            raise ValueError("give password or password_file, not both")
        return self


class Opcua(_Section):
    # Where ncpost serves its OPC UA objects, "opc.tcp://HOST:PORT".
    endpoint: str | None = None


class Web(_Section):
    """The operator page (ncpost/web): where it listens, the acknowledgement catalogue."""

    # HOST:PORT; unset: no page unless `--http` asks for one. Loopback unless a host is given.
    listen: str | None = None
    # What the operator picks when acknowledging an alarm (free text is always possible too).
    ack_causes: tuple[str, ...] = ("wheel worn", "dressing due", "thermal drift", "gauge dirty",
                                   "part chipped", "new material batch")
    ack_actions: tuple[str, ...] = ("wheel dressed", "gauge cleaned", "part re-measured",
                                    "part scrapped", "offset corrected by hand", "none needed")
    # Parts the table, the in-tolerance rate, Cpk and the control limits are computed over.
    last_parts: int = Field(25, ge=2, le=1000)
    # Parts the chart shows.
    chart_parts: int = Field(100, ge=2, le=5000)

    @field_validator("listen")
    @classmethod
    def _listen(cls, value: str | None) -> str | None:
        if value is not None:
            from ncpost.web.address import parse_listen

            parse_listen(value)
        return value

    @field_validator("ack_causes", "ack_actions")
    @classmethod
    def _catalogue(cls, entries: tuple[str, ...]) -> tuple[str, ...]:
        if any(not e.strip() or len(e) > 80 for e in entries):
            raise ValueError("every entry must be 1 to 80 characters")
        return entries


class FeatureTable(_Section):
    """One `[[feature]]` table: a gauged dimension of the part with its own size, law and axis
    factor. Keys not given take the top-level ones (`[process]`, `[law]`, `[axis]`)."""

    name: str
    desired: float = Field(gt=0)
    tolerance: float | None = Field(None, gt=0)
    axis_per_dimension: float | None = None
    # a law table of its own, shaped like [law] (its missing keys take [law]'s defaults)
    law: LawSettings | None = None
    # what ncpost does with the feature's decisions (ncpost.outputs: kind and its keys);
    # checked by `load_output` when the profile loads (profile_from_dict)
    output: dict[str, Any] = Field(default_factory=dict)

    @cached_property
    def output_config(self) -> OutputConfig:
        return load_output(self.output, f"feature.{self.name}.output")

    @field_validator("name")
    @classmethod
    def _name(cls, name: str) -> str:
        if not re.fullmatch(FEATURE_NAME, name):
            raise ValueError(f"a feature name is {FEATURE_RULE}")
        return name

    @field_validator("axis_per_dimension")
    @classmethod
    def _moves(cls, value: float | None) -> float | None:
        if value == 0:
            raise ValueError("axis_per_dimension must not be 0 (X would never move)")
        return value


@dataclass(frozen=True)
class Feature:
    """A feature as the loop uses it: every value resolved (a [[feature]] table's own, else
    the profile's top-level one)."""

    name: str
    desired: float
    tolerance: float
    axis_per_dimension: float
    law: LawSettings
    output: OutputConfig = field(default_factory=ProgramOutput)


class Profile(_Section):
    process: Process = Field(default_factory=Process)
    law: LawSettings = Field(default_factory=LawSettings)
    axis: Axis = Field(default_factory=Axis)
    nc: Nc = Field(default_factory=Nc)
    gauge: Gauge = Field(default_factory=Gauge)
    service: Service = Field(default_factory=Service)
    mqtt: Mqtt = Field(default_factory=Mqtt)
    opcua: Opcua = Field(default_factory=Opcua)
    web: Web = Field(default_factory=Web)
    # The [[feature]] tables, in the file's order (the first is a record's default feature).
    feature: tuple[FeatureTable, ...] = Field(default=(), max_length=64)
    _source: str | None = PrivateAttr(None)

    @field_validator("feature", mode="before")
    @classmethod
    def _array_of_tables(cls, value: Any) -> Any:
        if isinstance(value, dict):
            raise ValueError("write [[feature]] (one table per feature), not [feature]")
        return value

    @property
    def features(self) -> tuple[Feature, ...]:
        """The part's features: the [[feature]] tables, or one `main` from the top level."""
        if not self.feature:
            return (Feature(MAIN_FEATURE, self.process.desired, self.process.tolerance,
                            self.axis.axis_per_dimension, self.law),)
        return tuple(
            Feature(t.name, t.desired,
                    self.process.tolerance if t.tolerance is None else t.tolerance,
                    (self.axis.axis_per_dimension if t.axis_per_dimension is None
                     else t.axis_per_dimension),
                    self.law if t.law is None else t.law, t.output_config)
            for t in self.feature)

    @property
    def has_features(self) -> bool:
        """The profile lists [[feature]] tables (programs then have feature sections)."""
        return bool(self.feature)

    @property
    def feature_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.features)

    @property
    def gauge_order(self) -> tuple[str, ...]:
        """The features of a part's gauge lines, in the order they come."""
        return self.gauge.feature_order or self.feature_names

    def feature_named(self, name: str) -> Feature:
        """The feature called `name`; BadInput naming the profile's features otherwise."""
        for feature in self.features:
            if feature.name == name:
                return feature
        raise BadInput(f"no feature {name!r} in the profile (features: "
                       f"{', '.join(self.feature_names)})", source=self._source or "<profile>",
                       key="feature")

    def for_feature(self, name: str) -> Profile:
        """This profile as one feature sees it: [process], [law] and [axis] hold the feature's
        values, and it lists that feature alone (laws, replay and the simulation take it)."""
        feature = self.feature_named(name)
        if not self.feature:
            return self
        copy = self.model_copy(update={
            "process": self.process.model_copy(update={"desired": feature.desired,
                                                       "tolerance": feature.tolerance}),
            "law": feature.law,
            "axis": self.axis.model_copy(update={
                "axis_per_dimension": feature.axis_per_dimension}),
            "feature": tuple(t for t in self.feature if t.name == name),
        })
        copy._source = self._source
        return copy

    @property
    def source(self) -> str | None:
        """The file the profile came from; relative paths in it are relative to this file."""
        return self._source

    @model_validator(mode="after")
    def _consistent(self) -> Profile:
        if self.law.e_lim >= self.process.tolerance:
            raise ValueError(
                f"law.e_lim: {self.law.e_lim} must be smaller than "
                f"process.tolerance ({self.process.tolerance})"
            )
        if self.gauge.range_min >= self.gauge.range_max:
            raise ValueError("gauge.range_min: must be below gauge.range_max")
        seen: set[str] = set()
        for index, table in enumerate(self.feature, 1):
            where = f"feature.{table.name}"
            if table.name in seen:
                raise ValueError(f"feature[{index}].name: {table.name!r} is the name of an "
                                 "earlier feature (each feature once)")
            seen.add(table.name)
            law = table.law or self.law
            tolerance = table.tolerance or self.process.tolerance
            if law.e_lim >= tolerance:
                raise ValueError(f"{where}.law.e_lim: {law.e_lim} must be smaller than "
                                 f"the feature's tolerance ({tolerance})")
        order = self.gauge.feature_order
        if order is not None:
            names = [t.name for t in self.feature] or [MAIN_FEATURE]
            unknown = [name for name in order if name not in names]
            if unknown:
                raise ValueError(f"gauge.feature_order: {unknown[0]!r} is not a feature of the "
                                 f"profile ({', '.join(names)})")
            twice = [name for name in order if order.count(name) > 1]
            if twice:
                raise ValueError(f"gauge.feature_order: {twice[0]!r} is listed twice (each "
                                 "feature's line once per part)")
        return self

    def with_gauge(self, **changes: Any) -> Profile:
        """A copy with gauge settings replaced (command-line overrides), validated as a file is:
        BadInput naming the profile file and the key."""
        data = self.model_dump()
        data["gauge"] = {**data["gauge"], **changes}
        return profile_from_dict(data, source=self._source or "<profile>")

    def with_law(self, **changes: Any) -> Profile:
        """A copy with law settings replaced (command-line overrides)."""
        copy = self.model_copy(update={"law": self.law.model_copy(update=changes)})
        copy._source = self._source
        return copy


def _error_key(loc: tuple[Any, ...], data: dict[str, Any]) -> str:
    """Dotted key of a validation error; a [[feature]] table by its name where it has a good
    one (`feature.od2.tolerance`), else by its place in the file (`feature[2].name`)."""
    if not loc:
        return "profile"
    parts = [str(part) for part in loc]
    if loc[0] == "feature" and len(loc) > 1 and isinstance(loc[1], int):
        tables = data.get("feature")
        table = tables[loc[1]] if isinstance(tables, list) and loc[1] < len(tables) else None
        name = table.get("name") if isinstance(table, dict) else None
        good = isinstance(name, str) and re.fullmatch(FEATURE_NAME, name) and loc[2:] != ("name",)
        parts[:2] = [f"feature.{name}" if good else f"feature[{loc[1] + 1}]"]
    return ".".join(parts)


_MISSING = object()
_SECRET_KEYS = ("password",)  # never quoted back


def _value_at(data: Any, key: str) -> Any:
    """The value a dotted key (as `_error_key` names it) has in the file's data; _MISSING."""
    value = data
    for part in re.findall(r"feature\[\d+\]|[^.]+", key):
        if isinstance(value, dict) and part in value:
            value = value[part]
        elif isinstance(value, list) and part.isdigit() and int(part) < len(value):
            value = value[int(part)]
        elif isinstance(value, list):  # a [[feature]] table by its name
            found = [t for t in value if isinstance(t, dict) and t.get("name") == part]
            if not found:
                return _MISSING
            value = found[0]
        elif part.startswith("feature[") and isinstance(data.get("feature"), list):
            index = int(part[8:-1]) - 1
            tables = data["feature"]
            value = tables[index] if index < len(tables) else _MISSING
        else:
            return _MISSING
    return value


def _got(problem: str, key: str, data: dict[str, Any], given: Any) -> str:
    """` (got VALUE)`: every profile error quotes the bad value, unless the message already
    does or it is (or holds) a secret."""
    value = _value_at(data, key)
    if value is _MISSING:
        value = given
    secret = key.rsplit(".", 1)[-1] in _SECRET_KEYS or (
        isinstance(value, dict) and any(k in _SECRET_KEYS for k in value))
    if secret or value is _MISSING or value is None:
        return ""
    shown = repr(value) if not isinstance(value, tuple) else repr(list(value))
    # a quoted text is found as it is; a bare number might be any number in the message
    quoted = shown in problem if isinstance(value, str) else problem.startswith(f"{shown} ")
    return "" if quoted else f" (got {shown})"


# The [law] values a replay's `--param` may set beside the law's own parameters.
LAW_SETTINGS = ("e_lim", "c_max", "com_limit")


def with_law_settings(profile: Profile, values: dict[str, float]) -> Profile:
    """`profile` with [law] `e_lim`, `c_max`, `com_limit` set from `values`, checked as a
    profile's are (`e_lim` below the tolerance, ...); a bad value names its key."""
    if not values:
        return profile
    try:
        law = LawSettings.model_validate({**profile.law.model_dump(), **values})
        copy = profile.model_copy(update={"law": law})
        copy._consistent()
    except ValidationError as exc:
        first = exc.errors()[0]
        raise BadInput(f"{first['msg']} (got {first['input']!r})",
                       key=str(first["loc"][0])) from None
    except ValueError as exc:
        key, _, problem = str(exc).partition(": ")
        raise BadInput(problem, key=key.rsplit(".", 1)[-1]) from None
    copy._source = profile._source
    return copy


def profile_from_dict(data: dict[str, Any], source: str | Path = "<profile>") -> Profile:
    try:
        profile = Profile.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        key = _error_key(first["loc"], data)
        kind = first["type"]
        if kind == "extra_forbidden":
            problem = "unknown key"
        else:
            problem = first["msg"].removeprefix("Value error, ")
            named = re.match(r"([a-z_]+(?:\.[A-Za-z0-9_-]+|\[\d+\])(?:\.[a-z_]+)*): (.*)",
                             problem, re.S)
            if not first["loc"] and named:
                key, problem = named.groups()
            if kind != "missing":
                # the value in the file; pydantic's input only for a key it located itself
                given = first.get("input", _MISSING) if first["loc"] else _MISSING
                problem += _got(problem, key, data, given)
        raise BadInput(problem, source=source, key=key) from None
    _check_law(profile.law, source, "law")
    for table in profile.feature:
        if table.law is not None:
            _check_law(table.law, source, f"feature.{table.name}.law")
        try:
            kind = table.output_config.kind
        except BadInput as exc:
            raise BadInput(exc.problem, source=source, key=exc.key) from None
        if kind == OutputKind.PROGRAM and profile.nc.strategy == "work-shift":
            raise BadInput("work-shift shifts the whole program: features cannot have "
                           "offsets of their own (use coordinates)", source=source,
                           key="nc.strategy")
    profile._source = str(source)
    return profile


def _check_law(law: LawSettings, source: str | Path, where: str) -> None:
    """The law is a registered one and its params are valid for it, before anything runs."""
    try:
        check_law(law.name, law.params)
    except BadInput as exc:
        key = f"{where}.name" if exc.key == "law" else f"{where}.params.{exc.key}"
        raise BadInput(exc.problem, source=source, key=key) from None


def resolve_profile_path(name_or_path: str | Path) -> Path:
    """A profile is named by path, or by the stem of a file in machine_profiles/."""
    path = Path(name_or_path)
    if path.exists():
        return path
    shipped = PROFILE_DIR / f"{name_or_path}.toml"
    if shipped.exists():
        return shipped
    known = ", ".join(sorted(p.stem for p in PROFILE_DIR.glob("*.toml")))
    raise BadInput(f"no such profile file or shipped profile (shipped: {known})", source=path)


def load_profile(name_or_path: str | Path | None = None) -> Profile:
    """Load and validate a profile; None gives the paper's insert grinder.

    Without the shipped file (a wheel installed without machine_profiles/), the built-in
    defaults stand in: they are the same profile but for the master program, which `serve`
    then asks for (tests/app/test_profile.py keeps them equal)."""
    if name_or_path is None:
        shipped = PROFILE_DIR / f"{DEFAULT_PROFILE_NAME}.toml"
        if not shipped.exists():
            return Profile()
        name_or_path = shipped
    path = resolve_profile_path(name_or_path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        message = str(exc)
        at = re.search(r"\(at line (\d+), column \d+\)", message)
        line = getattr(exc, "lineno", None) or (int(at.group(1)) if at else None)
        raise BadInput(f"not valid TOML: {message}", source=path, line=line) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise BadInput(f"cannot read profile: {exc}", source=path) from None
    return profile_from_dict(data, source=path)


def profile_relative(profile: Profile, value: str | None) -> Path | None:
    """Paths in a profile are relative to the profile file."""
    if value is None:
        return None
    path = Path(value)
    if not path.is_absolute() and profile.source:
        path = Path(profile.source).resolve().parent / path
    return path
