"""A damper law of the user's own (#36 item 4): one class in the user's model file, written to the
DamperLaw protocol, works in modes, root-locus, rms, a fit and its dyno table, with no edit in the
package; an object that is not a law is refused by name."""

import json

import numpy as np
import pytest
import sympy as sp

from damper_casadi import Model
from damper_casadi.cli import main
from damper_casadi.errors import ParameterError
from damper_casadi.symbolic import Damper, DamperLaw, register_damper_law
from damper_casadi.symbolic.elements import DAMPER_LAWS, law_from_record, law_record, small_signal_slope

#: the README's "A damper law of your own": a digressive law, F = c v0 asinh(v / v0)
MODEL = '''
from dataclasses import dataclass

import sympy as sp

from damper_casadi.params import ParamSpec
from damper_casadi.symbolic import Body, Coordinate, Damper, Gravity, Input, Output, Spring, Topology, Tyre, \\
    accel_symbol, symbols

NAME = "asinh_quarter"
DESCRIPTION = "quarter car with a digressive damper of its own law"
PARAMETERS = {
    "ms": ParamSpec("ms", "mass", "sprung mass"),
    "mu": ParamSpec("mu", "mass", "unsprung mass"),
    "k": ParamSpec("k", "stiffness", "spring (wheel rate)"),
    "c": ParamSpec("c", "damping", "damper slope at rest", "nonnegative"),
    "v0": ParamSpec("v0", "velocity", "where the damper turns digressive", "positive"),
    "kt": ParamSpec("kt", "stiffness", "tyre"),
    "g": ParamSpec("g", "acceleration", "gravity"),
}


@dataclass(frozen=True)
class AsinhLaw:
    """F = c v0 asinh(v / v0): slope c at rest, growing as log(v) past v0."""

    c: object
    v0: object
    parameter_kinds = ("damping", "velocity")
    ordered_pairs = ()
    high_speed_pairs = None

    def force(self, v):
        return self.c * self.v0 * sp.asinh(v / self.v0)

    @property
    def parameters(self):
        return (self.c, self.v0)


def build() -> Topology:
    ms, mu, k, c, v0, kt, g = symbols("ms mu k c v0 kt g")
    zs, zu = Coordinate("zs", role="heave"), Coordinate("zu", role="wheel")
    road = Input("road", "m", "road height under the tyre")
    return Topology(NAME, coordinates=(zs, zu), inputs=(road,),
                    bodies=(Body("sprung", ms, zs), Body("unsprung", mu, zu)),
                    elements=(Spring("spring", zs, zu, k), Damper("damper", zs, zu, AsinhLaw(c, v0)),
                              Tyre("tyre", zu, road.symbol, kt)),
                    gravity=Gravity(g),
                    outputs=(Output("body_acc", accel_symbol(zs), "m/s^2", "sprung-mass acceleration"),))
'''

PARAMS = '''
[set]
name = "asinh_quarter_car"
base = "unm_fsae_2007"
base_model = "quarter_car_2dof"

[asinh_quarter]
ms = "56 kg"
mu = "14 kg"
k = "20 kN/m"
c = "1500 N*s/m"
v0 = "0.05 m/s"
kt = "96 kN/m"
'''

PROBLEM = '''
[problem]
name = "asinh_fit"
model = "asinh_quarter.py"
params = "asinh_quarter.toml"

[lap]
dt = "2.5 ms"

[inputs]
road = "road.lf"

[objective]
output = "body_acc"

[free]
c = { lower = "100 N*s/m", upper = "5000 N*s/m" }
'''


@pytest.fixture()
def files(tmp_path):
    for name, text in (("asinh_quarter.py", MODEL), ("asinh_quarter.toml", PARAMS), ("asinh_fit.toml", PROBLEM)):
        (tmp_path / name).write_text(text)
    return tmp_path


def _cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_the_users_law_in_modes_root_locus_and_rms(files, capsys):
    model = Model.load(files / "asinh_quarter.py", params=files / "asinh_quarter.toml")
    law = next(e.law for e in model.topology.elements if isinstance(e, Damper))
    assert isinstance(law, DamperLaw)
    slope = small_signal_slope(law)  # d/dv [c v0 asinh(v/v0)] at 0 = c
    assert [s.name for s in slope.free_symbols] == ["c"] and sp.simplify(slope / law.c) == 1
    for command in ("modes", "root-locus", "rms"):
        rc, out, err = _cli(capsys, command, files / "asinh_quarter.py", "--params", files / "asinh_quarter.toml",
                            "--json")
        assert rc == 0, (command, err)
        d = json.loads(out)
        if command == "root-locus":  # the gain is the law's slope at rest: c = 1500 N*s/m
            assert d["to"] == pytest.approx(1500.0, rel=1e-12) and d["parameters"] == ["c"]


