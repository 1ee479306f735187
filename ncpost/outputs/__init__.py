"""What ncpost does with a decision: the output kinds a feature may name (`[feature.output]`)
and their renderers. `load_output` checks an output table; see docs/interface.md."""

from ncpost.outputs import kinds as _kinds  # noqa: F401  (registers the shipped kinds)
from ncpost.outputs.kinds import LinuxCNCOutput, OffsetProgramOutput, ProgramOutput
from ncpost.outputs.registry import OUTPUTS, OutputConfig, OutputKind, load_output, output_keys

__all__ = ["OUTPUTS", "LinuxCNCOutput", "OffsetProgramOutput", "OutputConfig", "OutputKind",
           "ProgramOutput", "load_output", "output_keys"]
