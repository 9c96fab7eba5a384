"""Safety on the motion the arm makes: the workspace box, joint margins and TCP caps under random pushes."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from randomized import random_start, random_tool, random_tool_toml
from wtp.cell.sim import Cell, SimParams
from wtp.control.admittance import Admittance, AdmittanceParams
from wtp.control.ik import DifferentialIK, IKParams
from wtp.control.safety import SafetyMonitor, SafetyParams
from wtp.errors import ConfigError, SimulationDiverged
from wtp.model.robot import Kinematics
from wtp.model.tool import load_tool
from wtp.operators.hand import HandCommand
from wtp.recording.reader import read_recording
from wtp.teach.program import load_program
from wtp.teach.scenario import scenario_from_dict
from wtp.teach.session import TeachSession

DT = 0.002
SPEED_MAX, ANGULAR_MAX = 0.25, 1.5
MODES = ("none", "tare", "static", "full")


def box_near(rng, *points, gap_max=0.005):
    """A workspace box with the points inside and 1-3 of its walls within gap_max of them (the others 0.5-1 m away)."""
    lowest, highest = np.min(points, axis=0), np.max(points, axis=0)
    low, high = lowest - rng.uniform(0.5, 1.0, size=3), highest + rng.uniform(0.5, 1.0, size=3)
    for axis in rng.choice(3, size=int(rng.integers(1, 4)), replace=False):
        gap = rng.uniform(0.0, gap_max)
        if rng.random() < 0.5:
            low[axis] = lowest[axis] - gap
        else:
            high[axis] = highest[axis] + gap
    return low, high


def random_wrench(rng):
    """A contact wrench of up to ten times a person's push (40 N, 2 N m), log-uniform in size, random direction."""
    f, t = rng.normal(size=3), rng.normal(size=3)
    return np.concatenate([f / np.linalg.norm(f) * np.exp(rng.uniform(np.log(1.0), np.log(400.0))),
                           t / np.linalg.norm(t) * np.exp(rng.uniform(np.log(0.01), np.log(20.0)))])


@pytest.fixture(scope="module")
def arms():
    rng = np.random.default_rng(7)
    return [Kinematics(tool) for tool in (load_tool("hollow_cylinder"), load_tool("gripper"),
                                          random_tool(rng), random_tool(rng))]


def test_the_controller_stages_keep_the_box_the_margins_and_the_caps_on_the_achieved_motion(arms):
    """3000 random set-ups (tool, start pose with joints at their margins, box walls within 5 mm, an operator
    wrench up to 400 N / 20 N m, held 12 ticks) through admittance -> safety caps -> inversion: the reference TCP
    never passes a wall (by more than 1e-5 m, the linearisation), no joint passes its margin, and neither the end
    of tick speed nor the mean speed over the tick exceeds a TCP cap."""
    rng = np.random.default_rng(2024)
    worst_wall = worst_speed = worst_angular = 0.0
    walls_hit = held = 0
    for case in range(3000):
        kin = arms[case % len(arms)]
        probe = DifferentialIK(kin, IKParams(joint_margin_rad=np.radians(5.0)), DT)
        q0 = random_start(rng, probe.lower, probe.upper, kin.home)
        qd0 = rng.normal(scale=0.05, size=7) * (rng.random() < 0.5)  # sometimes already moving
        p0 = kin.frame_pose(q0, "tcp")[1]
        # a state the loop can be in: where the TCP is, and where it stops if the joints stop now, inside
        low, high = box_near(rng, p0, p0 + kin.jacobian(q0, "tcp")[:3] @ qd0 * DT / 2)
        ik = DifferentialIK(kin, IKParams(joint_margin_rad=np.radians(5.0), tcp_speed_max_m_s=SPEED_MAX,
                                          tcp_angular_speed_max_rad_s=ANGULAR_MAX, workspace_min_m=low,
                                          workspace_max_m=high), DT)
        ik.reset(q0)
        ik.qd[:] = qd0
        safety = SafetyMonitor(SafetyParams(workspace_min_m=low, workspace_max_m=high, tcp_speed_max_m_s=SPEED_MAX,
                                            tcp_angular_speed_max_rad_s=ANGULAR_MAX), DT)
        admittance = Admittance(AdmittanceParams(), DT)
        wrench = random_wrench(rng)
        p_before = p0
        for _ in range(12):
            kin.update(ik.q)
            R_S, p_S = kin.pose("ft_sensor")
            p_tcp = kin.pose("tcp")[1]
            twist = admittance.update(wrench, R_S, p_S, p_tcp)
            safety.limit_twist(twist, wrench, p_tcp)
            ik.step(twist)
            admittance.accept(ik.achieved_twist)
            p_after = kin.frame_pose(ik.q, "tcp")[1]
            pen = max(float(np.max(low - p_after)), float(np.max(p_after - high)))
            worst_wall = max(worst_wall, pen)
            assert np.all(ik.q >= ik.lower) and np.all(ik.q <= ik.upper)
            worst_speed = max(worst_speed, np.linalg.norm(ik.achieved_twist[:3]), np.linalg.norm(p_after - p_before) / DT)
            worst_angular = max(worst_angular, np.linalg.norm(ik.achieved_twist[3:]))
            walls_hit += ik.at_wall
            held += bool(ik.at_margin.any())
            p_before = p_after
    print(f"worst wall penetration {1e3 * worst_wall:.4f} mm, speed {worst_speed:.4f} m/s, "
          f"angular {worst_angular:.4f} rad/s; {walls_hit} ticks at a wall, {held} with a joint held")
    assert worst_wall <= 1e-5
    assert worst_speed <= SPEED_MAX * (1 + 1e-3) and worst_angular <= ANGULAR_MAX * (1 + 1e-9)
    assert walls_hit > 300 and held > 3000  # the walls and the margins were exercised


