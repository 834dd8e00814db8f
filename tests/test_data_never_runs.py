"""#25 item 1: a data file never runs as code. Every string a problem, parameter, sweep, search,
tyre, lap or result file holds is replaced in turn by a Python payload, and the file is read as
the CLI reads it. The outcome must be the file's result or a one-line DamperCasadiError; the
payload must not run, and it must never reach ``eval``, ``exec`` or ``compile`` (where
``sympify`` and ``parse_expr`` end up) nor ``sympify`` itself: those are patched to fail the
test when they see it. Model files are Python modules and do run (the README says so); they
are not data and not fuzzed here."""

import builtins
import json
import re
import sys
from importlib import resources
from pathlib import Path

import pytest
import sympy
from fixtures_data import TIR

from damper_casadi import DamperCasadiError
from damper_casadi.fit.problem_file import build_problem, load_problem_spec, problems_dir

MARK = "PWNED"
PAYLOAD = f"__import__('pathlib').Path('{MARK}').touch()"
STRING = re.compile(r'"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\'')


class Reached(AssertionError):
    pass


@pytest.fixture
def guarded(monkeypatch, tmp_path):
    """eval/exec/compile and sympify fail the test when handed the payload; the payload, if it
    ran anyway, would leave PWNED in the working directory (checked after each case)."""
    monkeypatch.chdir(tmp_path)

    def watch(name, real):
        def f(src, *a, **k):
            if f"'{MARK}'" in (src if isinstance(src, str) else src.decode() if isinstance(src, bytes) else ""):
                raise Reached(f"{name} was handed a data file's string: {src!r}")
            if name in ("eval", "exec") and not a and "globals" not in k:  # the caller's namespace
                caller = sys._getframe(1)
                a = (caller.f_globals, caller.f_locals)
            return real(src, *a, **k)
        return f

    for name in ("eval", "exec", "compile"):
        monkeypatch.setattr(builtins, name, watch(name, getattr(builtins, name)))
    monkeypatch.setattr(sympy, "sympify", watch("sympify", sympy.sympify))
    return tmp_path


def _string_spans(text: str):
    """(start, end) of every quoted string in a TOML / .tir text, comments left out."""
    pos = 0
    for line in text.splitlines(keepends=True):
        body = line.split("#", 1)[0] if not line.lstrip().startswith("$") else ""
        for m in STRING.finditer(body):
            yield pos + m.start(), pos + m.end()
        pos += len(line)


def _variants(text: str, quote: str = '"'):
    """The text with each quoted string in turn replaced by the payload."""
    for a, b in _string_spans(text):
        yield text[:a] + quote + PAYLOAD + quote + text[b:]


def _read_each(guarded, variants, name, read):
    """Write each variant, read it; count the ones read and the ones refused in one line."""
    read_ok = refused = 0
    for i, text in enumerate(variants):
        path = guarded / name
        path.write_text(text)
        try:
            read(path)
            read_ok += 1
        except DamperCasadiError as e:
            assert "\n" not in str(e).strip(), (i, str(e))
            refused += 1
        assert not (guarded / MARK).exists(), (i, text)
    return read_ok, refused


def test_a_problem_file_with_tyres_and_a_lap_file_never_runs_its_strings(guarded):
    (guarded / "t.tir").write_text(TIR)
    text = (problems_dir() / "full7_grip_knee4.toml").read_text()
    text = text.replace('kind = "grip"', 'kind = "grip"\nfront_tyre = "t.tir"\nrear_tyre = "t.tir"')
    read_ok, refused = _read_each(guarded, list(_variants(text)), "p.toml",
                                  lambda p: build_problem(load_problem_spec(p), quick=True))
    assert refused >= 20 and read_ok >= 1  # the description is free text; the name names files


def test_a_parameter_file_never_runs_its_strings(guarded):
    from damper_casadi.catalog import load_parameters

    text = (Path(str(resources.files('damper_casadi.models'))) / "params" / "unm_fsae_2007.toml").read_text()
    variants = list(_variants(text))
    assert len(variants) > 40
    read_ok, refused = _read_each(guarded, variants, "s.toml", lambda p: load_parameters("full_car_7dof", p))
    assert refused >= 40


def test_a_sweep_file_never_runs_its_strings(guarded):
    from damper_casadi.studies.design_sweep import load_sweep

    text = ('[sweep]\nname = "k"\nproblem = "half4_linear"\nquick = true\n\n'
            '[grid]\nk = ["20 kN/m", "30 kN/m"]\nc = ["1 kN*s/m"]\n')
    read_ok, refused = _read_each(guarded, list(_variants(text)), "w.toml", load_sweep)
    assert refused >= 4


