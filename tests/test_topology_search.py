"""The topology search (#22): the grammar of struts, the linear screen against closed forms
and its own optimality, the lap fit of the conventional strut against a plain solve, the
command and its bad inputs."""

import json
import math

import numpy as np
import pytest

from damper_casadi.cli import main
from damper_casadi.studies.topology_search import (
    Screen,
    SearchError,
    candidate_model,
    lap_problem,
    load_search,
    run_screen,
    screen_candidate,
)
from damper_casadi.symbolic.networks import NetworkError, enumerate_networks, parse

# --- grammar ------------------------------------------------------------------------------


@pytest.mark.parametrize("text, canonical", [
    ("c", "c"), ("c|b", "b|c"), ("b|c", "b|c"), ("(c|b)-k1", "(b|c)-k1"), ("k2-(b|c)", "(b|c)-k1"),
    ("b|(c-k1)", "(c-k1)|b"), ("c|(b-k1)", "(b-k1)|c"), ("b-(c|k1)", "(c|k1)-b"), ("c-(b|k1)", "(b|k1)-c"),
    (" ( c | b ) - k7 ", "(b|c)-k1"), ("((c|b))-k1", "(b|c)-k1"), ("c|(b|k1)-k2", None),
])
def test_canonical_form_sorts_and_renumbers(text, canonical):
    if canonical is None:
        with pytest.raises(NetworkError, match="mixed"):
            parse(text)
    else:
        assert parse(text).text == canonical
        assert parse(parse(text).text).text == canonical  # a fixed point


@pytest.mark.parametrize("text, why", [
    ("x", "unknown element 'x'"), ("(c|b", "unbalanced parentheses"), ("c|b)", "closes nothing"),
    ("", "empty"), ("c||b", "where an element"), ("c|b-k1", "mixed"),
    ("c|k1", "adds to the static spring"), ("c|c", "two dampers"), ("b", "no damper"),
    ("(k1-k2)|c", "floating node"), ("c%b", "unexpected '%'"),
])
def test_bad_struts_are_one_line_errors(text, why):
    with pytest.raises(NetworkError, match=why) as e:
        parse(text)
    assert "\n" not in str(e.value)


def test_enumeration_counts_and_has_no_duplicates():
    one = enumerate_networks(1, 1, 1)
    assert [n.text for n in one] == ["c", "b-c", "b|c", "c-k1", "(b-k1)|c", "(b|c)-k1", "(b|k1)-c", "(c-k1)|b",
                                     "(c|k1)-b", "b-c-k1"]
    two = enumerate_networks(1, 1, 2)
    assert len({n.text for n in two}) == len(two) == 23
    assert all(not n.problems() for n in two)
    assert {n.text for n in one} <= {n.text for n in two}
    with pytest.raises(NetworkError, match="at least one damper"):
        enumerate_networks(0, 1, 1)


def test_a_strut_wires_nodes_and_names_parameters():
    net = parse("(c|b)-k1")
    assert net.n_nodes == 1
    assert net.parameter_names("f") == ["bf", "cf", "k1f"]
    assert net.parameter_names("f", lambda s: [f"c1{s}", f"c2{s}", f"vt{s}"]) == ["bf", "c1f", "c2f", "vtf", "k1f"]


# --- the linear screen --------------------------------------------------------------------


@pytest.fixture(scope="module")
def quarter():
    spec = load_search("smith_wang_quarter")
    return spec, run_screen(spec)


def test_the_conventional_struts_screen_optimum_is_its_closed_form(quarter):
    """RMS body acceleration of a quarter car on white road velocity of two-sided intensity W
    with a parallel spring-damper: E[a^2] = W/(2 pi) * integral |H(j w)|^2 dw, and the residue
    integral is pi ((ms + mu) k^2 / c + kt c) / ms^2 (Smith and Wang 2004's J1), so
    E[a^2] = W/2 ((ms + mu) k^2 / c + kt c) / ms^2, minimal at c = k sqrt((ms + mu) / kt)."""
    from damper_casadi.analysis.random_road import road_intensity

    spec, rows = quarter
    conv = next(r for r in rows if r["conventional"])
    ms, mu, k, kt = 250.0, 35.0, 40e3, 150e3
    c_star = k * math.sqrt((ms + mu) / kt)
    assert conv["params"]["c"] == pytest.approx(c_star, rel=1e-6)
    W = road_intensity("B", 25.0)
    closed = math.sqrt(W / 2 * ((ms + mu) * k**2 / c_star + kt * c_star) / ms**2)
    assert conv["value"] == pytest.approx(closed, rel=1e-6)


