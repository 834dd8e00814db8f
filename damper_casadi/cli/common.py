"""What every command shares: JSON output with non-finite numbers as null, progress on standard error,
the backend and model arguments, ``--option KEY=VALUE`` pairs."""

from __future__ import annotations

import argparse
import json
import sys

from damper_casadi.errors import DamperCasadiError
from damper_casadi.textfile import finite_json

EXIT_BAD_INPUT = 2


_finite = finite_json  # (the name the commands use)


def _json_text(obj, **kw) -> str:
    """``json.dumps`` of ``obj`` with non-finite numbers as null: always valid JSON."""
    kw.pop("default", None)
    return json.dumps(_finite(obj), allow_nan=False, default=lambda o: _finite(float(o)) if isinstance(o, (int, float))
                      else str(o), **kw)


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _backend(args) -> tuple[str, str | None]:
    workers = getattr(args, "workers", None)
    if workers is not None and workers < 1:
        raise DamperCasadiError(f"--workers must be at least 1, got {workers}")
    if getattr(args, "dask", None):
        return "dask", args.dask
    return ("serial" if getattr(args, "serial", False) else "processes"), None


def _parse_options(pairs: list[str] | None) -> dict:
    """``--option key=value`` pairs; true/false become booleans."""
    opts: dict = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise DamperCasadiError(f"--option {pair!r}: expected KEY=VALUE, e.g. damper=knee or inerters=false")
        k, v = pair.split("=", 1)
        low = v.strip().lower()
        if k.strip() in opts:
            raise DamperCasadiError(f"--option {k.strip()} is given twice; give each option once")
        opts[k.strip()] = True if low == "true" else False if low == "false" else v.strip()
    return opts


def _model_from_args(args):
    from damper_casadi.catalog import Model
    from damper_casadi.fit.problem_file import parse_sets

    return Model.load(args.model, params=args.params, overrides=parse_sets(getattr(args, "set", None)) or None,
                      **_parse_options(args.option))


def _model_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", help="a bundled model's name (see 'damper-casadi models') or the path of a model "
                                      ".py file (executed when loaded)")
    parser.add_argument("--params", default="unm_fsae_2007", metavar="NAME_OR_PATH",
                        help="parameter set name or TOML path (default: unm_fsae_2007)")
    parser.add_argument("--option", action="append", metavar="KEY=VALUE",
                        help="model build option, repeatable (e.g. damper=knee, inerters=false, exact_angles=true)")
    parser.add_argument("--set", action="append", metavar="NAME=VALUE",
                        help='a parameter value with its unit over the set\'s, repeatable (e.g. --set Iyy="140 '
                             'kg*m^2"); also the values an option adds that the set lacks (heave_rear=c: --set '
                             'chr="800 N*s/m")')


def _backend_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--dask", metavar="local|ADDRESS", help="run on a Dask cluster: a local one, or the scheduler "
                                                           "at ADDRESS (tcp://host:8786)")
    g.add_argument("--serial", action="store_true", help="run in this process (default: local processes)")
    parser.add_argument("--workers", type=int, metavar="N", help="worker processes (default: all cores)")


def _lap_output_arguments(parser: argparse.ArgumentParser, csv: bool = True) -> None:
    """--out (the lap as CSV), --plot and --json, shared by the lap subcommands."""
    if csv:
        parser.add_argument("--out", metavar="LAP.csv", help="write the lap as CSV")
    parser.add_argument("--plot", metavar="LAP.png", help="write a plot of the lap")
    parser.add_argument("--json", action="store_true", help="print JSON")