def test_a_fit_of_the_users_law_and_its_dyno_table_from_the_result(files, capsys, monkeypatch):
    monkeypatch.chdir(files)
    rc, out, err = _cli(capsys, "solve", files / "asinh_fit.toml", "--quick", "--out", "fit", "--json")
    assert rc == 0, err
    res = json.loads(out)
    law = res["dampers"]["damper"]
    # an unregistered class has no record a file can rebuild: the result keeps its curve sampled
    assert law["law"] == "AsinhLaw" and law["fields"] is None and law["curve"] is not None
    assert "no dyno table" not in err
    # the dyno table is drawn from the fit's sampled curve, which equals the law at the optimum
    rc, out, err = _cli(capsys, "damper-table", files / "fit" / "asinh_fit.json", "--units", "si")
    assert rc == 0, err
    rows = [r.split(",") for r in out.splitlines() if r and r[0] in "-0123456789"]
    c, v0 = res["params"]["c"], res["fixed"]["v0"]
    for r in rows:
        v, f = float(r[0]), float(r[1])
        assert f == pytest.approx(c * v0 * np.arcsinh(v / v0), rel=2e-4, abs=1e-6)
    # a curve that is not one (velocities not increasing) is refused by name, not interpolated
    bad = json.loads((files / "fit" / "asinh_fit.json").read_text())
    bad["dampers"]["damper"]["curve"]["velocity_m_s"][5] = 1.0
    (files / "bad.json").write_text(json.dumps(bad))
    rc, out, err = _cli(capsys, "damper-table", files / "bad.json")
    assert rc == 2 and "damper 'damper': 'curve' must hold the lists velocity_m_s (increasing)" in err


def test_a_registered_law_is_recorded_by_its_fields():
    from dataclasses import dataclass

    @register_damper_law
    @dataclass(frozen=True)
    class CubicLaw:
        c: object
        c3: object
        parameter_kinds = ("damping", "unspecified")
        ordered_pairs = ()
        high_speed_pairs = None

        def force(self, v):
            return self.c * v + self.c3 * v ** 3

        @property
        def parameters(self):
            return (self.c, self.c3)

    try:
        law = CubicLaw(sp.Symbol("c"), sp.Symbol("c3"))
        rec = law_record(law)
        assert rec == {"law": "CubicLaw", "fields": {"c": "c", "c3": "c3"}}
        assert law_from_record(rec) == law
    finally:
        DAMPER_LAWS.pop("CubicLaw", None)


def test_an_object_that_is_not_a_law_is_refused_by_name():
    class NotALaw:
        def force(self, v):
            return v

    with pytest.raises(ParameterError, match=r"damper 'd': NotALaw is not a damper law: it lacks parameters, "
                                             r"parameter_kinds, ordered_pairs"):
        Damper("d", sp.Symbol("a"), sp.Symbol("b"), NotALaw())


def test_a_step_check_handed_to_a_worker_is_keyed_on_the_model_files_bytes(files):
    """A worker takes its parent's step checks by their digest (a multi-start's): the digest
    reads a model file's bytes, so a file edited after the parent checked it is checked again."""
    from damper_casadi.studies.batch import ProblemRecipe

    recipe = ProblemRecipe(str(files / "asinh_fit.toml"), quick=True)
    before = recipe.build()._step_check_key()
    assert recipe.build()._step_check_key() == before
    (files / "asinh_quarter.py").write_text(MODEL + "\n# edited after the parent's check\n")
    assert recipe.build()._step_check_key() != before


def test_a_study_refuses_an_input_file_edited_after_it_read_it(files):
    """A study's recipe is frozen at its start with the digest of every input file; a worker
    reads the model and parameter files again by path, so one edited (or removed) during the
    study is refused by name, never fitted as another car; the row says why."""
    from damper_casadi.errors import ParameterError
    from damper_casadi.studies.batch import ProblemRecipe, Task, solve_task

    recipe = ProblemRecipe(str(files / "asinh_fit.toml"), quick=True).frozen()
    recipe.build()  # as it was read
    params = files / "asinh_quarter.toml"
    params.write_text(PARAMS.replace('ms = "56 kg"', 'ms = "60 kg"'))
    with pytest.raises(ParameterError, match=r"its input file '.*asinh_quarter\.toml' has changed since this study "
                                             r"read it at its start .*restore it, or start the study again"):
        recipe.build()
    row = solve_task(Task("a", recipe))
    assert not row["success"] and "asinh_quarter.toml' has changed since this study" in row["error"]
    # a progress line says why the row has no value
    from damper_casadi.studies.batch import row_objective

    assert row_objective(row).startswith("no ") and row_objective(row).endswith(row["error"])
    params.write_text(PARAMS)
    recipe.build()  # restored: the same car again
    (files / "asinh_quarter.py").unlink()
    with pytest.raises(ParameterError, match=r"asinh_quarter\.py' is gone since this study read it"):
        recipe.build()
    # the problem file itself is held by the frozen spec: editing it changes nothing the study fits
    (files / "asinh_quarter.py").write_text(MODEL)
    (files / "asinh_fit.toml").write_text(PROBLEM.replace("5000 N*s/m", "4000 N*s/m"))
    assert recipe.build().free[0].upper == 5000.0
