"""How each control sets one tool offset from a part program: the offset types a profile may
name, declared once with the block that writes the absolute value.

Sources (docs/outputs.md has the details):
- FANUC lathe (T series): Series 16i/18i/160i/180i-TB Operator's Manual B-63524EN/01, 14.5.2
  "Changing of Tool Offset Value (Programmable Data Input) (G10)": `G10 P_ X_ ;`, P 1-64 the
  wear offset, 10000+(1-64) the geometry offset; X absolute (U would be incremental).
- FANUC milling (M series, offset memory C): G10 L10 / L11 / L12 / L13 P_ R_ ; tool length
  geometry / length wear / radius (D) geometry / radius wear; "in absolute mode (G90) the value
  of G10 is the new compensation value; in incremental mode (G91) it is added".
- SINUMERIK 840D/840Di/810D Programming Guide Advanced (04.00), 8.1 "Offset memory": cutting
  edge parameters $TC_DP3-$TC_DP5 geometry length 1-3, $TC_DP6 geometry radius, $TC_DP12-
  $TC_DP14 wear length 1-3, $TC_DP15 wear radius; written as `$TC_DPn[t,d]=value` for tool t,
  cutting edge d.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class OffsetControl(enum.StrEnum):
    FANUC = "fanuc"
    SINUMERIK = "sinumerik"


@dataclass(frozen=True)
class OffsetForm:
    """One offset type: the block that sets it to `value`, absolute (idempotent)."""

    control: OffsetControl
    name: str
    template: str  # str.format with number, edge, value (the value already as NC text)
    meaning: str
    modal: str = ""  # a modal G code the block needs (FANUC milling G10 reads G90/G91)

    @property
    def shape(self) -> str:
        """The block as the documentation shows it: `G10 Pn Xv`, `$TC_DP12[n,d]=v`."""
        return self.template.format(number="n", geometry="<10000+n>", edge="d", value="v")

    def block(self, number: int, edge: int, value: str) -> str:
        return self.template.format(number=number, geometry=10000 + number, edge=edge,
                                    value=value)


_F, _S = OffsetControl.FANUC, OffsetControl.SINUMERIK
FORMS: tuple[OffsetForm, ...] = (
    OffsetForm(_F, "x-wear", "G10 P{number} X{value}", "lathe X wear offset"),
    OffsetForm(_F, "x-geometry", "G10 P{geometry} X{value}", "lathe X geometry offset"),
    OffsetForm(_F, "length-wear", "G90 G10 L11 P{number} R{value}", "tool length wear (H)",
               modal="G90"),
    OffsetForm(_F, "length-geometry", "G90 G10 L10 P{number} R{value}",
               "tool length geometry (H)", modal="G90"),
    OffsetForm(_F, "radius-wear", "G90 G10 L13 P{number} R{value}", "tool radius wear (D)",
               modal="G90"),
    OffsetForm(_F, "radius-geometry", "G90 G10 L12 P{number} R{value}",
               "tool radius geometry (D)", modal="G90"),
    OffsetForm(_S, "length1-wear", "$TC_DP12[{number},{edge}]={value}", "wear length 1"),
    OffsetForm(_S, "length2-wear", "$TC_DP13[{number},{edge}]={value}", "wear length 2"),
    OffsetForm(_S, "length3-wear", "$TC_DP14[{number},{edge}]={value}", "wear length 3"),
    OffsetForm(_S, "radius-wear", "$TC_DP15[{number},{edge}]={value}", "wear radius"),
    OffsetForm(_S, "length1-geometry", "$TC_DP3[{number},{edge}]={value}", "geometry length 1"),
    OffsetForm(_S, "length2-geometry", "$TC_DP4[{number},{edge}]={value}", "geometry length 2"),
    OffsetForm(_S, "length3-geometry", "$TC_DP5[{number},{edge}]={value}", "geometry length 3"),
    OffsetForm(_S, "radius-geometry", "$TC_DP6[{number},{edge}]={value}", "geometry radius"),
)
TYPE_NAMES: tuple[str, ...] = tuple(dict.fromkeys(form.name for form in FORMS))


def form_for(control: str, name: str) -> OffsetForm | None:
    return next((f for f in FORMS if f.control == control and f.name == name), None)


def type_names(control: str) -> tuple[str, ...]:
    return tuple(form.name for form in FORMS if form.control == control)