def test_a_parallel_inerter_is_never_worse_and_every_optimum_is_local(quarter):
    spec, rows = quarter
    by = {r["network"]: r for r in rows}
    assert by["b|c"]["value"] <= by["conventional"]["value"] * (1 + 1e-9)
    cands = {c.label: c for c in spec.candidates()}
    for r in rows:
        assert r["status"] == "optimal", r
        model, _ = candidate_model(spec, cands[r["network"]])
        bounds = spec.free_of(cands[r["network"]], model)
        sc = Screen(model, spec.measure, spec.road_class, spec.speed, list(bounds))
        J = sc.evaluate(r["params"], gradient=False)[0]
        assert math.sqrt(J) == pytest.approx(r["value"], rel=1e-9)
        for name in bounds:
            for step in (-1e-3, 1e-3):
                p = dict(r["params"])
                p[name] = min(max(p[name] * (1 + step) if p[name] else bounds[name][1] * 1e-3, bounds[name][0]),
                              bounds[name][1])
                # stationary to an elasticity of 1e-4: a 0.1 % step gains at most 1e-7 of J
                assert sc.evaluate(p, gradient=False)[0] >= J * (1 - 1e-6), (r["network"], name, step)


def test_the_screens_gradient_is_the_central_difference():
    spec = load_search("smith_wang_quarter")
    cand = next(c for c in spec.candidates() if c.label == "(b|c)-k1")
    model, _ = candidate_model(spec, cand)
    bounds = spec.free_of(cand, model)
    sc = Screen(model, "road_holding", "B", 25.0, list(bounds))
    v = {"b": 40.0, "c": 1500.0, "k1": 8e4}
    J, g = sc.evaluate(v)
    from conftest import assert_screen_gradient

    assert_screen_gradient(sc, v, J, g)


def test_screen_of_a_parameter_set_at_zero_inertance_matches_the_conventional_strut():
    spec = load_search("smith_wang_quarter")
    cands = {c.label: c for c in spec.candidates()}
    model, _ = candidate_model(spec, cands["b|c"])
    sc = Screen(model, "comfort", "B", 25.0, ["b", "c"])
    base, _ = candidate_model(spec, cands["conventional"])
    sc0 = Screen(base, "comfort", "B", 25.0, ["c"])
    assert sc.evaluate({"b": 0.0, "c": 2000.0}, False)[0] == pytest.approx(sc0.evaluate({"c": 2000.0}, False)[0],
                                                                            rel=1e-10)
    r = screen_candidate(sc0, {"c": (100.0, 1e5)}, starts=0)
    assert r["status"] == "optimal"


# --- the lap fit ----------------------------------------------------------------------------


def test_the_conventional_candidates_lap_fit_is_a_plain_solve():
    from damper_casadi.fit.problem_file import build_problem, load_problem_spec

    spec = load_search("smith_wang_quarter")
    conv = next(c for c in spec.candidates() if c.conventional)
    prob = lap_problem(spec, conv, {"c": 1743.56}, quick=True)
    res = prob.solve()
    ps = load_problem_spec(spec.problem)
    plain = build_problem(ps, quick=True, warm={"c": 1743.56}).solve()
    assert res.status == plain.status == "Solve_Succeeded"
    assert res.objective == pytest.approx(plain.objective, rel=1e-9)
    assert res.params["c"] == pytest.approx(plain.params["c"], rel=1e-6)


