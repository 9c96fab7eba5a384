"""Tests of wtp.control.compensation against an independent Newton-Euler oracle (paper eq. 3-12).

Oracle: a rigid body given as point masses, or as (m, c, I about the COM); its wrench
is computed about the COM (f = m (a_c - g), tau_O = I_c alpha + omega x I_c omega + c x f),
never through the regressor. Sign convention as in wtp/control/compensation.py: the reading is
the tool's load on the sensor, reading = bias + F_op - (sensor's wrench on the tool).
"""

import numpy as np
import pytest

from wtp.control.compensation import (
    CompensationError,
    CompensationMode,
    Compensator,
    CompensatorParams,
    Tare,
    apply_deadband,
    apply_deadband_into,
    inertial_vector,
    inertial_vector_from_parameters,
    parameter_uncertainty,
    regressor,
    regressor_into,
    threshold,
    threshold_into,
)

try:
    from wtp.model.tool import ParameterUncertainty, Tool
except ImportError:  # wtp/model/tool.py was written by another engineer; skipped until it landed
    Tool = ParameterUncertainty = None

needs_tool = pytest.mark.skipif(Tool is None, reason="wtp/model/tool.py has not landed yet")

G = 9.81
ZERO3 = np.zeros(3)


# --- the oracle -----------------------------------------------------------------------


def random_rotation(rng):
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def random_point_masses(rng, n=8):
    """Point masses [kg] and positions [m] of a random rigid body (always physical)."""
    masses = rng.uniform(0.05, 0.8, size=n)
    points = rng.normal(scale=0.06, size=(n, 3)) + rng.uniform(-0.15, 0.15, size=3)
    return masses, points


def mass_com_inertia(masses, points):
    """(m, c, I about the COM) of point masses, all in the points' frame."""
    m = masses.sum()
    c = masses @ points / m
    d = points - c
    I_c = sum(mi * (di @ di * np.eye(3) - np.outer(di, di)) for mi, di in zip(masses, d))
    return m, c, I_c


def random_body(rng):
    return mass_com_inertia(*random_point_masses(rng))


