"""Topology search: which strut network (and whole-car device) is best for this car and lap.

Two stages (see ``damper-casadi search``):

1. **Linear screen.** Every candidate's free values (its dampers' slopes with the linear law,
   inertances, extra springs, anti-roll bars) minimise a random-road measure of the linearised
   car: RMS body acceleration (``comfort``), RMS dynamic tyre load (``road_holding``) or RMS
   suspension travel (``travel``), averaged as mean squares over the tyres or static springs.
   The measure is ``tr(C P C')`` with ``A P + P A' + W G G' = 0`` (the road model of
   :mod:`damper_casadi.analysis.random_road`), its gradient exact by the adjoint Lyapunov
   equation (``A' Q + Q A + C'C = 0``, ``dJ = 2 tr(Q dA P) + 2 tr(dC P C')``) with ``dA`` from
   CasADi, minimised by L-BFGS-B from the geometric middle of the bounds and Sobol starts.
2. **Lap fit.** The best ``K`` and the conventional strut, fitted by the nonlinear lap NLP of
   a problem file (its lap, road, objective, solver and damper law; the problem's own free
   parameters keep their bounds, the strut's new ones get the search's), started from the
   screen's optimum, in parallel (local processes or Dask), resumable through a journal keyed
   by the definition's hash.

Each candidate is a set of model options (``strut`` of the quarter car; ``strut_front``,
``strut_rear``, ``heave_front``, ``heave_rear``, ``anti_roll_bars`` of the full car), so every
candidate is an ordinary model: modes, root loci, fits and export-c take it unchanged.

The search lives in four modules, one concept each, and this module presents them whole:
:mod:`~damper_casadi.studies.search_file` (the search file, :func:`load_search`),
:mod:`~damper_casadi.studies.search_screen` (the candidates' models and the linear screen),
:mod:`~damper_casadi.studies.search_lap` (the lap fits of the short list, :func:`run_search`)
and :mod:`~damper_casadi.studies.search_report` (the report, the winner's files, the plots).
"""

# ruff: noqa: F401  (the names of the four modules, presented here)
from __future__ import annotations

from damper_casadi.studies.search_file import (
    ARB_PLACES,
    BOUND_KINDS,
    DEFAULT_BOUNDS,
    MEASURES,
    PLACES,
    Candidate,
    SearchError,
    SearchSpec,
    _bounds,
    _fixed_table,
    _is_strut_spring,
    _lap_table,
    _networks_table,
    _only,
    _option_value,
    _places,
    _quantity,
    _screen_table,
    _search_table,
    _sibling,
    load_search,
    search_names,
    search_path,
    searches_dir,
)
from damper_casadi.studies.search_lap import (
    LapTask,
    _screen_value,
    lap_problem,
    run_search,
    solve_lap_task,
)
from damper_casadi.studies.search_report import (
    _point_label,
    format_report,
    format_screen_at,
    parse_points,
    plot_gains,
    plot_responses,
    screen_at_report,
    winner_of,
    write_outputs,
    write_screen_at,
    write_winner,
)
from damper_casadi.studies.search_screen import (
    CONVERGED,
    KRONECKER_MAX_STATES,
    Screen,
    _fmt,
    _lap_options,
    _linear_options,
    _model_options,
    _transform,
    base_values,
    candidate_model,
    lyapunov,
    run_screen,
    run_screen_at,
    screen_candidate,
    screen_workers,
)
