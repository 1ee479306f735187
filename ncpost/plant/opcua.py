"""OPC UA: an asyncua server with one object per feature and the active alarms.

The address space (namespace `urn:ncpost`, string node ids `<machine>.<path>`):

    Objects/<machine>                      the machine ([mqtt] machine, else "ncpost")
      Features/<feature>                   one object per feature (today: main)
        LastPart        UInt32             the last part decided (0 before the first)
        Measured        Double             its reading, in the profile's unit
        Compensation    Double             the compensation for the next part (dimension)
        Offset          Double             the X shift of the next program (axis mm)
        Law             String             the law's name
        InTolerance     Boolean            |desired - measured| < tolerance
        Action          String             the decision (compensate, hold, alarm, ...)
        Reason          String             why, as the history says
        Nominal, LowerLimit, UpperLimit    Double: the characteristic's limits
        Correction/                        named as the GMS companion's CorrectionType
          Identifier                String  "<machine>.<feature>"
          CharacteristicIdentifier  String  the feature
          CorrectionValueAbsolute   Double  the X offset in force after the decision
          CorrectionValueRelative   Double  its change from the previous decision
          LowerControlLimit, UpperControlLimit  Double: -/+ the law's com_limit, as X
          ProgramName               String  the program dropped for it
          Description               String  the decision's reason
      Alarms
        ActiveCount     UInt32             open alarms (not acknowledged, or holding)
        Active          String[]           "#<id> <kind> (part <n>): <message>" each
        Holding         Boolean            compensation held until `ncpost resume`

Updated within about 50 ms of each committed decision or alarm; it only reads the store.
"""

from __future__ import annotations

import asyncio
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from ncpost.errors import BadInput
from ncpost.laws import dec
from ncpost.loop.store import Store
from ncpost.plant.features import features
from ncpost.profile import Profile

NAMESPACE = "urn:ncpost"
POLL = 0.05


def check_endpoint(endpoint: str) -> str:
    parts = urlsplit(endpoint.strip())
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme != "opc.tcp" or not parts.hostname or port is None:
        raise BadInput(f"'{endpoint}' is not opc.tcp://HOST:PORT", key="opcua.endpoint")
    return endpoint.strip()


@dataclass(frozen=True)
class Var:
    name: str
    kind: str  # asyncua VariantType name
    initial: Any


FEATURE_VARS = (
    Var("LastPart", "UInt32", 0), Var("Measured", "Double", math.nan),
    Var("Compensation", "Double", 0.0), Var("Offset", "Double", 0.0), Var("Law", "String", ""),
    Var("InTolerance", "Boolean", False), Var("Action", "String", ""),
    Var("Reason", "String", ""), Var("Nominal", "Double", 0.0),
    Var("LowerLimit", "Double", 0.0), Var("UpperLimit", "Double", 0.0),
)
CORRECTION_VARS = (
    Var("Identifier", "String", ""), Var("CharacteristicIdentifier", "String", ""),
    Var("CorrectionValueAbsolute", "Double", 0.0),
    Var("CorrectionValueRelative", "Double", 0.0), Var("LowerControlLimit", "Double", 0.0),
    Var("UpperControlLimit", "Double", 0.0), Var("ProgramName", "String", ""),
    Var("Description", "String", ""),
)
ALARM_VARS = (Var("ActiveCount", "UInt32", 0), Var("Active", "String", []),
              Var("Holding", "Boolean", False))


