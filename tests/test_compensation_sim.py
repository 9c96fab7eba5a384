"""Tool compensation in the simulated cell, against the simulator's truth (paper eq. 3-12).

Oracle: wtp.cell.sim's truth (the noiseless reading, the sensor frame's true motion, the operator's
wrench at the sensor). Motions: wtp.cell.motions.JointSinusoids (all seven joints, 3.1-7.1 rad/s,
peaks of 2 rad/s and 10 rad/s^2 within the joints' limits, faded in over 0.5 s), commanded
each tick with cell.set_reference(q(t + dt), qd(t + dt)).

Noise floor of the contact-wrench error: the sensor's white noise alone, sqrt(3) * 0.25 N =
0.433 N (force, Euclidean) and sqrt(3) * 0.005 N m = 0.0087 N m (torque).
"""

import numpy as np
import pytest
from conftest import ideal_params

from wtp.cell.motions import JointSinusoids, record_motion, rms_norm
from wtp.control.offline import replay_compensation
from wtp.control.compensation import CompensationMode, Compensator
from wtp.control.estimation import KalmanMotionEstimator
from wtp.model.robot import Kinematics
from wtp.cell.sensor import FTSensorParams
from wtp.cell.sim import Cell, SimParams

NOISE = np.array(FTSensorParams().noise_std)
FORCE_FLOOR = float(np.linalg.norm(NOISE[:3]))  # 0.433 N
TORQUE_FLOOR = float(np.linalg.norm(NOISE[3:]))  # 0.0087 N m
MODES = [m.value for m in CompensationMode]
SOURCES = ("kalman", "reference")


@pytest.fixture(scope="module")
def kinematics_of():
    cache = {}

    def get(tool):
        if tool.name not in cache:
            cache[tool.name] = Kinematics(tool)
        return cache[tool.name]

    return get


def test_non_contact_load_is_the_noiseless_reading_during_brisk_motion(any_tool):
    """With no operator, F_nc = -V(true a, alpha, omega, g) phi equals the noiseless reading at every tick (1e-3 N, 1e-4 N m)."""
    cell = Cell(any_tool, ideal_params())
    motion = JointSinusoids(cell.home, cell.limits)
    run = record_motion(cell, motion, duration_s=1.5)
    peak_qd = np.abs(np.diff(run.q_ref, axis=0)).max(axis=0) / run.dt
    assert peak_qd.max() > 1.9 and np.abs(run.qdd_ref).max() > 9.5  # the motion is as brisk as it claims
    assert np.abs(run.a_S).max() > 15.0 and np.abs(run.alpha_S).max() > 15.0

    comp = Compensator.for_tool(any_tool, CompensationMode.FULL, f_min=np.zeros(6))
    comp.zero(run.reading[0], run.g_S[0])
    worst = np.zeros(6)
    for k in range(len(run.reading)):
        comp.update(run.reading[k], run.a_S[k], run.alpha_S[k], run.omega_S[k], run.g_S[k])
        np.maximum(worst, np.abs(comp.F_nc - run.wrench_S[k]), out=worst)
    assert worst[:3].max() < 1e-3, worst
    assert worst[3:].max() < 1e-4, worst


def _error_table(tool, kinematics, run):
    """RMS force [N] and torque [N m] error of F_c before the threshold, by (mode, source)."""
    table = {}
    for mode in MODES:
        for source in SOURCES:
            errors = replay_compensation(run, tool, mode, source, kinematics=kinematics)
            table[mode, source] = (rms_norm(errors[:, :3]), rms_norm(errors[:, 3:]))
    return table


def _print_table(title, table):
    print(f"\n{title}: RMS error of F_c (before the threshold) vs truth.operator_S; "
          f"noise floor {FORCE_FLOOR:.3f} N / {TORQUE_FLOOR:.4f} N m")
    print(f"  {'mode':8s}" + "".join(f"{s + ' force':>17s}{s + ' torque':>18s}" for s in SOURCES))
    for mode in MODES:
        print(f"  {mode:8s}" + "".join(f"{table[mode, s][0]:15.3f} N{table[mode, s][1]:14.4f} N m"
                                        for s in SOURCES))


