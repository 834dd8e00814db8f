"""Objective terms: what a fit measures, evaluated at every sample inside the NLP.

A term is a frozen dataclass registered by its ``kind``. Bound to a problem
(:meth:`Term.bind`) it gives, at every sample ``i`` of the lap, a small vector of smooth
contributions ``c_i(x_i, u_i, p, d_i)`` of the state, the inputs, the parameters and
per-sample data ``d_i`` that the term prepares from the lap (demand weights, quasi-static
loads); the sums ``S = sum_i c_i`` give the term's value (``sqrt(S)``, ``sqrt(S/N)``,
``S/sum w``). CasADi differentiates through all of it, so the gradient is exact.

Kinds (problem files: ``[objective] kind = "grip"``, or
``terms = [{ kind = "grip", weight = 1.0 }, { kind = "comfort", weight = 0.2 }]``):

``load_transfer``
    the thesis's objective, ``||dW|| = sqrt(sum dW_i^2)`` [N] (Eq. 4.11), least squares.
``sum_of_squares`` (``output = NAME``)
    ``sqrt(sum y_i^2)`` of any model output, least squares (``[objective] output = NAME``).
``axle_load_transfer`` (``axle = "both" | "front" | "rear"``)
    the same on the model's ``dW_front`` and ``dW_rear`` outputs [N].
``grip``
    the lateral grip capacity [g], maximised: see :class:`Grip`.
``road_holding``
    RMS dynamic tyre load [N]: each tyre's load minus the quasi-static load that the lap's
    accelerations alone would give, least squares.
``comfort``
    RMS vertical acceleration of the body at a point (``point = "cg"``, or ``x``/``y`` from
    the CG) [m/s^2], least squares; ``weighting = "wk" | "wd"`` makes it ISO 2631-1's
    frequency-weighted ``a_w`` (the weighting filter's states integrated with the car).
``vdv``
    ISO 2631-1's vibration dose value ``(sum a_w^4 dt)^(1/4)`` [m/s^1.75] at a point
    (``weighting`` default ``"wk"``), the measure for shocks.
``travel`` (``measure = "rms" | "peak"``)
    RMS (least squares) or smooth peak (a 16-norm) of every spring's deflection from
    static [m].
:class:`CallableTerm` (Python only)
    your own function of named outputs.

Combining terms: one term alone is minimised in its own form (a least-squares term as
``S``, the thesis's ``sum dW^2``, so its optimum is exactly the thesis's); several are
combined as ``J = sum_t w_t s_t v_t / |v_t(start)|`` with ``s_t = +1`` for a term to
minimise and ``-1`` for one to maximise: each term's natural scale is its own value at the
problem's start, so equal weights mean that a 1 % improvement of either counts the same.

Terms whose data depend on the static equilibrium (grip's axle shares, road holding's
quasi-static loads, travel's static deflections) prepare it at the problem's start values
and refuse free parameters that would move it (anything but damper-law parameters and
inertances), rather than silently measuring against a stale reference.

Where things are: ``base.py`` (registry, binding, least-squares terms, combining, the
problem-file reader), ``grip.py`` (the tyre peak and grip), ``ride.py`` (road holding, comfort,
travel). A new family is one module here that decorates its terms with :func:`register`.
"""

from damper_casadi.fit.objectives.base import (
    TERM_KINDS,
    AxleLoadTransfer,
    BoundObjective,
    BoundTerm,
    CallableTerm,
    LoadTransfer,
    Objective,
    ObjectiveError,
    SampleContext,
    SumOfSquares,
    Term,
    parse_objective,
    register,
    term_from_dict,
)
from damper_casadi.fit.objectives.grip import Grip, TyrePeak, bundled_tyres, smooth_min, tyre_model
from damper_casadi.fit.objectives.ride import Comfort, RoadHolding, Travel, VibrationDose

__all__ = [
    "TERM_KINDS", "AxleLoadTransfer", "BoundObjective", "BoundTerm", "CallableTerm", "Comfort", "Grip",
    "LoadTransfer", "Objective", "ObjectiveError", "RoadHolding", "SampleContext", "SumOfSquares", "Term",
    "Travel", "TyrePeak", "VibrationDose", "bundled_tyres", "parse_objective", "register", "smooth_min", "term_from_dict",
    "tyre_model",
]
