"""The import direction of the layers: symbolic never pulls in CasADi or matplotlib."""

import subprocess
import sys


def _modules_after(stmt: str) -> set[str]:
    code = f"import sys; {stmt}; print(' '.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def test_symbolic_does_not_import_casadi():
    mods = _modules_after("import damper_casadi.symbolic")
    assert "casadi" not in mods
    assert "matplotlib" not in mods


def test_models_and_catalog_do_not_import_casadi():
    mods = _modules_after(
        "from damper_casadi.catalog import Model; m = Model.load('full_car_7dof'); m.eom; m.modes()"
    )
    assert "casadi" not in mods
    assert "sympy" in mods


def test_emit_does_not_import_matplotlib():
    mods = _modules_after("import damper_casadi.emit")
    assert "casadi" in mods
    assert "matplotlib" not in mods
