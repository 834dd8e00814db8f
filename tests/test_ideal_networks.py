"""Ideal strut networks: velocity-only nodes (``c-b``), node mass 0, and the count of every
strut within a budget.

The screen of an ideal network (every strut node massless) is checked against the networks'
own frequency-domain formulation, the admittance ``Y(s)`` of the literature: the quarter car's
transfer function from road height to body acceleration (or dynamic tyre load) written with
``Y(s)``, realised as a state space of its own and driven by the same road filter.
"""

from __future__ import annotations

import itertools
import os
from collections import Counter, defaultdict
from math import comb

import numpy as np
import pytest
import scipy.linalg
import scipy.signal
import sympy as sp

from damper_casadi.errors import DamperCasadiError
from damper_casadi.studies.search_file import SearchError
from damper_casadi.studies.search_screen import Screen, candidate_model, screen_values
from damper_casadi.studies.topology_search import load_search
from damper_casadi.symbolic.networks import enumerate_networks, parse

LAYOUTS = ["c", "b-c", "b|c", "c-k1", "(b-k1)|c", "(b|c)-k1", "(b|k1)-c", "(c-k1)|b", "(c|k1)-b", "b-c-k1"]


def admittance_reference(net, elements: dict, car: dict, screen: Screen, measure: str) -> float:
    """The measure's mean square from ``Y(s)``: ``ms s^2 Zs = s Yt (Zu - Zs)``,
    ``mu s^2 Zu = -s Yt (Zu - Zs) + kt (Zr - Zu)`` with ``Yt = k / s + Y``."""
    s = sp.Symbol("s")
    ms, mu, k, kt = (car[n] for n in ("ms", "mu", "k", "kt"))
    a = s * (k / s + net.admittance(elements))
    zu = kt / (mu * s**2 + a * ms * s**2 / (ms * s**2 + a) + kt)
    zs = a * zu / (ms * s**2 + a)
    H = s**2 * zs if measure == "comfort" else kt * (zu - 1)
    num, den = sp.fraction(sp.cancel(sp.together(H)))
    nc = np.array([float(c) for c in sp.Poly(num, s).all_coeffs()])
    dc = np.array([float(c) for c in sp.Poly(den, s).all_coeffs()])
    A, B, C, D = scipy.signal.tf2ss(nc / dc[0], dc / dc[0])
    _, T = scipy.linalg.matrix_balance(A, permute=False, separate=False)
    A, B, C = np.linalg.solve(T, A @ T), np.linalg.solve(T, B), C @ T
    n, nr = A.shape[0], screen.Ar.shape[0]
    big = np.zeros((n + nr, n + nr))
    big[:n, :n], big[:n, n:], big[n:, n:] = A, B @ screen.Cr, screen.Ar
    G = np.vstack([np.zeros((n, screen.Gr.shape[1])), screen.Gr])
    Cb = np.hstack([C, D @ screen.Cr])
    P = scipy.linalg.solve_continuous_lyapunov(big, -screen.W * G @ G.T)
    return float((Cb @ P @ Cb.T).item())


@pytest.fixture(scope="module")
def ideal():
    spec = load_search("smith_wang_quarter", networks=",".join(LAYOUTS), screen_only=True, node_mass="0 kg")
    linear, values = screen_values(spec)
    return spec, linear, values


@pytest.mark.parametrize("measure", ["comfort", "road_holding"])
def test_the_ideal_screen_is_the_admittance_formulation(ideal, measure):
    """Every layout of at most one damper, inerter and extra spring (c-b and c-b-k1 among
    them), at node mass 0 and values drawn across the search's box: the screen's mean square
    equals the admittance formulation's to 1e-6 (about 1e-11 here)."""
    spec, linear, values = ideal
    rng = np.random.default_rng(7)
    reduced = []
    for cand in spec.candidates():
        model, _ = candidate_model(spec, cand, damper="linear", extra_options=linear, values=values)
        bounds = spec.free_of(cand, model)
        sc = Screen(model, measure, spec.road_class, spec.speed, list(bounds))
        for _ in range(2):
            vals = {n: float(np.exp(rng.uniform(np.log(max(lo, 1.0)), np.log(hi)))) if lo > 0 else
                    float(hi * rng.uniform(0.01, 0.3)) for n, (lo, hi) in bounds.items()}
            J, _ = sc.evaluate(vals, gradient=False)
            net = parse(dict(cand.options).get("strut", "c"))
            elements = {w.label: vals[w.label] for w in net.wires}
            assert J == pytest.approx(admittance_reference(net, elements, values, sc, measure), rel=1e-6), cand.label
        reduced.append(sc.reduction is not None)
    assert sum(reduced) >= 4   # b-c, c-k1, (c-k1)|b, b-c-k1 go through the reduction


