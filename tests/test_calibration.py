"""Identification of the tool and the sensor offset (wtp.calibration, `wtp calibrate`), against the simulator's truth.

The simulated TRUE tool differs from the tool file (mass and inertia x 1.08, centre of mass
moved by a few mm), so that an estimate which merely returned the file would fail. Default
sensor (IIT noise 0.25 N / 0.005 N m, offset, drift, quantisation) and encoders (1e-6 rad).
One identification run per tool, shared by the tests through module-scoped fixtures.

Acceptance bounds: mass within 1 %, centre of mass within 2 mm, every entry of the inertia
about the COM (sensor axes) within 10 % of the true inertia's largest principal moment;
compensation with the identified file within 20 % of the true file's contact-wrench error.
"""

import dataclasses

import numpy as np
import pytest
from typer.testing import CliRunner

from wtp.cell.motions import JointSinusoids, record_motion, rms_norm
from wtp.control.offline import replay_compensation
from wtp.calibration.consistency import consistency_problems, project_consistent
from wtp.calibration.excitation import ExcitationParams, design_excitation, excitation_reference
from wtp.calibration.session import calibrate
from wtp.calibration.toolfile import write_tool_file
from wtp.cli.app import app
from wtp.control.compensation import inertial_vector, inertial_vector_from_parameters
from wtp.errors import CalibrationError, ConfigError
from wtp.model.robot import Kinematics
from wtp.cell.sensor import FTSensorParams
from wtp.cell.sim import Cell, SimParams
from wtp.model.tool import load_tool, with_mass_scaled

TOOLS = ("hollow_cylinder", "gripper")
COM_SHIFT_M = np.array([0.003, -0.002, 0.004])
SEED = 5


def true_tool_for(file_tool):
    """The simulated true tool: mass and inertia x 1.08, COM moved by COM_SHIFT_M (tool frame)."""
    return dataclasses.replace(with_mass_scaled(file_tool, 1.08), com_m=np.asarray(file_tool.com_m) + COM_SHIFT_M)


def errors(estimate, true_tool):
    """(relative mass error, max |COM error| [m], max |inertia error| / largest principal moment)."""
    I_true = np.asarray(true_tool.inertia_com_sensor_kgm2)
    return (estimate.mass_kg / true_tool.mass_kg - 1.0,
            float(np.abs(estimate.com_sensor_m - true_tool.com_sensor_m).max()),
            float(np.abs(estimate.inertia_com_sensor_kgm2 - I_true).max() / np.linalg.eigvalsh(I_true).max()))


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    """name -> (CalibrationResult, path of the written tool file, true tool): one dynamic run per tool."""
    out = {}
    folder = tmp_path_factory.mktemp("calibration")
    for name in TOOLS:
        file_tool = load_tool(name)
        true_tool = true_tool_for(file_tool)
        result = calibrate(name, seed=SEED, true_tool=true_tool)
        path = write_tool_file(result, folder / f"{name}_identified.toml")
        out[name] = (result, path, true_tool)
    return out


@pytest.mark.parametrize("name", TOOLS)
def test_dynamic_identification_meets_the_accuracy_bounds(name, identified):
    """LS and TLS: mass within 1 %, COM within 2 mm, inertia about the COM within 10 % of the largest true principal moment."""
    result, _, true_tool = identified[name]
    print(f"\n{name}: condition number {result.conditioning.condition_number:.2f}, "
          f"wall {result.wall_s['total']:.1f} s")
    file_mass, file_com, file_inertia = errors(
        type("FileAsEstimate", (), {"mass_kg": result.file_tool.mass_kg,
                                    "com_sensor_m": np.asarray(result.file_tool.com_sensor_m),
                                    "inertia_com_sensor_kgm2": np.asarray(result.file_tool.inertia_com_sensor_kgm2)})(),
        true_tool)
    print(f"  file: mass {file_mass:+.2%}, COM {file_com * 1e3:.2f} mm, inertia {file_inertia:.1%}")
    assert abs(file_mass) > 0.05 and file_com > 0.003  # the file is wrong: the test can tell
    for method, estimate in result.estimates.items():
        mass, com, inertia = errors(estimate, true_tool)
        print(f"  {method}: mass {mass:+.3%}, COM {com * 1e3:.3f} mm, inertia {inertia:.2%} of the largest "
              f"principal moment")
        assert abs(mass) < 0.01
        assert com < 0.002
        assert inertia < 0.10


