"""wtp.replay.reachability: the compiled TOPP-RA passes give toppra's own path velocities.

The oracle is toppra 0.6's `TOPPRA.compute_parameterization` (seidel) on the same segment, grid
and constraints; random segments (seeded), stops and vias, velocity and acceleration limits,
a path speed cap and torque limits.
"""

import numpy as np
import pytest

from wtp.errors import WtpError
from wtp.model.robot import Kinematics
from wtp.replay import toppra_timing
from wtp.replay.path import joint_path
from wtp.replay.reachability import passes, stage_data
from wtp.replay.trajectory import TorqueModel


@pytest.fixture(scope="module")
def kin(cylinder):
    return Kinematics(cylinder)


def toppra_velocities(seg, grid, constraints):
    import toppra.algorithm as talgo

    algorithm = talgo.TOPPRA(constraints, seg, gridpoints=grid, solver_wrapper="seidel")
    algorithm.compute_parameterization(0.0, 0.0)
    assert algorithm.problem_data.return_code == talgo.ParameterizationReturnCode.Ok
    return np.asarray(algorithm.problem_data.sd_vec, float)


def compiled_velocities(seg, grid, constraints):
    status, xs, _ = passes(*stage_data(constraints, seg, grid), np.diff(grid), 0.0)
    assert status == 1
    return np.sqrt(xs)


@pytest.mark.parametrize("seed", range(6))
def test_compiled_passes_equal_toppra(kin, seed):
    """Path velocities equal toppra's to 1e-9 rad/s on every grid point of random segments
    (far and close poses, every kind of constraint the timing uses)."""
    rng = np.random.default_rng(70 + seed)
    lim = kin.limits
    n = int(rng.integers(3, 9))
    spread = 0.6 if seed % 2 == 0 else 0.08
    Q = [rng.uniform(0.5 * lim.position_lower, 0.5 * lim.position_upper)]
    for _ in range(n - 1):
        Q.append(np.clip(Q[-1] + rng.uniform(-spread, spread, 7) * (1 + 4 * (seed % 2 == 0)),
                         0.6 * lim.position_lower, 0.6 * lim.position_upper))
    kinds = ["stop"] + ["via"] * (n - 2) + ["stop"]
    path = joint_path(np.array(Q), kinds)
    seg = path.segments[0]
    grid, _ = toppra_timing._segment_grid(seg, toppra_timing.GRID_STEP_RAD)
    scale = rng.uniform(0.3, 1.0)
    torque = TorqueModel(kin) if seed in (2, 3) else None
    tlim = None if torque is None else np.asarray(torque.torque_limits) * 0.6
    constraints = toppra_timing._toppra_constraints(lim.velocity * scale, lim.acceleration * scale ** 2, torque, tlim)
    if seed in (4, 5):
        cap = np.full(len(grid), np.inf)
        cap[len(grid) // 3: len(grid) // 2] = 0.3
        constraints.append(toppra_timing._path_speed_cap(cap))
    expected = toppra_velocities(seg, grid, constraints)
    np.testing.assert_allclose(compiled_velocities(seg, grid, constraints), expected, rtol=0, atol=1e-9)


def test_infeasible_segment_is_a_clear_error(kin):
    """Torque limits below gravity: no timing exists, a WtpError naming the poses (not a NaN trajectory)."""
    lim = kin.limits
    Q = np.array([kin.home, kin.home + 0.3])
    path = joint_path(Q, ["stop", "stop"], lim)
    seg = path.segments[0]
    grid, _ = toppra_timing._segment_grid(seg, toppra_timing.GRID_STEP_RAD)
    torque = TorqueModel(kin, np.full(7, 1e-3))
    constraints = toppra_timing._toppra_constraints(lim.velocity, lim.acceleration, torque, np.full(7, 1e-3))
    with pytest.raises(WtpError, match="between pose 0 and pose 1"):
        toppra_timing._toppra_solve(seg, grid, constraints, True)