class SteadyPush:
    """An operator who pushes the tool's grasp with one wrench (world axes) from `start_s` until `end_s`."""

    end_reason = "script"

    def __init__(self, wrench, start_s, end_s):
        self.wrench, self.start_s, self.end_s = wrench, start_s, end_s

    def update(self, t, R_tcp, p_tcp, p_grasp, omega, v):
        on = t >= self.start_s
        return HandCommand(force_W=self.wrench[:3] * on, torque_W=self.wrench[3:] * on, hands_on=on, done=t >= self.end_s)


def test_the_inversion_keeps_a_deflected_arm_inside_its_margins(arms):
    """500 random set-ups (tool, start pose with joints at their margins, a steady deflection of the measured arm
    from the servo's prediction of up to 0.1 deg per joint, as a hand that keeps pushing causes, and a twist that
    keeps pushing), 0.32 s each: the reference never leaves the joint range less its margins and its speed never
    exceeds the limit; a joint at its margin for 0.15 s has its measured position inside the margin to 2 % of
    its deflection (the reference recedes with a 10 ms time constant; without the deflection stage the measured
    arm stays past the margin by the whole deflection)."""
    rng = np.random.default_rng(77)
    worst_past, settled = 0.0, 0
    for case in range(500):
        kin = arms[case % len(arms)]
        ik = DifferentialIK(kin, IKParams(joint_margin_rad=np.radians(5.0)), DT)
        q0 = random_start(rng, ik.lower, ik.upper, kin.home)
        bend = np.radians(rng.uniform(-0.1, 0.1, size=7))
        twist = rng.normal(scale=[0.05] * 3 + [0.3] * 3)
        ik.reset(q0)
        first_at_margin = np.full(7, -1)
        for tick in range(160):
            ik.step(twist, ik.servo_state[:, 0] + bend)  # the measured arm: the servo's prediction, bent
            assert np.all(ik.q >= ik.lower) and np.all(ik.q <= ik.upper)
            assert np.all(np.abs(ik.qd) <= ik.speed_max * (1 + 1e-9))
            first_at_margin[(first_at_margin < 0) & ik.at_margin] = tick
        measured = ik.servo_state[:, 0] + bend
        past = np.maximum(ik.lower - measured, measured - ik.upper) / np.abs(bend)
        long_held = (first_at_margin >= 0) & (first_at_margin < 160 - 75) & ik.at_margin
        if long_held.any():
            settled += int(long_held.sum())
            worst_past = max(worst_past, float(np.max(past[long_held])))
    print(f"{settled} joints held at a margin for 0.15 s or more; the worst past it by {worst_past:.4f} of its "
          f"deflection")
    assert settled > 200 and worst_past <= 0.02

def run_saturating(session) -> tuple[dict, bool]:
    """Run the session without outputs: its summary, and whether a motor's torque reached its limit on the way."""
    torque_peak = np.zeros(7)
    step = session.cell.step

    def step_and_watch():
        step()
        np.maximum(torque_peak, np.abs(session.cell.actuator_torques()), out=torque_peak)

    session.cell.step = step_and_watch
    summary = session.run(None).summary
    return summary, bool(np.any(torque_peak >= session.cell.limits.torque * (1 - 1e-9)))


def random_tool_file(rng, tmp_path, run: int):
    """A random tool file (up to 7 kg) written for this run, and its kinematics: (tool_file, kinematics)."""
    tool_file = tmp_path / f"tool{run}.toml"
    tool_file.write_text(random_tool_toml(rng, f"tool{run}"))
    return tool_file, Kinematics(load_tool(tool_file))


def random_push_setup(rng, tmp_path, run: int, margin_deg: float):
    """A random tool file (up to 7 kg), its kinematics, a start with joints at their margins and a box whose walls
    are 0-20 mm from the TCP there: (tool_file, kinematics, start_q, box_min, box_max)."""
    tool_file, kin = random_tool_file(rng, tmp_path, run)
    margin = np.radians(margin_deg)
    start_q = random_start(rng, kin.limits.position_lower + margin, kin.limits.position_upper - margin, kin.home)
    low, high = box_near(rng, kin.frame_pose(start_q, "tcp")[1], gap_max=0.02)
    return tool_file, kin, start_q, low, high


