"""Emission layer: SymPy equations of motion -> CasADi functions."""

from damper_casadi.emit.convert import SUPPORTED, matrix_to_casadi, to_casadi
from damper_casadi.emit.dynamics import Dynamics, emit

__all__ = ["SUPPORTED", "Dynamics", "emit", "matrix_to_casadi", "to_casadi"]
