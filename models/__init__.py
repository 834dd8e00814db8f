"""The bundled suspension models (thesis section 4.2), as factories.

Each module defines ``NAME``, ``DESCRIPTION``, ``PARAMETERS`` (name -> ParamSpec),
``required_parameters(**options)`` and ``build(**options) -> Topology``. Parameter sets
live in ``params/*.toml``. This directory is installed as the package
``damper_casadi.models``.
"""

MODEL_MODULES = ("quarter_car_2dof", "roll_2dof", "half_car_4dof", "full_car_7dof", "quarter_car_strut")
