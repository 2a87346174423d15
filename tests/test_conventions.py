"""flapcosim.conventions: axes, Euler z-y-x <-> matrix <-> quaternion, the degree guard."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from flapcosim import conventions as cv

GRID_DEG = [-179.0, -135.0, -90.0, -30.0, 0.0, 15.0, 60.0, 120.0, 180.0]
PITCH_DEG = [-85.0, -60.0, -20.0, 0.0, 10.0, 45.0, 85.0]  # away from +-90 (gimbal lock, out of scope)


def attitudes():
    for roll, pitch, yaw in itertools.product(GRID_DEG, PITCH_DEG, GRID_DEG):
        yield np.radians([roll, pitch, yaw])


def wrap_equal(a: np.ndarray, b: np.ndarray, atol: float) -> bool:
    d = (np.asarray(a) - np.asarray(b) + math.pi) % (2 * math.pi) - math.pi
    return bool(np.all(np.abs(d) < atol))


def test_layout():
    assert cv.STATE_SIZE == 12 and cv.LOAD_SIZE == 6
    x = np.arange(12.0)
    p, th, v, w = cv.split_state(x)
    np.testing.assert_array_equal(np.concatenate([p, th, v, w]), x)
    np.testing.assert_array_equal(x[cv.ATTITUDE], (3, 4, 5))
    np.testing.assert_array_equal(cv.make_state(p=(1, 2, 3), omega=(4, 5, 6))[cv.ANGULAR_VELOCITY], (4, 5, 6))
    assert cv.STATE_PORT_NAMES[0] == "state.p[1]" and cv.STATE_PORT_NAMES[11] == "state.omega[3]"
    assert cv.LOAD_PORT_NAMES == ("load.F[1]", "load.F[2]", "load.F[3]", "load.M[1]", "load.M[2]", "load.M[3]")
    np.testing.assert_array_equal(cv.GRAVITY_EARTH, (0.0, 0.0, 9.80665))  # z down
    with pytest.raises(ValueError, match="shape"):
        cv.split_state(np.zeros(11))


def test_elementary_rotations_are_right_handed():
    # Rz(90 deg) takes x to y, Ry(90 deg) takes z to x, Rx(90 deg) takes y to z.
    q = math.pi / 2
    np.testing.assert_allclose(cv.rot_z(q) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(cv.rot_y(q) @ [0, 0, 1], [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(cv.rot_x(q) @ [0, 1, 0], [0, 0, 1], atol=1e-15)


def test_composition_order_is_intrinsic_zyx():
    phi, theta, psi = 0.3, -0.2, 1.1
    r = cv.earth_from_body((phi, theta, psi))
    np.testing.assert_allclose(r, cv.rot_z(psi) @ cv.rot_y(theta) @ cv.rot_x(phi), atol=1e-15)
    assert not np.allclose(r, cv.rot_x(phi) @ cv.rot_y(theta) @ cv.rot_z(psi))


def test_positive_pitch_is_nose_up():
    # Body x is forward, Earth z is down: nose up means the body x axis gets a negative z.
    nose = cv.earth_from_body((0.0, math.radians(10.0), 0.0)) @ [1.0, 0.0, 0.0]
    assert nose[2] < 0.0 and nose[0] > 0.0
    # Positive roll puts the right wing (body +y) down (+z), positive yaw turns the nose right (+y).
    assert (cv.earth_from_body((0.2, 0.0, 0.0)) @ [0, 1, 0])[2] > 0.0
    assert (cv.earth_from_body((0.0, 0.0, 0.2)) @ [1, 0, 0])[1] > 0.0


def test_euler_matrix_round_trip_on_grid():
    for euler in attitudes():
        back = cv.euler_from_matrix(cv.earth_from_body(euler))
        assert wrap_equal(back, euler, 1e-12), (np.degrees(euler), np.degrees(back))
        r = cv.earth_from_body(euler)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-14)


def test_quaternion_euler_round_trip_on_grid():
    for euler in attitudes():
        q = cv.quat_from_euler(euler)
        assert q[0] >= 0.0
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
        assert wrap_equal(cv.euler_from_quat(q), euler, 1e-12), np.degrees(euler)
        np.testing.assert_allclose(cv.matrix_from_quat(q), cv.earth_from_body(euler), atol=1e-14)


def test_quaternion_matches_half_angle_product():
    # q = qz(psi) qy(theta) qx(phi), each q_axis = (cos(a/2), sin(a/2) axis), MuJoCo's (w, x, y, z).
    def mul(a, b):
        w1, x1, y1, z1 = a
        w2, x2, y2, z2 = b
        return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                         w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])

    for phi, theta, psi in attitudes():
        qx = np.array([math.cos(phi / 2), math.sin(phi / 2), 0, 0])
        qy = np.array([math.cos(theta / 2), 0, math.sin(theta / 2), 0])
        qz = np.array([math.cos(psi / 2), 0, 0, math.sin(psi / 2)])
        q = mul(qz, mul(qy, qx))
        q = q if q[0] >= 0 else -q
        got = cv.quat_from_euler((phi, theta, psi))
        # w = 0 leaves the sign free: compare as rotations then.
        if abs(q[0]) < 1e-12:
            assert min(np.abs(got - q).max(), np.abs(got + q).max()) < 1e-12
        else:
            np.testing.assert_allclose(got, q, atol=1e-12)


def test_matrix_from_quat_normalises():
    q = cv.quat_from_euler((0.1, 0.2, 0.3))
    np.testing.assert_allclose(cv.matrix_from_quat(3.0 * q), cv.matrix_from_quat(q), atol=1e-15)


def test_quat_from_matrix_all_branches():
    # Rotations by ~180 deg exercise the trace <= 0 branches.
    for axis in np.eye(3):
        for angle in (math.pi, 0.9 * math.pi, 0.5):
            r = cv.rot_x(angle) if axis[0] else cv.rot_y(angle) if axis[1] else cv.rot_z(angle)
            np.testing.assert_allclose(cv.matrix_from_quat(cv.quat_from_matrix(r)), r, atol=1e-14)


def test_gimbal_lock_fallback_does_not_raise():
    r = cv.earth_from_body((0.3, math.pi / 2, 0.5))
    phi, theta, psi = cv.euler_from_matrix(r)
    assert phi == 0.0 and theta == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(cv.earth_from_body((phi, theta, psi)), r, atol=1e-7)


def test_omega_frame_conversions():
    r = cv.earth_from_body((0.3, -0.4, 1.0))
    w_body = np.array([0.1, -2.0, 0.7])
    w_earth = cv.omega_earth_from_body(w_body, r)
    np.testing.assert_allclose(w_earth, r @ w_body)
    np.testing.assert_allclose(cv.omega_body_from_earth(w_earth, r), w_body, atol=1e-15)


def test_attitude_degrees_checked_accepts_the_half_open_range():
    deg = cv.attitude_degrees_checked(np.radians([180.0, -89.0, 179.999]))
    np.testing.assert_allclose(deg, (180.0, -89.0, 179.999), atol=1e-12)
    np.testing.assert_allclose(cv.attitude_degrees_checked(np.zeros(3)), 0.0)


@pytest.mark.parametrize(
    "angles_deg, name",
    [((-180.0, 0.0, 0.0), "roll phi"), ((0.0, 190.0, 0.0), "pitch theta"), ((0.0, 0.0, -200.0), "yaw psi"),
     ((0.0, float("nan"), 0.0), "pitch theta"), ((float("inf"), 0.0, 0.0), "roll phi")],
)
def test_attitude_degrees_checked_rejects(angles_deg, name):
    with pytest.raises(cv.OrientationError, match=f"step 7: {name}") as err:
        cv.attitude_degrees_checked(np.radians(angles_deg), where="step 7")
    assert isinstance(err.value, ValueError)
    assert "(-180, 180]" in str(err.value)
