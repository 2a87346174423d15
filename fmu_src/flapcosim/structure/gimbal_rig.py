"""A wind-tunnel-style gimbal: the CG carried along a prescribed path, the three rotations free."""
from __future__ import annotations

from typing import Sequence

import mujoco
import numpy as np

from flapcosim.conventions import (
    ANGULAR_VELOCITY,
    ATTITUDE,
    POSITION,
    VELOCITY,
    euler_from_matrix,
    matrix_from_quat,
    omega_body_from_earth,
    omega_earth_from_body,
    quat_from_euler,
)
from flapcosim.structure.mass_properties import validate_inertia, validate_mass
from flapcosim.structure.mjcf import gimbal_rig_xml
from flapcosim.structure.mujoco_component import MujocoComponent, check_state, check_timing


class MujocoGimbalRig(MujocoComponent):
    """A body on a ball joint at its CG; the CG moves uniformly, p = p0 + v0 (t - t0).

    With v0 = 0 this is a gimbal pinned in place; with v0 = the flight speed it is a
    wind tunnel seen from the air, so the aerodynamics sees its airspeed. Uniform
    translation is inertial, so the rotation obeys the same Euler equations either way.
    The applied force only loads the mount and gravity acts at the pivot: only the
    moment M turns the body. Same constructor and methods as MujocoRigidBody.
    """

    def __init__(
        self,
        mass: float,
        inertia_body: np.ndarray,
        dt: float,
        substeps: int = 1,
        x0: Sequence[float] | None = None,
    ) -> None:
        dt, substeps = check_timing(dt, substeps)
        mass = validate_mass(mass)
        inertia = validate_inertia(inertia_body)
        model = mujoco.MjModel.from_xml_string(gimbal_rig_xml(mass, inertia, dt / substeps))
        super().__init__(model, model.body("vehicle").id, dt, substeps, inertia)
        self.set_state(check_state(x0))

    def identity_items(self) -> dict[str, object]:
        # the prescribed CG path is not in MuJoCo's state: a state of another path does not fit
        return {"path_p0": self._p0.tolist(), "path_v0": self._v0.tolist(), "path_t0": self._t0}

    def state(self) -> np.ndarray:
        # The body frame is world-aligned at the pivot, so the ball joint's quaternion is
        # the attitude and its angular velocity is in body axes.
        rot = matrix_from_quat(self._data.qpos[self._qpos : self._qpos + 4])
        x = np.empty(12)
        # MuJoCo's time is part of the restored state, so the prescribed path rolls back too.
        x[POSITION] = self._p0 + self._v0 * (self._data.time - self._t0)
        x[ATTITUDE] = euler_from_matrix(rot)
        x[VELOCITY] = self._v0
        x[ANGULAR_VELOCITY] = omega_earth_from_body(self._data.qvel[self._qvel : self._qvel + 3], rot)
        return x

    def set_state(self, x: Sequence[float], time: float = 0.0) -> None:
        """Attitude and rate as given; the CG path restarts at x's p with x's v."""
        s = check_state(x)
        self._p0, self._v0, self._t0 = s[POSITION].copy(), s[VELOCITY].copy(), float(time)
        quat = quat_from_euler(s[ATTITUDE])
        mujoco.mj_resetData(self._model, self._data)
        self._data.time = float(time)
        self._data.qpos[self._qpos : self._qpos + 4] = quat
        self._data.qvel[self._qvel : self._qvel + 3] = omega_body_from_earth(s[ANGULAR_VELOCITY], matrix_from_quat(quat))
        mujoco.mj_forward(self._model, self._data)
