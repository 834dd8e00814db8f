"""The ``damper-casadi`` command line.

Every subcommand prints a human-readable result, or with ``--json`` a JSON object on
standard output. Bad input gives one line on standard error and exit status 2.

One module per family of commands: ``models.py`` (models, modes, root-locus, rms), ``fits.py``
(run, solve, sweep, pareto), ``deliverables.py`` (damper-table, export-c, tire-optimum),
``laps.py`` (lap from-track, import, show), ``search.py`` (the topology search), ``dampers.py`` (dyno
import, clicks); ``common.py`` holds what they share. A new command
goes into its family's ``add_commands``.
"""

from __future__ import annotations

import argparse
import sys

from damper_casadi._version import __version__
from damper_casadi.cli import dampers, deliverables, fits, laps, models, search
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

    for family in (models, fits, deliverables, laps, search, dampers):
        family.add_commands(sub)
    return p


def _show_warning(original):
    """Plausibility warnings as one ``damper-casadi: warning:`` line each, step choices and
    rebuilds from a result file as one ``damper-casadi: note:`` line, each once per command;
    others as Python shows them."""
    from damper_casadi.fit.problem import StepNote
    from damper_casadi.fit.rebuild import RebuildNote
    from damper_casadi.plausibility import PlausibilityWarning

    said: set = set()  # each finding once per command (every stage's model would say it again)

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, (PlausibilityWarning, StepNote, RebuildNote)):
            text = f"damper-casadi: {'warning' if issubclass(category, PlausibilityWarning) else 'note'}: {message}"
            if text not in said:
                said.add(text)
                print(text, file=sys.stderr)
        else:
            original(message, category, filename, lineno, file, line)

    return show


def main(argv: list[str] | None = None) -> int:
    import signal
    import warnings

    from damper_casadi import interrupt

    original = warnings.showwarning
    warnings.showwarning = _show_warning(original)
    previous = signal.getsignal(signal.SIGINT)
    interrupt.handle_sigint()
    code = 1
    try:
        code = _main(argv)
        return code
    finally:
        warnings.showwarning = original
        # as the program (no argv) after Ctrl-C: SIGINT stays ignored while the interpreter exits,
        # so that an impatient second Ctrl-C cannot kill it with a traceback; a caller's own handler
        # comes back otherwise
        if previous is not None and not (argv is None and code == 130):
            try:
                signal.signal(signal.SIGINT, previous)
            except ValueError:  # not the main thread
                pass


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
    except KeyboardInterrupt as e:
        return _interrupted(str(e))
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
    except Exception:
        from damper_casadi import interrupt

        if not interrupt.requested():
            raise
        # a Ctrl-C whose KeyboardInterrupt came out of a C call as another error, where no
        # solve was running to say what it stopped: the interrupt all the same, not a traceback
        return _interrupted("")


def _interrupted(message: str) -> int:
    """The command's stop on Ctrl-C: its one line (``message``, or "interrupted") and exit 130."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C while stopping changes nothing
    print(f"damper-casadi: {message or 'interrupted'}", file=sys.stderr)
    return 130


if __name__ == "__main__":
    sys.exit(main())
