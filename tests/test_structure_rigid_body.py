"""The in-process MuJoCo rigid body (flapcosim.structure.MujocoRigidBody)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flapcosim.conventions import GRAVITY_EARTH, earth_from_body, euler_from_matrix, make_state, rot_z
from flapcosim.structure.mass_properties import mean_principal_inertia, validate_inertia
from flapcosim.structure.rigid_body import MujocoRigidBody

MODELS = Path(__file__).resolve().parents[1] / "models"
INERTIA = np.array([[0.12, 0.01, -0.02], [0.01, 0.31, 0.015], [-0.02, 0.015, 0.37]])


def invariants(x: np.ndarray, inertia_body: np.ndarray) -> tuple[np.ndarray, float]:
    """Angular momentum (Earth axes) and rotational energy from the 12-vector."""
    r = earth_from_body(x[3:6])
    j_earth = r @ inertia_body @ r.T
    omega = x[9:12]
    return j_earth @ omega, 0.5 * omega @ j_earth @ omega


@pytest.mark.parametrize("substeps", [1, 4])
def test_ballistic_motion(substeps):
    # Oracle (validation-oracles.md, rigid body): RK4 reproduces p0 + v0 t + g t^2/2 to
    # round-off, where semi-implicit Euler would be off by g dt t / 2 = 5e-2 m here.
    dt = 0.01
    p0, v0 = np.array([1.0, -2.0, -100.0]), np.array([15.0, 1.0, -4.0])
    body = MujocoRigidBody(0.8, INERTIA, dt, substeps, make_state(p=p0, theta=(0.1, 0.2, 0.3), v=v0))
    for n in range(1, 101):
        x = body.step(np.zeros(6))
        t = n * dt
        np.testing.assert_allclose(x[:3], p0 + v0 * t + 0.5 * GRAVITY_EARTH * t * t, rtol=0, atol=1e-12)
        np.testing.assert_allclose(x[6:9], v0 + GRAVITY_EARTH * t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(x[3:6], (0.1, 0.2, 0.3), rtol=0, atol=1e-14)
    assert body.time == pytest.approx(1.0, abs=1e-12)


def test_constant_force_and_moment_about_a_principal_axis():
    # A tilted body with diagonal J, at rest, under an Earth-axes moment along its body
    # z axis: it turns about that fixed axis with omega = M/Izz t, angle M/Izz t^2/2
    # (exact for the RK4: the rate is linear in t). The force adds F/m to gravity.
    dt, izz, mz = 0.01, 0.4, 0.2
    j = np.diag([0.2, 0.3, izz])
    theta0 = np.array([0.3, -0.4, 0.5])
    r0 = earth_from_body(theta0)
    force = np.array([1.0, -2.0, 0.5])
    mass = 2.0
    body = MujocoRigidBody(mass, j, dt, 1, make_state(theta=theta0))
    wrench = np.concatenate([force, r0 @ np.array([0.0, 0.0, mz])])
    for n in range(1, 51):
        x = body.step(wrench)
        t = n * dt
        alpha = mz / izz
        np.testing.assert_allclose(x[9:12], r0[:, 2] * alpha * t, rtol=0, atol=1e-13)
        expected_r = r0 @ rot_z(0.5 * alpha * t * t)
        np.testing.assert_allclose(x[3:6], euler_from_matrix(expected_r), rtol=0, atol=1e-13)
        np.testing.assert_allclose(x[:3], 0.5 * (force / mass + GRAVITY_EARTH) * t * t, rtol=0, atol=1e-12)


def test_earth_axes_omega_for_spin_about_a_principal_axis():
    # Torque-free spin about the body z axis of a tilted body: omega in Earth axes is
    # constant and equal to the body z axis in Earth axes times the rate (a free joint
    # reports it in body axes; the state must not).
    dt, rate = 0.01, 3.0
    theta0 = np.array([0.4, 0.3, -0.6])
    r0 = earth_from_body(theta0)
    body = MujocoRigidBody(1.0, np.diag([0.2, 0.3, 0.4]), dt, 1, make_state(theta=theta0, omega=rate * r0[:, 2]))
    for n in range(1, 101):
        x = body.step(np.zeros(6))
        np.testing.assert_allclose(x[9:12], rate * r0[:, 2], rtol=0, atol=1e-13)
        np.testing.assert_allclose(earth_from_body(x[3:6]), r0 @ rot_z(rate * n * dt), rtol=0, atol=1e-12)
    body_omega = body.data.qvel[3:6]
    np.testing.assert_allclose(body_omega, (0.0, 0.0, rate), atol=1e-13)


@pytest.mark.slow
def test_torque_free_spin_conserves_momentum_and_energy():
    # Oracle (validation-oracles.md): asymmetric body, 20 s, RK4: angular-momentum drift
    # ~1e-6 relative, energy ~1e-11. Measured here at dt = 1 ms: 4.8e-7 and 1.4e-14.
    # (MuJoCo's RK4 combines stage rates for the attitude, so the momentum direction
    # error is second order in dt: 4.8e-5 at dt = 10 ms.)
    dt = 1e-3
    x0 = make_state(theta=(0.2, -0.3, 0.5), omega=(1.5, -0.8, 2.0))
    body = MujocoRigidBody(1.3, INERTIA, dt, 1, x0)
    l0, e0 = invariants(body.state(), INERTIA)
    drift_l = drift_e = 0.0
    for _ in range(20000):
        l, e = invariants(body.step(np.zeros(6)), INERTIA)
        drift_l = max(drift_l, np.linalg.norm(l - l0) / np.linalg.norm(l0))
        drift_e = max(drift_e, abs(e - e0) / e0)
    assert drift_l < 1e-6
    assert drift_e < 1e-11
    # The motion is not trivial: omega wanders in Earth axes while L stays put.
    assert np.linalg.norm(body.state()[9:12] - x0[9:12]) > 0.1


def test_rollback_is_bit_identical():
    dt = 0.01
    x0 = make_state(p=(0, 0, -10), theta=(0.1, 0.2, 0.3), v=(10, 0, 1), omega=(0.5, -0.2, 0.3))
    reference = MujocoRigidBody(1.5, INERTIA, dt, 2, x0)
    iterated = MujocoRigidBody(1.5, INERTIA, dt, 2, x0)
    rng = np.random.default_rng(3)
    for n in range(40):
        accepted = np.array([1.0, 0.5, -10.0, 0.01, -0.02, 0.03]) * (1 + 0.02 * n)
        x_ref = reference.step(accepted)
        snapshot = iterated.save()
        for _ in range(3):
            iterated.restore(snapshot)
            assert not np.array_equal(iterated.step(accepted + rng.normal(size=6)), x_ref)
        iterated.restore(snapshot)
        np.testing.assert_array_equal(iterated.step(accepted), x_ref)
        np.testing.assert_array_equal(iterated.save(), reference.save())
    assert not snapshot.flags.writeable


def test_properties_and_mass_from_inertia():
    body = MujocoRigidBody(2.5, INERTIA, 0.02, 4)
    assert body.mass == 2.5 and body.dt == 0.02 and body.substeps == 4
    assert body.model.opt.timestep == 0.005
    np.testing.assert_array_equal(body.inertia_body, INERTIA)  # as given, not rebuilt from MuJoCo's principal axes
    assert mean_principal_inertia(body.inertia_body) == np.trace(INERTIA) / 3
    # MuJoCo holds the same tensor (principal moments and axes) to round-off.
    np.testing.assert_allclose(body._inertia_from_model(), INERTIA, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(body.state(), np.zeros(12))


def test_user_mjcf_body():
    dt = 0.01
    body = MujocoRigidBody.from_mjcf(MODELS / "example_free_body.xml", "glider", dt)
    assert body.mass == 1.2
    expected = np.array([[0.05, 0.002, -0.004], [0.002, 0.08, 0.001], [-0.004, 0.001, 0.12]])
    np.testing.assert_allclose(body.inertia_body, expected, rtol=0, atol=1e-14)
    # The file's Euler integrator, timestep and upward gravity are overridden.
    assert body.model.opt.timestep == dt
    for n in range(1, 51):
        x = body.step(np.zeros(6))
    np.testing.assert_allclose(x[:3], 0.5 * GRAVITY_EARTH * (50 * dt) ** 2, rtol=0, atol=1e-12)
    # Same physics as the body built from the numbers.
    other = MujocoRigidBody(1.2, expected, dt)
    x0 = make_state(theta=(0.1, 0.2, 0.3), omega=(1.0, 2.0, -1.0))
    body.set_state(x0)
    other.set_state(x0)
    for _ in range(20):
        np.testing.assert_allclose(body.step(np.ones(6)), other.step(np.ones(6)), rtol=0, atol=1e-13)


@pytest.mark.parametrize(
    "body_name, words",
    [("wing", "no body named 'wing'"), ("test_stand", "exactly one joint, a free joint")],
)
def test_user_mjcf_errors(body_name, words):
    with pytest.raises(ValueError, match=words):
        MujocoRigidBody.from_mjcf(MODELS / "example_free_body.xml", body_name, 0.01)


def test_user_mjcf_missing_file(tmp_path):
    with pytest.raises(ValueError, match="MJCF file not found"):
        MujocoRigidBody.from_mjcf(tmp_path / "nope.xml", "glider", 0.01)


def test_user_mjcf_cg_offset(tmp_path):
    path = tmp_path / "offset.xml"
    path.write_text(
        '<mujoco><worldbody><body name="b"><freejoint/>'
        '<inertial pos="0.1 0 0" mass="1" diaginertia="0.1 0.1 0.1"/></body></worldbody></mujoco>'
    )
    with pytest.raises(ValueError, match="body frame must be at the CG"):
        MujocoRigidBody.from_mjcf(path, "b", 0.01)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_wrench(bad):
    body = MujocoRigidBody(1.0, INERTIA, 0.01)
    before = body.save()
    wrench = np.zeros(6)
    wrench[2] = bad
    with pytest.raises(ValueError, match="not finite"):
        body.step(wrench)
    np.testing.assert_array_equal(body.save(), before)


def test_wrench_shape():
    with pytest.raises(ValueError, match="shape"):
        MujocoRigidBody(1.0, INERTIA, 0.01).step(np.zeros(5))


@pytest.mark.parametrize(
    "inertia, words",
    [
        ([[0.1, 0.01, 0], [0.0, 0.2, 0], [0, 0, 0.25]], "not symmetric"),
        (np.diag([0.1, -0.2, 0.25]), "not positive definite"),
        (np.diag([0.1, 0.0, 0.15]), "not positive definite"),
        (np.diag([0.1, 0.1, 0.5]), "triangle inequality"),
        (np.diag([0.1, np.nan, 0.2]), "non-finite"),
        (np.eye(2), "3x3"),
    ],
)
def test_bad_inertia(inertia, words):
    with pytest.raises(ValueError, match=words):
        MujocoRigidBody(1.0, inertia, 0.01)


def test_bad_inertia_message_names_the_value():
    with pytest.raises(ValueError, match=r"-0\.2"):
        validate_inertia(np.diag([0.1, -0.2, 0.25]))


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(mass=0.0), "mass must be"),
        (dict(mass=np.nan), "mass must be"),
        (dict(dt=0.0), "dt must be"),
        (dict(substeps=0), "substeps must be"),
        (dict(substeps=1.5), "substeps must be"),
        (dict(x0=np.full(12, np.nan)), "state is not finite"),
    ],
)
def test_bad_arguments(kwargs, words):
    args = dict(mass=1.0, inertia_body=INERTIA, dt=0.01, substeps=1, x0=None) | kwargs
    with pytest.raises(ValueError, match=words):
        MujocoRigidBody(**args)


def test_from_vehicle_file():
    from flapcosim.aerodynamics.vehicle import load_vehicle

    path = MODELS / "glider.toml"
    props = load_vehicle(path).mass_properties
    body = MujocoRigidBody.from_vehicle(path, 0.01, 2)
    assert body.mass == props.mass and body.substeps == 2
    np.testing.assert_array_equal(body.inertia_body, props.inertia_body)


def test_a_diverging_step_raises_and_is_undone() -> None:
    """MuJoCo resets a blown-up simulation silently; the body must refuse instead."""
    body = MujocoRigidBody(1.0, np.diag([0.1, 0.2, 0.3]), 0.01, x0=make_state(v=(3.0, 0.0, 0.0)))
    body.step(np.zeros(6))
    before = body.state()
    with pytest.raises(FloatingPointError, match="diverging state"):
        body.step([1e300, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert np.array_equal(body.state(), before)
    assert np.array_equal(body.step(np.zeros(6)), MujocoRigidBody(1.0, np.diag([0.1, 0.2, 0.3]), 0.01, x0=before).step(np.zeros(6)))
