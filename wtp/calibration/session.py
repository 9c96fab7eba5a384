"""A calibration run in the simulated cell: drive the excitation (or the static poses), record, identify.

`calibrate(tool_file)` is the whole calibration (`wtp calibrate`, wtp.cli.calibrate).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wtp.calibration.excitation import (ExcitationParams, FourierExcitation, StaticParams, design_excitation, excitation_reference,
                                        static_poses)
from wtp.calibration.identification import (NOISE_FLOOR, CalibrationRecord, Conditioning, ParameterEstimate,
                                            identify_dynamic, identify_static, uncertainty_of, widened_for_tls)
from wtp.cell.plant import Reference
from wtp.config import as_given, frozen_array
from wtp.errors import CalibrationError
from wtp.names import CALIBRATION_METHODS

__all__ = ["CalibrationResult", "calibrate", "record_run"]


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """Everything a calibration produced (see `calibrate`).

    Attributes:
        source: the tool file. file_tool: the tool as the file describes it (the starting guess).
        true_tool: the tool the simulator mounted.
        static: static poses (True) or the dynamic excitation.
        method: the estimate written to the file, "ls" or "tls" (static: "static").
        estimates: {"ls": ..., "tls": ...} (dynamic) or {"static": ...}.
        covariance: (p, p) of the LS estimate of the unknowns `conditioning.names`.
        uncertainty: 3-sigma bounds for the tool file (`wtp.model.tool.ParameterUncertainty`).
        conditioning: of the stacked regressor of the run.
        noise_std: (6,) the sensor noise estimated at rest [N, N m].
        t_mid_s: the instant the offset refers to [s]. true_bias: (6,) the simulated sensor's
            offset + drift at t_mid [N, N m]. true_drift: (6,) [N/s, N m/s].
        excitation: the Fourier excitation (dynamic) or None. poses: (K, 7) static poses or None.
        duration_s: simulated time of the run [s]. samples: sensor samples used.
        wall_s: {"design": ..., "simulation": ..., "identification": ..., "total": ...} [s].
        drift_modelled: whether the linear drift term was estimated.
    """

    source: str
    raw_file: dict
    file_tool: object
    true_tool: object
    static: bool
    method: str
    estimates: dict
    covariance: np.ndarray
    uncertainty: object
    conditioning: Conditioning
    noise_std: np.ndarray
    t_mid_s: float
    true_bias: np.ndarray
    true_drift: np.ndarray
    excitation: FourierExcitation | None
    poses: np.ndarray | None
    duration_s: float
    samples: int
    wall_s: dict
    drift_modelled: bool
    record: CalibrationRecord | None = field(default=None, repr=False)

    @property
    def estimate(self) -> ParameterEstimate:
        """The estimate written to the tool file."""
        return self.estimates[self.method]

def record_run(plant, estimator, q_ref: np.ndarray, qd_ref: np.ndarray, rest_ticks: int,
               oracle=None) -> CalibrationRecord:
    """Drives a `wtp.cell.plant.Plant` along the reference; records readings and Kalman estimates per tick.

    Row k of (q_ref, qd_ref) is the reference for the END of tick k; row 0 must be where the arm
    rests (the plant and the estimator are reset there). With `estimator.delay_ticks` = d the
    estimate made at tick k describes tick k - d and is paired with that tick's reading; the
    last d ticks are dropped. `oracle`: the simulated cell (its `truth` and sensor bias fill the
    record's true_* and sensor_bias columns, for tests); without one (a real arm) they are NaN.
    """
    q_ref = np.asarray(q_ref, dtype=float)
    qd_ref = np.asarray(qd_ref, dtype=float)
    n = len(q_ref)
    plant.reset(q_ref[0])
    measurement = plant.read()
    estimator.reset(measurement.q.copy())
    delay = int(getattr(estimator, "delay_ticks", 0))
    cols = {name: np.zeros((n, width)) for name, width in (
        ("reading", 6), ("a_S", 3), ("alpha_S", 3), ("omega_S", 3), ("g_S", 3), ("q_measured", 7))}
    truth_cols = {name: np.full((n, width), np.nan) for name, width in (
        ("true_a_S", 3), ("true_alpha_S", 3), ("true_omega_S", 3), ("true_g_S", 3), ("true_wrench_S", 6),
        ("sensor_bias", 6))}
    time_s = np.zeros(n)
    usable = np.zeros(n, dtype=bool)
    for k in range(n):
        plant.write(Reference(q_ref[k], qd_ref[k]))
        plant.advance()
        measurement = plant.read()
        estimator.update(measurement.q)
        time_s[k] = measurement.time_s
        cols["reading"][k] = measurement.wrench
        usable[k] = _usable(measurement)
        cols["q_measured"][k] = measurement.q
        if oracle is not None:
            truth = oracle.truth
            for name, value in (("true_a_S", truth.a_S), ("true_alpha_S", truth.alpha_S),
                                ("true_omega_S", truth.omega_S), ("true_g_S", truth.g_S),
                                ("true_wrench_S", truth.wrench_S),
                                ("sensor_bias", oracle.sensor.bias_at(measurement.time_s))):
                truth_cols[name][k] = value
        j = k - delay
        if j >= 0:
            cols["a_S"][j] = estimator.a_S
            cols["alpha_S"][j] = estimator.alpha_S
            cols["omega_S"][j] = estimator.omega_S
            cols["g_S"][j] = estimator.g_S
    keep = slice(0, n - delay)
    return CalibrationRecord(dt=plant.control_dt, rest_ticks=min(rest_ticks, n - delay),
                             time_s=time_s[keep], usable=usable[keep], q_ref=q_ref[keep],
                             **{name: value[keep] for name, value in (cols | truth_cols).items()})


def _usable(measurement) -> bool:
    """A sample worth identifying from: new this tick, not clipped, finite."""
    return measurement.wrench_fresh and not measurement.saturated and bool(np.all(np.isfinite(measurement.wrench)))


def _run_static(plant, estimator, poses: np.ndarray, params: StaticParams, kinematics):
    """Moves a `wtp.cell.plant.Plant` through the poses, holds and averages each, then returns home.

    Returns (t (K,) [s], mean readings (K, 6) [N, N m], mean g_S (K, 3) [m/s^2], noise std per axis
    (6,) within the holds, the run's duration [s], samples averaged per pose)."""
    from wtp.replay.timing import soft_start

    dt = plant.control_dt
    home = np.array(kinematics.home, dtype=float)
    plant.reset(home)
    estimator.reset(plant.read().q.copy())
    settle, hold = int(round(params.settle_s / dt)), max(3, int(round(params.hold_s / dt)))
    q_now = home
    times, means, gravity, deviations = [], [], [], []

    def tick(q, qd):
        plant.write(Reference(q, qd))
        plant.advance()
        measurement = plant.read()
        estimator.update(measurement.q)
        return measurement

    for pose in poses:
        move = soft_start(q_now, pose, kinematics.limits, params.move_speed, dt)
        for q, qd in zip(move.q[1:], move.qd[1:]):
            tick(q, qd)
        for _ in range(settle):
            tick(pose, np.zeros(7))
        samples, g, t = [], [], []
        for _ in range(hold):
            measurement = tick(pose, np.zeros(7))
            if _usable(measurement):
                samples.append(measurement.wrench.copy())
                g.append(estimator.g_S.copy())
                t.append(measurement.time_s)
        if len(samples) < 3:
            raise CalibrationError(f"static pose {len(times)}: fewer than 3 usable sensor samples while holding")
        samples = np.array(samples)
        times.append(float(np.mean(t)))
        means.append(samples.mean(axis=0))
        gravity.append(np.mean(g, axis=0))
        deviations.append(samples - samples.mean(axis=0))
        q_now = pose
    back = soft_start(q_now, home, kinematics.limits, params.move_speed, dt)
    for q, qd in zip(back.q[1:], back.qd[1:]):
        tick(q, qd)
    noise = np.maximum(np.sqrt(np.mean(np.concatenate(deviations) ** 2, axis=0)), NOISE_FLOOR)
    return np.array(times), np.array(means), np.array(gravity), noise, plant.read().time_s, hold


def _load(tool_file) -> tuple[dict, object, str]:
    from wtp.config import read_toml, resolve_named_file
    from wtp.paths import TOOLS_DIR
    from wtp.model.tool import tool_from_dict

    path = resolve_named_file(tool_file, TOOLS_DIR, "tool")
    raw = read_toml(path)
    return raw, tool_from_dict(raw, str(path)), str(path)


def _check_true_mass(mass_kg: float, scale: float) -> None:
    """A CalibrationError naming --true-mass-scale unless the simulated true tool is one the arm can
    carry: checked before any simulation (a tool above the payload was simulated for the whole
    excitation and only refused when its file was written)."""
    from wtp.model.tool import MIN_MASS_KG, RATED_PAYLOAD_KG

    if not (math.isfinite(scale) and scale > 0):
        raise CalibrationError(f"--true-mass-scale must be a positive number, got {scale!r}")
    true_mass = mass_kg * scale
    if true_mass > RATED_PAYLOAD_KG:
        largest = math.floor(RATED_PAYLOAD_KG / mass_kg * 1e4) / 1e4  # rounded down: it is allowed
        raise CalibrationError(f"--true-mass-scale {as_given(scale)}: the simulated true tool would weigh {true_mass:.4g} "
                               f"kg ({mass_kg:g} kg x {as_given(scale)}), above the LWR 4+'s rated payload of "
                               f"{RATED_PAYLOAD_KG:g} kg; at most {largest:g} for this tool")
    if true_mass < MIN_MASS_KG:
        raise CalibrationError(f"--true-mass-scale {as_given(scale)}: the simulated true tool would weigh {true_mass:.4g} "
                               f"kg ({mass_kg:g} kg x {as_given(scale)}), below the {MIN_MASS_KG:g} kg the sensor resolves")


CALIBRATION_DELAY_TICKS = 10
"""The fixed lag of the dynamic calibration's motion smoother [ticks] (20 ms; from 5 on the estimate no longer
changes: wtp.control.estimation.KalmanMotionEstimator's `delay_ticks`)."""


def calibrate(tool_file: str | Path, *, static: bool = False, seed: int = 0, duration_s: float = 10.0,
              method: str = "ls", true_tool=None, true_mass_scale: float = 1.0,
              excitation_params: ExcitationParams | None = None, static_params: StaticParams | None = None,
              sim_params=None, joint_motion: tuple[np.ndarray, np.ndarray] | None = None,
              drift: bool = True, keep_record: bool = False) -> CalibrationResult:
    """Runs a calibration in the simulated cell and identifies the tool and the sensor's bias.

    Args:
        tool_file: the tool file (path or bare name in tools/): geometry, mount, TCP, grasp and
            the starting guess of the inertial parameters.
        static: static poses (mass, COM, offset; inertia kept from the file) instead of the
            dynamic excitation.
        seed: seed of the simulated sensor and encoder noise (the excitation's design has its own,
            `ExcitationParams.seed`, so that every run drives the same motion).
        duration_s: length of the dynamic excitation [s] (whole base periods).
        method: the dynamic estimate written: "ls" or "tls" (both are computed).
        true_tool: the tool the simulator mounts (default: the file's, mass and inertia scaled by
            `true_mass_scale`).
        excitation_params, static_params: settings (defaults as documented there).
        sim_params: `wtp.cell.sim.SimParams` (default: default sensor and encoders with `seed`).
        joint_motion: (q_ref, qd_ref) per tick, replacing the designed excitation (row 0 the
            resting start): to test what a given motion identifies.
        drift: model the sensor's linear drift (else the offset is constant over the run).
        keep_record: keep the per-tick record in the result.
    """
    from wtp.control.estimation import KalmanMotionEstimator
    from wtp.model.robot import Kinematics
    from wtp.cell.sim import Cell, SimParams
    from wtp.model.tool import with_mass_scaled

    if method not in CALIBRATION_METHODS:
        raise CalibrationError(f"method must be one of {', '.join(CALIBRATION_METHODS)}, got {method!r}")
    started = time.perf_counter()
    raw, file_tool, source = _load(tool_file)
    if true_tool is None:
        _check_true_mass(file_tool.mass_kg, true_mass_scale)
        true_tool = file_tool if true_mass_scale == 1.0 else with_mass_scaled(file_tool, true_mass_scale)
    params = sim_params or SimParams(seed=seed)
    kinematics = Kinematics(file_tool)
    cell = Cell(true_tool, params)
    # offline, so the motion estimate may lag: a fixed-lag smoother is paired with the reading of its instant
    # (record_run). The teach's filter (no lag) lags and attenuates the acceleration: the inertia came out 1-5 %
    # low, beyond its own 3-sigma uncertainty (zoo/spindle Izz 5.28e-3 for 5.57e-3; 5.55e-3 smoothed)
    estimator = KalmanMotionEstimator(kinematics, params.control_dt, params.encoder,
                                      delay_ticks=0 if static else CALIBRATION_DELAY_TICKS)
    wall = {}
    if static:
        sp = static_params or StaticParams()
        t0 = time.perf_counter()
        poses = static_poses(kinematics, file_tool, sp)
        wall["design"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        times, readings, gravity, noise, duration, per_pose = _run_static(cell, estimator, poses, sp, kinematics)
        wall["simulation"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        x, covariance, cond, t_mid, residual = identify_static(times, readings, gravity, noise, per_pose, sp.drift)
        estimate = _static_estimate(x, file_tool, residual, noise, per_pose, sp.drift)
        uncertainty = uncertainty_of(estimate.phi, _pad_covariance(covariance), _kept_inertia_bound(file_tool, x[0]))
        wall["identification"] = time.perf_counter() - t0
        estimates, chosen, excitation, samples, drift_modelled = {"static": estimate}, "static", None, \
            len(poses) * per_pose, sp.drift
        record = None
    else:
        ep = excitation_params or ExcitationParams(duration_s=duration_s)
        t0 = time.perf_counter()
        if joint_motion is None:
            excitation = design_excitation(kinematics, file_tool, ep, params.control_dt,
                                           np.asarray(params.sensor.noise_std))
            q_ref, qd_ref, rest = excitation_reference(excitation, kinematics, ep, params.control_dt)
            what = "the calibration excitation"
        else:
            excitation = None
            q_ref, qd_ref = (np.asarray(v, dtype=float) for v in joint_motion)
            rest = max(1, int(round(ep.rest_s / params.control_dt)))
            what = "the given joint motion"
        wall["design"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        record = record_run(cell, estimator, q_ref, qd_ref, rest, oracle=cell)
        wall["simulation"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        estimates, covariance, cond, noise, t_mid = identify_dynamic(record, drift, what, file_tool.mass_kg)
        uncertainty = uncertainty_of(estimates["ls"].phi, covariance, None)
        if method == "tls":  # the LS covariance does not bound TLS: |tls - ls| is added (widened_for_tls)
            uncertainty = widened_for_tls(uncertainty, estimates["tls"].phi, estimates["ls"].phi)
        wall["identification"] = time.perf_counter() - t0
        chosen, poses, duration, samples, drift_modelled = method, None, record.duration_s, \
            int(record.usable.sum()), drift
    wall["total"] = time.perf_counter() - started
    return CalibrationResult(
        source=source, raw_file=raw, file_tool=file_tool, true_tool=true_tool, static=static, method=chosen,
        estimates=estimates, covariance=covariance, uncertainty=uncertainty, conditioning=cond,
        noise_std=noise, t_mid_s=float(t_mid), true_bias=cell.sensor.bias_at(t_mid),
        true_drift=np.array(params.sensor.drift_per_s), excitation=excitation, poses=poses,
        duration_s=float(duration), samples=int(samples), wall_s=wall, drift_modelled=drift_modelled,
        record=record if keep_record else None)


def _pad_covariance(covariance: np.ndarray) -> np.ndarray:
    """A static covariance of [m, m c, ...] placed in the phi layout (inertia rows zero)."""
    out = np.zeros((10, 10))
    out[:4, :4] = covariance[:4, :4]
    return out


def _kept_inertia_bound(file_tool, mass_kg: float) -> np.ndarray:
    """The bound [kg m^2] (6,) beside the inertia a static calibration keeps from the file: the file's, plus the
    inertia about the COM times the relative mass error the poses found (a tool 40 % heavier than its file, of the
    same shape, has a 40 % larger inertia: the file's bound alone was 2.8-3.7x short of the truth, probe 9)."""
    I = file_tool.inertia_com_sensor_kgm2
    entries = np.abs(np.array([I[0, 0], I[0, 1], I[0, 2], I[1, 1], I[1, 2], I[2, 2]]))
    return np.asarray(file_tool.uncertainty.inertia_kgm2, dtype=float) + abs(mass_kg / file_tool.mass_kg - 1.0) * entries


def _static_estimate(x: np.ndarray, file_tool, residual: np.ndarray, noise: np.ndarray, per_pose: int,
                     drift: bool) -> ParameterEstimate:
    """phi from the static m, m c and the file's inertia about the COM (tool frame, rotated to sensor axes)."""
    from wtp.control.compensation import inertial_vector_from_parameters

    m = float(x[0])
    if not m > 0:
        raise CalibrationError(f"the static poses give a non-positive mass ({m:.4g} kg)")
    c = np.asarray(x[1:4]) / m
    phi = inertial_vector_from_parameters(m, c, file_tool.inertia_com_sensor_kgm2)
    residual_rms = np.sqrt(np.mean((residual * noise / math.sqrt(per_pose)) ** 2, axis=0))
    return ParameterEstimate(method="static", phi=frozen_array(phi), offset=frozen_array(x[4:10]),
                             drift=frozen_array(x[10:16] if drift else np.zeros(6)), raw_phi=frozen_array(phi),
                             problems=(), residual_rms=frozen_array(residual_rms))
