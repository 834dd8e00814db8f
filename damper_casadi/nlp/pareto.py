"""Moved to ``damper_casadi.studies.pareto`` (this path works, with a DeprecationWarning, until after 0.2)."""

from damper_casadi._moved import moved

moved(__name__, "damper_casadi.studies.pareto")
