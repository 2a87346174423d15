"""The functional step: conservation, symmetry, frame invariance, ground effect,
immutability and the orientation seam."""
from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from aero_cases import advance, level_state, rectangular_wing
from flapcosim import conventions
from flapcosim.aerodynamics import solver

FLAPPING = {
    "kinematics": {
        "flap": {"amplitude": 20.0, "frequency": 2.0},
        "pitch": {"amplitude": 10.0, "frequency": 2.0, "phase": 90.0},
    }
}


def run(model: solver.AeroModel, x0: np.ndarray, steps: int, moving: bool = True):
    snap, load = solver.initial_snapshot(model, x0)
    snaps, loads = [snap], [load]
    x = x0
    for _ in range(steps):
        x = advance(x, model.dt) if moving else x
        snap, load = solver.step(model, snap, x)
        snaps.append(snap)
        loads.append(load)
    return snaps, loads


def test_symmetric_flapping_gives_no_lateral_loads() -> None:
    """The general path (both halves computed): lateral loads zero to round-off."""
    vehicle = rectangular_wing(6.0, 3, 6, wake="free", wing_extra=FLAPPING)
    model = solver.build_aero_model(vehicle, dt=0.02, exploit_symmetry=False)
    snaps, loads = run(model, level_state(5.0, 4.0), 40)
    assert not any(s.symmetric for s in snaps)
    span = model.vehicle.reference.b_ref
    # Zero to round-off: mirrored halves sum their Biot-Savart terms in different
    # orders, and a free wake amplifies those 1e-16 differences (to ~1e-11 here).
    for load in loads:
        scale = np.abs(load.force_body).max()
        assert abs(load.force_body[1]) < 1e-9 * scale  # side force
        assert abs(load.moment_body[0]) < 1e-9 * scale * span  # rolling moment
        assert abs(load.moment_body[2]) < 1e-9 * scale * span  # yawing moment
    lifts = [-l.force_body[2] for l in loads[1:]]
    assert max(lifts) - min(lifts) > 0.5 * np.mean(np.abs(lifts))  # the flapping really loads it


def test_symmetry_mode_is_exact_and_matches_the_general_path() -> None:
    """A mirror-symmetric flow computed on the right halves (and mirrored) equals the
    full computation to round-off, with exactly zero lateral loads; any asymmetry in
    the state takes the general path."""
    vehicle = rectangular_wing(6.0, 3, 6, wake="free", wing_extra=FLAPPING, extra={"ground": {"plane_z": 3.0}})
    fast = solver.build_aero_model(vehicle, dt=0.02)
    full = solver.build_aero_model(vehicle, dt=0.02, exploit_symmetry=False)
    snaps_fast, loads_fast = run(fast, level_state(5.0, 4.0), 30)
    _, loads_full = run(full, level_state(5.0, 4.0), 30)
    assert all(s.symmetric for s in snaps_fast)
    for a, b in zip(loads_fast, loads_full):
        scale = np.abs(b.vector()).max()
        assert np.allclose(a.vector(), b.vector(), rtol=0.0, atol=1e-9 * scale)
        assert a.force_body[1] == 0.0 and a.moment_body[0] == 0.0 and a.moment_body[2] == 0.0
    last = snaps_fast[-1]
    for right, left in ((0, 1),):
        assert np.array_equal(last.wake_points[left], (last.wake_points[right] * [1, -1, 1])[:, ::-1])
    sideslip = level_state(5.0, 4.0)
    sideslip[7] = 1e-9
    snaps, _ = run(fast, sideslip, 3)
    assert not any(s.symmetric for s in snaps)
    rolled = level_state(5.0, 4.0)
    rolled[3] = 1e-9  # a rolled attitude breaks the ground image's symmetry
    assert not solver.initial_snapshot(fast, rolled)[0].symmetric
    tail = rectangular_wing(6.0, 2, 2, wing_extra={"mirror": False})
    assert not solver.build_aero_model(tail, 0.02).exploit_symmetry


def test_moving_wing_and_moving_air_give_the_same_loads() -> None:
    speed = 6.0
    still_air = rectangular_wing(5.0, 3, 5, wake="free", wing_extra=FLAPPING)
    windy = rectangular_wing(5.0, 3, 5, wake="free", wing_extra=FLAPPING, extra={"atmosphere": {"wind": [-speed, 0.0, 0.0]}})
    x_moving = level_state(speed, 3.0)
    x_still = x_moving.copy()
    x_still[6:9] = 0.0
    _, loads_a = run(solver.build_aero_model(still_air, 0.02), x_moving, 30, moving=True)
    _, loads_b = run(solver.build_aero_model(windy, 0.02), x_still, 30, moving=False)
    for a, b in zip(loads_a, loads_b):
        assert np.allclose(a.vector(), b.vector(), rtol=1e-12, atol=1e-12 * np.abs(a.vector()).max())


