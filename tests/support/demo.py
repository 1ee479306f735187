"""What a demo run is checked against: the replay part for part, a PNG's size, and no false
alarm at its start."""

import json
import struct
from pathlib import Path

from ncpost.loop.store import Store


def assert_no_false_master_alarm(folder: Path) -> None:
    """The demo copies the master into its folder just before the service starts: no reading
    may meet that master still settling (a master_changing alarm at part 1). The service said
    `master_ready` before its first record, and the state holds no alarm at all."""
    with Store(folder / "state", create=False) as store:
        assert [(a.kind, a.part) for a in store.alarms()] == []
    log = [json.loads(line) for line in (folder / "state" / "serve.log").read_text()
           .splitlines() if line.startswith("{")]
    kinds = [e["event"] for e in log]
    assert kinds.index("master_ready") < kinds.index("record")


def png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def assert_same_parts(decisions: list[dict], rows: list[dict], remeasured: list[int],
                      queue: int = 0) -> dict[int, dict]:
    """The first decision on each part is the replay's, on the same first reading (gauge error
    included); a re-measured part's second decision is on its true size; the compensations
    are the replay's. Returns the first decision of each part."""
    first: dict[int, dict] = {}
    second: dict[int, dict] = {}
    for decision in decisions:
        (second if decision["part"] in first else first)[decision["part"]] = decision
    assert [(p, d["action"], d["measured"]) for p, d in first.items()] == [
        (int(r["part"]), r["action"], float(r["measured"])) for r in rows]
    assert sorted(second) == remeasured == [
        int(r["part"]) for r in rows if r["action"] == "remeasure"]
    assert [second[p]["measured"] for p in remeasured] == [
        float(r["dimension"]) for r in rows if r["action"] == "remeasure"]
    final = {**first, **second}
    compensations = [final[p]["compensation_next"] for p in sorted(final)]
    assert compensations[:len(rows) - 1 - queue] == [
        float(r["compensation"]) for r in rows[1 + queue:]]
    assert any(compensations)
    return first
