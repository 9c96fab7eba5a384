"""The one error family of wtp: the CLI turns a WtpError into a one-line message."""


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


class SafetyStop(WtpError):
    """A safety limit was hit or a sensor fault was seen; the arm holds its pose."""


class RecordingError(WtpError):
    """A recording cannot be written or read; the message names the file."""

    def __init__(self, path: object, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class CalibrationError(WtpError):
    """The calibration cannot be done as asked: a non-exciting motion, bad settings, an unusable record."""