def test_total_circulation_is_conserved() -> None:
    """Kelvin: per strip, bound circulation + all free (shed) span-wise vorticity = 0.

    Bound circulation of a strip is its TE ring strength; the free vorticity is the
    TE line (wake row 0 minus the TE ring) plus every wake span-wise line.
    """
    model = solver.build_aero_model(rectangular_wing(4.0, 3, 4, wake="free", wing_extra=FLAPPING), dt=0.02)
    snaps, _ = run(model, level_state(5.0, 5.0), 25)
    for snap in snaps[1:]:
        for k in range(len(model.surfaces)):
            bound = snap.surface_gamma(model, k)[-1]
            wake = snap.wake_strengths[k]
            te_line = wake[0] - bound
            wake_lines = np.diff(np.vstack([wake, np.zeros_like(wake[:1])]), axis=0)  # between rows, and the last edge
            total = bound + te_line + wake_lines.sum(axis=0)
            assert np.allclose(total, 0.0, atol=1e-13 * np.abs(bound).max())
            # and the wake strengths are the TE history, carried unchanged by convection
        prev = snaps[snap.n - 1]
        for k in range(len(model.surfaces)):
            assert np.array_equal(snap.wake_strengths[k][0], prev.surface_gamma(model, k)[-1])
            assert np.array_equal(snap.wake_strengths[k][1:], prev.wake_strengths[k])


def test_ground_effect_raises_lift_near_the_plane_and_vanishes_far() -> None:
    def final_cl(height_in_chords: float | None) -> float:
        extra = {} if height_in_chords is None else {"ground": {"plane_z": height_in_chords}}
        model = solver.build_aero_model(rectangular_wing(6.0, 4, 6, extra=extra), dt=0.125)
        _, loads = run(model, level_state(1.0, 4.0), 80)
        return loads[-1].coefficients["CL"]

    free = final_cl(None)
    assert final_cl(0.3) > 1.1 * free
    assert final_cl(0.3) > final_cl(1.0) > free
    assert final_cl(40.0) == pytest.approx(free, rel=2e-3)


def test_ground_image_depends_on_position_and_attitude() -> None:
    model = solver.build_aero_model(rectangular_wing(6.0, 2, 3, extra={"ground": {"plane_z": 0.5}}), dt=0.1)
    snap, low = solver.initial_snapshot(model, level_state(1.0, 4.0, position=(0, 0, 0.0)))
    _, high = solver.initial_snapshot(model, level_state(1.0, 4.0, position=(0, 0, -2.0)))
    assert low.coefficients["CL"] > high.coefficients["CL"]


def test_step_never_writes_into_its_inputs_and_is_deterministic() -> None:
    model = solver.build_aero_model(rectangular_wing(6.0, 3, 4, wake="free", wing_extra=FLAPPING), dt=0.02)
    snaps, _ = run(model, level_state(5.0, 4.0), 5)
    snap = snaps[-1]
    before = pickle.dumps(snap)
    x_end = advance(snap.state, model.dt)
    x_copy = x_end.copy()
    first = solver.step(model, snap, x_end)
    second = solver.step(model, snap, x_end)
    assert pickle.dumps(snap) == before
    assert np.array_equal(x_end, x_copy)
    assert np.array_equal(first[1].vector(), second[1].vector())
    assert pickle.dumps(first[0]) == pickle.dumps(second[0])
    with pytest.raises(ValueError):
        snap.gamma[0] = 1.0  # read-only arrays make an accidental in-place write fail loudly
    with pytest.raises(ValueError):
        snap.wake_points[0][0, 0, 0] = 1.0
    # the induced transport is computed once per snapshot and reused
    assert "transport" in snap._cache
    restored = pickle.loads(before)
    assert np.array_equal(solver.step(model, restored, x_end)[1].vector(), first[1].vector())


