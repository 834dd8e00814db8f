"""Numerical analyses of linearised models: ``modes.py`` (natural frequencies, mode shapes and their
labels), ``linear.py`` (state space about the static equilibrium), ``rootlocus.py`` (poles against a
damping gain, thesis section 4.6), ``random_road.py`` (RMS responses to an ISO 8608 road by
Lyapunov, frequency responses, the optimal damping of a quarter car) and ``plots.py``."""

from damper_casadi.analysis.modes import ModalResult, Mode, label_mode, modal_analysis, normalise_shape

__all__ = ["ModalResult", "Mode", "label_mode", "modal_analysis", "normalise_shape"]
