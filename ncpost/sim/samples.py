"""The paper's part as NC programs: periphery grinding of a 35-degree diamond insert.

Insert: rhombus with a 35-degree corner angle, inscribed circle D = 9.435 mm (the gauged
dimension), corner radius 0.4 mm. The insert turns on C; the wheel carriage feeds on X. X is
programmed as the distance of the wheel face from the insert axis (the wheel radius, 175 mm,
is taken care of by the work offset), so for each C angle X is where a 350 mm wheel touches the
rounded rhombus. Larger X leaves a larger insert: the profile's `axis_per_dimension = 0.5`.

`python -m ncpost.sim.samples [DIR]` writes sample_programs/insert_35deg_*; the benchmark
repeats the passes to make programs of any size.
"""

from __future__ import annotations

import functools
import math
import sys
from collections.abc import Iterator
from pathlib import Path

INSCRIBED = 9.435  # mm, the gauged diameter
CORNER_RADIUS = 0.4  # mm
HALF_ANGLE = math.radians(17.5)  # half of the 35-degree corner
WHEEL_RADIUS = 175.0  # mm (350 mm resin-bonded diamond wheel, #220)
WHEEL_RPM = 982  # 18 m/s on a 350 mm wheel
STEP = 2.5  # degrees of C per block
CLEAR = 20.0  # X clearance position (mm)
MACHINE_SAFE = 300.0  # X in machine coordinates, wheel carriage fully back

# (name, stock left on the inscribed radius, feed)
PASSES = (("ROUGH", 0.02, 120), ("FINISH", 0.0, 60))

NAMES = {"fanuc": "insert_35deg_fanuc.nc", "sinumerik": "insert_35deg_sinumerik.mpf",
         "linuxcnc": "insert_35deg_linuxcnc.ngc"}


def _corner_centres() -> list[tuple[float, float]]:
    inner = INSCRIBED / 2 - CORNER_RADIUS
    acute = inner / math.sin(HALF_ANGLE)  # along the long diagonal
    obtuse = inner / math.cos(HALF_ANGLE)  # along the short diagonal
    return [(acute, 0.0), (-acute, 0.0), (0.0, obtuse), (0.0, -obtuse)]


def wheel_x(c_degrees: float, stock: float = 0.0) -> float:
    """X of the wheel face when the insert is turned by C.

    The insert is its core rhombus (the corner centres) grown by the corner radius, so the
    wheel centre stays `R + radius` away from the core: the furthest point of that condition
    over the core's edges, each a concave function along its edge.
    """
    angle = math.radians(c_degrees)
    cos, sin = math.cos(angle), math.sin(angle)
    reach = WHEEL_RADIUS + CORNER_RADIUS + stock
    corners = [(cx * cos - cy * sin, cx * sin + cy * cos) for cx, cy in _corner_centres()]
    corners = [corners[0], corners[2], corners[1], corners[3]]  # around the rhombus

    def centre_x(x: float, y: float) -> float:
        return x + math.sqrt(reach * reach - y * y)

    best = max(centre_x(x, y) for x, y in corners)
    for (ax, ay), (bx, by) in zip(corners, corners[1:] + corners[:1], strict=True):
        dx, dy = bx - ax, by - ay
        if abs(dy) < 1e-12:
            continue
        slope = dx / dy
        y = math.copysign(reach * abs(slope) / math.sqrt(1 + slope * slope), slope)
        t = (y - ay) / dy
        if 0 < t < 1:
            best = max(best, centre_x(ax + t * dx, y))
    return best - WHEEL_RADIUS


@functools.lru_cache(maxsize=256)
def contour(stock: float, step: float = STEP) -> list[tuple[str, str]]:
    """(X, C) text pairs of one pass around the insert, 4 decimals for X."""
    count = round(360 / step)
    return [(f"{wheel_x(i * step, stock):.4f}", f"{i * step:.1f}") for i in range(count + 1)]


class _Writer:
    def __init__(self, dialect: str, numbered: bool) -> None:
        self.dialect = dialect
        self.numbered = numbered
        self.number = 0

    def block(self, text: str) -> str:
        if not self.numbered:
            return text + "\n"
        self.number = self.number + 10 if self.number < 99990 else 10
        return f"N{self.number} {text}\n"

    def comment(self, text: str) -> str:
        if self.dialect == "sinumerik":
            return f"; {text}\n"
        return f"({text})\n"


