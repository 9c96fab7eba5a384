"""Identify the joint servo's response from an experiment on the cell (`wtp.control.servo_model`).

The experiment: from rest at a configuration, every joint follows a small multisine reference
(0.7-31 Hz, a few mrad, faded in) while the encoders are read; the model is then fitted to the
measured positions (`identify_servo`). This is what an integrator would run on a real arm
before teaching; `python -m wtp.calibration.servo` writes robots/lwr4plus/servo.toml.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from wtp.cell.plant import Reference
from wtp.control.servo_model import SERVO_MODEL_FILE, ServoModel, identify_servo
from wtp.files import write_text_atomic

EXCITATION_HZ = (0.7, 1.3, 2.9, 4.1, 6.7, 9.3, 13.1, 17.9, 23.3, 31.1)


def servo_excitation(q0: np.ndarray, dt: float, duration_s: float = 3.0, amplitude_rad: float = 0.004,
                     seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(q_ref, qd_ref) per tick [rad, rad/s]: a multisine about q0 on every joint, faded in over 0.3 s."""
    rng = np.random.default_rng(seed)
    freqs = np.array(EXCITATION_HZ)
    amp = amplitude_rad / (1.0 + freqs / 5.0)
    t = np.arange(int(round(duration_s / dt))) * dt
    ramp = np.minimum(t / 0.3, 1.0) ** 3
    dramp = np.where(t < 0.3, 3.0 * np.minimum(t / 0.3, 1.0) ** 2 / 0.3, 0.0)
    q_ref, qd_ref = np.zeros((t.size, len(q0))), np.zeros((t.size, len(q0)))
    for j in range(len(q0)):
        arg = 2 * np.pi * freqs[None, :] * t[:, None] + rng.uniform(0, 2 * np.pi, freqs.size)
        wave = (amp * np.sin(arg)).sum(1)
        q_ref[:, j] = q0[j] + ramp * wave
        qd_ref[:, j] = ramp * (amp * 2 * np.pi * freqs * np.cos(arg)).sum(1) + dramp * wave
    return q_ref, qd_ref


def identify_cell_servo(plant, q0: np.ndarray, duration_s: float = 3.0,
                        seed: int = 0) -> tuple[ServoModel, float]:
    """Run the excitation about q0 [rad] on a `wtp.cell.plant.Plant` and fit the servo model; returns it and the
    RMS residual [rad]."""
    q0 = np.asarray(q0, dtype=float)
    dt = plant.control_dt
    q_ref, qd_ref = servo_excitation(q0, dt, duration_s, seed=seed)
    plant.reset(q0)
    q_measured = np.zeros_like(q_ref)
    q_measured[0] = plant.read().q
    for k in range(1, q_ref.shape[0]):
        plant.write(Reference(q_ref[k], qd_ref[k]))
        plant.advance()
        q_measured[k] = plant.read().q
    return identify_servo(dt, q_ref, qd_ref, q_measured)


def main(out: Path = SERVO_MODEL_FILE) -> None:
    from wtp.cell.sim import Cell, SimParams
    from wtp.model.tool import load_tool

    cell = Cell(load_tool("gripper"), SimParams(seed=3))
    model, residual = identify_cell_servo(cell, cell.home)
    write_text_atomic(out, (
        "# The joint position servo of the simulated LWR 4+, identified from data (wtp/calibration/servo.py:\n"
        "# a multisine reference on every joint, the encoders' positions fitted by least squares).\n"
        f"natural_hz = {model.natural_hz:.4f}\ndamping_ratio = {model.damping_ratio:.5f}\n"
        f'identified = "gripper, seed 3, 3 s multisine 0.7-31 Hz; RMS position residual {residual:.2e} rad"\n'))
    print(f"{out}: {model} (residual {residual:.2e} rad)")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else SERVO_MODEL_FILE)