@pytest.mark.parametrize("tool_name", ["gripper", "hollow_cylinder"])
def test_contact_error_with_default_sensor_and_encoders(tool_name, cylinder, gripper, kinematics_of):
    """Full compensation with the Kalman estimate stays near the sensor's noise floor during brisk motion; static does not.

    Bounds: force 1.2 x floor. Torque 2 x floor: the torque floor is small next to the
    gripper's moment arm (m |c| = 0.19 kg m), so the ~0.05 m/s^2 RMS acceleration error that
    the 1e-6 rad encoder quantisation leaves (tests/test_estimation.py) adds ~0.01 N m.
    The `reference` column (motion from the commanded joint motion, the paper's x = x_ref) is
    printed, not asserted: it is as good as the servo's tracking, which is the simulator's
    business (a servo without feed-forward lags its reference by 2 / omega_n).
    """
    tool = gripper if tool_name == "gripper" else cylinder
    kinematics = kinematics_of(tool)
    cell = Cell(tool, SimParams(seed=7))
    run = record_motion(cell, JointSinusoids(cell.home, cell.limits), duration_s=2.0)
    table = _error_table(tool, kinematics, run)
    _print_table(f"{tool_name}, brisk sinusoids (2 rad/s, 10 rad/s^2), no operator", table)

    force, torque = table["full", "kalman"]
    assert force < 1.2 * FORCE_FLOOR
    assert torque < 2.0 * TORQUE_FLOOR
    static_force, static_torque = table["static", "kalman"]
    assert static_force > 8 * force and static_torque > 8 * torque
    for source in SOURCES:  # the uncompensated modes are far worse still
        assert table["none", source][0] > table["static", source][0]


@pytest.mark.parametrize("rise_s", [0.2, 0.0])
def test_contact_error_with_an_operator_pushing(rise_s, gripper, kinematics_of):
    """A known operator wrench, pushed on over 0.2 s as the motion starts, is estimated to near the noise floor by full + Kalman.

    Stepped on at once (rise 0), it jolts the stiff servo: the arm's acceleration jumps by
    ~1.5 m/s^2 within a tick, which no estimate from positions can follow; the error is
    larger for ~0.1 s (printed), then back at the same bounds.
    """
    kinematics = kinematics_of(gripper)
    cell = Cell(gripper, SimParams(seed=8))
    operator = (np.array([12.0, -6.0, 8.0]), np.array([0.4, -0.2, 0.3]))
    run = record_motion(cell, JointSinusoids(cell.home, cell.limits, speed=0.5), duration_s=1.5,
                        operator=operator, operator_rise_s=rise_s)
    assert np.linalg.norm(run.operator_S[-1, :3]) > 15.0
    table = _error_table(gripper, kinematics, run)
    _print_table(f"gripper, sinusoids (1 rad/s, 5 rad/s^2), operator 15.6 N / 0.54 N m rising over {rise_s} s",
                 table)
    errors = replay_compensation(run, gripper, "full", "kalman", kinematics=kinematics)
    settled = errors[int(0.1 / run.dt):]
    if rise_s == 0.0:
        transient = errors[:int(0.1 / run.dt)]
        print(f"  full + kalman: first 0.1 s {rms_norm(transient[:, :3]):.3f} N / {rms_norm(transient[:, 3:]):.4f} N m, "
              f"after it {rms_norm(settled[:, :3]):.3f} N / {rms_norm(settled[:, 3:]):.4f} N m")
    else:
        force, torque = table["full", "kalman"]
        assert force < 1.2 * FORCE_FLOOR
        assert torque < 2.0 * TORQUE_FLOOR
    assert rms_norm(settled[:, :3]) < 1.2 * FORCE_FLOOR
    assert rms_norm(settled[:, 3:]) < 2.0 * TORQUE_FLOOR


