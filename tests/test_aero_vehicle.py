"""Vehicle files: parsing, defaults and clear errors naming the field."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flapcosim.aerodynamics.vehicle import VehicleFileError, load_vehicle

MODELS = Path(__file__).resolve().parents[1] / "models"

GOOD = """
name = "test"
[mass]
mass = 0.5
inertia = [[0.01, 0, 0], [0, 0.02, 0], [0, 0, 0.03]]
[[wing]]
mirror = true
chordwise_panels = 2
spanwise_panels = 3
  [[wing.section]]
  leading_edge = [0.0, 0.0, 0.0]
  chord = 0.2
  [[wing.section]]
  leading_edge = [0.0, 0.5, 0.0]
  chord = 0.1
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "vehicle.toml"
    path.write_text(text)
    return path


def test_shipped_models_load() -> None:
    for name in ("glider.toml", "flapper.toml"):
        vehicle = load_vehicle(MODELS / name)
        assert vehicle.mass_properties.mass > 0
        assert vehicle.reference.c_ref > 0


def test_reference_defaults_are_main_wing_planform(tmp_path: Path) -> None:
    vehicle = load_vehicle(write(tmp_path, GOOD))
    # linear taper 0.2 -> 0.1 over a 0.5 m half span, both halves
    assert vehicle.reference.s_ref == pytest.approx(2 * 0.15 * 0.5)
    assert vehicle.reference.b_ref == pytest.approx(1.0)
    mac = (0.2**2 + 0.2 * 0.1 + 0.1**2) / 3.0 / 0.15  # (2/S) * integral of c^2
    assert vehicle.reference.c_ref == pytest.approx(mac)
    assert vehicle.wings[0].core_radius == pytest.approx(1e-4 * 0.15)


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("mass = 0.5\n", "", "mass.mass"),  # missing field
        ("chord = 0.2", "chord = -0.2", "wing[0].section[0].chord"),  # negative chord
        ("chordwise_panels = 2", "chordwise_panels = 0", "wing[0].chordwise_panels"),  # zero panels
        ("mirror = true", "mirror = true\nspan_panels = 3", "wing[0].span_panels"),  # unknown key
        ("chord = 0.1", "chord = nan", "wing[0].section[1].chord"),  # NaN
        ("mass = 0.5", "mass = inf", "mass.mass"),
        ("[0, 0.02, 0]", "[0, -0.02, 0]", "mass.inertia"),  # not positive definite
        ("[0, 0.02, 0]", "[0.001, 0.02, 0]", "mass.inertia"),  # not symmetric
        ("mirror = true", 'mirror = true\ncamber = "NACA24"', "wing[0].camber"),
        ("mirror = true", 'mirror = true\nspanwise_spacing = "log"', "wing[0].spanwise_spacing"),
        ('name = "test"', 'name = "test"\n[wake]\nmodel = "frozen"', "wake.model"),
    ],
)
def test_bad_vehicle_files_name_the_field(tmp_path: Path, old: str, new: str, field: str) -> None:
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(VehicleFileError) as info:
        load_vehicle(path)
    message = str(info.value)
    assert str(path) in message
    assert f"'{field}'" in message


def test_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(VehicleFileError, match="not found"):
        load_vehicle(tmp_path / "nope.toml")
    with pytest.raises(VehicleFileError, match="not a valid TOML"):
        load_vehicle(write(tmp_path, "[mass\nmass = 1"))


def test_user_hooks_load_from_files_next_to_the_vehicle(tmp_path: Path) -> None:
    (tmp_path / "hooks.py").write_text(
        "def kin(t):\n    return {'flap': 10.0 * t}\n"
        "def ext(t, op):\n    return ([1.0, 0.0, 0.0], [0.0, 0.0, 0.0])\n"
    )
    text = GOOD.replace("chord = 0.1\n", "chord = 0.1\n  [wing.kinematics]\n  function = 'hooks.py:kin'\n")
    text += "[external_loads]\nfunction = 'hooks.py:ext'\n"
    vehicle = load_vehicle(write(tmp_path, text))
    assert vehicle.wings[0].kinematics.user_function(2.0) == {"flap": 20.0}
    assert vehicle.external_loads is not None
    bad = GOOD + "[external_loads]\nfunction = 'hooks.py:missing'\n"
    with pytest.raises(VehicleFileError, match="external_loads.function"):
        load_vehicle(write(tmp_path, bad))


def test_sinusoid_units_are_degrees_and_hertz(tmp_path: Path) -> None:
    text = GOOD.replace(
        "chord = 0.1\n",
        "chord = 0.1\n  [wing.kinematics]\n  flap = { amplitude = 30.0, frequency = 2.0, phase = 90.0, offset = 5.0 }\n",
    )
    osc = load_vehicle(write(tmp_path, text)).wings[0].kinematics.flap
    assert osc.angle(0.0) == pytest.approx(math.radians(35.0))
    assert osc.angle(0.25) == pytest.approx(math.radians(-25.0))
    assert osc.rate(0.125) == pytest.approx(-math.radians(30.0) * 4 * math.pi, rel=1e-12)
    assert np.isfinite(osc.rate(0.0))
