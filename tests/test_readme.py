"""README.md stays true: its commands and its side-by-side table."""

import re
from pathlib import Path

import pytest

from conftest import load_model

README = (Path(__file__).resolve().parent.parent / "README.md").read_text()


def test_readme_starts_with_the_two_commands():
    blocks = re.findall(r"```bash\n(.*?)\n```", README, re.S)
    assert "damper-casadi run" in blocks[0] and "pip install" in blocks[0]
    assert blocks[1].strip() == ".venv/bin/python -m pytest"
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
