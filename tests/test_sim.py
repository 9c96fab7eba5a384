"""The simulated cell: the wrench the sensor sees at rest, the servo, the operator's hand, smoke runs."""

import mujoco
import numpy as np
import pinocchio as pin
from conftest import ideal_cell

from wtp.cell.physics import can_collide, skip_collisions_if_none_possible
from wtp.cell.sim import Cell, SimParams


def test_static_tool_reads_its_weight(any_tool):
    """At 20 random orientations, held at rest, the noiseless sensor reads the tool's weight and its moment."""
    cell = ideal_cell(any_tool)
    rng = np.random.default_rng(3)
    m, c = any_tool.mass_kg, any_tool.com_sensor_m
    for _ in range(20):
        q = np.clip(cell.home + rng.uniform(-1.0, 1.0, 7), cell.limits.position_lower + 0.1,
                    cell.limits.position_upper - 0.1)
        cell.reset(q)
        for _ in range(5):
            cell.step()
        weight = m * cell.truth.g_S
        np.testing.assert_allclose(cell.truth.wrench_S[:3], weight, atol=1e-4)
        np.testing.assert_allclose(cell.truth.wrench_S[3:], np.cross(c, weight), atol=1e-5)
        np.testing.assert_allclose(cell.ft_reading, cell.truth.wrench_S, atol=1e-12)


def test_every_scene_steps_without_warnings(any_tool):
    """One simulated second under small random references raises no MuJoCo warning."""
    cell = ideal_cell(any_tool)
    rng = np.random.default_rng(11)
    target = cell.home.copy()
    for k in range(500):
        if k % 50 == 0:
            target = cell.home + rng.uniform(-0.05, 0.05, 7)
        cell.set_reference(cell.q_ref + 0.02 * (target - cell.q_ref))
        cell.step()
    assert cell.warnings() == {}
    assert np.all(np.isfinite(cell.data.qpos))


def test_servo_holds_home_with_heavy_tool(gripper):
    """The position servo holds `home` with the 2 kg gripper within 0.1 mm at the flange."""
    cell = Cell(gripper, SimParams())
    p0 = cell.data.site("flange").xpos.copy()
    for _ in range(500):
        cell.step()
        assert np.linalg.norm(cell.data.site("flange").xpos - p0) < 1e-4


def test_servo_follows_a_500hz_reference_with_little_lag(gripper):
    """A smooth 0.3 rad, 0.5 Hz motion of every joint is followed with a few ms of lag (2 / omega_n = 6.4 ms at 50 Hz)."""
    cell = ideal_cell(gripper)
    w = 2 * np.pi * 0.5
    errors = []
    for _ in range(1000):
        t = cell.time + cell.params.control_dt
        cell.set_reference(cell.home + 0.3 * np.sin(w * t) ** 2, 0.3 * w * np.sin(2 * w * t))
        cell.step()
        errors.append(cell.truth.q - (cell.home + 0.3 * np.sin(w * cell.time) ** 2))
    errors = np.abs(np.array(errors))
    peak_velocity = 0.3 * w
    lag_s = 2 / (2 * np.pi * cell.params.servo_hz)
    assert errors.max() < 1.2 * lag_s * peak_velocity
    assert errors[500:].max() > 0.5 * lag_s * peak_velocity  # no feed-forward: the lag is real
    assert np.all(np.abs(cell.actuator_torques()) <= cell.limits.torque + 1e-9)


def test_operator_truth_is_the_applied_wrench_at_the_sensor(gripper):
    """The operator's wrench, moved from the grasp to the sensor origin, is what the sensor loses (arm held at rest)."""
    cell = ideal_cell(gripper)
    force, torque = np.array([10.0, -4.0, 6.0]), np.array([0.3, 0.1, -0.2])
    cell.step()
    at_rest = cell.truth.wrench_S.copy()
    cell.set_operator_wrench(force, torque)
    for _ in range(250):
        cell.step()
    R = cell.truth.R_world_sensor
    kin_lever = cell.data.site("grasp").xpos - cell.truth.p_world_sensor
    expected = np.concatenate([R.T @ force, R.T @ (torque + np.cross(kin_lever, force))])
    np.testing.assert_allclose(cell.truth.operator_S, expected, atol=1e-12)
    # Once the stiff servo has settled, the reading has changed by the operator's wrench.
    np.testing.assert_allclose(cell.truth.wrench_S - at_rest, cell.truth.operator_S, atol=0.05)


