"""What a calibration found, as lines for the terminal (and the head of the written tool file)."""

from __future__ import annotations

import numpy as np

from wtp.calibration.identification import AXIS_NAMES, UNCERTAINTY_SIGMAS
from wtp.calibration.session import CalibrationResult

__all__ = ["report_lines", "summary_lines"]

def summary_lines(result: CalibrationResult) -> list[str]:
    c = result.conditioning
    if result.static:
        what = (f"static: {len(result.poses)} poses (inertia kept from the input file), "
                f"{result.duration_s:.1f} s simulated")
    else:
        ex = result.excitation
        what = ("dynamic: given joint motion" if ex is None else
                f"dynamic: Fourier excitation, {ex.a.shape[1]} harmonics of {1 / ex.period_s:.3f} Hz, "
                f"{ex.periods} period(s) of {ex.period_s:.1f} s" + (
                    "" if ex.home_tcp_height_m is None else
                    f", about home's orientation with the TCP lifted (at home it is {ex.home_tcp_height_m:.3f} m "
                    f"above the table)")) + f", {result.duration_s:.1f} s simulated"
    offset = "offset + linear drift" if result.drift_modelled else "constant offset (no drift term)"
    return [what + f", {result.samples} sensor samples, {offset}",
            f"estimate written: {result.method}; uncertainty: {UNCERTAINTY_SIGMAS:g} sigma of the LS covariance"
            + (" plus |tls - ls| per parameter (the LS covariance does not bound TLS)" if result.method == "tls" else "")
            + ("; inertia: the file's bound plus its inertia times the relative mass error found" if result.static
               else ""),
            f"condition number {c.condition_number:.1f}, rank {c.rank}/{len(c.names)} (tolerance "
            f"{c.tolerance:g} x the largest singular value)"]


def report_lines(result: CalibrationResult) -> list[str]:
    """Human-readable report: conditioning, estimates vs the file (and the simulated truth), timing."""
    c = result.conditioning
    lines = [f"wtp calibrate {result.source}"] + [f"  {line}" for line in summary_lines(result)]
    lines.append("  smallest singular values of the whitened, column-scaled regressor (and their direction):")
    lines += [f"    {text}" for text in c.smallest]
    file_tool, true_tool = result.file_tool, result.true_tool
    true_differs = true_tool is not file_tool
    columns = ["file"] + (["simulated true"] if true_differs else []) + list(result.estimates)

    def quantities(mass, com, inertia):
        I = inertia
        return [mass, *(com * 1e3), I[0, 0], I[0, 1], I[0, 2], I[1, 1], I[1, 2], I[2, 2]]

    rows = {"file": quantities(file_tool.mass_kg, np.asarray(file_tool.com_sensor_m),
                               np.asarray(file_tool.inertia_com_sensor_kgm2))}
    if true_differs:
        rows["simulated true"] = quantities(true_tool.mass_kg, np.asarray(true_tool.com_sensor_m),
                                            np.asarray(true_tool.inertia_com_sensor_kgm2))
    for name, est in result.estimates.items():
        rows[name] = quantities(est.mass_kg, est.com_sensor_m, est.inertia_com_sensor_kgm2)
    labels = ["mass [kg]", "com x [mm]", "com y [mm]", "com z [mm]", "Ixx [kg m^2]", "Ixy", "Ixz", "Iyy", "Iyz", "Izz"]
    lines.append("  estimate vs the file (sensor axes; inertia about the COM):")
    lines.append("    " + f"{'':14s}" + "".join(f"{col:>16s}" for col in columns))
    for i, label in enumerate(labels):
        fmt = "{:16.4f}" if i < 4 else "{:16.3e}"
        lines.append("    " + f"{label:14s}" + "".join(fmt.format(rows[col][i]) for col in columns))
    if result.static:
        lines.append("    (static: the inertia is the file's)")
    lines.append("  sensor offset at mid-run [N, N m]" + (" and drift [N/s, N m/s]" if result.drift_modelled else ""))
    lines.append("    " + f"{'':14s}" + "".join(f"{a:>10s}" for a in AXIS_NAMES))
    lines.append("    " + f"{'simulated':14s}" + "".join(f"{v:10.4f}" for v in result.true_bias))
    for name, est in result.estimates.items():
        lines.append("    " + f"{name:14s}" + "".join(f"{v:10.4f}" for v in est.offset))
    if result.drift_modelled:
        lines.append("    " + f"{'drift sim.':14s}" + "".join(f"{v:10.2e}" for v in result.true_drift))
        for name, est in result.estimates.items():
            lines.append("    " + f"{'drift ' + name:14s}" + "".join(f"{v:10.2e}" for v in est.drift))
    for name, est in result.estimates.items():
        state = ("physically consistent as estimated" if not est.problems else
                 "projected onto the physically consistent set (" + "; ".join(est.problems) + ")")
        lines.append(f"  {name}: {state}; residual RMS " + ", ".join(f"{v:.3g}" for v in est.residual_rms)
                     + (f"; {est.note}" if est.note else ""))
    u = result.uncertainty
    sigmas = f"{UNCERTAINTY_SIGMAS:g} sigma" + (" + |tls - ls|" if result.method == "tls" else "")
    lines.append(f"  uncertainty ({sigmas}): mass {u.mass_kg:.2g} kg, COM "
                 + ", ".join(f"{v * 1e3:.2g}" for v in u.com_m) + " mm, inertia "
                 + ", ".join(f"{v:.2g}" for v in u.inertia_kgm2) + " kg m^2"
                 + (" (the file's, plus its inertia times the relative mass error found)" if result.static else ""))
    w = result.wall_s
    lines.append(f"  wall time {w['total']:.1f} s (design {w['design']:.1f} s, simulation {w['simulation']:.1f} s, "
                 f"identification {w['identification']:.1f} s)")
    return lines