def test_pushing_hard_in_the_closed_loop_keeps_the_true_tcp_inside_the_box(tmp_path):
    """24 short teach sessions (every compensation mode; random tools up to 7 kg; start poses with joints at their
    margins; box walls 0-20 mm away; a steady push up to 400 N / 20 N m): the simulator's true TCP never passes a
    wall by more than 1 mm and its speed stays within the cap; no joint passes its margin by more than 0.05 deg,
    or 0.25 deg where the push overpowers the servo (a joint torque at its limit deflects the arm)."""
    rng = np.random.default_rng(99)
    margin_deg, worst_wall, worst_speed, overpowered = 5.0, np.inf, 0.0, 0
    worst_joint = {False: np.inf, True: np.inf}
    for run in range(24):
        tool_file, kin, start_q, low, high = random_push_setup(rng, tmp_path, run, margin_deg)
        wrench = random_wrench(rng) * rng.choice([0.25, 1.0])  # a quarter of the cases within what the arm resists
        scenario = scenario_from_dict({
            "format": 1, "name": f"push{run}", "tool": str(tool_file), "seed": run,
            "teach": {"compensation": MODES[run % 4], "start_q": start_q.tolist(), "settle_s": 0.1},
            "safety": {"workspace_min_m": low.tolist(), "workspace_max_m": high.tolist(),
                       "joint_margin_deg": margin_deg},
            "steps": [{"action": "release", "duration_s": 0.4}]}, tmp_path / f"push{run}.toml")
        session = TeachSession(scenario, operator_factory=lambda s: SteadyPush(wrench, 0.1, 0.5))
        summary, saturated = run_saturating(session)
        overpowered += saturated
        worst_wall = min(worst_wall, summary["workspace_margin_min_mm"])
        worst_joint[saturated] = min(worst_joint[saturated], summary["joint_limit_distance_min_deg"])
        worst_speed = max(worst_speed, summary["peak_tcp_speed_m_s"])
    print(f"closest approach {worst_wall:.3f} mm, joint limit distance {worst_joint} deg (True: overpowered), "
          f"peak speed {worst_speed:.3f} m/s, {overpowered} of 24 overpowered")
    assert worst_wall >= -1.0 and worst_speed <= SPEED_MAX * 1.02
    assert worst_joint[False] >= margin_deg - 0.05 and worst_joint[True] >= margin_deg - 0.25
    assert 0 < overpowered <= 12  # both kinds of run were exercised


def test_a_push_beyond_what_the_servo_holds_is_a_fault_and_the_brakes_hold_the_arm(tmp_path):
    """16 sessions, random tools up to 7 kg, joints at their margins, walls 0-20 mm away, a steady push of 100-1500 N
    and 5-100 N m (far beyond a person's): a push that overpowered the servo threw the arm through the box and
    34-55 deg past its joint limits at 20 m/s, and the session ended "script", exit 0. Now each either holds the
    margins, or ends on a fault (the arm overpowered, or the sensor saturated) and the brakes hold it: the true TCP
    at most 5 mm past a wall, no joint more than 0.5 deg past its margin, no joint faster than twice its limit, less
    than 3 mm of motion after the fault, and a program.json with every pose inside the joint limits."""
    from wtp.replay.trajectory import check_taught_poses

    rng = np.random.default_rng(5)
    margin_deg, endings = 5.0, []
    for run in range(16):
        tool_file, kin, start_q, low, high = random_push_setup(rng, tmp_path, run, margin_deg)
        f, t = rng.normal(size=3), rng.normal(size=3)
        wrench = np.concatenate([f / np.linalg.norm(f) * np.exp(rng.uniform(np.log(100.0), np.log(1500.0))),
                                 t / np.linalg.norm(t) * np.exp(rng.uniform(np.log(5.0), np.log(100.0)))])
        scenario = scenario_from_dict({
            "format": 1, "name": f"over{run}", "tool": str(tool_file), "seed": run,
            "teach": {"compensation": MODES[run % 4], "start_q": start_q.tolist(), "settle_s": 0.1},
            "safety": {"workspace_min_m": low.tolist(), "workspace_max_m": high.tolist(),
                       "joint_margin_deg": margin_deg},
            "steps": [{"action": "release", "duration_s": 0.9}]}, tmp_path / f"over{run}.toml")
        out = tmp_path / f"out{run}"
        summary = TeachSession(scenario, operator_factory=lambda s: SteadyPush(wrench, 0.1, 0.9)).run(out).summary
        faults = [e["code"] for e in summary["events"] if e["kind"] == "fault"]
        endings.append(faults[0] if faults else summary["ended_by"])
        assert summary["ended_by"] == ("fault" if faults else "script"), (run, summary["ended_by"], faults)
        assert summary["workspace_margin_min_mm"] >= -5.0, (run, summary["workspace_margin_min_mm"])
        assert summary["joint_limit_distance_min_deg"] >= margin_deg - 0.5, (run, summary["joint_limit_distance_min_deg"])
        assert summary["max_joint_speed_ratio"] <= 2.0, (run, summary["max_joint_speed_ratio"])
        if faults:
            assert summary["motion_after_fault_mm"] < 3.0, (run, summary["motion_after_fault_mm"])
        program = load_program(out / "program.json")
        check_taught_poses(program.poses, kin.limits, out / "program.json")  # replayable: raises if not
    print("endings:", endings)
    assert {"overpowered", "script"} <= set(endings)  # both kinds of session were exercised


