"""A small flat flapping wing as vehicle-file text: mirrored rectangular halves of 5 cm
chord and 10 cm span, flapping 30 degrees at 10 Hz. The kernel warm-up flies it, and so
do the aero FMU's benchmark and tests (each with its own name and lattice)."""
from __future__ import annotations

_TEMPLATE = """\
name = "{name}"
[[wing]]
name = "main"
chordwise_panels = {chordwise}
spanwise_panels = {spanwise}
mirror = true
[[wing.section]]
leading_edge = [0.0, 0.0, 0.0]
chord = 0.05
[[wing.section]]
leading_edge = [0.0, 0.1, 0.0]
chord = 0.05
[wing.kinematics.flap]
amplitude = 30.0
frequency = 10.0
[mass]
mass = 0.03
cg = [0.0125, 0.0, 0.0]
inertia = [[1e-5, 0, 0], [0, 2e-5, 0], [0, 0, 2.5e-5]]
"""


def flat_wing_toml(name: str, chordwise: int, spanwise: int) -> str:
    """Vehicle-file text; `spanwise` panels per mirrored half."""
    return _TEMPLATE.format(name=name, chordwise=chordwise, spanwise=spanwise)