def test_true_motion_of_the_sensor_frame(cylinder):
    """The truth's a, omega, alpha of ft_sensor match finite differences of its pose along a motion."""
    cell = ideal_cell(cylinder)
    w = 2 * np.pi * 1.0
    poses, truths = [], []
    for _ in range(300):
        t = cell.time + cell.params.control_dt
        cell.set_reference(cell.home + 0.2 * np.sin(w * t), 0.2 * w * np.cos(w * t))
        cell.step()
        poses.append((cell.truth.R_world_sensor.copy(), cell.truth.p_world_sensor.copy()))
        truths.append((cell.truth.a_S.copy(), cell.truth.omega_S.copy(), cell.truth.alpha_S.copy()))
    dt = cell.params.control_dt
    for k in range(100, 290, 17):
        (R0, p0), (R1, p1), (R2, p2) = poses[k - 1], poses[k], poses[k + 1]
        a_W = (p2 - 2 * p1 + p0) / dt**2
        np.testing.assert_allclose(R1.T @ a_W, truths[k][0], atol=0.02 * max(1.0, np.abs(a_W).max()))
        omega_W = pin.log3(R2 @ R0.T) / (2 * dt)
        # Semi-implicit Euler moves positions with each step's end velocity: up to a step's worth of alpha.
        tolerance = 1e-3 + cell.params.physics_dt * np.abs(truths[k][2]).max()
        np.testing.assert_allclose(R1.T @ omega_W, truths[k][1], atol=tolerance)


def test_seeded_runs_are_deterministic(cylinder):
    """The same seed gives bit-identical sensor and encoder readings."""
    readings = []
    for _ in range(2):
        cell = Cell(cylinder, SimParams(seed=42))
        for _ in range(50):
            cell.step()
        readings.append((cell.ft_reading.copy(), cell.q_measured.copy()))
    np.testing.assert_array_equal(readings[0][0], readings[1][0])
    np.testing.assert_array_equal(readings[0][1], readings[1][1])


def test_compiled_physics_tick_equals_the_bindings_path(any_tool):
    """The tick through MuJoCo's C functions from one kernel and the tick through the Python bindings
    give bit-identical states, truth and readings, under random references and operator wrenches."""
    cells = [Cell(any_tool, SimParams(seed=5)) for _ in range(2)]
    assert cells[0]._c_tick is not None  # the library was found beside the bindings
    cells[1]._c_tick = None
    rng = np.random.default_rng(8)
    for k in range(300):
        if k % 25 == 0:
            target = cells[0].home + rng.uniform(-0.2, 0.2, 7)
            force, torque = rng.normal(scale=15.0, size=3), rng.normal(scale=1.0, size=3)
        for cell in cells:
            cell.set_reference(cell.q_ref + 0.05 * (target - cell.q_ref), rng.normal(scale=0.0, size=7))
            cell.set_operator_wrench(force, torque)
            cell.step()
        a, b = cells
        for name in ("qpos", "qvel", "qacc", "ctrl", "sensordata", "xfrc_applied"):
            np.testing.assert_array_equal(getattr(a.data, name), getattr(b.data, name), err_msg=name)
        for name in ("a_S", "alpha_S", "omega_S", "wrench_S", "operator_S"):
            np.testing.assert_array_equal(getattr(a.truth, name), getattr(b.truth, name), err_msg=name)
        np.testing.assert_array_equal(a.ft_reading, b.ft_reading)
        np.testing.assert_array_equal(a.q_measured, b.q_measured)
    assert a.time == b.time and a.warnings() == b.warnings() == {}