@pytest.mark.parametrize("seed", range(4))
def test_random_tools_are_identified_within_their_written_uncertainty(seed, tmp_path):
    """Random tools of 0.2-7 kg (mount turned, COM up to 0.1 m off): mass, COM and the inertia about the sensor
    origin within the 3-sigma uncertainty the identified file carries. With the teach's motion filter (no lag)
    the inertia came out 1-5 % low, beyond it (probe 5: 21 of 35 runs)."""
    from randomized import random_tool_toml

    rng = np.random.default_rng(700 + seed)
    path = tmp_path / "random.toml"
    path.write_text(random_tool_toml(rng))
    result = calibrate(str(path), seed=seed)
    tool, true_tool = load_tool(write_tool_file(result, tmp_path / "identified.toml")), result.true_tool
    u = tool.uncertainty
    assert abs(tool.mass_kg - true_tool.mass_kg) < u.mass_kg
    assert np.all(np.abs(tool.com_sensor_m - true_tool.com_sensor_m) < u.com_m)
    error = np.abs(inertial_vector(tool)[4:] - inertial_vector(true_tool)[4:])
    assert np.all(error < u.inertia_kgm2), (true_tool.mass_kg, error / np.asarray(u.inertia_kgm2))


@pytest.mark.parametrize("name", TOOLS)
def test_offset_and_drift_are_estimated_within_their_uncertainty(name, identified):
    """The sensor's offset at mid-run and its drift rate are within 4 sigma of the simulated ones (LS covariance)."""
    result, _, _ = identified[name]
    estimate = result.estimates["ls"]
    sigma = np.sqrt(np.diag(result.covariance))
    offset_error = estimate.offset - result.true_bias
    drift_error = estimate.drift - result.true_drift
    print(f"\n{name}: offset error {np.round(offset_error, 5)} (sigma {np.round(sigma[10:16], 5)})\n"
          f"  drift error {drift_error} (sigma {sigma[16:22]})")
    assert np.all(np.abs(offset_error) < 4 * sigma[10:16])
    assert np.all(np.abs(drift_error) < 4 * sigma[16:22])
    assert np.abs(offset_error[:3]).max() < 0.02 and np.abs(offset_error[3:]).max() < 5e-4


@pytest.mark.parametrize("name", TOOLS)
def test_the_excitation_is_well_conditioned_and_within_the_limits(name, identified):
    """The designed excitation: full rank, condition number < 10, samples within the position margin and
    the velocity and acceleration fractions, at rest at both ends (the design time is printed, not timed)."""
    result, _, _ = identified[name]
    cond = result.conditioning
    assert cond.full_rank and cond.rank == 22
    assert cond.condition_number < 10.0
    print(f"\n{name}: excitation designed in {result.wall_s['design']:.1f} s")
    ex = result.excitation
    params = ExcitationParams()
    kinematics = Kinematics(result.file_tool)
    limits = kinematics.limits
    q, qd, qdd = ex.samples(0.002)
    assert np.all(q >= limits.position_lower + params.position_margin_rad - 1e-9)
    assert np.all(q <= limits.position_upper - params.position_margin_rad + 1e-9)
    assert np.all(np.abs(qd) <= params.limit_fraction * limits.velocity + 1e-9)
    assert np.all(np.abs(qdd) <= params.limit_fraction * limits.acceleration + 1e-9)
    for k in (0, -1):
        assert np.allclose(qd[k], 0.0, atol=1e-9) and np.allclose(qdd[k], 0.0, atol=1e-9)
    # the soft start from home, the excitation and the way back hold the limits (checked inside)
    q_ref, _, rest = excitation_reference(ex, kinematics, params, 0.002)
    assert np.allclose(q_ref[0], kinematics.home) and np.allclose(q_ref[-1], kinematics.home)


