"""OPC UA: a real `ncpost serve` serving its objects, a real asyncua client reading them and
subscribing to them while parts are compensated."""

from __future__ import annotations

import asyncio
import json

import pytest
from support.plant import POLLING
from support.service import (
    Serve,
    history,
    record_text,
    wait_until,
    write_profile,
    write_record,
)

from ncpost.errors import BadInput
from ncpost.plant.mosquitto import free_port
from ncpost.plant.opcua import NAMESPACE, check_endpoint


@pytest.mark.parametrize("endpoint", ["opc.tcp://host", "http://host:4840",
                                      "opc.tcp://:4840", "opc.tcp://host:port"])
def test_bad_endpoints_are_named(endpoint):
    with pytest.raises(BadInput, match="key 'opcua.endpoint'.*is not opc.tcp://HOST:PORT"):
        check_endpoint(endpoint)


def opcua_profile(root, endpoint: str):
    path = write_profile(root, service=POLLING)
    with path.open("a") as out:
        out.write(f'[opcua]\nendpoint = {json.dumps(endpoint)}\n'
                  '[mqtt]\nmachine = "g7"\n')
    return path


class Changes:
    """asyncua's subscription handler: every data change, in order."""

    def __init__(self) -> None:
        self.values: list[object] = []

    def datachange_notification(self, node, value, data) -> None:
        self.values.append(value)


async def client_session(url: str, root, serve: Serve) -> dict:
    from asyncua import Client, ua

    found: dict = {}
    async with Client(url) as client:
        ns = await client.get_namespace_index(NAMESPACE)

        def node(path: str):
            return client.get_node(ua.NodeId(f"g7.{path}", ns))

        main = await client.nodes.objects.get_child([f"{ns}:g7", f"{ns}:Features", f"{ns}:main"])
        found["browse"] = sorted([(await c.read_browse_name()).Name
                                  for c in await main.get_children()])
        found["types"] = {}
        for name in ("LastPart", "Measured", "Compensation", "Offset", "Law", "InTolerance"):
            kind = await node(f"Features.main.{name}").read_data_type_as_variant_type()
            found["types"][name] = kind.name
        found["before"] = await node("Features.main.LastPart").read_value()
        changes = Changes()
        sub = await client.create_subscription(20, changes)
        await sub.subscribe_data_change(node("Features.main.LastPart"))
        for k, value in ((1, "9.4392"), (2, "9.4371"), (3, "9.4366")):
            write_record(root / "inbox", f"{k:06d}.json", record_text(k, value))
            await asyncio.to_thread(wait_until, lambda k=k: len(serve.events("drop")) == k,
                                    what=f"part {k}")
            # an OPC UA variable holds the current value: two decisions within one of the
            # server's looks at the store show as the second only, so the next part waits
            for _ in range(200):
                if changes.values[-1:] == [k]:
                    break
                await asyncio.sleep(0.05)
        found["parts_seen"] = changes.values
        # the server's look that showed part 3 may have come between its decision and the
        # record of its drop (the program name comes with the drop): wait for the next look
        for _ in range(200):
            if await node("Features.main.Correction.ProgramName").read_value():
                break
            await asyncio.sleep(0.05)
        found["main"] = {name: await node(f"Features.main.{name}").read_value() for name in (
            "LastPart", "Measured", "Compensation", "Offset", "Law", "InTolerance", "Action",
            "Nominal", "LowerLimit", "UpperLimit")}
        found["correction"] = {name: await node(f"Features.main.Correction.{name}").read_value()
                               for name in ("Identifier", "CharacteristicIdentifier",
                                            "CorrectionValueAbsolute", "CorrectionValueRelative",
                                            "UpperControlLimit", "ProgramName")}
        # an implausible reading: an active alarm
        write_record(root / "inbox", "000004.json", record_text(4, "9.9990"))
        for _ in range(100):
            if await node("Alarms.ActiveCount").read_value() == 1:
                break
            await asyncio.sleep(0.05)
        found["alarms"] = await node("Alarms.Active").read_value()
        found["holding"] = await node("Alarms.Holding").read_value()
    return found


@pytest.mark.slow
def test_a_client_reads_and_subscribes(tmp_path):
    port = free_port()
    url = f"opc.tcp://127.0.0.1:{port}"
    with Serve(opcua_profile(tmp_path, url)) as serve:
        wait_until(lambda: serve.events("opcua_start"), timeout=30, what="the OPC UA server")
        found = asyncio.run(client_session(url, tmp_path, serve))
        assert serve.stop() == 0
    # asyncua's own warnings (no signing policy, ...) are JSON lines too, as every other line
    lines = serve.log_path.read_text().splitlines()
    assert [line for line in lines if not line.startswith("{")] == []
    assert any(e["detail"].startswith("No signing policy") for e in serve.events("opcua_warning"))
    assert found["browse"] == ["Action", "Compensation", "Correction", "InTolerance", "LastPart",
                               "Law", "LowerLimit", "Measured", "Nominal", "Offset", "Reason",
                               "UpperLimit"]
    assert found["types"] == {"LastPart": "UInt32", "Measured": "Double",
                              "Compensation": "Double", "Offset": "Double", "Law": "String",
                              "InTolerance": "Boolean"}
    assert found["before"] == 0
    assert found["parts_seen"][0] == 0 and found["parts_seen"][-3:] == [1, 2, 3]
    last, before = history(tmp_path / "state")[-1], history(tmp_path / "state")[-2]
    assert found["main"] == {
        "LastPart": 3, "Measured": 9.4366, "Compensation": last["compensation_next"],
        "Offset": last["offset_next"], "Law": "smtilc", "InTolerance": True,
        "Action": last["action"], "Nominal": 9.435, "LowerLimit": 9.43, "UpperLimit": 9.44}
    assert found["correction"] == {
        "Identifier": "g7.main", "CharacteristicIdentifier": "main",
        "CorrectionValueAbsolute": last["offset_next"],
        "CorrectionValueRelative": pytest.approx(last["offset_next"] - before["offset_next"],
                                                 abs=1e-12),
        "UpperControlLimit": 0.025, "ProgramName": "O1234.nc"}
    (alarm,) = found["alarms"]
    assert alarm.startswith("#1 implausible (part 4): part 4: implausible: 9.999")
    assert found["holding"] is False
