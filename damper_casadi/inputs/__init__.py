"""Inputs that drive the models: laps (logged or simulated from a track map) and roads.

Numeric only (NumPy/SciPy); no CasADi.
"""

from damper_casadi.inputs.lap import G0, Lap
from damper_casadi.inputs.lapsim import CarLimits, LapSimResult, default_lap, simulate_lap, smooth_path
from damper_casadi.inputs.tracks import Track, load_fssim_yaml, load_track, load_tumftm_csv, load_xy_csv

__all__ = [
    "G0",
    "CarLimits",
    "Lap",
    "LapSimResult",
    "Track",
    "default_lap",
    "load_fssim_yaml",
    "load_track",
    "load_tumftm_csv",
    "load_xy_csv",
    "simulate_lap",
    "smooth_path",
]
