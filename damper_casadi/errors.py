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


class StepError(DamperCasadiError):
    """A fixed integration step misrepresents the dynamics (unstable, too slow for a mode, or
    inaccurate against half the step).

    Parameters
    ----------
    message : str
        The one-line error.
    dt : float
        The step that failed [s].
    short : str
        What failed, as a clause that follows "radau2 at 5 ms" (e.g. "is 0.14 % from half the
        step on the lap's first 1 s"): the line printed when the step is halved instead.
    """

    def __init__(self, message: str, dt: float = float("nan"), short: str = ""):
        super().__init__(message)
        self.dt = float(dt)
        self.short = short or "fails its check"
