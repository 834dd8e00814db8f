"""damper-casadi tire-optimum / solve / run: JSON shapes, outputs, one-line errors."""

import json

import pytest

from damper_casadi.cli import main

STAGES = ["tire_objective", "roll2_linear", "half4_linear", "full7_linear", "full7_knee6", "full7_knee4",
          "full7_inerter", "full7_grip_knee4"]


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_tire_optimum_json_and_plot(capsys, tmp_path):
    rc, out, _ = run(capsys, "tire-optimum", "--json", "--plot", tmp_path / "t.png")
    d = json.loads(out)
    assert rc == 0 and {"lateral_g", "alpha_f_deg", "alpha_r_deg", "dW_front_N", "dW_rear_N"} <= set(d)
    assert round(d["lateral_g"], 4) == 1.6168
    assert (tmp_path / "t.png").stat().st_size > 10_000


def test_solve_writes_report_and_plot(capsys, tmp_path):
    rc, out, err = run(capsys, "solve", "roll2_linear", "--quick", "--out", tmp_path)
    assert rc == 0, err
    # SI by default (the unit-correct set), one unit system per table; the bound is marked
    assert "||dW||" in out and "N*s/m" in out and "lbf*s/in" not in out and "(at its upper bound, the optimum presses past it)" in out
    rc, out_us, err = run(capsys, "solve", "roll2_linear", "--quick", "--units", "us")
    assert rc == 0 and "lbf*s/in" in out_us and "N*s/m" not in out_us
    d = json.loads((tmp_path / "roll2_linear.json").read_text())
    assert d["success"] and d["status"] == "Solve_Succeeded"
    assert (tmp_path / "roll2_linear.png").exists()
    # the lap at the optimum, each column with its unit (#24 item 1)
    import numpy as np

    lines = (tmp_path / "roll2_linear_trajectory.csv").read_text().splitlines()
    head = lines[0].split(",")
    assert head[0] == "t [s]" and "dW [N]" in head and any(h.endswith("[rad]") for h in head)
    assert any(h.startswith("input.") for h in head)
    data = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    assert data.shape == (201, len(head)) and np.all(np.isfinite(data))
    dw = data[:, head.index("dW [N]")]
    assert float(np.linalg.norm(dw)) == pytest.approx(d["objective"], rel=1e-6)


def _readme_command(prefix: str) -> list[str]:
    """The README's command line that starts with ``prefix``, as argv (comments dropped)."""
    import re
    import shlex
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    lines = [m.group(1) for m in re.finditer(r"^(damper-casadi .*?)$", text, re.M)]
    line = next(ln for ln in lines if ln.startswith(prefix))
    return shlex.split(line.split("  #")[0])[1:]


