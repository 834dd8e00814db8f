"""Bundled problem files (thesis section 5), installed as ``damper_casadi.problems``."""
