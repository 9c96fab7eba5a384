"""`wtp calibrate` on tools nobody tuned it for (probe 9's random tools, copied here as text).

- a 0.1 kg tool whose TCP is 0.35 m along the sensor axis hangs 9 mm above the table at home: no
  excitation about home keeps it 0.08 m above the table, and calibrate refused it, naming settings that
  are no option of the command; it is excited about a lifted pose now;
- `--method tls` on a 0.1 kg tool wrote a mass 6-7 g off beside the LS bound of about 1 g; the bound
  written with TLS covers |TLS - LS| now.
"""

import numpy as np
from typer.testing import CliRunner

from wtp.calibration.excitation import ExcitationParams, design_excitation, excitation_reference
from wtp.calibration.session import calibrate
from wtp.cli.app import app
from wtp.control.estimation import SensorFrameKinematics
from wtp.model.robot import Kinematics
from wtp.model.tool import load_tool

runner = CliRunner()

RT01 = """format = 1
name = "rt01"
description = "probe9 random tool 1"
mass_kg = 0.1
com_m = [-0.0412484, -0.0490308, 0.0986771]

[inertia]
about_com_kgm2 = [[0.000308354, 0.000211381, 4.63593e-05], [0.000211381, 0.000515619, -0.000111536], [4.63593e-05, -0.000111536, 0.000583762]]

[mount]
position_m = [-0.00417097, 0.0201113, 0.0237269]
rpy_deg = [0, 0, -3.98732]

[tcp]
position_m = [-0.0206242, -0.0245154, 0.34895]
rpy_deg = [41.3261, 26.4595, -0.424703]

[grasp]
position_m = [-0.0631745, -0.0550747, 0.0851939]
"""

RT05 = """# probe 9 random tool 5: box [0.198335, 0.115944, 0.0352822] m, principal [0.000123735, 0.000341869, 0.00044463]
format = 1
name = "rt05"
description = "probe9 random tool 5"
mass_kg = 0.101091
com_m = [-0.0243001, -0.0178475, 0.0347161]

[inertia]
about_com_kgm2 = [[0.000168149, 2.9968e-05, -0.000103684], [2.9968e-05, 0.000371965, -3.8493e-05], [-0.000103684, -3.8493e-05, 0.000370119]]

[mount]
position_m = [-0.006382, -0.00848825, 0.0370812]
rpy_deg = [-98.1796, -76.3784, -32.3868]

[tcp]
position_m = [-0.0121501, -0.00892373, 0.195971]
rpy_deg = [0, 0, 0]

[grasp]
position_m = [-0.039531, -0.0287817, 0.0471391]
"""


def _tcp_heights(kinematics, tool, q: np.ndarray) -> np.ndarray:
    frame, zero = SensorFrameKinematics(kinematics), np.zeros(7)
    tcp = np.asarray(tool.tcp_sensor_position_m)
    heights = []
    for qk in q:
        frame.compute(qk, zero, zero)
        heights.append(frame.p_world_sensor[2] + frame.R_world_sensor[2] @ tcp)
    return np.array(heights)


def test_a_long_tool_whose_tcp_hangs_low_at_home_is_excited_about_a_lifted_pose(tmp_path):
    """The excitation keeps the TCP 0.08 m above the table (it was refused), and the whole run no lower than home."""
    path = tmp_path / "rt01.toml"
    path.write_text(RT01)
    tool = load_tool(str(path))
    kinematics = Kinematics(tool)
    home_height = kinematics.frame_pose(kinematics.home, "tcp")[1][2]
    assert home_height < 0.01  # 9 mm above the table at home
    params = ExcitationParams()
    excitation = design_excitation(kinematics, tool, params)
    assert excitation.home_tcp_height_m is not None and excitation.condition_number < 5
    q_e = excitation.samples(0.002)[0]
    assert _tcp_heights(kinematics, tool, q_e[::10]).min() >= params.min_tcp_height_m - 1e-6
    q_ref, _, _ = excitation_reference(excitation, kinematics, params, 0.002)
    # the moves from home and back (by way of the lifted centre) never take the TCP below home's height
    assert _tcp_heights(kinematics, tool, q_ref[::5]).min() >= home_height - 1e-6


def test_cli_calibrates_the_long_tool_within_its_written_uncertainty(tmp_path):
    """`wtp calibrate rt01.toml` writes a file (exit 0), its mass within its written bound of the true 0.1 kg."""
    path = tmp_path / "rt01.toml"
    path.write_text(RT01)
    out = tmp_path / "id.toml"
    result = runner.invoke(app, ["calibrate", str(path), "--out", str(out)])
    assert result.exit_code == 0, (result.stdout, result.stderr)
    assert "TCP lifted (at home it is 0.009 m above the table)" in result.stdout
    identified = load_tool(str(out))
    assert abs(identified.mass_kg - 0.1) <= identified.uncertainty.mass_kg
    assert np.all(np.abs(identified.com_sensor_m - tool_com(path)) <= identified.uncertainty.com_m)


def tool_com(path) -> np.ndarray:
    return np.asarray(load_tool(str(path)).com_sensor_m)


def test_tls_is_written_with_a_bound_that_covers_its_distance_from_ls(tmp_path):
    """On a 0.1 kg tool TLS sits 6-7 LS sigmas off the truth: the written bound (3 sigma_LS + |TLS - LS|)
    covers the truth for the mass, the COM and every inertia entry about the sensor origin."""
    from wtp.control.compensation import inertial_vector

    path = tmp_path / "rt05.toml"
    path.write_text(RT05)
    result = calibrate(str(path), method="tls", seed=2**63 - 1)
    tls, ls, u = result.estimates["tls"], result.estimates["ls"], result.uncertainty
    true_phi = inertial_vector(result.true_tool)
    assert abs(tls.phi[0] - true_phi[0]) > 0.004  # TLS is off by far more than the LS 3 sigma (about 1 g)
    assert abs(tls.phi[0] - true_phi[0]) <= u.mass_kg
    assert np.all(np.abs(tls.phi[1:4] / tls.phi[0] - true_phi[1:4] / true_phi[0]) <= u.com_m)
    assert np.all(np.abs(tls.phi[4:10] - true_phi[4:10]) <= u.inertia_kgm2)
    assert abs(ls.phi[0] - true_phi[0]) <= u.mass_kg - abs(tls.phi[0] - ls.phi[0]) + 1e-12  # LS's own 3 sigma holds


def test_an_excitation_no_pose_can_clear_says_what_the_user_can_do(tmp_path):
    """Where no excitation clears the table even lifted (here: a clearance of 1.25 m asked), the message gives the
    TCP's height at home and `--static`, not settings the command has no option for."""
    import pytest

    from wtp.errors import CalibrationError

    path = tmp_path / "rt01.toml"
    path.write_text(RT01)
    tool = load_tool(str(path))
    with pytest.raises(CalibrationError) as refused:
        design_excitation(Kinematics(tool), tool, ExcitationParams(min_tcp_height_m=1.25, random_candidates=5))
    message = str(refused.value)
    assert "at home it is 0.009 m above it" in message and "wtp calibrate --static" in message
    assert "min_tcp_height_m" not in message and "max_amplitude_rad" not in message