def test_tare_with_the_tool_on_removes_offset_and_drift(gripper, kinematics_of):
    """After a tare at rest, the at-rest contact estimate stays below 0.3 N / 0.01 N m for 5 s (also in another pose); a re-tare after 20 s of drift restores it.

    Sensor: offset 5 N / 0.2 N m and drift 1 N/min (forces) / 0.04 N m/min (torques, the
    offsets' ratio) on every axis, quantisation on, noise OFF (so the drift is what is seen).
    Mode full with the Kalman estimate. The drift grows the error by sqrt(3)/60 N/s =
    0.029 N/s: 0.14 N after 5 s, 0.58 N after 20 s.
    """
    sensor = FTSensorParams(noise_std=np.zeros(6), offset=[5.0] * 3 + [0.2] * 3,
                            drift_per_s=[1 / 60] * 3 + [0.04 / 60] * 3)
    params = SimParams(sensor=sensor)
    cell = Cell(gripper, params)
    estimator = KalmanMotionEstimator(kinematics_of(gripper), params.control_dt, params.encoder)
    comp = Compensator.for_tool(gripper, CompensationMode.FULL, f_min=np.zeros(6))
    dt = params.control_dt
    q_home = cell.home
    q_other = q_home + np.array([0.6, 0.3, -0.5, -0.4, 0.7, 0.5, 1.2])
    cell.reset(q_home)
    estimator.reset(cell.q_measured)

    def tick(q_ref):
        cell.set_reference(q_ref, np.zeros(7))
        cell.step()
        estimator.update(cell.q_measured)

    def contact_error():
        comp.update(cell.ft_reading, estimator.a_S, estimator.alpha_S, estimator.omega_S, estimator.g_S)
        e = comp.F_c_unthresholded - cell.truth.operator_S
        return np.linalg.norm(e[:3]), np.linalg.norm(e[3:])

    def tare(rest_ticks=50):
        readings = []
        for _ in range(rest_ticks):
            tick(cell.q_ref.copy())
            readings.append(cell.ft_reading.copy())
        comp.zero(np.mean(readings, axis=0), estimator.g_S)

    tare()
    t_tare = cell.time
    at_rest = []
    move_s = 1.5
    # 5 s: rest at home 1 s, a smooth move to another pose, rest there.
    while cell.time < t_tare + 5.0 - 1e-9:
        t = cell.time + dt - t_tare - 1.0
        s = min(max(t / move_s, 0.0), 1.0)
        moving = 0.0 < s < 1.0
        tick(q_home + (q_other - q_home) * (10 * s**3 - 15 * s**4 + 6 * s**5))
        error = contact_error()
        if not moving and (t < 0 or t > move_s + 0.3):  # settled
            at_rest.append(error)
    at_rest = np.array(at_rest)
    print(f"\ntare: worst at-rest error within 5 s of the tare {at_rest[:, 0].max():.3f} N, {at_rest[:, 1].max():.4f} N m")
    assert len(at_rest) > 1500
    assert at_rest[:, 0].max() < 0.3 and at_rest[:, 1].max() < 0.01

    while cell.time < t_tare + 20.0 - 1e-9:
        tick(q_other)
    drifted = contact_error()
    assert drifted[0] > 0.5  # the drift has outgrown the bound
    tare()  # re-tare, in the current (other) pose
    after = []
    for _ in range(250):
        tick(q_other)
        after.append(contact_error())
    after = np.array(after)
    print(f"tare: after 20 s of drift {drifted[0]:.3f} N, {drifted[1]:.4f} N m; "
          f"after a re-tare {after[:, 0].max():.3f} N, {after[:, 1].max():.4f} N m")
    assert after[:, 0].max() < 0.1 and after[:, 1].max() < 0.002
