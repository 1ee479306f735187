"""`ncpost export`: a real state folder (the service in this process) read back by an
independent Q-DAS reader (aqdefreader) and checked against the format's K-field table."""

from __future__ import annotations

import csv
import re
from datetime import UTC, datetime
from decimal import Decimal
from pathlib import Path

import pytest
from support.remeasure import Running, Screening
from support.service import record_text, wait_until, write_profile, write_record

from ncpost.laws import LAWS, register
from ncpost.plant.dfq import FIELDS, Kind


@pytest.fixture(autouse=True)
def screening_law():
    register(Screening)
    yield
    LAWS.pop(Screening.name)


def stamp(part: int) -> str:
    return f"2026-12-14T10:00:{part:02d}.000Z"  # the 14th: no day/month ambiguity for a reader


# part, first reading, what the export must say (value, K0002) for each stored reading
PLAN = [(1, "9.4362"), (2, "9.4460"), (3, "9.9990"), (4, "9.4351"), (5, "9.4348")]
EXPECTED = [  # (part, value, attribute) in the order the service received them
    (1, "9.4362", 0),
    (2, "9.4460", 129),  # the law asked for a re-measure: shown, not counted
    (2, "9.4371", 0),  # the re-measure
    (3, "9.9990", 290),  # implausible: rejected
    (4, "9.4351", 0),
    (5, "9.4348", 0),
    (1, "9.4399", 129),  # a second record for a decided part: not applied
]


@pytest.fixture(scope="module")
def state(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("export")
    register(Screening)
    inbox = root / "inbox"

    def gauge_again(part: int, timeout: float) -> Path:
        return write_record(inbox, f"{part:06d}-again.json",
                            record_text(part, "9.4371", measured_at=stamp(part)))

    try:
        with Running(root, gauge_again) as run:
            for part, value in PLAN:
                write_record(inbox, f"{part:06d}.json",
                             record_text(part, value, measured_at=stamp(part)))
                wait_until(lambda: not list(inbox.glob("*.json")), what=f"part {part} stored")
            write_record(inbox, "late.json", record_text(1, "9.4399", measured_at=stamp(6)))
            wait_until(lambda: not list(inbox.glob("*.json")), what="late record stored")
            assert len(run.events("drop")) == 4
    finally:
        LAWS.pop(Screening.name, None)
    return root / "state"


def export(cli, state: Path, out: Path, fmt: str) -> None:
    # the state's own profile names the test's law, which `ncpost` as a user runs it does not
    # know: the export takes the same process settings from a profile of its own
    profile = write_profile(out.parent / "export-profile")
    done = cli("export", "--state", state, "--format", fmt, "-o", out,
                      "--profile", profile)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"{len(EXPECTED)} readings: {out}"


@pytest.mark.slow  # pandas and aqdefreader: seconds to import
def test_dfq_read_back_by_aqdefreader(cli, state, tmp_path):
    from aqdefreader import read_dfq_file

    out = tmp_path / "main.dfq"
    export(cli, state, out, "dfq")
    dfq = read_dfq_file(str(out))
    assert dfq.part_count() == 1
    part = dfq.get_part(0)
    assert part.get_data("K1001") == "O1234"
    (main,) = part.get_characteristics()
    assert main.get_data("K2001") == "main"
    # the reader leaves numbers with a decimal point as text: compare them exactly
    assert [Decimal(main.get_data(k)) for k in ("K2101", "K2110", "K2111")] == [
        Decimal("9.435"), Decimal("9.430"), Decimal("9.440")]
    assert main.get_data("K2142") == "mm"
    got = [(Decimal(m.value), m.attribute) for m in main.get_measurements()]
    assert got == [(Decimal(value), attribute) for _, value, attribute in EXPECTED]
    local = [datetime.fromisoformat(stamp(p)).astimezone().replace(tzinfo=None)
             for p in (1, 2, 2, 3, 4, 5, 6)]
    measured = [m.datetime for m in main.get_measurements()]
    assert measured[:2] + measured[3:] == local[:2] + local[3:]


def test_dfq_keeps_to_the_k_field_table(cli, state, tmp_path):
    out = tmp_path / "main.dfq"
    export(cli, state, out, "dfq")
    data = out.read_bytes()
    assert data.endswith(b"\r\n") and b"\n" not in data.replace(b"\r\n", b"")
    text = data.decode("cp1252")
    lines = text.split("\r\n")[:-1]
    seen = []
    for n, line in enumerate(lines, start=1):
        match = re.fullmatch(r"(K\d{4})(?:/(\d+))? (.*)", line)
        assert match, (n, line)
        key, index, value = match.groups()
        field = FIELDS[key]
        seen.append(key)
        assert field.length is None or len(value) <= field.length, (n, line)
        if key.startswith(("K0", "K2")) and key != "K0100":
            assert index == "1", (n, line)  # every value and characteristic field: feature 1
        if field.kind is Kind.NUMBER:
            Decimal(value)
            assert "e" not in value.lower() and "," not in value
        elif field.kind is Kind.INTEGER:
            int(value)
        elif field.kind is Kind.DATE:
            datetime.strptime(value, "%d.%m.%Y/%H:%M:%S")
    assert lines[0] == "K0100 1"
    assert seen.count("K0001") == seen.count("K0002") == seen.count("K0004") == len(EXPECTED)
    # the reasons of the readings left out of the statistics go with them (K0009 text)
    texts = [line.split(" ", 1)[1] for line in lines if line.startswith("K0009/1 ")]
    assert len(texts) == 3
    assert texts[0].startswith("re-measured: ") and "chip on the part" in texts[0]
    assert texts[1].startswith("implausible: 9.999")  # the service's own words follow
    assert texts[2].startswith("not_applied: a second record for part 1")


def test_csv_lists_every_reading(cli, state, tmp_path):
    out = tmp_path / "main.csv"
    export(cli, state, out, "csv")
    rows = list(csv.DictReader(out.open(encoding="utf-8")))
    assert [(int(r["part"]), Decimal(r["value"]), int(r["k0002"])) for r in rows] == [
        (part, Decimal(value), attribute) for part, value, attribute in EXPECTED]
    assert {r["feature"] for r in rows} == {"main"}
    assert [r["use"] for r in rows] == ["valid", "invalid", "valid", "not_plausible", "valid",
                                        "valid", "invalid"]
    first = datetime.fromisoformat(rows[0]["measured_at"])
    assert first == datetime(2026, 12, 14, 10, 0, 1, tzinfo=UTC)


@pytest.mark.parametrize(("args", "message"), [
    (("--format", "xls"), "key '--format': 'xls' is not one of dfq, csv"),
    (("--format", "dfq", "--profile", "/nonexistent.toml"), "no such profile file"),
])
def test_bad_input_exits_2_and_leaves_the_output_alone(cli, state, tmp_path, args, message):
    out = tmp_path / "old.dfq"
    out.write_bytes(b"old")
    done = cli("export", "--state", state, "-o", out, *args)
    assert done.returncode == 2
    assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert out.read_bytes() == b"old" and sorted(tmp_path.iterdir()) == [out]


def test_no_state_exits_2(cli, tmp_path):
    done = cli("export", "--state", tmp_path, "-o", tmp_path / "x.dfq")
    assert done.returncode == 2 and "no ncpost state here" in done.stderr
    assert not (tmp_path / "x.dfq").exists()
