"""Pages of the documentation written from the project's own sources at build time.

One source for each text: the user guide is README.md split at its ``##`` headings (a page
per section), the notebooks are notebooks/*.ipynb with their stored outputs (never run
here), the command reference is each subcommand's ``--help``, and the API reference lists
every name of the front door (``damper_casadi.__all__``) in the groups of ``_GROUPS``.
The pages go to folders of docs/ that git ignores (guide/, notebooks/, reference/cli.md,
reference/api.md) and are rewritten on every build, so none of them can drift.
"""

from __future__ import annotations

import argparse
import inspect
import re
import shutil
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1]
ROOT = DOCS.parent

# front-door names grouped by the module that defines them (first matching prefix wins)
_GROUPS = [
    ("Models and topologies", ("damper_casadi.catalog", "damper_casadi.symbolic")),
    ("Laps and roads", ("damper_casadi.inputs",)),
    ("Simulation and linear analysis", ("damper_casadi.simulate", "damper_casadi.analysis")),
    ("One fit", ("damper_casadi.fit",)),
    ("Real dampers: dyno data, damper maps", ("damper_casadi.dyno",)),
    ("Many fits: multi-start, sweeps, Pareto fronts", ("damper_casadi.studies",)),
    ("The main job and generated C", ("damper_casadi.pipeline", "damper_casadi.codegen")),
    ("Errors", ("damper_casadi.errors",)),
]


def _slug(title: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", title.lower()).strip("-") or "section"


def _write(path: Path, text: str) -> None:
    """Write only when the text changed (Sphinx rebuilds what is newer)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")


def _prune(folder: Path, keep: set[str]) -> None:
    """Remove the files of ``folder`` no build wrote this time (a README section or notebook
    since removed); the rest keep their times, so Sphinx rebuilds only what changed."""
    for f in folder.iterdir():
        if f.is_file() and f.name not in keep:
            f.unlink()


def _readme_sections() -> list[tuple[str, str]]:
    """README.md as (title, body) at its level-2 headings (not inside code blocks)."""
    sections: list[tuple[str, list[str]]] = [("Getting started", [])]
    fence = False
    for line in (ROOT / "README.md").read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            fence = not fence
        if not fence and line.startswith("## "):
            sections.append((line[3:].strip(), []))
            continue
        if not fence and line.startswith("# ") and not sections[0][1] and len(sections) == 1:
            continue                      # the README's own title
        sections[-1][1].append(line)
    return [(title, "\n".join(body).strip("\n-\n ")) for title, body in sections]


def _guide_page(title: str, body: str) -> str:
    # the README's images live in docs/, one folder up from docs/guide/
    body = body.replace("](docs/", "](../")
    # "## Commands" sections' subheadings become the page's sections
    body = re.sub(r"^###(#*) ", lambda m: "##" + m.group(1) + " ", body, flags=re.M)
    return f"# {title}\n\n{body}\n"


def write_guide() -> list[str]:
    names = []
    guide = DOCS / "guide"
    for title, body in _readme_sections():
        name = _slug(title)
        _write(guide / f"{name}.md", _guide_page(title, body))
        names.append(name)
    toc = "\n".join(names)
    _write(guide / "index.md", "# User guide\n\nThe README, a page per section.\n\n"
           f"```{{toctree}}\n:maxdepth: 2\n\n{toc}\n```\n")
    _prune(guide, {f"{n}.md" for n in names} | {"index.md"})
    return names


def write_notebooks() -> None:
    out = DOCS / "notebooks"
    out.mkdir(exist_ok=True)
    names = []
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        shutil.copy2(nb, out / nb.name)
        names.append(nb.stem)
    toc = "\n".join(names)
    _write(out / "index.md", "# Notebooks\n\nThe notebooks of `notebooks/`, shown with the outputs "
           "stored in them (the test suite runs every one of them).\n\n"
           f"```{{toctree}}\n:maxdepth: 1\n\n{toc}\n```\n")
    _prune(out, {f"{n}.ipynb" for n in names} | {"index.md"})


def _subparsers(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            yield from action.choices.items()


def write_cli() -> None:
    from damper_casadi.cli import build_parser

    parser = build_parser()
    parser.prog = "damper-casadi"
    parts = ["# Command reference\n", "Every command's `--help`, as the installed `damper-casadi` prints it.\n",
             "```text", parser.format_help().rstrip(), "```\n"]

    def add(prog: str, sub: argparse.ArgumentParser, level: int) -> None:
        sub.prog = prog
        parts.extend([f"{'#' * level} `{prog}`\n", "```text", sub.format_help().rstrip(), "```\n"])
        for name, child in _subparsers(sub):
            add(f"{prog} {name}", child, level + 1)

    for name, sub in _subparsers(parser):
        add(f"damper-casadi {name}", sub, 2)
    _write(DOCS / "reference" / "cli.md", "\n".join(parts))


def write_api() -> None:
    import damper_casadi

    groups: dict[str, list[str]] = {title: [] for title, _ in _GROUPS}
    for name in damper_casadi.__all__:
        if name.startswith("_"):
            continue
        obj = getattr(damper_casadi, name)
        module = getattr(obj, "__module__", "")
        for title, prefixes in _GROUPS:
            if module.startswith(prefixes):
                groups[title].append(name)
                break
        else:
            raise RuntimeError(f"docs/_ext/generated.py: damper_casadi.{name} (from {module}) is in no group "
                               "of _GROUPS: add its module there")
    lines = ["# API reference\n",
             "Everything a script or notebook needs is importable from `damper_casadi` itself "
             "(`from damper_casadi import Model, load_problem`); this page lists every one of those names.\n",
             "```{eval-rst}", ".. currentmodule:: damper_casadi", "```\n"]
    for title, names in groups.items():
        if not names:
            continue
        lines.append(f"## {title}\n")
        lines.append("```{eval-rst}")
        for name in names:
            obj = getattr(damper_casadi, name)
            if inspect.isclass(obj) and issubclass(obj, BaseException):
                lines.append(f".. autoexception:: {name}\n   :show-inheritance:\n")
            elif inspect.isclass(obj):
                lines.append(f".. autoclass:: {name}\n   :members:\n   :show-inheritance:\n")
            else:
                lines.append(f".. autofunction:: {name}\n")
        lines.append("```\n")
    _write(DOCS / "reference" / "api.md", "\n".join(lines))


def _generate(app, config) -> None:
    write_guide()
    write_notebooks()
    write_cli()
    write_api()


def setup(app):
    app.connect("config-inited", _generate)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
