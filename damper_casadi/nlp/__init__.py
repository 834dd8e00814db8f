"""The old home of the fit and the studies (before 0.2): every module here is now a
deprecated alias of its new home (``damper_casadi.fit``, ``damper_casadi.studies``,
``damper_casadi.dyno``, ``damper_casadi.pipeline``)."""
