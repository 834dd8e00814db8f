"""Exceptions raised by damper_casadi.

Every error a user can cause by their input derives from :class:`DamperCasadiError`,
so scripts and the command line can catch one class and report the message.
"""

from __future__ import annotations


class DamperCasadiError(Exception):
    """Base class of all errors raised for bad input or failed work."""


class TopologyError(DamperCasadiError):
    """A topology is malformed; the message lists every problem found, in one line.

    Parameters
    ----------
    topology_name : str
    problems : list of str
        Every problem found, one sentence each.
    """

    def __init__(self, topology_name: str, problems: list[str]):
        self.topology_name = topology_name
        self.problems = list(problems)
        n = len(self.problems)
        # one line, as every error a user can cause (the problems joined by "; ")
        super().__init__(
            f"topology '{topology_name}' has {n} problem{'s' if n != 1 else ''}: " + "; ".join(self.problems)
        )


class ParameterError(DamperCasadiError):
    """A parameter file or value is missing, unknown, badly united or non-physical."""


class EmissionError(DamperCasadiError):
    """A SymPy expression cannot be converted to CasADi."""


class UnknownNameError(DamperCasadiError):
    """A model, parameter set or problem name is not known."""


class AnalysisError(DamperCasadiError):
    """A numerical analysis cannot be carried out on the given model."""


class InputDataError(DamperCasadiError):
    """A lap, log, track map or road description is missing data or malformed."""


class CodegenError(DamperCasadiError):
    """Generated C cannot be written, compiled, loaded or does not match CasADi."""
