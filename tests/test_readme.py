"""README.md stays true: its commands and its side-by-side table."""

import re
from pathlib import Path

import numpy as np
import pytest
from conftest import load_model

README = (Path(__file__).resolve().parent.parent / "README.md").read_text()


def test_readme_starts_with_the_two_commands():
    blocks = re.findall(r"```bash\n(.*?)\n```", README, re.S)
    assert "damper-casadi run" in blocks[0] and "pip install" in blocks[0]
    assert blocks[1].strip() == ".venv/bin/python -m pytest -n 2 --dist worksteal"  # pytest-xdist, in the test extras
    ci = (Path(__file__).resolve().parent.parent / ".ci" / "run").read_text()
    assert "Run the tests:" in README and "Run the tests:" in ci


def test_side_by_side_table_is_what_the_code_computes():
    raw = {m.label: m.omega for m in load_model("full_car_7dof", "thesis").modes().modes}
    si = {m.label: m for m in load_model("full_car_7dof").modes().modes}
    rows = re.findall(r"^\| ([a-z ,]+?) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \|$", README, re.M)
    assert len(rows) == 7
    def printed(s):  # value and half a unit of its last printed digit
        decimals = len(s.split(".")[1]) if "." in s else 0
        return float(s), 0.5 * 10**-decimals + 1e-12

    for label, *cols in rows:
        full = next(k for k in si if k.startswith(label))
        computed = [raw[full], si[full].omega, si[full].freq_hz, si[full].omega / raw[full]]
        for text, value in zip(cols, computed):
            v, tol = printed(text)
            assert value == pytest.approx(v, abs=tol), (label, text, value)


def _section(title: str) -> str:
    start = README.index(f"## {title}")
    end = README.find("\n## ", start + 3)
    return README[start:end if end > 0 else None]


def test_your_own_topology_section_runs_as_written(tmp_path, monkeypatch, capsys):
    """The section's files, its commands (through the CLI's main) and its Python, verbatim."""
    import json
    import shlex

    from damper_casadi.cli import main

    sec = _section("Your own topology")
    files = re.findall(r"File `([\w.]+)`:\n\n```\w+\n(.*?)\n```", sec, re.S)
    assert [f for f, _ in files] == ["my_quarter.py", "my_quarter.toml", "my_quarter_fit.toml", "sweep_ks.toml"]
    monkeypatch.chdir(tmp_path)
    for name, text in files:
        (tmp_path / name).write_text(text + "\n")
    commands = re.findall(r"```bash\n(.*?)\n```", sec, re.S)
    assert len(commands) == 1
    for line in commands[0].splitlines():
        argv = shlex.split(line.split("#")[0])
        assert argv[0] == "damper-casadi"
        assert main(argv[1:]) == 0, line
    assert "||body_acc||" in capsys.readouterr().out  # solve's table names the objective output
    # the frequencies the modes comment promises
    freqs = re.search(r"modes my_quarter.py .*# ([\d.]+), ([\d.]+) and ([\d.]+) Hz", commands[0]).groups()
    rc = main(["modes", "my_quarter.py", "--params", "my_quarter.toml", "--json"])
    got = sorted(m["freq_hz"] for m in json.loads(capsys.readouterr().out)["modes"])
    assert rc == 0 and got == pytest.approx([float(f) for f in freqs], abs=0.005)
    assert (tmp_path / "my_quarter_c" / "check.json").exists()
    assert json.loads((tmp_path / "my_results" / "my_quarter_comfort.json").read_text())["status"] == "Solve_Succeeded"
    python = re.findall(r"```python\n(.*?)\n```", sec, re.S)
    assert len(python) == 3  # the model file, the Python door, sympy.physics.mechanics
    ns: dict = {}
    exec(compile(python[1], "README: Your own topology", "exec"), ns)
    assert ns["result"].success and ns["model"].kind("c") == "damping"
    assert json.loads((tmp_path / "quarter_inerter_c" / "check.json").read_text())["damper_quarter_inerter_simulate"]["pass"]
    assert "Solve_Succeeded" in capsys.readouterr().out  # the snippet prints the status
    ns = {}
    exec(compile(python[2], "README: From sympy.physics.mechanics", "exec"), ns)
    promised = re.search(r"# heave ([\d.]+) Hz, wheel hop ([\d.]+) Hz", python[2]).groups()
    got = [m.omega / (2 * np.pi) for m in ns["model"].modes().modes]
    assert got == pytest.approx([float(f) for f in promised], abs=0.005)
    assert ns["model"].kind("c1") == "damping" and ns["model"].kind("L1") == "length"


def test_the_lap_commands_default_jerk_is_the_libraries():
    """The help text of lap from-track names the default jerk limit; it is the library's."""
    import subprocess
    import sys

    from damper_casadi.inputs.lapsim import DEFAULT_MAX_JERK

    out = subprocess.run([sys.executable, "-m", "damper_casadi", "lap", "from-track", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert f"(default: {DEFAULT_MAX_JERK:g}, the largest jerk in a logged run" in " ".join(out.split())