@pytest.mark.parametrize("name", TOOLS)
def test_the_written_file_loads_physically_consistent_with_the_estimate(name, identified):
    """The written tool file loads (SPD, triangle inequality), holds the estimate in the tool frame, keeps mount, TCP and
    grasp, and its 3-sigma uncertainty bounds the actual mass and COM errors; no .part file is left."""
    result, path, true_tool = identified[name]
    tool = load_tool(path)
    estimate = result.estimate
    assert tool.mass_kg == pytest.approx(estimate.mass_kg, rel=1e-12)
    np.testing.assert_allclose(tool.com_sensor_m, estimate.com_sensor_m, atol=1e-12)
    np.testing.assert_allclose(tool.inertia_com_sensor_kgm2, estimate.inertia_com_sensor_kgm2, atol=1e-12)
    np.testing.assert_allclose(inertial_vector(tool), estimate.phi, rtol=1e-9, atol=1e-12)
    file_tool = result.file_tool
    for attribute in ("mount_position_m", "mount_rotation", "tcp_position_m", "tcp_rotation", "grasp_position_m"):
        np.testing.assert_allclose(getattr(tool, attribute), getattr(file_tool, attribute), atol=1e-12)
    assert consistency_problems(estimate.phi) == []
    u = tool.uncertainty
    print(f"\n{name}: 3 sigma mass {u.mass_kg:.2g} kg, COM {np.asarray(u.com_m) * 1e3} mm, inertia {u.inertia_kgm2}")
    assert 0 < u.mass_kg < 0.01 * tool.mass_kg
    assert np.all(np.asarray(u.com_m) > 0) and np.all(np.asarray(u.inertia_kgm2) > 0)
    assert abs(tool.mass_kg - true_tool.mass_kg) < u.mass_kg
    assert np.all(np.abs(tool.com_sensor_m - true_tool.com_sensor_m) < u.com_m)
    # the inertia about the sensor origin too (what [uncertainty] bounds): it came out 1-5 % low, beyond the bound
    assert np.all(np.abs(inertial_vector(tool)[4:] - inertial_vector(true_tool)[4:]) < u.inertia_kgm2)
    assert not path.with_name(path.name + ".part").exists()
    assert "identified by wtp calibrate" in tool.description


@pytest.mark.parametrize("name", TOOLS)
def test_compensation_with_the_identified_file_is_within_20_percent_of_the_true_file(name, identified):
    """Full compensation (Kalman) of one recorded brisk motion with the identified file: RMS contact-wrench error
    within 20 % of that with the true tool's parameters (force and torque); the tool file alone is far worse."""
    result, path, true_tool = identified[name]
    cell = Cell(true_tool, SimParams(seed=21))
    run = record_motion(cell, JointSinusoids(cell.home, cell.limits), duration_s=2.0)
    kinematics = Kinematics(result.file_tool)
    figures = {}
    for label, tool in (("true", true_tool), ("identified", load_tool(path)), ("file", result.file_tool)):
        e = replay_compensation(run, tool, "full", "kalman", kinematics=kinematics)
        figures[label] = (rms_norm(e[:, :3]), rms_norm(e[:, 3:]))
    print(f"\n{name}, brisk sinusoids, full + Kalman, RMS contact-wrench error (force N, torque N m): "
          + ", ".join(f"{k} {f:.3f} / {t:.4f}" for k, (f, t) in figures.items()))
    for i in (0, 1):
        assert figures["identified"][i] <= 1.2 * figures["true"][i]
        assert figures["file"][i] > 1.2 * figures["true"][i]


def test_static_calibration_identifies_mass_com_and_offset_and_keeps_the_file_inertia(tmp_path):
    """--static: mass within 1 %, COM within 2 mm from 8 well-spread poses; the inertia about the COM is the file's, and
    the written file says so."""
    file_tool = load_tool("gripper")
    true_tool = true_tool_for(file_tool)
    result = calibrate("gripper", static=True, seed=SEED, true_tool=true_tool)
    assert len(result.poses) >= 6 and result.conditioning.full_rank
    estimate = result.estimate
    mass, com, _ = errors(estimate, true_tool)
    print(f"\nstatic gripper: mass {mass:+.3%}, COM {com * 1e3:.3f} mm, condition number "
          f"{result.conditioning.condition_number:.2f}, offset error "
          f"{np.round(estimate.offset - result.true_bias, 4)}, wall {result.wall_s['total']:.1f} s")
    assert abs(mass) < 0.01 and com < 0.002
    assert np.abs(estimate.offset - result.true_bias)[:3].max() < 0.05
    path = write_tool_file(result, tmp_path / "static.toml")
    tool = load_tool(path)
    np.testing.assert_allclose(tool.inertia_com_kgm2, file_tool.inertia_com_kgm2, atol=1e-15)
    assert np.all(tool.uncertainty.inertia_kgm2 >= file_tool.uncertainty.inertia_kgm2)  # widened by the mass error
    assert "inertia kept from" in path.read_text()


@pytest.mark.parametrize("scale", [0.7, 1.4])
def test_static_calibration_widens_the_kept_inertia_bound_by_the_mass_error_it_finds(scale):
    """--static on a tool whose true mass (and inertia) is `scale` times its file's: the inertia kept from the file is
    off by (scale - 1) of it, and the written bound covers that (before: the file's bound alone, 2.8-3.7x short)."""
    from wtp.control.compensation import inertial_vector

    result = calibrate("gripper", static=True, seed=SEED, true_mass_scale=scale)
    error = np.abs(result.estimate.phi[4:10] - inertial_vector(result.true_tool)[4:10])
    bound = np.asarray(result.uncertainty.inertia_kgm2)
    assert np.all(error <= bound), (error / bound).max()
    assert np.all(bound > np.asarray(result.file_tool.uncertainty.inertia_kgm2))


