"""The optimal damper and inerter NLP: tyre objective, FitProblem, results."""
