"""What an export reads: DIR/trajectory.json (the replay's re-timed trajectory) and DIR/program.json (the poses)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from wtp.errors import WtpError
from wtp.files import file_problem
from wtp.model.robot import JointLimits
from wtp.replay.trajectory import check_taught_poses
from wtp.replay.trajectory_file import TrajectoryFile, arm_limits, read_trajectory_file
from wtp.teach.outputs import check_same_run, no_session_folder
from wtp.teach.program import SignificantPose, load_program


@dataclass(frozen=True)
class ExportSource(TrajectoryFile):
    """A replayed program, ready to export: the checked trajectory.json (`TrajectoryFile`'s attributes), and

    Attributes:
        directory: the teach/replay folder.
        poses: the significant poses of program.json (kind "stop" or "via", label or None).
        limits: the arm's own joint limits (the MJCF model's, not scaled by the replay's speed).
    """

    directory: Path
    poses: tuple[SignificantPose, ...]
    limits: JointLimits

    @property
    def time_s(self) -> np.ndarray:
        """(N,) sample times [s] from the program's start."""
        return np.arange(len(self.q)) * self.dt_s


def load_export_source(directory: Path) -> ExportSource:
    """Read and check DIR/trajectory.json and DIR/program.json; a WtpError says which command to run first."""
    directory = Path(directory)
    if not directory.is_dir():
        raise no_session_folder(directory, f"run `wtp teach PROGRAM --out {directory}` and `wtp replay {directory}` "
                                           f"first")
    program_path, trajectory_path = directory / "program.json", directory / "trajectory.json"
    if (problem := file_problem(program_path)) not in (None, "missing"):
        raise WtpError(f"{program_path}: {problem}")
    if problem == "missing":
        raise WtpError(f"{directory}: no program.json: nothing was taught here (run `wtp teach PROGRAM --out "
                       f"{directory}`, then `wtp replay {directory}`)")
    if (problem := file_problem(trajectory_path)) not in (None, "missing"):
        raise WtpError(f"{trajectory_path}: {problem}")
    if problem == "missing":
        raise WtpError(f"{directory}: no trajectory.json: the program was not replayed (run `wtp replay {directory}` "
                       "first)")
    program = load_program(program_path)
    if len(program.poses) < 2:  # the arm rested where it started: a trajectory of one sample moves nowhere
        raise WtpError(f"{program_path}: {len(program.poses)} significant pose taught: an exported program moves "
                       f"through two or more (teach again with a move, or a mark where it should go)")
    # as the report: a trajectory.json of another session's replay (a copied folder, a teach --force since)
    check_same_run(directory, ("program.json", "trajectory.json"), advice=f"run `wtp replay {directory}` again")
    trajectory = read_trajectory_file(trajectory_path, len(program.poses), min_samples=2)
    limits = arm_limits()
    check_taught_poses(program.poses, limits, program_path)  # a KRL .dat carries them to the cell
    return ExportSource(**{f.name: getattr(trajectory, f.name) for f in fields(TrajectoryFile)}, directory=directory,
                        poses=tuple(program.poses), limits=limits)
