"""The ``damper-casadi`` command line.

Every subcommand prints a human-readable result, or with ``--json`` a JSON object on
standard output. Bad input gives one line on standard error and exit status 2.

One module per family of commands: ``models.py`` (models, modes, root-locus, rms), ``fits.py``
(run, solve, sweep, pareto), ``deliverables.py`` (damper-table, export-c, tire-optimum),
``laps.py`` (lap from-track, import, show), ``search.py`` (the topology search); ``common.py`` holds what they share. A new command
goes into its family's ``add_commands``.
"""

from __future__ import annotations

import argparse
import sys

from damper_casadi._version import __version__
from damper_casadi.cli import deliverables, fits, laps, models, search
from damper_casadi.cli.common import EXIT_BAD_INPUT, _json_text  # noqa: F401 (used by scripts and tests)
from damper_casadi.errors import DamperCasadiError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="damper-casadi",
        description="Symbolic suspension models, CasADi dynamics and optimal dampers (after Robinson 2009).",
    )
    p.add_argument("--version", action="version", version=f"damper-casadi {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    for family in (models, fits, deliverables, laps, search):
        family.add_commands(sub)
    return p


def _show_warning(original):
    """Plausibility warnings as one ``damper-casadi: warning:`` line each; others as Python shows them."""
    from damper_casadi.plausibility import PlausibilityWarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, PlausibilityWarning):
            print(f"damper-casadi: warning: {message}", file=sys.stderr)
        else:
            original(message, category, filename, lineno, file, line)

    return show


def main(argv: list[str] | None = None) -> int:
    import warnings

    original = warnings.showwarning
    warnings.showwarning = _show_warning(original)
    try:
        return _main(argv)
    finally:
        warnings.showwarning = original


def _main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    import os

    empty = [f"--{k.replace('_', '-')}" for k in ("out", "plot", "lap", "params", "problem", "model", "fitted")
             if getattr(args, k, None) == ""]
    if empty:
        print(f"damper-casadi: error: {', '.join(empty)} is empty: give a path", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a full device shows here, while the error can still be reported
        return code
    except DamperCasadiError as e:
        msg = str(e).replace("\n", " ")
        print(f"damper-casadi: error: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("damper-casadi: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. head, which stopped reading
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as e:  # a read-only folder, a full disk, a full stdout
        where = f" '{e.filename}'" if getattr(e, "filename", None) else " (standard output)" \
            if e.errno in (28, 5) else ""
        print(f"damper-casadi: error: cannot write{where}: {e.strerror or e}", file=sys.stderr)
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # nothing more to a full stdout
        except OSError:
            pass
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
