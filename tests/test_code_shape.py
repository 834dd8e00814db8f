"""The code the next engineer reads (#36 item 5): no function of the package over 100 lines (past
about 80 it is split into named steps), the C driver templates in .c files beside their module,
one schema check for the TOML readers' unknown keys, and the objective's old name only where old
files are read."""

import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "damper_casadi"
MAX_LINES = 100


def _functions():
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield path.relative_to(PACKAGE), node


def test_no_function_is_over_100_lines():
    long = [f"{path}:{node.lineno} {node.name} ({node.end_lineno - node.lineno + 1} lines)"
            for path, node in _functions() if node.end_lineno - node.lineno + 1 > MAX_LINES]
    assert not long, "split into named steps: " + "; ".join(long)


def test_the_c_templates_are_files_and_fill_whole():
    from damper_casadi.codegen.template import fill_template
    from damper_casadi.compiled import lap_sweep
    from damper_casadi.errors import CodegenError

    drivers = sorted(p.name for p in (PACKAGE / "compiled" / "drivers").glob("*.c"))
    assert drivers == ["adjoint.c", "adjoint_tangent.c", "forward.c", "forward_implicit.c", "head.c",
                       "screen_kernel.c", "tangent.c", "tangents.c"]
    assert lap_sweep.DRIVER.startswith(lap_sweep.DRIVER_HEAD) and "%(nx)d" in lap_sweep.DRIVER
    text = (PACKAGE / "compiled" / "lap_sweep.py").read_text(encoding="utf-8")
    assert "#include" not in text  # no C source left in the module
    assert "#include" not in (PACKAGE / "compiled" / "screen_kernel.py").read_text(encoding="utf-8")
    import pytest

    with pytest.raises(CodegenError, match="placeholders"):
        fill_template("example_main.c", lib="x")


def test_one_schema_check_for_unknown_keys():
    """The readers' "has unknown key(s)" refusals come from textfile.check_keys alone."""
    hits = [f"{p.relative_to(PACKAGE)}:{i}" for p in PACKAGE.rglob("*.py") if p.name != "textfile.py"
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
            if re.search(r"has unknown key\(s\)", line)]
    assert not hits, hits


def test_the_objectives_old_name_is_read_only_from_old_files():
    hits = {p.relative_to(PACKAGE).as_posix() for p in PACKAGE.rglob("*.py")
            if "objective_dW_N" in p.read_text(encoding="utf-8")}
    assert hits <= {"fit/result.py", "studies/journal.py"}, hits
    from damper_casadi.fit.result import old_result_keys

    old = {"objective_dW_N": 3.0, "initial_objective_dW_N": 4.0, "params": {}}
    assert old_result_keys(old) == {"objective": 3.0, "initial_objective": 4.0, "params": {}}