def test_collision_detection_is_skipped_only_where_nothing_can_touch_and_changes_no_bit(any_tool):
    """wtp's cell has no geoms that can collide: its collision detection is off, and the ticks are bit-identical
    to those with it on, under random references (some past the joint limits: their constraints stay) and wrenches."""
    cells = [Cell(any_tool, SimParams(seed=3)) for _ in range(2)]
    assert not can_collide(cells[0].model) and not cells[0].collisions
    assert cells[0].model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    cells[1].model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    rng = np.random.default_rng(11)
    upper = cells[0].limits.position_upper
    limited = 0
    for k in range(300):
        if k % 30 == 0:
            target = cells[0].home + rng.uniform(-0.3, 0.3, 7)
            if k % 60 == 0:
                target[k % 7] = upper[k % 7] + 0.2  # into the joint's limit
            force, torque = rng.normal(scale=20.0, size=3), rng.normal(scale=1.0, size=3)
        for cell in cells:
            cell.set_reference(cell.q_ref + 0.08 * (target - cell.q_ref))
            cell.set_operator_wrench(force, torque)
            cell.step()
        a, b = cells
        limited += a.data.nefc > 0
        for name in ("qpos", "qvel", "qacc", "ctrl", "sensordata", "efc_force"):
            np.testing.assert_array_equal(getattr(a.data, name), getattr(b.data, name), err_msg=name)
        np.testing.assert_array_equal(a.ft_reading, b.ft_reading)
        assert a.data.ncon == b.data.ncon == 0
    assert limited > 0  # the limit constraints were exercised


def test_can_collide_reads_the_geoms_filter_bits_and_pairs():
    """Two geoms whose contype meets the other's conaffinity can collide; bits that never meet, or one geom, cannot."""
    def model(first, second, pair=""):
        return mujoco.MjModel.from_xml_string(
            f'<mujoco><worldbody><geom name="a" size="1" contype="{first[0]}" conaffinity="{first[1]}"/>'
            f'<body><freejoint/><geom name="b" size="1" contype="{second[0]}" conaffinity="{second[1]}"/></body>'
            f'</worldbody>{pair}</mujoco>')
    assert can_collide(model((1, 0), (0, 1))) and can_collide(model((0, 2), (2, 0))) and can_collide(model((1, 1), (1, 1)))
    assert not can_collide(model((1, 0), (1, 0))) and not can_collide(model((0, 0), (0, 0)))
    assert can_collide(model((0, 0), (0, 0), '<contact><pair geom1="a" geom2="b"/></contact>'))
    lone = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size="1"/></worldbody></mujoco>')
    assert not can_collide(lone)
    colliding = model((1, 1), (1, 1))
    assert not skip_collisions_if_none_possible(colliding)
    assert not colliding.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)


def test_the_brakes_hold_the_arm_against_a_push_its_servo_cannot_and_reset_releases_them():
    """Unbraked, 600 N and 60 N m at the grasp overpower the servo (the arm runs away); braked at the same instant,
    the arm stays within 0.05 deg for 1 s, and after `reset` it moves under its servo again. Inactive, the brakes
    change nothing: two cells, one braked and released by reset, step bit for bit alike."""
    from wtp.model.tool import load_tool

    tool = load_tool("gripper")
    push, twist = np.array([0.0, 600.0, -300.0]), np.array([30.0, 0.0, 50.0])
    moved = {}
    for braked in (False, True):
        cell = Cell(tool, SimParams(seed=1))
        q0 = cell.truth.q.copy()
        if braked:
            cell.brake()
        cell.set_operator_wrench(push, twist)
        for _ in range(500):
            cell.step()
        moved[braked] = float(np.degrees(np.max(np.abs(cell.truth.q - q0))))
        assert cell.braked == braked
    assert moved[False] > 5.0 and moved[True] < 0.05, moved
    released, fresh = Cell(tool, SimParams(seed=1)), Cell(tool, SimParams(seed=1))
    released.brake()
    released.reset()
    assert not released.braked
    for cell in (released, fresh):
        cell.set_operator_wrench(np.array([0.0, 0.0, -20.0]))
        for _ in range(50):
            cell.step()
    np.testing.assert_array_equal(released.truth.q, fresh.truth.q)
