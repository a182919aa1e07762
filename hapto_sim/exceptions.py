"""Exceptions raised by hapto_sim.

Every expected failure derives from :class:`HaptoSimError`, so that the CLI can turn it into one
clear line and an exit code instead of a traceback.
"""


class HaptoSimError(Exception):
    """Root of every error hapto_sim raises on purpose."""


class InvalidParameter(HaptoSimError, ValueError):
    """A physical parameter or gain is out of its valid range (negative mass, NaN gain, ...)."""


class InvalidInput(HaptoSimError, ValueError):
    """A command-line value, file or other user input is malformed."""


class UnstableGains(HaptoSimError):
    """Controller gains give a locally unstable equilibrium."""


class SimulationDiverged(HaptoSimError, FloatingPointError):
    """A model produced a NaN or an unbounded state."""