class RampPush:
    """An operator who ramps a push at the grasp (world axes) up over `ramp_s` from `start_s`, holds it to `end_s`."""

    end_reason = "script"

    def __init__(self, wrench, start_s, ramp_s, end_s):
        self.wrench, self.start_s, self.ramp_s, self.end_s = wrench, start_s, ramp_s, end_s

    def update(self, t, R_tcp, p_tcp, p_grasp, omega, v):
        share = min(max((t - self.start_s) / self.ramp_s, 0.0), 1.0)
        return HandCommand(force_W=self.wrench[:3] * share, torque_W=self.wrench[3:] * share, hands_on=share > 0,
                           done=t >= self.end_s)


def test_a_hand_that_keeps_pushing_a_joint_into_its_margin_does_not_bend_the_arm_past_it(tmp_path):
    """16 short sessions (random tools up to 7 kg, every compensation mode and motion source): one joint starts
    0.5 deg outside its margin and the operator's push, ramped up over 0.1 s like a hand's and then held, drives it
    into its limit. The servo yields to the push, so the reference alone held at the margin leaves the true joint
    inside it by the deflection (up to 0.05 deg here without the fix); the margin on the measured joints keeps
    the simulator's true joint within 0.004 deg of the margin while the push builds and within 0.001 deg once it
    is steady. Pushes that saturate a motor are left out (the arm cannot resist them; the other test bounds them)."""
    rng = np.random.default_rng(41)
    margin_deg = 5.0
    margin = np.radians(margin_deg)
    worst_building, worst_steady, pushed_to_margin, steady_ticks = np.inf, np.inf, 0, 0
    for run in range(16):
        tool_file, kin = random_tool_file(rng, tmp_path, run)
        lower, upper = kin.limits.position_lower + margin, kin.limits.position_upper - margin
        start_q = np.clip(kin.home + rng.normal(scale=0.3, size=7), lower + 0.1, upper - 0.1)
        joint, up = int(rng.integers(7)), bool(rng.random() < 0.5)
        start_q[joint] = upper[joint] - np.radians(0.5) if up else lower[joint] + np.radians(0.5)
        # the wrench whose joint torque is that joint's column of J^T: it drives the joint towards the limit
        column = kin.jacobian(start_q, "grasp")[:, joint] * (1.0 if up else -1.0)
        force = column[:3] / max(np.linalg.norm(column[:3]), 1e-9) * rng.uniform(10.0, 60.0)
        torque = column[3:] / max(np.linalg.norm(column[3:]), 1e-9) * rng.uniform(0.2, 3.0)
        wrench = np.concatenate([force, torque])
        scenario = scenario_from_dict({
            "format": 1, "name": f"ramp{run}", "tool": str(tool_file), "seed": run,
            "teach": {"compensation": MODES[run % 4], "motion": ("command", "kalman", "reference")[run % 3],
                      "start_q": start_q.tolist(), "settle_s": 0.1},
            "safety": {"joint_margin_deg": margin_deg, "workspace_min_m": [-2.0, -2.0, -2.0],
                       "workspace_max_m": [2.0, 2.0, 2.0]},
            "steps": [{"action": "release", "duration_s": 0.9}]}, tmp_path / f"ramp{run}.toml")
        session = TeachSession(scenario, operator_factory=lambda s: RampPush(wrench, 0.15, 0.1, 1.0))
        if run_saturating(session)[1]:
            continue
        log, limits = session.log, session.cell.limits
        t, q_true = log.view("time_s"), log.view("q_true")[:, joint]
        distance = np.degrees(limits.position_upper[joint] - q_true if up else q_true - limits.position_lower[joint])
        reached = distance < margin_deg + 0.05
        if not reached.any():
            continue
        pushed_to_margin += 1
        arrival = t[np.argmax(reached)]
        steady = t >= arrival + 0.15
        worst_building = min(worst_building, float(distance.min()))
        if steady.any():
            steady_ticks += int(steady.sum())
            worst_steady = min(worst_steady, float(distance[steady].min()))
    print(f"{pushed_to_margin} of 16 pushed to the margin; closest {worst_building:.4f} deg, "
          f"steady {worst_steady:.4f} deg over {steady_ticks} ticks")
    assert pushed_to_margin >= 8 and steady_ticks > 1000
    assert worst_building >= margin_deg - 0.004 and worst_steady >= margin_deg - 0.001


