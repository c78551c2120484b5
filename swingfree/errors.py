"""Exceptions of swingfree: every user-facing failure is one of these."""


class SwingfreeError(Exception):
    """Base class: a clear message, no traceback needed at the command line."""


class ParameterError(SwingfreeError, ValueError):
    """A physical parameter is out of its allowed range."""


class ProblemError(SwingfreeError, ValueError):
    """A problem (scenario) file or dictionary is malformed; the message names the field."""


class UnreachableError(SwingfreeError, ValueError):
    """A target point lies outside the manipulator's workspace."""


class TrajectoryError(SwingfreeError, ValueError):
    """A trajectory (e.g. a CSV of samples) is malformed."""


class SimulationError(SwingfreeError, RuntimeError):
    """The integrator failed."""
