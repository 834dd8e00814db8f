"""Numerical analyses of linearised models: modes (root locus and RMS to follow)."""

from damper_casadi.analysis.modes import ModalResult, Mode, label_mode, modal_analysis, normalise_shape

__all__ = ["ModalResult", "Mode", "label_mode", "modal_analysis", "normalise_shape"]