@pytest.mark.slow
def test_run_quick_json(capsys, tmp_path, quick_run):
    """The README's first command (run once for the suite, in a process of its own: the
    ``quick_run`` fixture), then its follow-up commands verbatim, in that order, on what the
    first one wrote (results/<stage>.json, copied here)."""
    import shutil

    rc, run_out, err, folder = quick_run
    assert rc == 0, err[-3000:]
    shutil.copytree(folder / "results", tmp_path / "results")
    tmp_path = tmp_path / "results"
    for stage in STAGES[1:]:  # each stage's result file, as solve --out writes it
        d = json.loads((tmp_path / f"{stage}.json").read_text())
        assert d["status"] == "Solve_Succeeded" and d["provenance"]["quick"] is True
        assert d["provenance"]["problem"] == stage and d["provenance"]["integrator"] in ("rk4", "radau2")
        assert set(d["confidence"]["bands"]) == set(d["params"]), stage  # run's bands, every free parameter
    rc, out, err = run(capsys, *_readme_command("damper-casadi damper-table results/full7_knee4.json"))
    assert rc == 0, err
    assert "full7_knee4" in out and "Solve_Succeeded" in out
    rc, out, err = run(capsys, *_readme_command("damper-casadi export-c full_car_7dof --problem full7_knee4 --fitted"))
    assert rc == 0, err
    manifest = json.loads((tmp_path.parent / "c_fit" / "manifest.json").read_text())
    assert manifest["parameters_fixed"] and manifest["integrator"] == "radau2"
    assert manifest["lap"]["steps"] == 200  # the fitted (quick) lap, from the result's provenance
    # the grip optimum (12 kN*s/m front low-speed slope): the result alone rebuilds the car, the
    # step is checked at those values (RK4 is refused), and the export is checked against CVODES
    rc, out, err = run(capsys, "export-c", "--fitted", "results/full7_grip_knee4.json", "--integrator", "rk4",
                       "--out", "c_grip")
    assert rc == 2 and "it would diverge" in err and "--integrator radau2" in err
    rc, out, err = run(capsys, "export-c", "--fitted", "results/full7_grip_knee4.json", "--check", "--json",
                       "--out", "c_grip")
    assert rc == 0, err
    ref = json.loads(out)["check"]["reference"]
    assert ref["pass"] and ref["finite"] and ref["integrator"] == "radau2"
    rc, out, err = run(capsys, "export-c", "quarter_car_2dof", "--fitted", "results/full7_grip_knee4.json",
                       "--out", "c_bad")
    assert rc == 2 and "conflicts with fitted-result file" in err and err.count("\n") == 1
    d = json.loads(run_out)
    assert d["quick"] is True and d["lap_file"] is None  # as report.json has them
    assert [s["name"] for s in d["stages"]] == STAGES
    for s in d["stages"]:
        assert {"name", "success", "status", "objective", "params", "iterations", "wall_s"} <= set(s)
        assert s["success"] and s["status"] == "Solve_Succeeded"
    knee4 = next(s for s in d["stages"] if s["name"] == "full7_knee4")
    assert set(knee4["params"]) == {"c1f", "c2f", "c1r", "c2r"}
    grip = next(s for s in d["stages"] if s["name"] == "full7_grip_knee4")
    assert grip["objective_label"] == "grip" and grip["objective_unit"] == "g"
    assert grip["objective"] == grip["objective"]  # the value; the old key still written
    assert grip["objective"] > grip["initial_objective"]  # maximised, from the load-transfer optimum
    report = json.loads((tmp_path / "report.json").read_text())
    assert [s["name"] for s in report["stages"]] == STAGES
    assert sorted(p.name for p in tmp_path.glob("*.png") if not p.name.endswith("_damper_velocity.png")) == \
        sorted(f"{s}.png" for s in STAGES)
    assert sorted(p.name for p in tmp_path.glob("*_trajectory.csv")) == \
        sorted(f"{s}_trajectory.csv" for s in STAGES if s != "tire_objective")  # every fit stage
    # every fit stage's damper-velocity histogram (#37 item 4), its figure drawn in the background too
    fits = [s for s in STAGES if s != "tire_objective"]
    assert sorted(p.name for p in tmp_path.glob("*_damper_velocity.png")) == \
        sorted(f"{s}_damper_velocity.png" for s in fits)
    hist = (tmp_path / "full7_knee4_damper_velocity.csv").read_text().splitlines()
    assert hist[1].startswith("v_low [m/s],v_high [m/s],damper_lf [%]")
    total = sum(float(x) for line in hist[2:] for x in line.split(",")[2:3])
    # each damper's shares of the lap add up to all of it (to the CSV's 4 decimals per bin)
    assert abs(total - 100.0) <= 0.5e-4 * (len(hist) - 2) + 1e-9
    # the run on one HTML page (what run --report writes): valid HTML5, nothing outside itself
    rc, out, err = run(capsys, "report", "results")
    assert rc == 0, err
    _check_report_page(tmp_path / "report.html", STAGES)


def _check_report_page(path, stages):
    import html5lib

    doc = html5lib.HTMLParser(strict=True, namespaceHTMLElements=False).parse(path.read_bytes())  # raises on an error
    imgs = list(doc.iter("img"))
    assert len(imgs) == 1 + 2 * (len(stages) - 1)  # the tire objective's, each fit's plot and histogram
    assert all(i.get("src", "").startswith("data:image/png;base64,") for i in imgs)
    refs = [e.get(a) for e in doc.iter() for a in ("src", "href") if e.get(a)]
    assert all(r.startswith(("data:", "#")) for r in refs), refs[:3]
    assert not list(doc.iter("script")) and not list(doc.iter("link"))
    heads = [h.text for h in doc.iter("h2")]
    assert all(any(h.startswith(f"{s}: ") for h in heads) for s in stages), heads
    assert len([t for t in doc.iter("table")]) >= 2 * (len(stages) - 1)  # each fit's provenance and dyno table


def test_report_needs_a_run_folder(capsys, tmp_path):
    rc, _, err = run(capsys, "run", "--quick", "--report")
    assert rc == 2 and "give --out DIR" in err and err.count("\n") == 1
    rc, _, err = run(capsys, "report", str(tmp_path))
    assert rc == 2 and "holds no report.json" in err and not (tmp_path / "report.html").exists()