def test_ideal_gradient_is_the_central_difference(ideal):
    """The reduced screen keeps exact derivatives: b-c-k1 at node mass 0."""
    spec, linear, values = ideal
    cand = next(c for c in spec.candidates() if c.label == "b-c-k1")
    model, _ = candidate_model(spec, cand, damper="linear", extra_options=linear, values=values)
    bounds = spec.free_of(cand, model)
    sc = Screen(model, "comfort", spec.road_class, spec.speed, list(bounds))
    v = {"b": 120.0, "c": 1800.0, "k1": 6e4}
    J, g = sc.evaluate(v)
    for i, n in enumerate(sc.free):
        h = 1e-5 * v[n]
        up, dn = sc.evaluate({**v, n: v[n] + h}, False)[0], sc.evaluate({**v, n: v[n] - h}, False)[0]
        assert g[i] == pytest.approx((up - dn) / (2 * h), rel=1e-5)


def test_a_velocity_only_node_with_mass_is_weightless_and_stays_put():
    """c-b with 0.5 kg nodes: the node between damper and inerter is held by no spring; it
    carries no weight (else it would creep through the damper at m g / c), its static position
    stays 0 and the linearised car has no zero eigenvalue once it is dropped."""
    from damper_casadi.catalog import Model

    model = Model.load("quarter_car_strut", "smith_wang_2004", overrides={"b": "100 kg", "m_node": "0.5 kg"}, strut="c-b")
    top = model.topology
    node = next(c for c in top.coordinates if c.name == "node1")
    assert not node.held and top.free_coordinates == (top.coordinates.index(node),)
    assert not next(b for b in top.bodies if b.name == "node1").weight
    vals = {**model.values, "m_node": 0.5, "b": 100.0, "c": 1500.0}
    q0 = model.eom.static_equilibrium(vals)
    assert q0[top.coordinates.index(node)] == 0.0
    ms, mu, k, kt, g = (vals[n] for n in ("ms", "mu", "k", "kt", "g"))
    zs, zu = q0[top.coordinates.index(top.coordinates[0])], q0[-1]
    assert zu == pytest.approx(-(ms + mu) * g / kt, rel=1e-9)     # the node's 0.5 kg is not on the tyre
    assert zs - zu == pytest.approx(-ms * g / k, rel=1e-9)


def test_ideal_nodes_are_refused_for_lap_fits_unless_the_lap_gives_a_mass(tmp_path):
    with pytest.raises(SearchError, match=r"node_mass = 0 kg .* \[lap\] node_mass"):
        load_search("smith_wang_quarter", node_mass="0 kg")
    text = (load_search("smith_wang_quarter").path.read_text().replace('node_mass = "0.5 kg"', 'node_mass = "0 kg"')
            .replace('short_list = 3', 'short_list = 3\nnode_mass = "0.5 kg"')
            .replace('"_quarter_comfort_lap.toml"', repr(str(load_search("smith_wang_quarter").problem))))
    f = tmp_path / "ideal.toml"
    f.write_text(text)
    spec = load_search(str(f))
    assert spec.node_mass == 0.0 and spec.lap_node == 0.5
    with pytest.raises(DamperCasadiError, match="node_mass = '-1 kg'.*must not be negative"):
        load_search("smith_wang_quarter", node_mass="-1 kg", screen_only=True)