def test_orientation_seam_and_non_finite_state_are_hard_errors() -> None:
    model = solver.build_aero_model(rectangular_wing(6.0, 2, 2), dt=0.02)
    snap, _ = solver.initial_snapshot(model, level_state(5.0, 4.0))
    bad = level_state(5.0, 4.0)
    bad[5] = math.radians(181.0)
    with pytest.raises(conventions.OrientationError, match=r"step 1 .*yaw psi = 181"):
        solver.step(model, snap, bad)
    bad = level_state(5.0, 4.0)
    bad[3] = -math.pi  # -180 is outside (-180, 180]
    with pytest.raises(conventions.OrientationError, match="roll phi"):
        solver.step(model, snap, bad)
    ok = level_state(5.0, 4.0)
    ok[5] = math.pi  # +180 is inside
    solver.step(model, snap, ok)
    nan = level_state(5.0, 4.0)
    nan[7] = float("nan")
    with pytest.raises(ValueError, match=r"state.v\[2\]"):
        solver.step(model, snap, nan)
    with pytest.raises(ValueError, match="dt"):
        solver.build_aero_model(model.vehicle, -1.0)


def test_external_loads_hook_in_wind_axes(tmp_path) -> None:
    (tmp_path / "ext.py").write_text("def drag(t, op):\n    return ([-2.0, 0.0, 0.0], [0.0, 0.5, 0.0])\n")
    from flapcosim.aerodynamics.vehicle import load_vehicle

    text = (
        "[mass]\nmass = 1.0\ninertia = [[1,0,0],[0,1,0],[0,0,1]]\n"
        "[external_loads]\nfunction = 'ext.py:drag'\n"
        "[[wing]]\nchordwise_panels = 2\nspanwise_panels = 2\nmirror = true\n"
        "  [[wing.section]]\n  leading_edge = [0, 0, 0]\n  chord = 1.0\n"
        "  [[wing.section]]\n  leading_edge = [0, 3, 0]\n  chord = 1.0\n"
    )
    (tmp_path / "v.toml").write_text(text)
    with_hook = solver.build_aero_model(load_vehicle(tmp_path / "v.toml"), 0.05)
    without = solver.build_aero_model(load_vehicle(tmp_path / "v.toml").__class__(**{**load_vehicle(tmp_path / "v.toml").__dict__, "external_loads": None}), 0.05)
    x = level_state(4.0, 5.0)
    _, a = solver.initial_snapshot(with_hook, x)
    _, b = solver.initial_snapshot(without, x)
    # wind-axes x is along the flight path (Earth +x here): a 2 N drag acts along Earth -x
    assert np.allclose(a.force_earth - b.force_earth, [-2.0, 0.0, 0.0], atol=1e-12)
    assert np.allclose(a.moment_body - b.moment_body, [0.0, 0.5, 0.0], atol=1e-12)


def test_unpickled_snapshots_stay_read_only() -> None:
    model = solver.build_aero_model(rectangular_wing(4.0, 2, 2, wake="free"), dt=0.05)
    snaps, _ = run(model, level_state(5.0, 3.0), 3)
    copy = pickle.loads(pickle.dumps(snaps[-1]))
    for array in (copy.gamma, copy.state, copy.wake_points[1], copy.wake_strengths[0], copy.bound[0].rings):
        with pytest.raises(ValueError):
            array.flat[0] = 1.0


def test_wake_truncation_keeps_the_newest_rows() -> None:
    full = solver.build_aero_model(rectangular_wing(4.0, 2, 3, wake="free"), dt=0.05)
    cut = solver.build_aero_model(rectangular_wing(4.0, 2, 3, wake="free", extra={"wake": {"model": "free", "max_rows": 4}}), dt=0.05)
    snaps_full, loads_full = run(full, level_state(5.0, 3.0), 8)
    snaps_cut, loads_cut = run(cut, level_state(5.0, 3.0), 8)
    for a, b in zip(snaps_full[:5], snaps_cut[:5]):  # identical until the first row is dropped
        assert np.array_equal(a.wake_points[0], b.wake_points[0])
    last = snaps_cut[-1]
    assert last.wake_rows == 4 and last.wake_points[0].shape[0] == 5
    # the kept rows are the newest: the oldest kept row was shed (from Gamma_4) before any
    # row was dropped, so it matches the full run's exactly; newer ones feel the loss of
    # the starting vortex, a few percent here
    assert np.array_equal(last.wake_strengths[0][-1], snaps_full[-1].wake_strengths[0][3])
    assert np.allclose(last.wake_strengths[0], snaps_full[-1].wake_strengths[0][:4], rtol=0.05)
    assert loads_cut[-1].coefficients["CL"] != loads_full[-1].coefficients["CL"]
