"""The file references of the README (and so of the documentation site) name every key the
readers accept: each table is given an unknown key, the reader's refusal lists what it allows,
and every one of those must appear in the README's reference for that file kind."""

import re
from pathlib import Path

import pytest

from damper_casadi.errors import DamperCasadiError

README = (Path(__file__).resolve().parent.parent / "README.md").read_text(encoding="utf-8")


def _section(title: str) -> str:
    start = README.index(f"\n## {title}")
    end = README.find("\n## ", start + 4)
    return README[start:end]


def _refused_keys(reader, path, template: str, tables, table: str) -> list[str]:
    """What ``reader`` allows where ``table`` (or, for "(tables)", the file) gets an unknown key:
    the list its refusal names."""
    fill = {t: ("zz_unknown = 1" if t == table else "") for t in tables}
    fill["table"] = "[zz_unknown]\nx = 1" if table == "(tables)" else ""
    path.write_text(template.format(**fill))
    with pytest.raises(DamperCasadiError, match="zz_unknown") as e:
        reader(path)
    return _allowed(str(e.value))


def _allowed(message: str) -> list[str]:
    m = re.search(r"allowed: (.*)$", message)
    assert m, f"the refusal names no allowed keys: {message}"
    return [k.strip() for k in re.split(r",\s*", m.group(1).split(" (")[0]) if k.strip()]


PROBLEM = '''[problem]
model = "quarter_car_2dof"
{problem}
[lap]
source = "quick"
{lap}
[road]
kind = "none"
{road}
[free]
c = {{ lower = "100 N*s/m", upper = "5000 N*s/m" }}

[constraints]
{constraints}
[solver]
integrator = "radau2"
{solver}
{table}
'''

TABLES = ("problem", "lap", "road", "constraints", "solver")


@pytest.mark.parametrize("table", [*TABLES, "(tables)"])
def test_every_problem_file_key_is_in_the_readme(tmp_path, table):
    from damper_casadi.fit.problem_file import load_problem_spec

    ref = _section("Problem and sweep files")
    for key in _refused_keys(load_problem_spec, tmp_path / "p.toml", PROBLEM, TABLES, table):
        shown = f"`[{key}]`" if table == "(tables)" else f"`{key}`"
        assert shown in ref, f"[{table}] {key}: accepted by the reader, missing from the README's problem-file table"


@pytest.mark.parametrize("table", ["sweep", "(tables)"])
def test_every_sweep_file_key_is_in_the_readme(tmp_path, table):
    from damper_casadi.studies.design_sweep import load_sweep

    extra = "zz_unknown = 1\n" if table == "sweep" else ""
    more = "[zz_unknown]\nx = 1\n" if table == "(tables)" else ""
    path = tmp_path / "s.toml"
    path.write_text(f'[sweep]\nproblem = "roll2_linear"\n{extra}\n[grid]\nk = ["20 kN/m", "30 kN/m"]\n{more}')
    with pytest.raises(DamperCasadiError, match="zz_unknown") as e:
        load_sweep(path)
    ref = _section("Problem and sweep files")
    for key in _allowed(str(e.value)):
        shown = f"`[{key}]`" if table == "(tables)" else f"`{key}`"
        assert shown in ref, f"sweep [{table}] {key}: accepted, missing from the README's sweep-file table"


SEARCH = '''[search]
name = "s"
model = "quarter_car_strut"
params = "smith_wang_2004"
{search}
[networks]
list = ["c"]
{networks}
[screen]
measure = "comfort"
{screen}
[lap]
{lap}
{table}
'''


@pytest.mark.parametrize("table", ["search", "networks", "screen", "lap", "(tables)"])
def test_every_search_file_key_is_in_the_readme(tmp_path, table):
    from damper_casadi.studies.topology_search import load_search

    block = _section("Which network? (topology search)")
    block = block[block.index("A search file"):]
    block = block[: block.index("```", block.index("```toml") + 7)]
    for key in _refused_keys(load_search, tmp_path / "s.toml", SEARCH, ("search", "networks", "screen", "lap"),
                             table):
        shown = re.escape(f"[{key}]") if table == "(tables)" else rf"(^|\s){re.escape(key)} ="
        assert re.search(shown, block, re.M), f"search [{table}] {key}: accepted, missing from the README's example"
