"""`ncpost serve` start-up errors say what is wrong, in one line, with exit 2 for bad input:
also with a gauge port (the listener thread is made before the service and was joined
unstarted, which turned every error into "cannot join thread before it is started"), and for a
damaged `ncpost.db`, which is named and never silently replaced by a new store."""

from __future__ import annotations

import os
import random
import sqlite3
from decimal import Decimal
from pathlib import Path

import pytest
from support.service import Serve, ncpost, write_profile

from ncpost.loop.store import DB_NAME, Reading, Store


@pytest.mark.parametrize(("settings", "says"), [
    ({"law": "nosuchlaw"}, "nosuchlaw"),
    ({"law_params": {"params.rhoo": 1}}, "rhoo"),
    ({"law_params": {"params.rho": 5}}, "rho"),
])
def test_a_bad_law_with_a_gauge_port_says_so(tmp_path, cli, settings, says):
    profile = write_profile(tmp_path, **settings)
    done = cli("serve", "--profile", profile, "--port", tmp_path / "no-such-tty", cwd=tmp_path,
               timeout=20)
    assert done.returncode == 2, done.stderr
    [line] = done.stderr.strip().splitlines()
    assert line.startswith("ncpost: ") and says in line and "RuntimeError" not in line


@pytest.mark.slow
def test_a_second_serve_with_a_gauge_port_says_why(tmp_path):
    profile = write_profile(tmp_path)
    with Serve(profile):
        done = ncpost("serve", "--profile", str(profile), "--port",
                      str(tmp_path / "no-such-tty"), cwd=tmp_path)
    assert done.returncode == 1
    [line] = done.stderr.strip().splitlines()
    assert "another `ncpost serve` is running" in line and "RuntimeError: cannot join" not in line


def _state_with_readings(state: Path, n: int) -> bytes:
    """A real store with `n` readings (many pages); returns the file's bytes."""
    with Store(state) as store, store.transaction():
        for k in range(1, n + 1):
            store.add_reading(Reading(f"{k:06d}.json", f"{k:064x}", k, Decimal("9.4362"),
                                      "applied", None, "mm", "MT60K-1",
                                      "2026-12-14T10:00:00.000Z", "+    9.4362  =A"))
    with sqlite3.connect(state / DB_NAME) as conn:
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    return (state / DB_NAME).read_bytes()


def _garbage(data: bytes) -> bytes:
    return random.Random(1).randbytes(len(data))  # seeded garbage; one call, not one per byte


def _truncated(data: bytes) -> bytes:
    return data[: len(data) // 2]


def _page_overwritten(data: bytes) -> bytes:
    page = int.from_bytes(data[16:18], "big")  # the header's page size
    middle = (len(data) // page // 2) * page
    return data[:middle] + _garbage(data[middle:middle + page]) + data[middle + page:]


@pytest.mark.parametrize("damage", [_garbage, _truncated, _page_overwritten],
                         ids=["garbage", "truncated", "a-page-overwritten"])
def test_a_damaged_store_is_named_and_kept(tmp_path, cli, damage):
    profile = write_profile(tmp_path)
    db = tmp_path / "state" / DB_NAME
    damaged = damage(_state_with_readings(db.parent, 3000))
    db.write_bytes(damaged)
    done = cli("serve", "--profile", profile, cwd=tmp_path, timeout=30)
    assert done.returncode == 2, done.stderr
    [line] = done.stderr.strip().splitlines()
    assert line.startswith(f"ncpost: {db}: not a readable ncpost state database")
    assert db.read_bytes() == damaged  # never a silent new store in its place
    assert not os.path.exists(f"{db}-wal") or os.path.getsize(f"{db}-wal") == 0


# Every command that reads an existing state folder checks the file first: a damaged page met in
# the middle of a listing was a bare "DatabaseError: database disk image is malformed", exit 1.
READERS = [
    ("history",), ("history", "--json"), ("alarm", "list"), ("alarm", "ack", "--all"),
    ("resume",), ("state", "adopt"), ("state", "reset"), ("state", "confirm-part", "5"),
    ("export", "--format", "csv", "-o", "out.csv"), ("report", "-o", "out.png"),
]


@pytest.mark.parametrize("damage", [_garbage, _truncated, _page_overwritten],
                         ids=["garbage", "truncated", "a-page-overwritten"])
def test_every_command_reading_a_damaged_store_names_it(tmp_path, cli, damage):
    db = tmp_path / "state" / DB_NAME
    damaged = damage(_state_with_readings(db.parent, 3000))
    db.write_bytes(damaged)
    for command in READERS:
        done = cli(*command, "--state", db.parent, cwd=tmp_path, timeout=30)
        assert done.returncode == 2, (command, done.stderr)
        [line] = done.stderr.strip().splitlines()
        assert line.startswith(f"ncpost: {db}: not a readable ncpost state database"), command
        assert db.read_bytes() == damaged, command
        assert not (tmp_path / "out.csv").exists() and not (tmp_path / "out.png").exists()