def test_ideal_modes_leave_out_massless_and_unheld_motions(ideal):
    from damper_casadi.studies.search_screen import _screen_modes, candidate_screen

    spec, linear, values = ideal
    cand = next(c for c in spec.candidates() if c.label == "b-c")
    model, _ = candidate_model(spec, cand, damper="linear", extra_options=linear, values=values)
    sc = candidate_screen(spec, cand, model, ["b", "c"], spec.measure, linear, values)
    modes = _screen_modes(sc, {"b": 100.0, "c": 1500.0})   # (what each screen row reports)
    assert [m["label"] for m in modes] == ["heave", "wheel hop"]
    # the node follows the wheel through the inerter and carries nothing: the plain quarter car's
    ms, mu, k, kt = (values[n] for n in ("ms", "mu", "k", "kt"))
    w2 = scipy.linalg.eigh(np.array([[k, -k], [-k, k + kt]]), np.diag([ms, mu]), eigvals_only=True)
    assert [m["f_hz"] for m in modes] == pytest.approx(np.sqrt(w2) / (2 * np.pi), rel=1e-9)


# --- every strut within a budget, counted independently ---------------------------------------


def _generating_function_counts(cap=(2, 2, 2)) -> dict:
    """The number of distinct struts with each count of dampers, inerters and springs, from
    the generating functions of series-parallel networks (not from the enumerator): a network
    is a leaf, a series or a parallel network; a series one is a multiset of at least two
    children that are leaves or parallel networks (Euler's transform), no leaf kind twice
    among them (two equal elements directly in series or parallel are one), and so on
    alternately. At the root: at least one damper, and no spring directly in parallel with the
    whole strut. (A floating node needs three springs, beyond this budget.)"""
    def mul(a, b):
        out = defaultdict(int)
        for ea, va in a.items():
            for eb, vb in b.items():
                e = tuple(x + y for x, y in zip(ea, eb))
                if all(x <= c for x, c in zip(e, cap)):
                    out[e] += va * vb
        return dict(out)

    def euler(a):
        out = {(0, 0, 0): 1}
        for e, n in a.items():
            f, j = {}, 0
            while all(j * x <= c for x, c in zip(e, cap)):
                f[tuple(j * x for x in e)] = comb(n + j - 1, j)
                j += 1
            out = mul(out, f)
        return out

    def add(*terms):
        out = defaultdict(int)
        for sign, p in terms:
            for e, v in p.items():
                out[e] += sign * v
        return {e: v for e, v in out.items() if v}

    one = {(0, 0, 0): 1}
    unit = [{(0, 0, 0): 1, e: 1} for e in ((1, 0, 0), (0, 1, 0), (0, 0, 1))]
    leaves = {(1, 0, 0): 1, (0, 1, 0): 1, (0, 0, 1): 1}
    each_once = mul(mul(unit[0], unit[1]), unit[2])
    S: dict = {}
    P: dict = {}
    for _ in range(sum(cap) + 1):
        S = add((1, mul(euler(P), each_once)), (-1, one), (-1, P), (-1, leaves))
        P = add((1, mul(euler(S), each_once)), (-1, one), (-1, S), (-1, leaves))
    with_spring = add((1, mul(mul(euler(S), mul(unit[0], unit[1])), {(0, 0, 1): 1})), (-1, {(0, 0, 1): 1}))
    root = add((1, leaves), (1, S), (1, P), (-1, with_spring))
    return {e: v for e, v in root.items() if e[0] >= 1}


def test_the_two_two_two_budget_counts_as_the_generating_function_does():
    nets = enumerate_networks(2, 2, 2)
    found = Counter((n.counts["c"], n.counts["b"], n.counts["k"]) for n in nets)
    assert dict(found) == _generating_function_counts()
    assert len(nets) == len({n.text for n in nets}) == 609
    assert all(not n.problems() for n in nets)
    for n in itertools.islice(nets, 0, None, 37):   # the canonical text is a fixed point
        assert parse(n.text).text == n.text


def test_the_winning_bands_integrate_to_the_screen_and_name_where_the_inerter_helps():
    """``(c|k1)-b`` against the conventional strut at 40 kN/m: the spectra the bands come from
    integrate to the screen's own mean squares (within the 600-point grid's 1 %), and the gain
    is won above the body's resonance, where the inerter's branch works, and partly lost below."""
    from damper_casadi.studies.search_screen import run_screen

    spec = load_search("smith_wang_quarter", networks="c,(c|k1)-b", screen_only=True, sets={"k": "40 kN/m"})
    rows = run_screen(spec)
    best = next(r for r in rows if r["network"] == "(c|k1)-b")
    conv = next(r for r in rows if r["conventional"])
    b = best["bands"]
    assert b["mean_square"] == pytest.approx(best["mean_square"], rel=0.01)
    assert b["mean_square_conventional"] == pytest.approx(conv["mean_square"], rel=0.01)
    won = sum(s for _, _, s in b["wins"]) - sum(s for _, _, s in b["loses"])
    assert won > 0.5                                    # the net change is a reduction
    lo, hi, share = max(b["wins"], key=lambda w: w[2])
    assert lo < 2.2 < hi and share > 0.5                # around and above the 1.8 Hz body mode
    assert "bands" not in conv


