"""The MQTT outbox on a real store: a decision waits until its drop is settled, each stream goes
in order from a cursor that survives a reopen, and the same row always gives the same bytes."""

from __future__ import annotations

import json

import pytest
from support.store import decision, reading

from ncpost.loop.store import NewAlarm, Store
from ncpost.plant.mqtt import Outbox


def add(store: Store, part: int) -> int:
    with store.transaction():
        return store.add_decision(store.add_reading(reading(f"{part}.json", part)),
                                  decision(part, 0.001 * part, f"0.000{part}"))


@pytest.mark.parametrize(("status", "settled"), [
    ("pending", False), ("refused", False), ("dropped", True), ("superseded", True),
    ("held", True), ("none", True)])
def test_a_decision_goes_out_once_its_drop_is_settled(tmp_path, status, settled):
    with Store(tmp_path) as store:
        first = add(store, 1)
        box = Outbox(store, "g1")
        assert box.next("decision") is None  # pending: its program is not in the folder yet
        with store.transaction():
            store.set_drop(first, status, program="O1234.nc" if status == "dropped" else None,
                           sha256="ab" * 32 if status == "dropped" else None)
        found = box.next("decision")
        assert (found is not None) == settled
        if found is not None:
            body = json.loads(found.payload)
            assert body == {**store.history()[0], "machine": "g1", "feature": "main", "id": 1}
            assert found.topic == "ncpost/g1/main/decision"


def test_in_order_from_a_durable_cursor(tmp_path):
    with Store(tmp_path) as store:
        ids = [add(store, k) for k in (1, 2, 3)]
        with store.transaction():
            for i in ids:
                store.set_drop(i, "dropped", program="O1234.nc", sha256="cd" * 32)
            store.add_alarm(NewAlarm("implausible", "part 9: implausible", 9))
        box = Outbox(store, "g1")
        sent = []
        while (m := box.next("alarm") or box.next("decision")) is not None:
            again = box.next(m.stream)
            assert again == m  # not moved until done: the same message, the same bytes
            sent.append((m.stream, m.row_id))
            if len(sent) == 2:
                break
            box.done(m)
    assert sent == [("alarm", 1), ("decision", 1)]  # the second never acknowledged: a "crash"
    with Store(tmp_path) as store:
        box = Outbox(store, "g1")
        rest = []
        while (m := box.next("alarm") or box.next("decision")) is not None:
            rest.append((m.stream, m.row_id))
            box.done(m)
    assert rest == [("decision", 1), ("decision", 2), ("decision", 3)]  # decision 1 again
