"""The bound-geometry map G: lattice layout, kinematics, trailing-edge offset."""
from __future__ import annotations

import math

import numpy as np
import pytest

from aero_cases import level_state, rectangular_wing
from flapcosim.aerodynamics import geometry, solver


def test_lattice_layout_of_a_flat_rectangular_wing() -> None:
    model = solver.build_aero_model(rectangular_wing(4.0, 4, 3, chord=2.0), dt=0.1)
    right, left = model.surfaces
    b = geometry.bound_geometry(right, 0.0, np.zeros(3), 1e-5)
    # front legs at quarter chords (chord 2, 4 panels of 0.5): x = -0.125, -0.625, ...
    assert np.allclose(b.rings[:-1, 0, 0], [-0.125, -0.625, -1.125, -1.625])
    assert np.allclose(b.rings[-1, :, 0], -2.0)  # TE back legs on the TE with no offset
    assert np.allclose(b.collocation[:, 0, 0], [-0.375, -0.875, -1.375, -1.875])
    # every ring, both halves, circulates the same way: normals all +z (down) for a flat wing
    bl = geometry.bound_geometry(left, 0.0, np.zeros(3), 1e-5)
    assert np.allclose(b.normals, [0.0, 0.0, 1.0]) and np.allclose(bl.normals, [0.0, 0.0, 1.0])
    assert np.all(np.diff(bl.collocation[0, :, 1]) > 0) and np.all(bl.collocation[..., 1] < 0)
    assert b.areas.sum() == pytest.approx(2.0 * 4.0)


def test_trailing_edge_offset_is_a_quarter_of_the_freestream_travel() -> None:
    dt = 0.05
    model = solver.build_aero_model(rectangular_wing(6.0, 2, 2), dt=dt)
    x = level_state(8.0, 4.0)
    frame = solver._frame(model, x, "test")
    bound = solver._bound(model, frame, 0.0)
    te = geometry.surface_grid(model.surfaces[0], 0.0, 1e-6)[0][-1]
    offset = bound[0].rings[-1] - te
    assert np.allclose(offset, 0.25 * dt * frame.freestream_body)
    # freestream in body axes: from ahead and below at 4 deg angle of attack
    assert np.allclose(frame.freestream_body, 8.0 * np.array([-math.cos(math.radians(4)), 0, -math.sin(math.radians(4))]))


def test_flapping_velocity_matches_finite_difference_and_mirrors() -> None:
    wing_extra = {
        "kinematics": {
            "flap": {"amplitude": 25.0, "frequency": 3.0, "phase": 10.0},
            "pitch": {"amplitude": 8.0, "frequency": 3.0, "phase": 90.0, "offset": 2.0},
            "sweep": {"amplitude": 5.0, "frequency": 3.0},
        }
    }
    model = solver.build_aero_model(rectangular_wing(6.0, 3, 4, wing_extra=wing_extra), dt=0.01)
    right, left = model.surfaces
    t, h = 0.123, 1e-6
    grid, velocity = geometry.surface_grid(right, t, 1e-6)
    fd = (geometry.surface_grid(right, t + h, 1e-6)[0] - geometry.surface_grid(right, t - h, 1e-6)[0]) / (2 * h)
    assert np.allclose(velocity, fd, rtol=1e-6, atol=1e-8)
    grid_l, velocity_l = geometry.surface_grid(left, t, 1e-6)
    mirror = np.array([1.0, -1.0, 1.0])
    assert np.array_equal(grid_l, (grid * mirror)[:, ::-1])
    assert np.array_equal(velocity_l, (velocity * mirror)[:, ::-1])
    # positive flap is tip up (-z), at the phase where the flap angle is positive
    model_up = solver.build_aero_model(
        rectangular_wing(6.0, 1, 2, wing_extra={"kinematics": {"flap": {"offset": 20.0}}}), dt=0.01
    )
    tip = geometry.surface_grid(model_up.surfaces[0], 0.0, 1e-6)[0][0, -1]
    assert tip[2] == pytest.approx(-3.0 * math.sin(math.radians(20.0)))


def test_naca_camber_line() -> None:
    xi = np.array([0.0, 0.4, 1.0])
    z = geometry.camber_line("NACA2412", xi)
    assert z[0] == 0.0 and z[2] == pytest.approx(0.0, abs=1e-15)
    assert z[1] == pytest.approx(0.02)  # max camber 2% at 40% chord
    assert np.all(geometry.camber_line("flat", xi) == 0.0)
    assert np.allclose(geometry.spacing(4, "cosine"), 0.5 * (1 - np.cos(np.pi * np.linspace(0, 1, 5))))