def test_a_hand_that_keeps_pushing_into_a_wall_does_not_bend_the_tool_through_it(tmp_path):
    """20 short sessions (random tools up to 7 kg, every compensation mode and motion source): the TCP starts
    1-3 mm from one wall of the box and the operator's push (10-60 N), ramped up over 0.1 s and then held, drives
    it into the wall. The servo yields to the push, so a box kept on the reference alone leaves the true TCP
    outside by the arm's deflection (0.77 mm here without the fix); the box moved in by the deflection keeps
    the simulator's true TCP within 0.05 mm of the wall once the push has been steady for 0.3 s, and
    within 0.2 mm while it builds and the arm arrives at the wall. Left out: pushes that saturate
    a motor (the arm cannot resist them), and postures that drive a joint to its speed limit for a slow TCP (near
    a singularity the box's one-tick linear prediction is off by micrometres per tick; the random-push test
    above bounds those)."""
    rng = np.random.default_rng(43)
    worst_mm, worst_steady_mm, at_wall, sessions = np.inf, np.inf, 0, 0
    for run in range(20):
        tool_file, kin = random_tool_file(rng, tmp_path, run)
        margin = np.radians(5.0)
        start_q = np.clip(kin.home + rng.normal(scale=0.3, size=7), kin.limits.position_lower + margin + 0.2,
                          kin.limits.position_upper - margin - 0.2)
        p0 = kin.frame_pose(start_q, "tcp")[1]
        low, high = p0 - 1.0, p0 + 1.0
        axis, sign = int(rng.integers(3)), float(rng.choice([-1.0, 1.0]))
        (high if sign > 0 else low)[axis] = p0[axis] + sign * rng.uniform(0.001, 0.003)
        force = np.zeros(3)
        force[axis] = sign * rng.uniform(10.0, 60.0)
        force += rng.normal(scale=5.0, size=3)  # not square to the wall
        wrench = np.concatenate([force, rng.normal(scale=0.3, size=3)])
        scenario = scenario_from_dict({
            "format": 1, "name": f"wall{run}", "tool": str(tool_file), "seed": run,
            "teach": {"compensation": MODES[run % 4], "motion": ("command", "kalman", "reference")[run % 3],
                      "start_q": start_q.tolist(), "settle_s": 0.1},
            "safety": {"workspace_min_m": low.tolist(), "workspace_max_m": high.tolist()},
            "steps": [{"action": "release", "duration_s": 0.9}]}, tmp_path / f"wall{run}.toml")
        session = TeachSession(scenario, operator_factory=lambda s: RampPush(wrench, 0.15, 0.1, 1.0))
        summary, saturated = run_saturating(session)
        if saturated or summary["max_joint_speed_ratio"] >= 0.9:
            continue
        sessions += 1
        tcp, t = session.log.view("tcp_true"), session.log.view("time_s")
        inside_mm = np.minimum((tcp - low).min(axis=1), (high - tcp).min(axis=1)) * 1e3
        worst_mm = min(worst_mm, float(inside_mm.min()))
        worst_steady_mm = min(worst_steady_mm, float(inside_mm[t >= 0.55].min()))
        at_wall += inside_mm[t >= 0.55].min() < 0.05
    print(f"{sessions} of 20 sessions kept, {at_wall} held at the wall; closest approach {worst_mm:.4f} mm, "
          f"steady {worst_steady_mm:.4f} mm")
    assert sessions >= 10 and at_wall >= 7
    assert worst_mm >= -0.2 and worst_steady_mm >= -0.05