def _pure_joint1_rotation(home, seconds=4.0, dt=0.002):
    t = np.arange(int(seconds / dt)) * dt
    w, amplitude = 2 * np.pi * 0.3, 0.8
    q = np.tile(home, (len(t), 1))
    qd = np.zeros_like(q)
    q[:, 0] += amplitude * (1 - np.cos(w * t))
    qd[:, 0] = amplitude * w * np.sin(w * t)
    return q, qd


def test_a_pure_joint1_rotation_is_rejected_naming_the_unidentifiable_parameters():
    """A rotation about joint 1 only keeps gravity fixed in the sensor frame and the rotation axis fixed: the rank check
    rejects it and names inertia products and the m c / offset combinations it cannot separate."""
    home = Kinematics(load_tool("gripper")).home
    with pytest.raises(CalibrationError) as caught:
        calibrate("gripper", joint_motion=_pure_joint1_rotation(home))
    message = str(caught.value)
    print(f"\n{message}")
    assert "numerical rank" in message and "not identifiable" in message
    assert "Ixy" in message and "offset" in message
    assert "\n" not in message


def test_no_motion_is_rejected():
    """Holding still identifies no inertia and cannot tell the weight from the offset."""
    home = Kinematics(load_tool("hollow_cylinder")).home
    with pytest.raises(CalibrationError, match=r"not identifiable: m, m\*cx, m\*cy, m\*cz, Ixx"):
        calibrate("hollow_cylinder", joint_motion=(np.tile(home, (1000, 1)), np.zeros((1000, 7))))


def test_an_inconsistent_estimate_is_projected_onto_physical_parameters():
    """The projection of a non-physical phi (one negative principal moment) is consistent; a consistent phi stays put."""
    tool = load_tool("gripper")
    phi = inertial_vector(tool)
    R = np.eye(22)
    x_good = np.concatenate([phi, np.arange(12.0)])
    np.testing.assert_allclose(project_consistent(x_good, R, 1.0)[:10], phi, rtol=1e-5, atol=1e-9)
    bad_inertia = np.diag([0.004, 0.004, -0.001])
    x_bad = np.concatenate([inertial_vector_from_parameters(2.0, [0.03, 0.0, 0.09], bad_inertia), np.zeros(12)])
    assert consistency_problems(x_bad[:10])
    projected = project_consistent(x_bad, R, 1.0)
    assert consistency_problems(projected[:10]) == []
    assert projected[0] == pytest.approx(2.0, rel=1e-3)


def test_a_noisy_short_run_is_projected_and_still_written_loadable(tmp_path):
    """With 40 x the sensor noise and a 3 s excitation the raw LS inertia of the cylinder is not physical: it is projected,
    said so, and the written file loads."""
    noisy = SimParams(seed=3, sensor=FTSensorParams(noise_std=[10.0] * 3 + [0.2] * 3))
    result = calibrate("hollow_cylinder", sim_params=noisy, duration_s=3.0)
    assert result.estimates["ls"].projected
    assert consistency_problems(result.estimate.phi) == []
    load_tool(write_tool_file(result, tmp_path / "noisy.toml"))


def test_cli_calibrate_writes_a_tool_file_and_reports_the_conditioning(tmp_path):
    """`wtp calibrate TOOL --out F --duration 4` prints the condition number, rank and estimates, and writes F."""
    out = tmp_path / "cyl.toml"
    result = CliRunner().invoke(app, ["calibrate", "hollow_cylinder", "--out", str(out), "--duration", "4",
                                      "--seed", "2", "--true-mass-scale", "1.1"])
    print(result.output)
    assert result.exit_code == 0, result.output
    for text in ("condition number", "rank 22/22", "smallest singular values", "simulated true", "wall time", "wrote"):
        assert text in result.output
    tool = load_tool(out)
    assert tool.mass_kg == pytest.approx(1.1 * 1.075, rel=0.01)


@pytest.mark.parametrize("args, expected", [
    (["--method", "svd"], "method must be one of ls, tls"),
    (["--duration", "0.5"], "--duration must be between"),
    (["--true-mass-scale", "-1"], "--true-mass-scale must be a positive number"),
])
def test_cli_calibrate_rejects_bad_options_in_one_line(args, expected, tmp_path):
    result = CliRunner().invoke(app, ["calibrate", "gripper", "--out", str(tmp_path / "x.toml"), *args])
    assert result.exit_code == 2
    assert expected in result.output and result.output.count("\n") == 1
    assert not (tmp_path / "x.toml").exists()


