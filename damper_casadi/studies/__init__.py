"""Studies: many fits, each one a :class:`~damper_casadi.fit.problem.FitProblem`.

``multistart.py`` (scrambled-Sobol starts, optima clustered), ``design_sweep.py`` (the optimal
damper over a grid or sample of cars), ``pareto.py`` (trade-off fronts by epsilon constraints),
``batch.py`` (problem recipes, and serial, local-process and Dask backends) and ``journal.py``
(append-only row journals, so an interrupted study resumes). A new study (the topology search)
lands here; it may import the fit and everything beneath it, never the CLI or the exports.
"""