def program(dialect: str, passes: Iterator[tuple[str, float, int]] | None = None) -> Iterator[str]:
    """The periphery-grinding cycle in one dialect, line by line (LF endings)."""
    numbered = dialect != "linuxcnc"
    out = _Writer(dialect, numbered)
    point = "." if dialect == "fanuc" else ""
    yield from _start(dialect, out)
    for name, stock, feed in passes if passes is not None else PASSES:
        yield out.comment(f"{name} PASS: STOCK {stock:.3f} MM ON THE RADIUS")
        points = contour(stock)
        first_x, _ = points[0]
        yield out.block(f"G0 X{CLEAR:.1f} C0{point}")
        if dialect == "sinumerik":
            yield out.block(f"G1 X=AC({first_x}) F{feed}")
        else:
            yield out.block(f"G1 X{first_x} F{feed}{point}")
        for x, c in points[1:]:
            yield out.block(f"G1 X{x} C{c}")
    yield from _end(dialect, out)


ABOUT = (
    "35 DEG DIAMOND INSERT, INSCRIBED CIRCLE 9.435 MM: PERIPHERY GRINDING",
    "AGATHON 400 COMBI, YT15 CARBIDE, RESIN DIAMOND WHEEL D350 #220",
    "X: WHEEL CARRIAGE INFEED, WHEEL FACE TO INSERT AXIS IN MM. C: INSERT ROTATION",
    "NCPOST SHIFTS THE ABSOLUTE X VALUES BY THE COMPENSATION",
)
# Per dialect: lines before the comments, blocks after them, blocks at the end, final lines.
_FRAME = {
    "fanuc": (
        ["%", "O1234 (INSERT 35DEG IC9.435)"],
        ["G21 G90 G17 G40 G49 G80 G94", "G54",
         f"G53 G0 X{MACHINE_SAFE:.1f} (CARRIAGE BACK, MACHINE POSITION)", f"M3 S{WHEEL_RPM}",
         "M8", "G0 Y0. C0."],
        ["G4 X3. (SPARK OUT 3 S: X IS A TIME HERE)", "G91 G1 X0.5 F60. (BACK OFF, INCREMENTAL)",
         f"G90 G0 X{CLEAR:.1f}", f"G53 G0 X{MACHINE_SAFE:.1f}", "M9", "M5", "M30"],
        ["%"],
    ),
    "sinumerik": (
        ["%_N_INSERT35_MPF", ";$PATH=/_N_MPF_DIR"],
        ["G71 G90 G17 G40 G64 DIAMOF", "G54",
         f"G0 SUPA X{MACHINE_SAFE:.0f} ; carriage back, machine position",
         "R1=3 ; spark-out time (s)", f"M3 S{WHEEL_RPM}", "M8", "G0 Y0 C0"],
        ["G4 F=R1 ; spark out", "G1 X=IC(0.5) F60 ; back off, incremental",
         f"G0 X{CLEAR:.0f}", f"G0 G153 X{MACHINE_SAFE:.0f}", "M9", "M5", "M30"],
        [],
    ),
    "linuxcnc": (
        ["%"],
        ["G21 G90 G17 G40 G49 G80 G94 G91.1 G8", "G54",
         f"G53 G0 X{MACHINE_SAFE:.0f} (carriage back, machine position)", f"M3 S{WHEEL_RPM}",
         "M8", "G0 Y0 C0"],
        ["G4 P3 (spark out 3 s)", "G91 G1 X0.5 F60 (back off, incremental)",
         f"G90 G0 X{CLEAR:.0f}", f"G53 G0 X{MACHINE_SAFE:.0f}", "M9", "M5", "M2"],
        ["%"],
    ),
}


def _start(dialect: str, out: _Writer) -> Iterator[str]:
    first, blocks, _, _ = _FRAME[dialect]
    yield from (line + "\n" for line in first)
    yield from (out.comment(text.lower() if dialect == "linuxcnc" else text) for text in ABOUT)
    yield from map(out.block, blocks)


def _end(dialect: str, out: _Writer) -> Iterator[str]:
    _, _, blocks, last = _FRAME[dialect]
    yield from map(out.block, blocks)
    yield from (line + "\n" for line in last)


def write_samples(folder: Path) -> list[Path]:
    written = []
    for dialect, name in NAMES.items():
        path = folder / name
        path.write_text("".join(program(dialect)), encoding="utf-8", newline="")
        written.append(path)
    return written


if __name__ == "__main__":  # pragma: no cover
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("sample_programs")
    for path in write_samples(target):
        print(path)