def test_cli_calibrate_bad_tool_file_names_the_file_and_key(tmp_path):
    """A bad input file gives a one-line ConfigError naming the file and the key, before any simulation."""
    bad = tmp_path / "bad.toml"
    bad.write_text(open(load_tool("gripper").source).read().replace("mass_kg = 2.0", "mass_kg = -2.0"))
    result = CliRunner().invoke(app, ["calibrate", str(bad), "--out", str(tmp_path / "x.toml")])
    assert result.exit_code == 2
    assert str(bad) in result.output and "mass_kg" in result.output and result.output.count("\n") == 1
    with pytest.raises(ConfigError):
        calibrate(bad)


def test_cli_calibrate_makes_a_missing_out_folder_as_export_and_urdf_do(tmp_path):
    """It was refused ("the folder ... does not exist") where every other --out FILE makes its folder."""
    out = tmp_path / "identified" / "tools" / "x.toml"
    result = CliRunner().invoke(app, ["calibrate", "gripper", "--static", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert load_tool(out).mass_kg == pytest.approx(2.0, rel=0.05)
    (tmp_path / "a_file").write_text("")
    result = CliRunner().invoke(app, ["calibrate", "gripper", "--static", "--out", str(tmp_path / "a_file" / "x.toml")])
    assert result.exit_code == 2 and result.output.count("\n") == 1 and "cannot create the folder" in result.output


def test_design_is_deterministic():
    """The same seed designs the same excitation (fixed seed: every run drives the same motion)."""
    tool = load_tool("hollow_cylinder")
    kinematics = Kinematics(tool)
    params = ExcitationParams(random_candidates=5, refinements=5)
    first, second = (design_excitation(kinematics, tool, params) for _ in range(2))
    np.testing.assert_array_equal(first.a, second.a)
    np.testing.assert_array_equal(first.b, second.b)


class ProtocolOnly:
    """A plant with nothing but the `wtp.cell.plant.Plant` protocol (a real arm's driver offers no more)."""

    def __init__(self, cell):
        self._cell = cell
        self.control_dt = cell.control_dt

    def reset(self, q=None):
        self._cell.reset(q)

    def read(self):
        return self._cell.read()

    def write(self, reference):
        self._cell.write(reference)

    def advance(self):
        self._cell.advance()

    def brake(self):
        self._cell.brake()


def test_calibration_and_servo_identification_drive_the_arm_through_the_plant_protocol_only():
    from wtp.calibration.servo import identify_cell_servo
    from wtp.calibration.session import _run_static, record_run
    from wtp.calibration.excitation import StaticParams, static_poses
    from wtp.cell.plant import Plant
    from wtp.control.estimation import KalmanMotionEstimator

    tool = load_tool("gripper")
    kinematics, params = Kinematics(tool), SimParams(seed=SEED)
    ep = ExcitationParams(duration_s=2.0)
    q_ref, qd_ref, rest = excitation_reference(design_excitation(kinematics, tool, ep, params.control_dt,
                                                                 np.asarray(params.sensor.noise_std)),
                                               kinematics, ep, params.control_dt)
    runs = []
    for wrap in (False, True):
        cell = Cell(tool, params)
        plant = ProtocolOnly(cell) if wrap else cell
        assert isinstance(plant, Plant)
        estimator = KalmanMotionEstimator(kinematics, params.control_dt, params.encoder)
        record = record_run(plant, estimator, q_ref, qd_ref, rest, oracle=None if wrap else cell)
        sp = StaticParams()
        static = _run_static(plant, KalmanMotionEstimator(kinematics, params.control_dt, params.encoder),
                             static_poses(kinematics, tool, sp)[:2], sp, kinematics)
        servo = identify_cell_servo(plant, kinematics.home, duration_s=0.5, seed=1)
        runs.append((record, static, servo))
    (cell_record, cell_static, cell_servo), (plant_record, plant_static, plant_servo) = runs
    for name in ("reading", "a_S", "alpha_S", "omega_S", "g_S", "q_measured", "time_s", "usable"):
        np.testing.assert_array_equal(getattr(plant_record, name), getattr(cell_record, name))
    assert np.all(np.isfinite(cell_record.true_wrench_S)) and np.all(np.isnan(plant_record.true_wrench_S))
    for a, b in zip(cell_static, plant_static):
        np.testing.assert_array_equal(a, b)
    assert cell_servo == plant_servo
