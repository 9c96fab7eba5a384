"""The one error family of wtp: every error wtp raises on purpose is a WtpError, which the CLI turns into one line.

A foundation module (no imports). Two errors also derive from the built-in error a caller
would expect (ProgramError is a ValueError, NumericalError a FloatingPointError), so that
code catching those keeps working.
"""


class WtpError(Exception):
    """Base of every error wtp raises on purpose (bad input, unmet precondition)."""


class ConfigError(WtpError):
    """A configuration file (tool, program, settings) is missing, malformed or non-physical.

    The message names the file, the key and what is wrong, on one line.
    """

    def __init__(self, path: object, key: str, problem: str):
        self.path = str(path)
        self.key = key
        self.problem = problem
        super().__init__(f"{self.path}: {key}: {problem}" if key else f"{self.path}: {problem}")


class ProgramError(WtpError, ValueError):
    """Taught data that does not make a program: arrays that do not fit, times that do not increase, a bad pose."""


class EstimationError(WtpError):
    """Bad motion-estimator settings or inputs of the wrong shape."""


class CompensationError(WtpError):
    """Bad compensation parameters, or a compensator used before it was zeroed."""


class NumericalError(WtpError, FloatingPointError):
    """A computation broke down numerically (e.g. the inversion's damped normal matrix is not positive definite)."""


class RecordingError(WtpError):
    """A recording cannot be written or read; the message names the file."""

    def __init__(self, path: object, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class CalibrationError(WtpError):
    """The calibration cannot be done as asked: a non-exciting motion, bad settings, an unusable record."""


class Interrupted(WtpError):
    """A run was ended by a signal (Ctrl-C, SIGTERM, SIGHUP: wtp.signals); what it wrote is complete.

    The CLI exits with 128 + the signal's number: 130 for Ctrl-C (SIGINT, 2), 143 for SIGTERM, 129 for SIGHUP.
    """

    def __init__(self, message: str, signum: int = 2):
        super().__init__(message)
        self.signum = int(signum)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class SimulationDiverged(WtpError):
    """The physics blew up (MuJoCo reset its state: time ran backwards, or a bad-state warning was raised)."""