def test_a_long_tool_pressed_into_the_floor_while_a_joint_is_held_at_its_margin_stays_inside(tmp_path):
    """8 scripted sessions with long random tools (0.4-2 kg, TCP 0.45-0.8 m out, mounts pitched 15-40 deg, the
    shape of probe 6's 0.7 m spear): the hand drives the TCP 0.1-0.2 m down into the box's floor, holds, then
    moves on along it with a turn that takes joint 6 to its margin. With joint 6 held the other joints are
    singular in the arm's plane (two joints for three in-plane motions): the box's slide asked them for 1e5
    rad/s, the uniform scaling stopped the recede from the deflected floor, and the true TCP stayed past the
    floor by the arm's deflection (-0.32 and -0.30 mm in two of these sessions before; -0.41 mm on probe 6's).
    Now within 0.05 mm of it throughout (the step down into the floor included)."""
    rng = np.random.default_rng(1)
    kept, pressed, worst_mm = 0, 0, np.inf
    for run in range(8):
        tool = tmp_path / f"spear{run}.toml"
        tool.write_text(f"""format = 1
name = "spear{run}"
mass_kg = {rng.uniform(0.4, 2.0):.4g}
com_m = [0.0, 0.0, {rng.uniform(0.05, 0.2):.4g}]
[inertia]
ixx = 0.01
iyy = 0.01
izz = 0.001
[mount]
position_m = [0.0, 0.0, 0.01]
rpy_deg = [0.0, {rng.uniform(15.0, 40.0):.4g}, 0.0]
[tcp]
position_m = [0.0, 0.0, {rng.uniform(0.45, 0.8):.4g}]
[grasp]
position_m = [0.0, 0.0, 0.2]
""")
        steps = [{"action": "move", "offset_m": [0.0, 0.0, -float(rng.uniform(0.1, 0.2))], "duration_s": 2.0},
                 {"action": "hold", "duration_s": 1.0},
                 {"action": "move", "offset_m": [float(rng.uniform(-0.1, 0.15)), float(rng.uniform(-0.15, 0.15)), 0.1],
                  "turn_deg": [0.0, float(rng.uniform(10.0, 30.0)), 0.0], "duration_s": 2.0},
                 {"action": "hold", "duration_s": 1.0}, {"action": "release", "duration_s": 0.5}]
        try:
            scenario = scenario_from_dict({"format": 1, "name": f"spear{run}", "tool": str(tool), "seed": run,
                                           "steps": steps}, tmp_path / f"spear{run}.program.toml")
            summary = TeachSession(scenario).run(None).summary
        except ConfigError:  # the home keyframe puts this tool's TCP under the floor, and no pose of its orientation
            continue         # is inside the box (the set-up check refuses it)
        kept += 1
        worst_mm = min(worst_mm, summary["workspace_margin_min_mm"])
        pressed += summary["workspace_margin_min_mm"] < 0.05 and summary["joint_margin_stops"] >= 1
    print(f"{kept} of 8 sessions set up, {pressed} pressed into the floor with joint 6 held; closest approach "
          f"{worst_mm:.4f} mm")
    assert kept >= 5 and pressed >= 4
    assert worst_mm >= -0.05


def test_a_hand_guided_move_into_a_wall_at_the_speed_cap_stops_the_arm_at_the_wall(tmp_path):
    """12 scripted sessions (random tools up to 7 kg, speed caps 0.25-1.2 m/s, a hand of 40-80 N): a 1.2 s move aims
    0.3-0.6 m past a random wall of the box, then the hand holds. The reference stopped dead at the wall and the
    lagging, torque-clipped arm overshot it: here 1.35 mm (0.53 m/s), 1.02 and 0.39 mm, and two sessions ended on
    an "overpowered" fault (probe 8: 2.3 mm at 0.5 m/s, 9 mm at 0.8-1.2 m/s). Now the reference brakes towards the
    wall (TCP_BRAKE_M_S2): the simulator's true TCP stays within 0.2 mm of it while the move drives it in, no fault.
    And when the hand then holds, a reference whose joints still moved fast (the tool turning, its TCP slow) was
    stopped dead at the wall the deflection moved in (the slide re-solved the whole twist, the acceleration limit
    shrank its cut with it, the uniform scale did the rest), which clipped the motors: 0.40 mm past it in one
    session; the slide is now the smallest change that makes the cut (0.03 mm there)."""
    rng = np.random.default_rng(17)
    worst_moving_mm, worst_mm, fast, reached = np.inf, np.inf, 0, 0
    for run in range(12):
        tool_file, kin = random_tool_file(rng, tmp_path, run)
        p0 = kin.frame_pose(kin.home, "tcp")[1]
        cap = float(rng.uniform(0.25, 1.2))
        axis, sign = int(rng.integers(3)), float(rng.choice([-1.0, 1.0]))
        low, high = np.array([-0.3, -0.8, 0.02]), np.array([1.0, 0.8, 1.3])
        if np.any(p0 < low + 0.05) or np.any(p0 > high - 0.05):
            continue  # this tool's TCP is not well inside the default box at home
        (high if sign > 0 else low)[axis] = p0[axis] + sign * rng.uniform(0.05, 0.15)
        offset = np.zeros(3)
        offset[axis] = sign * rng.uniform(0.3, 0.6)
        scenario = scenario_from_dict({
            "format": 1, "name": f"into_wall{run}", "tool": str(tool_file), "seed": run,
            "safety": {"tcp_speed_max_m_s": cap, "tcp_angular_speed_max_rad_s": 3.0,
                       "workspace_min_m": low.tolist(), "workspace_max_m": high.tolist()},
            "hand": {"stiffness_N_m": 900.0, "damping_N_s_m": 30.0, "force_max_N": float(rng.uniform(40.0, 80.0))},
            "steps": [{"action": "move", "offset_m": offset.tolist(), "duration_s": 1.2},
                      {"action": "hold", "duration_s": 0.6}]}, tmp_path / f"into_wall{run}.toml")
        session = TeachSession(scenario)
        summary = session.run(None).summary
        assert summary["ended_by"] == "script", (run, [e["message"] for e in summary["events"] if e["kind"] == "fault"])
        tcp, t = session.log.view("tcp_true"), session.log.view("time_s")
        inside_mm = 1e3 * np.minimum((tcp - low).min(axis=1), (high - tcp).min(axis=1))
        moving = t < scenario.teach.settle_s + 1.2
        worst_moving_mm = min(worst_moving_mm, float(inside_mm[moving].min()))
        worst_mm = min(worst_mm, float(inside_mm.min()))
        fast += summary["peak_tcp_speed_m_s"] > 0.4
        reached += summary["workspace_margin_min_mm"] < 0.5
    print(f"{reached} sessions at the wall, {fast} faster than 0.4 m/s; closest approach {worst_moving_mm:.4f} mm "
          f"while moving in, {worst_mm:.4f} mm in all")
    assert reached >= 8 and fast >= 3
    assert worst_moving_mm >= -0.2 and worst_mm >= -0.2