def feature_values(profile: Profile, store: Store) -> dict[str, dict[str, Any]]:
    """What the nodes show now, by object path ("Features/main", ".../Correction", "Alarms")."""
    out: dict[str, dict[str, Any]] = {}
    for feature in features(profile):
        own = profile.feature_named(feature.name)  # its own law, axis factor and size
        law = own.law
        x_limit = float(dec(law.com_limit) * dec(own.axis_per_dimension))
        last = store.latest_decision(final=True, feature=feature.name)
        before = (store.final_decision_up_to(last.part - 1, feature=feature.name)
                  if last is not None else None)
        base = f"Features/{feature.name}"
        values: dict[str, Any] = {"Nominal": float(feature.nominal),
                                  "LowerLimit": float(feature.lower),
                                  "UpperLimit": float(feature.upper)}
        correction: dict[str, Any] = {
            "Identifier": f"{profile.mqtt.machine or 'ncpost'}.{feature.name}",
            "CharacteristicIdentifier": feature.name, "LowerControlLimit": -abs(x_limit),
            "UpperControlLimit": abs(x_limit)}
        if last is not None:
            measured = Decimal(repr(last.measured))
            values.update({
                "LastPart": last.part, "Measured": last.measured,
                "Compensation": last.compensation_next, "Offset": float(last.offset_next),
                "Law": str(last.law_state.get("law", law.name)),
                "InTolerance": abs(dec(own.desired) - measured) < dec(own.tolerance),
                "Action": last.action, "Reason": last.reason})
            previous = before.offset_next if before is not None else Decimal(0)
            correction.update({
                "CorrectionValueAbsolute": float(last.offset_next),
                "CorrectionValueRelative": float(last.offset_next - previous),
                "ProgramName": last.program or "", "Description": last.reason})
        out[base] = values
        out[f"{base}/Correction"] = correction
    active = store.alarms(open_only=True)
    out["Alarms"] = {
        "ActiveCount": len(active),
        "Active": [f"#{a.id} {a.kind}" + (f" (part {a.part})" if a.part is not None else "")
                   + f": {a.message}" for a in active],
        "Holding": any(a.holding for a in active)}
    return out


class OpcuaOutput:
    """`ncpost serve`'s OPC UA thread."""

    def __init__(self, profile: Profile, state: Path, log: Callable[..., None]) -> None:
        self.profile = profile
        self.state = state
        self.log = log
        self.machine = profile.mqtt.machine or "ncpost"

    def run(self, stop: threading.Event) -> None:
        try:
            endpoint = check_endpoint(self.profile.opcua.endpoint or "")
        except BadInput as exc:
            self.log("opcua_failed", detail=exc.one_line())
            return
        from ncpost.web.server import log_library

        log_library(("asyncua",), self.log, "opcua_warning")
        asyncio.run(self._serve(endpoint, stop))

    async def _serve(self, endpoint: str, stop: threading.Event) -> None:
        from asyncua import Server, ua

        server = Server()
        await server.init()
        server.set_endpoint(endpoint)
        server.set_server_name(f"ncpost {self.machine}")
        server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
        idx = await server.register_namespace(NAMESPACE)
        nodes: dict[tuple[str, str], Any] = {}

        def node_id(path: str) -> ua.NodeId:
            return ua.NodeId(f"{self.machine}.{path.replace('/', '.')}", idx)

        root = await server.nodes.objects.add_object(node_id(""), ua.QualifiedName(
            self.machine, idx))
        holders: dict[str, Any] = {"": root}

        async def holder(path: str) -> Any:
            if path not in holders:
                parent_path, _, name = path.rpartition("/")
                parent = await holder(parent_path)
                holders[path] = await parent.add_object(node_id(path),
                                                        ua.QualifiedName(name, idx))
            return holders[path]

        for path, variables in self.layout():
            parent = await holder(path)
            for var in variables:
                kind = getattr(ua.VariantType, var.kind)
                nodes[(path, var.name)] = await parent.add_variable(
                    node_id(f"{path}/{var.name}"), ua.QualifiedName(var.name, idx),
                    ua.Variant(var.initial, kind), varianttype=kind)
        store = Store(self.state)
        try:
            async with server:
                self.log("opcua_start", endpoint=endpoint, namespace=NAMESPACE,
                         machine=self.machine)
                version = None
                while not stop.is_set():
                    now = store.db.execute("PRAGMA data_version").fetchone()[0]
                    if now != version:
                        version = now
                        await self._update(store, nodes, ua)
                    await asyncio.sleep(POLL)
        finally:
            store.close()

    def layout(self) -> list[tuple[str, tuple[Var, ...]]]:
        """(object path, its variables) of every object with values."""
        out: list[tuple[str, tuple[Var, ...]]] = [("Alarms", ALARM_VARS)]
        for feature in features(self.profile):
            base = f"Features/{feature.name}"
            out += [(base, FEATURE_VARS), (f"{base}/Correction", CORRECTION_VARS)]
        return out

    async def _update(self, store: Store, nodes: dict[tuple[str, str], Any], ua: Any) -> None:
        kinds = {(path, v.name): v.kind for path, variables in self.layout() for v in variables}
        for path, values in feature_values(self.profile, store).items():
            for name, value in values.items():
                kind = getattr(ua.VariantType, kinds[(path, name)])
                await nodes[(path, name)].write_value(ua.Variant(value, kind))
