"""A simulated batch grinder: grinds each part with the program that is really in the job folder.

It knows nothing the service knows. For part k it reads the program file the control would run,
finds its X shift by comparing it with the master program text, and produces
`dimension_k = disturbance_k + gain * shift / axis_per_dimension + noise_k`, where `gain` is
how much the real axis moves per commanded mm (1 when the profile's axis_per_dimension is right).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, replace
from decimal import Decimal
from pathlib import Path

import numpy as np

from ncpost.errors import BadInput
from ncpost.laws.base import dec
from ncpost.profile import Profile
from ncpost.sim.series import Series

GAUGE_STEP = Decimal("0.0001")  # the MT 60K counter shows 4 decimals in mm
HEADER_PART = re.compile(r"NCPOST PART=(\d+)")


def noise(n: int, sigma: float, seed: int) -> tuple[Decimal, ...]:
    """Reproducible process noise, rounded to the gauge's step so every figure is exact."""
    if sigma <= 0:
        return (Decimal(0),) * n
    draws = np.random.default_rng(seed).normal(0.0, sigma, n)
    return tuple((Decimal(repr(float(x))) / GAUGE_STEP).quantize(Decimal(1)) * GAUGE_STEP
                 for x in draws)


def with_noise(series: Series, sigma: float, seed: int) -> Series:
    """The series the parts really have without compensation: disturbance plus noise."""
    extra = noise(len(series), sigma, seed)
    dims = tuple(float(dec(d) + e) for d, e in zip(series.dimension, extra, strict=True))
    return replace(series, dimension=dims)


FEATURE_HEADER = re.compile(r"NCPOST PART=(\d+) COM=\S+ OFFSET=(\S+) LAW=\S+ FEATURE=([\w-]+)")


def feature_shifts(master_text: str, program_text: str, profile: Profile
                   ) -> dict[str, tuple[int, Decimal]]:
    """Per feature, the part its header line is for and its section's X shift, as a control
    would see them: the header says the shifts, and the program must be exactly the master
    with those shifts (BadInput otherwise), so the text, not the header, decides."""
    from ncpost.gcode import rewrite_feature_lines

    lines = program_text.splitlines()
    headers = [line for line in lines if FEATURE_HEADER.search(line)]
    found = {m[3]: (int(m[1]), Decimal(m[2]))
             for m in (FEATURE_HEADER.search(line) for line in headers) if m}
    offsets = {name: shift for name, (_, shift) in found.items()}
    again = "".join(rewrite_feature_lines(master_text.splitlines(keepends=True), offsets,
                                          profile, source="<master>", headers=headers))
    if again != program_text:
        raise BadInput("differs from its master in more than each section's X shift",
                       source="<program>")
    return found


def program_part(text: str) -> int | None:
    """The part number a dropped program was made for, from its NCPOST header comment."""
    found = HEADER_PART.search(text[:4096])
    return int(found.group(1)) if found else None


@dataclass
class SimulatedGrinder:
    profile: Profile
    master: Path
    program: Path
    disturbance: Series
    noise_sigma: float = 0.0
    seed: int = 0
    gain: float = 1.0
    # how a program's X shift is found; None: from its text against the master's. The
    # LinuxCNC demo measures it by running the program (ncpost.controls.linuxcnc.grinding)
    shift_measure: Callable[[str], Decimal] | None = None

    def __post_init__(self) -> None:
        self.master_text = self.master.read_text(encoding="utf-8")
        self.real = with_noise(self.disturbance, self.noise_sigma, self.seed)

    def shift_of(self, program_text: str) -> Decimal:
        if self.shift_measure is not None:
            return self.shift_measure(program_text)
        from ncpost.gcode import measure_shift

        return measure_shift(self.master_text, program_text, self.profile)

    def grind(self, index: int, program_text: str) -> Decimal:
        """The true dimension of the part at `index` ground with `program_text`."""
        if not 0 <= index < len(self.real):
            raise BadInput(f"part index {index} is outside the scenario")
        shift = self.shift_of(program_text)
        moved = dec(self.gain) * shift / dec(self.profile.axis.axis_per_dimension)
        return dec(self.real.dimension[index]) + moved