# --- a diverging simulation ------------------------------------------------------------


def test_a_push_that_blows_up_the_physics_stops_teach_with_exit_2_and_keeps_what_came_before(tmp_path):
    """1e8 N m on the tool (sensor range and wrench caps lifted; at 10 kN m the overpowered arm's fault and its
    brakes now stop it before the physics blows up): MuJoCo resets its state mid-session; teach stops at that tick, exits 2 with one line saying so, and keeps a recording whose time
    only runs forward, program.json, and teach.json ending "diverged"."""
    program = tmp_path / "blow_up.toml"
    program.write_text('format = 1\nname = "blow_up"\ntool = "hollow_cylinder"\n'
                       "[sensor]\nrange = [1e6, 1e6, 1e6, 1e6, 1e6, 1e6]\n"
                       "[safety]\ncontact_force_max_N = 1e6\ncontact_torque_max_Nm = 1e6\n"
                       '[[steps]]\naction = "push"\ntorque_Nm = [1e8, 0.0, 0.0]\nduration_s = 1.0\n')
    out = tmp_path / "out"
    # a subprocess with a time limit: before the check, the reset simulation ran on for ever
    result = subprocess.run([sys.executable, "-m", "wtp.cli", "teach", str(program), "--out", str(out)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stdout + result.stderr
    lines = [line for line in result.stderr.splitlines() if not line.startswith("wtp: compiling")]
    assert len(lines) == 1 and "simulation diverged" in lines[0] and str(out) in lines[0], result.stderr
    summary = json.loads((out / "teach.json").read_text())
    assert summary["ended_by"] == "diverged" and summary["duration_s"] < 1.3
    assert [e["code"] for e in summary["events"] if e["kind"] == "fault"][-1] == "diverged"
    recording = read_recording(out / "teach.mcap")
    assert recording.n_ticks > 100 and np.all(np.diff(recording.time_s) > 0)
    assert load_program(out / "program.json").poses
    assert not list(out.glob("*.part"))


def test_a_tool_the_physics_cannot_integrate_raises_at_the_first_tick_without_flooding_stderr(capfd):
    """A tool of inertia 1e300 kg m^2 (which no tool file may hold any more): the cell raises SimulationDiverged at
    its first tick, naming MuJoCo's complaint, and MuJoCo prints nothing."""
    base = load_tool("hollow_cylinder")
    tool = dataclasses.replace(base, inertia_com_kgm2=np.eye(3) * 1e300)
    cell = Cell(tool, SimParams())
    with pytest.raises(SimulationDiverged, match="diverged.*MuJoCo"):
        for _ in range(10):
            cell.step()
    assert cell.time < 0.002 + 1e-9
    assert capfd.readouterr().err == ""


# --- limit episodes --------------------------------------------------------------------


def test_a_flickering_speed_cap_is_one_episode_with_its_start_duration_bites_and_peak():
    """9 bites of the speed cap within 150 ms (asked 0.3-0.6 m/s), then 0.6 s clear: one event, at the first bite,
    lasting to the last, 9 bites, the peak asked speed; a bite after the gap opens a new episode."""
    safety = SafetyMonitor(SafetyParams(), DT)
    events, asked = [], [0.3, 0.35, 0.6, 0.4, 0.3, 0.5, 0.45, 0.3, 0.31]
    for k in range(400):
        t = k * DT
        bite = k < 72 and k % 8 == 0
        twist = np.array([asked[k // 8] if bite else 0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
        safety.limit_twist(twist, np.zeros(6), np.array([0.5, 0.0, 0.5]))
        events += safety.take_events(t)
    assert len(events) == 1
    kind, code, message, data = events[0]
    assert (kind, code) == ("limit", "speed") and data["start_s"] == 0.0
    assert data["bites"] == 9 and data["ticks"] == 9
    assert data["duration_s"] == pytest.approx(64 * DT + DT)
    assert data["peak"] == {"speed_asked_m_s": pytest.approx(0.6)}
    assert "9 times over 130 ms" in message
    twist = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    safety.limit_twist(twist, np.zeros(6), np.array([0.5, 0.0, 0.5]))
    assert safety.take_events(1.0) == []  # a new episode, still open
    assert [e[3]["start_s"] for e in safety.take_events(1.002, final=True)] == [1.0]  # closed at the session's end


def test_teach_reports_a_speed_cap_flood_once_in_teach_json_and_on_events(tmp_path):
    """A push just above the speed cap (16.2 N along y, 1 s): the cap bites dozens of times (the sensor's noise,
    unfiltered here, makes the asked speed flicker about the cap); teach.json and /events hold one speed-cap
    event with its duration and peak; speed_cap_events counts episodes, limit_bites the bites."""
    program = tmp_path / "flood.toml"
    program.write_text('format = 1\nname = "flood"\ntool = "hollow_cylinder"\n'
                       '[admittance]\ninput_filter_hz = [0, 0, 0, 0, 0, 0]\n'
                       '[[steps]]\naction = "push"\nforce_N = [0.0, 16.2, 0.0]\nduration_s = 1.0\n'
                       '[[steps]]\naction = "release"\nduration_s = 0.6\n')
    result = subprocess.run([sys.executable, "-m", "wtp.cli", "teach", str(program), "--out", str(tmp_path / "out")],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "out" / "teach.json").read_text())
    speed = [e for e in summary["events"] if e.get("code") == "speed"]
    assert summary["speed_cap_events"] == len(speed) == 1
    assert speed[0]["bites"] >= 9 and summary["limit_bites"] >= speed[0]["bites"]
    assert 0.5 < speed[0]["duration_s"] < 1.0 and speed[0]["peak"]["speed_asked_m_s"] > 0.25
    on_events = [e for e in read_recording(tmp_path / "out" / "teach.mcap").events
                 if (e.get("data") or {}).get("code") == "speed"]
    assert len(on_events) == 1 and on_events[0]["time_s"] == pytest.approx(speed[0]["time_s"])
    assert on_events[0]["data"]["bites"] == speed[0]["bites"]


@pytest.mark.parametrize("program, push, check", [
    ("floor", {"action": "push", "force_N": [0.0, 0.0, -250.0], "duration_s": 2.0}, "is bent"),
    ("twist", None, "faster than 1.1x its speed limit"),
])
def test_the_overpowered_fault_says_which_check_tripped(tmp_path, program, push, check):
    """The message always said "bent" (with a bend below the 2 deg threshold when the speed check had tripped).
    A steady 250 N down on the cylinder bends joint 2; a sudden 60 N m twist about the vertical (the sensor's range
    and the contact limit raised) spins joint 7 past its speed limit before it bends 2 deg. (The uncompensated 7 kg
    gripper's brisk program did, at the floor, until the reference braked for the wall: it now stays inside.)"""
    if push is None:
        scenario = scenario_from_dict({
            "format": 1, "name": program, "tool": "hollow_cylinder", "seed": 2,
            "sensor": {"range": [2000, 2000, 2000, 200, 200, 200]},
            "safety": {"contact_force_max_N": 1e4, "contact_torque_max_Nm": 1e3},
            "steps": [{"action": "hold", "duration_s": 0.3},
                      {"action": "push", "torque_Nm": [0.0, 0.0, 60.0], "duration_s": 1.0}]}, tmp_path / "twist.toml")
    else:
        scenario = scenario_from_dict({
            "format": 1, "name": program, "tool": "hollow_cylinder", "seed": 2,
            "steps": [{"action": "move", "position_m": [0.55, 0.0, 0.08], "duration_s": 2.0}, push]},
            tmp_path / f"{program}.toml")
    summary = TeachSession(scenario).run(None).summary
    faults = [e for e in summary["events"] if e["kind"] == "fault"]
    assert summary["ended_by"] == "fault" and faults[0]["code"] == "overpowered", faults
    assert check in faults[0]["message"], faults[0]["message"]
    assert summary["motion_after_fault_mm"] < 3.0


def test_the_contact_limit_message_names_what_is_over():
    """It read "39.1 N / 8.02 N m above the maximum (80 N / 8 N m)" when only the torque was over."""
    from wtp.control.safety import SafetyParams, _over

    p = SafetyParams()
    assert _over(39.1, 8.02, p) == "torque 8.02 N m above its maximum 8 N m"
    assert _over(95.0, 1.0, p) == "force 95.0 N above its maximum 80 N"
    assert _over(95.0, 9.0, p) == "force 95.0 N above its maximum 80 N and torque 9.00 N m above its maximum 8 N m"