def test_a_screen_in_worker_processes_is_the_serial_screen(monkeypatch):
    """A budget's many candidates are screened in worker processes (each with one BLAS
    thread): the same rows, in the same ranking, as screened here."""
    from damper_casadi.studies import search_screen

    spec = load_search("smith_wang_quarter", networks="c,b|c,(c|k1)-b,b-c-k1", screen_only=True,
                       node_mass="0 kg")
    serial = search_screen.run_screen_at(spec, [{}], workers=1)[0]
    monkeypatch.setattr(search_screen, "PARALLEL_SCREEN", 1)
    lines: list[str] = []
    parallel = search_screen.run_screen_at(spec, [{}], lines.append, workers=2)[0]
    assert [r["network"] for r in parallel] == [r["network"] for r in serial]
    for a, b in zip(parallel, serial):
        assert a["value"] == pytest.approx(b["value"], rel=1e-12) and a["params"] == pytest.approx(b["params"])
    assert lines[0] == "screening 4 candidates in worker processes"
    assert sum(line.startswith("screen ") for line in lines) == 4


def test_serial_screens_a_budget_in_this_process_and_a_dead_workers_row_says_so(monkeypatch, capsys, tmp_path):
    """``search --serial`` screens past PARALLEL_SCREEN candidates in its own process (it
    started worker processes regardless); a screen task whose worker died is a failed row
    naming it (building that row raised AttributeError: screen tasks carry no echo)."""
    from damper_casadi.cli import main
    from damper_casadi.studies import search_screen
    from damper_casadi.studies.batch import _failed_row

    monkeypatch.setattr(search_screen, "PARALLEL_SCREEN", 1)
    rc = main(["search", "smith_wang_quarter", "--networks", "c,b|c,(c|k1)-b", "--node-mass", "0 kg",
               "--screen-only", "--serial", "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "in worker processes" not in err and err.count("screen ") >= 3
    spec = load_search("smith_wang_quarter", networks="c", screen_only=True)
    task = search_screen.ScreenTask("c", spec.candidates()[0], spec, ({},))
    row = _failed_row(task, "worker_died", "a worker process died")
    assert row["key"] == "c" and row["status"] == "worker_died" and "died" in str(row)


def test_a_budget_on_the_command_line_replaces_the_networks():
    spec = load_search("smith_wang_quarter", budget="1,1,2", screen_only=True)
    assert len(spec.networks) == 23
    with pytest.raises(SearchError, match="three whole numbers"):
        load_search("smith_wang_quarter", budget="2,2", screen_only=True)
    with pytest.raises(SearchError, match="give one"):
        load_search("smith_wang_quarter", budget="1,1,1", networks="c", screen_only=True)


def test_the_screens_road_response_is_the_analysis_frequency_response():
    """The search's response plot comes from each candidate's screen (so ideal nodes can be
    drawn): for a strut with a node mass it equals analysis.frequency_response of the model."""
    from damper_casadi.analysis.random_road import frequency_response
    from damper_casadi.studies.search_screen import response_to_road

    spec = load_search("smith_wang_quarter", networks="c,(c|k1)-b", screen_only=True)
    linear, values = screen_values(spec)
    cand = next(c for c in spec.candidates() if c.label == "(c|k1)-b")
    params = {"b": 150.0, "c": 1400.0, "k1": 1.4e4}
    f = np.array([0.3, 1.5, 4.0, 12.0, 40.0])
    model, _ = candidate_model(spec, cand, damper="linear", extra_options=linear, values=values, start=params)
    fr = frequency_response(model, freq_hz=f)
    acc = next(i for i, n in enumerate(fr.output_names) if n.endswith("acceleration"))
    load = next(i for i, n in enumerate(fr.output_names) if n.endswith("dynamic_load"))
    for measure, i in (("comfort", acc), ("road_holding", load)):
        H = response_to_road(spec, cand, params, measure, f)
        assert np.abs(H) == pytest.approx(np.abs(fr.H[:, i, 0]), rel=1e-9)


@pytest.mark.parametrize("text, rigid, removed, becomes", [
    ("((c1|k1)-b1-c2-k2)|b2", {"c2"}, set(), "((c|k1)-b1-k2)|b2"),
    ("(b|c)-k1", {"k1"}, set(), "b|c"),
    ("(b-k1)|c", set(), {"b"}, "c"),
    ("(c-k1)|b", set(), {"b"}, "c-k1"),
    ("b|c", {"c"}, set(), None),           # a rigid path across the strut
    ("(b|k1)-c", set(), {"b"}, "c-k1"),
    ("b-c-k1", set(), {"b"}, None),        # the series path opened: no force through the damper
])
def test_a_strut_with_elements_on_their_bounds_is_the_smaller_one(text, rigid, removed, becomes):
    small = parse(text).reduced(rigid, removed)
    assert (small.text if small is not None else None) == becomes


def test_a_screen_row_says_what_strut_it_is_in_effect():
    from damper_casadi.studies.search_screen import in_effect

    row = {"options": {"strut": "((c1|k1)-b1-c2-k2)|b2"}, "at_bound": {"c_2": "upper", "k1": "lower"}}
    assert in_effect(row) == {"strut": "((c|k1)-b1-k2)|b2"}
    two = {"options": {"strut_front": "(b|c)-k1", "strut_rear": "(b|c)-k1"},
           "at_bound": {"k1f": "upper", "br": "lower"}}
    assert in_effect(two) == {"strut_front": "b|c", "strut_rear": "c-k1"}
    assert in_effect({"options": {"strut": "b|c"}, "at_bound": {}}) == {}


def test_the_modes_of_a_car_with_a_velocity_only_node_leave_its_free_motion_out():
    """c-b with 0.5 kg nodes: the node's position is free (a zero eigenvalue, once reported as
    a 1e-8 Hz 'mode'); heave and wheel hop remain."""
    from damper_casadi.analysis.linear import linearise
    from damper_casadi.analysis.modes import modal_analysis
    from damper_casadi.catalog import Model

    model = Model.load("quarter_car_strut", "smith_wang_2004", overrides={"b": "100 kg", "m_node": "0.5 kg"},
                       strut="c-b")
    lm = linearise(model, model.values)
    res = modal_analysis(lm.M, lm.K, model.topology.coordinates)
    assert [m.label for m in res.modes] == ["heave", "wheel hop"]
    assert all(m.freq_hz > 1.0 for m in res.modes)
    # the damped modes a lap fit reports at its optimum label each damped mode by the undamped
    # shapes, now fewer than the coordinates (a lap fit of b-c-k1 on a lap of one's own failed there)
    from damper_casadi.analysis.modes import damped_modes_table

    rows = damped_modes_table(model, {**model.values, "c": 1500.0})
    assert {"heave", "wheel hop"} <= {r["label"] for r in rows}


def test_ctrl_c_in_a_budget_screen_stops_its_workers_and_writes_nothing(tmp_path):
    """Ctrl-C while the 609 struts of a 2-2-2 budget are screened in worker processes: exit
    130, the message counts candidates screened (not fits), no folder, no worker left."""
    import signal
    import subprocess
    import sys
    import time

    p = subprocess.Popen([sys.executable, "-m", "damper_casadi", "search", "smith_wang_quarter", "--budget", "2,2,2",
                          "--screen-only", "--out", "out"], cwd=tmp_path, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True, start_new_session=True,
                         env={**os.environ, "PYTHONUNBUFFERED": "1"})
    t0 = time.monotonic()
    assert p.stderr is not None
    seen = []
    for line in p.stderr:          # the progress lines: until the workers have screened a candidate
        seen.append(line)
        if line.startswith("screen ") or time.monotonic() - t0 > 120:
            break
    os.killpg(p.pid, signal.SIGINT)
    _, rest = p.communicate(timeout=60)
    err = "".join(seen) + rest
    assert p.returncode == 130, err
    assert "candidate screen(s): the workers were stopped" in err
    assert "Traceback" not in err, err   # (nothing printed after the interrupted line)
    assert not (tmp_path / "out").exists()
