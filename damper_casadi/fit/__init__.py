"""One fit: what is asked and how it is solved.

``problem.py`` (:class:`FitProblem`, free parameters, the step checks), ``problem_file.py`` (problem
TOML files, read table by table), ``objectives/`` (what a fit measures, one module per family of
terms), ``damper_constraints.py`` (monotone, dissipative, slope-ratio constraints on damper
curves), ``transcription.py`` (the NLP: single or multiple shooting over the lap, Ipopt),
``result.py`` (:class:`FitResult`), ``plots.py`` (a fit's figures) and ``tire.py`` (the Pacejka
tyres and the objective identification of the thesis's section 3).

The fit imports the layers beneath it (symbolic, emit, compiled, inputs, analysis, simulate) and
nothing of the studies (``damper_casadi.studies``) that run many fits.
"""