def test_every_candidate_takes_its_bounds_from_one_box():
    """Like for like: the conventional strut's damper and a strut's dampers in the search's own
    [bounds] (where it gives a kind), else in the lap problem's, and the report says which."""
    import dataclasses

    from damper_casadi.fit.problem_file import load_problem_spec
    from damper_casadi.studies.search_lap import lap_box

    grip = load_search("full7_grip_struts")
    box = lap_box(grip, load_problem_spec(grip.problem))
    assert box["damping"] == (10.0, 8000.0, "the search's [bounds]")  # not the lap problem's 12 kN*s/m
    spec = load_search("smith_wang_quarter")
    spec = dataclasses.replace(spec, bounds={**spec.bounds, "damping": (200.0, 5e4)}, bounds_given=("damping",))
    cands = {c.label: c for c in spec.candidates()}
    conv = lap_problem(spec, cands["conventional"], {"c": 1743.56}, quick=True)
    strut = lap_problem(spec, cands["b|c"], {"c": 1743.56, "b": 5.0}, quick=True)
    for prob in (conv, strut):
        f = next(f for f in prob.free if f.name == "c")
        assert (f.lower, f.upper) == (200.0, 5e4)
    plain = dataclasses.replace(spec, bounds_given=())  # no [bounds] of the kind: the lap problem's
    assert lap_box(plain, load_problem_spec(spec.problem))["damping"] == (100.0, 1e5, "the lap problem's")


def test_full_car_candidates_are_ordinary_models():
    """A strut on both axles, a heave element and the bars: each builds, has its nodes and
    its parameters, and the conventional strut is the bundled car itself."""
    from damper_casadi.catalog import resolve_model

    spec = load_search("full7_grip_struts")
    labels = [c.label for c in spec.candidates()]
    assert labels[0] == "conventional" and "both: (b|c)-k1" in labels and "heave both: b|c" in labels
    assert "arb both" in labels
    cands = {c.label: c for c in spec.candidates()}
    m, _ = candidate_model(spec, cands["both: (b|c)-k1"], damper="knee")
    names = [c.name for c in m.topology.coordinates]
    assert names[-4:] == ["node1_lf", "node1_lr", "node1_rr", "node1_rf"]
    assert {"bf", "k1f", "c1f", "m_node", "br", "k1r"} <= set(m.values)
    plain = resolve_model("full_car_7dof").make_topology(damper="knee", inerters=False)
    conv, _ = candidate_model(spec, cands["conventional"], damper="knee")
    assert [e.name for e in conv.topology.elements] == [e.name for e in plain.elements]


# --- the command ------------------------------------------------------------------------------