def test_run_with_a_lap_file(capsys, tmp_path):
    lap = tmp_path / "lap.csv"
    assert run(capsys, "lap", "from-track", "skidpad", "--laps", "1", "--out", lap)[0] == 0
    rc, out, err = run(capsys, "solve", "full7_linear", "--lap", lap, "--quick", "--json")
    assert rc == 0, err
    assert json.loads(out)["success"]


@pytest.mark.parametrize(
    "body,fragment",
    [
        ('[problem]\nmodel = "full_car_7dof"\n[free]\ncx = { lower = "0 N*s/m" }\n', "model 'full_car_7dof' has no parameter 'cx'"),
        ('[problem]\nmodel = "warp_drive"\n[free]\nc = {}\n', "unknown model 'warp_drive'"),
        ('[problem]\nmodel = "roll_2dof"\n[free]\nc = { lower = "0 kg" }\n', "[free.c] lower = '0 kg': is a mass; expected a damping"),
        ('[problem]\nmodel = "roll_2dof"\n[free]\nc = { lower = "9 N*s/m", upper = "1 N*s/m" }\n', "lower bound 9 exceeds upper bound 1"),
        ('[problem]\nmodel = "roll_2dof"\n[lap]\nsource = "monza"\n[free]\nc = {}\n', "[lap] source = 'monza'; allowed"),
        ('[problem]\nmodel = "roll_2dof"\n', "[free] lists no parameter to fit"),
        ('[problem]\nmodel = "roll_2dof"\n[lap]\ndt = "5 kg"\n[free]\nc = {}\n', "[lap] dt = '5 kg': is a mass; expected a time"),
        ('[problem\n', "is not valid TOML"),
        ('[problem]\nmodel = "roll_2dof"\n[free]\nc = {}\n[sovler]\n', "unknown table(s) sovler"),
        ('[problem]\nmodel = "roll_2dof"\n[free]\nc = { lower = "-5 N*s/m", initial = "-1 N*s/m" }\n',
         "lower bound -5 lets c (linear damping) go negative; it must be nonnegative"),
        ('[problem]\nmodel = "roll_2dof"\n[free]\nc = { lower = "10 N*s/m", upper = "100 N*s/m", '
         'initial = "500 N*s/m" }\n', "initial = 500 lies outside its bounds [10, 100]"),
        ('[problem]\nmodel = "roll_2dof"\n[free]\nc = {}\n[solver]\nsteps_per_interval = 0\n',
         "steps_per_interval = 0 must be at least 1"),
        ('[problem]\nmodel = "roll_2dof"\n[free]\nc = {}\n[solver]\nmax_iter = "many"\n',
         "max_iter = 'many' must be an integer"),
        ('[problem]\nmodel = "full_car_7dof"\noptions = { damper = "knee" }\n[free]\nvtf = { upper = "1 m/s" }\n',
         "[free] vtf must be positive: give it a lower bound above 0"),
    ],
)
def test_bad_problem_files_exit_2(capsys, tmp_path, body, fragment):
    f = tmp_path / "p.toml"
    f.write_text(body)
    rc, out, err = run(capsys, "solve", f)
    assert rc == 2 and out == "" and fragment in err and err.count("\n") == 1


def test_bad_names_and_laps_exit_2(capsys, tmp_path):
    rc, _, err = run(capsys, "solve", "full7_knee5")
    assert rc == 2 and "unknown problem 'full7_knee5'; bundled problems:" in err
    bad = tmp_path / "lap.csv"
    bad.write_text("time [s],ay [g],speed [m/s]\n0,0,1\n1,0,1\n")
    rc, _, err = run(capsys, "solve", "full7_linear", "--lap", bad)
    assert rc == 2 and "missing column(s) ax, az" in err
    rc, _, err = run(capsys, "run", "--quick", "--lap", tmp_path / "none.csv")
    assert rc == 2 and "does not exist" in err


def test_a_problem_name_casadi_would_reject_still_solves(capsys, tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('[problem]\nname = "my-fit 1"\nmodel = "roll_2dof"\n[lap]\nsource = "slalom"\n'
                 '[free]\nc = { lower = "10 N*s/m", upper = "10000 N*s/m" }\n')
    rc, out, err = run(capsys, "solve", f, "--quick", "--json")
    assert rc == 0, err
    assert json.loads(out)["name"] == "my-fit 1"
