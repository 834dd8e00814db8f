"""The package's front door: ``from damper_casadi import ...`` gives what the README uses,
documented, and loads nothing heavy until a name is used."""

import inspect
import subprocess
import sys

import damper_casadi


def test_import_is_light():
    code = "import sys, damper_casadi; print(' '.join(m for m in ('casadi', 'sympy', 'matplotlib') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_every_front_door_name_resolves_and_is_documented():
    undocumented = []
    for name in damper_casadi.__all__:
        obj = getattr(damper_casadi, name)
        if name == "__version__":
            assert isinstance(obj, str)
            continue
        doc = inspect.getdoc(obj) or ""
        try:
            params = [p for p in inspect.signature(obj).parameters if p not in ("self", "args", "kwargs")]
        except (TypeError, ValueError):
            params = []
        sections = ("Parameters\n----------", "Attributes\n----------")
        if not doc or (params and not any(s in doc for s in sections)):
            undocumented.append(name)
    assert undocumented == [], f"front-door names without a numpydoc Parameters/Attributes section: {undocumented}"


def test_unknown_name_is_an_attribute_error():
    try:
        damper_casadi.no_such_thing  # noqa: B018
    except AttributeError as e:
        assert "no_such_thing" in str(e)
    else:
        raise AssertionError("no AttributeError")


def test_front_door_names_are_the_modules_objects():
    from damper_casadi.fit.problem import FitProblem
    from damper_casadi.studies.multistart import multistart

    assert damper_casadi.FitProblem is FitProblem and damper_casadi.multistart is multistart
    assert set(dir(damper_casadi)) >= set(damper_casadi.__all__)
