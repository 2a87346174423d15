"""MJCF text for the structural models built from plain mass properties."""
from __future__ import annotations

import numpy as np


def _num(value: float) -> str:
    # repr() round-trips a float exactly, so the compiled model holds the very value given.
    return repr(float(value))


def _vec(values) -> str:
    return " ".join(_num(v) for v in np.asarray(values, dtype=float).ravel())


def _fullinertia(inertia_body: np.ndarray) -> str:
    j = np.asarray(inertia_body, dtype=float)
    return _vec([j[0, 0], j[1, 1], j[2, 2], j[0, 1], j[0, 2], j[1, 2]])


def _header(name: str, timestep: float) -> str:
    # Gravity and the integrator are set again on the compiled model; the text only
    # has to be a valid, contact-free model.
    return (
        f'<mujoco model="{name}">\n'
        '  <compiler angle="radian" inertiafromgeom="false"/>\n'
        f'  <option timestep="{_num(timestep)}" integrator="RK4" gravity="0 0 9.80665">\n'
        '    <flag contact="disable"/>\n'
        "  </option>\n"
    )


def free_body_xml(mass: float, inertia_body: np.ndarray, timestep: float, body_name: str = "vehicle") -> str:
    """A single body with a free joint, its frame at the CG."""
    return (
        _header("flapcosim_rigid_body", timestep)
        + "  <worldbody>\n"
        f'    <body name="{body_name}" pos="0 0 0">\n'
        f'      <freejoint name="{body_name}_free"/>\n'
        f'      <inertial pos="0 0 0" mass="{_num(mass)}" fullinertia="{_fullinertia(inertia_body)}"/>\n'
        "    </body>\n"
        "  </worldbody>\n"
        "</mujoco>\n"
    )


def gimbal_rig_xml(mass: float, inertia_body: np.ndarray, timestep: float, body_name: str = "vehicle") -> str:
    """A body on a ball joint at its CG, the CG pinned at the origin (a wind-tunnel gimbal)."""
    return (
        _header("flapcosim_gimbal_rig", timestep)
        + "  <worldbody>\n"
        f'    <body name="{body_name}" pos="0 0 0">\n'
        f'      <joint name="{body_name}_gimbal" type="ball" pos="0 0 0" damping="0"/>\n'
        f'      <inertial pos="0 0 0" mass="{_num(mass)}" fullinertia="{_fullinertia(inertia_body)}"/>\n'
        "    </body>\n"
        "  </worldbody>\n"
        "</mujoco>\n"
    )
