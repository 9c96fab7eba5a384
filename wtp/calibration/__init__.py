"""Calibration: the tool's inertial parameters and the sensor offset, identified from a run in the simulated cell.

Modules, in the order of the data: excitation (the motion: Fourier excitation or static poses)
-> session (drive it in the cell, record; `calibrate`) -> identification (stacked regressor,
conditioning, LS / TLS, results) with consistency (physically consistent parameters) ->
toolfile (the identified tool file, tomli-w) and summary (the report's lines); the CLI glue is
wtp.cli.calibrate.

`calibrate(tool_file)` mounts the tool in the simulated cell, drives the arm, records the F/T
sensor and the Kalman estimate of the sensor frame's motion every tick, and estimates the ten
inertial parameters phi of eq. (6) together with the sensor's offset (and its thermal drift).
`write_tool_file` writes the estimate as a tool file (format 1, tools/README.md) whose
`[uncertainty]` feeds the adaptive threshold of eq. (11). The CLI is `wtp calibrate`.

Excitation (`design_excitation`). A finite Fourier series per joint about `home`
(Swevers et al.): q_j(t) = home_j + sum_l a_jl sin(l w t) + b_jl cos(l w t), l = 1..L, with
w = 2 pi f (default f = 0.1 Hz, L = 5 harmonics: 0.1-0.5 Hz). Per joint, sum_l l a_jl = 0 and
sum_l l^2 b_jl = 0, so that the series starts and ends every period at rest (qd = qdd = 0): the
arm gets there from `home` by a Ruckig `soft_start`, and back afterwards. Each joint's
coefficients are scaled to the largest amplitude that keeps it inside its position limits
(minus `position_margin_rad`), `max_amplitude_rad`, and `limit_fraction` of its velocity and
acceleration limits, checked on the samples at dt; where the TCP would dip within
`min_tcp_height_m` of the table, the amplitudes of joints 2-4 are shrunk until it does not (a long
tool whose TCP hangs so low at home that no candidate clears it is excited about home's orientation with the
TCP lifted to `min_tcp_height_m` + 0.1 m instead, `excitation.lifted_center`; the soft start takes it there). The
coefficients' shape is chosen by a seeded random search followed by a (1+1) hill climb that
minimises the condition number of the stacked, whitened and column-scaled regressor below,
evaluated on the commanded motion of one period (~1-2 s of design).

The stacked model (signs as in wtp.control.compensation and wtp.cell.sensor). Each sensor sample k gives
six rows of

    reading_k = -V(a_k, alpha_k, omega_k, g_k) phi + offset + drift (t_k - t_mid) + noise_k,

V the 6x10 regressor of eq. (7) (`wtp.control.compensation.regressor`), a_k, alpha_k, omega_k, g_k the
Kalman estimate from the MEASURED joint positions (the servo lags its reference), a fixed-lag smoother
(`session.CALIBRATION_DELAY_TICKS`, 20 ms) paired with the reading of its instant: offline, nothing needs
the estimate at once, and the teach's lag-free filter attenuates the acceleration (inertia 1-5 % low), offset (6,)
[N, N m] the sensor's bias at mid-run and drift (6,) [N/s, N m/s] its linear thermal drift
(`drift=False` drops it: then keep runs short). Stacked: y = A x, A = [-V, I, (t - t_mid) I],
x = [phi, offset, drift] (22 unknowns, or 16 without drift). Rows are whitened by the
sensor's per-axis noise, estimated from the readings of the rest before the motion; the columns
are scaled to unit norm (D) for everything that concerns conditioning.

Identifiability. The numerical rank of the whitened, column-scaled A is the number of its
singular values above `RANK_TOLERANCE` times the largest; below full rank, the run is rejected
with a `CalibrationError` naming the parameters that the right singular vectors of the small
singular values (the null space) involve. The condition number (largest / smallest singular
value) and the smallest singular values with their parameter combinations are reported.

Estimators.
- Least squares (LS): x = argmin |W (A x - y)|, via the SVD of the scaled A; covariance
  C = s^2 (A^T W^2 A)^-1 with s^2 the residual variance per degree of freedom, inflated by the
  residuals' lag-one autocorrelation (the Kalman errors are coloured, so consecutive rows are
  not independent); `[uncertainty]` is 3 sigma of C.
- Total least squares (TLS, Kubus, Kroeger and Wahl): errors in V as well as in the readings.
  The offset and drift columns are exact, so it is the mixed LS-TLS problem (Van Huffel and
  Vandewalle): the exact columns are projected out, TLS is solved on the unit-norm-scaled
  [A_V, y] (the right singular vector of its smallest singular value), then offset and drift
  follow by LS. TLS has no covariance of its own and may sit many LS sigmas from LS (a 0.1 kg tool: its
  mass 6-7 g off, 6-7x the 1 g bound): written, its `[uncertainty]` is 3 sigma of C plus |TLS - LS| per
  parameter, which covers it wherever LS's bound covers the truth.
- Physical consistency: mass > 0, inertia about the COM positive definite and satisfying the
  triangle inequality. An estimate that is not is projected: the constrained fit minimises
  |R (x(theta) - x_hat)| (R: the Cholesky factor of the whitened A^T A, so that for LS this IS
  the constrained least-squares fit) over theta = (log m, c, L, offset, drift), the inertia
  about the COM being tr(S) E - S with S = L L^T the COM's second moment of mass, which is
  SPD and satisfies the triangle inequality by construction (scipy.optimize.least_squares).

Static (`static=True`). The arm holds `static_poses` (>= 6, chosen greedily for a well
conditioned static regressor among wrist orientations), the readings of each hold are
averaged, and m, m c, offset (and drift) follow by LS on the gravity-only rows
reading = -V(0, 0, 0, g) phi + offset + drift (t - t_mid). The inertia is kept from the file; its bound
is the file's plus that inertia times the relative mass error the poses found (a tool found 40 % heavier than its
file is, for the same shape, 40 % more inert).
"""