def test_a_search_file_never_runs_its_strings(guarded):
    from damper_casadi.studies.topology_search import load_search

    src = problems_dir() / "searches"
    (guarded / "_quarter_comfort_lap.toml").write_text((src / "_quarter_comfort_lap.toml").read_text())
    text = (src / "smith_wang_quarter.toml").read_text()
    read_ok, refused = _read_each(guarded, list(_variants(text)), "q.toml", load_search)
    assert refused >= 8


def test_a_tir_file_never_runs_its_values(guarded):
    from damper_casadi.inputs.tir import read_tir

    lines = TIR.splitlines()
    variants = []
    for i, line in enumerate(lines):
        if "=" in line:
            key, _ = line.split("=", 1)
            variants.append("\n".join(lines[:i] + [f"{key}= {PAYLOAD}"] + lines[i + 1:]) + "\n")
            variants.append("\n".join(lines[:i] + [f"{key}= '{PAYLOAD}'"] + lines[i + 1:]) + "\n")
    read_ok, refused = _read_each(guarded, variants, "t.tir", read_tir)
    assert refused >= 12


def test_a_lap_csv_never_runs_its_cells(guarded):
    from damper_casadi.inputs.lap import Lap

    rows = ["# name: hostile", "time [s],speed [m/s],ax [m/s^2],ay [m/s^2]"] + [f"{0.01 * i:.2f},20,0,{i % 5}"
                                                                               for i in range(50)]
    variants = [PAYLOAD.join(rows[0].split("hostile"))]
    for r in range(1, 4):
        cells = rows[r].split(",")
        for c in range(len(cells)):
            variants.append("\n".join(rows[:r] + [",".join(cells[:c] + [PAYLOAD] + cells[c + 1:])] + rows[r + 1:]))
    read_ok, refused = _read_each(guarded, variants, "lap.csv", Lap.from_csv)
    assert refused >= 10


@pytest.fixture(scope="module")
def result_file(tmp_path_factory):
    from damper_casadi.cli import main

    out = tmp_path_factory.mktemp("fit")
    assert main(["solve", "half4_linear", "--quick", "--out", str(out)]) == 0
    return json.loads((out / "half4_linear.json").read_text())


def _json_variants(d, path=()):
    """Paths to every string leaf (and every key) of a JSON document."""
    if isinstance(d, dict):
        for k, v in d.items():
            yield (*path, ("key", k))
            yield from _json_variants(v, (*path, k))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _json_variants(v, (*path, i))
    elif isinstance(d, str):
        yield path


def _replaced(d, path):
    d = json.loads(json.dumps(d))
    node = d
    for p in path[:-1]:
        node = node[p]
    last = path[-1]
    if isinstance(last, tuple):  # a key
        node[PAYLOAD] = node.pop(last[1])
    else:
        node[last] = PAYLOAD
    return d


def test_a_result_file_never_runs_its_strings(guarded, result_file, capsys):
    """damper-table and export-c --fitted (its provenance and values, up to the build)."""
    from damper_casadi.catalog import Model
    from damper_casadi.cli import main
    from damper_casadi.codegen.export import _fitted_values, fitted_provenance

    model = Model.load("half_car_4dof")  # the model the values are read into: derived once
    paths = list(_json_variants(result_file))
    assert len(paths) > 100
    exits = set()
    for path in paths:
        d = _replaced(result_file, path)
        f = guarded / "r.json"
        f.write_text(json.dumps(d))
        rc = main(["damper-table", str(f), "--out", str(guarded / "tab")])
        exits.add(rc)
        err = capsys.readouterr().err
        if rc == 2:  # a refusal is one line naming the file
            assert err.count("\n") == 1 and err.startswith("damper-casadi: error: "), (path, err)
        try:
            fitted_provenance(d, f)
            _fitted_values(d, f, model)
        except DamperCasadiError as e:
            assert "\n" not in str(e).strip(), (path, str(e))
        assert not (guarded / MARK).exists(), path
    assert exits <= {0, 2} and 2 in exits


def test_the_guard_catches_what_it_must(guarded):
    """The patches see the payload on every road to evaluation: sympify, parse_expr (through
    eval/compile inside SymPy), eval and exec."""
    from sympy.parsing.sympy_parser import parse_expr

    for run in (lambda: sympy.sympify(PAYLOAD), lambda: parse_expr(PAYLOAD), lambda: eval(PAYLOAD),
                lambda: exec(PAYLOAD), lambda: sympy.Symbol("x").subs("x", PAYLOAD)):
        with pytest.raises(Reached):
            run()
    assert not (guarded / MARK).exists()