def phi_of(m, c, I_c):
    """phi of eq. (6), built here independently: I_O = I_c + m (|c|^2 E - c c^T)."""
    I_o = I_c + m * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
    return np.concatenate([[m], m * c, I_o[[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]])


def newton_euler(m, c, I_c, a, alpha, omega, g):
    """Wrench [f; tau about the sensor origin] the sensor must apply to move the body."""
    a_com = a + np.cross(alpha, c) + np.cross(omega, np.cross(omega, c))
    f = m * (a_com - g)
    tau = I_c @ alpha + np.cross(omega, I_c @ omega) + np.cross(c, f)
    return np.concatenate([f, tau])


def weight_load(m, c, g):
    """The tool's load on the sensor at rest: [m g; c x m g]."""
    return np.concatenate([m * g, np.cross(c, m * g)])


def random_motion(rng):
    a = rng.normal(scale=20.0, size=3)
    alpha = rng.normal(scale=100.0, size=3)
    omega = rng.normal(scale=5.0, size=3)
    return a, alpha, omega, random_gravity(rng)


def random_gravity(rng):
    u = rng.normal(size=3)
    return G * u / np.linalg.norm(u)


def paper_eq7(a, alpha, omega, g):
    """Eq. (7) exactly as typeset in shared/paper.txt."""
    ax, ay, az = a
    bx, by, bz = alpha
    wx, wy, wz = omega
    gx, gy, gz = g
    return np.array([
        [ax - gx, -wy**2 - wz**2, wx * wy - bz, wx * wz + by, 0, 0, 0, 0, 0, 0],
        [ay - gy, wx * wy + bz, -wx**2 - wz**2, wy * wz - bx, 0, 0, 0, 0, 0, 0],
        [az - gz, wx * wz - by, wy * wz + bx, -wy**2 - wx**2, 0, 0, 0, 0, 0, 0],
        [0, 0, az - gz, gy - ay, bx, by - wx * wz, bz + wx * wy, -wy * wz, wy**2 - wz**2, wy * wz],
        [0, gz - az, 0, ax - gx, wx * wz, bx + wy * wz, wz**2 - wx**2, by, bz - wx * wy, -wx * wz],
        [0, ay - gy, gx - ax, 0, -wx * wy, wx**2 - wy**2, bx - wy * wz, wx * wy, by + wx * wz, bz],
    ])


def make_tool(mass, com, inertia_com, mount_position=ZERO3, mount_rotation=np.eye(3), uncertainty=None):
    """A Tool built directly (tool frame quantities, mount in the sensor frame)."""
    if uncertainty is None:
        uncertainty = ParameterUncertainty(mass_kg=0.0, com_m=np.zeros(3), inertia_kgm2=np.zeros(6))
    return Tool(name="test", source="<test>", mass_kg=mass, com_m=com, inertia_com_kgm2=inertia_com,
                mount_position_m=mount_position, mount_rotation=mount_rotation,
                tcp_position_m=np.zeros(3), tcp_rotation=np.eye(3), grasp_position_m=np.zeros(3),
                uncertainty=uncertainty)


# --- regressor ------------------------------------------------------------------------


def test_regressor_equals_newton_euler():
    """V(a, alpha, omega, g) phi equals the Newton-Euler wrench, 1000 cases, |err| <= 1e-10 max(1, |wrench|)."""
    rng = np.random.default_rng(1)
    for _ in range(1000):
        m, c, I_c = random_body(rng)
        a, alpha, omega, g = random_motion(rng)
        expected = newton_euler(m, c, I_c, a, alpha, omega, g)
        got = regressor(a, alpha, omega, g) @ phi_of(m, c, I_c)
        scale = max(1.0, np.max(np.abs(expected)))
        assert np.max(np.abs(got - expected)) <= 1e-10 * scale


def test_regressor_equals_paper_eq7_as_typeset():
    """The regressor equals eq. (7) as printed (no typo in the transcription), rel. 1e-12."""
    rng = np.random.default_rng(2)
    for _ in range(200):
        args = random_motion(rng)
        expected = paper_eq7(*args)
        np.testing.assert_allclose(regressor(*args), expected, rtol=1e-12, atol=1e-12 * np.max(np.abs(expected)))


def test_regressor_into_equals_regressor():
    """regressor_into overwrites every entry of a garbage-filled buffer, returns it, and equals regressor."""
    rng = np.random.default_rng(3)
    out = np.empty((6, 10))
    for _ in range(100):
        args = random_motion(rng)
        out.fill(np.nan)
        assert regressor_into(out, *args) is out
        np.testing.assert_array_equal(out, regressor(*args))
    assert regressor_into(out, [1.0, 2.0, 3.0], (0.0, 0.0, 0.0), [0, 0, 0], (0, 0, -G)) is out


def test_regressor_into_rejects_a_wrong_buffer():
    """regressor_into refuses a buffer of the wrong shape or dtype."""
    with pytest.raises(CompensationError, match=r"\(6, 10\)"):
        regressor_into(np.empty((10, 6)), ZERO3, ZERO3, ZERO3, ZERO3)
    with pytest.raises(CompensationError):
        regressor_into(np.empty((6, 10), dtype=np.float32), ZERO3, ZERO3, ZERO3, ZERO3)


# --- inertial vector ------------------------------------------------------------------


@needs_tool
def test_inertial_vector_equals_point_mass_sums():
    """phi of a tool made of point masses equals sum m_i [1, p_i, |p_i|^2 E - p_i p_i^T] in the sensor frame, rel. 1e-12."""
    rng = np.random.default_rng(4)
    for _ in range(50):
        masses, points_tool = random_point_masses(rng)
        m, c, I_c = mass_com_inertia(masses, points_tool)
        R, p = random_rotation(rng), rng.uniform(-0.1, 0.1, size=3)
        phi = inertial_vector(make_tool(m, c, I_c, p, R))

        points = points_tool @ R.T + p
        I_o = sum(mi * (pi @ pi * np.eye(3) - np.outer(pi, pi)) for mi, pi in zip(masses, points))
        expected = np.concatenate([[masses.sum()], masses @ points, I_o[np.triu_indices(3)]])
        np.testing.assert_allclose(phi, expected, rtol=0, atol=1e-12 * np.max(np.abs(expected)))


@needs_tool
def test_tool_at_rest_reads_its_weight():
    """-V(0, 0, 0, g) phi equals [m g; c x m g] for a random tool in random orientations, 1e-12."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        m, c, I_c = random_body(rng)
        tool = make_tool(m, c, I_c, rng.uniform(-0.1, 0.1, size=3), random_rotation(rng))
        g = random_gravity(rng)
        load = -regressor(ZERO3, ZERO3, ZERO3, g) @ inertial_vector(tool)
        np.testing.assert_allclose(load, weight_load(tool.mass_kg, tool.com_sensor_m, g), rtol=0, atol=1e-12)


@needs_tool
@pytest.mark.parametrize("name", ["hollow_cylinder", "gripper"])
def test_shipped_tools_at_rest_read_their_weight(name):
    """For the shipped tool files, -V(0, 0, 0, g) phi equals [m g; c x m g] in random orientations, 1e-12."""
    from wtp.model.tool import load_tool

    tool = load_tool(name)
    rng = np.random.default_rng(20)
    for _ in range(20):
        g = random_gravity(rng)
        load = -regressor(ZERO3, ZERO3, ZERO3, g) @ inertial_vector(tool)
        np.testing.assert_allclose(load, weight_load(tool.mass_kg, tool.com_sensor_m, g), rtol=0, atol=1e-12)


def test_inertial_vector_from_parameters_matches_oracle():
    """inertial_vector_from_parameters equals the test's own parallel-axis phi, rel. 1e-14."""
    rng = np.random.default_rng(6)
    m, c, I_c = random_body(rng)
    expected = phi_of(m, c, I_c)
    np.testing.assert_allclose(inertial_vector_from_parameters(m, c, I_c), expected, rtol=1e-14, atol=1e-16)


@needs_tool
def test_parameter_uncertainty_with_com_at_origin_is_as_given():
    """With the COM at the sensor origin, delta-phi is [|dm|, m |dc|, |dI|] exactly."""
    dI = np.array([1e-4, 2e-5, 3e-5, 4e-4, 5e-5, 6e-4])
    u = ParameterUncertainty(mass_kg=0.05, com_m=np.array([1e-3, 2e-3, 3e-3]), inertia_kgm2=dI)
    tool = make_tool(2.0, np.zeros(3), np.diag([0.01, 0.012, 0.015]), uncertainty=u)
    np.testing.assert_allclose(parameter_uncertainty(tool),
                               np.concatenate([[0.05], 2.0 * np.array([1e-3, 2e-3, 3e-3]), dI]), rtol=1e-15)


@needs_tool
def test_parameter_uncertainty_bounds_perturbations_to_first_order():
    """Perturbations within the uncertainty box change phi by at most delta-phi (1 + 1e-4), and the
    corner that adds every term reaches it for mass, first moments and the diagonal inertia."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        m, c, I_c = random_body(rng)
        R, p = random_rotation(rng), rng.uniform(-0.1, 0.1, size=3)
        dm, dc, dI = 1e-6 * m, np.full(3, 1e-7), np.full(6, 1e-9) * np.trace(I_c)
        tool = make_tool(m, c, I_c, p, R, ParameterUncertainty(mass_kg=dm, com_m=dc, inertia_kgm2=dI))
        phi, dphi = inertial_vector(tool), parameter_uncertainty(tool)
        c_sensor = tool.com_sensor_m

        def perturbed(delta_m, delta_c_sensor, delta_I_sensor):
            I_sym = np.zeros((3, 3))
            I_sym[np.triu_indices(3)] = delta_I_sensor
            I_sym = I_sym + np.triu(I_sym, 1).T
            t = make_tool(m + delta_m, c + R.T @ delta_c_sensor, I_c + R.T @ I_sym @ R, p, R)
            return inertial_vector(t) - phi

        for _ in range(50):
            change = perturbed(rng.uniform(-dm, dm), rng.uniform(-dc, dc), rng.uniform(-dI, dI))
            assert np.all(np.abs(change) <= dphi * (1 + 1e-4))

        s = np.sign(c_sensor)
        corner = perturbed(dm, s * dc, np.array([dI[0], 0, 0, dI[3], 0, dI[5]]))
        reached = [0, 1, 2, 3, 4, 7, 9]
        np.testing.assert_allclose(np.abs(corner[reached]), dphi[reached], rtol=1e-4)


# --- tare -----------------------------------------------------------------------------


def test_tare_removes_a_constant_bias_in_another_orientation():
    """After zero() at rest in g0, apply() at rest in g1 gives the bias-free reading and F_c = 0 to 1e-12."""
    rng = np.random.default_rng(8)
    for _ in range(50):
        m, c, I_c = random_body(rng)
        phi = phi_of(m, c, I_c)
        bias = rng.normal(scale=5.0, size=6)
        g0, g1 = random_gravity(rng), random_gravity(rng)
        tare = Tare(phi)
        tare.zero(bias + weight_load(m, c, g0), g0)
        tared = tare.apply(bias + weight_load(m, c, g1))
        np.testing.assert_allclose(tared, weight_load(m, c, g1), rtol=0, atol=1e-12)
        F_nc = -regressor(ZERO3, ZERO3, ZERO3, g1) @ phi
        np.testing.assert_allclose(tared - F_nc, np.zeros(6), rtol=0, atol=1e-12)
        np.testing.assert_allclose(tare.f_g_init, weight_load(m, c, g0), rtol=0, atol=1e-12)


def test_tare_again_follows_drift():
    """Calling zero() again replaces the bias: a drifted bias is removed after re-taring, 1e-12."""
    rng = np.random.default_rng(9)
    m, c, I_c = random_body(rng)
    tare = Tare(phi_of(m, c, I_c))
    g0 = np.array([0.0, 0.0, -G])
    tare.zero(np.full(6, 1.0) + weight_load(m, c, g0), g0)
    drifted = np.full(6, 1.7)
    tare.zero(drifted + weight_load(m, c, g0), g0)
    g1 = random_gravity(rng)
    np.testing.assert_allclose(tare.apply(drifted + weight_load(m, c, g1)), weight_load(m, c, g1), atol=1e-12)


def test_plain_tare_subtracts_the_rest_reading_only():
    """Tare without phi: apply(reading) = reading - rest reading, F_g_init = 0."""
    tare = Tare()
    rest = np.arange(6.0)
    tare.zero(rest)
    np.testing.assert_array_equal(tare.apply(rest + 2.5), np.full(6, 2.5))
    np.testing.assert_array_equal(tare.f_g_init, np.zeros(6))


def test_tare_needs_zero_and_gravity():
    """apply() before zero() and zero() without g (phi known) raise CompensationError."""
    tare = Tare(np.ones(10))
    with pytest.raises(CompensationError, match="zero"):
        tare.apply(np.zeros(6))
    with pytest.raises(CompensationError, match="g_sensor_init"):
        tare.zero(np.zeros(6))


# --- threshold and deadband -----------------------------------------------------------


def test_threshold_is_abs_V_dphi_plus_f_min():
    """threshold and threshold_into equal |V dphi| + F_min; with dphi = 0 it is F_min."""
    rng = np.random.default_rng(10)
    V = regressor(*random_motion(rng))
    dphi, f_min = rng.uniform(0, 0.01, size=10), rng.uniform(0, 1, size=6)
    expected = np.abs(V @ dphi) + f_min
    np.testing.assert_allclose(threshold(V, dphi, f_min), expected, rtol=1e-15)
    out = np.empty(6)
    assert threshold_into(out, V, dphi, f_min) is out
    np.testing.assert_allclose(out, expected, rtol=1e-15)
    np.testing.assert_array_equal(threshold(V, np.zeros(10), f_min), f_min)


def test_deadband_is_zero_inside_the_threshold():
    """Every component with |F_c| <= F_th, edges included, becomes exactly 0."""
    rng = np.random.default_rng(11)
    F_th = rng.uniform(0.1, 2.0, size=6)
    for _ in range(100):
        np.testing.assert_array_equal(apply_deadband(rng.uniform(-1, 1, size=6) * F_th, F_th), np.zeros(6))
    np.testing.assert_array_equal(apply_deadband(F_th, F_th), np.zeros(6))
    np.testing.assert_array_equal(apply_deadband(-F_th, F_th), np.zeros(6))


def test_deadband_shrinks_by_exactly_the_threshold_outside():
    """Outside the threshold the output is F_c - sign(F_c) F_th, bit for bit."""
    rng = np.random.default_rng(12)
    F_th = rng.uniform(0.1, 2.0, size=6)
    for _ in range(100):
        F_c = rng.choice([-1.0, 1.0], size=6) * F_th * rng.uniform(1.001, 5.0, size=6)
        np.testing.assert_array_equal(apply_deadband(F_c, F_th), F_c - np.sign(F_c) * F_th)


def test_deadband_is_continuous_at_the_edge():
    """At F_th (1 + eps) the output is within 2 eps F_th of 0, with the sign of the input."""
    F_th = np.array([0.5, 1.0, 2.0, 0.01, 0.02, 0.05])
    for eps in (1e-9, 1e-12):
        for sign in (1.0, -1.0):
            out = apply_deadband(sign * F_th * (1 + eps), F_th)
            assert np.all(np.abs(out) <= 2 * eps * F_th)
            assert np.all(out * sign >= 0.0)


def test_deadband_is_odd():
    """apply_deadband(-F_c) == -apply_deadband(F_c) for random F_c."""
    rng = np.random.default_rng(13)
    F_th = rng.uniform(0.1, 2.0, size=6)
    for _ in range(100):
        F_c = rng.normal(scale=3.0, size=6)
        np.testing.assert_array_equal(apply_deadband(-F_c, F_th), -apply_deadband(F_c, F_th))


def test_deadband_into_may_overwrite_its_input_and_passes_nan():
    """apply_deadband_into with out = F_c equals apply_deadband, and NaN passes through."""
    F_th = np.full(6, 1.0)
    F_c = np.array([3.0, -3.0, 0.5, -0.5, np.nan, 1.0])
    expected = np.array([2.0, -2.0, 0.0, 0.0, np.nan, 0.0])
    assert apply_deadband_into(F_c, F_c, F_th) is F_c
    np.testing.assert_array_equal(F_c, expected)


# --- compensation modes ---------------------------------------------------------------


def make_scene(rng):
    """A random tool, bias, motion, operator wrench and rest orientation, and the raw reading."""
    m, c, I_c = random_body(rng)
    a, alpha, omega, g = random_motion(rng)
    scene = dict(m=m, c=c, I_c=I_c, phi=phi_of(m, c, I_c), a=a, alpha=alpha, omega=omega, g=g,
                 g0=random_gravity(rng), bias=rng.normal(scale=5.0, size=6),
                 F_op=rng.normal(scale=[10, 10, 10, 1, 1, 1]))
    scene["reading"] = scene["bias"] + scene["F_op"] - newton_euler(m, c, I_c, a, alpha, omega, g)
    scene["rest_reading"] = scene["bias"] + weight_load(m, c, scene["g0"])
    return scene


def compensate(scene, mode, delta_phi=np.zeros(10), f_min=np.zeros(6)):
    comp = Compensator(CompensatorParams(mode=mode, phi=scene["phi"], delta_phi=delta_phi, f_min=f_min,
                                         sensor_bias=scene["bias"]))
    comp.zero(scene["rest_reading"], scene["g0"])
    comp.update(scene["reading"], scene["a"], scene["alpha"], scene["omega"], scene["g"])
    return comp


def assert_error(mode, expected_error):
    """F_c - F_op equals expected_error(scene) for 200 random scenes, |err| <= 1e-10 max(1, |wrench|)."""
    rng = np.random.default_rng(14)
    for _ in range(200):
        s = make_scene(rng)
        comp = compensate(s, mode)
        np.testing.assert_array_equal(comp.F_c, comp.F_c_unthresholded)  # F_th = 0
        expected = expected_error(s)
        scale = max(1.0, np.max(np.abs(s["reading"])))
        assert np.max(np.abs(comp.F_c - s["F_op"] - expected)) <= 1e-10 * scale


def test_full_mode_recovers_the_operator_wrench():
    """Mode full: F_c equals the operator's wrench at the sensor origin (error 0)."""
    assert_error("full", lambda s: np.zeros(6))


def test_static_mode_errs_by_the_dynamic_part():
    """Mode static: F_c - F_op equals minus the dynamic wrench, -NE(a, alpha, omega, g = 0)."""
    assert_error("static", lambda s: -newton_euler(s["m"], s["c"], s["I_c"], s["a"], s["alpha"], s["omega"], ZERO3))


def test_tare_mode_errs_by_the_whole_load_minus_the_rest_load():
    """Mode tare: F_c - F_op equals -NE(a, alpha, omega, g) - [m g0; c x m g0] (weight in the tare pose)."""
    assert_error("tare", lambda s: -newton_euler(s["m"], s["c"], s["I_c"], s["a"], s["alpha"], s["omega"], s["g"])
                 - weight_load(s["m"], s["c"], s["g0"]))


def test_none_mode_errs_by_the_whole_tool_load():
    """Mode none (sensor bias known): F_c - F_op equals the tool's whole load, -NE(a, alpha, omega, g)."""
    assert_error("none", lambda s: -newton_euler(s["m"], s["c"], s["I_c"], s["a"], s["alpha"], s["omega"], s["g"]))


@pytest.mark.parametrize("mode", ["none", "tare", "static", "full"])
def test_each_mode_thresholds_with_its_own_regressor(mode):
    """F_th is |V dphi| + F_min with the mode's V (F_min alone in none/tare); F_nc is the mode's model;
    F_c is the deadband of F_c_unthresholded by F_th."""
    rng = np.random.default_rng(15)
    s = make_scene(rng)
    dphi, f_min = 0.05 * np.abs(s["phi"]), np.array([0.5, 0.5, 0.5, 0.02, 0.02, 0.02])
    comp = compensate(s, mode, dphi, f_min)
    V = {"full": regressor(s["a"], s["alpha"], s["omega"], s["g"]),
         "static": regressor(ZERO3, ZERO3, ZERO3, s["g"])}.get(mode)
    if V is None:
        np.testing.assert_array_equal(comp.F_th, f_min)
        np.testing.assert_array_equal(comp.F_nc, np.zeros(6))
    else:
        np.testing.assert_allclose(comp.F_th, np.abs(V @ dphi) + f_min, rtol=1e-12)
        np.testing.assert_allclose(comp.F_nc, -V @ s["phi"], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(comp.F_c, apply_deadband(comp.F_c_unthresholded, comp.F_th))


def test_update_returns_the_same_buffers_every_call():
    """update() returns the F_c buffer itself, and no buffer is replaced across calls."""
    rng = np.random.default_rng(16)
    s = make_scene(rng)
    comp = compensate(s, "full", 0.05 * np.abs(s["phi"]), np.full(6, 0.1))
    buffers = [comp.F_c, comp.F_nc, comp.F_c_unthresholded, comp.F_th, comp.V]
    for _ in range(100):
        a, alpha, omega, g = random_motion(rng)
        out = comp.update(rng.normal(size=6), a, alpha, omega, g)
        assert out is comp.F_c
        assert all(x is y for x, y in zip(buffers, [comp.F_c, comp.F_nc, comp.F_c_unthresholded, comp.F_th, comp.V]))
    np.testing.assert_array_equal(comp.V, regressor(a, alpha, omega, g))


def test_update_accepts_float_sequences():
    """update() with tuples/lists gives the same F_c as with arrays."""
    rng = np.random.default_rng(17)
    s = make_scene(rng)
    comp = compensate(s, "full", 0.01 * np.abs(s["phi"]), np.full(6, 0.1))
    from_arrays = comp.F_c.copy()
    comp.update(tuple(s["reading"]), list(s["a"]), tuple(s["alpha"]), list(s["omega"]), tuple(s["g"]))
    np.testing.assert_array_equal(comp.F_c, from_arrays)


@pytest.mark.parametrize("mode", ["tare", "static", "full"])
def test_update_before_zero_raises(mode):
    """Modes that tare refuse update() before zero(); mode none works without it."""
    comp = Compensator(CompensatorParams(mode=mode, phi=np.ones(10), delta_phi=np.zeros(10), f_min=np.zeros(6)))
    assert not comp.is_zeroed
    with pytest.raises(CompensationError, match="zero"):
        comp.update(np.zeros(6), ZERO3, ZERO3, ZERO3, ZERO3)
    none = Compensator(CompensatorParams(mode="none", phi=np.ones(10), delta_phi=np.zeros(10), f_min=np.zeros(6)))
    assert none.is_zeroed
    np.testing.assert_array_equal(none.update(np.arange(6.0), ZERO3, ZERO3, ZERO3, ZERO3), np.arange(6.0))


def test_mode_values_and_parameter_validation():
    """CompensationMode values are none/tare/static/full; bad modes, shapes and negative margins raise."""
    assert [m.value for m in CompensationMode] == ["none", "tare", "static", "full"]
    assert CompensationMode("full") is CompensationMode.FULL
    ok = dict(mode="full", phi=np.ones(10), delta_phi=np.zeros(10), f_min=np.zeros(6))
    with pytest.raises(CompensationError, match="valid modes: none, tare, static, full"):
        CompensatorParams(**{**ok, "mode": "dynamic"})
    with pytest.raises(CompensationError, match=r"phi must have shape \(10,\)"):
        CompensatorParams(**{**ok, "phi": np.ones(9)})
    with pytest.raises(CompensationError, match="f_min must be >= 0"):
        CompensatorParams(**{**ok, "f_min": -np.ones(6)})
    with pytest.raises(CompensationError, match="finite"):
        CompensatorParams(**{**ok, "delta_phi": np.full(10, np.nan)})


@needs_tool
def test_params_for_tool_use_the_tool_phi_and_uncertainty():
    """CompensatorParams.for_tool takes phi and delta-phi from inertial_vector and parameter_uncertainty."""
    rng = np.random.default_rng(18)
    m, c, I_c = random_body(rng)
    u = ParameterUncertainty(mass_kg=0.05, com_m=np.full(3, 1e-3), inertia_kgm2=np.full(6, 1e-5))
    tool = make_tool(m, c, I_c, rng.uniform(-0.1, 0.1, size=3), random_rotation(rng), u)
    params = CompensatorParams.for_tool(tool, "static", np.full(6, 0.2))
    assert params.mode is CompensationMode.STATIC
    np.testing.assert_array_equal(params.phi, inertial_vector(tool))
    np.testing.assert_array_equal(params.delta_phi, parameter_uncertainty(tool))


def test_update_passes_a_nan_reading_through():
    """A NaN in the reading gives NaN in that component of F_c (a fault check downstream sees it)."""
    rng = np.random.default_rng(19)
    s = make_scene(rng)
    comp = compensate(s, "full", 0.01 * np.abs(s["phi"]), np.full(6, 0.1))
    reading = s["reading"].copy()
    reading[2] = np.nan
    F_c = comp.update(reading, s["a"], s["alpha"], s["omega"], s["g"])
    assert np.isnan(F_c[2]) and np.all(np.isfinite(np.delete(F_c, 2)))