def test_search_command_screens_fits_ranks_and_writes_the_winner(capsys, tmp_path):
    code = main(["search", "smith_wang_quarter", "--quick", "--serial", "--out", str(tmp_path), "--json",
                 "--networks", "c,c|b,(c|k1)-b"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    nets = [c["network"] for c in out["candidates"]]
    assert set(nets) == {"conventional", "b|c", "(c|k1)-b"}
    best = min(out["candidates"], key=lambda c: c["rank"])
    assert best["network"] == "(c|k1)-b" and best["gain_pct"] > 5
    assert all(c["lap"]["status"] == "Solve_Succeeded" for c in out["candidates"])
    assert out["winner"]["network"] == "(c|k1)-b"
    for f in out["files"]:
        assert (tmp_path / f).exists() or __import__("pathlib").Path(f).exists()
    # a resumed search reuses every lap fit (same definition, same files)
    assert main(["search", "smith_wang_quarter", "--quick", "--serial", "--out", str(tmp_path), "--json",
                 "--networks", "c,c|b,(c|k1)-b", "--resume"]) == 0
    captured = capsys.readouterr()
    again = json.loads(captured.out)
    assert "resuming: 3 of 3 lap fits" in captured.err
    assert [c["lap"]["objective"] for c in again["candidates"]] == \
        [c["lap"]["objective"] for c in out["candidates"]]
    # the winner's model file is a model like any other
    winner = out["winner"]
    assert main(["modes", winner["model_file"], "--params", winner["params_file"], "--json"]) == 0
    modes = json.loads(capsys.readouterr().out)
    assert len(modes["modes"]) == 3


@pytest.mark.parametrize("body, why", [
    ('[search]\nname = "x"\nmodel = "quarter_car_strut"\nparams = "smith_wang_2004"\n[networks]\nlist = ["c|z"]\n',
     "unknown element 'z'"),
    ('[search]\nname = "x"\nmodel = "quarter_car_strut"\nparams = "smith_wang_2004"\n[networks]\nlist = ["(c|b"]\n',
     "unbalanced"),
    ('[search]\nname = "x"\nmodel = "quarter_car_strut"\nparams = "smith_wang_2004"\n[networks]\ndampers = 0\n',
     "at least one damper"),
    ('[search]\nname = "x"\nmodel = "quarter_car_strut"\nparams = "smith_wang_2004"\n[networks]\nlist = ["k1-k2|c"]\n',
     "mixed"),
    ('[search]\nname = "x"\nmodel = "quarter_car_strut"\nparams = "smith_wang_2004"\n[networks]\n'
     'list = ["(k1-k2)|c"]\n', "floating node"),
    ('[search]\nname = "x"\nmodel = "quarter_car_strut"\nplaces = ["both"]\n', "needs model option"),
    ('[search]\nname = "x"\nmodel = "quarter_car_strut"\n[screen]\nmeasure = "speed"\n', "allowed: comfort"),
    ('[search]\nname = "x"\nmodel = "quarter_car_strut"\n[bounds]\ndamping = ["1 kg", "2 kg"]\n', "damping"),
])
def test_bad_search_files_are_one_line_errors(tmp_path, capsys, body, why):
    f = tmp_path / "bad.toml"
    f.write_text(body)
    with pytest.raises((SearchError, Exception), match=why):
        load_search(f)
    assert main(["search", str(f), "--screen-only", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and why.split()[0] in err[0]
    assert not (tmp_path / "o").exists()


def test_screen_only_with_a_set_value_changes_the_optimum(capsys, tmp_path):
    assert main(["search", "smith_wang_quarter", "--screen-only", "--networks", "c", "--set", "k=80 kN/m",
                 "--out", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    c = out["candidates"][0]
    assert c["params"]["c"] == pytest.approx(80e3 * np.sqrt(285 / 150e3), rel=1e-6)
    assert "lap" not in c
    # the bounds beside the candidates (#40 item 4): no passive strut beats the active one, and
    # the semi-active law is measured on the same road as the conventional damper it improves on
    act, semi = out["bounds"]["active"], out["bounds"]["semi_active"]
    assert act["value"] < c["value"] and semi["value"] <= semi["conventional_simulated"]
    assert c["evaluations"] > 0


def test_search_exports_the_winner_as_c_on_request(capsys, tmp_path):
    assert main(["search", "smith_wang_quarter", "--screen-only", "--networks", "c,(c|k1)-b", "--export-c",
                 "--out", str(tmp_path)]) == 0
    man = json.loads((tmp_path / "winner_c" / "manifest.json").read_text())
    assert man["model"] == "smith_wang_quarter_winner"
    assert (tmp_path / "winner_c" / "libdamper_smith_wang_quarter_winner.so").exists()
    assert "winner_c" in capsys.readouterr().out


def test_lap_fits_multi_start_when_asked(tmp_path, capsys):
    from damper_casadi.studies.topology_search import searches_dir

    text = (searches_dir() / "smith_wang_quarter.toml").read_text()
    text = text.replace('problem = "_quarter_comfort_lap.toml"', f'problem = "{searches_dir() / "_quarter_comfort_lap.toml"}"')
    text = text.replace("short_list = 3", "short_list = 1\nstarts = 2")
    f = tmp_path / "ms.toml"
    f.write_text(text)
    assert main(["search", str(f), "--quick", "--serial", "--networks", "c,(c|k1)-b", "--out", str(tmp_path / "o")]) == 0
    rows = json.loads((tmp_path / "o" / "smith_wang_quarter_search.json").read_text())["lap"]["rows"]
    assert all(r["multistart"]["starts"] >= 2 and r["success"] for r in rows)


def test_a_resumed_search_refits_after_its_parameter_file_changed(tmp_path, capsys):
    """The journal's key covers the contents of every file that reaches the numbers: the
    search file, its lap problem's files and its own parameter file (with its base chain)."""
    from damper_casadi.studies.topology_search import searches_dir

    (tmp_path / "car.toml").write_text('[set]\nname = "car"\nbase = "smith_wang_2004"\n[quarter_car_strut]\n'
                                       'ms = "250 kg"\n')
    text = (searches_dir() / "smith_wang_quarter.toml").read_text()
    text = text.replace('params = "smith_wang_2004"', 'params = "car.toml"')
    text = text.replace('problem = "_quarter_comfort_lap.toml"', f'problem = "{searches_dir() / "_quarter_comfort_lap.toml"}"')
    f = tmp_path / "s.toml"
    f.write_text(text.replace("short_list = 3", "short_list = 0"))
    args = ["search", str(f), "--quick", "--serial", "--networks", "c", "--out", str(tmp_path / "o"), "--resume"]
    assert main(args) == 0
    capsys.readouterr()
    assert main(args) == 0
    assert "resuming: 1 of 1 lap fits" in capsys.readouterr().err
    (tmp_path / "car.toml").write_text('[set]\nname = "car"\nbase = "smith_wang_2004"\n[quarter_car_strut]\n'
                                       'ms = "300 kg"\n')
    assert main(args) == 0
    assert "resuming" not in capsys.readouterr().err


def test_the_kronecker_and_diagonalised_lyapunov_solves_are_exact_to_a_40_digit_one(monkeypatch):
    """The few-state screen's Kronecker LU and its diagonalised solve (each refined against its
    residual) against a 40-digit
    mpmath solve of the same equations, on the stiffest candidate (k1 = 1e7 N/m: poles 1e7
    apart), where scipy's Bartels-Stewart is 3e-9 off; the adjoint (the gradient's) too, and
    the screen's value agrees with Bartels-Stewart's to the latter's error."""
    import mpmath

    import damper_casadi.studies.search_screen as ts  # (the screen, where lyapunov is looked up)

    spec = load_search("smith_wang_quarter")
    cand = next(c for c in spec.candidates() if c.label == "(b-k1)|c")
    model, _ = candidate_model(spec, cand)
    sc = Screen(model, spec.measure, spec.road_class, spec.speed, list(spec.free_of(cand, model)))
    v = {"b": 0.3, "c": 1742.0, "k1": 1e7}
    seen = []
    real = ts.lyapunov
    monkeypatch.setattr(ts, "lyapunov", lambda A, Q, method="auto": seen.append((A, Q)) or real(A, Q, method))
    J, g = sc.evaluate(v)
    A, Q = seen[0]
    m = A.shape[0]
    assert m <= ts.KRONECKER_MAX_STATES
    mpmath.mp.dps = 40
    K = mpmath.matrix(m * m, m * m)
    for i in range(m):
        for j in range(m):
            for k in range(m):           # vec in column order: (i, j) -> j*m + i
                K[j * m + i, j * m + k] += A[i, k]
                K[j * m + i, k * m + i] += A[j, k]
    vecQ = mpmath.matrix([Q[i, j] for j in range(m) for i in range(m)])

    def unvec(x):
        return np.array([[float(x[j * m + i]) for j in range(m)] for i in range(m)])

    exact, exact_adjoint = unvec(mpmath.lu_solve(K, vecQ)), unvec(mpmath.lu_solve(K.T, vecQ))

    def err(P, ref):
        return np.linalg.norm(P - ref) / np.linalg.norm(ref)

    # the equations' condition number is near 1e14 (poles 1e7 apart): 1e-13 to 1.2e-12 was measured
    # on different machines and BLAS builds, so the bound keeps a margin of ten over the worst
    for method in ("auto", "kronecker", "eig"):   # auto: the diagonalised solve (its basis's condition 9e3)
        P, adjoint = real(A, Q, method)
        assert err(P, exact) < 1e-11 and err(adjoint(Q), exact_adjoint) < 1e-11, method
        P_bs, adjoint_bs = real(A, Q, "schur")
        assert err(P_bs, exact) > 10 * err(P, exact)   # what the refined solves improve on (3e-9 here)
    sc.lyapunov = "schur"
    assert J == pytest.approx(sc.evaluate(v)[0], rel=1e-7)


def test_the_screen_at_several_stiffnesses_is_one_search_per_stiffness():
    """run_screen_at builds each network once and evaluates every point: the same rows as a
    search per stiffness (--set), and the README's table (Smith & Wang, k = 10 and 80 kN/m)."""
    from damper_casadi.studies.topology_search import parse_points, run_screen_at

    spec = load_search("smith_wang_quarter")
    points = parse_points(spec, ["k=10 kN/m", "k=80 kN/m"])
    assert points == [{"k": 10e3}, {"k": 80e3}]
    rows_at = run_screen_at(spec, points)
    readme = {0: {"c": 0.5748, "(c-k1)|b": 0.4500, "(b|k1)-c": 0.4505, "b|c": 0.5549},
              1: {"c": 1.6258, "(c|k1)-b": 1.4011, "(b|k1)-c": 1.4257, "c-k1": 1.6330}}
    for i, (rows, k) in enumerate(zip(rows_at, ("10 kN/m", "80 kN/m"))):
        one = {r["network"]: r for r in run_screen(load_search("smith_wang_quarter", sets={"k": k}))}
        assert [r["network"] for r in rows] == sorted(one, key=lambda n: one[n]["value"])
        for r in rows:
            assert r["status"] == "optimal" and r["at"] == points[i]
            assert r["value"] == pytest.approx(one[r["network"]]["value"], rel=1e-7)
            assert r["gain_pct"] == pytest.approx(one[r["network"]]["gain_pct"], abs=1e-5)
        by = {("c" if r["conventional"] else r["network"]): r["value"] for r in rows}
        for net, value in readme[i].items():
            assert by[net] == pytest.approx(value, abs=5e-5), (k, net)


def test_search_at_writes_the_table_csv_and_plot(tmp_path, capsys):
    import csv

    code = main(["search", "smith_wang_quarter", "--at", "k=20 kN/m", "--at", "k=60 kN/m", "--networks", "c,b|c,(c|k1)-b",
                 "--out", str(tmp_path), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["points"] == [{"k": 20e3}, {"k": 60e3}] and len(out["networks"]) == 3
    assert all(len(n["at"]) == 2 and all(c["status"] == "optimal" for c in n["at"]) for n in out["networks"])
    rows = list(csv.DictReader((tmp_path / "smith_wang_quarter_screen_at.csv").open()))
    assert len(rows) == 6 and {r["k [N/m]"] for r in rows} == {"20000.0", "60000.0"}
    assert (tmp_path / "smith_wang_quarter_screen_at.png").stat().st_size > 10_000
    # the plain table: a column per point, in kilo-units; without --out nothing is written
    import os

    here = os.getcwd()
    os.chdir(tmp_path / "t" if (tmp_path / "t").mkdir() is None else tmp_path)
    try:
        assert main(["search", "smith_wang_quarter", "--at", "k=20 kN/m", "--networks", "c,b|c"]) == 0
    finally:
        os.chdir(here)
    said = capsys.readouterr().out
    assert "k = 20 kN/m" in said and "no files written (--out DIR writes the CSV and the plot)" in said
    assert list((tmp_path / "t").iterdir()) == []


@pytest.mark.parametrize("argv, message", [
    (["--at", "k=10 kg"], "is a mass; expected a stiffness"),
    (["--at", "q=1"], "--at q: not a parameter"),
    (["--at", "k"], "write NAME=VALUE"),
    (["--at", "c=1 kN*s/m"], "fits it in the screen"),
    (["--at", "k=10 kN/m", "--quick"], "--at screens only"),
])
def test_search_at_refuses_bad_points(tmp_path, capsys, argv, message):
    assert main(["search", "smith_wang_quarter", *argv, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) <= 2
    assert not (tmp_path / "x" / "smith_wang_quarter_screen_at.csv").exists()


def test_newton_steps_polish_a_narrow_valley_to_stationary():
    """The screen's last polish (projected Newton on the exact gradient, a difference Hessian):
    Rosenbrock's valley in a box from its classic start, and the box's bound held where the
    gradient presses against it."""
    from damper_casadi.studies.search_screen import _newton_polish

    def f(z):
        x, y = z
        return (1 - x) ** 2 + 100 * (y - x * x) ** 2 + 1.0, np.array([-2 * (1 - x) - 400 * x * (y - x * x),
                                                                       200 * (y - x * x)])

    def free_gradient(box):
        return lambda z, g: [0.0 if (zi <= a and gi > 0) or (zi >= b and gi < 0) else gi
                             for zi, gi, (a, b) in zip(z, g, box)]

    box = [(-2.0, 2.0), (-1.0, 3.0)]
    z, J = _newton_polish(f, np.array([-1.2, 1.0]), box, free_gradient(box), f([-1.2, 1.0])[0], iterations=100)
    assert z == pytest.approx([1.0, 1.0], abs=1e-6) and J == pytest.approx(1.0, abs=1e-12)
    box = [(-2.0, 0.5), (-1.0, 3.0)]            # the valley's floor cut off at x = 0.5: y = 0.25 there
    z, J = _newton_polish(f, np.array([0.0, 2.0]), box, free_gradient(box), f([0.0, 2.0])[0], iterations=100)
    assert z == pytest.approx([0.5, 0.25], abs=1e-6)


def test_a_2_2_2_strut_in_a_flat_valley_is_screened_to_stationary():
    """((b1|k1)-b2)|(c1-k2)|c2 at 40 kN/m: both line searches stopped 1e-3 (elasticity over J)
    short of stationary, a few 1e-6 of J above it, and the search reported it not converged;
    the Newton polish takes it there."""
    from damper_casadi.studies.search_screen import screen_candidate

    spec = load_search("smith_wang_quarter", budget="2,2,2", screen_only=True, sets={"k": "40 kN/m"})
    cand = next(c for c in spec.candidates() if c.label == "((b1|k1)-b2)|(c1-k2)|c2")
    model, _ = candidate_model(spec, cand)
    bounds = spec.free_of(cand, model)
    r = screen_candidate(Screen(model, spec.measure, spec.road_class, spec.speed, list(bounds)), bounds, spec.starts)
    assert r["status"] == "optimal" and r["projected_gradient"] <= 1e-4
    assert r["value"] == pytest.approx(1.07597, abs=2e-5)


def test_a_mode_at_the_stability_margin_is_named():
    """A strut whose inerter-spring branch (b2-k2: 947 kg on 1 kN/m, no damper) is a 0.165 Hz
    resonator the damped branch hardly touches: its measure falls as the resonator's damping
    vanishes, so a descent ends on the stability margin; stability_limit says what is there, and
    nothing on a well-damped strut."""
    from damper_casadi.studies.search_screen import stability_limit

    spec = load_search("smith_wang_quarter", budget="2,2,2", screen_only=True, sets={"k": "40 kN/m"})
    cand = next(c for c in spec.candidates() if c.label == "((c|k1)-b1)|(b2-k2)")
    model, _ = candidate_model(spec, cand)
    sc = Screen(model, spec.measure, spec.road_class, spec.speed, list(spec.free_of(cand, model)))
    v = {"b": 154.7, "b_2": 947.2, "c": 1471.0, "k1": 1.406e4, "k2": 1043.0}
    said = stability_limit(sc, v)
    assert said is not None and said.startswith("a 0.165 Hz mode of damping ratio")
    assert float(said.rsplit(" ", 1)[1]) < 1e-6
    assert stability_limit(sc, {**v, "k2": 1e4}) is None and math.isfinite(sc.evaluate({**v, "k2": 1e4})[0])
